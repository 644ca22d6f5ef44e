"""A Schunk WSG-50 assembled from pybullet_data's gripper/ files.

pybullet_data ships the WSG-50 only as SDF worlds (which neither yourdfpy nor MuJoCo read) and two
finger URDFs without joints. This module builds the hand with MjSpec from the same pieces, laid
out as in `gripper/wsg50_one_motor_gripper_new.sdf` (the prismatic-jaw variant):
- base: `meshes/WSG50_110.stl` (146 x 50 x 72.5 mm, in metres), collision and visual;
- per jaw: the guide (`GUIDE_WSG50_110.stl`, millimetres, visual only), the finger mount flange
  (`WSG-FMF.stl`, millimetres, collision and visual: it bridges the base and the finger) and the
  finger of `wsg50_one_motor_gripper_{left,right}_finger.urdf`: its 20 x 20 x 150 mm collision box
  (the pad) and its visual mesh `l_gripper_tip_scaled.stl`, with the URDF's origins;
- two prismatic jaws on a shared axis with the real WSG-50 stroke of 110 mm (55 mm per jaw),
  the right jaw coupled to the left one as the belt drive does (`couplings` in the config).
  q = 0 puts the inner faces together at x = 0 (closed), q = 0.055 is fully open.
The model's frame is already ours (+Z from the base to the fingertips, jaws along X).
"""

from __future__ import annotations

import io
import re
from pathlib import Path

import mujoco
import numpy as np

from procgrip._src.errors import GripperError
from procgrip._src.real.importers import parse_urdf

ROOT = "wsg50_base"
STROKE = 0.110  # m, Schunk WSG-50-110 data sheet
SDF = "wsg50_one_motor_gripper_new.sdf"
# Heights from the SDF (base link at the origin): jaw (gripper_left) link at z 0.06 with its guide
# mesh at -0.06 and its flange mesh at -0.037; the finger link at z 0.145 and x -0.062 while the jaw
# sits at x -0.055, so jaw and finger inner faces are flush at |x| = 0.052 there.
JAW_Z = 0.06
GUIDE_DZ = -0.06
FLANGE_DZ = -0.037
FINGER_Z = 0.145
JAW_X, FINGER_X = 0.055, 0.062
MM = 0.001


def _finger_geometry(urdf_path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(collision box size (3,), box origin (3,), visual origin (4, 4)) of a finger URDF's link."""
    # The files declare XML version "0.0", which lxml rejects (yourdfpy then logs an error and
    # re-parses): drop the declaration first.
    text = re.sub(r"^\s*<\?xml[^>]*\?>", "", urdf_path.read_text())
    urdf = parse_urdf(io.BytesIO(text.encode()), urdf_path)
    link = next(iter(urdf.link_map.values()))
    box = link.collisions[0].geometry.box
    if box is None:
        raise GripperError(f"URDF {urdf_path}: expected a box collision for the WSG-50 finger")
    box_origin = np.asarray(link.collisions[0].origin)[:3, 3]
    return np.asarray(box.size), box_origin, np.asarray(link.visuals[0].origin)


def _quat_from_matrix(rot: np.ndarray) -> list[float]:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rot, dtype=np.float64).ravel())
    return quat.tolist()


def _geom(body, name: str, visual: bool, rgba, **kwargs):
    """A geom; visual ones get contype = conaffinity = 0 and group 1 (the importer's test for visual)."""
    if visual:
        kwargs.update(contype=0, conaffinity=0, group=1)
    return body.add_geom(name=name, rgba=rgba, **kwargs)


def load(folder: Path) -> tuple[mujoco.MjSpec, dict[str, bytes], str]:
    """The WSG-50 child spec (root body `wsg50_base`) and its mesh files by flat name."""
    meshes = folder / "meshes"
    files = {
        "wsg50_110.stl": meshes / "WSG50_110.stl",
        "guide_wsg50_110.stl": meshes / "GUIDE_WSG50_110.stl",
        "wsg-fmf.stl": meshes / "WSG-FMF.stl",
        "l_gripper_tip_scaled.stl": meshes / "l_gripper_tip_scaled.stl",
    }
    for path in files.values():
        if not path.is_file():
            raise GripperError(f"WSG-50: mesh file {path} not found")
    assets = {name: path.read_bytes() for name, path in files.items()}

    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    spec.add_mesh(name="wsg50_base", file="wsg50_110.stl")
    spec.add_mesh(name="wsg50_guide", file="guide_wsg50_110.stl", scale=[MM] * 3)
    spec.add_mesh(name="wsg50_flange", file="wsg-fmf.stl", scale=[MM] * 3)
    spec.add_mesh(name="wsg50_finger", file="l_gripper_tip_scaled.stl")
    grey, dark = [0.6, 0.6, 0.62, 1.0], [0.2, 0.2, 0.22, 1.0]
    mesh = mujoco.mjtGeom.mjGEOM_MESH

    base = spec.worldbody.add_body(name=ROOT)
    for kind in ("visual", "collision"):
        _geom(base, f"base_{kind}", kind == "visual", grey, type=mesh, meshname="wsg50_base")

    # Jaw frames: the SDF's jaw links shifted along X so that the inner faces meet at x = 0.
    inner = JAW_X - 0.003  # the flange mesh reaches 3 mm inwards of its jaw link's origin
    for label, side in (("left", -1), ("right", 1)):
        finger_urdf = folder / f"wsg50_one_motor_gripper_{label}_finger.urdf"
        box_size, box_origin, vis_tf = _finger_geometry(finger_urdf)
        body = base.add_body(name=f"{label}_jaw")
        body.add_joint(
            name=f"{label}_jaw_joint",
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=[float(side), 0.0, 0.0],
            range=[0.0, STROKE / 2],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
        )
        body.explicitinertial, body.mass = True, 0.2  # the SDF's 0.2 kg per jaw
        body.inertia, body.ipos = [1e-4, 1e-4, 1e-4], [side * 0.01, 0.0, 0.15]
        # The left jaw's meshes are authored for x < 0; the right jaw is the SDF's yaw-pi copy.
        quat = [1.0, 0.0, 0.0, 0.0] if side < 0 else [0.0, 0.0, 0.0, 1.0]
        jaw_x, finger_x = side * (JAW_X - inner), side * (FINGER_X - inner)
        guide_pos, flange_pos = [jaw_x, 0.0, JAW_Z + GUIDE_DZ], [jaw_x, 0.0, JAW_Z + FLANGE_DZ]
        _geom(body, f"{label}_guide_visual", True, grey,
              type=mesh, meshname="wsg50_guide", pos=guide_pos, quat=quat)  # fmt: skip
        for kind in ("visual", "collision"):
            _geom(body, f"{label}_flange_{kind}", kind == "visual", grey,
                  type=mesh, meshname="wsg50_flange", pos=flange_pos, quat=quat)  # fmt: skip
        finger = np.array([finger_x, 0.0, FINGER_Z])
        _geom(body, f"{label}_finger_visual", True, dark, type=mesh, meshname="wsg50_finger",
              pos=(finger + vis_tf[:3, 3]).tolist(), quat=_quat_from_matrix(vis_tf[:3, :3]))  # fmt: skip
        _geom(body, f"{label}_finger_collision", False, dark, type=mujoco.mjtGeom.mjGEOM_BOX,
              size=(box_size / 2).tolist(), pos=(finger + box_origin).tolist())  # fmt: skip
    return spec, assets, ROOT
