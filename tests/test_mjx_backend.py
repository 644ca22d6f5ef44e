"""The MJX backend: fixed-topology convex pieces, sanity cases, agreement with C, one compile per
gripper across objects and runs, and sharding over (fake) devices.

Every MJX rollout runs in one subprocess with two fake CPU devices (`mjx_scenarios.py`), so the
suite pays one XLA CPU compile of the rollout (about a minute) and every check runs on the sharded
path; one device is its degenerate case (a 1-slot-per-call mesh of one). The C references run here.
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
from pathlib import Path

import mjx_scenarios
import numpy as np
import pytest
from mjx_scenarios import MJX, SHORT

import mjx_label
import procgrip
from mjx_label import label_grasps
from mjx_label._src import mjx_backend
from mjx_label._src.convex import convex_template, template_sizes


@pytest.fixture(scope="module")
def gripper():
    return mjx_scenarios.gripper()


# ---- fixed-topology convex pieces ---------------------------------------------------------------
@pytest.mark.parametrize("kind", ["box", "cylinder", "random"])
def test_convex_template_is_exact_and_fixed_shape(kind):
    import trimesh

    rng = np.random.default_rng(0)
    if kind == "box":
        points = trimesh.creation.box(extents=(0.03, 0.05, 0.02)).vertices
    elif kind == "cylinder":
        points = trimesh.creation.cylinder(radius=0.02, height=0.05, sections=16).vertices
    else:
        points = rng.normal(size=(32, 3)) * 0.02
    v = 32
    faces, edges, poly = template_sizes(v)
    c = convex_template(points, v)
    assert c["vert"].shape == (v, 3) and c["face"].shape == (faces, poly, 3)
    assert c["face_normal"].shape == (faces, 3) and c["edge"].shape == (edges, 2)
    assert c["edge_face_normal"].shape == (edges, 2, 3)
    # same support function as the points: padding adds nothing, drops nothing
    dirs = rng.normal(size=(200, 3))
    assert np.allclose((dirs @ c["vert"].T).max(1), (dirs @ np.asarray(points).T).max(1))
    # every face is a plane of the hull with an outward unit normal, all vertices behind it
    n = c["face_normal"]
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0)
    offset = np.einsum("fj,fj->f", n, c["face"][:, 0])
    assert np.allclose(np.einsum("fj,fpj->fp", n, c["face"]), offset[:, None], atol=1e-9)
    assert np.all(c["vert"] @ n.T <= offset[None] + 1e-9)
    # coplanar triangles merged: a box has 6 distinct faces, 12 edges
    if kind == "box":
        assert len(np.unique(np.round(n, 6), axis=0)) == 6
        assert len({tuple(e) for e in c["edge"].tolist()}) == 12


def test_convex_template_rejects_bad_pieces():
    with pytest.raises(ValueError, match="more than"):
        on_sphere = np.random.default_rng(1).normal(size=(200, 3))
        convex_template(on_sphere / np.linalg.norm(on_sphere, axis=1, keepdims=True), 32)
    flat = np.c_[np.random.default_rng(2).normal(size=(10, 2)), np.zeros(10)]
    with pytest.raises(ValueError, match="hull"):
        convex_template(flat, 32)


# ---- the MJX rollouts, on two fake devices ------------------------------------------------------
@pytest.fixture(scope="module")
def mjx(tmp_path_factory):
    """The results of `mjx_scenarios.main` (one compile on two fake CPU devices) and its folder."""
    out = tmp_path_factory.mktemp("mjx")
    # (XLA_FLAGS replaced, not appended to: conftest's unoptimised XLA would slow the rollouts 1.7x)
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu")
    run = subprocess.run([sys.executable, mjx_scenarios.__file__, str(out)], env=env, capture_output=True,
                         text=True, timeout=900, check=False)
    assert run.returncode == 0, run.stderr[-3000:]
    return pickle.loads((out / "results.pkl").read_bytes()), out


def test_batches_shard_over_two_devices(mjx):
    res, _ = mjx
    assert res["devices"] == 2
    # 8 grasps a call stay 8 on two devices (2 slots of 4, batch, slots, slot size), not rounded up to 16
    assert res["small_batch"] == (8, 2, 4)


def test_centred_box_is_held(mjx):
    labels = mjx[0]["centred"]
    assert labels.backend == "mjx"
    assert labels.success.tolist() == [True]
    assert np.all(labels.contacts_per_side > 0)
    assert labels.slip_translation[0] < 0.01
    assert labels.time_held[0] == pytest.approx(SHORT.duration - SHORT.close_time)


def test_sanity_cases_and_no_recompilation_across_objects(mjx):
    res, _ = mjx
    air, wide, heavy, sphere = (res[k] for k in ("air", "wide", "heavy", "sphere"))
    assert air.success.tolist() == [False] and np.all(air.contacts_per_side == 0)
    assert wide.success.tolist() == [False]
    assert wide.initial_collision[0] or np.any(wide.contacts_per_side == 0)
    assert heavy.success.tolist() == [False]
    assert heavy.slip_translation[0] > SHORT.max_slip_translation
    assert len(sphere) == 12
    # four more objects of other shapes, sizes and masses, a mixed call and a label run: still the
    # one compile
    assert res["compiles_at_end"] == res["compiles_after_first"] == 1


def test_rollout_matmuls_run_at_full_float32(mjx):
    """XLA's GPU default would round these dots to TF32 (BUILD_NOTES: 9x more diverged rollouts).
    A few of MJX's collision dots ask for "high" (3-pass bf16, about float32) themselves; none may
    be left at the default."""
    dots = mjx[0]["dots"]
    highest = [line for line in dots if "operand_precision={highest,highest}" in line]
    assert dots and all("operand_precision={high" in line for line in dots)
    assert len(highest) > len(dots) / 2


def test_mjx_agrees_with_c(gripper, mjx):
    """The same grasps on both backends (the box's and the capsule's in one MJX batch); the agreement
    at scale is measured by bench_label."""
    res, _ = mjx
    agree = total = 0
    for index, m, poses in zip(mjx_scenarios.AGREEMENT_OBJECTS, res["agreement"], res["agreement_poses"], strict=True):
        obj, cands = mjx_scenarios.agreement_candidates(gripper, index)
        np.testing.assert_array_equal(cands.poses, poses)  # the subprocess labelled these grasps
        c = label_grasps(gripper, obj, cands, backend="c", protocol=SHORT)
        assert np.array_equal(m.initial_collision, c.initial_collision)
        sim = m.simulated
        agree += int((m.success[sim] == c.success[sim]).sum())
        total += int(sim.sum())
        held = sim & m.success & c.success
        # where both hold, the object ends in the same place in the hand (float32 vs float64) along
        # the closing axis (hand X); in the pads' plane a held body may slide or roll while the pads
        # close and under the tugs: the capsule by up to 1.4 cm, the 50 g box (gx-5) by up to 6 mm
        # on 1 of 21 grasps (the 7 g box of gx-4 stayed within 5 mm), all far inside the 2 cm bound
        final_m, final_c = m.final_relative_pose[held][:, :3, 3], c.final_relative_pose[held][:, :3, 3]
        assert np.allclose(final_m[:, 0], final_c[:, 0], atol=5e-3)
        if index == 0:
            assert np.allclose(final_m, final_c, atol=1e-2)
        assert np.allclose(m.slip_translation[held], c.slip_translation[held], atol=1e-2)
    assert total >= 10
    assert agree / total >= 0.8, f"MJX and C agree on {agree}/{total}"


def test_objects_with_more_pieces_than_the_template_are_refused(gripper, centred):
    mug = mjx_label.load_object("procedural", 8)
    assert int(np.sum(mug.piece_mask)) > 1
    before = mjx_backend.compile_count()
    with pytest.raises(ValueError, match="max_pieces"):
        label_grasps(gripper, mug, centred, **MJX)
    assert mjx_backend.compile_count() == before  # refused before compiling anything


def test_object_fields_for_a_hand_whose_first_meshes_are_visual():
    """The Fourier hand's first meshes are visual only (MJX keeps no convex data for them): the
    object's convex pieces must take the type of the template's own object mesh."""
    try:
        hand = procgrip.real_gripper("fourier_right_hand")
    except procgrip.GripperError as err:  # robosuite's assets are not installed
        pytest.skip(str(err))
    template = mjx_backend.template_model(hand, SHORT, max_pieces=1)
    assert template.model._impl.mesh_convex[0] is None  # the case this guards
    box = mjx_label.load_object("procedural", 0)
    fields = mjx_backend.object_fields(template, mjx_label.build_scene(hand, box, SHORT.scene_options()))
    (piece,) = fields["object_convex"]
    assert type(piece) is type(template.model._impl.mesh_convex[int(template.object_meshes[0])])


def test_label_run_on_mjx_compiles_once_per_gripper(mjx):
    res, out = mjx
    summary = res["run"]
    assert summary["backend"] == "mjx" and summary["shards"]["labelled"] == 1
    assert summary["compiles"] == 0  # the labeller compiled by the first call is reused
    shard = mjx_label.read_shard(next(Path(out / "run").glob("g0000_*_o00000-00002.npz")))
    assert shard["meta"]["backend"] == "mjx" and len(shard["success"]) == 8 * len(mjx_scenarios.RUN_OBJECTS)
