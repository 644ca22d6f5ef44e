"""experiments.finetune end to end at ci scale: the three arms, their curves and the target verdict,
and a rerun that resumes every arm without reading the pretrained source again.

Data (C backend, shared with test_ablate through the session's base temp folder, label_run resumes):
parallel_2f_0000 and revolute_2f_0000 x procedural objects 0-3 (0 and 3 are held out) x 16
candidates. revolute_2f_0000 has positives in both splits, so it is the fine-tuning gripper. Every
run uses seed 0 and the ci shapes, so the train step compiles once per session (test_ablate,
test_gxjax_sample and test_gxjax_train reuse it: `train._step_config`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil

import numpy as np
import pytest

from experiments import finetune

GRIPPER = "revolute_2f_0000"
SEED = 0


def tiny_labels(tmp_path_factory):
    import mjx_label
    from experiments.label import make_grippers

    out = tmp_path_factory.getbasetemp() / "tiny_labels"
    objects = [mjx_label.load_object("procedural", i) for i in range(4)]
    mjx_label.label_run(out, make_grippers(2), objects, 16, seed=0, backend="c", threads=1, progress=False)
    return out


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    """Sources (a 2-step model on both grippers, one on GRIPPER alone) and a 2-step fine-tune run."""
    from gxjax._src.train import train

    labels = tiny_labels(tmp_path_factory)
    root = tmp_path_factory.mktemp("finetune")
    arm = finetune.arm_config("ci", GRIPPER, steps=2, eval_every=1, seed=SEED)
    train(  # a checkpoint at every step: test_source_step_and_longer_scratch starts from step 1
        dataclasses.replace(arm, data=dataclasses.replace(arm.data, grippers=None), checkpoint_every=1),
        labels,
        root / "cross",
        progress=False,
    )
    train(arm, labels, root / "single", progress=False)
    args = [
        "--gripper",
        GRIPPER,
        "--data",
        str(labels),
        "--pretrained",
        str(root / "cross"),
        "--single",
        str(root / "single"),
        "--steps",
        "2",
        "--eval-every",
        "1",
        "--preset",
        "ci",
        "--seed",
        str(SEED),
        "--out",
        str(root / "out"),
        "--no-progress",
    ]
    record = finetune.main(args)
    return root, args, record


def test_outputs_and_curves(setup):
    root, _, record = setup
    out = root / "out"
    saved = json.loads((out / "finetune.json").read_text())
    assert set(saved["arms"]) == set(finetune.ARMS)
    for arm, a in saved["arms"].items():
        c = a["curve"]
        assert c["step"] == [0, 1, 2], arm  # step 0 (the start) and every eval-every step
        assert all(0 <= t < 1.0 for t in c["translation_error"]), c  # m, within the 0.1-0.2 m objects
        assert all(0 <= r <= math.pi for r in c["rotation_error"]), c
        assert all(0 <= x <= 1 for x in c["recall_1cm"]), c
        assert a["final"]["translation_error"] == c["translation_error"][-1]
        assert a["test_pairs"] == 2  # GRIPPER's two held-out objects, nothing of the other gripper
    assert saved["arms"]["scratch"]["source"] is None
    assert saved["arms"]["pretrained"]["source"] == str((root / "cross").resolve())
    # the pretrained arm starts where its source is: its step-0 errors are not the scratch arm's
    assert (
        saved["arms"]["pretrained"]["curve"]["translation_error"][0]
        != saved["arms"]["scratch"]["curve"]["translation_error"][0]
    )
    # the verdict is the one the curves give
    t = saved["target"]
    assert t == record["target"]
    final = saved["arms"]["scratch"]["curve"]["translation_error"][-1]
    assert t["scratch_final_translation_error"] == final and t["scratch_steps"] == 2
    first = next(
        (
            s
            for s, v in zip(
                saved["arms"]["pretrained"]["curve"]["step"],
                saved["arms"]["pretrained"]["curve"]["translation_error"],
            )
            if v <= final
        ),
        None,
    )
    assert t["pretrained_first_step"] == first and t["met"] == (first is not None and first <= 0.4)
    md = (out / "finetune.md").read_text()
    assert ("**MET**" in md) == t["met"] and ("**MISSED**" in md) != t["met"]
    assert ("before any fine-tuning" in md) == t["met_at_start"]
    assert all(f"| {arm} |" in md for arm in finetune.ARMS)
    assert (out / "finetune.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # each arm's run kept the source's kappas (recorded), not its own data's
    cross = json.loads((root / "cross" / "config.json").read_text())
    arm_cfg = json.loads((out / "arms" / "pretrained" / "config.json").read_text())
    assert arm_cfg["kappa_gen"] == pytest.approx(cross["kappa_gen"])
    assert arm_cfg["init_from"]["workdir"] == str((root / "cross").resolve())


def test_target_verdict_from_curves():
    def curve(steps, trans):
        return {
            "step": steps,
            "translation_error": trans,
            "rotation_error": [0.0] * len(steps),
            "recall_1cm": [0.0] * len(steps),
        }

    steps = [0, 10, 20, 50, 100]
    scratch = curve(steps, [0.3, 0.2, 0.1, 0.05, 0.04])
    fast = finetune.target({"scratch": scratch, "pretrained": curve(steps, [0.1, 0.05, 0.039, 0.03, 0.02])})
    assert fast["met"] and fast["pretrained_first_step"] == 20 and fast["max_steps"] == 20
    assert not fast["met_at_start"] and fast["pretrained_translation_error"] == {"start": 0.1, "end": 0.02}
    start = finetune.target({"scratch": scratch, "pretrained": curve(steps, [0.035, 0.04, 0.039, 0.03, 0.02])})
    assert start["met"] and start["met_at_start"] and start["pretrained_first_step"] == 0
    slow = finetune.target({"scratch": scratch, "pretrained": curve(steps, [0.1, 0.05, 0.045, 0.04, 0.03])})
    assert not slow["met"] and slow["pretrained_first_step"] == 50
    never = finetune.target({"scratch": scratch, "pretrained": curve(steps, [0.5] * 5)})
    assert not never["met"] and never["pretrained_first_step"] is None
    with pytest.raises(ValueError, match="no evaluation"):
        finetune.target({"scratch": curve([], []), "pretrained": scratch})


def test_arm_config_takes_the_sources_discriminator_view():
    """Sources from before the local view fine-tune with --disc-local-bins 0 under a preset that has it."""
    assert finetune.arm_config("small", GRIPPER, 2, 1, SEED).model.disc_local_bins == 8
    old = finetune.parse_args(["--gripper", GRIPPER, "--data", "d", "--pretrained", "p", "--single", "s", "--steps", "2",
                               "--eval-every", "1", "--out", "o", "--disc-local-bins", "0"])
    assert finetune.arm_config("small", GRIPPER, 2, 1, SEED, disc_local_bins=old.disc_local_bins).model.disc_local_bins == 0
    # so do sources whose generator learnt the cosine schedule (the shipped model's)
    cosine = finetune.parse_args(["--gripper", GRIPPER, "--data", "d", "--pretrained", "p", "--single", "s", "--steps",
                                  "2", "--eval-every", "1", "--out", "o", "--translation-schedule", "cosine"])
    cfg = finetune.arm_config("small", GRIPPER, 2, 1, SEED, translation_schedule=cosine.translation_schedule)
    assert cfg.model.diffusion.translation_schedule == "cosine"
    assert finetune.arm_config("small", GRIPPER, 2, 1, SEED).model.diffusion.translation_schedule == "scaled_linear"


def test_rerun_resumes_without_reading_the_source(setup):
    """With the pretrained source gone, a rerun continues each arm from its own checkpoint (a re-init
    would fail to load the source), and --steps 3 extends the curves by one evaluation."""
    root, args, record = setup
    cross = root / "cross"
    shutil.move(cross, root / "cross_gone")
    try:
        again = finetune.main(args)
        for arm in finetune.ARMS:
            assert again["arms"][arm]["curve"] == record["arms"][arm]["curve"], arm
        longer = finetune.main([*args[: args.index("--steps") + 1], "3", *args[args.index("--steps") + 2 :]])
    finally:
        shutil.move(root / "cross_gone", cross)
    for arm in finetune.ARMS:
        c = longer["arms"][arm]["curve"]
        assert c["step"] == [0, 1, 2, 3]
        np.testing.assert_array_equal(
            c["translation_error"][:3], record["arms"][arm]["curve"]["translation_error"]
        )
        lines = (root / "out" / "arms" / arm / "metrics.jsonl").read_text().splitlines()
        assert [json.loads(x)["step"] for x in lines if "eval_translation_error" in x] == [0, 1, 2, 3]


def test_source_step_and_longer_scratch(setup):
    """--pretrained-step starts that arm from the chosen checkpoint (recorded), --scratch-steps trains
    only the scratch arm longer and the target is measured against its steps; a rerun asking for
    another source step is refused rather than silently resuming the first."""
    root, args, _ = setup
    out = root / "out_chosen"
    chosen = [*args[: args.index("--out")], "--out", str(out), "--no-progress",
              "--pretrained-step", "1", "--scratch-steps", "3"]
    record = finetune.main(chosen)
    arms = record["arms"]
    assert arms["pretrained"]["source_step"] == 1 and arms["single"]["source_step"] == 2  # latest
    saved = json.loads((out / "arms" / "pretrained" / "config.json").read_text())
    assert saved["init_from"]["step"] == 1
    assert arms["scratch"]["curve"]["step"] == [0, 1, 2, 3] and arms["pretrained"]["curve"]["step"] == [0, 1, 2]
    assert record["target"]["scratch_steps"] == 3 and record["config"]["scratch_steps"] == 3
    md = (out / "finetune.md").read_text()
    assert "2 steps, scratch 3" in md and "@ 1" in md
    from gxjax._src.train import train

    with pytest.raises(ValueError, match="needs init_from"):
        train(finetune.arm_config("ci", GRIPPER, 2, 1, SEED), record["config"]["data"], root / "no_source",
              init_from_step=1, progress=False)
    with pytest.raises(ValueError, match="step 1"):
        finetune.main([*chosen[: chosen.index("--pretrained-step") + 1], "2", *chosen[chosen.index("--pretrained-step") + 2 :]])
