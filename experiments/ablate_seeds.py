"""Pool `experiments.ablate` runs that differ only in the training seed.

  python -m experiments.ablate_seeds abl_seed0/ abl_seed1/ --kind encoding --out abl_pooled/
  python -m experiments.ablate_seeds s0_p25/,s0_p50/ s1_p25/,s1_p50/ --kind grippers --out pooled/

A seed's variants may come from several `experiments.ablate` folders (comma-joined: variants run
apart, e.g. by `tools/gpu_ablate_together.sh` or on two machines) of the same config and seed.
Each folder scored its variants against its own ground truth, labelled by the same command, so
equal up to the C backend's thread order. The record counts the pairs where they differ
("ground_truth_differs"), since a paired difference there is partly a difference of labels.

One training run per variant tells variants apart only as far as training noise allows, and
`experiments.ablate`'s intervals resample test grippers, not training runs. This reads each run's
ablate_<kind>.json and its variants' per-pair records (<run>/eval/<tag>.json), checks that the runs
are the same ablation (kind, variants, test grippers, objects, preset, steps) under distinct seeds,
and reports per variant and category:

- the mAUC of every seed and the pooled mAUC (each pair's AUC averaged over the seeds that rate
  it, then the pairs averaged as `gxjax._src.metrics.summarize` does);
- the pooled all-pairs difference to the reference (the first variant) and its 90% bootstrap
  interval over test grippers (`experiments.validate.paired_difference`), overall and per family;
- how many seeds each variant wins, per category;
- the training noise: the reference's difference between every two seeds (same data, same test
  pairs, another seed). A pooled difference smaller than that is not a finding.

Outputs in <out>: ablate_<kind>_seeds.json {"kind", "runs", "seeds", "reference", "variants":
{variant: {"per_seed": {seed: {category: mAUC}}, "categories": {category: pooled mAUC},
"vs_reference": {category: {"mean", "low", "high"}} (absent for the reference), "seed_wins":
{category: seeds won}}}, "seed_noise": [{"seeds": [a, b], "categories": {category: {"mean",
"low", "high"}}}] (the reference, seed b minus seed a), "winners": {category: the variant with
the highest pooled mAUC, null for a tie}}, ablate_<kind>_seeds.md (the tables) and
ablate_<kind>_seeds.png (pooled bars with every seed's value as a dot). With joined folders also
"ground_truth_differs": {seed: pairs whose positives differ between that seed's folders}.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
from pathlib import Path

from experiments import ablate
from experiments.ablate import KINDS, best_variants, format_interval, format_mauc, winners, winners_line

# what must match between runs for their seeds to be pooled (the seed itself must differ)
_SAME_CONFIG = ("preset", "steps", "translation_schedule", "test_grippers", "objects", "object_source",
                "gt_grasps", "pred_grasps", "planner")


def _load_run(run: Path, kind: str, view: str) -> tuple[dict, dict[str, list[dict]]]:
    stem = f"ablate_{kind}" if view == "full" else f"ablate_{kind}_{view}"
    path = run / f"{stem}.json"
    if not path.is_file():
        raise FileNotFoundError(f"{run}: no {path.name} (is it an `experiments.ablate {kind}` output folder?)")
    record = json.loads(path.read_text())
    pairs = {}
    for name, v in record["variants"].items():
        # the record's workdir may name another machine's folder; the eval folder travels with the run
        eval_path = run / "eval" / f"{v['tag']}.json"
        if not eval_path.is_file():
            raise FileNotFoundError(f"{run}: variant {name!r} has no per-pair record {eval_path}")
        pairs[name] = json.loads(eval_path.read_text())["pairs"]
    return record, pairs


def _require_same_config(record: dict, first: dict, keys, where, first_where, why: str) -> None:
    """A ValueError naming the first of `keys` whose config value differs between two records."""
    for key in keys:
        if record["config"].get(key) != first["config"].get(key):
            raise ValueError(f"{where}: config {key!r} is {record['config'].get(key)!r}, {first_where} has "
                             f"{first['config'].get(key)!r}: {why}")


def _load_seed(folders: list[Path], kind: str, view: str) -> tuple[dict, dict[str, list[dict]], int]:
    """One seed's record and per-pair rows, its variants gathered from `folders` (module docstring),
    and how many (gripper, object) pairs have other ground-truth positives in a later folder than
    in the first."""
    loaded = [_load_run(f, kind, view) for f in folders]
    (record, pairs), rest = loaded[0], loaded[1:]
    if not rest:
        return record, pairs, 0
    record = {**record, "variants": dict(record["variants"])}
    pairs = dict(pairs)
    first_positives = {(r["gripper"], r["object"]): r.get("positives") for r in next(iter(pairs.values()))}
    differs = set()
    for folder, (rec, part) in zip(folders[1:], rest):
        _require_same_config(rec, record, (*_SAME_CONFIG, "seed"), folder, folders[0],
                             "one seed's folders must be one ablation")
        for name in rec["variants"]:
            if name in record["variants"]:
                raise ValueError(f"{folder}: variant {name!r} is in an earlier folder of the same seed too")
            record["variants"][name] = rec["variants"][name]
            pairs[name] = part[name]
        differs |= {(r["gripper"], r["object"]) for r in next(iter(part.values()))
                    if (r["gripper"], r["object"]) in first_positives
                    and r.get("positives") != first_positives[(r["gripper"], r["object"])]}
    record["best"] = best_variants(record["variants"])
    return record, pairs, len(differs)


def _check_same_ablation(records: list[dict], runs: list[str]) -> None:
    first = records[0]
    for run, rec in zip(runs[1:], records[1:]):
        if list(rec["variants"]) != list(first["variants"]):
            raise ValueError(f"{run}: variants {list(rec['variants'])} differ from {runs[0]}'s "
                             f"{list(first['variants'])}")
        _require_same_config(rec, first, _SAME_CONFIG, run, runs[0], "not the same ablation under another seed")
    seeds = [rec["config"]["seed"] for rec in records]
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"runs {[str(r) for r in runs]} have seeds {seeds}: pooling needs distinct training seeds")


def _finite(x) -> bool:
    return x is not None and math.isfinite(x)


def pool_pairs(rows_per_seed: list[list[dict]]) -> list[dict]:
    """One row per (gripper, object) with its AUC averaged over the seeds whose ground truth has
    positives there (None where none has): rows are `experiments.evaluate`'s "pairs" records."""
    pooled: dict[tuple[str, str], dict] = {}
    for rows in rows_per_seed:
        for r in rows:
            entry = pooled.setdefault((r["gripper"], r["object"]),
                                      {"gripper": r["gripper"], "family": r["family"], "object": r["object"],
                                       "aucs": []})
            if _finite(r["auc"]):
                entry["aucs"].append(r["auc"])
    return [{"gripper": e["gripper"], "family": e["family"], "object": e["object"],
             "auc": sum(e["aucs"]) / len(e["aucs"]) if e["aucs"] else None} for e in pooled.values()]


def _category_means(rows: list[dict]) -> dict:
    from gxjax._src import metrics

    means, _ = metrics.summarize([{"family": r["family"], "auc": math.nan if r["auc"] is None else r["auc"]}
                                  for r in rows], key="family")
    return {c: m["auc"] for c, m in means.items()}


def _differences(rows_a: list[dict], rows_b: list[dict], cats, seed: int) -> dict:
    from experiments.validate import paired_difference

    return {c: paired_difference([r for r in rows_a if c == "all" or r["family"] == c],
                                 [r for r in rows_b if c == "all" or r["family"] == c], seed) for c in cats}


def pool(runs, kind: str, out, view: str = "full") -> dict:
    """Pool ablation runs of several training seeds; writes <out>/ablate_<kind>_seeds.{json,md,png}
    (see the module docstring) and returns the JSON record."""
    folders = [[Path(f) for f in (r if isinstance(r, (list, tuple)) else [r])] for r in runs]
    runs = [",".join(str(f) for f in group) for group in folders]
    if len(runs) < 2:
        raise ValueError(f"pooling needs at least 2 runs, got {len(runs)}")
    if kind not in KINDS:
        raise ValueError(f"kind {kind!r} is not one of {KINDS}")
    loaded = [_load_seed(group, kind, view) for group in folders]
    records, pairs = [rec for rec, _, _ in loaded], [p for _, p, _ in loaded]
    _check_same_ablation(records, runs)
    seeds = [rec["config"]["seed"] for rec in records]
    names = list(records[0]["variants"])
    reference = names[0]
    pooled = {name: pool_pairs([p[name] for p in pairs]) for name in names}
    variants = {name: {"per_seed": {str(s): rec["variants"][name]["categories"] for s, rec in zip(seeds, records)},
                       "categories": _category_means(pooled[name])} for name in names}
    cats = list(variants[reference]["categories"])
    for name in names[1:]:
        variants[name]["vs_reference"] = _differences(pooled[name], pooled[reference], cats, seeds[0])
    for name in names:
        variants[name]["seed_wins"] = {
            c: sum(name in rec["best"].get(c, []) and len(rec["best"][c]) == 1 for rec in records) for c in cats}
    noise = [{"seeds": [seeds[i], seeds[j]],
              "categories": _differences(pairs[j][reference], pairs[i][reference], cats, seeds[0])}
             for i, j in itertools.combinations(range(len(runs)), 2)]
    result = {
        "kind": kind,
        "runs": runs,
        "seeds": seeds,
        "config": {k: records[0]["config"].get(k) for k in _SAME_CONFIG},
        "reference": reference,
        "variants": variants,
        "seed_noise": noise,
        "winners": winners(variants),
        "best": best_variants(variants),
    }
    if any(len(group) > 1 for group in folders):
        result["ground_truth_differs"] = {str(s): n for s, (_, _, n) in zip(seeds, loaded)}
    from experiments import evaluate

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    stem = f"ablate_{kind}_seeds" if view == "full" else f"ablate_{kind}_{view}_seeds"
    (out / f"{stem}.json").write_text(json.dumps(evaluate.json_safe(result), indent=1) + "\n")
    (out / f"{stem}.md").write_text(report(result))
    plot(out / f"{stem}.png", result)
    return result


def report(result: dict) -> str:
    cats, ref, seeds = list(result["winners"]), result["reference"], result["seeds"]
    cfg = result["config"]
    lines = [
        f"# Ablation: {result['kind']}, {len(seeds)} training seeds ({', '.join(map(str, seeds))})",
        "",
        (f"{cfg['preset']} preset, {cfg['steps']} steps; test grippers {cfg['test_grippers']}, {cfg['objects']} "
         "held-out objects. Cells: mAUC (precision-coverage, 2 cm); pooled = each pair's AUC averaged over "
         "the seeds, then over pairs; per seed in brackets."),
        "",
        "| variant | " + " | ".join(cats) + " | seeds won (all) |",
        "|---|" + "---:|" * len(cats) + "---:|",
    ]
    for name, v in result["variants"].items():
        cells = []
        for c in cats:
            per_seed = " / ".join(format_mauc(v["per_seed"][str(s)].get(c)) for s in seeds)
            best = " **best**" if name in result["best"][c] else ""
            cells.append(f"{format_mauc(v['categories'].get(c))}{best} ({per_seed})")
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {v['seed_wins'].get('all', 0)} of {len(seeds)} |")
    lines += ["", f"Pooled difference to {ref} (90%, grippers resampled):", "",
              "| variant | " + " | ".join(cats) + " |", "|---|" + "---:|" * len(cats)]
    for name, v in result["variants"].items():
        if name != ref:
            lines.append(f"| {name} | " + " | ".join(format_interval(v["vs_reference"].get(c), "-") for c in cats) + " |")
    lines += ["", f"Training noise: {ref} under one seed minus another (same data and test pairs):", "",
              "| seeds | " + " | ".join(cats) + " |", "|---|" + "---:|" * len(cats)]
    for n in result["seed_noise"]:
        lines.append(f"| {n['seeds'][1]} - {n['seeds'][0]} | "
                     + " | ".join(format_interval(n["categories"].get(c), "-") for c in cats) + " |")
    if "ground_truth_differs" in result:
        lines += ["", "Ground-truth pairs that differ between one seed's folders (each folder labels its own): "
                  + ", ".join(f"seed {s}: {n}" for s, n in result["ground_truth_differs"].items()) + "."]
    lines += ["", winners_line(result, "Winners (pooled)"), "",
              (f"A pooled difference whose interval contains 0, or that is no larger than the seed-to-seed "
               f"difference of {ref}, is not told apart by these runs."), ""]
    return "\n".join(lines)


def plot(path: Path, result: dict) -> None:
    """`experiments.ablate.plot`'s bars of the pooled mAUC, every seed's value a dot on its bar."""
    variants = result["variants"]
    top = max((y for v in variants.values() for s in v["per_seed"].values() for y in s.values()
               if y is not None and math.isfinite(y)), default=1.0)
    overlays = [{name: v["per_seed"][str(s)] for name, v in variants.items()} for s in result["seeds"]]
    ablate.plot(path, result, title=f"ablation: {result['kind']}, {len(result['seeds'])} seeds (dots: each seed)",
                overlays=overlays, ylim_top=min(1.0, 1.25 * top + 1e-3))


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m experiments.ablate_seeds", description=__doc__.split("\n")[0])
    p.add_argument("runs", nargs="+", help="`experiments.ablate` output folders, one per training seed; a "
                   "seed whose variants ran apart as its folders joined by commas (DIR,DIR)")
    p.add_argument("--kind", choices=KINDS, required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--view", default="full", help="the runs' --view (its outputs carry the view's name)")
    return p.parse_args(argv)


def main(argv=None) -> dict:
    a = parse_args(argv)
    result = pool([r.split(",") for r in a.runs], a.kind, a.out, view=a.view)
    stem = f"ablate_{a.kind}_seeds" if a.view == "full" else f"ablate_{a.kind}_{a.view}_seeds"
    print(Path(a.out, f"{stem}.md").read_text())
    return result


if __name__ == "__main__":
    main()
