"""`RealGripperConfig`: how to cut a real gripper out of a package asset and map it onto our conventions."""

from __future__ import annotations

import dataclasses
import types
from typing import Mapping

from procgrip._src.errors import GripperError

FORMATS = ("auto", "urdf", "mjcf", "wsg50")


@dataclasses.dataclass(frozen=True)
class RealGripperConfig:
    """One real gripper: where its asset is and how it becomes a procgrip `Gripper`.

    Attributes:
      name: the gripper's name (also its folder name).
      family: the kinematic family it belongs to, for per-category results ("parallel_2f" for
        slide jaws, "revolute_2f" for linkage fingers, "revolute_3f", or "other" for any hand
        the procedural families do not describe, the default).
      asset: (package, path inside the package), e.g. ("pybullet_data", "franka_panda/panda.urdf").
        Only `real_gripper` uses it; `import_urdf` / `import_mjcf` take the path directly.
      format: "urdf", "mjcf", "wsg50" (assembled in code, see `wsg50.py`) or "auto" (by extension).
      root: the link (URDF) or body (MJCF) whose subtree is the gripper, to cut a hand out of an arm;
        None takes the whole asset (URDF: its root link; MJCF: the first body of the worldbody).
      open, closed: joint -> value (m or rad) at s = 0 and s = 1. Joints coupled to a listed joint
        (URDF mimic joints, asset equality constraints, `couplings`) may be left out: their values
        follow from the coupling. Listed coupled joints are checked against it.
      actuated: the joints that get a closing actuator (ctrl = s); default: the first joint of `open`.
      couplings: (follower, leader, ratio) or (follower, leader, ratio, offset): follower = offset +
        ratio * leader (offset 0 for a triple), added as equality constraints where the asset has
        none for that follower. The offset lets a hand's joints move between any open and closed
        values with one leader (ratio 0 holds a joint at `offset`).
      pos, quat: pose of the asset's root frame in our base frame (wxyz). Our frame: origin at the
        mount flange, +Z the approach (wrist -> fingertips), +X the closing direction.
      pad_bodies: bodies whose collision geoms are the finger pads (used for the swept volume).
      pad_geoms: explicit pad geom names (added to those of `pad_bodies`).
      pad_from_visual: {visual geom: new geom}: collision copies of visual geoms, for pads that the
        asset models only visually (the Franka fingertip pad is a separate object of the visual
        finger mesh; its collision mesh is one hull over the whole finger). Name the copies in
        `pad_geoms` to make them the pads.
      force_limit: actuator force (N) or torque (N m) clip: the squeeze on an object.
      kp: actuator stiffness (N/m or N m/rad) of the PD law towards q(s).
      damping: joint damping of the actuated joints (N s/m, N m s/rad); None keeps the asset's.
      armature: armature of every closing joint; None: procgrip's reflected drive inertia
        (`build.SLIDE_ARMATURE` / `build.HINGE_ARMATURE`, as the procedural families).
      follower_damping: joint damping of the coupled (non-actuated) joints; None keeps the asset's.
      mesh_scale: extra uniform scale on every mesh (0.001 for an asset authored in millimetres).
      angle: "radian" / "degree" to override the MJCF's compiler angle (robosuite's gripper files
        have no <compiler> and rely on robosuite's world, which says radian); None keeps the file's.
      drop_duplicate_meshes: keep only the first <mesh> of a repeated name whose file exists
        (robosuite's robotiq_gripper_85.xml repeats one, and the second file is not in the wheel).
      remove_tendons: drop the asset's tendons (robotiq's soft tendon couplings fight the exact
        equality couplings that replace them).
      hull_vertices: maxhullvert of collision meshes (MJX's convex collision cost grows with it);
        also the vertex cap of each convex part of a decomposed mesh.
      convex_threshold: collision meshes that are closed volumes with volume / convex-hull volume
        below this are replaced by convex parts (CoACD, cached on disk; see `decompose.py`):
        MuJoCo collides a mesh as its hull, which fills concavities. None or 0 keeps every mesh as
        one hull.
      convex_parts: at most this many convex parts per decomposed mesh (CoACD's max_convex_hull).
        Each part is one more convex geom for MJX to collide with every object.
      notes: why the config is what it is (also written to the gripper's `params`).
    """

    name: str
    open: Mapping[str, float]
    closed: Mapping[str, float]
    family: str = "other"
    asset: tuple[str, str] | None = None
    format: str = "auto"
    root: str | None = None
    actuated: tuple[str, ...] = ()
    couplings: tuple[tuple, ...] = ()  # (follower, leader, ratio[, offset])
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    pad_bodies: tuple[str, ...] = ()
    pad_geoms: tuple[str, ...] = ()
    pad_from_visual: Mapping[str, str] = dataclasses.field(default_factory=dict)
    force_limit: float = 40.0
    kp: float = 4000.0
    damping: float | None = None
    armature: float | None = None
    follower_damping: float | None = None
    mesh_scale: float = 1.0
    angle: str | None = None
    drop_duplicate_meshes: bool = False
    remove_tendons: bool = False
    hull_vertices: int = 32
    convex_threshold: float | None = 0.8
    convex_parts: int = 8
    notes: str = ""

    def __post_init__(self):
        if self.format not in FORMATS:
            raise GripperError(f"{self.name}: format must be one of {FORMATS}, got {self.format!r}")
        if not self.open:
            raise GripperError(f"{self.name}: `open` names no joint")
        if set(self.open) != set(self.closed):
            raise GripperError(
                f"{self.name}: `open` and `closed` must name the same joints "
                f"(open {sorted(self.open)}, closed {sorted(self.closed)})"
            )
        if self.angle not in (None, "radian", "degree"):
            raise GripperError(f"{self.name}: angle must be 'radian', 'degree' or None, got {self.angle!r}")
        if self.convex_threshold is not None and not 0.0 <= self.convex_threshold <= 1.0:
            raise GripperError(
                f"{self.name}: convex_threshold must be in [0, 1] or None, got {self.convex_threshold!r}"
            )
        if int(self.convex_parts) != self.convex_parts or self.convex_parts < 1:
            raise GripperError(
                f"{self.name}: convex_parts must be a positive integer, got {self.convex_parts!r}"
            )
        if not self.mesh_scale > 0:
            raise GripperError(f"{self.name}: mesh_scale must be positive, got {self.mesh_scale!r}")
        # Read-only views: the config is a value, not a place to stash state.
        for field in ("open", "closed"):
            values = {k: float(v) for k, v in getattr(self, field).items()}
            object.__setattr__(self, field, types.MappingProxyType(values))
        object.__setattr__(self, "pad_from_visual", types.MappingProxyType(dict(self.pad_from_visual)))
        object.__setattr__(self, "actuated", tuple(self.actuated) or (next(iter(self.open)),))
        object.__setattr__(self, "couplings", tuple(tuple(c) for c in self.couplings))
        for joint in self.actuated:
            if joint not in self.open:
                raise GripperError(
                    f"{self.name}: actuated joint {joint!r} has no open/closed values "
                    f"(listed: {sorted(self.open)})"
                )

    def __hash__(self) -> int:
        return hash((self.name, self.asset, self.root))

    def replace(self, **changes) -> "RealGripperConfig":
        """A copy with some fields changed (`dataclasses.replace`)."""
        return dataclasses.replace(self, **changes)

    def summary(self) -> dict:
        """JSON-ready record of the config, stored as the gripper's `params`."""
        out = {}
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if isinstance(value, Mapping):
                value = dict(value)
            elif isinstance(value, tuple):
                value = [list(v) if isinstance(v, tuple) else v for v in value]
            out[field.name] = value
        return out
