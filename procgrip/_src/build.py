"""Shared MjSpec building blocks and `finalize`, which turns a spec into a checked `Gripper`.

Conventions every gripper follows (procedural or imported):
- root body `base` at the origin, no joint; +Z approach, +X closing.
- collision geoms have contype=2, conaffinity=1, so the hand never collides with itself and
  collides with anything that has contype 1 and conaffinity 2 (objects, tables).
- visual-only geoms are in group 1 with contype = conaffinity = 0; collision geoms in group 3
  (procedural grippers draw their collision geoms directly, group 0).
- every actuator takes ctrl = s in [0, 1] and drives its joint towards q(s) with a PD law whose
  force is clipped: the fingers close fully in free space and stop on an object with a bounded
  squeeze. Joint damping caps the finger speed.
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import mujoco
import numpy as np

from procgrip._src import geometry
from procgrip._src.errors import GripperError
from procgrip._src.gripper import FAMILIES_ALL, Gripper

GRIPPER_CONTYPE = 2
GRIPPER_CONAFFINITY = 1
VISUAL_GROUP = 1
COLLISION_GROUP = 3

# Finger pads: torsional friction (condim 4) keeps objects from pivoting about the closing axis.
PAD_FRICTION = (1.5, 7.5e-3, 7.5e-4)
PAD_CONDIM = 4
# Stiffer than MuJoCo's default contact (0.02 s): light fingers squeezing with tens of newtons
# otherwise sink several millimetres into the object.
PAD_SOLREF = (0.004, 1.0)
PAD_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)
FINGER_FRICTION = (1.0, 5e-3, 1e-4)
# Reflected inertia of the finger drives (geared motors are much heavier than the links look):
# it keeps contacts and coupling constraints stiff for a given timestep.
SLIDE_ARMATURE = 0.1  # kg
HINGE_ARMATURE = 1e-3  # kg m^2

# Plausible size of a robot hand in metres; outside it the asset is most likely in millimetres.
MIN_GRIPPER_SIZE = 0.01
MAX_GRIPPER_SIZE = 1.0
MIN_FINGER_TRAVEL = 1e-3
MIN_ARC_RISE = 0.002  # m: revolute fingertips must visibly move along Z between open and half-open
DIGITS = 7  # stored numbers are rounded to 0.1 micrometre so gripper.json reads cleanly


def new_spec(name: str) -> mujoco.MjSpec:
    spec = mujoco.MjSpec()
    spec.modelname = name
    spec.compiler.autolimits = True
    spec.compiler.degree = False
    return spec


def set_collision(geom, pad: bool, group: int = 0) -> None:
    """Mark a geom as gripper collision geometry (pads get torsional friction)."""
    geom.contype = GRIPPER_CONTYPE
    geom.conaffinity = GRIPPER_CONAFFINITY
    geom.group = group
    geom.condim = PAD_CONDIM if pad else 3
    geom.friction = PAD_FRICTION if pad else FINGER_FRICTION
    if pad:
        geom.solref = PAD_SOLREF
        geom.solimp = PAD_SOLIMP


def add_mesh_geom(spec, body, name: str, vertices: np.ndarray, pad: bool, rgba, pos=(0, 0, 0), quat=(1, 0, 0, 0)):
    """A convex mesh geom from vertices (N, 3) given in the body frame (MuJoCo takes their hull)."""
    vertices = np.asarray(vertices, dtype=np.float64)
    spec.add_mesh(name=f"{name}_mesh", uservert=vertices.ravel().tolist())
    geom = body.add_geom(
        name=name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"{name}_mesh", pos=pos, quat=quat, rgba=rgba
    )
    set_collision(geom, pad)
    return geom


def add_box_geom(body, name: str, half_size, pad: bool, rgba, pos=(0, 0, 0), quat=(1, 0, 0, 0)):
    geom = body.add_geom(
        name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=list(half_size), pos=pos, quat=quat, rgba=rgba
    )
    set_collision(geom, pad)
    return geom


def prism_vertices(polygon_xy: np.ndarray, z0: float, z1: float) -> np.ndarray:
    """Vertices of a prism: a convex polygon (N, 2) in XY extruded from z0 to z1, (2N, 3)."""
    polygon_xy = np.asarray(polygon_xy, dtype=np.float64)
    n = len(polygon_xy)
    bottom = np.column_stack([polygon_xy, np.full(n, z0)])
    top = np.column_stack([polygon_xy, np.full(n, z1)])
    return np.concatenate([bottom, top])


def regular_polygon(radius: float, sides: int, phase: float = 0.0) -> np.ndarray:
    angle = phase + np.linspace(0, 2 * np.pi, sides, endpoint=False)
    return radius * np.stack([np.cos(angle), np.sin(angle)], -1)


def add_closing_actuator(
    spec, name: str, joint: str, q_open: float, q_closed: float, kp: float, force_limit: float
):
    """A general actuator with ctrl = s in [0, 1]: force = kp (q_open + s (q_closed - q_open) - q),
    clipped to +/- force_limit (N or N m). Damping comes from the joint."""
    act = spec.add_actuator(name=name, target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
    act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
    act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
    act.gainprm[0] = kp * (q_closed - q_open)
    act.biasprm[0] = kp * q_open
    act.biasprm[1] = -kp
    act.ctrlrange = [0.0, 1.0]
    act.ctrllimited = True
    act.forcerange = [-force_limit, force_limit]
    act.forcelimited = True
    return act


def couple_joints(spec, follower: str, leader: str, ratio: float, offset: float = 0.0):
    """Equality constraint follower = offset + ratio * leader (a real mechanical coupling)."""
    eq = spec.add_equality(type=mujoco.mjtEq.mjEQ_JOINT, name1=follower, name2=leader)
    eq.name = f"couple_{follower}"
    eq.data[:5] = [offset, ratio, 0.0, 0.0, 0.0]
    eq.solref = [0.004, 1.0]
    eq.solimp = [0.99, 0.999, 0.001, 0.5, 2.0]  # near-rigid: a linkage, not a spring
    return eq


def arc_rise(gripper: Gripper) -> float:
    """|Z shift| of the swept box between fully and half open, m (fingertips moving on arcs)."""
    return float(abs(gripper.half_box[1][2] - gripper.open_box[1][2]))


def _round(values) -> tuple[float, ...]:
    return tuple(float(round(float(v), DIGITS)) + 0.0 for v in np.ravel(values))  # no -0.0


def finalize(
    *,
    spec: mujoco.MjSpec | None = None,
    xml: str | None = None,
    assets: Mapping[str, bytes] | None = None,
    name: str,
    family: str,
    joints: Sequence[str],
    open: Sequence[float],
    closed: Sequence[float],
    pad_geoms: Sequence[str],
    pad_sides: Sequence[int] | None = None,
    symmetric: bool | None = None,
    seed: int | None = None,
    params: Mapping[str, Any] | None = None,
    source: str = "",
) -> Gripper:
    """Check a gripper model and compute its derived geometry (bbox, depth, stroke, swept volume).

    Everything is computed from the MJCF text as it will be saved, so a saved and reloaded gripper
    is identical. `pad_sides` defaults to the sign of each pad's X at s = 0.
    """
    if family not in FAMILIES_ALL:
        raise GripperError(f"unknown family {family!r}; expected one of {FAMILIES_ALL}")
    assets = dict(assets or {})
    if spec is not None:
        xml = spec.to_xml()
    try:
        model = mujoco.MjSpec.from_string(xml, assets=assets).compile()
    except Exception as err:  # MuJoCo raises plain ValueError with its compiler message
        raise GripperError(f"gripper {name!r}: MJCF does not compile: {err}") from err
    joints = tuple(joints)
    q_open, q_closed = np.asarray(open, dtype=np.float64), np.asarray(closed, dtype=np.float64)
    if not (len(joints) == len(q_open) == len(q_closed)) or not joints:
        raise GripperError(
            f"gripper {name!r}: joints, open and closed must have the same non-zero length "
            f"(got {len(joints)}, {len(q_open)}, {len(q_closed)})"
        )
    known = {model.joint(i).name for i in range(model.njnt)}
    unknown = [j for j in joints if j not in known]
    if unknown:
        raise GripperError(f"gripper {name!r}: no joint named {unknown} in the model (has {sorted(known)})")
    if not np.all(np.isfinite(q_open)) or not np.all(np.isfinite(q_closed)):
        raise GripperError(f"gripper {name!r}: open/closed joint values must be finite")
    if np.allclose(q_open, q_closed):
        raise GripperError(f"gripper {name!r}: open and closed joint values are equal: nothing closes")
    qpos_index = np.array([model.jnt_qposadr[model.joint(j).id] for j in joints])
    actuators = tuple(model.actuator(i).name for i in range(model.nu))
    if not actuators:
        raise GripperError(f"gripper {name!r}: the model has no actuator to close it")

    known_geoms = {model.geom(i).name for i in range(model.ngeom)}
    missing = [g for g in pad_geoms if g not in known_geoms]
    if missing or not pad_geoms:
        raise GripperError(f"gripper {name!r}: pad geoms {missing or '[]'} not in the model")
    pad_ids = np.array([model.geom(g).id for g in pad_geoms])

    d_open = geometry.forward(model, qpos_index, q_open)
    d_half = geometry.forward(model, qpos_index, 0.5 * (q_open + q_closed))
    d_closed = geometry.forward(model, qpos_index, q_closed)

    # size first: a model in millimetres fails every later check for the wrong reason
    bbox = geometry.geoms_aabb(model, d_open, range(model.ngeom))
    size = float(np.max(bbox[1] - bbox[0]))
    if size > MAX_GRIPPER_SIZE:
        raise GripperError(
            f"gripper {name!r} is {size:.3g} m across: far beyond a robot hand; is the asset in millimetres?"
        )
    if size < MIN_GRIPPER_SIZE:
        raise GripperError(f"gripper {name!r} is {size:.3g} m across: too small; is the asset scaled wrongly?")

    travel = np.linalg.norm(d_open.geom_xpos[pad_ids] - d_closed.geom_xpos[pad_ids], axis=1)
    if np.max(travel) < MIN_FINGER_TRAVEL:
        raise GripperError(
            f"gripper {name!r}: the fingers do not move when closing (pad travel {np.max(travel):.2e} m); "
            "check the joint names and the open/closed values"
        )
    if pad_sides is None:
        pad_sides = tuple(int(np.sign(x)) if abs(x) > 1e-9 else 0 for x in d_open.geom_xpos[pad_ids, 0])
    pad_sides = np.asarray(pad_sides, dtype=int)
    if set(pad_sides.tolist()) != {-1, 1}:
        raise GripperError(
            f"gripper {name!r}: pads must lie on both sides of the closing axis (+X and -X) when open; "
            f"sides {pad_sides.tolist()} (is the asset-to-base transform right?)"
        )


    finger_bodies = geometry.moving_bodies(model, qpos_index, q_open, q_closed)
    finger_geoms = [g for g in geometry.collision_geoms(model) if model.geom_bodyid[g] in finger_bodies]
    unnamed = [g for g in finger_geoms if not model.geom(g).name]
    if unnamed:
        raise GripperError(f"gripper {name!r}: {len(unnamed)} collision geoms on the fingers have no name")
    union = family == "revolute_3f"
    try:
        ext_open, ctr_open = geometry.swept_box(model, d_open, pad_ids, pad_sides, union, finger_geoms)
        ext_half, ctr_half = geometry.swept_box(model, d_half, pad_ids, pad_sides, union, finger_geoms)
    except GripperError as err:
        raise GripperError(f"gripper {name!r}: swept volume: {err}") from err
    depth = float(geometry.geoms_aabb(model, d_open, finger_geoms or pad_ids)[1, 2])
    if depth <= 0:
        raise GripperError(f"gripper {name!r}: fingertips are not along +Z of the base (depth {depth:.3g} m)")
    if symmetric is None:
        symmetric = family in ("parallel_2f", "revolute_2f")

    return Gripper(
        name=name,
        family=family,
        xml=xml,
        assets=assets,
        joints=joints,
        open=_round(q_open),
        closed=_round(q_closed),
        actuators=actuators,
        finger_bodies=tuple(model.body(b).name for b in finger_bodies),
        finger_geoms=tuple(model.geom(g).name for g in finger_geoms),
        pad_geoms=tuple(pad_geoms),
        pad_sides=tuple(int(s) for s in pad_sides),
        stroke=_round(ext_open[0])[0],
        depth=_round(depth)[0],
        bbox=(_round(bbox[0]), _round(bbox[1])),
        swept_volume=_round(np.concatenate([ext_open, ctr_open, ext_half, ctr_half])),
        symmetric=bool(symmetric),
        seed=seed,
        params=dict(params or {}),
        source=source,
    )
