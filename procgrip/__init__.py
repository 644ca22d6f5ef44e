"""procgrip: procedural and imported robot grippers as MJCF with their swept-volume descriptor.

Public surface:
  Gripper, load               the gripper description and its folder format
  Occupancy                   `Gripper.occupancy()`: the open hand's voxel grid (gxjax's object filter)
  generate, family_names      procedural grippers: `generate("revolute_2f", seed=3)`
  real_gripper_names, real_gripper, import_urdf, import_mjcf
                              the shipped real grippers and the importers behind them
  inspect_asset               a URDF / MJCF's joints (ranges, couplings), bodies and collision geoms:
                              what a RealGripperConfig names (`python -m procgrip --inspect FILE`)
  check_closing               close a hand in free space (MuJoCo C); GripperError unless every
                              joint gets most of the way (the importers and the labeller call it)
  convex_parts, stl_bytes     CoACD convex parts of a mesh file, cached on disk by content
                              (also used by mjx_label for objects)
  GripperError                raised for bad input, with a message naming the problem
  GRIPPER_CONTYPE, GRIPPER_CONAFFINITY
                              contact bits of gripper collision geoms (objects should use
                              contype=1, conaffinity=2 to collide with the hand)
"""

from procgrip._src.build import GRIPPER_CONAFFINITY, GRIPPER_CONTYPE
from procgrip._src.decompose import convex_parts, stl_bytes
from procgrip._src.errors import GripperError
from procgrip._src.gripper import Gripper, Occupancy, load
from procgrip._src.real import (
    RealGripperConfig,
    import_mjcf,
    import_urdf,
    inspect_asset,
    real_gripper,
    real_gripper_names,
)
from procgrip._src.registry import family_names, generate
from procgrip._src.sim import check_closing

__all__ = [
    "GRIPPER_CONAFFINITY",
    "GRIPPER_CONTYPE",
    "Gripper",
    "GripperError",
    "Occupancy",
    "RealGripperConfig",
    "check_closing",
    "convex_parts",
    "family_names",
    "generate",
    "import_mjcf",
    "import_urdf",
    "inspect_asset",
    "load",
    "real_gripper",
    "real_gripper_names",
    "stl_bytes",
]
