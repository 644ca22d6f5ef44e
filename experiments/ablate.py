"""Ablations (paper Fig. 6 / Table 2): the gripper encoding, and which grippers the model trains on.

  python -m experiments.ablate encoding --data data/labels --preset small --steps 20000 --out abl/
  python -m experiments.ablate grippers --data data/labels --subsets real proc:25 proc:50 --out abl/

Every variant trains with the same preset, steps and seed on the same data (its own workdir
<out>/runs/<kind>-<variant>, resumable: a rerun continues), then is evaluated by the harness of
`experiments.evaluate` on the same test grippers and held-out objects (`--test-grippers`,
`--objects`), with the ground truth labelled once into <out>/eval/ground_truth and shared by all
variants (and by any other method evaluated into <out>/eval).

  encoding  one model per name of `GRIPPER_ENCODINGS` (or `--encodings`): swept_volume (the 12-d
            open and half-closed boxes), open_box (6-d, open box only), type_onehot (the family
            alone), z_offset (the retarget offset), type_swept (family + the 12-d boxes).
  grippers  one model per `--subsets` entry, each a training-gripper selection of the data:
              all            every gripper of the data
              real           every non-procedural gripper of the data (e.g. franka_panda, wsg_50)
              real:A,B       / names:A,B   exactly these gripper names
              proc:N         the first N procedural grippers in `experiments.label.make_grippers(N)`
                             order (the 40/40/20 family mix, seeds 0.. per family)
            Every named gripper must be in the data (the error lists what the data has).

Outputs in <out>: ablate_<kind>.json {"kind", "config", "variants": {variant: {"spec", "encoding",
"grippers" (training names, null = all), "workdir", "tag", "mAUC", "categories": {family | "all":
mAUC}, "train_pairs", "final_step", "vs_reference": {"mean", "low", "high"} or null}}, "reference"
(the first variant), "winners": {family | "all": the variant with the highest mAUC, null for a
tie}, "best": {family | "all": [variants at the highest mAUC]}},
ablate_<kind>.md (the table of mAUC per variant and category with each variant's all-pairs
difference to the reference and its 90% bootstrap interval over test grippers, as
`experiments.validate` reports checkpoints, and the winners) and ablate_<kind>.png
(grouped bars: mAUC per category, one bar per variant). The per-variant harness outputs
(<tag>.json/.md/.png, prediction caches) are in <out>/eval.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import re
from pathlib import Path

KINDS = ("encoding", "grippers")


def _procedural_names(n: int) -> list[str]:
    """Names of `experiments.label.make_grippers(n)` without building the grippers."""
    from experiments.label import procedural_mix

    return [f"{family}_{seed:04d}" for family, seed in procedural_mix(n)]


def _is_procedural(name: str) -> bool:
    from experiments.label import procedural_name

    return procedural_name(name) is not None


def resolve_subset(spec: str, available) -> tuple[str, ...] | None:
    """The training grippers of one `--subsets` entry (module docstring); None means all of them.
    `available`: the data's gripper names. Raises ValueError for a bad spec or a missing name."""
    available = tuple(available)
    kind, _, rest = spec.partition(":")
    if spec == "all":
        return None
    if spec == "real":
        names = [n for n in available if not _is_procedural(n)]
        if not names:
            raise ValueError(
                f"subset 'real': the data has no non-procedural gripper (it has {list(available)})"
            )
        return tuple(names)
    if kind in ("real", "names") and rest:
        names = [n.strip() for n in rest.split(",") if n.strip()]
    elif kind == "proc" and rest:
        try:
            n = int(rest)
        except ValueError:
            raise ValueError(f"subset {spec!r}: proc:N needs an integer N") from None
        if n < 1:
            raise ValueError(f"subset {spec!r}: N must be >= 1")
        names = _procedural_names(n)
    else:
        raise ValueError(f"subset {spec!r}: use all, real, real:A,B, names:A,B or proc:N")
    missing = [n for n in names if n not in available]
    if missing:
        raise ValueError(f"subset {spec!r}: {missing} not in the data, which has {list(available)}")
    return tuple(names)


def variant_tag(kind: str, label: str) -> str:
    """A file-name-safe tag of a variant (the evaluation's <tag>.json and the workdir name)."""
    return f"{kind}-" + re.sub(r"[^A-Za-z0-9_.-]+", "_", label)


def best_variants(variants: dict) -> dict:
    """{category: [the variants with the highest mAUC there]} over the categories of any variant, in
    the variants' order (NaN values never count; a category where all are NaN gets [])."""
    cats = []
    for v in variants.values():
        cats += [c for c in v["categories"] if c not in cats]
    out = {}
    for c in cats:
        scored = {name: v["categories"].get(c) for name, v in variants.items()}
        scored = {name: x for name, x in scored.items() if x is not None and not math.isnan(x)}
        top = max(scored.values(), default=None)
        out[c] = [name for name, x in scored.items() if x == top]
    return out


def winners(variants: dict) -> dict:
    """{category: the variant with the highest mAUC there, or None when several share the highest
    (a tie, e.g. all 0 after a short run) or none has a value}."""
    return {c: names[0] if len(names) == 1 else None for c, names in best_variants(variants).items()}


def format_mauc(x) -> str:
    return "nan" if x is None or math.isnan(x) else f"{x:.3f}"


def format_interval(d, missing: str = "") -> str:
    """A `paired_difference` record as "+mean [low, high]"; `missing` for None."""
    return missing if d is None else f"{d['mean']:+.3f} [{d['low']:+.3f}, {d['high']:+.3f}]"


def winners_line(record: dict, label: str = "Winners") -> str:
    """"Winners: category: variant; ..." of a record's "winners" and "best" (ties named)."""
    shown = {
        c: w or ("tie: " + ", ".join(record["best"][c]) if record["best"][c] else "none")
        for c, w in record["winners"].items()
    }
    return f"{label}: " + "; ".join(f"{c}: {w}" for c, w in shown.items())


def report(record: dict) -> str:
    cats = list(record["winners"])
    lines = [
        f"# Ablation: {record['kind']}",
        "",
        (
            f"{record['config']['preset']} preset, {record['config']['steps']} steps, seed {record['config']['seed']}; "
            f"test grippers {record['config']['test_grippers']}, {record['config']['objects']} held-out objects. "
            "Cells: mAUC (precision-coverage, 2 cm)."
        ),
        "",
        "| variant | " + " | ".join(cats) + f" | minus {record['reference']} (90%, grippers resampled) |",
        "|---|" + "---:|" * len(cats) + "---:|",
    ]
    for name, v in record["variants"].items():
        cells = [
            format_mauc(v["categories"].get(c)) + (" **best**" if name in record["best"][c] else "") for c in cats
        ]
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {format_interval(v.get('vs_reference'))} |")
    caveat = (f"A variant whose interval against {record['reference']} contains 0 is not told apart from it "
              "by these test grippers.")
    lines += ["", winners_line(record), "", caveat, ""]
    return "\n".join(lines)


def plot(path: Path, record: dict, title: str | None = None, overlays=(), ylim_top: float = 1.0) -> None:
    """Grouped bars: mAUC per category, one bar per variant; `overlays` ({variant: {category:
    mAUC}} each, e.g. one per training seed) are drawn on the bars as dots."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    cats, names = list(record["winners"]), list(record["variants"])
    width = 0.8 / max(1, len(names))
    fig, ax = plt.subplots(figsize=(1.6 + 1.4 * len(cats), 3.6))
    for i, name in enumerate(names):
        x = np.arange(len(cats)) + (i - (len(names) - 1) / 2) * width
        vals = [record["variants"][name]["categories"].get(c) for c in cats]
        ax.bar(x, [np.nan if v is None else v for v in vals], width, label=name)
        for overlay in overlays:
            dots = [overlay[name].get(c) for c in cats]
            ax.plot(x, [np.nan if y is None else y for y in dots], "k.", markersize=3)
    ax.set_xticks(np.arange(len(cats)), cats)
    ax.set(ylabel="mAUC", ylim=(0, ylim_top), title=title or f"ablation: {record['kind']}")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def base_config(preset: str, seed: int, steps=None, translation_schedule=None, checkpoint_every=None):
    """The `TrainConfig` every variant starts from: the preset with the overrides that are not None."""
    from gxjax._src.train import TrainConfig

    base = TrainConfig.preset(preset)
    overrides = {k: v for k, v in (("steps", steps), ("checkpoint_every", checkpoint_every)) if v is not None}
    if translation_schedule is not None:
        overrides["model"] = dataclasses.replace(
            base.model, diffusion=dataclasses.replace(base.model.diffusion, translation_schedule=translation_schedule)
        )
    return dataclasses.replace(base, seed=seed, **overrides)


def run(
    kind: str,
    data,
    out,
    *,
    variants=None,
    preset: str = "ci",
    steps: int | None = None,
    seed: int = 0,
    test_grippers: str = "procedural:25:5",
    objects: int = 10,
    object_source: str = "procedural",
    gt_grasps: int = 200,
    pred_grasps: int = 100,
    backend: str = "c",
    threads=None,
    planner: str = "diffusion",
    progress: bool = False,
    variant_plots: bool = True,
    view: str = "full",
    translation_schedule: str | None = None,
    checkpoint_every: int | None = None,
    data_workers: int = 0,
) -> dict:
    """Train and evaluate every variant of one ablation (module docstring); returns the record.
    `variants`: encodings (kind "encoding", default all of GRIPPER_ENCODINGS) or subset specs
    (kind "grippers", required). `variant_plots=False` skips the harness's per-variant precision-coverage
    and gallery figures (the ablation's own bar chart is always drawn). `translation_schedule` and
    `checkpoint_every` override the preset's for every variant alike; `data_workers` build the
    batches ahead of the device (the same batches, so the same models: use several on a GPU host)."""
    from experiments import evaluate
    from gxjax._src.data import DataConfig, GraspDataset
    from gxjax._src.encoders import GRIPPER_ENCODINGS
    from gxjax._src.train import train

    if kind not in KINDS:
        raise ValueError(f"unknown ablation {kind!r}; use one of {KINDS}")
    data = [data] if isinstance(data, (str, Path)) else list(data)
    out = Path(out)
    base = base_config(preset, seed, steps, translation_schedule, checkpoint_every)
    specs = {}
    if kind == "encoding":
        for name in variants or GRIPPER_ENCODINGS:
            if name not in GRIPPER_ENCODINGS:
                raise ValueError(f"unknown encoding {name!r}; choose from {GRIPPER_ENCODINGS}")
            specs[name] = dataclasses.replace(
                base, model=dataclasses.replace(base.model, gripper_encoding=name)
            )
    else:
        if not variants:
            raise ValueError("the grippers ablation needs --subsets (e.g. real proc:25 proc:50)")
        available = GraspDataset(data, "train", config=DataConfig.ci()).available_grippers
        for spec in variants:
            specs[spec] = dataclasses.replace(
                base, data=dataclasses.replace(base.data, grippers=resolve_subset(spec, available))
            )

    grippers, test_objs = evaluate.parse_grippers(test_grippers), evaluate.test_objects(objects, object_source)
    results, pairs = {}, {}
    for label, cfg in specs.items():
        tag = variant_tag(kind, label)
        summary = train(cfg, data, out / "runs" / tag, progress=progress, data_workers=data_workers)
        _, predict, identity = evaluate.make_method("model", model_dir=out / "runs" / tag, planner=planner)
        rec = evaluate.evaluate(
            out / "eval",
            grippers,
            test_objs,
            predict,
            tag,
            gt_grasps,
            pred_grasps,
            seed,
            backend,
            threads,
            config={"ablation": kind, "variant": label, **identity},
            identity=identity,
            plots=variant_plots,
            view=view,
        )
        results[label] = {
            "spec": label,
            "encoding": cfg.model.gripper_encoding,
            "grippers": None if cfg.data.grippers is None else list(cfg.data.grippers),
            "workdir": str(out / "runs" / tag),
            "tag": tag,
            "mAUC": rec["mAUC"],
            "categories": {c: m["auc"] for c, m in rec["categories"].items()},
            "train_pairs": summary["train_pairs"],
            "final_step": summary["final_step"],
        }
        pairs[label] = rec["pairs"]
    from experiments.validate import paired_difference

    reference = next(iter(results))
    for label, v in results.items():
        v["vs_reference"] = None if label == reference else paired_difference(pairs[label], pairs[reference], seed)
    record = {
        "kind": kind,
        "config": {
            "data": [str(Path(d).resolve()) for d in data],
            "preset": preset,
            "steps": base.steps,
            "translation_schedule": base.model.diffusion.translation_schedule,
            "seed": seed,
            "test_grippers": test_grippers,
            "objects": objects,
            "object_source": object_source,
            "gt_grasps": gt_grasps,
            "pred_grasps": pred_grasps,
            "backend": backend,
            "planner": planner,
        },
        "variants": results,
        "reference": reference,
        "winners": winners(results),
        "best": best_variants(results),
    }
    out.mkdir(parents=True, exist_ok=True)
    safe = evaluate.json_safe(record)  # NaN -> null, as the harness writes its records
    stem = f"ablate_{kind}" if view == "full" else f"ablate_{kind}_{view}"
    (out / f"{stem}.json").write_text(json.dumps(safe, indent=1) + "\n")
    (out / f"{stem}.md").write_text(report(record))
    plot(out / f"{stem}.png", record)
    return record


def parse_args(argv=None) -> argparse.Namespace:
    from experiments import evaluate
    from gxjax._src.diffusion import TRANSLATION_SCHEDULES

    p = argparse.ArgumentParser(prog="python -m experiments.ablate", description=__doc__.split("\n")[0])
    p.add_argument("kind", choices=KINDS)
    p.add_argument("--data", nargs="+", required=True, help="labeller output folder(s)")
    p.add_argument("--out", required=True)
    p.add_argument("--encodings", nargs="+", default=None, help="encoding: the variants (default: all)")
    p.add_argument(
        "--subsets", nargs="+", default=None, help="grippers: all | real | real:A,B | names:A,B | proc:N"
    )
    p.add_argument("--preset", choices=("ci", "small", "full"), default="ci")
    p.add_argument("--steps", type=int, default=None, help="training steps (default: the preset's)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--translation-schedule",
        choices=TRANSLATION_SCHEDULES,
        default=None,
        help="the generator's translation noise schedule of every variant (default: the preset's)",
    )
    p.add_argument("--checkpoint-every", type=int, default=None, help="default: the preset's")
    p.add_argument(
        "--data-workers", type=int, default=0, help="processes building batches ahead of the device (GPU hosts)"
    )
    evaluate.add_test_set_arguments(p, grippers_flag="--test-grippers")
    p.add_argument(
        "--planner",
        choices=evaluate.PLANNERS,
        default="diffusion",
        help="how the models propose grasps (default diffusion: the generator under ablation)",
    )
    p.add_argument("--no-progress", action="store_true")
    p.add_argument(
        "--no-variant-plots", action="store_true", help="skip the harness's figures of each variant"
    )
    a = p.parse_args(argv)
    if a.kind == "encoding" and a.subsets:
        p.error("--subsets goes with the grippers ablation")
    if a.kind == "grippers" and (a.encodings or not a.subsets):
        p.error("the grippers ablation takes --subsets (and no --encodings)")
    evaluate.check_test_set_arguments(p, a)
    return a


def main(argv=None) -> dict:
    a = parse_args(argv)
    from mjx_label._src.protocol import resolve_backend

    record = run(
        a.kind,
        a.data,
        a.out,
        variants=a.encodings if a.kind == "encoding" else a.subsets,
        preset=a.preset,
        steps=a.steps,
        seed=a.seed,
        test_grippers=a.test_grippers,
        objects=a.objects,
        object_source=a.object_source,
        gt_grasps=a.gt_grasps,
        pred_grasps=a.pred_grasps,
        backend=resolve_backend(a.backend),
        threads=a.threads,
        planner=a.planner,
        progress=not a.no_progress,
        variant_plots=not a.no_variant_plots,
        view=a.view,
        translation_schedule=a.translation_schedule,
        checkpoint_every=a.checkpoint_every,
        data_workers=a.data_workers,
    )
    print(Path(a.out, f"ablate_{a.kind}{'' if a.view == 'full' else '_' + a.view}.md").read_text())
    return record


if __name__ == "__main__":
    main()
