"""The shipped real grippers: one `RealGripperConfig` each, and `real_gripper(name)`.

Asset frames: every asset here closes along its own Y axis, so the asset -> base rotation is a
-90 degree turn about Z (asset +Y becomes our +X); approach is already +Z and the root frame sits
at the mount flange, so no translation is needed. The WSG-50 is assembled in our frame.

Force limits are the squeeze the actuator can apply: the makers' figures where we know them
(Franka Hand 70 N continuous, WSG-50 80 N, Robotiq 2F-85 20-235 N: 5 N m on a 57 mm knuckle is
about 90 N), assumed ones otherwise (Rethink electric gripper 35 N, xArm gripper 2 N m on a 55 mm
knuckle, about 35 N). kp makes the force saturate about 1 cm (0.03 rad) before the target, as in
the procedural families. Joint damping = force / closing speed (0.2 m/s for the slides, about 2
rad/s for the linkages, like the assets' velocity limits); coupled linkage joints get about 2-5 %
of it. Armature is procgrip's reflected drive inertia (build.SLIDE_ARMATURE / HINGE_ARMATURE).
"""

from __future__ import annotations

import numpy as np

from procgrip._src.errors import GripperError
from procgrip._src.gripper import Gripper
from procgrip._src.real import importers, wsg50
from procgrip._src.real.config import RealGripperConfig

Z_MINUS_90 = (float(np.cos(-np.pi / 4)), 0.0, 0.0, float(np.sin(-np.pi / 4)))  # asset +Y -> base +X


def _affine_couplings(leader, open_, closed, followers):
    """(follower, leader, ratio, offset) couplings that move each follower linearly from its `open_`
    to its `closed` value while the leader does (ratio 0: a joint held at one value)."""
    span = closed[leader] - open_[leader]
    out = []
    for j in followers:
        ratio = (closed[j] - open_[j]) / span
        out.append((j, leader, float(ratio), float(open_[j] - ratio * open_[leader])))
    return tuple(out)


def _one_leader(leader, open_, closed) -> dict:
    """A hand's `open`, `closed` and `couplings` config fields when one joint drives it: every other
    joint of the `open_` / `closed` postures follows the leader affinely (`_affine_couplings`)."""
    followers = [j for j in open_ if j != leader]
    return {"open": {leader: open_[leader]}, "closed": {leader: closed[leader]},
            "couplings": _affine_couplings(leader, open_, closed, followers)}


# Fourier right hand (robosuite): 11 hinges, one leader. The asset's world frame has the fingers
# along -Z, the palm facing -X and the fingers spread along Y (index +Y); the thumb sits at the
# wrist end of the palm. Base frame: +Z = the palm normal tilted 20 degrees towards the fingers,
# so that the open fingertips and thumb tip face each other along +X (untilted, the long thumb's
# tip stands above the fingertips: at this open posture their Z ranges miss each other by 1 cm,
# and no posture searched left more than 3 mm of overlap at a 5 cm opening), thumb on +X;
# Y = asset Y: a 110-degree turn about Y. The origin stays at the asset's wrist (its mount flange).
FOURIER_LEADER = "R_index_proximal_joint"
FOURIER_FINGERS = ("index", "middle", "ring", "pinky")
FOURIER_OPEN = {
    **{f"R_{f}_proximal_joint": 0.85 for f in FOURIER_FINGERS},
    **{f"R_{f}_intermediate_joint": 0.2 for f in FOURIER_FINGERS},
    "R_thumb_proximal_yaw_joint": 1.65,
    "R_thumb_proximal_pitch_joint": 0.0,
    "R_thumb_distal_joint": 0.0,
}
FOURIER_CLOSED = {
    **{f"R_{f}_proximal_joint": 1.45 for f in FOURIER_FINGERS},
    **{f"R_{f}_intermediate_joint": 0.55 for f in FOURIER_FINGERS},
    "R_thumb_proximal_yaw_joint": 1.65,
    "R_thumb_proximal_pitch_joint": 0.6,
    "R_thumb_distal_joint": 0.3,
}
FOURIER_TILT = np.deg2rad(20.0)
FOURIER_QUAT = (
    float(np.cos((np.pi / 2 + FOURIER_TILT) / 2)), 0.0, float(np.sin((np.pi / 2 + FOURIER_TILT) / 2)), 0.0
)  # asset -> base: 110 degrees about Y (asset -X, the palm normal, -> base +Z tilted 20 degrees)

# Inspire right hand (robosuite): 12 hinges (the fingers' proximal and distal links, the thumb's
# opposition yaw `joint_r_thumb_proximal_1` and three flexion joints), no equality constraints:
# each joint had its own position actuator; one leader here. The asset's world frame (the root body
# turns the hand 90 degrees about X) has the fingers along -Z, the palm facing -X, the fingers spread
# along Y (index +Y) and, at yaw 0, the thumb folded out sideways along +Y from the wrist end of the
# palm. The yaw turns it about the finger axis into the space in front of the palm; held near its
# 1.3 rad limit it points out of the palm between the index and middle fingertips and flexes towards
# them. Base frame: +Z = the palm normal tilted 46 degrees towards the fingers, thumb on +X,
# Y = asset Y: a 136-degree turn about Y; the origin stays at the asset's wrist. At this open
# posture the thumb pad faces the fingertip pads over its whole 30 mm along Z only for tilts of 40-52
# degrees (at 20 degrees they miss each other by 7 mm; from 54 the fingertips rise past the thumb),
# and below ~38 degrees the thumb pad's centre lies on -X of the wrist (no pad on +X): 46 is the
# middle of that band.
INSPIRE_LEADER = "joint_r_index_proximal"
INSPIRE_FINGERS = ("index", "middle", "ring", "pinky")
INSPIRE_THUMB_FLEX = ("joint_r_thumb_proximal_2", "joint_r_thumb_middle", "joint_r_thumb_distal")
INSPIRE_OPEN = {
    **{f"joint_r_{f}_proximal": 0.5 for f in INSPIRE_FINGERS},
    **{f"joint_r_{f}_distal": 0.0 for f in INSPIRE_FINGERS},
    "joint_r_thumb_proximal_1": 1.28,
    **{j: 0.0 for j in INSPIRE_THUMB_FLEX},
}
INSPIRE_CLOSED = {
    **{f"joint_r_{f}_proximal": 1.2 for f in INSPIRE_FINGERS},
    **{f"joint_r_{f}_distal": 0.6 for f in INSPIRE_FINGERS},
    "joint_r_thumb_proximal_1": 1.28,
    "joint_r_thumb_proximal_2": 0.4,
    "joint_r_thumb_middle": 0.3,
    "joint_r_thumb_distal": 0.2,
}
INSPIRE_TILT = np.deg2rad(46.0)
INSPIRE_QUAT = (
    float(np.cos((np.pi / 2 + INSPIRE_TILT) / 2)), 0.0, float(np.sin((np.pi / 2 + INSPIRE_TILT) / 2)), 0.0
)  # asset -> base: 136 degrees about Y (asset -X, the palm normal, -> base +Z tilted 46 degrees)

CONFIGS: dict[str, RealGripperConfig] = {
    c.name: c
    for c in (
        RealGripperConfig(
            name="franka_panda",
            family="parallel_2f",
            asset=("pybullet_data", "franka_panda/panda.urdf"),
            format="urdf",
            root="panda_hand",
            open={"panda_finger_joint1": 0.04},
            closed={"panda_finger_joint1": 0.0},
            quat=Z_MINUS_90,
            pad_from_visual={
                "panda_leftfinger_visual_part1": "panda_leftfinger_pad",
                "panda_rightfinger_visual_part1": "panda_rightfinger_pad",
            },
            pad_geoms=("panda_leftfinger_pad", "panda_rightfinger_pad"),
            # The pad is T-shaped (vol/hull 0.52), but its stem hides inside the finger's hull:
            # decomposing it adds 14 geoms (4x the MJX step time) and changes no contact.
            convex_threshold=None,
            force_limit=70.0,
            kp=7000.0,
            damping=350.0,
            follower_damping=350.0,
            notes="panda_hand subtree of the pybullet Panda arm; panda_finger_joint2 mimics joint1 "
            "(URDF mimic -> equality). Pads: collision copies of the fingertip pad, the second object "
            "of visual/finger.obj (17.8 x 17.8 mm); the finger collision mesh is one hull whose inner "
            "face is flat over the whole 54 mm finger, so it cannot tell the pad apart.",
        ),
        RealGripperConfig(
            name="wsg_50",
            family="parallel_2f",
            asset=("pybullet_data", "gripper"),
            format="wsg50",
            open={"left_jaw_joint": wsg50.STROKE / 2},
            closed={"left_jaw_joint": 0.0},
            couplings=(("right_jaw_joint", "left_jaw_joint", 1.0),),
            pad_geoms=("left_finger_collision", "right_finger_collision"),
            force_limit=80.0,
            kp=8000.0,
            damping=400.0,
            follower_damping=400.0,
            notes="Assembled in code from pybullet_data/gripper (base mesh WSG50_110.stl, jaw guide "
            "and flange meshes, finger URDF boxes) with the real 110 mm stroke; see wsg50.py.",
        ),
        RealGripperConfig(
            name="xarm_gripper",
            family="revolute_2f",
            asset=("pybullet_data", "xarm/xarm6_with_gripper.urdf"),
            format="urdf",
            root="xarm_gripper_base_link",
            open={"drive_joint": 0.0},
            closed={"drive_joint": 0.85},
            quat=Z_MINUS_90,
            pad_bodies=("left_finger", "right_finger"),
            force_limit=2.0,
            kp=60.0,
            damping=1.0,
            follower_damping=0.05,
            notes="xarm_gripper_base_link subtree of the pybullet xArm6; one drive joint, the other "
            "five joints are URDF mimics (equalities). Pads: the finger link meshes.",
        ),
        RealGripperConfig(
            name="robosuite_panda",
            family="parallel_2f",
            asset=("robosuite", "models/assets/grippers/panda_gripper.xml"),
            format="mjcf",
            angle="radian",
            open={"finger_joint1": 0.04, "finger_joint2": -0.04},
            closed={"finger_joint1": 0.0, "finger_joint2": 0.0},
            couplings=(("finger_joint2", "finger_joint1", -1.0),),
            quat=Z_MINUS_90,
            pad_geoms=("finger1_pad_collision", "finger2_pad_collision"),
            force_limit=70.0,
            kp=7000.0,
            damping=350.0,
            follower_damping=350.0,
            notes="robosuite's Panda hand; its two position actuators become one closing actuator "
            "with finger_joint2 = -finger_joint1. Pads: the fingertip pad boxes.",
        ),
        RealGripperConfig(
            name="robosuite_rethink",
            family="parallel_2f",
            asset=("robosuite", "models/assets/grippers/rethink_gripper.xml"),
            format="mjcf",
            angle="radian",
            open={"l_finger_joint": 0.020833, "r_finger_joint": -0.020833},
            closed={"l_finger_joint": -0.0115, "r_finger_joint": 0.0115},
            couplings=(("r_finger_joint", "l_finger_joint", -1.0),),
            quat=Z_MINUS_90,
            pad_geoms=("l_fingerpad_g0", "r_fingerpad_g0"),
            force_limit=35.0,
            kp=3500.0,
            damping=200.0,
            follower_damping=200.0,
            notes="robosuite's Rethink electric gripper; the base cylinder becomes a 16-sided mesh "
            "prism for MJX. Pads: the fingertip pad boxes.",
        ),
        RealGripperConfig(
            name="robotiq_2f85",
            family="revolute_2f",
            asset=("robosuite", "models/assets/grippers/robotiq_gripper_85.xml"),
            format="mjcf",
            angle="radian",
            drop_duplicate_meshes=True,
            remove_tendons=True,
            open={"finger_joint": 0.0},
            closed={"finger_joint": 0.8},
            couplings=(
                ("right_outer_knuckle_joint", "finger_joint", 1.0),
                ("left_inner_knuckle_joint", "finger_joint", 1.0),
                ("right_inner_knuckle_joint", "finger_joint", 1.0),
                ("left_inner_finger_joint", "finger_joint", -1.0),
                ("right_inner_finger_joint", "finger_joint", -1.0),
            ),
            quat=Z_MINUS_90,
            pad_geoms=("left_fingerpad_collision", "right_fingerpad_collision"),
            force_limit=5.0,
            kp=150.0,
            damping=2.5,
            follower_damping=0.05,
            notes="robosuite's Robotiq 2F-85; the duplicate robotiq_arg2f_base_link mesh entry "
            "(file missing from the wheel) is dropped, the soft tendon couplings are replaced by "
            "exact parallel-linkage equalities (inner knuckles follow the drive, the inner fingers "
            "counter-rotate so the pads stay parallel). Pads: the fingerpad boxes.",
        ),
        RealGripperConfig(
            name="fourier_right_hand",
            family="other",
            asset=("robosuite", "models/assets/grippers/fourier_right_hand.xml"),
            format="mjcf",
            angle="radian",
            **_one_leader(FOURIER_LEADER, FOURIER_OPEN, FOURIER_CLOSED),
            quat=FOURIER_QUAT,
            pad_geoms=(
                "R_thumb_distal_link_col",
                *(f"R_{f}_intermediate_link_col" for f in FOURIER_FINGERS),
            ),
            # The only non-convex collision mesh is the thumb's base link (vol/hull 0.50), at the
            # palm's face, 6 cm below the open box's floor: one hull (its 7 CoACD parts would be
            # 7 more MJX geoms and 10 s of CoACD on a cold cache).
            convex_threshold=0.45,
            force_limit=2.0,
            kp=65.0,
            damping=1.0,
            follower_damping=0.05,
            notes="robosuite's Fourier right hand (five fingers, 11 hinges; the fingers' intermediate "
            "links are their fingertips). One closing actuator on R_index_proximal_joint; the other ten "
            "joints follow it through affine couplings (follower = ratio * leader + offset) that take "
            "every joint from its open to its closed value; the thumb yaw is held at 1.65 rad (ratio 0), "
            "turned to oppose the index and middle fingers. Open: fingers bent 0.85 rad at the knuckle and "
            "0.2 rad at the middle joint (fingertips standing in front of the palm), thumb straight; "
            "closed: knuckles 1.45, middle joints 0.55, thumb pitch 0.6 and distal 0.3 rad, so the thumb "
            "tip and the fingertips converge in front of the palm (they meet at s = 0.87 with nothing in "
            "between). Frame: +Z the palm normal tilted 20 degrees towards the fingers (the fingertips "
            "and the thumb tip face each other along X), thumb on +X, origin at the asset's wrist. "
            "Pads: the thumb's distal link (+X) and the four fingertips (-X), so the sampler uses its "
            "thumb mode. The leader's torque limit (2 N m) squeezes about 12 N between thumb and fingers "
            "(the pads close about 0.17 m per leader radian; 11.7 N per side measured on a centred box "
            "at the end of closing); kp saturates it 0.03 rad before the target, damping = torque / "
            "2 rad/s. The asset gives every link 0.5 kg; kept as is.",
        ),
        RealGripperConfig(
            name="inspire_right_hand",
            family="other",
            asset=("robosuite", "models/assets/grippers/inspire_right_hand.xml"),
            format="mjcf",
            angle="radian",
            **_one_leader(INSPIRE_LEADER, INSPIRE_OPEN, INSPIRE_CLOSED),
            quat=INSPIRE_QUAT,
            pad_geoms=(
                "r_thumb_distal_col",
                *(f"r_{f}_distal_col" for f in INSPIRE_FINGERS),
            ),
            # Most of the hand's collision meshes are non-convex (vol/hull 0.22 for the thumb's
            # proximal_2 link, 0.35 thumb middle, 0.40 palm, 0.43 finger proximal links, 0.77-0.81
            # fingertips): one hull each. Decomposing the worst one (8 CoACD parts, 7 more MJX geoms,
            # 30 s of CoACD on a cold cache) left the descriptor and the labels of procedural objects
            # 0 and 1 (96 candidates) unchanged, and turned one of 31 on object 5 into a hold.
            convex_threshold=None,
            force_limit=2.0,
            kp=65.0,
            damping=1.0,
            follower_damping=0.05,
            notes="robosuite's Inspire right hand (five fingers, 12 hinges, no equality constraints in "
            "the asset; its 12 position actuators are dropped). One closing actuator on "
            "joint_r_index_proximal; the other eleven joints follow it through affine couplings "
            "(follower = ratio * leader + offset) that take every joint from its open to its closed "
            "value; the thumb's opposition yaw joint_r_thumb_proximal_1 is held at 1.28 rad (ratio 0; "
            "0.02 rad inside its limit), turned so the thumb points out of the palm between the index "
            "and middle fingertips. Open: fingers bent 0.5 rad at the knuckle and straight at the distal "
            "joint (fingertips standing in front of the palm), thumb straight; closed: knuckles 1.2, "
            "distal joints 0.6, thumb flexion 0.4 / 0.3 / 0.2 rad (proximal_2 / middle / distal), so the "
            "thumb tip closes onto the index and middle fingertips along X (it meets the index at s = "
            "0.81 and is within 2 mm of the middle fingertip's edge at s = 1; the ring and pinky tips "
            "stay 2 and 4 cm off and close on larger objects). With the thumb flexed 0.3 rad at every "
            "joint instead, 39 rather than 48 of 61 simulated grasps held on the thin procedural convex "
            "hull (object 5, seeds 0 and 1), the other objects unchanged. Frame: +Z the palm normal "
            "tilted 46 degrees towards the fingers (from 40 to 52 degrees the thumb pad faces the "
            "fingertips over its whole 30 mm along Z; below ~38 its centre is on -X of the wrist), "
            "thumb on +X, origin at the asset's wrist. Pads: the "
            "thumb's distal link (+X) and the four fingertips (-X), so the sampler uses its thumb "
            "mode. The leader's torque limit (2 N m) squeezes 11-12 N between thumb and fingertips "
            "(measured at the end of closing on 2, 4 and 6 cm wide boxes on an X slide at the open "
            "box's centre: 11.4, 11.1 and 12.0 N); kp saturates it 0.03 rad before the target, "
            "damping = torque / 2 rad/s. Masses as the asset gives them (0.1 kg per collision geom, "
            "plus its visual meshes at the default density: 0.10-0.14 kg a link, palm 0.50 kg).",
        ),
    )
}


def real_gripper_names() -> tuple[str, ...]:
    return tuple(CONFIGS)


def real_gripper(name: str, **changes) -> Gripper:
    """The shipped real gripper `name`; `changes` override config fields (e.g. mesh_scale)."""
    if name not in CONFIGS:
        raise GripperError(f"unknown real gripper {name!r}; choose from {sorted(CONFIGS)}")
    config = CONFIGS[name].replace(**changes) if changes else CONFIGS[name]
    return from_config(config)


def from_config(config: RealGripperConfig) -> Gripper:
    """Build a gripper from a config whose `asset` names a package file."""
    if config.asset is None:
        raise GripperError(
            f"{config.name}: the config names no asset; call import_urdf / import_mjcf with a path"
        )
    package, relative = config.asset
    source = f"{package}:{relative}"
    if config.format == "wsg50":
        folder = importers.package_dir(package) / relative
        spec, assets, root = wsg50.load(folder)
        return importers.assemble(spec, assets, root, config, what=f"WSG-50 from {source}", source=source)
    path = importers.package_file(package, relative)
    kind = config.format
    if kind == "auto":
        kind = "urdf" if path.suffix.lower() == ".urdf" else "mjcf"
    if kind == "urdf":
        return importers.import_urdf(path, config, source=source)
    return importers.import_mjcf(path, config, source=source)
