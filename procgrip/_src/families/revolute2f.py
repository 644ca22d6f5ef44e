"""`revolute_2f`: base, left/right mid link, left/right top link on 4 revolute joints, an optional
outer link per side (as on Robotiq 2F / OnRobot RG) and optional fingertip cylinders.

Two closing modes (paper appendix A): `parallel`, top:mid = 1:-1 (the top links keep their
orientation, so the tips stay parallel and travel on an arc), and `pinch`, top:mid = 1:1 (the
tips turn twice as fast and meet at their ends). One actuator drives the left mid joint; the
other joints follow through equality constraints, so the coupling holds in the physics.
Joint angles are 0 with the links upright; positive angles turn the fingers inwards.
"""

from __future__ import annotations

import mujoco
import numpy as np

from procgrip._src import build
from procgrip._src.errors import GripperError

NAME = "revolute_2f"
MODES = {"parallel": -1.0, "pinch": 1.0}  # top-joint / mid-joint ratio
RGBA_BASE, RGBA_MID, RGBA_TOP, RGBA_TIP = (
    (0.55, 0.55, 0.6, 1),
    (0.3, 0.6, 0.45, 1),
    (0.25, 0.45, 0.8, 1),
    (0.95, 0.55, 0.15, 1),
)
FINGER_FORCE = 30.0  # N at the fingertip
TIP_SPEED = 0.25  # m/s at full torque
CYLINDER_SIDES = 12  # fingertip cylinders are convex prisms: MJX has no cylinder-box/mesh collision


def sample_params(rng: np.random.Generator, structure: np.random.Generator) -> dict:
    """Continuous parameters from `rng`; mode, outer link and tip cylinders from `structure`."""
    mode = ("parallel", "pinch")[int(structure.integers(2))]
    has_tip = structure.uniform() < 0.5
    # the outer link makes a parallelogram with the mid link, which only holds the top link's
    # orientation, i.e. the parallel mode
    outer_link = mode == "parallel" and structure.uniform() < 0.5
    top_thickness = rng.uniform(0.006, 0.016)
    tip_radius = rng.uniform(0.003, 0.008) if has_tip else 0.0
    return {
        "mode": mode,
        "base_height": rng.uniform(0.03, 0.09),
        "base_depth": rng.uniform(0.035, 0.08),
        "pivot_offset": top_thickness / 2 + tip_radius + rng.uniform(0.004, 0.04),
        "mid_length": rng.uniform(0.04, 0.09),
        "mid_thickness": rng.uniform(0.006, 0.016),
        "top_length": rng.uniform(0.025, 0.06),
        "top_thickness": top_thickness,
        "width": rng.uniform(0.012, 0.035),
        "tip_radius": tip_radius,
        "outer_link": outer_link,
        "opening": rng.uniform(0.5, 1.2) if mode == "parallel" else rng.uniform(0.35, 0.8),  # rad
    }


def _top_points(p: dict) -> np.ndarray:
    """Outline points (N, 2) of the top link (and tip cylinder) in its joint frame, (x, z)."""
    t, length, r = p["top_thickness"], p["top_length"], p["tip_radius"]
    pts = [(-t / 2, 0), (t / 2, 0), (-t / 2, length), (t / 2, length)]
    if r > 0:
        pts += [tuple(q) for q in build.regular_polygon(r, CYLINDER_SIDES) + [t / 2, length - r]]
    return np.array(pts, dtype=np.float64)


def _rotation(angle: float) -> np.ndarray:
    """Rotation about +Y acting on (x, z) row vectors: +angle turns +Z towards +X."""
    return np.array([[np.cos(angle), np.sin(angle)], [-np.sin(angle), np.cos(angle)]])


def _innermost_x(p: dict, theta: float) -> float:
    """X of the left finger's innermost point (top link, tip, or mid link) at mid angle theta."""
    phi = theta * (1.0 + MODES[p["mode"]])  # absolute angle of the top link
    tip_of_mid = np.array([np.sin(theta), np.cos(theta)]) * p["mid_length"]
    top = _top_points(p) @ _rotation(phi).T + tip_of_mid
    t = p["mid_thickness"] / 2
    mid = np.array([(-t, 0), (t, 0), (-t, p["mid_length"]), (t, p["mid_length"])]) @ _rotation(theta).T
    return float(np.concatenate([top, mid])[:, 0].max() - p["pivot_offset"])


def closing_angles(p: dict) -> tuple[float, float]:
    """(open, closed) mid-joint angles: closed is where the two fingers first touch at X = 0."""
    lo, hi = -0.2, 1.4
    if _innermost_x(p, lo) >= 0 or _innermost_x(p, hi) <= 0:
        raise GripperError(f"revolute_2f parameters give fingers that cannot meet: {p}")
    for _ in range(60):  # bisection: innermost X rises with the mid angle over this range
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _innermost_x(p, mid) < 0 else (lo, mid)
    closed = 0.5 * (lo + hi)
    return closed - p["opening"], closed


def accept(gripper) -> bool:
    """Keep draws whose fingertips visibly travel on an arc (an opening symmetric about upright
    hides the arc from the descriptor)."""
    return build.arc_rise(gripper) >= build.MIN_ARC_RISE


def build_gripper(name: str, params: dict, seed: int | None):
    p = params
    theta_open, theta_closed = closing_angles(p)
    ratio = MODES[p["mode"]]
    spec = build.new_spec(name)
    base = spec.worldbody.add_body(name="base")
    half_x = p["pivot_offset"] + p["mid_thickness"] + (0.012 if p["outer_link"] else 0.004)
    height = p["base_height"]
    build.add_box_geom(
        base, "base_shell", [half_x, p["base_depth"] / 2, height / 2], False, RGBA_BASE, pos=[0, 0, height / 2]
    )
    reach = p["mid_length"] + p["top_length"]
    torque = FINGER_FORCE * reach
    damping = torque / (TIP_SPEED / reach)
    lo_mid, hi_mid = sorted((theta_open, theta_closed))
    top_range = sorted((ratio * theta_open, ratio * theta_closed))
    w = p["width"]

    joints, opens, closeds, pads = [], [], [], []

    def add_joint(body, jname, axis, rng_, q_open, q_closed):
        # The driven joint carries the damping that caps the tip speed; the followers, moved
        # through the equality constraints, only a little (their damping would add up).
        driven = jname == "left_mid_joint"
        body.add_joint(
            name=jname, type=mujoco.mjtJoint.mjJNT_HINGE, axis=axis, range=[rng_[0] - 0.05, rng_[1] + 0.05],
            damping=damping if driven else 0.02 * damping, armature=build.HINGE_ARMATURE,
        )
        joints.append(jname), opens.append(q_open), closeds.append(q_closed)

    for side, label in ((-1, "left"), (1, "right")):
        axis = [0, -float(side), 0]  # +angle turns the finger towards the centre on both sides
        mid = base.add_body(name=f"{label}_mid", pos=[side * p["pivot_offset"], 0, height])
        add_joint(mid, f"{label}_mid_joint", axis, (lo_mid, hi_mid), theta_open, theta_closed)
        build.add_box_geom(
            mid, f"{label}_mid_geom", [p["mid_thickness"] / 2, w / 2, p["mid_length"] / 2], False, RGBA_MID,
            pos=[0, 0, p["mid_length"] / 2],
        )
        top = mid.add_body(name=f"{label}_top", pos=[0, 0, p["mid_length"]])
        add_joint(top, f"{label}_top_joint", axis, top_range, ratio * theta_open, ratio * theta_closed)
        build.add_box_geom(
            top, f"{label}_top_geom", [p["top_thickness"] / 2, w / 2, p["top_length"] / 2], True, RGBA_TOP,
            pos=[0, 0, p["top_length"] / 2],
        )
        pads.append(f"{label}_top_geom")
        if p["tip_radius"] > 0:
            ring = build.regular_polygon(p["tip_radius"], CYLINDER_SIDES)
            xz = ring + [-side * p["top_thickness"] / 2, p["top_length"] - p["tip_radius"]]
            verts = np.concatenate([np.column_stack([xz[:, 0], np.full(len(xz), y), xz[:, 1]]) for y in (-w / 2, w / 2)])
            build.add_mesh_geom(spec, top, f"{label}_tip", verts, True, RGBA_TIP)
            pads.append(f"{label}_tip")
        if p["outer_link"]:
            # The four-bar's outer bar: two plates beside the mid link, pivoting `offset` further out
            # on the base, as long as the mid link and turning with it (coupled 1:1), so the top
            # link, which carries a knuckle reaching out to the plates' ends, stays upright.
            offset = p["mid_thickness"] + 0.006
            outer = base.add_body(name=f"{label}_outer", pos=[side * (p["pivot_offset"] + offset), 0, height])
            add_joint(outer, f"{label}_outer_joint", axis, (lo_mid, hi_mid), theta_open, theta_closed)
            wo = 0.25 * w
            for k, y in enumerate((-(w / 2 + wo / 2 + 0.001), w / 2 + wo / 2 + 0.001)):
                build.add_box_geom(
                    outer, f"{label}_outer_geom{k}", [0.003, wo / 2, p["mid_length"] / 2 - 0.002], False, RGBA_MID,
                    pos=[0, y, p["mid_length"] / 2],
                )
            knuckle = offset + 0.003 - p["top_thickness"] / 2
            build.add_box_geom(
                top, f"{label}_knuckle", [knuckle / 2, w / 2, 0.003], False, RGBA_MID,
                pos=[side * (p["top_thickness"] / 2 + knuckle / 2), 0, 0.003],
            )
    for jname in joints[1:]:
        lead_ratio = ratio if "top" in jname else 1.0
        build.couple_joints(spec, jname, "left_mid_joint", lead_ratio)
    build.add_closing_actuator(spec, "close", "left_mid_joint", theta_open, theta_closed, torque / 0.15, torque)
    return build.finalize(
        spec=spec, name=name, family=NAME, joints=joints, open=opens, closed=closeds, pad_geoms=pads,
        seed=seed, params=params, source=f"procgrip.{NAME}",
    )
