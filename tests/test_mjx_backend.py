"""The MJX backend: fixed-topology convex pieces, sanity cases, agreement with C, one compile per
gripper across objects and runs, and sharding over (fake) devices.

All MJX tests share one compiled rollout (same gripper, protocol, batch size and a one-piece
template), so the suite pays one compile on XLA CPU; the sharding test pays one more in a
subprocess with two fake CPU devices.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import mjx_label
import procgrip
from mjx_label import Protocol, label_grasps
from mjx_label._src import mjx_backend
from mjx_label._src.convex import convex_template, template_sizes

BOX = (0.05, 0.04, 0.04)
# a short protocol (1.4 s): same phases, fewer steps, so XLA CPU runs it in seconds
SHORT = Protocol(close_time=0.6, close_ramp=0.3, tug_duration=0.1, shake_duration=0.3)
MJX = {"backend": "mjx", "protocol": SHORT, "batch_size": 8, "max_pieces": 1}


@pytest.fixture(scope="module")
def gripper():
    return procgrip.generate("parallel_2f", 1)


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


# ---- sanity cases on the MJX backend; one compile for all objects -------------------------------
@pytest.fixture(scope="module")
def compiled(gripper, box_factory, centred):
    """Label the centred box once (compiles); returns the compile count after it."""
    labels = label_grasps(gripper, box_factory(BOX), centred, **MJX)
    return mjx_backend.compile_count(), labels


def test_centred_box_is_held(compiled):
    _, labels = compiled
    assert labels.backend == "mjx"
    assert labels.success.tolist() == [True]
    assert np.all(labels.contacts_per_side > 0)
    assert labels.slip_translation[0] < 0.01
    assert labels.time_held[0] == pytest.approx(SHORT.duration - SHORT.close_time)


def test_sanity_cases_and_no_recompilation_across_objects(gripper, box_factory, compiled, centred):
    count, _ = compiled
    far = np.eye(4)
    far[:3, 3] = (0.0, 0.0, 0.5)
    air = label_grasps(gripper, box_factory(BOX), far[None], **MJX)
    assert air.success.tolist() == [False] and np.all(air.contacts_per_side == 0)

    wide = box_factory((gripper.stroke + 0.02, 0.04, 0.04), name="wide")
    w = label_grasps(gripper, wide, centred, **MJX)
    assert w.success.tolist() == [False]
    assert w.initial_collision[0] or np.any(w.contacts_per_side == 0)

    heavy = box_factory(BOX, density=150.0 * 2000, name="heavy")
    h = label_grasps(gripper, heavy, centred, **MJX)
    assert h.success.tolist() == [False]
    assert h.slip_translation[0] > SHORT.max_slip_translation

    sphere = mjx_label.load_object("procedural", 2)  # a different shape, mass and piece
    s = label_grasps(gripper, sphere, mjx_label.sample_candidates(gripper, sphere, 12, 0), **MJX)
    assert len(s) == 12
    # four more objects of other shapes, sizes and masses: still the one compile
    assert mjx_backend.compile_count() == count


def test_rollout_matmuls_run_at_full_float32(gripper, compiled):
    """XLA's GPU default would round these dots to TF32 (BUILD_NOTES: 9x more diverged rollouts).
    A few of MJX's collision dots ask for "high" (3-pass bf16, about float32) themselves; none may
    be left at the default."""
    lab = mjx_backend.labeller(gripper, SHORT, 8, 1)
    dots = [line for line in lab._compiled.as_text().splitlines() if " dot(" in line]
    highest = [line for line in dots if "operand_precision={highest,highest}" in line]
    assert dots and all("operand_precision={high" in line for line in dots)
    assert len(highest) > len(dots) / 2


def test_mjx_agrees_with_c(gripper, compiled):
    """The same grasps on both backends; the agreement at scale is measured by bench_label."""
    agree = total = 0
    for index in (0, 3):  # box, capsule
        obj = mjx_label.load_object("procedural", index)
        cands = mjx_label.sample_candidates(gripper, obj, 24, 1)
        m = label_grasps(gripper, obj, cands, **MJX)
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


def test_objects_with_more_pieces_than_the_template_are_refused(gripper, compiled, centred):
    mug = mjx_label.load_object("procedural", 8)
    assert int(np.sum(mug.piece_mask)) > 1
    with pytest.raises(ValueError, match="max_pieces"):
        label_grasps(gripper, mug, centred, **MJX)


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


def test_label_run_on_mjx_compiles_once_per_gripper(tmp_path, gripper, compiled):
    objects = [mjx_label.load_object("procedural", i) for i in (0, 2, 3)]
    summary = mjx_label.label_run(
        tmp_path / "run", [gripper], objects, 8, seed=0, backend="mjx", objects_per_shard=1,
        protocol=SHORT, progress=False, batch_size=8, max_pieces=1,
    )
    assert summary["backend"] == "mjx" and summary["shards"]["labelled"] == 3
    assert summary["compiles"] == 0  # the labeller compiled by the fixture is reused
    shard = mjx_label.read_shard(next((tmp_path / "run").glob("g0000_*_o00001-00002.npz")))
    assert shard["meta"]["backend"] == "mjx" and len(shard["success"]) == 8


# ---- sharding over devices ---------------------------------------------------------------------
SHARDED = textwrap.dedent(
    """
    import json, sys
    import jax
    import numpy as np
    import mjx_label, procgrip
    from mjx_label import Protocol, label_grasps
    from mjx_label._src import mjx_backend
    assert jax.local_device_count() == 2, jax.devices()
    g = procgrip.generate("parallel_2f", 1)
    obj = mjx_label.load_object("procedural", 2)
    poses = np.load(sys.argv[1])
    p = Protocol(close_time=0.6, close_ramp=0.3, tug_duration=0.1, shake_duration=0.3)
    lab = mjx_backend.labeller(g, p, 8, 1)
    labels = label_grasps(g, obj, poses, backend="mjx", protocol=p, batch_size=8, max_pieces=1,
                          collides=np.zeros(len(poses), bool))
    # two objects in one call: two slots of 8 (one per device), each padded
    box = mjx_label.load_object("procedural", 0)
    box_poses = np.load(sys.argv[2])
    mixed = mjx_label.label_batch(g, [obj, box], [poses, box_poses], "mjx", p, batch_size=8, max_pieces=1,
                                  collides=[np.zeros(len(poses), bool), np.zeros(len(box_poses), bool)])
    print(json.dumps({"success": labels.success.tolist(), "slip": labels.slip_translation.tolist(),
                      "mixed_success": [m.success.tolist() for m in mixed],
                      "mixed_slip": [m.slip_translation.tolist() for m in mixed],
                      "batch": lab.batch_size, "slots": lab.slots, "devices": len(lab.mesh.devices.ravel())}))
    """
)


def test_batches_shard_over_fake_cpu_devices(tmp_path, gripper, compiled):
    obj = mjx_label.load_object("procedural", 2)
    cands = mjx_label.sample_candidates(gripper, obj, 24, 3)
    poses = cands.poses[~cands.collides][:6]
    box = mjx_label.load_object("procedural", 0)
    box_cands = mjx_label.sample_candidates(gripper, box, 24, 4)
    box_poses = box_cands.poses[~box_cands.collides][:5]
    np.save(tmp_path / "poses.npy", poses)
    np.save(tmp_path / "box_poses.npy", box_poses)
    (tmp_path / "sharded.py").write_text(SHARDED)
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu")
    out = subprocess.run(
        [sys.executable, str(tmp_path / "sharded.py"), str(tmp_path / "poses.npy"), str(tmp_path / "box_poses.npy")],
        env=env, capture_output=True, text=True, timeout=600, check=False,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["devices"] == 2 and result["batch"] == 16 and result["slots"] == 2
    one = label_grasps(gripper, obj, poses, collides=np.zeros(len(poses), bool), **MJX)
    assert result["success"] == one.success.tolist()
    # the partitioned program may order float32 sums differently; a sphere between flat pads
    # amplifies that to ~0.1 mm of slip (gx-4), far below the 2 cm bound: the labels must agree
    assert np.allclose(result["slip"], one.slip_translation, atol=1e-3)
    # two objects packed into one call come back to their own rows, as labelled one at a time here
    alone = label_grasps(gripper, box, box_poses, collides=np.zeros(len(box_poses), bool), **MJX)
    for got, slip, want in zip(result["mixed_success"], result["mixed_slip"], (one, alone)):
        assert got == want.success.tolist()
        assert np.allclose(slip, want.slip_translation, atol=1e-3)
