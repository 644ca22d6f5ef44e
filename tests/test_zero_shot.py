"""experiments.zero_shot: the five methods end to end on a tiny test set (C backend), the RTG shift.

The test set of tests/test_evaluate.py (parallel_2f_0028 x the first 2 held-out objects, 16 GT
candidates, 8 predictions per pair). The ci model of conftest (trained on parallel_2f_0000) is both
--model and --dtr, so the DTR gripper is read from its data.
"""

import json
import math
import shutil
import types

import numpy as np
import pytest

import mjx_label
import procgrip
from experiments import evaluate, zero_shot
from gxjax._src.sample import SELECTION

ARGS = [
    "--grippers",
    "procedural:28:1",
    "--objects",
    "2",
    "--gt-grasps",
    "16",
    "--pred-grasps",
    "8",
    "--backend",
    "c",
    "--threads",
    "2",
    "--seed",
    "0",
    "--no-progress",
    "--no-method-plots",
]


@pytest.fixture(scope="module")
def run(ci_model_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("zero_shot")
    argv = ["--model", str(ci_model_dir), "--dtr", str(ci_model_dir), "--out", str(out), *ARGS]
    return out, argv, zero_shot.main(argv)


def _approach_pose(position, approach) -> np.ndarray:
    """T with origin `position` and +Z along `approach` (any right-handed completion)."""
    z = np.asarray(approach, float) / np.linalg.norm(approach)
    x = np.cross([0.3, 0.5, 0.8], z)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z], 1)
    T[:3, 3] = position
    return T


def test_rtg_shift_backs_longer_fingers_off_the_object():
    # two grasps aimed at an object at the origin from below and from the side
    poses = np.stack(
        [
            _approach_pose([0, 0, -0.15], [0, 0, 1]),
            _approach_pose(0.13 * np.array([1, 0.4, 0]) / np.hypot(1, 0.4), [-1, -0.4, 0]),
        ]
    )
    train = types.SimpleNamespace(depth=0.10)
    longer, shorter = types.SimpleNamespace(depth=0.13), types.SimpleNamespace(depth=0.08)
    assert zero_shot.rtg_delta(longer, train) == pytest.approx(0.03)
    far = zero_shot.rtg_shift(poses, zero_shot.rtg_delta(longer, train))
    near = zero_shot.rtg_shift(poses, zero_shot.rtg_delta(shorter, train))
    dist = np.linalg.norm(poses[:, :3, 3], axis=1)
    np.testing.assert_allclose(np.linalg.norm(far[:, :3, 3], axis=1), dist + 0.03, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(near[:, :3, 3], axis=1), dist - 0.02, atol=1e-12)
    np.testing.assert_array_equal(far[:, :3, :3], poses[:, :3, :3])
    # the test gripper's fingertips land where the training gripper's were
    tips = poses[:, :3, 3] + train.depth * poses[:, :3, 2]
    np.testing.assert_allclose(far[:, :3, 3] + longer.depth * far[:, :3, 2], tips, atol=1e-12)
    np.testing.assert_array_equal(zero_shot.rtg_shift(poses, 0.0), poses)
    with pytest.raises(ValueError, match="4, 4"):
        zero_shot.rtg_shift(poses[:, :3], 0.01)
    # real procedural grippers: revolute_2f_0025's fingers reach further than parallel_2f_0025's
    assert (
        zero_shot.rtg_delta(procgrip.generate("revolute_2f", 25), procgrip.generate("parallel_2f", 25)) > 0.02
    )


def test_dtr_gripper_is_read_from_the_training_data(ci_model_dir):
    assert zero_shot.training_gripper_names(ci_model_dir) == ["parallel_2f_0000"]
    assert zero_shot.dtr_gripper(ci_model_dir).name == "parallel_2f_0000"
    assert zero_shot.dtr_gripper(ci_model_dir, "franka_panda").name == "franka_panda"
    assert zero_shot.gripper_by_name("revolute_3f_0004") == procgrip.generate("revolute_3f", 4)
    with pytest.raises(ValueError, match="unknown gripper"):
        zero_shot.gripper_by_name("no_such_gripper")
    with pytest.raises(ValueError, match="--dtr-gripper"):
        zero_shot.dtr_gripper(ci_model_dir.parent)  # no config.json there
    with pytest.raises(SystemExit, match="--dtr-gripper"):
        zero_shot.main(
            ["--model", "m", "--dtr", str(ci_model_dir.parent), "--out", str(ci_model_dir.parent / "x")]
        )


def test_outputs_hold_every_method_in_range(run):
    out, _, _ = run
    for name in (
        "zero_shot.json",
        "zero_shot.md",
        "zero_shot.png",
        *(f"{m}.json" for m in zero_shot.METHODS),
    ):
        assert (out / name).exists(), name
    assert (out / "zero_shot.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(out.glob("*_gallery_*.png"))  # --no-method-plots
    # the defaults: each model method keeps the top 8 of SAMPLES_PER_KEPT x 8 diffusion samples, object filter on
    want = f"the top of {evaluate.SAMPLES_PER_KEPT * 8} diffusion samples, object filter 1 mm"
    assert want in (out / "zero_shot.md").read_text()
    # and names the top-k rule the three model methods share (gxjax.sample's, not the old spread's)
    assert f"kept grasps chosen for {SELECTION} within 20 mm" in (out / "zero_shot.md").read_text()
    assert "object filter 1 mm" in (out / "gxjax.md").read_text() and "object filter" not in (out / "obb.md").read_text()
    saved = json.loads((out / "zero_shot.json").read_text())
    assert list(saved["methods"]) == list(zero_shot.METHODS)
    assert saved["dtr_gripper"]["name"] == "parallel_2f_0000"
    for tag, m in saved["methods"].items():
        assert 0.0 <= m["mAUC"] <= 1.0, tag
        assert set(m["per_gripper"]) == {"parallel_2f_0028"} and set(m["categories"]) == {
            "parallel_2f",
            "all",
        }
        for v in [*m["per_gripper"].values(), *m["categories"].values()]:
            assert 0.0 <= v <= 1.0, (tag, m)
        # the harness's own record agrees
        assert m["mAUC"] == pytest.approx(json.loads((out / f"{tag}.json").read_text())["mAUC"])
    md = (out / "zero_shot.md").read_text()
    assert "Table A1" in md and "Table 1" in md and "parallel_2f_0028" in md
    assert all(f"| {m} |" in md for m in zero_shot.METHODS)
    assert md.count("met") >= 2  # "met" or "missed" for each target


def test_ratios_and_targets_follow_from_the_numbers(run):
    out, _, _ = run
    saved = json.loads((out / "zero_shot.json").read_text())
    cats = {t: m["categories"] for t, m in saved["methods"].items()}
    for base in ("rtg", "dtr"):
        for c, r in saved["ratios"][f"gxjax/{base}"].items():
            if cats[base][c] == 0:
                assert r is None
            else:
                assert r == pytest.approx(cats["gxjax"][c] / cats[base][c])
    t = saved["targets"]["gxjax_vs_rtg"]
    assert t["met"] == (cats["gxjax"]["all"] > 0 and cats["gxjax"]["all"] >= 1.25 * cats["rtg"]["all"])
    t = saved["targets"]["gxjax_vs_dtr"]
    assert list(t["per_category"]) == ["parallel_2f"]
    met = {c: cats["gxjax"][c] > 0 and cats["gxjax"][c] >= 3.0 * cats["dtr"][c] for c in t["per_category"]}
    assert {c: v["met"] for c, v in t["per_category"].items()} == met and t["met"] == all(met.values())
    md = (out / "zero_shot.md").read_text()
    assert ("**met**" if saved["targets"]["gxjax_vs_rtg"]["met"] else "**missed**") in md.split("1.25")[1][
        :200
    ]
    # the comparison rule at its edges: 0 never wins, NaN (no positives) never wins
    assert not zero_shot.at_least(0.0, 0.0, 3.0) and zero_shot.at_least(0.1, 0.0, 3.0)
    assert not zero_shot.at_least(math.nan, 0.1, 1.0) and zero_shot.ratio(0.2, 0.0) is None
    assert zero_shot.ratio(0.3, 0.2) == pytest.approx(1.5)


def test_rtg_predictions_are_dtr_predictions_shifted(run, ci_model_dir):
    """Without the object filter RTG is DTR's ranked grasps shifted; with it (the run's default) the
    filter tests the test gripper on each method's own (shifted) proposals, so both keep only grasps
    free of the object."""
    import gxjax
    from gxjax._src import sample as sample_mod

    out, _, result = run
    test_gripper, train_gripper = procgrip.generate("parallel_2f", 28), procgrip.generate("parallel_2f", 0)
    delta = result["rtg_shift"]["parallel_2f_0028"]
    assert delta == pytest.approx(test_gripper.depth - train_gripper.depth)
    # (the run's sample count, and all its candidates kept: the sampler the run compiled)
    samples, everything = evaluate.SAMPLES_PER_KEPT * 8, zero_shot.ALL_CANDIDATES
    plain = zero_shot.make_methods(ci_model_dir, ci_model_dir, train_gripper, samples=samples)
    assert "object_margin" not in plain["dtr"][1]
    obj = evaluate.test_objects(1)[0]
    cloud = np.asarray(obj.surface_points, np.float64)
    d, ds, _ = plain["dtr"][0](test_gripper, obj, cloud, everything, evaluate._pair_key(0, 0, 0))
    r, rs, _ = plain["rtg"][0](test_gripper, obj, cloud, everything, evaluate._pair_key(0, 0, 0))
    assert len(d) > 0
    np.testing.assert_allclose(r, zero_shot.rtg_shift(d, delta), atol=1e-12)
    np.testing.assert_array_equal(rs, ds)
    # the top-k runs on the test gripper's bases, by gxjax.sample's rule: RTG chooses among its own
    # shifted grasps
    spread = zero_shot.make_methods(ci_model_dir, ci_model_dir, train_gripper, samples=samples, min_separation=0.05)
    assert spread["rtg"][1]["min_separation"] == 0.05 and "min_separation" not in plain["rtg"][1]
    assert spread["rtg"][1]["selection"] == sample_mod.SELECTION
    for tag in ("dtr", "rtg"):
        p, ps, _ = plain[tag][0](test_gripper, obj, cloud, everything, evaluate._pair_key(0, 0, 0))
        q, qs, _ = spread[tag][0](test_gripper, obj, cloud, 8, evaluate._pair_key(0, 0, 0))
        want = gxjax.top_k(p, ps, 8, 0.05)
        np.testing.assert_allclose(q, p[want], atol=1e-12)
        np.testing.assert_array_equal(qs, ps[want])
    for oi, obj in enumerate(evaluate.test_objects(2)):
        cloud = np.asarray(obj.surface_points, np.float64)
        for tag in ("dtr", "rtg"):
            with np.load(out / "predictions" / tag / f"g0000_parallel_2f_0028_o{oi:05d}.npz") as cached:
                assert np.all(np.diff(cached["scores"]) <= 1e-7)
                assert gxjax.object_collision_free(cached["poses"], cloud, test_gripper).all()


def test_rerun_reuses_every_cache(run, monkeypatch):
    out, argv, result = run
    files = sorted(out.glob("ground_truth/*.npz")) + sorted(out.glob("predictions/*/*.npz"))
    before = {str(f): f.stat().st_mtime_ns for f in files}

    def no_labelling(*args, **kwargs):
        raise AssertionError("a rerun must not simulate anything")

    monkeypatch.setattr(mjx_label, "label_batch", no_labelling)
    monkeypatch.setattr("mjx_label._src.run.label_batch", no_labelling)
    again = zero_shot.main(argv)
    assert all(t["predictions_reused"] == 2 for t in again["timing"].values())
    assert json.dumps(evaluate.json_safe(again["methods"])) == json.dumps(
        evaluate.json_safe(result["methods"])
    )
    assert {str(f): f.stat().st_mtime_ns for f in files} == before


def test_mean_record_averages_each_pair_over_the_runs():
    def record(aucs):
        pairs = [
            {"gripper": g, "family": f, "object": o, "auc": a}
            for (g, f, o), a in zip(
                [("p1", "parallel_2f", "o0"), ("p1", "parallel_2f", "o1"), ("r1", "revolute_3f", "o0")], aucs
            )
        ]
        return {"pairs": pairs}

    # the second pair has no positives (NaN in every run); it stays out of every mean
    mean = zero_shot.mean_record([record([0.2, math.nan, 0.1]), record([0.4, math.nan, 0.3])])
    assert mean["per_gripper"]["p1"]["auc"] == pytest.approx(0.3)
    assert mean["per_gripper"]["r1"]["auc"] == pytest.approx(0.2)
    assert mean["categories"]["parallel_2f"]["auc"] == pytest.approx(0.3)
    assert mean["categories"]["all"]["auc"] == pytest.approx(0.25) == mean["mAUC"]
    with pytest.raises(ValueError, match="different"):
        zero_shot.mean_record([record([0.2, 0.1, 0.1]), {"pairs": record([0.2, 0.1, 0.1])["pairs"][:2]}])


def test_several_dtr_runs_are_scored_apart_and_averaged(run, ci_model_dir, tmp_path, monkeypatch):
    from experiments import ship

    out, _, _ = run
    # a second DTR "run": the ci model exported, so a folder of its own (same parameters)
    second = tmp_path / "dtr_exported"
    ship.main(["--workdir", str(ci_model_dir), "--out", str(second)])
    out2 = tmp_path / "zs2"
    for sub in ("ground_truth", "predictions"):  # the single run's caches: only the runs' tags are new
        shutil.copytree(out / sub, out2 / sub)
    dtrs = ["--dtr", str(ci_model_dir), "--dtr", str(second)]
    result = zero_shot.main(["--model", str(ci_model_dir), *dtrs, "--out", str(out2), *ARGS])
    saved = json.loads((out2 / "zero_shot.json").read_text())
    assert saved["dtr_runs"] == [str(ci_model_dir), str(second)]
    assert list(saved["methods"]) == ["gxjax", "dtr", "rtg", "obb", "antipodal", "dtr_1", "rtg_1", "dtr_2", "rtg_2"]
    for tag in ("dtr_1", "rtg_1", "dtr_2", "rtg_2"):
        assert (out2 / f"{tag}.json").exists() and list((out2 / "predictions" / tag).glob("*.npz"))
    m = saved["methods"]
    for base in ("dtr", "rtg"):
        want = (m[f"{base}_1"]["categories"]["all"] + m[f"{base}_2"]["categories"]["all"]) / 2
        assert m[base]["categories"]["all"] == pytest.approx(want)
    # the targets are judged against the mean
    dtr_all = m["dtr"]["categories"]["parallel_2f"]
    assert saved["targets"]["gxjax_vs_dtr"]["per_category"]["parallel_2f"]["dtr"] == pytest.approx(dtr_all)
    assert "mean of 2 runs" in (out2 / "zero_shot.md").read_text()
    # the one run's own row equals the single-run table's dtr (same model, same keys)
    assert m["dtr_1"]["categories"]["all"] == pytest.approx(json.loads((out / "zero_shot.json").read_text())["methods"]["dtr"]["categories"]["all"])
    assert set(result["timing"]) == {"gxjax", "obb", "antipodal", "dtr_1", "rtg_1", "dtr_2", "rtg_2"}
    # the first run was the single run's "dtr": its caches are adopted under the new tags, not
    # labelled again; the second run (another folder, so another identity) adopts none of them
    timing = result["timing"]
    for tag in ("dtr_1", "rtg_1"):
        assert timing[tag]["predictions_reused"] == timing[tag]["pairs"]
    for tag in ("dtr_2", "rtg_2"):
        assert timing[tag]["predictions_reused"] == 0
    for tag in ("dtr_1", "rtg_1", "dtr_2", "rtg_2"):
        for f in (out2 / "predictions" / tag).glob("*.npz"):
            assert json.loads(str(np.load(f)["meta"]))["method"] == tag

    # one folder twice is refused; runs on different grippers are refused
    with pytest.raises(SystemExit):
        zero_shot.parse_args(["--model", "m", "--dtr", str(ci_model_dir), "--dtr", str(ci_model_dir), "--out", "x"])
    monkeypatch.setattr(
        zero_shot, "dtr_gripper", lambda d, name=None: procgrip.generate("parallel_2f", 0 if d == "a" else 1)
    )
    with pytest.raises(ValueError, match="different grippers"):
        zero_shot.dtr_runs_gripper(["a", "b"])


def test_sample_seed_rescores_every_method_beside_the_default(run, monkeypatch):
    """--sample-seed: the same table from other draws (same ground truth), written beside the default."""
    out, argv, result = run
    before = (out / "zero_shot.json").read_text()
    monkeypatch.setattr("mjx_label._src.run.label_batch", lambda *a, **k: pytest.fail("no ground truth relabelled"))
    again = zero_shot.main([*argv, "--sample-seed", "3"])
    assert (out / "zero_shot.json").read_text() == before
    assert (out / "zero_shot_sample3.md").read_text().count("sample seed 3") == 1
    assert (out / "zero_shot_sample3.png").exists() and (out / "gxjax_sample3.json").exists()
    assert set(again["methods"]) == set(result["methods"])
    moved = [again["methods"][m]["mAUC"] != result["methods"][m]["mAUC"] for m in ("gxjax", "dtr", "rtg", "antipodal")]
    assert any(moved)  # other draws (obb's fixed order does not sample)


def test_no_experts_leaves_out_only_the_expert_rows(run, monkeypatch):
    """--no-experts: the model methods' table (ratios and targets) without simulating the experts alone."""
    out, argv, result = run
    monkeypatch.setattr("mjx_label._src.run.label_batch", lambda *a, **k: pytest.fail("nothing to relabel"))
    again = zero_shot.main([*argv, "--no-experts"])
    assert set(again["methods"]) == set(result["methods"]) - set(zero_shot.EXPERT_METHODS)
    assert again["ratios"] == result["ratios"] and again["targets"] == result["targets"]
    assert "| obb |" not in (out / "zero_shot.md").read_text()


def test_a_dtr_trained_on_a_gripper_folder_asks_for_the_folder(monkeypatch, tmp_path):
    monkeypatch.setattr(zero_shot, "training_gripper_names", lambda workdir: ["my_hand"])
    with pytest.raises(ValueError, match="unknown gripper 'my_hand'.*pass its folder as --dtr-gripper DIR"):
        zero_shot.dtr_gripper(tmp_path)
    hand = procgrip.generate("parallel_2f", 5)
    hand.save(tmp_path / "my_hand")
    assert zero_shot.dtr_gripper(tmp_path, str(tmp_path / "my_hand")) == hand
