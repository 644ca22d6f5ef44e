"""Import real grippers from URDF or MJCF files into procgrip `Gripper`s.

The pipeline, the same for every source:
1. Load the asset into a "child" `MjSpec` whose mesh files live in an in-memory assets dict:
   - URDF: parse and validate with yourdfpy (`package://` resolved against the URDF's folder), cut
     the subtree below `config.root` out with lxml, flatten the mesh files into the assets dict and
     let MuJoCo's URDF compiler build the spec (mimic joints become joint equality constraints);
     (multi-object OBJ files are split into one mesh per object: MuJoCo reads only the first);
   - MJCF: read the file, collect its mesh files into the assets dict (textures are dropped: they
     are visual only), `MjSpec.from_string`.
2. Attach the gripper's root body under a new spec's `base` body (`build.new_spec`) through a
   frame carrying the asset -> base transform. `attach_body` needs a name prefix (an empty one
   writes an unreadable default class); it is stripped again from the MJCF text, so the final
   model keeps the asset's own names.
3. Apply procgrip's conventions: collision geoms contype 2 / conaffinity 1 in group 3 (no
   self-collision; pads get torsional friction), visual geoms group 1 and contype = conaffinity = 0,
   cylinders as 16-sided mesh prisms (MJX has no cylinder-box / cylinder-mesh collision),
   non-convex collision meshes (closed, volume < `convex_threshold` x hull volume) replaced by
   their CoACD convex parts (`decompose.py`, cached on disk), collision meshes capped at
   `hull_vertices` hull vertices, one contact model (MuJoCo's default solref /
   solimp, no margin), the asset's actuators / sensors / sites / keyframes dropped (their control
   conventions conflict with ctrl = s) and one closing actuator per `config.actuated` joint added,
   couplings as joint equality constraints (the asset's, else `config.couplings`).
4. `build.finalize` measures the swept volume from the geometry and validates the gripper.
"""

from __future__ import annotations

import importlib.util
import os
import re
import warnings
from pathlib import Path
from typing import Callable, Mapping

import mujoco
import numpy as np
from lxml import etree

from procgrip._src import build, decompose
from procgrip._src.errors import GripperError
from procgrip._src.gripper import Gripper
from procgrip._src.real.config import RealGripperConfig
from procgrip._src.sim import check_closing

PREFIX = "procgrip_asset__"  # attach prefix, stripped from the MJCF text afterwards
INSTALL_HINT = "install the gripper asset packages with `pip install -e .[grippers]`"
PRISM_SIDES = 16  # a cylinder becomes a 16-sided prism: 32 vertices, caps under MJX's 20-vertex face limit
JOINT_TYPES = (mujoco.mjtJoint.mjJNT_SLIDE, mujoco.mjtJoint.mjJNT_HINGE)
COUPLING_TOL = 1e-6


# ---- locating package files ---------------------------------------------------------------------
def package_dir(package: str) -> Path:
    """The folder of an installed package, found without importing it (robosuite's import is slow
    and noisy). Raises GripperError with the pip extra to install when it is missing."""
    try:
        spec = importlib.util.find_spec(package)
    except (ImportError, ValueError):
        spec = None
    if spec is None:
        raise GripperError(f"the asset package {package!r} is not installed; {INSTALL_HINT}")
    if spec.submodule_search_locations:
        return Path(list(spec.submodule_search_locations)[0])
    return Path(spec.origin).parent


def package_file(package: str, relative: str) -> Path:
    path = package_dir(package) / relative
    if not path.is_file():
        raise GripperError(f"{package} has no file {relative!r} (looked at {path}); {INSTALL_HINT}")
    return path


# ---- small helpers ------------------------------------------------------------------------------
def _flat_name(relative: str, taken: set[str]) -> str:
    """A unique flat file name for a mesh path: folders joined by '_', 'meshes' folders dropped,
    extension lower-cased (MuJoCo picks the decoder from it: '.STL' is not recognised)."""
    parts = [p for p in Path(relative).parts if p not in ("meshes", "..", ".", "/")]
    stem, ext = os.path.splitext("_".join(parts) or "mesh")
    stem = re.sub(r"[^A-Za-z0-9_.-]", "_", stem)
    name, k = f"{stem}{ext.lower()}", 1
    while name in taken:
        name, k = f"{stem}_{k}{ext.lower()}", k + 1
    taken.add(name)
    return name


def split_obj(data: bytes) -> list[bytes]:
    """The objects (`o` / `g` sections) of an OBJ file as separate OBJ files holding only the
    vertices their faces use (positions only; MuJoCo ignores materials). One part: `[data]`."""
    lines = data.decode("utf-8", errors="replace").splitlines()
    vertices, parts, current = [], [], []
    for line in lines:
        head = line.split(maxsplit=1)[0] if line.strip() else ""
        if head == "v":
            vertices.append(line)
        elif head in ("o", "g"):
            if current:
                parts.append(current)
            current = []
        elif head == "f":
            index = [int(tok.split("/")[0]) for tok in line.split()[1:]]
            current.append([i - 1 if i > 0 else len(vertices) + i for i in index])  # 0-based
        # vt / vn / usemtl / s / mtllib are dropped in split parts
    if current:
        parts.append(current)
    if len(parts) <= 1:
        return [data]
    out = []
    for faces in parts:
        used = sorted({i for face in faces for i in face})
        remap = {old: new + 1 for new, old in enumerate(used)}
        text = [vertices[i] for i in used]
        text += ["f " + " ".join(str(remap[i]) for i in face) for face in faces]
        out.append(("\n".join(text) + "\n").encode())
    return out


def _spec_from_string(xml: str, assets: Mapping[str, bytes], what: str) -> mujoco.MjSpec:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # obj texture-coordinate notes on visual meshes
            return mujoco.MjSpec.from_string(xml, assets=dict(assets))
    except Exception as err:  # MuJoCo raises ValueError with its parser message
        raise GripperError(f"{what}: MuJoCo cannot read it: {err}") from err


def _compile(spec: mujoco.MjSpec, what: str) -> mujoco.MjModel:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return spec.compile()
    except Exception as err:
        raise GripperError(f"{what}: the model does not compile: {err}") from err


def _joint_names(spec: mujoco.MjSpec) -> list[str]:
    return [j.name for j in spec.joints if j.type in JOINT_TYPES]


def _check_joints(config: RealGripperConfig, available: list[str], what: str) -> None:
    unknown = [j for j in config.open if j not in available]
    if unknown:
        raise GripperError(f"{what}: no joint named {unknown} in the gripper; it has {sorted(available)}")
    for joint, value in config.open.items():
        if abs(value - config.closed[joint]) > 1e-12:
            break
    else:
        raise GripperError(f"{what}: open and closed joint values are equal for every joint: nothing closes")


# ---- URDF -----------------------------------------------------------------------------------------
def _urdf_filename_handler(urdf_dir: Path) -> Callable[[str], str]:
    """Resolve mesh paths as pybullet does: `package://` and relative paths against the URDF's
    folder, then (ROS layout) against its parent folders."""

    def handler(fname: str) -> str:
        name = fname
        for scheme in ("package://", "file://"):
            if name.startswith(scheme):
                name = name[len(scheme) :]
        if os.path.isabs(name):
            return name
        for base in (urdf_dir, *urdf_dir.parents[:2]):
            candidate = base / name
            if candidate.is_file():
                return str(candidate)
        return str(urdf_dir / name)

    return handler


def _subtree_links(joints: list[tuple[str, str, str]], root: str) -> set[str]:
    """Links below `root` (inclusive) given (name, parent, child) joints."""
    links, frontier = {root}, [root]
    while frontier:
        parent = frontier.pop()
        for _, p, child in joints:
            if p == parent and child not in links:
                links.add(child)
                frontier.append(child)
    return links


def parse_urdf(source, what, filename_handler=None):
    """A yourdfpy URDF (kinematics only: no meshes loaded) from a path or file object; a URDF that
    does not parse raises GripperError naming `what` and the parser's complaint."""
    import yourdfpy  # imported here: only the URDF paths need it

    try:
        return yourdfpy.URDF.load(
            source,
            build_scene_graph=False,
            build_collision_scene_graph=False,
            load_meshes=False,
            load_collision_meshes=False,
            filename_handler=filename_handler,
        )
    except Exception as err:
        raise GripperError(f"URDF {what} does not parse: {type(err).__name__}: {err}") from err


def _load_urdf(
    path: Path, config: RealGripperConfig, check_joints: bool = True
) -> tuple[mujoco.MjSpec, dict[str, bytes], str]:
    if not path.is_file():
        raise GripperError(f"URDF file {path} does not exist")
    handler = _urdf_filename_handler(path.parent)
    urdf = parse_urdf(str(path), path, handler)
    if urdf is None or urdf.robot is None:
        raise GripperError(f"URDF {path} does not parse: no <robot> element")
    if not urdf.validate():
        problems = "; ".join(str(e) for e in urdf._errors) or "unknown problem"
        raise GripperError(f"URDF {path} is not valid: {problems}")

    joints = [(j.name, j.parent, j.child) for j in urdf.robot.joints]
    child_links = {c for _, _, c in joints}
    roots = [link for link in urdf.link_map if link not in child_links]
    root = config.root or (roots[0] if roots else None)
    if root not in urdf.link_map:
        raise GripperError(
            f"URDF {path}: no link named {root!r} to cut the gripper at; links: {sorted(urdf.link_map)}"
        )
    links = _subtree_links(joints, root)
    movable = sorted(j.name for j in urdf.robot.joints if j.parent in links and j.type != "fixed")
    if check_joints:
        _check_joints(config, movable, f"URDF {path} (below link {root!r})")

    # Cut the subtree out of the XML itself, so the MuJoCo compiler sees exactly the gripper.
    try:
        tree = etree.parse(str(path), etree.XMLParser(remove_comments=True, recover=True))
    except (etree.XMLSyntaxError, OSError) as err:
        raise GripperError(f"URDF {path} does not parse: {err}") from err
    robot = tree.getroot()
    for element in list(robot):
        tag = element.tag if isinstance(element.tag, str) else ""
        parent = element.find("parent") if tag == "joint" else None
        keep = (
            (tag == "link" and element.get("name") in links)
            or (parent is not None and parent.get("link") in links)
            or tag == "material"
        )
        if not keep:
            robot.remove(element)

    # Name every visual/collision element (MuJoCo names the geoms after them), flatten the mesh
    # files into the assets dict, and split multi-object OBJ files into one mesh per object:
    # MuJoCo's OBJ decoder reads only the first object of a file (the Franka finger's rubber pad is
    # the second object of visual/finger.obj, and hand.obj has five).
    assets: dict[str, bytes] = {}
    taken: set[str] = set()
    by_file: dict[str, list[str]] = {}
    for link in robot.iter("link"):
        for kind in ("visual", "collision"):
            for k, element in enumerate(link.findall(kind)):
                if not element.get("name"):
                    element.set("name", f"{link.get('name')}_{kind}" + (f"_{k}" if k else ""))
                mesh = element.find("geometry/mesh")
                if mesh is None:
                    continue
                original = mesh.get("filename", "")
                resolved = Path(handler(original))
                if not resolved.is_file():
                    raise GripperError(
                        f"URDF {path}: mesh file {original!r} not found (looked at {resolved})"
                    )
                key = str(resolved.resolve())
                if key not in by_file:
                    try:
                        relative = str(resolved.resolve().relative_to(path.parent.resolve()))
                    except ValueError:
                        relative = resolved.name
                    data = resolved.read_bytes()
                    parts = split_obj(data) if resolved.suffix.lower() == ".obj" else [data]
                    stem, ext = os.path.splitext(relative)
                    names = []
                    for i, part in enumerate(parts):
                        part_path = f"{stem}_part{i}{ext}" if len(parts) > 1 else relative
                        names.append(_flat_name(part_path, taken))
                        assets[names[-1]] = part
                    by_file[key] = names
                names = by_file[key]
                mesh.set("filename", names[0])
                last = element
                for i, name in enumerate(names[1:], start=1):
                    copy = etree.fromstring(etree.tostring(element))
                    copy.tail = None
                    copy.set("name", f"{element.get('name')}_part{i}")
                    copy.find("geometry/mesh").set("filename", name)
                    last.addnext(copy)
                    last = copy
                if len(names) > 1:
                    element.set("name", f"{element.get('name')}_part0")

    for old in robot.findall("mujoco"):
        robot.remove(old)
    extension = etree.SubElement(robot, "mujoco")
    etree.SubElement(
        extension,
        "compiler",
        discardvisual="false",  # keep visual geoms (group 1, no contacts)
        fusestatic="false",  # keep the links as bodies: pads are selected by link name
        strippath="false",
        balanceinertia="true",  # URDF inertias often violate the triangle inequality
    )
    xml = etree.tostring(robot, encoding="unicode")
    spec = _spec_from_string(xml, assets, f"URDF {path}")
    return spec, assets, root


def import_urdf(path: str | os.PathLike, config: RealGripperConfig, source: str | None = None) -> Gripper:
    """Import a gripper from a URDF file (optionally the subtree below `config.root` of an arm)."""
    path = Path(path)
    spec, assets, root = _load_urdf(path, config)
    return assemble(spec, assets, root, config, what=f"URDF {path}", source=source or str(path))


# ---- MJCF -----------------------------------------------------------------------------------------
def _load_mjcf(path: Path, config: RealGripperConfig) -> tuple[mujoco.MjSpec, dict[str, bytes]]:
    if not path.is_file():
        raise GripperError(f"MJCF file {path} does not exist")
    try:
        tree = etree.parse(str(path), etree.XMLParser(remove_comments=True))
    except (etree.XMLSyntaxError, OSError) as err:
        raise GripperError(f"MJCF {path} does not parse: {err}") from err
    root = tree.getroot()
    if root.tag != "mujoco":
        raise GripperError(f"MJCF {path}: the root element is <{root.tag}>, not <mujoco>")
    if root.find(".//include") is not None:
        raise GripperError(f"MJCF {path}: <include> is not supported; pass the flattened file")

    compiler = root.find("compiler")
    attrs = compiler.attrib if compiler is not None else {}
    mesh_dir = path.parent / attrs.get("meshdir", attrs.get("assetdir", ""))
    if compiler is not None:
        for key in ("assetdir", "meshdir", "texturedir"):
            compiler.attrib.pop(key, None)

    meshes = [m for m in root.iter("mesh") if m.get("file") and m.getparent().tag == "asset"]
    if config.drop_duplicate_meshes:
        groups: dict[str, list] = {}
        for mesh in meshes:
            groups.setdefault(mesh.get("name") or Path(mesh.get("file")).stem, []).append(mesh)
        for group in groups.values():
            keep = next((m for m in group if (mesh_dir / m.get("file")).is_file()), group[0])
            for mesh in group:
                if mesh is not keep:
                    mesh.getparent().remove(mesh)
        meshes = [m for m in meshes if m.getparent() is not None]
    # Textures are visual only and not carried into the gripper folder: drop them.
    for texture in list(root.iter("texture")):
        texture.getparent().remove(texture)
    for material in root.iter("material"):
        material.attrib.pop("texture", None)

    assets: dict[str, bytes] = {}
    taken: set[str] = set()
    for mesh in meshes:
        original = mesh.get("file")
        resolved = mesh_dir / original
        if not resolved.is_file():
            raise GripperError(f"MJCF {path}: mesh file {original!r} not found (looked at {resolved})")
        if not mesh.get("name"):
            mesh.set("name", Path(original).stem)  # MuJoCo's default name, made explicit
        flat = _flat_name(original, taken)
        assets[flat] = resolved.read_bytes()
        mesh.set("file", flat)
    xml = etree.tostring(root, encoding="unicode")
    spec = _spec_from_string(xml, assets, f"MJCF {path}")
    if config.angle is not None:
        spec.compiler.degree = config.angle == "degree"
    return spec, assets


def _mjcf_root(spec: mujoco.MjSpec, root: str | None, path: Path) -> str:
    """`root`, or the first body of the worldbody; GripperError naming the bodies if there is none."""
    first = spec.worldbody.first_body()
    root = root or (first.name if first else None)
    if root is None or spec.body(root) is None:
        bodies = sorted(b.name for b in spec.bodies if b.name and b.name != "world")
        raise GripperError(f"MJCF {path}: no body named {root!r} to cut the gripper at; bodies: {bodies}")
    return root


def import_mjcf(path: str | os.PathLike, config: RealGripperConfig, source: str | None = None) -> Gripper:
    """Import a gripper from an MJCF file (optionally the subtree below body `config.root`)."""
    path = Path(path)
    spec, assets = _load_mjcf(path, config)
    root = _mjcf_root(spec, config.root, path)
    return assemble(spec, assets, root, config, what=f"MJCF {path}", source=source or str(path))


# ---- the shared assembly --------------------------------------------------------------------------
def _name_geoms(child: mujoco.MjSpec) -> None:
    """Give unnamed geoms `<body>_visual[_k]` / `<body>_collision[_k]` names (URDF geoms have none)."""
    used = {g.name for g in child.geoms if g.name}
    for body in child.bodies:
        counts = {"visual": 0, "collision": 0}
        for geom in body.geoms:
            if geom.name:
                continue
            kind = "visual" if geom.contype == 0 and geom.conaffinity == 0 else "collision"
            k = counts[kind]
            counts[kind] += 1
            name = f"{body.name}_{kind}" + (f"_{k}" if k else "")
            while name in used:
                k += 1
                name = f"{body.name}_{kind}_{k}"
            used.add(name)
            geom.name = name


def _subtree(body) -> list:
    out, stack = [], [body]
    while stack:
        b = stack.pop()
        out.append(b)
        stack.extend(b.bodies)
    return out


def _attach(child: mujoco.MjSpec, root: str, config: RealGripperConfig, assets: dict[str, bytes], what: str):
    """New spec: `base` -> frame(pos, quat) -> the child's `root` subtree, names unprefixed."""
    root_body = child.body(root)
    names = {b.name for b in _subtree(root_body)}
    if "base" in names:
        raise GripperError(f"{what}: the asset has a body named 'base', which procgrip reserves for its root")
    spec = build.new_spec(config.name)
    spec.assets = dict(assets)  # to_xml compiles, and needs the mesh files
    base = spec.worldbody.add_body(name="base")
    frame = base.add_frame(pos=list(config.pos), quat=list(config.quat))
    try:
        frame.attach_body(root_body, PREFIX, "")
    except Exception as err:
        raise GripperError(f"{what}: cannot attach body {root!r}: {err}") from err
    # The asset's control and sensing is replaced by procgrip's (ctrl = s for every actuator).
    for group in (spec.actuators, spec.sensors, spec.sites, spec.keys):
        for element in list(group):
            spec.delete(element)
    if config.remove_tendons:
        for tendon in list(spec.tendons):
            spec.delete(tendon)
    child_main = spec.find_default(PREFIX + "main")
    if child_main is not None:
        child_main.name = PREFIX + "asset"  # unprefixed it would clash with the new spec's "main"
    xml = spec.to_xml().replace(f'"{PREFIX}', '"')
    if PREFIX in xml:
        raise GripperError(f"{what}: could not strip the attach prefix from the MJCF (unusual names?)")
    return _spec_from_string(xml, assets, what)


def _prism_mesh(spec: mujoco.MjSpec, geom) -> None:
    """Turn a cylinder geom into a convex 16-sided prism mesh of the same radius and half-length."""
    radius, half = float(geom.size[0]), float(geom.size[1])
    polygon = build.regular_polygon(radius, PRISM_SIDES, np.pi / PRISM_SIDES)
    vertices = build.prism_vertices(polygon, -half, half)
    name = f"{geom.name}_prism"
    spec.add_mesh(name=name, uservert=vertices.ravel().tolist())
    geom.type = mujoco.mjtGeom.mjGEOM_MESH
    geom.meshname = name


def _joint_couplings(spec: mujoco.MjSpec) -> dict[str, tuple[str, np.ndarray]]:
    """follower -> (leader, polycoef) of the asset's joint equality constraints. Linear ones are
    re-made with `build.couple_joints`, so that every coupling is the same near-rigid linkage (URDF
    mimics come with MuJoCo's soft default constraint parameters)."""
    out = {}
    for eq in list(spec.equalities):
        if eq.type == mujoco.mjtEq.mjEQ_JOINT and eq.name2:
            coef = np.array(eq.data[:5], dtype=np.float64)
            out[eq.name1] = (eq.name2, coef)
            if np.all(coef[2:] == 0) and eq.active:
                follower, leader = eq.name1, eq.name2
                spec.delete(eq)
                build.couple_joints(spec, follower, leader, float(coef[1]), float(coef[0]))
    return out


def _poly(coef: np.ndarray, x: float) -> float:
    return float(sum(c * x**k for k, c in enumerate(coef)))


def _trajectory(spec, config: RealGripperConfig, what: str):
    """Joints, open and closed values: the config's, completed and checked through the couplings."""
    available = _joint_names(spec)
    _check_joints(config, available, what)
    couplings = _joint_couplings(spec)
    for coupling in config.couplings:
        # (follower, leader, ratio) or (follower, leader, ratio, offset): follower = offset + ratio * leader
        if len(coupling) not in (3, 4):
            raise GripperError(
                f"{what}: a coupling is (follower, leader, ratio[, offset]), got {tuple(coupling)!r}"
            )
        follower, leader, ratio = coupling[:3]
        offset = float(coupling[3]) if len(coupling) == 4 else 0.0
        for j in (follower, leader):
            if j not in available:
                raise GripperError(f"{what}: coupling names no joint {j!r}; joints: {sorted(available)}")
        if follower not in couplings:
            build.couple_joints(spec, follower, leader, float(ratio), offset)
            couplings[follower] = (leader, np.array([offset, float(ratio), 0.0, 0.0, 0.0]))
    q_open, q_closed = dict(config.open), dict(config.closed)
    for _ in range(len(couplings) + 1):  # followers of followers
        for follower, (leader, coef) in couplings.items():
            if leader in q_open:
                o, c = _poly(coef, q_open[leader]), _poly(coef, q_closed[leader])
                if follower not in q_open:
                    q_open[follower], q_closed[follower] = o, c
                elif abs(q_open[follower] - o) > COUPLING_TOL or abs(q_closed[follower] - c) > COUPLING_TOL:
                    raise GripperError(
                        f"{what}: joint {follower!r} is coupled to {leader!r} (polycoef {coef.tolist()}), "
                        f"so it should go from {o:.6g} to {c:.6g}, but the config says "
                        f"{q_open[follower]:.6g} to {q_closed[follower]:.6g}"
                    )
    loose = [j for j in available if j not in q_open]
    if loose:
        raise GripperError(
            f"{what}: joints {loose} are neither in the closing trajectory nor coupled to it; list them in "
            "open/closed or add a coupling"
        )
    for j in available:
        joint = spec.joint(j)
        lo, hi = joint.range
        limited = joint.limited == mujoco.mjtLimited.mjLIMITED_TRUE or (
            joint.limited == mujoco.mjtLimited.mjLIMITED_AUTO and spec.compiler.autolimits and hi > lo
        )
        for label, value in (("open", q_open[j]), ("closed", q_closed[j])):
            if limited and not (lo - 1e-6 <= value <= hi + 1e-6):
                raise GripperError(
                    f"{what}: {label} value {value:.6g} of joint {j!r} is outside its range "
                    f"[{lo:.6g}, {hi:.6g}]"
                )
    joints = list(config.open) + [j for j in available if j not in config.open]
    return joints, [q_open[j] for j in joints], [q_closed[j] for j in joints], couplings


def _collision_conventions(geom, pad: bool) -> None:
    """One contact model for every gripper: MuJoCo's default solver parameters (set_collision then
    stiffens the pads), no margin (MJX supports none on meshes); procgrip's contact bits and group."""
    geom.solref, geom.solimp = [0.02, 1.0], [0.9, 0.95, 0.001, 0.5, 2.0]
    geom.margin, geom.gap, geom.priority, geom.solmix = 0.0, 0.0, 0, 1.0
    build.set_collision(geom, pad=pad, group=build.COLLISION_GROUP)


# geom attributes a convex part inherits from the geom it replaces (contact ones are then re-set by
# `_collision_conventions`; mass is shared out by part volume)
_GEOM_COPY = (
    "pos", "quat", "rgba", "material", "group", "contype", "conaffinity", "condim", "friction",
    "solref", "solimp", "solmix", "margin", "gap", "priority", "density", "typeinertia",
    "fluid_ellipsoid", "fluid_coefs", "fitscale",
)  # fmt: skip
_ORIENTATION_COPY = ("type", "axisangle", "xyaxes", "zaxis", "euler")


def _part_meshes(spec, mesh, files, config, part_files, new_files, what) -> list[tuple[str, float]]:
    """(part mesh name, volume share) of a collision mesh's convex parts, added to the spec; [] when
    the mesh is convex enough or not a closed volume. Part files are made once per mesh file and
    written in the file's own coordinates; the part meshes copy the mesh's scale, refpos, refquat
    and inertia mode, so MuJoCo maps them exactly as it maps the original (it recentres every mesh
    on its own and shifts the geom frame to match, so the geom pose needs no change)."""
    ext = Path(mesh.file).suffix
    data = files[mesh.file]
    ratio = decompose.convexity(data, ext)
    if ratio is None or ratio >= config.convex_threshold:
        return []
    if mesh.file not in part_files:
        parts = decompose.convex_parts(data, ext, config.hull_vertices, config.convex_parts)
        stem = mesh.file[: -len(ext)] if ext else mesh.file
        entries = []
        for k, (vertices, faces) in enumerate(parts):
            name = f"{stem}_cvx{k}.stl"
            if name in files or name in new_files:
                raise GripperError(f"{what}: convex part file {name!r} clashes with a mesh file of the asset")
            new_files[name] = decompose.stl_bytes(vertices, faces)
            tri = vertices[faces]
            volume = abs(float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum())) / 6
            entries.append((name, volume))
        part_files[mesh.file] = entries
    entries = part_files[mesh.file]
    total = sum(v for _, v in entries) or 1.0
    out = []
    for k, (file, volume) in enumerate(entries):
        name = f"{mesh.name}_cvx{k}"
        if spec.mesh(name) is not None:
            raise GripperError(f"{what}: convex part mesh {name!r} clashes with a mesh of the asset")
        part = spec.add_mesh(name=name, file=file)
        part.scale, part.refpos, part.refquat = list(mesh.scale), list(mesh.refpos), list(mesh.refquat)
        part.inertia = mesh.inertia
        out.append((name, volume / total))
    return out


def _replace_by_parts(geom, parts: list[tuple[str, float]], pad_names: set[str], taken: set[str], what: str):
    """Swap a collision mesh geom for one geom per convex part mesh: same body, frame, pose, class,
    material and contact settings (pads stay pads), names `<geom>_cvx<k>`."""
    body, pad = geom.parent, geom.name in pad_names
    names = []
    for k, (mesh_name, share) in enumerate(parts):
        name = f"{geom.name}_cvx{k}"
        if name in taken:
            raise GripperError(f"{what}: convex part geom {name!r} clashes with a geom of the asset")
        part = body.add_geom(default=geom.classname, name=name)
        for attr in _GEOM_COPY:
            setattr(part, attr, getattr(geom, attr))
        for attr in _ORIENTATION_COPY:
            setattr(part.alt, attr, getattr(geom.alt, attr))
        if geom.frame is not None:
            part.set_frame(geom.frame)
        if not np.isnan(geom.mass):  # an explicit mass is shared out by volume
            part.mass = geom.mass * share
        part.type, part.meshname = mujoco.mjtGeom.mjGEOM_MESH, mesh_name
        _collision_conventions(part, pad=pad)
        names.append(name)
        taken.add(name)
    if pad:
        pad_names.discard(geom.name)
        pad_names.update(names)
    return names


def _convex_decomposition(spec, files, config, pad_names: set[str], what: str):
    """Replace every collision mesh geom whose mesh file is a closed volume with volume / hull
    volume below `config.convex_threshold` by its CoACD convex parts (see decompose.py). Returns
    the new mesh files {meshes/<stem>_cvx<k>.stl: bytes} and {geom: number of parts}."""
    if not config.convex_threshold:
        return {}, {}
    meshes = {m.name: m for m in spec.meshes}
    part_files: dict[str, list[tuple[str, float]]] = {}
    new_files: dict[str, bytes] = {}
    by_mesh: dict[str, list[tuple[str, float]]] = {}
    taken = {g.name for g in spec.geoms}
    decomposed = {}
    collision = [
        g for g in spec.geoms
        if (g.contype or g.conaffinity) and g.type == mujoco.mjtGeom.mjGEOM_MESH
    ]  # fmt: skip
    for geom in collision:
        mesh = meshes.get(geom.meshname)
        if mesh is None or not mesh.file or mesh.file not in files:
            continue  # inline vertices (cylinder prisms): convex by construction
        if mesh.name not in by_mesh:
            by_mesh[mesh.name] = _part_meshes(spec, mesh, files, config, part_files, new_files, what)
        if by_mesh[mesh.name]:
            decomposed[geom.name] = len(_replace_by_parts(geom, by_mesh[mesh.name], pad_names, taken, what))
            spec.delete(geom)
    return new_files, decomposed


def _params(config: RealGripperConfig, decomposed: Mapping[str, int]) -> dict:
    """The gripper's `params`: the config, plus how its non-convex collision meshes were split."""
    params = config.summary()
    if decomposed:
        params["decomposed"] = dict(sorted(decomposed.items()))  # geom -> number of convex parts
        params["coacd"] = decompose.coacd_params(config.hull_vertices, config.convex_parts)
    return params


def assemble(
    child: mujoco.MjSpec,
    assets: dict[str, bytes],
    root: str,
    config: RealGripperConfig,
    what: str,
    source: str,
) -> Gripper:
    """Turn a loaded asset spec (mesh files in `assets`, flat names) into a checked `Gripper`."""
    if child.body(root) is None:
        raise GripperError(f"{what}: no body named {root!r}")
    _name_geoms(child)
    # Meshes are stored under meshes/ in the gripper folder.
    child.meshdir = ""
    used_files = set()
    for mesh in child.meshes:
        if mesh.file:
            used_files.add(mesh.file)
            mesh.file = f"meshes/{mesh.file}"
        if config.mesh_scale != 1.0:
            mesh.scale = [float(s) * config.mesh_scale for s in mesh.scale]
    files = {f"meshes/{name}": data for name, data in assets.items() if name in used_files}
    spec = _attach(child, root, config, files, what)

    # ---- geoms: our collision/visual conventions -------------------------------------------------
    for visual_name, copy_name in config.pad_from_visual.items():
        visual = spec.geom(visual_name)
        if visual is None or visual.contype or visual.conaffinity:
            visuals = sorted(g.name for g in spec.geoms if not (g.contype or g.conaffinity))
            raise GripperError(
                f"{what}: pad_from_visual names no visual geom {visual_name!r}; visual geoms: {visuals}"
            )
        body = next(b for b in spec.bodies if any(g.name == visual_name for g in b.geoms))
        copy = body.add_geom(
            name=copy_name, type=visual.type, size=visual.size, pos=visual.pos, quat=visual.quat,
            meshname=visual.meshname, rgba=visual.rgba,
        )
        copy.contype, copy.conaffinity = 1, 1  # made collision geometry just below
    pad_names = set(config.pad_geoms)
    for body_name in config.pad_bodies:
        body = spec.body(body_name)
        if body is None:
            bodies = sorted(b.name for b in spec.bodies if b.name != "world")
            raise GripperError(f"{what}: pad body {body_name!r} is not in the gripper; bodies: {bodies}")
        pad_names |= {g.name for g in body.geoms if g.contype or g.conaffinity}
    collision_names = set()
    for geom in spec.geoms:
        if geom.contype == 0 and geom.conaffinity == 0:
            geom.group = build.VISUAL_GROUP
            continue
        collision_names.add(geom.name)
        if geom.type == mujoco.mjtGeom.mjGEOM_CYLINDER:
            _prism_mesh(spec, geom)
        _collision_conventions(geom, pad=geom.name in pad_names)
    bad_pads = sorted(pad_names - collision_names)
    if bad_pads or not pad_names:
        raise GripperError(
            f"{what}: pad geoms {bad_pads or '[] (no pad_bodies / pad_geoms)'} are not collision geoms "
            f"of the gripper; collision geoms: {sorted(collision_names)}"
        )
    # Non-convex collision meshes -> convex parts (MuJoCo would collide their hulls).
    part_files, decomposed = _convex_decomposition(spec, files, config, pad_names, what)
    if part_files:
        files.update(part_files)
        spec.assets = {**spec.assets, **part_files}  # to_xml compiles, and needs the part files
    collision_meshes = {
        g.meshname
        for g in spec.geoms
        if g.type == mujoco.mjtGeom.mjGEOM_MESH and (g.contype or g.conaffinity)
    }
    used_meshes = {g.meshname for g in spec.geoms if g.type == mujoco.mjtGeom.mjGEOM_MESH}
    for mesh in list(spec.meshes):
        if mesh.name not in used_meshes:
            spec.delete(mesh)
        elif mesh.name in collision_meshes:
            mesh.maxhullvert = config.hull_vertices
    files = {f: files[f] for f in sorted({m.file for m in spec.meshes if m.file})}

    # ---- joints, couplings, actuators -------------------------------------------------------------
    joints, q_open, q_closed, couplings = _trajectory(spec, config, what)
    for j in joints:
        joint = spec.joint(j)
        actuated = j in config.actuated
        damping = config.damping if actuated else config.follower_damping
        if damping is not None:
            joint.damping = [float(damping), 0.0, 0.0]  # (linear, and two polynomial terms)
        if config.armature is not None:
            joint.armature = float(config.armature)
        else:  # procgrip's reflected drive inertia, as the procedural families use
            slide = joint.type == mujoco.mjtJoint.mjJNT_SLIDE
            joint.armature = build.SLIDE_ARMATURE if slide else build.HINGE_ARMATURE
        # The closing actuator's force limit is the hand's force: drop joint-level actuator force
        # clips (MuJoCo turns a URDF <limit effort> into one, 20 N on the Panda fingers).
        joint.actfrclimited = mujoco.mjtLimited.mjLIMITED_FALSE
    for j in config.actuated:
        if j in couplings:
            raise GripperError(f"{what}: actuated joint {j!r} is also coupled to {couplings[j][0]!r}")
        name = "close" if len(config.actuated) == 1 else f"close_{j}"
        build.add_closing_actuator(
            spec, name, j, config.open[j], config.closed[j], config.kp, config.force_limit
        )

    try:
        gripper = build.finalize(
            spec=spec,
            assets=files,
            name=config.name,
            family=config.family,
            joints=joints,
            open=q_open,
            closed=q_closed,
            pad_geoms=sorted(pad_names),
            symmetric=config.family in ("parallel_2f", "revolute_2f"),  # a half turn about Z: the same hand
            params=_params(config, decomposed),
            source=source,
        )
        check_closing(gripper)
    except GripperError as err:
        hint = " (for an asset in millimetres set mesh_scale=0.001 in its config)" if "millimetres" in str(err) else ""
        raise GripperError(f"{what}: {err}{hint}") from err
    return gripper
