"""Real grippers imported from package assets (pybullet_data, robosuite)."""

from procgrip._src.real.catalog import CONFIGS, from_config, real_gripper, real_gripper_names
from procgrip._src.real.config import RealGripperConfig
from procgrip._src.real.importers import import_mjcf, import_urdf

__all__ = [
    "CONFIGS",
    "RealGripperConfig",
    "from_config",
    "import_mjcf",
    "import_urdf",
    "real_gripper",
    "real_gripper_names",
]
