"""Zero-shot transfer to novel grippers and objects: gxjax against single-gripper baselines (paper Tables 1, A1).

  python -m experiments.zero_shot --model DIR --dtr DIR [--dtr DIR2 ...] [--dtr-gripper NAME] \\
      --grippers procedural:25:5 --objects 10 --gt-grasps 200 --pred-grasps 100 --out zs/ \\
      [--backend c|mjx|auto] [--seed 0] [--sample-seed S]

Every method goes through `experiments.evaluate.evaluate` into the same <out>, so all of them are
scored against one ground truth (labelled once, <out>/ground_truth) and each keeps its own
prediction caches (<out>/predictions/<tag>/); a rerun relabels nothing.

Methods (tags):
  gxjax      the cross-embodiment model `--model`, planner `--planner` (default gxjax.sample's,
             moe_antipodal; moe before the twenty-sixth session), conditioned on the test gripper.
             gxjax, dtr and rtg sample through `gxjax.sample` with the object filter of
             `--object-margin` (test gripper's geometry vs the object's cloud) unless
             `--no-object-filter`, and keep gxjax.sample's top-k (`gxjax.top_k`: its coverage rule,
             radius `--min-separation`, on the test gripper's base origins; 0: the plain top-k);
             obb and antipodal are the experts alone.
  dtr        "direct transfer": `--dtr`, the same architecture trained on one gripper only, used as is:
             it is conditioned on its own training gripper's descriptor (what it knows), never on
             the test gripper's, and its grasps are labelled with the test gripper. Planner
             `--dtr-planner` (default `--planner`, so that gxjax and dtr differ only in their training data).
  rtg        "retargeted": dtr's grasps (same key, same scores, so the same ranking), each moved along
             its approach axis by the fingertip-depth difference (below).
  obb        the bounding-box expert alone, in its fixed order (`evaluate.make_method("obb")`).
  antipodal  the labeller's antipodal sampler alone, randomly scored.
  `--no-experts` leaves obb and antipodal out: they do not depend on the models, and at a large
  --pred-grasps (the paper ranks 2,000 grasps per pair) the antipodal row costs as much
  simulation as a model's.

RTG shift, sign convention: the grasp frame is the gripper's base frame, +Z the approach (base ->
fingertips), and `Gripper.depth` is the base-to-fingertip distance along +Z (m). A grasp of the
training gripper puts its fingertips at p + depth_train z. To keep the test gripper's fingertips at
that same point, its base goes to p' = p - delta z with delta = depth_test - depth_train: a test
gripper with longer fingers (delta > 0) stands further off the object, shorter ones come closer.
The orientation is unchanged.

Several DTR runs (`--dtr` repeated: the same recipe, other seeds): three seeds of one recipe
scored 0.077-0.083 mAUC overall and 0.065-0.080 in the parallel category (BUILD_NOTES.md,
eighteenth session), so one run is a noisy baseline for a ratio target. With N > 1 runs each is
evaluated as its own methods dtr_1..dtr_N and rtg_1..rtg_N (own caches and records), and the dtr
and rtg rows, ratios and targets use their mean: each pair's AUC averaged over the runs, then
aggregated as any method's. The runs must share one training gripper (RTG's shift depends on it)
and be distinct folders. A run's tag is its place in the list, so a run scored before under
another tag (alone as dtr, or as dtr_2 of another list) keeps its predictions: a pair missing
under the new tag is adopted from the old tag's cache when the model, keys and settings match
(`sibling_runs`, `evaluate`'s `adopt`), and only new runs are labelled.

DTR's training gripper: `--dtr-gripper NAME` (a real name, `{family}_{seed:04d}` or a gripper
folder), or else read from the DTR workdir: config.json names its data folders, whose manifests
list the gripper of every shard; it must be exactly one gripper (a DTR trained on several is not a
single-gripper baseline).

Outputs in <out> (besides each method's own <tag>.json / .md / figures from `evaluate`; the figures
are skipped with `--no-method-plots`):
  zero_shot.json  {"config", "dtr_gripper": {name, family, depth}, "dtr_runs": [DTR folders, in
                  the order of dtr_1..], "rtg_shift": {test gripper:
                  delta m}, "methods": {tag: {"mAUC", "per_gripper": {gripper: mAUC},
                  "categories": {family | "all": mAUC}}}, "ratios": {"gxjax/rtg" | "gxjax/dtr":
                  {category: ratio}}, "targets": {"gxjax_vs_rtg", "gxjax_vs_dtr"}}; NaN as null
  zero_shot.md    per-gripper mAUC (rows methods, columns test grippers: Table A1), per-category
                  mAUC (Table 1), the ratios and one met/missed line per target
  zero_shot.png   grouped bars: one group per category (families present, then all), one bar per method
                  (dtr and rtg, not their runs)
  `--sample-seed S` draws every method's predictions with another key on the same clouds and ground
  truth (`evaluate`, "Keys"): zero_shot_sample<S>.json / .md / .png, from <tag>_sample<S> records.

Targets (issue 6), judged from the numbers:
  gxjax_vs_rtg   mAUC(gxjax, all) >= 1.25 mAUC(rtg, all): "on average" is the all-pairs mean, the
                 paper's "all" column (its numbers: 0.506 / 0.398 = 1.27).
  gxjax_vs_dtr   mAUC(gxjax, c) >= 3 mAUC(dtr, c) in every family category c of the test set.
  A comparison a >= f b is met only when a > 0 (0 >= f 0 is no win) and both are numbers (a
  category without GT positives has NaN mAUC: missed). A ratio a / b is null when b is 0 or NaN.
"""

from __future__ import annotations

import argparse
import json
import math
import re
from pathlib import Path

import numpy as np

from experiments import evaluate as ev
from experiments.label import gripper_by_name
from experiments.ship import training_hands

METHODS = ("gxjax", "dtr", "rtg", "obb", "antipodal")
EXPERT_METHODS = ("obb", "antipodal")  # the experts alone: `--no-experts` leaves them out
RTG_TARGET = 1.25  # gxjax / RTG, all pairs
DTR_TARGET = 3.0  # gxjax / DTR, every category
_RUN_TAG = re.compile(r"(dtr|rtg)_\d+")  # one of several DTR runs' methods (module docstring)
_RUN_KIND = re.compile(r"(dtr|rtg)(?:_\d+)?")  # any DTR run's method, alone or one of several


# ----------------------------------------------------------------------------------------------
# The RTG shift


def rtg_delta(test_gripper, train_gripper) -> float:
    """delta = depth_test - depth_train (m): how far RTG backs a grasp off along -Z (module docstring)."""
    return float(test_gripper.depth) - float(train_gripper.depth)


ALL_CANDIDATES = 1 << 20  # a top-k that keeps every candidate (gxjax.sample clips it to the count)


def rtg_shift(poses, delta: float) -> np.ndarray:
    """poses (K, 4, 4) T_obj_grasp -> (K, 4, 4) with each origin moved by -delta (m) along its own +Z
    (the approach axis); rotations unchanged. delta > 0 (longer test fingers) moves the base away
    from the object, so the fingertips end where the training gripper's did."""
    poses = np.asarray(poses, np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise ValueError(f"poses must be (K, 4, 4), got {poses.shape}")
    if not math.isfinite(delta):
        raise ValueError(f"delta must be finite, got {delta}")
    out = poses.copy()
    out[:, :3, 3] -= float(delta) * poses[:, :3, 2]
    return out


# ----------------------------------------------------------------------------------------------
# DTR's training gripper


def training_gripper_names(workdir) -> list[str]:
    """Sorted names of the grippers in the data of training workdir `workdir` (config.json's
    data_dirs, then each folder's manifest*.json shard records), or of an exported model folder (the
    data records `experiments.ship` wrote into model.json)."""
    workdir = Path(workdir)
    config = workdir / "config.json"
    exported = workdir / "model.json"
    if exported.exists() and not config.exists():
        try:
            return training_hands(json.loads(exported.read_text()).get("info", {}))
        except ValueError:
            raise ValueError(f"{workdir}/model.json records no training grippers: pass --dtr-gripper NAME") from None
    if not config.exists():
        raise ValueError(f"{workdir} has no config.json (an exported model?): pass --dtr-gripper NAME")
    names = set()
    for folder in json.loads(config.read_text()).get("data_dirs", []):
        manifests = sorted(Path(folder).glob("manifest*.json"))
        if not manifests:
            raise ValueError(
                f"{workdir}: its data folder {folder} has no manifest.json: pass --dtr-gripper NAME"
            )
        for path in manifests:
            names.update(rec["gripper"] for rec in json.loads(path.read_text())["shards"])
    if not names:
        raise ValueError(f"{workdir}: config.json names no labelled data: pass --dtr-gripper NAME")
    return sorted(names)


def dtr_gripper(workdir, name: str | None = None):
    """The gripper DTR was trained on: `name` if given, else the single gripper of its data."""
    if name is None:
        names = training_gripper_names(workdir)
        if len(names) != 1:
            raise ValueError(
                f"DTR {workdir} was trained on {len(names)} grippers ({', '.join(names[:8])}"
                f"{', ...' if len(names) > 8 else ''}), not one: pass --dtr-gripper NAME"
            )
        try:
            return gripper_by_name(names[0])
        except ValueError as e:  # a hand labelled from a gripper folder: only its folder rebuilds it
            raise ValueError(f"DTR {workdir}'s training gripper: {e}; pass its folder as --dtr-gripper DIR") from None
    return gripper_by_name(name)


# ----------------------------------------------------------------------------------------------
# Methods


def make_methods(model_dir, dtr_dirs, train_gripper, dtr_planner: str | None = None,
                 object_margin: float | None = None, samples: int | None = None, min_separation: float = 0.0,
                 planner: str = ev.DEFAULT_PLANNER) -> dict:
    """{tag: (predict, identity)} of the methods (module docstring); predict(gripper, obj, cloud,
    k, key) -> (poses (K', 4, 4) T_obj_grasp, scores (K',), collides or None) as `evaluate` wants.
    `dtr_dirs`: one DTR folder (tags dtr, rtg) or a list of them (one: the same; N > 1: tags
    dtr_1..dtr_N, rtg_1..rtg_N, whose mean `main` reports as dtr and rtg).
    `object_margin`: the object filter of the model methods (None: off); `samples`: their
    diffusion samples per pair (None: as many as they keep); `min_separation`: their spread-out
    top-k (m; 0: the plain top-k); `planner`: gxjax's (`gxjax.sample`), and DTR's unless
    `dtr_planner` names another, so that the two differ only in their training data."""
    dtr_planner = planner if dtr_planner is None else dtr_planner
    _, gx_predict, gx_id = ev.make_method("model", model_dir=model_dir, planner=planner, object_margin=object_margin,
                                          samples=samples, min_separation=min_separation)
    _, obb_predict, obb_id = ev.make_method("obb")
    _, anti_predict, anti_id = ev.make_method("antipodal")
    dtr_dirs = [dtr_dirs] if isinstance(dtr_dirs, (str, Path)) else list(dtr_dirs)
    suffixes = [""] if len(dtr_dirs) == 1 else [f"_{i}" for i in range(1, len(dtr_dirs) + 1)]
    dtr = {}
    for suffix, folder in zip(suffixes, dtr_dirs):
        dtr_predict, rtg_predict, dtr_id = _dtr_methods(folder, train_gripper, dtr_planner, object_margin, samples,
                                                        min_separation)
        dtr[f"dtr{suffix}"] = (dtr_predict, dtr_id)
        dtr[f"rtg{suffix}"] = (rtg_predict, {**dtr_id, "rtg": "approach shift by depth difference"})
    return {"gxjax": (gx_predict, gx_id), **dtr, "obb": (obb_predict, obb_id), "antipodal": (anti_predict, anti_id)}


def _dtr_methods(dtr_dir, train_gripper, dtr_planner, object_margin, samples, min_separation):
    """(dtr predict, rtg predict, identity) of one DTR folder (`make_methods`)."""
    import gxjax

    dtr_model = gxjax.load(dtr_dir)
    dtr_id = ev.model_identity(dtr_model, dtr_planner, object_margin, samples, min_separation)

    def dtr_grasps(gripper, obj, cloud, k, key, delta: float):
        # used as is: the test gripper is hidden from the model; only the labeller, the object filter
        # and the top-k see it: the filter must test the hand that will grasp and the top-k must
        # space the bases it will move to, so both run here on the (retargeted) proposals, where
        # gxjax.sample would use DTR's own hand; `top_k` chooses as gxjax.sample does
        n = k if samples is None else samples
        plain = object_margin is None and min_separation == 0
        g = gxjax.sample(dtr_model, cloud, train_gripper, key, num_grasps=n, topk=k if plain else ALL_CANDIDATES,
                         planner=dtr_planner, object_collision=False, min_separation=0.0)
        poses = rtg_shift(np.asarray(g.poses, np.float64).reshape(-1, 4, 4), delta)
        scores = np.asarray(g.scores, np.float64)
        if plain:
            return poses, scores, None
        keep = np.arange(len(poses))
        if object_margin is not None:
            keep = np.flatnonzero(gxjax.object_collision_free(poses, cloud, gripper, object_margin))
        keep = keep[gxjax.top_k(poses[keep], scores[keep], k, min_separation)] if len(keep) else keep
        return poses[keep], scores[keep], None

    def dtr_predict(gripper, obj, cloud, k, key):
        return dtr_grasps(gripper, obj, cloud, k, key, 0.0)

    def rtg_predict(gripper, obj, cloud, k, key):
        return dtr_grasps(gripper, obj, cloud, k, key, rtg_delta(gripper, train_gripper))

    trained_on = {"dtr_gripper": train_gripper.name, "dtr_gripper_depth": float(train_gripper.depth)}
    return dtr_predict, rtg_predict, {**dtr_id, **trained_on}


def mean_record(records: list[dict]) -> dict:
    """The mean of several runs' (or sample seeds') `evaluate` records over the same pairs, as a
    record `compare` reads ({"mAUC", "per_gripper": {gripper: {"auc"}}, "categories": {family |
    "all": {"auc"}}, "pairs": [{"gripper", "family", "object", "auc"}]}): each pair's AUC averaged
    over the records (NaN, a pair without positives, stays NaN), then the mean over a gripper's, a
    family's and all pairs, as `metrics.mean_auc` takes any method's."""
    from gxjax._src import metrics

    keys = [[(r["gripper"], r["object"]) for r in rec["pairs"]] for rec in records]
    if any(k != keys[0] for k in keys[1:]):
        raise ValueError("the records to average cover different (gripper, object) pairs")
    auc = np.array([[math.nan if r["auc"] is None else r["auc"] for r in rec["pairs"]] for rec in records], float)
    pair_auc = np.full(auc.shape[1], math.nan)
    scored = ~np.isnan(auc).all(axis=0)
    pair_auc[scored] = np.nanmean(auc[:, scored], axis=0)
    # the aggregation `evaluate` applies to any method's pairs (names are not numbers: summarize skips them)
    rows = [{"gripper": r["gripper"], "family": r["family"], "auc": a} for r, a in zip(records[0]["pairs"], pair_auc)]
    per_gripper, _ = metrics.summarize(rows, key="gripper")
    categories, _ = metrics.summarize(rows, key="family")
    pairs = [{**row, "object": r["object"], "auc": None if math.isnan(row["auc"]) else float(row["auc"])}
             for row, r in zip(rows, records[0]["pairs"])]
    return {"mAUC": metrics.mean_auc(pair_auc), "per_gripper": per_gripper, "categories": categories, "pairs": pairs}


# ----------------------------------------------------------------------------------------------
# Comparison


def ratio(a: float, b: float) -> float | None:
    """a / b, or None when it is undefined (b zero or either NaN)."""
    if a is None or b is None or math.isnan(a) or math.isnan(b) or b == 0:
        return None
    return float(a) / float(b)


def at_least(a: float, b: float, factor: float) -> bool:
    """a >= factor b with a > 0, both numbers (module docstring)."""
    if a is None or b is None or math.isnan(a) or math.isnan(b):
        return False
    return bool(a > 0 and a >= factor * b)


def _auc(means: dict, category: str) -> float:
    value = means.get(category, {}).get("auc", math.nan)
    return math.nan if value is None else float(value)


def compare(records: dict) -> dict:
    """From the `evaluate` records {tag: record}: the zero_shot.json "methods", "ratios", "targets"."""
    methods = {
        tag: {
            "mAUC": r["mAUC"],
            "per_gripper": {g: _auc(r["per_gripper"], g) for g in r["per_gripper"] if g != "all"},
            "categories": {c: _auc(r["categories"], c) for c in r["categories"]},
        }
        for tag, r in records.items()
    }
    cats = list(methods["gxjax"]["categories"])
    families = [c for c in cats if c != "all"]
    gx = methods["gxjax"]["categories"]
    ratios = {
        f"gxjax/{b}": {c: ratio(gx[c], methods[b]["categories"][c]) for c in cats} for b in ("rtg", "dtr")
    }
    rtg_all, gx_all = methods["rtg"]["categories"]["all"], gx["all"]
    per_cat = {c: at_least(gx[c], methods["dtr"]["categories"][c], DTR_TARGET) for c in families}
    targets = {
        "gxjax_vs_rtg": {
            "rule": f"mAUC(gxjax, all) >= {RTG_TARGET} mAUC(rtg, all)",
            "factor": RTG_TARGET,
            "gxjax": gx_all,
            "rtg": rtg_all,
            "ratio": ratio(gx_all, rtg_all),
            "met": at_least(gx_all, rtg_all, RTG_TARGET),
        },
        "gxjax_vs_dtr": {
            "rule": f"mAUC(gxjax, c) >= {DTR_TARGET} mAUC(dtr, c) in every category c",
            "factor": DTR_TARGET,
            "per_category": {
                c: {
                    "gxjax": gx[c],
                    "dtr": methods["dtr"]["categories"][c],
                    "ratio": ratios["gxjax/dtr"][c],
                    "met": per_cat[c],
                }
                for c in families
            },
            "met": bool(families) and all(per_cat.values()),
        },
    }
    return {"methods": methods, "ratios": ratios, "targets": targets}


def dtr_mean_note(dtr_dirs) -> str:
    """The header's words on DTR runs ("" for one)."""
    if len(dtr_dirs) == 1:
        return ""
    runs = ", ".join(f"dtr_{i} = {Path(d).name}" for i, d in enumerate(dtr_dirs, 1))
    return f"; dtr and rtg are the mean of {len(dtr_dirs)} runs ({runs}), each pair's AUC averaged"


def _cell(x) -> str:
    return "nan" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.3f}"


def _table(rows: dict[str, dict], cols: list[str]) -> str:
    lines = ["| method | " + " | ".join(cols) + " |", "|---|" + "---:|" * len(cols)]
    lines += [
        f"| {name} | " + " | ".join(_cell(vals.get(c)) for c in cols) + " |" for name, vals in rows.items()
    ]
    return "\n".join(lines) + "\n"


def markdown(result: dict, header: str) -> str:
    methods, ratios, targets = result["methods"], result["ratios"], result["targets"]
    grippers = list(methods["gxjax"]["per_gripper"])
    cats = list(methods["gxjax"]["categories"])
    per_gripper = {t: {**m["per_gripper"], "all": m["categories"]["all"]} for t, m in methods.items()}
    per_cat = {t: m["categories"] for t, m in methods.items()}
    t_rtg, t_dtr = targets["gxjax_vs_rtg"], targets["gxjax_vs_dtr"]
    dtr_lines = "".join(
        f"  - {c}: {_cell(v['gxjax'])} vs {_cell(v['dtr'])} (ratio {_cell(v['ratio'])}): "
        f"{'met' if v['met'] else 'missed'}\n"
        for c, v in t_dtr["per_category"].items()
    )
    return (
        f"{header}\n\n## mAUC per test gripper (Table A1)\n\n{_table(per_gripper, [*grippers, 'all'])}\n"
        f"## mAUC per category (Table 1)\n\n{_table(per_cat, cats)}\n"
        f"## Ratios\n\n{_table(ratios, cats)}\n"
        f"## Targets\n\n- {t_rtg['rule']}: {_cell(t_rtg['gxjax'])} vs {_cell(t_rtg['rtg'])} "
        f"(ratio {_cell(t_rtg['ratio'])}): **{'met' if t_rtg['met'] else 'missed'}**\n"
        f"- {t_dtr['rule']}: **{'met' if t_dtr['met'] else 'missed'}**\n{dtr_lines}"
    )


def plot_bars(path: Path, methods: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cats = list(next(iter(methods.values()))["categories"])
    width = 0.8 / len(methods)
    fig, ax = plt.subplots(figsize=(1.6 + 1.4 * len(cats), 3.6))
    for i, (tag, m) in enumerate(methods.items()):
        vals = [np.nan if m["categories"][c] is None else m["categories"][c] for c in cats]
        ax.bar(
            np.arange(len(cats)) + (i - (len(methods) - 1) / 2) * width, np.nan_to_num(vals), width, label=tag
        )
    ax.set_xticks(np.arange(len(cats)), cats)
    ax.set(ylabel="mAUC", ylim=(0, 1), title="zero-shot mAUC on novel grippers and objects")
    ax.legend(fontsize=7, ncol=len(methods))
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


# ----------------------------------------------------------------------------------------------
# CLI


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m experiments.zero_shot", description=__doc__.split("\n")[0])
    p.add_argument("--model", required=True, help="the cross-embodiment gxjax workdir (or exported model)")
    p.add_argument("--dtr", required=True, action="append",
                   help="a workdir of the same architecture trained on one gripper; repeat it for runs of one "
                        "recipe with other seeds, whose mean is the baseline")
    p.add_argument("--dtr-gripper", default=None, help="DTR's training gripper (default: read from its data)")
    p.add_argument("--planner", choices=ev.PLANNERS, default=ev.DEFAULT_PLANNER,
                   help=f"gxjax's planner (default {ev.DEFAULT_PLANNER}, gxjax.sample's)")
    p.add_argument("--dtr-planner", choices=ev.PLANNERS, default=None,
                   help="DTR's planner (default: --planner, so that the two differ only in their training data)")
    ev.add_object_filter_arguments(p)
    ev.add_min_separation_argument(p)
    ev.add_pred_samples_argument(p)
    ev.add_test_set_arguments(p)
    p.add_argument("--out", required=True)
    p.add_argument("--seed", type=int, default=0)
    ev.add_sample_seed_argument(p)
    p.add_argument(
        "--no-method-plots", action="store_true", help="skip each method's own pc / gallery figures"
    )
    p.add_argument("--no-experts", action="store_true",
                   help="leave out the experts-alone rows (obb, antipodal; module docstring)")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    ev.check_test_set_arguments(p, args)
    args.object_margin = ev.object_margin_of(p, args)
    ev.check_min_separation(p, args.min_separation)
    ev.check_pred_samples(p, args)
    folders = [Path(d).resolve() for d in args.dtr]
    if len(set(folders)) < len(folders):
        p.error(f"--dtr names one folder more than once ({', '.join(args.dtr)}): its runs would be over-weighted")
    return args


def sibling_runs(predictions: Path, tag: str) -> list[str]:
    """The other tags of `tag`'s kind (dtr or rtg, any run number) with caches under `predictions`;
    none for other methods. Why: a run's tag is its place in `--dtr` (dtr, or dtr_i of several), so
    adding or reordering runs renames it; `evaluate`'s `adopt` then takes its caches from the old
    tag where the model, keys and settings match, instead of labelling the run again."""
    kind = _RUN_KIND.fullmatch(tag)
    if kind is None or not predictions.is_dir():
        return []
    found = {m.group(0) for d in predictions.iterdir() if (m := _RUN_KIND.match(d.name)) and m.group(1) == kind.group(1)}
    return sorted(found - {tag})


def dtr_runs_gripper(dtr_dirs, name: str | None = None):
    """The one gripper every DTR run was trained on (`dtr_gripper` of each); ValueError if they differ."""
    grippers = [dtr_gripper(d, name) for d in dtr_dirs]
    names = sorted({g.name for g in grippers})
    if len(names) > 1:
        raise ValueError(f"the DTR runs were trained on different grippers ({', '.join(names)}): RTG's shift and "
                         "the mean need one")
    return grippers[0]


def main(argv=None) -> dict:
    args = parse_args(argv)
    from mjx_label._src.protocol import resolve_backend

    try:
        train_gripper = dtr_runs_gripper(args.dtr, args.dtr_gripper)
    except ValueError as e:
        raise SystemExit(f"zero_shot: {e}") from e
    backend = resolve_backend(args.backend)
    grippers = ev.parse_grippers(args.grippers)
    objects = ev.test_objects(args.objects, args.object_source)
    out = Path(args.out)
    records = {}
    methods = make_methods(args.model, args.dtr, train_gripper, args.dtr_planner, args.object_margin,
                           args.pred_samples, args.min_separation, args.planner)
    if args.no_experts:
        methods = {tag: m for tag, m in methods.items() if tag not in EXPERT_METHODS}
    for tag, (predict, identity) in methods.items():
        records[tag] = ev.evaluate(
            out,
            grippers,
            objects,
            predict,
            tag,
            args.gt_grasps,
            args.pred_grasps,
            args.seed,
            backend,
            args.threads,
            progress=not args.no_progress,
            config={"cli": vars(args), **identity},
            identity=identity,
            plots=not args.no_method_plots,
            view=args.view,
            sample_seed=args.sample_seed,
            adopt=sibling_runs(out / "predictions", tag),
        )
    if len(args.dtr) > 1:
        runs = {tag: records.pop(tag) for tag in list(records) if _RUN_TAG.fullmatch(tag)}
        means = {b: mean_record([r for t, r in runs.items() if t.startswith(f"{b}_")]) for b in ("dtr", "rtg")}
        records = {"gxjax": records.pop("gxjax"), **means, **records, **runs}
    result = {
        "config": {
            "cli": vars(args),
            "backend": backend,
            "grippers": [g.name for g in grippers],
            "objects": [o.name for o in objects],
        },
        "dtr_gripper": {
            "name": train_gripper.name,
            "family": train_gripper.family,
            "depth": float(train_gripper.depth),
        },
        "dtr_runs": [str(d) for d in args.dtr],
        "rtg_shift": {g.name: rtg_delta(g, train_gripper) for g in grippers},
        **compare(records),
        "timing": {tag: r["timing"] for tag, r in records.items() if "timing" in r},
    }
    stem = "zero_shot" if args.view == "full" else f"zero_shot_{args.view}"
    suffix = ev.sample_suffix(args.seed, [args.sample_seed])
    stem += suffix
    (out / f"{stem}.json").write_text(json.dumps(ev.json_safe(result), indent=1) + "\n")
    from gxjax._src.sample import SELECTION

    separation = {"min_separation": args.min_separation, "selection": SELECTION} if args.min_separation > 0 else {}
    sampling = ev.sampling_note({"model": None, "samples": args.pred_samples, "object_margin": args.object_margin,
                                 **separation})
    header = (
        f"# Zero-shot: {len(grippers)} novel grippers x {len(objects)} held-out objects\n\n"
        f"{args.gt_grasps} GT candidates and {args.pred_grasps} predictions per pair, "
        f"{'full clouds' if args.view == 'full' else f'{args.view} views'}, seed {args.seed}, "
        + (f"sample seed {args.sample_seed}, " if suffix else "")
        + f"backend {backend}; DTR trained on {train_gripper.name} (depth {train_gripper.depth:.4f} m)"
        f"{dtr_mean_note(args.dtr)}; "
        f"gxjax, dtr and rtg: {sampling[2:]}."
    )
    (out / f"{stem}.md").write_text(markdown(result, header))
    # the runs' own bars would crowd the figure; their numbers are in the tables
    plot_bars(out / f"{stem}.png", {t: m for t, m in result["methods"].items() if not _RUN_TAG.fullmatch(t)})
    print((out / f"{stem}.md").read_text())
    return result


if __name__ == "__main__":
    main()
