"""Closing a gripper in free space with MuJoCo's C engine: the check that the actuation really closes."""

from __future__ import annotations

import mujoco
import numpy as np

from procgrip._src.errors import GripperError
from procgrip._src.gripper import Gripper

# Every shipped and procedural hand gets its joints at least 0.96 of the way from open to closed
# in 1 s (thirty-sixth session); a hand short of 0.8 would meet objects with less than the stroke
# its descriptor promises.
MIN_CLOSING_PROGRESS = 0.8


def simulate_closing(
    gripper: Gripper,
    duration: float = 1.0,
    ramp: float = 0.5,
    timestep: float = 0.002,
    every: int = 5,
    box: tuple[np.ndarray, np.ndarray] | None = None,
) -> dict[str, np.ndarray]:
    """Simulate closing with gravity off, base fixed, ctrl = s ramping 0 -> 1 over `ramp` seconds.

    `box` = (half sizes (3,), centre (3,)) in the base frame adds a fixed box obstacle that the
    fingers close on (contype 1, conaffinity 2, as objects use).

    Returns `time` (T,), `s` (T,), `q` (T, J) trajectory joint values, `pads` (T, P, 3) pad geom
    centres in the base frame, `penetration` () the deepest contact at the end, and `gap` (T,): mean X of the +X pads minus mean X of the -X pads,
    which shrinks as the hand closes. Sampled every `every` steps.
    """
    spec = gripper.spec()
    if box is not None:
        half, centre = box
        spec.worldbody.add_geom(
            name="obstacle", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(half), pos=list(centre), contype=1,
            conaffinity=2, condim=4,
        )
    model = spec.compile()
    model.opt.timestep = timestep
    model.opt.gravity[:] = 0.0
    model.opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    data = mujoco.MjData(model)
    qpos_index = gripper.joint_qpos_indices(model)
    data.qpos[qpos_index] = gripper.q(0.0)
    mujoco.mj_forward(model, data)
    pad_ids = np.array([model.geom(g).id for g in gripper.pad_geoms])
    sides = np.asarray(gripper.pad_sides)
    out = {"time": [], "s": [], "q": [], "pads": []}
    steps = int(round(duration / timestep))
    for step in range(steps + 1):
        s = min(1.0, data.time / ramp) if ramp > 0 else 1.0
        data.ctrl[:] = s
        if step % every == 0:
            out["time"].append(data.time)
            out["s"].append(s)
            out["q"].append(data.qpos[qpos_index].copy())
            out["pads"].append(data.geom_xpos[pad_ids].copy())
        mujoco.mj_step(model, data)
    result = {k: np.asarray(v) for k, v in out.items()}
    depths = [-c.dist for c in data.contact[: data.ncon]]
    result["penetration"] = np.asarray(max(depths, default=0.0))  # deepest contact at the end, m
    x = result["pads"][..., 0]
    result["gap"] = x[:, sides > 0].mean(1) - x[:, sides < 0].mean(1)
    return result


def closing_progress(gripper: Gripper, run: dict[str, np.ndarray]) -> np.ndarray:
    """(J,) how far each of `gripper.joints` got from open (0) to closed (1) at the end of a
    `simulate_closing` run; joints whose open and closed values are equal count as 1."""
    q_open, q_closed = np.asarray(gripper.open, np.float64), np.asarray(gripper.closed, np.float64)
    span = q_closed - q_open
    moves = np.abs(span) > 1e-9
    return np.where(moves, (run["q"][-1] - q_open) / np.where(moves, span, 1.0), 1.0)


def check_closing(
    gripper: Gripper,
    ramp: float = 0.5,
    duration: float = 1.0,
    timestep: float = 0.002,
    min_progress: float = MIN_CLOSING_PROGRESS,
) -> np.ndarray:
    """Close `gripper` in free space (`simulate_closing`: ctrl ramps 0 -> 1 over `ramp` s, held to
    `duration` s) and raise GripperError unless every joint gets at least `min_progress` of the way
    from its open to its closed value. The kinematic checks of `build.finalize` cannot see this: a
    hand whose actuators are too weak for its damping, or whose joints something holds, is a valid
    model that closes on nothing, and every grasp labelled with it fails.

    Returns the (J,) progress of `gripper.joints` (`closing_progress`)."""
    run = simulate_closing(gripper, duration=duration, ramp=ramp, timestep=timestep)
    if not (np.all(np.isfinite(run["q"])) and np.all(np.isfinite(run["gap"]))):
        raise GripperError(
            f"gripper {gripper.name!r}: closing in free space went unstable (non-finite joint values at "
            f"a {timestep} s timestep); check the joints' damping, armature and the actuator gains"
        )
    progress = closing_progress(gripper, run)
    short = [f"{joint} {p:.0%}" for joint, p in zip(gripper.joints, progress) if p < min_progress]
    if short:
        raise GripperError(
            f"gripper {gripper.name!r} does not close: in free space, with ctrl ramped to 1 over {ramp} s "
            f"and held until {duration} s, these joints get only part of the way from open to closed "
            f"(at least {min_progress:.0%} needed): {', '.join(short)}. The actuators may be too weak for "
            "the joints (force_limit, kp against damping and armature), or something holds the joints "
            "(joint ranges, couplings, the actuator's ctrlrange)"
        )
    return progress
