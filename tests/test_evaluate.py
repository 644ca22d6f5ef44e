"""experiments.evaluate: the antipodal and obb baselines end to end on a tiny test set (C backend).

One procedural test gripper (offset 28: parallel_2f_0028, whose 16 GT candidates give positives on
both of the first two held-out objects, a box and a capsule; offsets 25 and 26 give none on the
capsule) x 2 held-out objects, 16 GT candidates and 8 predictions per pair.
"""

import importlib.util
import json
import math

import numpy as np
import pytest

import mjx_label
import procgrip
from experiments import evaluate

ARGS = ["--grippers", "procedural:28:1", "--objects", "2", "--gt-grasps", "16", "--pred-grasps", "8",
        "--backend", "c", "--threads", "2", "--seed", "0", "--no-progress"]
METHODS = ("antipodal", "obb")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval")
    records = {m: evaluate.main(["--model", m, "--out", str(out), *ARGS]) for m in METHODS}
    return out, records


def _cache_mtimes(out):
    files = sorted(out.glob("ground_truth/*.npz")) + sorted(out.glob("predictions/*/*.npz"))
    return {str(f): f.stat().st_mtime_ns for f in files}


def test_outputs_exist(run):
    out, _ = run
    assert len(list(out.glob("ground_truth/*.npz"))) == 1
    assert (out / "ground_truth" / "manifest.json").exists()
    for m in METHODS:
        assert len(list((out / "predictions" / m).glob("*.npz"))) == 2
        record = json.loads((out / f"{m}.json").read_text())
        assert set(record) >= {"config", "mAUC", "pairs", "per_gripper", "categories"}
        md = (out / f"{m}.md").read_text()
        assert "| auc |" in md and "parallel_2f_0028" in md and "parallel_2f" in md
        for png in (out / f"{m}_pc_parallel_2f.png", out / f"{m}_gallery_parallel_2f_0028.png"):
            assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_metrics_in_range(run):
    _, records = run
    for m, record in records.items():
        assert len(record["pairs"]) == 2
        assert 0.0 <= record["mAUC"] <= 1.0
        for row in record["pairs"]:
            assert row["positives"] > 0, row  # the chosen gripper has GT on both objects
            assert 0 <= row["predictions"] <= 8
            if row["predictions"] == 0:
                assert row["auc"] == 0.0
                continue
            for name in ("auc", "top10", "top100", "recall_1cm", "success_rate"):
                assert 0.0 <= row[name] <= 1.0, (m, name, row)
            assert row["trans_err"] >= 0.0 and 0.0 <= row["rot_err"] <= math.pi
        assert record["categories"]["all"]["n"] == 2
        # the category mean of the AUCs is the mAUC
        assert record["categories"]["parallel_2f"]["auc"] == pytest.approx(record["mAUC"])


def test_rerun_reuses_caches_and_is_deterministic(run, monkeypatch):
    out, records = run
    before = _cache_mtimes(out)

    def no_labelling(*args, **kwargs):
        raise AssertionError("a rerun must not simulate anything")

    # label_run holds its own reference; evaluate goes through the package attribute
    monkeypatch.setattr(mjx_label, "label_batch", no_labelling)
    monkeypatch.setattr("mjx_label._src.run.label_batch", no_labelling)
    for m in METHODS:
        again = evaluate.main(["--model", m, "--out", str(out), *ARGS])
        assert again["timing"]["predictions_reused"] == 2
        assert json.dumps(evaluate.json_safe(again["pairs"])) == json.dumps(evaluate.json_safe(records[m]["pairs"]))
    assert _cache_mtimes(out) == before


def test_perfect_oracle_scores_auc_one(run):
    out, _ = run
    grippers = evaluate.parse_grippers("procedural:28:1")
    objects = evaluate.test_objects(2)
    positives = evaluate.ground_truth(out / "ground_truth", grippers, objects, 16, 0, "c")
    for oi in range(2):
        gt = positives[(0, oi)]
        row, _ = evaluate.pair_metrics(*evaluate.oracle_predictions(gt), gt, evaluate.is_symmetric(grippers[0]))
        assert row["auc"] == pytest.approx(1.0)
        assert row["top10"] == 1.0 and row["recall_1cm"] == 1.0 and row["trans_err"] == 0.0


def test_test_set_and_fixed_order(tmp_path):
    grippers = evaluate.parse_grippers("procedural:25:5")
    assert [g.family for g in grippers] == ["parallel_2f"] * 2 + ["revolute_2f"] * 2 + ["revolute_3f"]
    assert min(g.seed for g in grippers) == 25
    if importlib.util.find_spec("pybullet_data") is not None:  # wsg_50 ships with pybullet
        mixed = evaluate.parse_grippers("procedural:25:1, wsg_50")
        assert [g.name for g in mixed] == ["parallel_2f_0025", "wsg_50"]
    # one procedural gripper by the name the tables print: the same hand as the mix's
    named = evaluate.parse_grippers("revolute_3f_0026")
    assert [g.name for g in named] == ["revolute_3f_0026"]
    assert named[0].family == "revolute_3f" and named[0].seed == 26
    assert np.allclose(named[0].open_box, procgrip.generate("revolute_3f", 26).open_box)
    # your own hand, as a gripper folder, beside the mix
    procgrip.generate("revolute_2f", 40).save(tmp_path / "mine")
    with_folder = evaluate.parse_grippers(f"procedural:25:1,{tmp_path / 'mine'}")
    assert with_folder[1] == procgrip.generate("revolute_2f", 40)
    for bad in ("", "procedural:25", "procedural:-1:2", "revolute_3f_00x6", "revolute_3f_26", str(tmp_path)):
        with pytest.raises(ValueError):
            evaluate.parse_grippers(bad)
    assert all(mjx_label.split_of(o) == "test" for o in evaluate.test_objects(3))
    large = evaluate.test_objects(2, "procedural_large")  # held-out objects of another source
    assert [o.source for o in large] == ["procedural_large"] * 2
    assert all(mjx_label.split_of(o) == "test" for o in large)
    args = evaluate.parse_args(["--model", "obb", "--out", "x", "--object-source", "procedural_large"])
    assert args.object_source == "procedural_large"
    with pytest.raises(SystemExit):
        evaluate.parse_args(["--model", "obb", "--out", "x", "--object-source", "ycb"])
    order = evaluate.van_der_corput_order(36)
    assert sorted(order) == list(range(36)) and list(order[:4]) == [0, 18, 9, 27]
    scores = evaluate.obb_fixed_scores(36, 5)
    assert len(np.unique(scores)) == 180 and scores.max() == 1.0 and scores.min() > 0
    assert np.argmax(scores) == 0 and np.argsort(-scores)[5] == 18 * 5  # yaw 180 degrees comes second


def test_camera_view_is_one_side_of_the_object_and_fixed_per_seed():
    obj = evaluate.test_objects(1)[0]
    cloud, camera = evaluate.view_cloud(obj, "camera", 0, 0)
    full = np.asarray(obj.surface_points)
    assert 64 <= len(cloud) < 0.7 * len(full)
    assert (np.abs(cloud[:, None] - full[None]).sum(-1).min(1) == 0).all()  # surface samples, no noise
    seen = np.isin(np.arange(len(full)), np.flatnonzero((np.abs(full[:, None] - cloud[None]).sum(-1) == 0).any(1)))
    towards = camera - full
    assert (np.sum(np.asarray(obj.surface_normals)[seen] * towards[seen], -1) > 0).all()  # camera-facing only
    dist = np.linalg.norm(camera - (full.min(0) + full.max(0)) / 2)
    assert evaluate.CAMERA_DISTANCE[0] <= dist <= evaluate.CAMERA_DISTANCE[1] and camera[2] > full.mean(0)[2]
    np.testing.assert_array_equal(evaluate.view_cloud(obj, "camera", 0, 0)[0], cloud)
    assert not np.array_equal(evaluate.view_cloud(obj, "camera", 1, 0)[0], cloud)  # another seed, another view
    assert evaluate.view_cloud(obj, "full", 0, 0)[1] is None


def test_camera_view_runs_beside_the_full_clouds(run, monkeypatch):
    """--view camera shares the ground truth, writes <tag>_camera and leaves the full-cloud caches alone."""
    out, _ = run
    before = _cache_mtimes(out)
    seen = []
    monkeypatch.setattr(evaluate, "labelled_predictions",
                        lambda path, meta, predict, g, obj, cloud, *a, **k: seen.append(len(cloud)) or
                        (np.zeros((0, 4, 4)), np.zeros(0), np.zeros(0, bool), False))
    record = evaluate.main(["--model", "obb", "--out", str(out), "--view", "camera", *ARGS])
    assert record["config"]["view"] == "camera" and (out / "obb_camera.json").exists()
    assert seen == record["config"]["view_points"] and max(seen) < 2048
    assert _cache_mtimes(out) == before and json.loads((out / "obb.json").read_text())["config"]["view"] == "full"


def test_sample_seed_draws_other_predictions_on_the_same_ground_truth(run, monkeypatch):
    """--sample-seed: the method's key changes and nothing else; outputs and caches are tagged apart,
    the ground truth and the default caches are left alone, and a rerun reuses the new caches."""
    out, records = run
    before = _cache_mtimes(out)
    record = evaluate.main(["--model", "antipodal", "--out", str(out), "--sample-seed", "1", *ARGS])
    assert record["config"]["method"] == "antipodal_sample1" and record["config"]["sample_seed"] == 1
    assert (out / "antipodal_sample1.json").exists() and len(list((out / "predictions" / "antipodal_sample1").glob("*.npz"))) == 2
    assert _cache_mtimes(out).items() >= before.items()  # nothing relabelled or rewritten
    assert [r["positives"] for r in record["pairs"]] == [r["positives"] for r in records["antipodal"]["pairs"]]
    new = [np.load(f)["poses"] for f in sorted((out / "predictions" / "antipodal_sample1").glob("*.npz"))]
    old = [np.load(f)["poses"] for f in sorted((out / "predictions" / "antipodal").glob("*.npz"))]
    assert not any(a.shape == b.shape and np.allclose(a, b) for a, b in zip(new, old))
    monkeypatch.setattr(mjx_label, "label_batch", lambda *a, **k: pytest.fail("a rerun must not simulate"))
    again = evaluate.main(["--model", "antipodal", "--out", str(out), "--sample-seed", "1", *ARGS])
    assert again["timing"]["predictions_reused"] == 2
    same = evaluate.main(["--model", "antipodal", "--out", str(out), "--sample-seed", "0", *ARGS])
    assert same["config"]["method"] == "antipodal" and same["timing"]["predictions_reused"] == 2


def test_an_edited_gripper_folder_is_evaluated_again(tmp_path, with_force_limit):
    """A gripper folder may change under its name; its ground truth and predictions must then be
    redone, while procedural and shipped names keep their caches as they were (no digest)."""
    import dataclasses

    from experiments.label import hand_identity

    hand = dataclasses.replace(procgrip.generate("parallel_2f", 28), name="mine")
    assert hand_identity(procgrip.generate("parallel_2f", 28)) == {} and "gripper_sha256" in hand_identity(hand)
    hand.save(tmp_path / "mine")
    argv = ["--model", "antipodal", "--out", str(tmp_path / "eval"), *ARGS]
    argv[argv.index("procedural:28:1")] = str(tmp_path / "mine")
    first = evaluate.main(argv)
    assert first["config"]["grippers"] == ["mine"]
    assert evaluate.main(argv)["timing"]["predictions_reused"] == 2
    with_force_limit(hand, 30.0).save(tmp_path / "mine")
    with pytest.warns(UserWarning, match="another hand named 'mine'"):
        again = evaluate.main(argv)
    assert again["timing"]["predictions_reused"] == 0
