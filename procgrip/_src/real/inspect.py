"""What a `RealGripperConfig` needs to know about an asset: its joints, bodies and collision geoms."""

from __future__ import annotations

import os
from pathlib import Path

import mujoco

from procgrip._src.errors import GripperError
from procgrip._src.real import importers
from procgrip._src.real.config import RealGripperConfig

_JOINT_TYPES = {int(mujoco.mjtJoint.mjJNT_SLIDE): "slide", int(mujoco.mjtJoint.mjJNT_HINGE): "hinge"}


def inspect_asset(path: str | os.PathLike, root: str | None = None, angle: str | None = None) -> dict:
    """The parts of the URDF or MJCF at `path` that a `RealGripperConfig` names, as MuJoCo compiles
    them: below link / body `root` (default: the URDF's root link, the MJCF's first body).

    angle: "radian" / "degree" to override an MJCF's compiler angle (robosuite's gripper files say
      none and mean radians); None keeps the file's.

    Returns {"path", "format", "root", "angle", "joints": [{"name", "type" ("slide" m / "hinge"
    rad), "range" [lo, hi] or None, "body", "follows": [leader, ratio, offset] or None}], "bodies":
    [{"name", "parent", "collision_geoms": [...]}]}, bodies in tree order. A joint that "follows"
    another is coupled to it (a URDF mimic, an MJCF joint equality): leave it out of `open` /
    `closed`. GripperError for a file that does not load, naming the problem."""
    path = Path(path)
    kind = "urdf" if path.suffix.lower() == ".urdf" else "mjcf"
    # the loaders take a config; this one names no joint, drops repeated mesh entries whose file is
    # missing (as robosuite's robotiq needs) and only sets what the loaders read
    config = RealGripperConfig(name=path.stem, open={"-": 0.0}, closed={"-": 1.0}, root=root, angle=angle,
                               drop_duplicate_meshes=True)
    if kind == "urdf":
        spec, _, root = importers._load_urdf(path, config, check_joints=False)
    else:
        spec, _ = importers._load_mjcf(path, config)
        root = importers._mjcf_root(spec, root, path)
    try:
        model = spec.compile()
    except ValueError as err:
        raise GripperError(f"{kind.upper()} {path} does not compile: {err}") from err
    below = _subtree(model, model.body(root).id)
    joints = []
    for j in range(model.njnt):
        if int(model.jnt_bodyid[j]) not in below or int(model.jnt_type[j]) not in _JOINT_TYPES:
            continue
        joints.append({
            "name": model.joint(j).name,
            "type": _JOINT_TYPES[int(model.jnt_type[j])],
            "range": [float(v) for v in model.jnt_range[j]] if model.jnt_limited[j] else None,
            "body": model.body(model.jnt_bodyid[j]).name,
            "follows": _leader(model, j),
        })
    bodies = [{
        "name": model.body(b).name,
        "parent": model.body(model.body_parentid[b]).name,
        "collision_geoms": [model.geom(g).name for g in range(model.ngeom)
                            if model.geom_bodyid[g] == b and (model.geom_contype[g] or model.geom_conaffinity[g])],
    } for b in sorted(below)]
    return {"path": str(path), "format": kind, "root": root, "angle": "degree" if spec.compiler.degree else "radian",
            "joints": joints, "bodies": bodies}


def _subtree(model: mujoco.MjModel, root: int) -> set[int]:
    out = {root}
    for b in range(root + 1, model.nbody):  # MuJoCo numbers bodies in tree order
        if model.body_parentid[b] in out:
            out.add(b)
    return out


def _leader(model: mujoco.MjModel, joint: int) -> list | None:
    """[leader, ratio, offset] of the joint equality that makes `joint` follow another, else None."""
    for e in range(model.neq):
        is_joint_equality = int(model.eq_type[e]) == int(mujoco.mjtEq.mjEQ_JOINT)
        if is_joint_equality and model.eq_obj1id[e] == joint and model.eq_obj2id[e] >= 0:
            offset, ratio = (float(v) for v in model.eq_data[e, :2])
            return [model.joint(model.eq_obj2id[e]).name, ratio, offset]
    return None


def describe(report: dict) -> str:
    """`inspect_asset`'s report as text, with a config to start from."""
    lines = [f"{report['format'].upper()} {report['path']}, below {report['root']!r} (angles in {report['angle']}s)",
             "joints (m for slide, rad for hinge):"]
    for j in report["joints"]:
        rng = "unlimited" if j["range"] is None else "[{:.4g}, {:.4g}]".format(*j["range"])
        follows = "" if j["follows"] is None else "  follows {} x {:.4g} {:+.4g}".format(*j["follows"])
        lines.append(f"  {j['name']:<32} {j['type']:<6} {rng:<20} on {j['body']}{follows}")
    lines.append("bodies (collision geoms):")
    for b in report["bodies"]:
        lines.append(f"  {b['name']:<32} under {b['parent']:<24} {', '.join(b['collision_geoms']) or '-'}")
    leaders = [j for j in report["joints"] if j["follows"] is None and j["range"] is not None]
    if leaders:
        lo, hi = leaders[0]["range"]
        lines += [
            "a config to start from: the file does not say which end of the range is open (the importer",
            "refuses a hand whose pads overlap when open or that does not close), nor the frame or the pads:",
            f"  RealGripperConfig(name={Path(report['path']).stem!r}, family=..., root={report['root']!r},",
            f"      open={{{leaders[0]['name']!r}: {lo:.4g}}}, closed={{{leaders[0]['name']!r}: {hi:.4g}}},",
            "      quat=(1, 0, 0, 0),  # the asset root in the base frame: +Z approach, +X closing",
            "      pad_bodies=(...))",
        ]
    return "\n".join(lines)
