"""`parallel_2f`: a base blending a cube and a cylinder, two prismatic fingers, optional pads.

Paper appendix A. The finger is a tapered box (tip-to-bottom width ratio) leaning in or out by a
tilt angle; about half the samples carry a fingertip pad (square, round or triangular prism).
The slide joints are 0 when the innermost finger points touch and `stroke / 2` fully open, and
the right finger is coupled to the left by an equality constraint (one actuator closes both).
"""

from __future__ import annotations

import numpy as np

from procgrip._src import build

NAME = "parallel_2f"
PAD_SHAPES = ("square", "round", "triangle")
RGBA_BASE, RGBA_FINGER, RGBA_PAD = (0.55, 0.55, 0.6, 1), (0.25, 0.45, 0.8, 1), (0.95, 0.55, 0.15, 1)
FINGER_FORCE = 40.0  # N per finger, between a WSG-50 (80 N) and small electric grippers (20 N)
FINGER_SPEED = 0.15  # m/s, speed at full force: joint damping = force / speed
FINGER_KP = 4000.0  # N/m: force saturates 1 cm before the target
MIN_TIP_WIDTH = 0.006  # m: narrower fingertips (and their pads) give a sliver of a grasp box


def sample_params(rng: np.random.Generator, structure: np.random.Generator) -> dict:
    """Continuous parameters from `rng`; straight fingers and the pad choice from `structure`
    (fixed per seed)."""
    straight_or_tilted = structure.uniform()
    stroke = float(np.exp(rng.uniform(np.log(0.03), np.log(0.16))))
    # log-uniform: mostly short fingers, a few as long as the WSG-50's in pybullet_data (15 cm)
    length = float(np.exp(rng.uniform(np.log(0.02), np.log(0.16))))
    thickness = rng.uniform(0.006, 0.018)
    width = rng.uniform(0.006, 0.03)
    tip_ratio = rng.uniform(max(0.5, MIN_TIP_WIDTH / width), 1.0)
    params = {
        "stroke": stroke,
        "finger_length": length,
        "finger_thickness": thickness,
        "finger_width": width,
        "tip_ratio": tip_ratio,
        # rad, positive leans the tips inwards; most real jaws are straight, so 40% of draws are
        "tilt": rng.uniform(-0.06, 0.12) if straight_or_tilted >= 0.4 else 0.0,
        "base_height": rng.uniform(0.02, 0.09),
        "base_margin": rng.uniform(0.0, 0.03),
        "base_depth": rng.uniform(max(width, 0.03), 0.09),
        "base_blend": rng.uniform(2.0, 10.0),  # superellipse exponent: 2 = cylinder, large = cube
        "pad": None,
    }
    if structure.uniform() < 0.5:
        shape = PAD_SHAPES[int(structure.integers(len(PAD_SHAPES)))]
        params["pad"] = {
            "shape": shape,
            "length": rng.uniform(0.3, 0.6) * length,
            "width": rng.uniform(0.7, 1.0) * width * tip_ratio,
            "thickness": rng.uniform(0.002, 0.006),
        }
    return params


def _superellipse(a: float, b: float, p: float, n: int = 16) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, n, endpoint=False) + np.pi / n
    c, s = np.cos(t), np.sin(t)
    return np.stack([a * np.sign(c) * np.abs(c) ** (2 / p), b * np.sign(s) * np.abs(s) ** (2 / p)], -1)


def _tilt(vertices: np.ndarray, angle: float) -> np.ndarray:
    """Rotate about Y through the origin (the finger's inner bottom edge); +angle moves +Z towards +X."""
    c, s = np.cos(angle), np.sin(angle)
    x, y, z = vertices.T
    return np.stack([x * c + z * s, y, -x * s + z * c], -1)


def _left_finger(p: dict) -> tuple[np.ndarray, np.ndarray | None]:
    """Vertices of the left finger (inner face towards +X) and of its pad, in the finger body frame."""
    length, t, w, r = p["finger_length"], p["finger_thickness"], p["finger_width"], p["tip_ratio"]
    bottom = [(x, y, 0.0) for x in (-t, 0.0) for y in (-w / 2, w / 2)]
    top = [(x, y, length) for x in (-t * r, 0.0) for y in (-w * r / 2, w * r / 2)]
    finger = _tilt(np.array(bottom + top), p["tilt"])
    pad = p["pad"]
    if pad is None:
        return finger, None
    z1 = length - 0.1 * pad["length"]
    z0, zc = z1 - pad["length"], z1 - pad["length"] / 2
    if pad["shape"] == "square":
        yz = np.array([[-1, -1], [-1, 1], [1, -1], [1, 1]]) * [pad["width"] / 2, pad["length"] / 2]
    elif pad["shape"] == "round":
        yz = build.regular_polygon(min(pad["width"], pad["length"]) / 2, 12)
    else:
        yz = build.regular_polygon(min(pad["width"], pad["length"]) / 2, 3, phase=np.pi / 2)
    yz = yz + [0.0, zc]
    assert z0 >= 0
    face = np.column_stack([np.zeros(len(yz)), yz])
    out = face + [pad["thickness"], 0.0, 0.0]
    return finger, _tilt(np.concatenate([face - [1e-4, 0, 0], out]), p["tilt"])


def build_gripper(name: str, params: dict, seed: int | None):
    spec = build.new_spec(name)
    base = spec.worldbody.add_body(name="base")
    finger, pad = _left_finger(params)
    inner = max(finger[:, 0].max(), pad[:, 0].max() if pad is not None else -np.inf)
    finger, pad = finger - [inner, 0, 0], (pad - [inner, 0, 0] if pad is not None else None)
    outer = -min(finger[:, 0].min(), 0.0)  # how far the finger extends outwards from its inner point

    half_open = params["stroke"] / 2
    a = half_open + outer + params["base_margin"]
    outline = _superellipse(a, params["base_depth"] / 2, params["base_blend"])
    height = params["base_height"]
    build.add_mesh_geom(spec, base, "base_shell", build.prism_vertices(outline, 0.0, height), False, RGBA_BASE)

    joints, pads = [], []
    for side, label in ((-1, "left"), (1, "right")):
        mirror = np.array([-side, 1, 1])  # left finger geometry is authored for side -1
        body = base.add_body(name=f"{label}_finger", pos=[0, 0, height])
        joint = body.add_joint(
            name=f"{label}_slide",
            type=build.mujoco.mjtJoint.mjJNT_SLIDE,
            axis=[float(side), 0, 0],
            range=[-1e-3, half_open + 1e-3],
            damping=FINGER_FORCE / FINGER_SPEED,
            armature=build.SLIDE_ARMATURE,
        )
        joints.append(joint.name)
        build.add_mesh_geom(spec, body, f"{label}_finger_geom", finger * mirror, pad is None, RGBA_FINGER)
        if pad is None:
            pads.append(f"{label}_finger_geom")
        else:  # the pad is the grasping face; the finger behind it still collides
            build.add_mesh_geom(spec, body, f"{label}_pad", pad * mirror, True, RGBA_PAD)
            pads.append(f"{label}_pad")
    build.couple_joints(spec, "right_slide", "left_slide", 1.0)
    build.add_closing_actuator(spec, "close", "left_slide", half_open, 0.0, FINGER_KP, FINGER_FORCE)
    return build.finalize(
        spec=spec,
        name=name,
        family=NAME,
        joints=joints,
        open=[half_open, half_open],
        closed=[0.0, 0.0],
        pad_geoms=pads,
        seed=seed,
        params=params,
        source=f"procgrip.{NAME}",
    )
