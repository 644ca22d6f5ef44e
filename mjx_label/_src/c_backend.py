"""The MuJoCo C backend of the grasp protocol: `mujoco.rollout` over grasps, threaded.

The whole `Protocol.schedule` is open-loop and the same for every grasp of one (gripper, object)
(the hand starts at the identity and the object mass is fixed), so it is one control table
(nstep, ncontrol) with `control_spec` = CTRL | XFRC_APPLIED | MOCAP_POS | MOCAP_QUAT (mujoco 3.17's
rollout sets those state parts from the table before every step): the gripper ctrl s, the tug and
weight forces on the object's COM (`xfrc_applied`, world frame), and the mocap target the weld drags
the hand to. Gravity stays 0 in the model; the object's weight during the shake is part of the
applied force (see `protocol`). No Python runs per step.

Each grasp starts from `place` (full physics state, zero warm start), so a grasp's label does not
depend on the batch, on the thread that ran it or on the order: the backend is deterministic.
Grasps whose open gripper collides with the object are not simulated.
"""

from __future__ import annotations

import os

import mujoco
import mujoco.rollout
import numpy as np

from mjx_label._src.protocol import Protocol, empty_outcomes, relative_pose, slip, verdict
from mjx_label._src.scene import Scene, place

CONTROL_SPEC = int(
    mujoco.mjtState.mjSTATE_CTRL
    | mujoco.mjtState.mjSTATE_XFRC_APPLIED
    | mujoco.mjtState.mjSTATE_MOCAP_POS
    | mujoco.mjtState.mjSTATE_MOCAP_QUAT
)
STATE_SPEC = int(mujoco.mjtState.mjSTATE_FULLPHYSICS)
CHUNK = 128  # grasps per rollout call (bounds the (chunk, nstep, nstate) state buffer)


def control_table(scene: Scene, protocol: Protocol) -> np.ndarray:
    """(nstep, ncontrol) the per-step inputs in `CONTROL_SPEC` layout for this scene."""
    m = scene.model
    ctrl, pos, quat, _, _ = protocol.schedule(protocol.step_times())
    force = protocol.object_forces_world(protocol.step_times(), float(m.body_mass[scene.object_body]))
    # fill a scratch MjData and read it back through mj_getState, so the layout is MuJoCo's own
    data = mujoco.MjData(m)
    table = np.zeros((protocol.nstep, mujoco.mj_stateSize(m, CONTROL_SPEC)))
    row = np.zeros(table.shape[1])
    for k in range(protocol.nstep):
        data.ctrl[:] = ctrl[k]
        data.xfrc_applied[:] = 0.0
        data.xfrc_applied[scene.object_body, :3] = force[k]
        data.mocap_pos[:] = 0.0
        data.mocap_quat[:] = (1.0, 0.0, 0.0, 0.0)
        data.mocap_pos[scene.mocap_id] = pos[k]
        data.mocap_quat[scene.mocap_id] = quat[k]
        mujoco.mj_getState(m, data, row, CONTROL_SPEC)
        table[k] = row
    return table


def _qpos_offset(model: mujoco.MjModel) -> int:
    """Index of qpos[0] in a FULLPHYSICS state vector (after the time)."""
    return mujoco.mj_stateSize(model, int(mujoco.mjtState.mjSTATE_TIME))


def simulate(
    scene: Scene,
    poses: np.ndarray,
    protocol: Protocol,
    threads: int | None = None,
    chunk: int = CHUNK,
) -> dict[str, np.ndarray]:
    """Run the protocol on every pose (T_obj_grasp, (n, 4, 4)); no collision filtering here.

    Returns {"success", "contacts_per_side", "slip_translation", "slip_rotation", "time_held",
    "final_relative_pose"} with n rows."""
    m = scene.model
    if abs(m.opt.timestep - protocol.timestep) > 1e-12:
        raise ValueError(
            f"scene timestep {m.opt.timestep} != protocol timestep {protocol.timestep}: build the scene "
            "with protocol.scene_options()"
        )
    if np.any(m.opt.gravity != 0):
        raise ValueError("the scene must have zero model gravity (the protocol applies the object's weight)")
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    n = len(poses)
    threads = max(1, int(threads or os.cpu_count() or 1))
    sides = tuple(scene.finger_geoms)
    out = empty_outcomes(n, len(sides))
    if n == 0:
        return out

    table = control_table(scene, protocol)[None]
    nstate = mujoco.mj_stateSize(m, STATE_SPEC)
    q0 = _qpos_offset(m)
    hq, oq = q0 + scene.hand_qpos, q0 + scene.object_qpos
    com = np.asarray(scene.obj.com, dtype=np.float64)
    ref_step = protocol.close_steps - 1
    dt = protocol.timestep
    disturb = protocol.duration - protocol.close_time

    side_of = np.full(m.ngeom, -1, dtype=np.int64)
    for j, s in enumerate(sides):
        side_of[scene.finger_geoms[s]] = j
    is_obj = np.zeros(m.ngeom, dtype=bool)
    is_obj[scene.object_geoms] = True

    datas = [mujoco.MjData(m) for _ in range(threads)]
    scratch = mujoco.MjData(m)
    with mujoco.rollout.Rollout(nthread=threads if threads > 1 else 0) as pool:
        for lo in range(0, n, chunk):
            idx = np.arange(lo, min(n, lo + chunk))
            init = np.zeros((len(idx), nstate))
            for r, i in enumerate(idx):
                place(scene, scratch, poses[i])
                mujoco.mj_getState(m, scratch, init[r], STATE_SPEC)
            states, _ = pool.rollout(
                m,
                datas,
                init,
                table,
                control_spec=CONTROL_SPEC,
                initial_warmstart=np.zeros((len(idx), m.nv)),
                nstep=protocol.nstep,
            )
            rel = relative_pose(states[:, :, hq : hq + 7], states[:, :, oq : oq + 7], com)
            # MuJoCo C answers an unstable step ("Nan, Inf or huge value in QACC") by resetting the
            # data to qpos0 and going on, so a blown-up rollout ends finite, its clock restarted,
            # with the object wherever qpos0 puts it. Its outcome says nothing about the grasp: make
            # it non-finite, as MJX's blow-ups are, so it counts as diverged and training skips it.
            restarted = np.any(np.diff(states[:, :, 0], axis=1) <= 0, axis=1)
            rel[restarted] = np.nan
            trans, rot = slip(rel[:, ref_step : ref_step + 1], rel[:, ref_step:], com)
            out_of = (trans > protocol.max_slip_translation) | (rot > protocol.max_slip_rotation)
            first = np.where(out_of.any(1), out_of.argmax(1), out_of.shape[1])
            out["time_held"][idx] = np.minimum(first * dt, disturb)
            out["slip_translation"][idx] = trans[:, -1]
            out["slip_rotation"][idx] = rot[:, -1]
            out["final_relative_pose"][idx] = rel[:, -1]
            for r, i in enumerate(idx):
                mujoco.mj_setState(m, scratch, states[r, -1], STATE_SPEC)
                mujoco.mj_kinematics(m, scratch)
                mujoco.mj_collision(m, scratch)
                nc = scratch.ncon
                if nc:
                    g1 = scratch.contact.geom1[:nc]
                    g2 = scratch.contact.geom2[:nc]
                    side = np.where(is_obj[g1], side_of[g2], np.where(is_obj[g2], side_of[g1], -1))
                    touching = (side >= 0) & (scratch.contact.dist[:nc] < 0)
                    pairs = np.unique(np.stack([g1, g2, side], 1)[touching], axis=0)
                    out["contacts_per_side"][i] = np.bincount(pairs[:, 2], minlength=len(sides))
    out["success"] = verdict(protocol, out["slip_translation"], out["slip_rotation"], out["contacts_per_side"])
    return out
