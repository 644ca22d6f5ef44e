"""experiments.validate: checkpoint choice on validation grippers and objects, end to end at ci scale."""

import json
import math
import shutil

import pytest

from experiments import evaluate, validate

# parallel_2f_0028 has GT positives on the first two held-out objects (tests/test_evaluate.py)
ARGS = ["--grippers", "procedural:28:1", "--objects", "2", "--object-skip", "0", "--gt-grasps", "16",
        "--pred-grasps", "8", "--backend", "c", "--threads", "2", "--no-progress"]


@pytest.fixture(scope="module")
def two_checkpoints(ci_model_dir, tmp_path_factory):
    """A copy of the ci workdir (checkpoint 1) trained on to step 2: checkpoints 1 and 2."""
    import dataclasses

    import gxjax
    from gxjax._src.train import TrainConfig

    workdir = shutil.copytree(ci_model_dir, tmp_path_factory.mktemp("val") / "run")
    record = json.loads((workdir / "config.json").read_text())
    gxjax.train(dataclasses.replace(TrainConfig.ci(), steps=2), record["data_dirs"], workdir, progress=False)
    return workdir


def test_validate_scores_every_checkpoint_and_picks_the_best(two_checkpoints, tmp_path):
    out = tmp_path / "val"
    result = validate.main(["--model", str(two_checkpoints), "--out", str(out), *ARGS])
    assert [c["step"] for c in result["candidates"]] == [1, 2]
    assert result["config"]["grippers"] == ["parallel_2f_0028"]
    aucs = [c["categories"]["all"] for c in result["candidates"]]
    assert all(0.0 <= a <= 1.0 for a in aucs)
    best = max(range(2), key=lambda i: (aucs[i], i))
    assert result["best_step"] == result["candidates"][best]["step"]
    assert result["best_model"] == str(two_checkpoints.resolve())
    other = result["candidates"][1 - best]["vs_best"]  # the other one, against the best
    assert result["candidates"][best]["vs_best"] is None and other["low"] <= other["mean"] <= other["high"]
    on_disk = json.loads((out / "validation.json").read_text())
    assert on_disk["best"] == result["best"] and len(on_disk["candidates"]) == 2
    assert f"**{result['best']}**" in (out / "validation.md").read_text()
    # each candidate is the evaluate harness on that checkpoint: its predictions name the step
    for c in result["candidates"]:
        assert json.loads((out / f"{c['tag']}.json").read_text())["config"]["step"] == c["step"]

    # a rerun relabels nothing; DIR@STEPS (like --steps, below) restricts the candidates
    again = validate.main(["--model", f"{two_checkpoints}@2", "--out", str(out), *ARGS])
    assert [c["step"] for c in again["candidates"]] == [2]
    assert json.loads((out / f"{again['best']}.json").read_text())["timing"]["predictions_reused"] == 2
    assert again["candidates"][0]["categories"]["all"] == pytest.approx(aucs[1])

    # the object filter's margin is validated like a checkpoint: one candidate per margin, and the
    # plain mixture of experts with --no-object-filter; each has its own caches
    # (--pred-samples: the discriminator keeps --pred-grasps of that many diffusion samples)
    margins = validate.main(["--model", str(two_checkpoints), "--out", str(out), "--steps", "2",
                             "--object-margin", "0.001", "--no-object-filter", "--pred-samples", "16", *ARGS])
    tags = [c["tag"] for c in margins["candidates"]]
    name = two_checkpoints.name
    assert tags == [f"{name}_step2_object1mm_sep20mm_samples16", f"{name}_step2_sep20mm_samples16"]
    assert [c["object_margin"] for c in margins["candidates"]] == [0.001, None]
    assert margins["best_object_margin"] in (0.001, None) and margins["best_min_separation"] == 0.02
    plain = json.loads((out / f"{tags[1]}.json").read_text())
    assert "object_margin" not in plain["config"] and plain["config"]["samples"] == 16
    assert plain["config"]["min_separation"] == 0.02 and plain["timing"]["predictions_reused"] == 0
    # so is the spread of the kept grasps (0: the plain top-k, whose identity names no spread)
    spreads = validate.main(["--model", str(two_checkpoints), "--out", str(out), "--steps", "2", "--no-object-filter",
                             "--min-separation", "0", "0.02", "--pred-samples", "16", *ARGS])
    assert [c["tag"] for c in spreads["candidates"]] == [f"{name}_step2_samples16", tags[1]]
    assert [c["min_separation"] for c in spreads["candidates"]] == [0.0, 0.02]
    assert "min_separation" not in json.loads((out / f"{name}_step2_samples16.json").read_text())["config"]
    assert json.loads((out / f"{tags[1]}.json").read_text())["timing"]["predictions_reused"] == 2
    with pytest.raises(SystemExit):
        validate.parse_args(["--model", "m", "--out", "o", "--pred-samples", "4", *ARGS])  # fewer than kept

    # several sample seeds: each pair's AUC is the mean over the seeds' draws (seed 0's are the
    # cached ones above), the per-seed mAUCs are kept, and the default outputs stay as they were
    before = (out / "validation.json").read_text()
    seeds = validate.main(["--model", f"{two_checkpoints}@2", "--out", str(out), "--sample-seeds", "0", "5", *ARGS])
    c = seeds["candidates"][0]
    one = json.loads((out / f"{c['tag']}.json").read_text())
    five = json.loads((out / f"{c['tag']}_sample5.json").read_text())
    assert c["per_sample_seed"] == {"0": pytest.approx(one["mAUC"]), "5": pytest.approx(five["mAUC"])}
    assert c["categories"]["all"] == pytest.approx((one["mAUC"] + five["mAUC"]) / 2)  # one gripper, both objects scored
    assert (out / "validation.json").read_text() == before and (out / "validation_sample0-5.md").exists()
    assert "sample seeds 0, 5" in (out / "validation_sample0-5.md").read_text()
    with pytest.raises(SystemExit):
        validate.parse_args(["--model", "m", "--out", "o", "--sample-seeds", "1", "1", *ARGS])


def test_validate_refuses_a_training_gripper_and_missing_steps(two_checkpoints, tmp_path):
    base = ["--model", str(two_checkpoints), "--out", str(tmp_path), *ARGS]
    with pytest.raises(SystemExit, match="trained on the validation gripper.*parallel_2f_0000"):
        validate.main([*base, "--grippers", "procedural:0:1"])
    with pytest.raises(SystemExit, match="has none of the checkpoints"):
        validate.main([*base, "--steps", "7"])
    with pytest.raises(SystemExit, match="not a training workdir"):
        validate.main(["--model", str(tmp_path), "--out", str(tmp_path), *ARGS])
    # an exported model is a candidate of its one step, and its recorded training grippers are refused too
    from experiments import ship

    exported = tmp_path / "exported"
    ship.main(["--workdir", str(two_checkpoints), "--out", str(exported)])
    assert validate.checkpoint_steps(exported) == [2]
    with pytest.raises(SystemExit, match="trained on the validation gripper.*parallel_2f_0000"):
        validate.main(["--model", str(exported), "--out", str(tmp_path), *ARGS, "--grippers", "procedural:0:1"])


def test_validation_objects_follow_the_reported_test_objects():
    first = evaluate.test_objects(3)
    assert [o.name for o in evaluate.test_objects(2, skip=1)] == [o.name for o in first[1:]]


def test_best_candidate_rule():
    def c(tag, auc):
        return {"tag": tag, "categories": {"all": auc}}

    assert validate.model_and_steps("runs/a", None) == ("runs/a", None)
    assert validate.model_and_steps("runs/a@3000,5000", [7]) == ("runs/a", [3000, 5000])
    assert validate.model_and_steps("runs/x@home", [7]) == ("runs/x@home", [7])  # an @ in a name
    assert validate.best_candidate([c("a", 0.2), c("b", 0.3), c("c", 0.1)])["tag"] == "b"
    assert validate.best_candidate([c("a", 0.3), c("b", 0.3)])["tag"] == "b"  # a tie: the later one
    assert validate.best_candidate([c("a", math.nan), c("b", 0.0), c("d", None)])["tag"] == "b"


def test_paired_difference_resamples_grippers():
    def rows(aucs):
        return [{"gripper": g, "object": o, "auc": a} for (g, o), a in aucs.items()]

    a = rows({("g0", "o0"): 0.5, ("g0", "o1"): 0.7, ("g1", "o0"): 0.2, ("g1", "o1"): None})
    b = rows({("g0", "o0"): 0.4, ("g0", "o1"): 0.4, ("g1", "o0"): 0.3})
    d = validate.paired_difference(a, b)
    # shared rated pairs: +0.1, +0.3 (g0) and -0.1 (g1); the g1/o1 pair has no AUC
    assert d["mean"] == pytest.approx(0.1)
    # resampling whole grippers: all-g0 draws give +0.2, all-g1 draws -0.1, the rest between
    assert -0.1 - 1e-9 <= d["low"] <= d["mean"] <= d["high"] <= 0.2 + 1e-9 and d["low"] < d["high"]
    same = validate.paired_difference(a, a)
    assert same == {"mean": 0.0, "low": 0.0, "high": 0.0}
    assert validate.paired_difference(a, rows({("g9", "o0"): 0.1})) is None
