"""Choose a checkpoint without looking at the test set: zero-shot mAUC on validation grippers and objects.

  python -m experiments.validate --model RUN [--model RUN2 ...] [--steps 6000 8000] --out val/ \\
      [--grippers procedural:30:10] [--objects 6] [--object-skip 10] [--gt-grasps 200] [--pred-grasps 100]
      [--sample-seeds 0 1 2]
  python -m experiments.ship --workdir RUN --step <best_step of val/validation.json>

Why: two checkpoints of one run, 2,000 steps apart, scored 0.103 and 0.092 zero-shot mAUC on the
test set (ninth session), and the training loop's own held-out metrics (training grippers on test
objects) ranked them the other way round. Choosing between them on the test set would be tuning on
it; this command measures what the test measures (novel grippers, held-out objects, labelled
predictions) on a disjoint validation set.

Validation set:
  grippers  `--grippers` (default procedural:30:10: four parallel, four revolute, two 3-finger,
            seeds 30-33). Training uses seeds 0.. per family (`experiments.label.make_grippers`; at most
            25 per family for up to 62 grippers) and the reported test set seeds 25-26
            (`procedural:25:5`), so these are neither. A validation gripper that is in a model's
            training data is refused.
  objects   held-out (test split) objects of `--object-source`, ranks `--object-skip` to
            `--object-skip + --objects` in index order (default 10-15): held out from training like
            the test objects, and not among the first 10 that the reported tables use.

Candidates: every checkpoint of each `--model` workdir (or only `--steps`, or a model's own steps:
`--model DIR@3000,5000`) with each object filter
margin of `--object-margin` (m, default 0.001; `--no-object-filter` adds the plain mixture of
experts, or alone is the only one) and each spread of `--min-separation` (m, default
`gxjax.sample`'s 0.02; 0 is the plain top-k), tagged
"<workdir name>_step<N>[_object<margin>mm][_sep<separation>mm][_samples<S>]"; each is
`experiments.evaluate`'s gxjax method (planner `--planner`, the workdir's parameter average when it
keeps one) against one ground truth in <out>/ground_truth.

Rule: the best candidate has the highest validation mAUC over all pairs (the "all" column); a tie
goes to the later step of the later-listed workdir. Its step is `best_step`, its workdir
`best_model`.

Sample seeds (`--sample-seeds S ...`, default `--seed` alone): each candidate is evaluated once per
seed (`evaluate --sample-seed`: other diffusion noise and cloud subsample on the same clouds and
ground truth) and each pair's AUC is averaged over the seeds before anything else (the mean of
`zero_shot.mean_record`). Why: with one seed the draw decides as much as the model. Four candidates
(the shipped model and three generator fine-tunes of it) scored 0.184-0.196 at seed 0, 0.158-0.164
at seed 1 and 0.152-0.175 at seed 2, and a candidate 0.010 ahead at seed 0 (interval up to +0.000)
was 0.024 behind at seed 2 (interval [-0.036, -0.012]; BUILD_NOTES.md, nineteenth session): the
interval resamples grippers, not draws. Per candidate, "per_sample_seed" holds each seed's mAUC.

How sure: for every other candidate, the mean over pairs of (its AUC - the best's AUC) with a 90%
bootstrap interval that resamples validation grippers (all of a gripper's pairs together: the
tenth session found checkpoint differences to be gripper-specific, two checkpoints ranking one way
on the test grippers and the other way on these). An interval that contains 0 says the set cannot
tell the two apart.

Outputs in <out>: ground_truth/, predictions/<tag>/ and <tag>.json / .md (`evaluate`, no figures),
  validation.json  {"config", "candidates": [{"tag", "model", "step", "object_margin", "min_separation",
                   "mAUC", "categories": {family | "all": mAUC}, "vs_best": {"mean", "low", "high"} or
                   null for the best}], "best": tag, "best_model", "best_step", "best_object_margin",
                   "best_min_separation"}; NaN as null
  validation.md    one row per candidate (per-category and overall mAUC), the best one in bold
(`--view camera` and `--sample-seeds` other than --seed write validation_camera /
validation[_camera]_sample<S1-S2-...>, beside the default run in the same <out>: same ground truth,
predictions tagged as `evaluate` tags them)
A rerun reuses every cache, so adding checkpoints as a run goes on costs only the new ones.
"""

from __future__ import annotations

import argparse
import json
import math
import re
from pathlib import Path

from experiments import evaluate as ev
from experiments.zero_shot import mean_record, training_gripper_names

# 60 pairs: checkpoints of one run differ by ~0.01 mAUC (ninth session), so the set is as large as
# a CPU can score per checkpoint in a few minutes
VALIDATION_GRIPPERS = "procedural:30:10"
VALIDATION_OBJECTS = 6
REPORTED_TEST_OBJECTS = 10  # the test objects of the README's tables (`evaluate --objects 10`)


def checkpoint_steps(workdir) -> list[int]:
    """The steps of `workdir`'s checkpoints, ascending (an exported model folder: its one recorded
    step, so the shipped model can be a candidate beside a new run); FileNotFoundError when it has none."""
    import orbax.checkpoint as ocp

    workdir = Path(workdir).resolve()
    if (workdir / "model.json").is_file():
        return [int(json.loads((workdir / "model.json").read_text())["step"])]
    if not (workdir / "checkpoints").is_dir():
        raise FileNotFoundError(f"{workdir} has no checkpoints/ folder: not a training workdir")
    manager = ocp.CheckpointManager(workdir / "checkpoints")
    try:
        steps = sorted(int(s) for s in manager.all_steps())
    finally:
        manager.close()
    if not steps:
        raise FileNotFoundError(f"{workdir} has no checkpoint")
    return steps


def best_candidate(candidates: list[dict]) -> dict:
    """The candidate with the highest "all" mAUC (NaN counts as lowest); ties go to the later one in
    the list (listed by workdir, then ascending step)."""
    def key(i_c):
        i, c = i_c
        auc = c["categories"].get("all")
        return (auc if auc is not None and math.isfinite(auc) else -math.inf, i)
    return max(enumerate(candidates), key=key)[1]


BOOTSTRAP_SAMPLES = 2000


def paired_difference(rows_a: list[dict], rows_b: list[dict], seed: int = 0) -> dict | None:
    """Mean over the pairs both rate of (a's AUC - b's AUC), and its 90% interval from a bootstrap
    over grippers: rows are `evaluate`'s "pairs" records ({"gripper", "object", "auc"}); each
    resample draws grippers with replacement and takes all their pairs. None without a shared pair."""
    import numpy as np

    b_auc = {(r["gripper"], r["object"]): r["auc"] for r in rows_b}
    per_gripper: dict[str, list[float]] = {}
    for r in rows_a:
        other = b_auc.get((r["gripper"], r["object"]))
        if r["auc"] is not None and other is not None and math.isfinite(r["auc"]) and math.isfinite(other):
            per_gripper.setdefault(r["gripper"], []).append(r["auc"] - other)
    if not per_gripper:
        return None
    groups = list(per_gripper.values())
    sums, counts = np.array([sum(g) for g in groups]), np.array([len(g) for g in groups])
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, len(groups), size=(BOOTSTRAP_SAMPLES, len(groups)))
    means = sums[draws].sum(axis=1) / counts[draws].sum(axis=1)
    low, high = np.percentile(means, [5, 95])
    return {"mean": float(sums.sum() / counts.sum()), "low": float(low), "high": float(high)}


def _cell(x) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.3f}"


def markdown(result: dict) -> str:
    cfg = result["config"]
    seeds = cfg.get("sample_seeds") or [cfg["seed"]]
    several = len(seeds) > 1
    families = [f for f in ("parallel_2f", "revolute_2f", "revolute_3f")
                if any(f in c["categories"] for c in result["candidates"])]
    lines = [
        "# Validation: checkpoints on grippers and objects outside training and the test set",
        "",
        (f"{len(cfg['grippers'])} validation grippers ({', '.join(cfg['grippers'])}) x {len(cfg['objects'])} held-out "
         f"{cfg['object_source']} objects (test-split ranks {cfg['object_skip']}-{cfg['object_skip'] + len(cfg['objects']) - 1}), "
         f"{cfg['gt_grasps']} GT candidates and {cfg['pred_grasps']} predictions per pair, "
         f"{'full clouds' if cfg.get('view', 'full') == 'full' else cfg['view'] + ' views'}, seed {cfg['seed']}, "
         + ("" if seeds == [cfg["seed"]] else f"sample seeds {', '.join(map(str, seeds))} (each pair's AUC averaged), ")
         + f"backend {cfg['backend']}."),
        "",
        "| candidate | " + " | ".join(families) + " | all | minus best (90%, grippers resampled) |"
        + (" all per sample seed |" if several else ""),
        "| --- |" + " ---: |" * (len(families) + 2 + several),
    ]
    for c in result["candidates"]:
        cells = [_cell(c["categories"].get(f)) for f in [*families, "all"]]
        name = f"**{c['tag']}**" if c["tag"] == result["best"] else c["tag"]
        v = c.get("vs_best")
        vs = "" if v is None else f"{v['mean']:+.3f} [{v['low']:+.3f}, {v['high']:+.3f}]"
        per_seed = " / ".join(_cell(x) for x in c.get("per_sample_seed", {}).values())
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {vs} |" + (f" {per_seed} |" if several else ""))
    lines += ["", (f"Best (highest all-pairs mAUC): **{result['best']}** "
                   f"(`python -m experiments.ship --workdir {result['best_model']} --step {result['best_step']}`)"), ""]
    return "\n".join(lines)


def candidate_tag(workdir: Path, step: int, object_margin: float | None, samples: int | None = None,
                  min_separation: float = 0.0) -> str:
    """"<workdir name>_step<N>", plus "_object<margin in mm>mm" with the object filter on,
    "_sep<separation in mm>mm" with a spread top-k and "_samples<N>" with --pred-samples (sampling
    choices are validated like checkpoints: each gets its own caches)."""
    tag = f"{Path(workdir).name}_step{step}"
    tag += "" if object_margin is None else f"_object{1000 * object_margin:g}mm"
    tag += f"_sep{1000 * min_separation:g}mm" if min_separation > 0 else ""
    return tag + ("" if samples is None else f"_samples{samples}")


def model_and_steps(spec: str, steps):
    """(workdir, steps) of one `--model` value: "DIR" takes `steps` (--steps, None: every
    checkpoint), "DIR@5000" or "DIR@3000,5000" its own."""
    head, at, tail = spec.rpartition("@")
    if at and head and re.fullmatch(r"\d+(,\d+)*", tail):
        return head, [int(x) for x in tail.split(",")]
    return spec, steps


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m experiments.validate", description=__doc__.split("\n")[0])
    p.add_argument("--model", action="append", required=True,
                   help="a training workdir or an exported model folder (repeat for several); DIR@5000 or "
                        "DIR@3000,5000: only those steps of a workdir")
    p.add_argument("--steps", type=int, nargs="+", default=None,
                   help="only these steps of every --model without its own @STEPS (default: every checkpoint)")
    p.add_argument("--planner", choices=ev.PLANNERS, default=ev.DEFAULT_PLANNER)
    p.add_argument("--object-margin", type=float, nargs="+", default=None,
                   help=f"object filter margins (m) to validate, each a candidate (default {ev.OBJECT_MARGIN})")
    p.add_argument("--no-object-filter", action="store_true",
                   help="also (or, without --object-margin, only) the plain mixture of experts")
    p.add_argument("--min-separation", type=float, nargs="+", default=[ev.MIN_SEPARATION],
                   help=f"spreads of the kept grasps (m) to validate, each a candidate (default {ev.MIN_SEPARATION}; "
                        "0: the plain top-k)")
    ev.add_pred_samples_argument(p)
    ev.add_test_set_arguments(p)
    p.set_defaults(grippers=VALIDATION_GRIPPERS, objects=VALIDATION_OBJECTS)
    p.add_argument("--object-skip", type=int, default=REPORTED_TEST_OBJECTS,
                   help=f"held-out objects skipped first (default {REPORTED_TEST_OBJECTS}: the reported test objects)")
    p.add_argument("--out", required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--sample-seeds", type=int, nargs="+", default=None,
                   help="the predictions' key seeds, each pair's AUC averaged over them (default: --seed; module docstring)")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    ev.check_test_set_arguments(p, args)
    if args.object_skip < 0:
        p.error("--object-skip must be >= 0")
    args.sample_seeds = [args.seed] if args.sample_seeds is None else args.sample_seeds
    if len(set(args.sample_seeds)) < len(args.sample_seeds):
        p.error(f"--sample-seeds names a seed twice ({args.sample_seeds}): it would be over-weighted")
    margins = args.object_margin
    if margins is None:
        margins = [] if args.no_object_filter else [ev.OBJECT_MARGIN]
    if any(not m >= 0 for m in margins):
        p.error("--object-margin values must be >= 0 m")
    args.object_margin = list(dict.fromkeys(margins)) + ([None] if args.no_object_filter else [])
    for separation in args.min_separation:
        ev.check_min_separation(p, separation)
    args.min_separation = list(dict.fromkeys(args.min_separation))
    ev.check_pred_samples(p, args)
    return args


def main(argv=None) -> dict:
    args = parse_args(argv)
    from mjx_label._src.protocol import resolve_backend

    backend = resolve_backend(args.backend)
    grippers = ev.parse_grippers(args.grippers)
    objects = ev.test_objects(args.objects, args.object_source, skip=args.object_skip)
    plan = []  # (workdir, step, object margin or None, min separation)
    for model in args.model:
        model, wanted = model_and_steps(model, args.steps)
        workdir = Path(model).resolve()
        try:
            steps = checkpoint_steps(workdir)
            trained = set(training_gripper_names(workdir))
        except (ValueError, FileNotFoundError) as e:
            raise SystemExit(f"validate: {e}") from e
        seen = sorted(trained & {g.name for g in grippers})
        if seen:
            raise SystemExit(f"validate: {workdir} was trained on the validation gripper(s) {', '.join(seen)}; "
                             "pass --grippers with other seeds")
        if wanted is not None:
            missing = sorted(set(wanted) - set(steps))
            if len(missing) == len(set(wanted)):
                raise SystemExit(f"validate: {workdir} has none of the checkpoints {wanted} (it has {steps})")
            steps = [s for s in steps if s in wanted]
        plan += [(workdir, s, m, d) for s in steps for m in args.object_margin for d in args.min_separation]

    out = Path(args.out)
    candidates, pairs = [], {}
    for workdir, step, margin, separation in plan:
        tag = candidate_tag(workdir, step, margin, args.pred_samples, separation)
        _, predict, identity = ev.make_method("model", model_dir=workdir, planner=args.planner, step=step,
                                              object_margin=margin, samples=args.pred_samples,
                                              min_separation=separation)
        records = [ev.evaluate(out, grippers, objects, predict, tag, args.gt_grasps, args.pred_grasps, args.seed,
                               backend, args.threads, progress=not args.no_progress,
                               config={"cli": vars(args), **identity}, identity=identity, plots=False,
                               view=args.view, sample_seed=s) for s in args.sample_seeds]
        record = records[0] if len(records) == 1 else mean_record(records)
        candidates.append({"tag": tag, "model": str(workdir), "step": step, "object_margin": margin,
                           "min_separation": separation, "mAUC": record["mAUC"],
                           "categories": {k: v["auc"] for k, v in record["categories"].items()} |
                                         {"all": record["mAUC"]},
                           "per_sample_seed": {str(s): r["mAUC"] for s, r in zip(args.sample_seeds, records)}})
        pairs[tag] = record["pairs"]
    best = best_candidate(candidates)
    for c in candidates:
        c["vs_best"] = None if c is best else paired_difference(pairs[c["tag"]], pairs[best["tag"]], args.seed)
    result = {
        "config": {"cli": vars(args), "backend": backend, "grippers": [g.name for g in grippers],
                   "objects": [o.name for o in objects], "object_source": args.object_source,
                   "object_skip": args.object_skip, "gt_grasps": args.gt_grasps, "pred_grasps": args.pred_grasps,
                   "seed": args.seed, "sample_seeds": args.sample_seeds, "view": args.view},
        "candidates": candidates,
        "best": best["tag"],
        "best_model": best["model"],
        "best_step": best["step"],
        "best_object_margin": best["object_margin"],
        "best_min_separation": best["min_separation"],
    }
    stem = "validation" if args.view == "full" else f"validation_{args.view}"
    stem += ev.sample_suffix(args.seed, args.sample_seeds)
    (out / f"{stem}.json").write_text(json.dumps(ev.json_safe(result), indent=1) + "\n")
    (out / f"{stem}.md").write_text(markdown(result))
    print((out / f"{stem}.md").read_text())
    return result


if __name__ == "__main__":
    main()
