"""The grasp protocol and its MuJoCo C backend: schedule, sanity cases with known answers, outcomes."""

from __future__ import annotations

import time

import numpy as np
import pytest

import mjx_label
import procgrip
from mjx_label import Labels, Protocol, label_grasps
from mjx_label._src import c_backend
from mjx_label._src.protocol import PROTOCOL_VERSION
from mjx_label._src.scene import build_scene

BOX = (0.05, 0.04, 0.04)  # m: x (closing) narrower than the 10 cm stroke


@pytest.fixture(scope="module")
def gripper():
    g = procgrip.generate("parallel_2f", 1)
    assert 0.09 < g.stroke < 0.11
    return g


# ---- the schedule --------------------------------------------------------------------------------
def test_schedule_phases():
    p = Protocol()
    assert p.version == PROTOCOL_VERSION
    assert Protocol(shake_angle=0.3).version.startswith(PROTOCOL_VERSION + "+custom-")
    assert p.nstep == round(4.5 / 0.004) == 1125 and p.close_steps == 250
    t = p.step_times()
    ctrl, pos, quat, force, grav = p.schedule(t)
    assert ctrl[0] == 0.0 and np.isclose(ctrl[t.searchsorted(0.25)], 0.5, atol=0.01) and np.all(ctrl[t >= 0.5] == 1.0)
    closing = np.arange(p.nstep) < p.close_steps
    assert np.all(force[closing] == 0) and not grav[closing].any() and np.all(pos[closing] == 0)
    tugs = ~closing & (np.arange(p.nstep) < round(p.tug_time / p.timestep))
    assert np.allclose(np.linalg.norm(force[tugs], axis=1), p.tug_g) and not grav[tugs].any()
    assert np.allclose(force[t.searchsorted(1.25)], [0, 0, 1])
    assert np.allclose(force[t.searchsorted(1.75)], np.array([0, 2, 1]) / np.sqrt(5))
    shake = np.arange(p.nstep) >= round(p.tug_time / p.timestep)
    assert tugs.sum() == round(2.5 / p.timestep) and shake.sum() == round(1.0 / p.timestep)
    assert grav[shake].all() and np.all(force[shake] == 0)
    angle = 2 * np.arctan2(quat[:, 2], quat[:, 0])
    assert np.isclose(np.abs(angle).max(), p.shake_angle, rtol=0.05)
    assert np.isclose(np.abs(pos[:, 2]).max(), p.shake_translation, rtol=0.05)
    # smooth: the target starts and ends the shake at rest, no jumps
    assert abs(angle[shake][0]) < 1e-3 and abs(angle[-1]) < 1e-2
    assert np.abs(np.diff(angle)).max() < 2 * np.pi * p.shake_frequency * p.shake_angle * p.timestep * 2.0
    # scalar input
    s, mp, mq, f, g = p.schedule(1.3)
    assert s == 1.0 and mp.shape == (3,) and mq.shape == (4,) and f.shape == (3,) and g == False  # noqa: E712


# ---- sanity cases with known answers ----------------------------------------------------------
def test_centred_box_is_held(gripper, box_factory, centred):
    labels = label_grasps(gripper, box_factory(BOX), centred, threads=1)
    assert isinstance(labels, Labels)
    assert labels.success.tolist() == [True]
    assert not labels.initial_collision[0]
    assert np.all(labels.contacts_per_side > 0)
    assert labels.slip_translation[0] < 0.01 and labels.slip_rotation[0] < 0.1
    assert labels.time_held[0] == pytest.approx(Protocol().duration - Protocol().close_time)
    assert labels.protocol_version == PROTOCOL_VERSION and labels.backend == "c"  # auto on CPU


def test_closing_on_air_fails(gripper, box_factory):
    far = np.eye(4)
    far[:3, 3] = (0.0, 0.0, 0.5)  # the object 0.5 m behind the palm
    labels = label_grasps(gripper, box_factory(BOX), far[None], threads=1)
    assert labels.success.tolist() == [False]
    assert not labels.initial_collision[0]
    assert np.all(labels.contacts_per_side == 0)


def test_wider_than_stroke_collides_or_fails(gripper, box_factory, centred):
    wide = box_factory((gripper.stroke + 0.02, 0.04, 0.04), name="wide")
    labels = label_grasps(gripper, wide, centred, threads=1)
    assert labels.success.tolist() == [False]
    assert labels.initial_collision[0] or np.any(labels.contacts_per_side == 0)


def test_too_heavy_slips(gripper, box_factory, centred):
    # 2000 x ACRONYM's density: 24 kg, a weight (235 N) above what 40 N drives can hold by friction
    heavy = box_factory(BOX, density=150.0 * 2000, name="heavy")
    labels = label_grasps(gripper, heavy, centred, threads=1)
    assert labels.success.tolist() == [False]
    assert labels.slip_translation[0] > Protocol().max_slip_translation
    assert labels.time_held[0] < Protocol().duration - Protocol().close_time


def test_a_rollout_that_blows_up_counts_as_diverged(gripper, box_factory, centred):
    """MuJoCo C resets an unstable simulation to qpos0 and carries on, which would end finite and
    look like a dropped object; the C backend must report it as diverged (non-finite), like MJX."""
    protocol = Protocol(tug_g=1e8)  # a tug no contact can hold: QACC overflows during the tugs
    scene = build_scene(gripper, box_factory(BOX), protocol.scene_options())
    out = c_backend.simulate(scene, centred, protocol, threads=1)
    assert np.isnan(out["slip_translation"]).all() and np.isnan(out["final_relative_pose"]).all()
    assert not out["success"].any()
    assert mjx_label._src.shards.diverged([True], out["slip_translation"], out["slip_rotation"]).all()


def test_unknown_backend_is_refused(gripper, box_factory, centred):
    with pytest.raises(ValueError, match="unknown backend"):
        label_grasps(gripper, box_factory(BOX), centred, backend="isaac")


def test_auto_backend_is_c_on_cpu():
    from mjx_label._src.protocol import resolve_backend

    assert resolve_backend("auto") == "c"  # the tests run on XLA CPU
    assert resolve_backend("mjx") == "mjx"


# ---- sampled candidates: shapes, determinism, throughput ----------------------------------------
@pytest.fixture(scope="module")
def sampled(gripper):
    obj = mjx_label.load_object("procedural", 0)
    scene = build_scene(gripper, obj, Protocol().scene_options())
    cands = mjx_label.sample_candidates(gripper, obj, 64, 0, scene=scene)
    return obj, scene, cands


def test_outcome_shapes_and_determinism(gripper, sampled):
    obj, scene, cands = sampled
    start = time.perf_counter()
    a = label_grasps(gripper, obj, cands, threads=2, scene=scene)
    seconds = time.perf_counter() - start
    n = len(cands)
    assert a.success.shape == (n,) and a.success.dtype == bool
    assert a.contacts_per_side.shape == (n, len(scene.finger_geoms)) == (n, 2)
    assert a.slip_translation.shape == a.slip_rotation.shape == a.time_held.shape == (n,)
    assert a.final_relative_pose.shape == (n, 4, 4)
    assert np.array_equal(a.initial_collision, cands.collides)
    assert not a.success[a.initial_collision].any()
    assert np.all(a.simulated == ~a.initial_collision)
    assert np.all(np.isfinite(a.slip_translation[a.simulated]))
    print(f"\n64 candidates, 2 threads: {n / seconds:.0f} labelled grasps/s "
          f"({a.simulated.sum() / a.sim_seconds:.0f} simulated grasps/s), positives {a.success.mean():.2f}")
    # same inputs, same labels; and independent of threads / batch order
    b = label_grasps(gripper, obj, cands.poses, collides=cands.collides, threads=1, scene=scene)
    for field in ("success", "contacts_per_side", "slip_translation", "slip_rotation", "time_held"):
        assert np.array_equal(getattr(a, field), getattr(b, field), equal_nan=True), field
    sim = np.flatnonzero(a.simulated)[::-1][:8]
    c = c_backend.simulate(scene, cands.poses[sim], Protocol(), threads=2)
    assert np.array_equal(c["success"], a.success[sim])
    assert np.array_equal(c["slip_translation"], a.slip_translation[sim])


def test_recomputed_collision_flags_match(gripper, sampled):
    obj, scene, cands = sampled
    few = cands.poses[:6]
    labels = label_grasps(gripper, obj, few, threads=2, scene=scene)
    assert np.array_equal(labels.initial_collision, cands.collides[:6])


def test_phase_boundaries_must_fall_on_steps():
    with pytest.raises(ValueError, match="close_time = 1.0 s is not a positive whole number of timesteps"):
        Protocol(timestep=0.003)
    with pytest.raises(ValueError, match="tug_duration"):
        Protocol(tug_duration=0.501)
    with pytest.raises(ValueError, match="timestep must be > 0"):
        Protocol(timestep=0.0)
    assert Protocol(timestep=0.002).nstep == 2250
