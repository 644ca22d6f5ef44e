"""gxjax.load / gxjax.sample: shapes, frames, no recompilation, planners, bad input."""

from __future__ import annotations

import dataclasses
import json

import jax
import numpy as np
import pytest

import gxjax
import mjx_label
from gxjax._src import sample as sample_mod
from gxjax._src.train import TrainConfig


@pytest.fixture(scope="module")
def model(ci_model_dir):
    """The session's ci model (conftest: 1 step on a real labelled folder), loaded from its workdir."""
    return gxjax.load(ci_model_dir)


def _box_cloud(n=400, seed=0, offset=(0.0, 0.0, 0.0)) -> np.ndarray:
    rng = np.random.default_rng(seed)
    p = rng.uniform(-1, 1, (n, 3)) * (0.03, 0.02, 0.04)
    face = rng.integers(0, 3, n)
    p[np.arange(n), face] = np.sign(p[np.arange(n), face]) * np.array([0.03, 0.02, 0.04])[face]
    return p + np.asarray(offset)


DESCRIPTOR = np.array([0.08, 0.02, 0.02, 0.0, 0.0, 0.1, 0.04, 0.02, 0.02, 0.0, 0.0, 0.1], np.float32)
# The tests share a few call sizes (16 diffusion samples; 8 kept, or 400: every candidate), since
# each (size, planner) is an XLA compile of its own (~5 s of the ci model on the CPU).


def test_load_reads_the_workdir(model):
    assert model.step == 1 and model.num_points == TrainConfig.ci().data.num_points
    assert float(model.params["kappa_gen"]) > 0
    with pytest.raises(FileNotFoundError, match="neither a training workdir"):
        gxjax.load(model.source + "/checkpoints")


def test_save_model_round_trip_and_damage(model, tmp_path):
    folder = gxjax.save_model(model, tmp_path / "exported", {"note": "test"})
    back = gxjax.load(folder)
    assert back.config == model.config and back.num_points == model.num_points and back.step == model.step
    for a, b in zip(jax.tree_util.tree_leaves(model.params), jax.tree_util.tree_leaves(back.params)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    key = jax.random.key(3)
    g0 = gxjax.sample(model, _box_cloud(), DESCRIPTOR, key, num_grasps=16, topk=8)
    g1 = gxjax.sample(back, _box_cloud(), DESCRIPTOR, key, num_grasps=16, topk=8)
    np.testing.assert_allclose(np.asarray(g0.poses), np.asarray(g1.poses), atol=1e-6)
    # its own step is accepted (a fine-tune run from an export passes its recorded source step), others not
    assert gxjax.load(folder, step=model.step).step == model.step
    with pytest.raises(ValueError, match="exported model of step 1"):
        gxjax.load(folder, step=model.step + 1)
    params = folder / "params.msgpack"
    params.write_bytes(params.read_bytes()[:-10])
    with pytest.raises(ValueError, match="truncated"):
        gxjax.load(folder)


def test_sample_shapes_frames_and_no_recompilation(model):
    key = jax.random.key(0)
    g = gxjax.sample(model, _box_cloud(), DESCRIPTOR, key, num_grasps=16, topk=8)
    assert g.poses.shape == (8, 4, 4) and g.scores.shape == (8,) and g.expert.shape == (8,)
    assert g.opening.shape == (8, 1) and np.allclose(g.opening, 0.08)
    # on the host, ready for a controller: no device round trip after the call
    assert all(type(a) is np.ndarray for a in (g.poses, g.scores, g.expert, g.opening))
    assert g.poses.dtype == g.scores.dtype == g.opening.dtype == np.float32 and g.expert.dtype == np.int32
    rot = np.asarray(g.poses[:, :3, :3])
    assert np.allclose(rot @ np.swapaxes(rot, 1, 2), np.eye(3), atol=1e-4)
    assert np.all(np.diff(np.asarray(g.scores)) <= 1e-7)  # best first
    assert np.all((np.asarray(g.scores) >= 0) & (np.asarray(g.scores) <= 1))
    # a translated cloud gives the translated diffusion grasps (same key, same resampling)
    shift = np.array([0.3, -0.2, 0.5])
    d0 = gxjax.sample(model, _box_cloud(), DESCRIPTOR, key, num_grasps=16, topk=8, planner="diffusion")
    d1 = gxjax.sample(model, _box_cloud(offset=shift), DESCRIPTOR, key, num_grasps=16, topk=8, planner="diffusion")
    assert np.allclose(np.asarray(d1.poses[:, :3, 3]), np.asarray(d0.poses[:, :3, 3]) + shift, atol=2e-4)
    assert np.allclose(np.asarray(d1.poses[:, :3, :3]), np.asarray(d0.poses[:, :3, :3]), atol=1e-4)
    # another point count and other values: no new compile
    before = sample_mod._core._cache_size()
    gxjax.sample(model, _box_cloud(n=333, seed=4), DESCRIPTOR, jax.random.key(5), num_grasps=16, topk=8)
    assert sample_mod._core._cache_size() == before


def test_repeated_calls_compile_nothing_whatever_they_keep(model):
    """Once warm, a call compiles nothing, even when the threshold keeps a different number of
    grasps each time (indexing device arrays by a new count would compile a gather per count)."""
    cloud = _box_cloud()
    first = gxjax.sample(model, cloud, DESCRIPTOR, 3, num_grasps=16, topk=400)
    thresholds = np.quantile(np.asarray(first.scores), [0.1, 0.4, 0.7])
    compiles = []
    jax.monitoring.register_event_duration_secs_listener(
        lambda event, seconds, **_: compiles.append(event) if event.endswith("backend_compile_duration") else None)
    kept = [len(gxjax.sample(model, cloud, DESCRIPTOR, 3, num_grasps=16, topk=400, threshold=float(t)))
            for t in thresholds]
    assert len(set(kept)) == 3 and compiles == []


def test_planners_and_threshold(model):
    cloud = _box_cloud()
    obb = gxjax.sample(model, cloud, DESCRIPTOR, 1, num_grasps=16, topk=8, planner="obb")
    assert len(obb) > 0 and np.all(np.asarray(obb.expert) == 1)
    diff = gxjax.sample(model, cloud, DESCRIPTOR, 1, num_grasps=16, topk=8, planner="diffusion")
    assert np.all(np.asarray(diff.expert) == 0)
    moe = gxjax.sample(model, cloud, DESCRIPTOR, 1, num_grasps=16, topk=400, planner="moe")
    assert set(np.unique(np.asarray(moe.expert))) <= {0, 1} and len(moe) >= len(diff)
    none = gxjax.sample(model, cloud, DESCRIPTOR, 1, num_grasps=16, topk=8, threshold=1.01)
    assert len(none) == 0
    # the antipodal expert joins the union, and leaves the diffusion draws as they were
    # (a denser cloud: the outlier filter thins the 400-point one to a few faces, without pairs)
    dense = _box_cloud(1500)
    moe = gxjax.sample(model, dense, DESCRIPTOR, 1, num_grasps=16, topk=400, planner="moe")
    union = gxjax.sample(model, dense, DESCRIPTOR, 1, num_grasps=16, topk=400, planner="moe_antipodal")
    experts = np.asarray(union.expert)
    assert set(np.unique(experts)) == {0, 1, 2} and np.sum(experts == 2) == 8  # ANTIPODAL_SHARES[0] x 16
    drawn = np.asarray(moe.expert) == 0
    np.testing.assert_allclose(np.sort(np.asarray(union.scores)[experts == 0]), np.sort(np.asarray(moe.scores)[drawn]),
                               rtol=1e-5)
    alone = gxjax.sample(model, dense, DESCRIPTOR, 1, num_grasps=16, topk=8, planner="antipodal")
    assert len(alone) == 8 and np.all(np.asarray(alone.expert) == 2)
    with pytest.raises(ValueError, match="unknown planner"):
        gxjax.sample(model, cloud, DESCRIPTOR, 1, num_grasps=16, topk=8, planner="antipodal_moe")


def test_spread_keeps_the_greedy_spread_of_all_candidates(model):
    """The kept grasps are the greedy spread (score order, nothing nearer than min_separation to a
    better kept one, refilled by the best skipped) of every candidate the experts proposed; 0 is
    the plain top-k, and the separation is data: no compile per value."""
    cloud, key = _box_cloud(), jax.random.key(2)
    every = gxjax.sample(model, cloud, DESCRIPTOR, key, num_grasps=16, topk=400, min_separation=0.0)
    plain = gxjax.sample(model, cloud, DESCRIPTOR, key, num_grasps=16, topk=8, min_separation=0.0)
    np.testing.assert_allclose(np.asarray(plain.poses), np.asarray(every.poses)[:8], atol=1e-6)
    spread = gxjax.sample(model, cloud, DESCRIPTOR, key, num_grasps=16, topk=8, min_separation=0.02,
                          selection="spread")
    before = sample_mod._core._cache_size()
    spread = gxjax.sample(model, cloud, DESCRIPTOR, key, num_grasps=16, topk=8, min_separation=0.03,
                          selection="spread")
    assert sample_mod._core._cache_size() == before
    want = gxjax.spread_top_k(every.poses, every.scores, 8, 0.03)
    np.testing.assert_allclose(np.asarray(spread.poses), np.asarray(every.poses)[want], atol=1e-6)
    np.testing.assert_allclose(np.asarray(spread.poses[0]), np.asarray(plain.poses[0]), atol=1e-6)  # best kept
    assert not np.allclose(np.asarray(spread.poses), np.asarray(plain.poses))  # the box expert's yaws crowd
    with pytest.raises(ValueError, match="min_separation"):
        gxjax.sample(model, cloud, DESCRIPTOR, key, min_separation=-0.01)
    with pytest.raises(ValueError, match="unknown selection"):
        gxjax.sample(model, cloud, DESCRIPTOR, key, selection="nms")


def test_coverage_is_the_default_top_k_over_all_candidates(model):
    """The default top-k is `experts.coverage_top_k` over every candidate the experts proposed
    (their success probabilities and base origins), best-scored first."""
    from test_gxjax_experts import greedy_coverage

    cloud, key = _box_cloud(), jax.random.key(2)
    every = gxjax.sample(model, cloud, DESCRIPTOR, key, num_grasps=16, topk=400, min_separation=0.0)
    cover = gxjax.sample(model, cloud, DESCRIPTOR, key, num_grasps=16, topk=8)
    want = greedy_coverage(np.asarray(every.poses)[:, :3, 3], np.asarray(every.scores), 8, sample_mod.MIN_SEPARATION)
    np.testing.assert_allclose(np.asarray(cover.poses), np.asarray(every.poses)[want], atol=1e-5)
    assert np.all(np.diff(np.asarray(cover.scores)) <= 0)


def test_result_comes_back_as_one_array_exactly(model):
    """The core returns its ranked poses, logits and experts as one array (one device-to-host
    transfer instead of three), and unpacking it gives them back bit for bit."""
    rng = np.random.default_rng(0)
    poses = rng.normal(size=(2, 7, 4, 4)).astype(np.float32)
    logits = np.where(rng.random((2, 7)) < 0.3, -np.inf, rng.normal(size=(2, 7))).astype(np.float32)
    expert = rng.integers(0, 3, (2, 7)).astype(np.int32)
    back = sample_mod._unpack_rows(jax.jit(sample_mod._pack)(poses, logits, expert))
    for want, got in zip((poses, logits, expert), back):
        assert got.dtype == want.dtype and got.shape == want.shape
        np.testing.assert_array_equal(got, want)
    one = sample_mod._prepare(model, _box_cloud(), DESCRIPTOR, jax.random.key(4))
    args, kwargs = sample_mod._core_arguments(model, one, 16, 8, sample_mod.DEFAULT_PLANNER)
    assert sample_mod._core(*args, **kwargs).shape == (8, 18)


def test_bad_input_is_refused(model):
    with pytest.raises(ValueError, match="empty"):
        gxjax.sample(model, np.zeros((0, 3)), DESCRIPTOR, 0)
    with pytest.raises(ValueError, match="NaN"):
        gxjax.sample(model, np.full((100, 3), np.nan), DESCRIPTOR, 0)
    with pytest.raises(ValueError, match="at least"):
        gxjax.sample(model, np.zeros((5, 3)), DESCRIPTOR, 0)
    with pytest.raises(ValueError, match="millimetres"):
        gxjax.sample(model, _box_cloud() * 1000.0, DESCRIPTOR, 0)
    with pytest.raises(ValueError, match="12-d"):
        gxjax.sample(model, _box_cloud(), DESCRIPTOR[:6], 0)
    with pytest.raises(ValueError, match="planner"):
        gxjax.sample(model, _box_cloud(), DESCRIPTOR, 0, planner="dtr")


def _dot_precisions(model, matmul_precision: str) -> set[str]:
    """The precision attributes of every matrix product in `gxjax.sample`'s jitted core (traced, not
    compiled), as `sample` calls it for the default planner."""
    import re

    one = sample_mod._prepare(model, _box_cloud(), DESCRIPTOR, jax.random.key(0))
    args, kwargs = sample_mod._core_arguments(model, one, 16, 8, sample_mod.DEFAULT_PLANNER,
                                              matmul_precision=matmul_precision)
    text = sample_mod._core.lower(*args, **kwargs).as_text()
    assert "dot_general" in text
    return set(re.findall(r"dot_general.*?precision = \[(\w+), \w+\]", text))


def test_networks_multiply_in_float32_unless_asked(model):
    """On a GPU, JAX's default lets float32 products run in TF32, which cost the shipped model 0.011
    mAUC on an H100 (BUILD_NOTES.md, thirty-first session): `gxjax.sample` asks for full float32
    products unless told otherwise, and refuses a precision it does not know."""
    assert _dot_precisions(model, sample_mod.MATMUL_PRECISION) == {"HIGHEST"}
    assert "HIGHEST" not in _dot_precisions(model, "tensorfloat32")
    with pytest.raises(ValueError, match="matmul_precision"):
        gxjax.sample(model, _box_cloud(), DESCRIPTOR, 0, matmul_precision="float64")


def test_outliers_are_removed():
    cloud = _box_cloud(n=3000)  # the official 1.4 cm filter assumes a depth-camera density
    noisy = np.concatenate([cloud, [[1.0, 1.0, 1.0], [-1.0, 0.5, 0.2]]])
    out = sample_mod.prepare_points(noisy, 512, np.random.default_rng(0))
    assert out.shape == (512, 3) and np.abs(out).max() < 0.05


def test_outlier_statistic_on_the_device_matches_the_host_tree():
    """An accelerator runs the filter's neighbour search as a dense top-k (padded to a power of two);
    it must keep exactly the points the host's k-d tree keeps, duplicates and outliers included."""
    cloud = _box_cloud(n=1500)
    cloud = np.concatenate([cloud, cloud[:40], [[1.0, 1.0, 1.0], [-1.0, 0.5, 0.2], [0.3, 0.0, 0.0]]])
    host = sample_mod.neighbour_distance(cloud, on_device=False)
    device = sample_mod.neighbour_distance(cloud, on_device=True)  # 1,543 points: padded to 2,048
    assert device.shape == host.shape == (len(cloud),)
    np.testing.assert_allclose(device, host, atol=1e-6)
    limit = sample_mod.OUTLIER_DISTANCE
    np.testing.assert_array_equal(device < limit, host < limit)
    assert (host >= limit).sum() == 3  # the three far points, and only they


def _device_points(cloud, num_points, key, rows=None):
    rows = rows or sample_mod._padded_size(len(cloud), num_points)
    run = jax.jit(sample_mod._device_points, static_argnums=3)
    return np.asarray(run(sample_mod._padded(cloud, rows), len(cloud), key, num_points))


def test_device_preparation_filters_and_resamples_like_the_host():
    """On an accelerator the outlier filter and the resampling run inside the jitted call: the same
    points must go (outliers, or none when too few would stay), the draw must be without
    replacement when enough points stay, and it must not depend on the padding."""
    cloud = np.concatenate([_box_cloud(n=1500), [[1.0, 1.0, 1.0], [-1.0, 0.5, 0.2], [0.3, 0.0, 0.0]]])
    key = jax.random.key(4)
    out = _device_points(cloud, 1024, key)  # 1,503 points: padded to 2,048
    rows = {tuple(r) for r in cloud.astype(np.float32)}
    assert out.shape == (1024, 3) and all(tuple(r) in rows for r in out)
    assert np.abs(out).max() < 0.05 and len(np.unique(out, axis=0)) == 1024
    np.testing.assert_array_equal(_device_points(cloud, 1024, key, rows=8192), out)
    assert not np.array_equal(_device_points(cloud, 1024, jax.random.key(5)), out)
    # fewer points than the model takes: drawn with replacement from the points the host keeps
    small = np.concatenate([_box_cloud(n=700), [[1.0, 1.0, 1.0]]])
    kept = small[sample_mod.neighbour_distance(small, on_device=False) < sample_mod.OUTLIER_DISTANCE]
    out = _device_points(small, 1024, key)
    assert {tuple(r) for r in out} <= {tuple(r) for r in kept.astype(np.float32)}
    assert 0.5 * len(kept) < len(np.unique(out, axis=0)) < len(kept)
    # a sparse cloud whose filter would leave fewer than MIN_POINTS: nothing is dropped
    sparse = np.random.default_rng(0).uniform(-0.5, 0.5, (40, 3))
    assert sample_mod.neighbour_distance(sparse, on_device=False).min() >= sample_mod.OUTLIER_DISTANCE
    out = _device_points(sparse, 64, key)
    assert {tuple(r) for r in out} <= {tuple(r) for r in sparse.astype(np.float32)}
    assert len(np.unique(out, axis=0)) > 20  # 64 draws from all 40: 32 distinct expected


def test_sample_on_the_accelerator_path(model, monkeypatch):
    """`gxjax.sample` as an accelerator runs it (the cloud prepared inside the jitted call), here on
    the CPU: deterministic per key, translation-equivariant, no compile for another point count
    within the padding, and a batch pair gets what a single call gives although the batch pads it."""
    monkeypatch.setattr(sample_mod, "_points_on_device", lambda n: True)
    key = jax.random.key(2)
    cloud = _box_cloud(n=700)
    d0 = gxjax.sample(model, cloud, DESCRIPTOR, key, num_grasps=16, topk=8, planner="diffusion")
    again = gxjax.sample(model, cloud, DESCRIPTOR, key, num_grasps=16, topk=8, planner="diffusion")
    np.testing.assert_array_equal(np.asarray(again.poses), np.asarray(d0.poses))
    shift = np.array([0.3, -0.2, 0.5])
    d1 = gxjax.sample(model, cloud + shift, DESCRIPTOR, key, num_grasps=16, topk=8, planner="diffusion")
    assert np.allclose(np.asarray(d1.poses[:, :3, 3]), np.asarray(d0.poses[:, :3, 3]) + shift, atol=2e-4)
    before = sample_mod._core._cache_size()
    gxjax.sample(model, _box_cloud(n=900, seed=3), DESCRIPTOR, key, num_grasps=16, topk=8, planner="diffusion")
    assert sample_mod._core._cache_size() == before
    clouds = [cloud, _box_cloud(n=1200, seed=1)]  # padded to 1,024 and 2,048 rows
    batch = gxjax.sample_batch(model, clouds, DESCRIPTOR, key, num_grasps=16, topk=8, planner="diffusion")
    for i, c in enumerate(clouds):
        one = gxjax.sample(model, c, DESCRIPTOR, jax.random.fold_in(key, i), num_grasps=16, topk=8,
                           planner="diffusion")
        np.testing.assert_allclose(np.asarray(batch[i].poses), np.asarray(one.poses), atol=1e-4)


def test_scene_filter_drops_grasps_inside_clutter(model):
    import procgrip

    gripper = procgrip.generate("parallel_2f", 1)
    cloud = _box_cloud()
    free = gxjax.sample(model, cloud, gripper, 3, num_grasps=16, topk=8, planner="diffusion", object_collision=False)
    assert free.opening.shape == (8, len(gripper.joints))
    far = np.random.default_rng(0).uniform(-0.05, 0.05, (500, 3)) + [5.0, 5.0, 5.0]
    kept = gxjax.sample(model, cloud, gripper, 3, num_grasps=16, topk=8, planner="diffusion", scene_points=far,
                        object_collision=False)
    assert len(kept) == 8
    # a dense shell of clutter all around the object: no gripper fits
    g = np.linspace(-0.4, 0.4, 25)
    grid = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    shell = grid[np.abs(grid).max(axis=1) > 0.06]
    boxed = gxjax.sample(model, cloud, gripper, 3, num_grasps=16, topk=8, planner="diffusion", scene_points=shell,
                         object_collision=False)
    assert len(boxed) == 0
    with pytest.raises(ValueError, match="gripper_points"):
        gxjax.sample(model, cloud, DESCRIPTOR, 3, scene_points=far)


def test_batched_sampling_matches_single_calls(model):
    import procgrip

    clouds = [_box_cloud(seed=1), _box_cloud(n=250, seed=2, offset=(0.1, 0.0, 0.0)), _box_cloud(1500, seed=3)]
    # a three-finger hand draws more antipodal candidates (`ANTIPODAL_SHARES`): the other pairs are
    # padded to its count, and must still get what their single calls give
    grippers = [DESCRIPTOR, procgrip.generate("revolute_2f", 0), procgrip.generate("revolute_3f", 0)]
    key = jax.random.key(9)
    # every candidate kept (topk above their count), the padded rows' absence included
    batch = gxjax.sample_batch(model, clouds, grippers, key, num_grasps=16, topk=400)
    assert len(batch) == 3 and np.sum(np.asarray(batch[0].expert) == 2) == 8
    for i, (c, g) in enumerate(zip(clouds, grippers)):
        one = gxjax.sample(model, c, g, jax.random.fold_in(key, i), num_grasps=16, topk=400)
        assert len(batch[i]) == len(one)
        np.testing.assert_allclose(np.asarray(batch[i].poses), np.asarray(one.poses), atol=1e-4)
        np.testing.assert_allclose(np.asarray(batch[i].scores), np.asarray(one.scores), atol=1e-5)
        assert batch[i].opening.shape == one.opening.shape
    with pytest.raises(ValueError, match="equal counts"):
        gxjax.sample_batch(model, clouds, [DESCRIPTOR] * 2, key)


def test_batched_scene_filter_matches_single_calls(model):
    import procgrip

    gripper = procgrip.generate("parallel_2f", 1)
    clouds = [_box_cloud(seed=1), _box_cloud(seed=2, offset=(0.3, 0.0, 0.0))]
    g = np.linspace(-0.4, 0.4, 25)
    grid = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    shell = grid[np.abs(grid).max(axis=1) > 0.06]  # clutter all around the first object only
    far = np.random.default_rng(0).uniform(-0.05, 0.05, (500, 3)) + [5.0, 5.0, 5.0]
    key = jax.random.key(4)
    batch = gxjax.sample_batch(model, clouds, gripper, key, num_grasps=16, topk=8, scene_points=[shell, far],
                               object_collision=False)
    assert len(batch[0]) == 0 and len(batch[1]) == 8
    for i, scene in enumerate((shell, far)):
        one = gxjax.sample(model, clouds[i], gripper, jax.random.fold_in(key, i), num_grasps=16, topk=8,
                           scene_points=scene, object_collision=False)
        np.testing.assert_allclose(np.asarray(batch[i].poses), np.asarray(one.poses), atol=1e-4)
    with pytest.raises(ValueError, match="scene_points: 3 arrays for 2 pairs"):
        gxjax.sample_batch(model, clouds, gripper, key, scene_points=[far] * 3)


def test_ship_exports_a_run_with_its_data_manifest(ci_model_dir, tmp_path):
    from experiments import ship

    info = ship.main(["--workdir", str(ci_model_dir), "--out", str(tmp_path / "shipped"), "--note", "ci"])
    exported = gxjax.load(tmp_path / "shipped")
    assert exported.step == 1 and json.loads((tmp_path / "shipped" / "model.json").read_text())["info"]["note"] == "ci"
    (data,) = info["data"]
    assert data["grippers"] == 1 and data["objects"] == 6 and data["protocol"] == mjx_label.PROTOCOL_VERSION and data["backend"] == "c"
    assert 0.0 <= data["positive_rate"] <= 1.0 and data["total_grasps"] > 0
    assert f"| {mjx_label.PROTOCOL_VERSION} | c | 1 | 6 |" in (tmp_path / "shipped" / "MANIFEST.md").read_text()
    assert data["grasps_per_second"] > 0  # the labelling figures, from the folder's history
    assert exported.config.recentre_gripper  # the ci preset trains in the box frame
    # evaluation caches tell two exports of the same step apart by their parameters' bytes
    from experiments.evaluate import model_identity

    assert len(model_identity(exported, "moe")["export"]) == 16
    run = gxjax.load(ci_model_dir)
    assert "export" not in model_identity(run, "moe")
    # and a workdir trained again at the same path by its parameters and network config
    content = model_identity(run, "moe")["content"]
    assert len(content) == 16 and model_identity(gxjax.load(ci_model_dir), "moe")["content"] == content
    cosine = dataclasses.replace(run.config, diffusion=dataclasses.replace(run.config.diffusion,
                                                                           translation_schedule="cosine"))
    assert model_identity(dataclasses.replace(run, config=cosine), "moe")["content"] != content
    moved = jax.tree_util.tree_map(lambda x: x + 1e-3, run.params)
    assert model_identity(dataclasses.replace(run, params=moved), "moe")["content"] != content
    # a run from scratch has no lineage line; a second-stage discriminator run names its source
    assert info["init_from"] is None and "started from" not in (tmp_path / "shipped" / "MANIFEST.md").read_text()
    stage = {"init_from": {"workdir": "/runs/a", "step": 5000, "fresh": ["discriminator"]},
             "train": {"networks": ["discriminator"]}}
    assert ship._lineage(stage) == ("- started from `/runs/a` step 5000; the discriminator from fresh parameters; "
                                    "the generator kept as that step's (not trained here)")


def test_ship_can_switch_the_box_frame_on_for_a_base_frame_run(ci_model_dir, tmp_path):
    import shutil

    from experiments import ship

    base = shutil.copytree(ci_model_dir, tmp_path / "base")
    record = json.loads((base / "config.json").read_text())
    record["train"]["model"]["recentre_gripper"] = False  # as runs before the box frame were recorded
    (base / "config.json").write_text(json.dumps(record))
    assert not gxjax.load(base).config.recentre_gripper
    info = ship.main(["--workdir", str(base), "--out", str(tmp_path / "on"), "--recentre-gripper"])
    assert info["recentre_gripper_switched_on_at_export"] and gxjax.load(tmp_path / "on").config.recentre_gripper
    assert "switched on at export" in (tmp_path / "on" / "MANIFEST.md").read_text()
    plain = ship.main(["--workdir", str(base), "--out", str(tmp_path / "off")])
    assert not plain["recentre_gripper_switched_on_at_export"] and not gxjax.load(tmp_path / "off").config.recentre_gripper
    # re-exported into the same folder with the switch: same source and step, yet the evaluation
    # caches of the first export must not be reused
    from experiments import evaluate

    off_id = evaluate.make_method("model", model_dir=tmp_path / "off")[2]
    ship.main(["--workdir", str(base), "--out", str(tmp_path / "off"), "--recentre-gripper"])
    on_id = evaluate.make_method("model", model_dir=tmp_path / "off")[2]
    assert (on_id["model"], on_id["step"]) == (off_id["model"], off_id["step"]) and on_id != off_id


def test_ship_fills_in_the_deepest_box_of_an_export_from_before_it(ci_model_dir, tmp_path):
    """`ship --fill-max-box-depth`: an export without one gets its training hands' deepest box (from
    the names its manifest records), once; hands not known by name are refused."""
    from experiments import ship
    from experiments.label import make_grippers

    ship.main(["--workdir", str(ci_model_dir), "--out", str(tmp_path / "old")])
    path = tmp_path / "old" / "model.json"
    record = json.loads(path.read_text())
    depth = float(make_grippers(1)[0].descriptor[5])  # the ci model's one hand, parallel_2f_0000
    assert record["model"]["max_box_depth"] == pytest.approx(depth)
    record["model"]["max_box_depth"] = None  # as exports before it were written
    path.write_text(json.dumps(record))
    assert gxjax.load(tmp_path / "old").config.max_box_depth is None
    assert ship.main(["--fill-max-box-depth", str(tmp_path / "old")])["max_box_depth"] == pytest.approx(depth)
    assert gxjax.load(tmp_path / "old").config.max_box_depth == pytest.approx(depth)
    assert "filled in later from the 1 hands" in (tmp_path / "old" / "MANIFEST.md").read_text()
    with pytest.raises(ValueError, match="already has max_box_depth"):
        ship.fill_max_box_depth(tmp_path / "old")
    record = json.loads(path.read_text())
    record["model"]["max_box_depth"] = None
    record["info"]["data"][0]["gripper_names"] = ["parallel_2f_0000", "my_hand"]
    path.write_text(json.dumps(record))
    with pytest.raises(ValueError, match=r"\['my_hand'\] are neither procedural nor shipped"):
        ship.fill_max_box_depth(tmp_path / "old")
    # the evaluation caches of a model tell it apart (model.json, which the export digest of the
    # parameters does not cover)
    from experiments.evaluate import model_identity

    model = gxjax.load(ci_model_dir)
    assert model_identity(model, "moe")["max_box_depth"] == pytest.approx(depth)
    assert "max_box_depth" not in model_identity(dataclasses.replace(
        model, config=dataclasses.replace(model.config, max_box_depth=None)), "moe")


def test_ship_describes_a_label_run_cut_off_before_its_summary(ci_model_dir, tmp_path):
    """A time-limited labelling job killed mid-run leaves finished shards and no summary.json; its
    model still ships, with the folder marked incomplete and counted from the shard manifest."""
    import shutil

    from experiments import ship

    (data_dir,) = json.loads((ci_model_dir / "config.json").read_text())["data_dirs"]
    (full,) = ship.data_manifest([data_dir])
    cut = shutil.copytree(data_dir, tmp_path / "cut")
    (cut / "summary.json").unlink()
    (partial,) = ship.data_manifest([cut])
    assert full["complete"] and not partial["complete"]
    assert partial["total_grasps"] == full["total_grasps"] and partial["protocol"] == full["protocol"]
    assert abs(partial["positive_rate"] - full["positive_rate"]) < 1e-9
    # the hands it trained on, which zero-shot and validation keep out of their sets
    assert partial["gripper_names"] == full["gripper_names"] and partial["objects"] == full["objects"]
    with pytest.raises(FileNotFoundError, match="neither summary.json nor manifest.json"):
        ship.data_manifest([tmp_path])


def test_shipped_model_loads_and_samples():
    shipped = gxjax.load()
    assert shipped.source.endswith("weights/default") and shipped.step > 0
    g = gxjax.sample(shipped, _box_cloud(n=300), DESCRIPTOR, jax.random.key(0), num_grasps=8, topk=4)
    assert g.poses.shape == (4, 4, 4) and np.all(np.isfinite(np.asarray(g.poses)))
    assert np.all((np.asarray(g.scores) >= 0) & (np.asarray(g.scores) <= 1))
