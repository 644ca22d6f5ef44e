"""experiments.ablate end to end at ci scale (C backend): gripper-subset and encoding variants
trained on the same tiny data, evaluated by the `experiments.evaluate` harness on one held-out test
gripper x 1 object, with one shared ground truth.

The data are test_finetune's (`tiny_labels`: label_run resumes, so whichever module runs first
labels them). The subsets and the swept_volume variant share the ci step shapes and seed 0 with
test_finetune, so the train step compiles once per session; one more encoding costs one compile,
which is why the encoding test runs swept_volume alone (the loop over encodings is the same code).
"""

from __future__ import annotations

import json
import math

import pytest

from experiments import ablate

SUBSETS = ("names:revolute_2f_0000", "proc:2")
EVAL = [
    "--preset",
    "ci",
    "--steps",
    "2",
    "--seed",
    "0",
    "--test-grippers",
    "procedural:28:1",
    "--objects",
    "1",
    "--gt-grasps",
    "16",
    "--pred-grasps",
    "8",
    "--backend",
    "c",
    "--threads",
    "1",
    "--no-progress",
    "--no-variant-plots",
]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    from test_finetune import tiny_labels

    labels = tiny_labels(tmp_path_factory)
    out = tmp_path_factory.mktemp("ablate")
    grippers = ablate.main(
        ["grippers", "--data", str(labels), "--subsets", *SUBSETS, "--out", str(out), *EVAL]
    )
    encoding = ablate.main(
        ["encoding", "--data", str(labels), "--encodings", "swept_volume", "--out", str(out), *EVAL]
    )
    return labels, out, {"grippers": grippers, "encoding": encoding}


def test_outputs_and_winners(runs):
    _, out, records = runs
    for kind, record in records.items():
        saved = json.loads((out / f"ablate_{kind}.json").read_text())
        assert set(saved) >= {"kind", "config", "variants", "winners"}
        assert saved["winners"] == record["winners"] and saved["kind"] == kind
        for name, v in saved["variants"].items():
            assert v["final_step"] == 2 and (v["mAUC"] is None or 0.0 <= v["mAUC"] <= 1.0), (name, v)
            assert "all" in v["categories"] and "parallel_2f" in v["categories"]
            assert (out / "eval" / f"{v['tag']}.json").exists()  # the harness's own record
        # the winners are the arg-max of the per-category mAUCs, None for a tie
        for cat, best in saved["winners"].items():
            vals = {n: v["categories"].get(cat) for n, v in saved["variants"].items()}
            vals = {n: x for n, x in vals.items() if x is not None and not math.isnan(x)}
            top = [n for n, x in vals.items() if x == max(vals.values())] if vals else []
            assert saved["best"][cat] == top and best == (top[0] if len(top) == 1 else None)
        md = (out / f"ablate_{kind}.md").read_text()
        assert all(f"| {n} |" in md for n in saved["variants"]) and "Winners:" in md
        assert (out / f"ablate_{kind}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # each variant against the first one, paired over the test pairs (one pair here)
    first, second = (records["grippers"]["variants"][n] for n in SUBSETS)
    assert records["grippers"]["reference"] == SUBSETS[0] and first["vs_reference"] is None
    d = second["vs_reference"]
    if d is not None:  # None only when neither variant rates the pair (no positives)
        assert d["mean"] == pytest.approx(second["mAUC"] - first["mAUC"]) and d["low"] <= d["mean"] <= d["high"]
    assert f"minus {SUBSETS[0]}" in (out / "ablate_grippers.md").read_text()
    assert list(records["grippers"]["variants"]) == list(SUBSETS)
    assert records["encoding"]["variants"]["swept_volume"]["encoding"] == "swept_volume"
    # one ground truth for every variant: one gripper x one object, labelled once
    assert len(list((out / "eval" / "ground_truth").glob("*.npz"))) == 1


def test_subsets_train_on_their_grippers_only(runs):
    _, out, records = runs
    v = records["grippers"]["variants"]
    assert v["names:revolute_2f_0000"]["grippers"] == ["revolute_2f_0000"]
    assert v["proc:2"]["grippers"] == ["parallel_2f_0000", "revolute_2f_0000"]
    assert v["proc:2"]["train_pairs"] == 2 * v["names:revolute_2f_0000"]["train_pairs"]
    cfg = json.loads((out / "runs" / v["names:revolute_2f_0000"]["tag"] / "config.json").read_text())
    assert cfg["train"]["data"]["grippers"] == ["revolute_2f_0000"]


def test_resolve_subset():
    names = ("franka_panda", "parallel_2f_0000", "revolute_2f_0000", "wsg_50")
    assert ablate.resolve_subset("real", names) == ("franka_panda", "wsg_50")
    assert ablate.resolve_subset("real:wsg_50", names) == ("wsg_50",)
    assert ablate.resolve_subset("proc:2", names) == ("parallel_2f_0000", "revolute_2f_0000")
    assert ablate.resolve_subset("all", names) is None
    with pytest.raises(ValueError, match=r"revolute_3f_0000.*the data, which has"):
        ablate.resolve_subset("proc:3", names)  # 3 = one of each family: revolute_3f_0000 is missing
    for bad in ("proc:x", "proc:0", "nope", "names:"):
        with pytest.raises(ValueError, match="subset"):
            ablate.resolve_subset(bad, names)
    assert ablate.winners(
        {"a": {"categories": {"all": 0.2, "x": math.nan}}, "b": {"categories": {"all": 0.5, "x": math.nan}}}
    ) == {"all": "b", "x": None}
    tied = {
        "a": {"categories": {"all": 0.0}},
        "b": {"categories": {"all": 0.0}},
        "c": {"categories": {"all": -1.0}},
    }
    assert ablate.winners(tied) == {"all": None} and ablate.best_variants(tied) == {"all": ["a", "b"]}
    assert ablate.variant_tag("grippers", "real:franka_panda,wsg_50") == "grippers-real_franka_panda_wsg_50"


def test_base_config_overrides_every_variants_recipe():
    small = ablate.base_config("small", seed=3)
    assert small.seed == 3 and small.model == ablate.base_config("small", 0).model
    changed = ablate.base_config("small", 3, steps=7, translation_schedule="cosine", checkpoint_every=5)
    assert (changed.steps, changed.checkpoint_every) == (7, 5)
    assert changed.model.diffusion.translation_schedule == "cosine"
    # nothing else of the preset moves: the variants differ only in what the ablation varies
    assert changed.model.gripper_encoding == small.model.gripper_encoding and changed.data == small.data
    args = ablate.parse_args(["encoding", "--data", "d", "--out", "o", "--translation-schedule", "cosine",
                              "--data-workers", "8", "--checkpoint-every", "500"])
    assert (args.translation_schedule, args.data_workers, args.checkpoint_every) == ("cosine", 8, 500)
