"""The two PR2 gripper folders the evaluation used: the same fingers, the base frame at the end of
the URDF's 0.2 m pole (pr2_gripper) or at the palm, where the finger joints are (pr2_gripper_palm).
  python results/cpu-2026-12-25-s36/ood_pr2/make_hands.py OUT_DIR"""

import sys
from pathlib import Path

import procgrip
from procgrip._src.real import importers

path = importers.package_file("pybullet_data", "pr2_gripper.urdf")
left, right = "left_gripper_joint", "right_gripper_joint"
for name, pos in (("pr2_gripper", (0.0, 0.0, 0.0)), ("pr2_gripper_palm", (0.0, 0.0, -0.2))):
    config = procgrip.RealGripperConfig(
        name=name, family="revolute_2f", open={left: 0.548, right: 0.548}, closed={left: 0.0, right: 0.0},
        couplings=((right, left, 1.0),), quat=(0.5, 0.5, -0.5, 0.5), pos=pos, pad_bodies=("left_tip", "right_tip"))
    procgrip.import_urdf(path, config).save(Path(sys.argv[1]) / name)
