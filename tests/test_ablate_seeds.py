"""experiments.ablate_seeds: pooling `experiments.ablate` runs of several training seeds, on runs
written in ablate's layout (ablate_<kind>.json + eval/<tag>.json) with known per-pair AUCs."""

from __future__ import annotations

import json

import pytest

from experiments import ablate, ablate_seeds

GRIPPERS = [("parallel_2f_0025", "parallel_2f"), ("parallel_2f_0026", "parallel_2f"),
            ("revolute_3f_0025", "revolute_3f"), ("revolute_3f_0026", "revolute_3f")]
OBJECTS = ["obj_a", "obj_b"]


def _write_run(folder, seed, aucs: dict, test_grippers="g", steps=8, positives=lambda g, o: 5):
    """aucs: {variant: f(gripper index, object index) -> AUC or None}; writes a run like ablate's,
    with `positives(g, o)` ground-truth positives per pair."""
    (folder / "eval").mkdir(parents=True)
    variants = {}
    for name, auc_of in aucs.items():
        tag = ablate.variant_tag("encoding", name)
        rows = [{"gripper": g, "family": fam, "object": o, "auc": auc_of(gi, oi), "positives": positives(gi, oi)}
                for gi, (g, fam) in enumerate(GRIPPERS) for oi, o in enumerate(OBJECTS)]
        (folder / "eval" / f"{tag}.json").write_text(json.dumps({"pairs": rows}))
        cats = {}
        for fam in ("parallel_2f", "revolute_3f", "all"):
            vals = [r["auc"] for r in rows if (fam == "all" or r["family"] == fam) and r["auc"] is not None]
            cats[fam] = sum(vals) / len(vals)
        variants[name] = {"tag": tag, "categories": cats, "workdir": f"/elsewhere/{tag}"}
    config = {"preset": "ci", "steps": steps, "translation_schedule": "cosine", "seed": seed,
              "test_grippers": test_grippers, "objects": len(OBJECTS), "object_source": "procedural",
              "gt_grasps": 16, "pred_grasps": 8, "planner": "diffusion"}
    record = {"kind": "encoding", "config": config, "variants": variants, "reference": next(iter(variants)),
              "winners": ablate.winners(variants), "best": ablate.best_variants(variants)}
    (folder / "ablate_encoding.json").write_text(json.dumps(record))
    return folder


def test_pooled_table_differences_and_seed_noise(tmp_path):
    # seed 0: swept 0.5 everywhere, onehot 0.2; seed 1: swept 0.3, onehot 0.2 but one pair unrated
    # (no positives in that seed's ground truth), which must not count as 0
    run0 = _write_run(tmp_path / "s0", 0, {"swept_volume": lambda g, o: 0.5, "type_onehot": lambda g, o: 0.2})
    run1 = _write_run(tmp_path / "s1", 1, {"swept_volume": lambda g, o: 0.3,
                                           "type_onehot": lambda g, o: None if (g, o) == (0, 0) else 0.2})
    res = ablate_seeds.pool([run0, run1], "encoding", tmp_path / "out")
    swept, onehot = res["variants"]["swept_volume"], res["variants"]["type_onehot"]
    assert res["seeds"] == [0, 1] and res["reference"] == "swept_volume"
    assert swept["categories"]["all"] == pytest.approx(0.4)
    assert onehot["categories"]["parallel_2f"] == pytest.approx(0.2)
    assert swept["per_seed"]["0"]["all"] == pytest.approx(0.5) and swept["per_seed"]["1"]["all"] == pytest.approx(0.3)
    # every pair the one-hot rates is 0.2 below the pooled reference; grippers resampled, so no spread
    d = onehot["vs_reference"]["all"]
    assert d["mean"] == pytest.approx(-0.2) and d["low"] == pytest.approx(-0.2) and d["high"] == pytest.approx(-0.2)
    assert set(onehot["vs_reference"]) == {"parallel_2f", "revolute_3f", "all"}
    noise = res["seed_noise"]
    assert [n["seeds"] for n in noise] == [[0, 1]]
    assert noise[0]["categories"]["all"]["mean"] == pytest.approx(-0.2)
    assert swept["seed_wins"]["all"] == 2 and onehot["seed_wins"]["all"] == 0
    assert res["winners"]["all"] == "swept_volume"
    md = (tmp_path / "out" / "ablate_encoding_seeds.md").read_text()
    assert "0.400 **best** (0.500 / 0.300)" in md and "-0.200 [-0.200, -0.200]" in md
    saved = json.loads((tmp_path / "out" / "ablate_encoding_seeds.json").read_text())
    assert saved["variants"]["type_onehot"]["vs_reference"]["all"]["mean"] == pytest.approx(-0.2)
    assert (tmp_path / "out" / "ablate_encoding_seeds.png").stat().st_size > 0


def test_pair_rated_by_no_seed_stays_unrated():
    rows = [[{"gripper": "g", "family": "parallel_2f", "object": "o", "auc": None}],
            [{"gripper": "g", "family": "parallel_2f", "object": "o", "auc": float("nan")}]]
    assert ablate_seeds.pool_pairs(rows)[0]["auc"] is None
    rows[1][0]["auc"] = 0.25
    assert ablate_seeds.pool_pairs(rows)[0]["auc"] == 0.25


def test_refuses_runs_that_are_not_one_ablation_under_two_seeds(tmp_path):
    one = {"swept_volume": lambda g, o: 0.5}
    run0 = _write_run(tmp_path / "a", 0, one)
    with pytest.raises(ValueError, match="distinct training seeds"):
        ablate_seeds.pool([run0, _write_run(tmp_path / "b", 0, one)], "encoding", tmp_path / "o")
    with pytest.raises(ValueError, match="'steps'"):
        ablate_seeds.pool([run0, _write_run(tmp_path / "c", 1, one, steps=9)], "encoding", tmp_path / "o")
    with pytest.raises(ValueError, match="variants"):
        ablate_seeds.pool([run0, _write_run(tmp_path / "d", 1, {"open_box": lambda g, o: 0.5})], "encoding",
                          tmp_path / "o")
    with pytest.raises(ValueError, match="at least 2"):
        ablate_seeds.pool([run0], "encoding", tmp_path / "o")
    with pytest.raises(FileNotFoundError, match="ablate_grippers.json"):
        ablate_seeds.pool([run0, tmp_path / "c"], "grippers", tmp_path / "o")
    (tmp_path / "a" / "eval" / "encoding-swept_volume.json").unlink()
    with pytest.raises(FileNotFoundError, match="per-pair record"):
        ablate_seeds.pool([run0, tmp_path / "c"], "encoding", tmp_path / "o")


def test_a_seeds_variants_may_come_from_several_folders(tmp_path):
    """Variants run apart (one folder each, same config and seed) pool as if one folder held them,
    in the order given; the pairs whose ground truth differs between a seed's folders are counted."""
    swept = {0: lambda g, o: 0.5, 1: lambda g, o: 0.3}
    onehot = {0: lambda g, o: 0.2 + 0.1 * g, 1: lambda g, o: 0.35}  # each wins one seed
    whole = [_write_run(tmp_path / f"whole{s}", s, {"swept_volume": swept[s], "type_onehot": onehot[s]})
             for s in (0, 1)]
    apart = [[_write_run(tmp_path / f"s{s}_swept", s, {"swept_volume": swept[s]}),
              _write_run(tmp_path / f"s{s}_onehot", s, {"type_onehot": onehot[s]},
                         positives=lambda g, o, s=s: 6 if (s, g, o) == (1, 2, 1) else 5)] for s in (0, 1)]
    a = ablate_seeds.pool(whole, "encoding", tmp_path / "a")
    b = ablate_seeds.pool(apart, "encoding", tmp_path / "b")
    assert b["variants"] == a["variants"] and b["seed_noise"] == a["seed_noise"] and b["winners"] == a["winners"]
    assert b["variants"]["type_onehot"]["seed_wins"]["all"] == 1  # the seed's winner over both folders
    assert b["runs"][0] == f"{apart[0][0]},{apart[0][1]}" and "ground_truth_differs" not in a
    assert b["ground_truth_differs"] == {"0": 0, "1": 1}
    assert "seed 0: 0, seed 1: 1" in (tmp_path / "b" / "ablate_encoding_seeds.md").read_text()
    # the command line joins a seed's folders with commas
    cli = ablate_seeds.main([",".join(map(str, group)) for group in apart] + ["--kind", "encoding", "--out",
                                                                               str(tmp_path / "c")])
    assert cli["variants"] == b["variants"]
    # one seed's folders must be one ablation under one seed, each variant in one of them
    other_seed = _write_run(tmp_path / "s9_onehot", 9, {"type_onehot": onehot[0]})
    with pytest.raises(ValueError, match="'seed'"):
        ablate_seeds.pool([[apart[0][0], other_seed], apart[1]], "encoding", tmp_path / "d")
    with pytest.raises(ValueError, match="earlier folder of the same seed"):
        ablate_seeds.pool([[whole[0], apart[0][1]], apart[1]], "encoding", tmp_path / "d")
