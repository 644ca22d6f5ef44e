"""Closing a gripper in free space with MuJoCo's C engine: the check that the actuation really closes."""

from __future__ import annotations

import mujoco
import numpy as np

from procgrip._src.gripper import Gripper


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
