"""Real grippers imported from package assets (pybullet_data, robosuite)."""

from procgrip._src.real.catalog import CONFIGS, from_config, real_gripper, real_gripper_names
from procgrip._src.real.config import RealGripperConfig
from procgrip._src.real.importers import import_mjcf, import_urdf
from procgrip._src.real.inspect import describe, inspect_asset

__all__ = [
    "CONFIGS",
    "RealGripperConfig",
    "describe",
    "from_config",
    "import_mjcf",
    "import_urdf",
    "inspect_asset",
    "real_gripper",
    "real_gripper_names",
]
