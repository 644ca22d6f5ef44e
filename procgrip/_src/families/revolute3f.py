"""`revolute_3f`: a cubic palm on a wrist block (wrist-to-palm ratio), two fingers on the -X edge
of the palm top and a thumb on the +X edge at the wrist centre line (Y = 0), 2 or 3 revolute
joints per finger (6 or 9 DOF), a random Z rotation of each of the two top fingers.

Open, the fingers lean outwards along X (thumb towards +X); closing interpolates every joint
linearly from open to closed. Each joint has its own position actuator fed the same s, so a
finger stopped by the object does not stop the others (the hand wraps around the object).
Closed angles are scaled so the fingertips reach the palm's centre line.
"""

from __future__ import annotations

import mujoco
import numpy as np

from procgrip._src import build
from procgrip._src.errors import GripperError

NAME = "revolute_3f"
RGBA_PALM, RGBA_LINK, RGBA_TIP = (0.55, 0.55, 0.6, 1), (0.3, 0.6, 0.45, 1), (0.25, 0.45, 0.8, 1)
FINGER_FORCE = 15.0  # N at each fingertip
TIP_SPEED = 0.15  # m/s at full torque
MAX_TRIES = 200


def _tip_path(lengths: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Planar chain: fingertip (inward x, z) for joint angles (..., J) about the finger's +Y."""
    cumulative = np.cumsum(angles, axis=-1)
    x = np.sum(lengths * np.sin(cumulative), axis=-1)
    z = np.sum(lengths * np.cos(cumulative), axis=-1)
    return np.stack([x, z], -1)


def _closing_is_clean(lengths, q_open, q_closed, reach) -> bool:
    """Tips move inwards monotonically, end near the centre line, and never dip below the palm."""
    s = np.linspace(0, 1, 41)[:, None]
    path = _tip_path(lengths, q_open + s * (q_closed - q_open))
    inward = np.diff(path[:, 0])
    return bool(np.all(inward > -1e-6) and path[:, 1].min() > 0.2 * lengths.sum() and path[-1, 0] >= 0.8 * reach)


def sample_params(rng: np.random.Generator, structure: np.random.Generator) -> dict:
    """Continuous parameters from `rng`; joints per finger from `structure` (fixed per seed)."""
    n_joints = int(structure.choice([2, 3]))
    palm = rng.uniform(0.05, 0.11)
    thickness = rng.uniform(0.008, 0.016)
    for _ in range(MAX_TRIES):
        lengths = rng.uniform(0.02, 0.05, size=n_joints) * (1.0 if n_joints == 2 else 0.8)
        # distal joints open slightly curled in, so no proximal link pokes inside the distal ones
        q_open = np.concatenate([[rng.uniform(-0.9, -0.15)], rng.uniform(0.0, 0.3, n_joints - 1)])
        curl = np.concatenate([[rng.uniform(0.4, 1.0)], rng.uniform(0.4, 1.1, n_joints - 1)])
        # tips stop short of the centre line, so the thumb does not pass through the fingers
        reach = (palm / 2 - thickness) * rng.uniform(0.75, 1.0)
        # scale the curl so the fingertip ends at the centre line: the first crossing, then bisection
        scales = np.linspace(0.0, 3.0, 301)
        tip_x = _tip_path(lengths, q_open + scales[:, None] * curl)[:, 0]
        crossing = np.flatnonzero(tip_x >= reach)
        if len(crossing) == 0:
            continue
        lo, hi = scales[crossing[0] - 1], scales[crossing[0]]
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if _tip_path(lengths, q_open + mid * curl)[0] < reach else (lo, mid)
        q_closed = q_open + hi * curl
        if _closing_is_clean(lengths, q_open, q_closed, reach):
            break
    else:
        raise GripperError("revolute_3f: no clean closing found for this seed")
    return {
        "joints_per_finger": n_joints,
        "palm_size": palm,
        "palm_height": rng.uniform(0.5, 1.0) * palm,
        "wrist_ratio": rng.uniform(0.4, 1.0),
        "wrist_height": rng.uniform(0.01, 0.05),
        "link_lengths": lengths.tolist(),
        "link_thickness": thickness,
        "link_width": rng.uniform(0.012, min(0.028, 0.3 * palm)),
        "finger_yaw": rng.uniform(-0.5, 0.5, size=2).tolist(),  # rad, the two top fingers
        "q_open": q_open.tolist(),
        "q_closed": q_closed.tolist(),
    }


def accept(gripper) -> bool:
    """Keep hands whose fingertips travel on visible arcs and whose grasp region shrinks to a
    useful half-open size (the official configs: about 0.4 of the open width)."""
    ratio = gripper.half_box[0][0] / gripper.open_box[0][0]
    return build.arc_rise(gripper) >= build.MIN_ARC_RISE and 0.3 <= ratio <= 0.8 and gripper.stroke >= 0.04


def build_gripper(name: str, params: dict, seed: int | None):
    p = params
    spec = build.new_spec(name)
    base = spec.worldbody.add_body(name="base")
    palm, wrist_h, palm_h = p["palm_size"], p["wrist_height"], p["palm_height"]
    wrist = p["wrist_ratio"] * palm
    build.add_box_geom(base, "wrist", [wrist / 2, wrist / 2, wrist_h / 2], False, RGBA_PALM, pos=[0, 0, wrist_h / 2])
    build.add_box_geom(
        base, "palm", [palm / 2, palm / 2, palm_h / 2], False, RGBA_PALM, pos=[0, 0, wrist_h + palm_h / 2]
    )
    top_z = wrist_h + palm_h
    lengths, t, w = np.asarray(p["link_lengths"]), p["link_thickness"], p["link_width"]
    reach = lengths.sum()
    edge = palm / 2 - t / 2
    spread = palm / 2 - w / 2 - 0.002
    # name, mount (x, y), yaw: the finger's local +X points at the palm's centre line
    fingers = [
        ("thumb", (edge, 0.0), np.pi),
        ("finger1", (-edge, -spread / 2 - w / 4), p["finger_yaw"][0]),
        ("finger2", (-edge, spread / 2 + w / 4), p["finger_yaw"][1]),
    ]
    torques = FINGER_FORCE * (reach - np.concatenate([[0.0], np.cumsum(lengths)[:-1]]))
    joints, opens, closeds, pads = [], [], [], []
    for label, (x, y), yaw in fingers:
        quat = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
        parent = base
        for k, length in enumerate(lengths):
            if k == 0:  # the proximal link hangs off the palm directly: a jointed parent/child pair
                body = base.add_body(name=f"{label}_link0", pos=[x, y, top_z], quat=quat)
            else:
                body = parent.add_body(name=f"{label}_link{k}", pos=[0, 0, lengths[k - 1]])
            jname = f"{label}_joint{k}"
            lo, hi = sorted((p["q_open"][k], p["q_closed"][k]))
            body.add_joint(
                name=jname, type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0], range=[lo - 0.05, hi + 0.05],
                damping=torques[k] / (TIP_SPEED / reach), armature=build.HINGE_ARMATURE,
            )
            joints.append(jname), opens.append(p["q_open"][k]), closeds.append(p["q_closed"][k])
            distal = k == len(lengths) - 1
            # links stop short of the next joint so neighbours do not overlap when the finger curls
            gap = 0.0 if distal else min(0.3 * length, t / 2)
            geom = f"{label}_link{k}_geom"
            build.add_box_geom(
                body, geom, [t / 2, w / 2, (length - gap) / 2], distal, RGBA_TIP if distal else RGBA_LINK,
                pos=[0, 0, (length - gap) / 2],
            )
            if distal:
                pads.append(geom)
            parent = body
            build.add_closing_actuator(
                spec, f"act_{jname}", jname, p["q_open"][k], p["q_closed"][k], torques[k] / 0.15, torques[k]
            )
    return build.finalize(
        spec=spec, name=name, family=NAME, joints=joints, open=opens, closed=closeds, pad_geoms=pads,
        symmetric=False, seed=seed, params=params, source=f"procgrip.{NAME}",
    )
