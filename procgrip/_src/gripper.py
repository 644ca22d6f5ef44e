"""The `Gripper` description shared by everything downstream, and its folder format.

A gripper folder holds `gripper.xml` (MJCF written by `mujoco.MjSpec.to_xml`), the mesh files it
references (paths relative to the folder, usually `meshes/...`) and `gripper.json` (everything else).
Loading a folder gives back an equal `Gripper`; nothing is recomputed on load.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Mapping, NamedTuple

import mujoco
import numpy as np

from procgrip._src.errors import GripperError

FAMILIES_ALL = ("parallel_2f", "revolute_2f", "revolute_3f", "other")
FORMAT_VERSION = 1


class Occupancy(NamedTuple):
    """A gripper's occupancy grid in its base frame: `grid` (S, S, S) bool, voxel (i, j, k) spans
    lower + [i, i + 1) * voxel per axis; `lower` (3,) and `voxel` (3,) in m; `margin` m: a voxel is
    occupied when its centre lies at least that deep inside a collision geom (its convex hull)."""

    grid: np.ndarray
    lower: np.ndarray
    voxel: np.ndarray
    margin: float


@dataclasses.dataclass(frozen=True, eq=False)
class Gripper:
    """A gripper in the gxjax base frame (+Z approach, +X closing, origin at the mount).

    Geometry and kinematics live in `xml` (an MJCF model whose root body is named `base` and has no
    joint: the user of the gripper decides how the base moves). The closing trajectory is linear in
    joint space: q(s) = open + s (closed - open), s in [0, 1] (0 fully open, 1 fully closed); every
    actuator in `actuators` takes the same control value s. Coupled joints (mimic / equality
    constraints) are listed in `joints` too, so q(s) is a full configuration of the hand.

    Attributes:
      name: unique name, also the folder name used by the CLIs.
      family: one of `parallel_2f`, `revolute_2f`, `revolute_3f`, `other`.
      xml: the MJCF text.
      assets: mesh files the MJCF references, `{relative path: bytes}`.
      joints: names of the joints the closing trajectory moves, (J,).
      open, closed: joint values (m or rad) at s = 0 and s = 1, (J,).
      actuators: names of the actuators; each maps ctrl = s to its joint's target q(s).
      finger_bodies: bodies that move when closing.
      finger_geoms: collision geoms on the finger bodies (what may touch the object).
      pad_geoms: contact geoms on the fingertips, used for the swept volume.
      pad_sides: per pad geom, -1 or +1: which side of the closing axis it faces from.
      stroke: widest opening between the pads along X at s = 0, m.
      depth: base origin to the fingertips along +Z at s = 0, m.
      bbox: (2, 3) min and max corner of the whole gripper at s = 0, base frame, m.
      swept_volume: (12,) `[ext_open(3), ctr_open(3), ext_half(3), ctr_half(3)]`, base frame, m.
      symmetric: True when a 180-degree turn about Z maps the gripper onto itself (two-finger).
      seed, params: generator seed and parameters for procedural grippers, else None / {}.
      source: where the geometry came from (generator, package asset path).
    """

    name: str
    family: str
    xml: str
    assets: Mapping[str, bytes]
    joints: tuple[str, ...]
    open: tuple[float, ...]
    closed: tuple[float, ...]
    actuators: tuple[str, ...]
    finger_bodies: tuple[str, ...]
    finger_geoms: tuple[str, ...]
    pad_geoms: tuple[str, ...]
    pad_sides: tuple[int, ...]
    stroke: float
    depth: float
    bbox: tuple[tuple[float, float, float], tuple[float, float, float]]
    swept_volume: tuple[float, ...]
    symmetric: bool
    seed: int | None = None
    params: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    source: str = ""

    # ---- kinematics -------------------------------------------------------------------------
    def q(self, s: float | np.ndarray) -> np.ndarray:
        """Joint values along the closing trajectory; s scalar -> (J,), s (N,) -> (N, J)."""
        s = np.asarray(s, dtype=np.float64)
        q_open, q_closed = np.asarray(self.open), np.asarray(self.closed)
        return q_open + s[..., None] * (q_closed - q_open)

    @property
    def descriptor(self) -> np.ndarray:
        """The 12-d swept-volume descriptor as float32 (what the networks consume)."""
        return np.asarray(self.swept_volume, dtype=np.float32)

    @property
    def open_box(self) -> tuple[np.ndarray, np.ndarray]:
        """(extents (3,), centre (3,)) of the fully open box, m."""
        v = np.asarray(self.swept_volume)
        return v[0:3], v[3:6]

    @property
    def half_box(self) -> tuple[np.ndarray, np.ndarray]:
        """(extents (3,), centre (3,)) of the half-open box, m."""
        v = np.asarray(self.swept_volume)
        return v[6:9], v[9:12]

    def spec(self) -> mujoco.MjSpec:
        """A fresh `MjSpec` of the gripper (edit it freely: e.g. attach it into a scene)."""
        return mujoco.MjSpec.from_string(self.xml, assets=dict(self.assets))

    def model(self) -> mujoco.MjModel:
        """The compiled gripper alone, base fixed to the world."""
        return self.spec().compile()

    def joint_qpos_indices(self, model: mujoco.MjModel) -> np.ndarray:
        """qpos addresses of `joints` in `model` (names as in this gripper's own MJCF)."""
        return np.array([model.jnt_qposadr[model.joint(j).id] for j in self.joints])

    def surface_points(self, n: int = 2000, s: float = 0.0, seed: int = 0) -> np.ndarray:
        """(n, 3) points on the collision geometry (each geom's convex hull) at closing state s,
        in the base frame, metres, area-weighted and deterministic in `seed`: what the scene
        collision filter of `gxjax.sample` checks against a scene cloud."""
        import trimesh
        from scipy.spatial import ConvexHull

        from procgrip._src.geometry import collision_geoms, forward, geom_points

        model = self.model()
        data = forward(model, self.joint_qpos_indices(model), self.q(s))
        hulls = []
        for g in collision_geoms(model):
            pts = geom_points(model, data, int(g))
            hull = ConvexHull(pts)
            hulls.append(trimesh.Trimesh(pts, hull.simplices, process=True).convex_hull)
        mesh = trimesh.util.concatenate(hulls)
        points, _ = trimesh.sample.sample_surface(mesh, int(n), seed=int(seed))
        return np.asarray(points, dtype=np.float64)

    def occupancy(self, s: float = 0.0, size: int = 128, margin: float = 0.001) -> Occupancy:
        """The voxel grid of the collision geometry (each geom's convex hull) at closing state s,
        eroded by `margin` m: what `gxjax.sample`'s object filter looks points up in (a point in an
        occupied voxel lies more than `margin` inside the hand). `size` voxels per axis over the
        gripper's bounding box at s (anisotropic voxels: a fixed shape for every gripper)."""
        from procgrip._src.geometry import occupancy_grid

        return occupancy_grid(self, s, size, margin)

    # ---- persistence --------------------------------------------------------------------------
    def metadata(self) -> dict[str, Any]:
        """Everything but the MJCF and the meshes, JSON-ready (this is `gripper.json`)."""
        return {
            "format_version": FORMAT_VERSION,
            "name": self.name,
            "family": self.family,
            "swept_volume": list(self.swept_volume),
            "stroke": self.stroke,
            "depth": self.depth,
            "open": dict(zip(self.joints, self.open)),
            "closed": dict(zip(self.joints, self.closed)),
            "joints": list(self.joints),
            "actuators": list(self.actuators),
            "finger_bodies": list(self.finger_bodies),
            "finger_geoms": list(self.finger_geoms),
            "pad_geoms": list(self.pad_geoms),
            "pad_sides": list(self.pad_sides),
            "bbox": [list(self.bbox[0]), list(self.bbox[1])],
            "symmetric": self.symmetric,
            "trajectory": "linear",
            "seed": self.seed,
            "params": dict(self.params),
            "source": self.source,
            "assets": sorted(self.assets),
        }

    def save(self, folder: str | os.PathLike) -> Path:
        """Write the gripper folder atomically (a temp folder renamed into place). Returns the path."""
        folder = Path(folder)
        folder.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", dir=folder.parent))
        try:
            (tmp / "gripper.xml").write_text(self.xml)
            for rel, data in sorted(self.assets.items()):
                path = tmp / rel
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_bytes(data)
            (tmp / "gripper.json").write_text(json.dumps(self.metadata(), indent=1, sort_keys=True) + "\n")
            if folder.exists():
                shutil.rmtree(folder)
            tmp.rename(folder)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        return folder

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Gripper):
            return NotImplemented
        return (
            self.xml == other.xml
            and dict(self.assets) == dict(other.assets)
            and self.metadata() == other.metadata()
        )

    def __hash__(self) -> int:
        return hash((self.name, self.xml))

    def __repr__(self) -> str:
        ext = np.round(self.open_box[0], 4).tolist()
        return f"Gripper({self.name!r}, family={self.family!r}, stroke={self.stroke:.4f}, open_box={ext})"


def load(folder: str | os.PathLike) -> Gripper:
    """Load a gripper folder written by `Gripper.save`."""
    folder = Path(folder)
    meta_path, xml_path = folder / "gripper.json", folder / "gripper.xml"
    if not meta_path.is_file() or not xml_path.is_file():
        raise GripperError(f"{folder} is not a gripper folder: it needs gripper.json and gripper.xml")
    try:
        meta = json.loads(meta_path.read_text())
    except json.JSONDecodeError as err:
        raise GripperError(f"{meta_path} is not valid JSON: {err}") from err
    if meta.get("format_version") != FORMAT_VERSION:
        raise GripperError(
            f"{meta_path} has format_version {meta.get('format_version')!r}; this procgrip reads {FORMAT_VERSION}"
        )
    joints = tuple(meta["joints"])
    missing = [rel for rel in meta["assets"] if not (folder / rel).is_file()]
    if missing:
        raise GripperError(f"{folder} is missing mesh files: {missing}")
    return Gripper(
        name=meta["name"],
        family=meta["family"],
        xml=xml_path.read_text(),
        assets={rel: (folder / rel).read_bytes() for rel in meta["assets"]},
        joints=joints,
        open=tuple(float(meta["open"][j]) for j in joints),
        closed=tuple(float(meta["closed"][j]) for j in joints),
        actuators=tuple(meta["actuators"]),
        finger_bodies=tuple(meta["finger_bodies"]),
        finger_geoms=tuple(meta["finger_geoms"]),
        pad_geoms=tuple(meta["pad_geoms"]),
        pad_sides=tuple(int(v) for v in meta["pad_sides"]),
        stroke=float(meta["stroke"]),
        depth=float(meta["depth"]),
        bbox=(tuple(meta["bbox"][0]), tuple(meta["bbox"][1])),
        swept_volume=tuple(float(v) for v in meta["swept_volume"]),
        symmetric=bool(meta["symmetric"]),
        seed=meta["seed"],
        params=meta["params"],
        source=meta["source"],
    )
