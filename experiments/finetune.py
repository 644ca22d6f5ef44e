"""Fine-tuning to a new gripper (paper Fig. 7): a cross-embodiment start against a single-gripper
start and against training from scratch, on one gripper's data only.

  python -m experiments.finetune --gripper revolute_2f_0003 --data data/labels \\
      --pretrained runs/cross --single runs/single --steps 2000 --eval-every 200 --preset small --out ft/

--scratch-steps trains the scratch arm longer than the other two (default: --steps): the target
compares the pretrained arm against a fifth of the scratch arm's steps, so the pre-trained arms need
only that many, and a scratch arm as long as the budget allows makes its final error a harder bar.
--pretrained-step / --single-step pick a source checkpoint (default: its latest), e.g. the one
`experiments.validate` chose for the shipped model.

--preset (and --encoding and --disc-local-bins, default the preset's) must give the sources'
network shapes (sources from before the thirteenth session: --disc-local-bins 0); a mismatch
is an error naming the source and the arm's workdir. --translation-schedule must be the sources'
generator noise schedule (cosine for the shipped model and every run trained with
`--translation-schedule cosine`); another one is refused. Before the seventeenth session it was
not checked, so the eleventh session's fine-tuning ran its cosine-trained sources under the preset's
scaled_linear schedule (BUILD_NOTES.md).

Arms (same preset, seed and batches: they differ only in their starting parameters and, with
--scratch-steps, in length):
  pretrained  from a checkpoint of --pretrained (a model trained on many grippers)
  single      from a checkpoint of --single (a model trained on one other gripper)
  scratch     random initialisation
Every arm trains only on the pairs of --gripper (`DataConfig.grippers`), each from its own workdir
<out>/arms/<arm> (`gxjax.train(..., init_from=...)`, which keeps the source's kappas), so a rerun
resumes every arm where it stopped, and a larger --steps extends them.

Every --eval-every steps (and at step 0) the training evaluation (`gxjax._src.train.evaluate`)
scores the arm on --gripper's held-out (test split) objects, the same pairs and clouds at every
evaluation: the median translation error (m) and geodesic rotation error (rad) of generated grasps
to their nearest labelled positive, and the recall at 1 cm (share of the positives with a generated
grasp within 1 cm, mean over pairs).

Outputs in <out>:
  finetune.json  {"config", "arms": {arm: {"source", "curve": {"step", "translation_error",
                 "rotation_error", "recall_1cm"} (lists), "final": {...}, "first_step_to_scratch_final"}},
                 "target": {"scratch_final_translation_error", "scratch_steps", "max_steps" (a fifth of
                 them), "pretrained_first_step", "met", "met_at_start" (the source was there before
                 any fine-tuning), "pretrained_translation_error": {"start", "end"}}}
  finetune.md    the table of final errors and recall per arm, and the target: the pretrained arm
                 reaches the scratch arm's final translation error in at most a fifth of its steps
  finetune.png   translation error, rotation error and recall over steps, one line per arm
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path

from gxjax._src.encoders import GRIPPER_ENCODINGS

ARMS = ("pretrained", "single", "scratch")
TARGET_FRACTION = 0.2  # the issue's target: pretrained matches scratch in a fifth of the steps
_CURVE_KEYS = {
    "translation_error": "eval_translation_error",
    "rotation_error": "eval_rotation_error",
    "recall_1cm": "eval_recall_1cm",
}


def read_curve(workdir) -> dict:
    """The evaluation curve of a training workdir's metrics.jsonl: {"step": [...], "translation_error"
    (m), "rotation_error" (rad), "recall_1cm": [...]} sorted by step (one entry per step: the last)."""
    by_step = {}
    path = Path(workdir) / "metrics.jsonl"
    for line in path.read_text().splitlines() if path.exists() else []:
        entry = json.loads(line)
        if "eval_translation_error" in entry:
            by_step[int(entry["step"])] = entry
    steps = sorted(by_step)
    curve = {"step": steps}
    for name, key in _CURVE_KEYS.items():
        curve[name] = [float(by_step[s].get(key, math.nan)) for s in steps]
    return curve


def first_step_at_most(curve: dict, threshold: float, key: str = "translation_error") -> int | None:
    """The first evaluated step whose `key` is <= `threshold` (None if none is, or it is NaN)."""
    for step, value in zip(curve["step"], curve[key]):
        if value <= threshold:
            return int(step)
    return None


def target(curves: dict, fraction: float = TARGET_FRACTION) -> dict:
    """Did the pretrained arm reach the scratch arm's final translation error within `fraction` of
    the scratch arm's steps? `curves`: {arm: read_curve(...)} with "pretrained" and "scratch"."""
    scratch = curves["scratch"]
    if not scratch["step"]:
        raise ValueError("the scratch arm has no evaluation: is there a test split for the gripper?")
    final, steps = scratch["translation_error"][-1], scratch["step"][-1]
    pretrained = curves["pretrained"]
    first = first_step_at_most(pretrained, final)
    limit = fraction * steps
    return {
        "scratch_final_translation_error": final,
        "scratch_steps": steps,
        "fraction": fraction,
        "max_steps": limit,
        "pretrained_first_step": first,
        "met": first is not None and first <= limit,
        # met by the source itself, before fine-tuning: true of a strong zero-shot start, and then
        # the target says nothing about how fast fine-tuning converges
        "met_at_start": first is not None and first == pretrained["step"][0],  # a step found: the curve has one
        "pretrained_translation_error": {"start": pretrained["translation_error"][0] if pretrained["step"] else None,
                                         "end": pretrained["translation_error"][-1] if pretrained["step"] else None},
    }


def arm_config(
    preset: str, gripper: str, steps: int, eval_every: int, seed: int, encoding: str | None = None,
    disc_local_bins: int | None = None, translation_schedule: str | None = None,
):
    """The `TrainConfig` every arm shares: the preset (with `encoding`, `disc_local_bins` and
    `translation_schedule`, default the preset's) on `gripper`'s pairs only. The sources must have
    been trained with the same widths, encoding, discriminator view and noise schedule (the shipped
    model: cosine; `train` refuses a source with another schedule)."""
    from gxjax._src.train import TrainConfig

    cfg = TrainConfig.preset(preset)
    model = cfg.model if encoding is None else dataclasses.replace(cfg.model, gripper_encoding=encoding)
    if disc_local_bins is not None:
        model = dataclasses.replace(model, disc_local_bins=disc_local_bins)
    if translation_schedule is not None:
        model = dataclasses.replace(
            model, diffusion=dataclasses.replace(model.diffusion, translation_schedule=translation_schedule))
    return dataclasses.replace(
        cfg,
        model=model,
        steps=steps,
        eval_every=eval_every,
        seed=seed,
        data=dataclasses.replace(cfg.data, grippers=(gripper,)),
    )


def _fmt(x, spec=".4f") -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def _start(arm: dict) -> str:
    if arm["source"] is None:
        return "random"
    step = arm.get("source_step")
    return arm["source"] if step is None else f"{arm['source']} @ {step}"


def _lengths(config: dict) -> str:
    steps, scratch = config["steps"], config.get("scratch_steps", config["steps"])
    return f"{steps} steps" if scratch == steps else f"{steps} steps, scratch {scratch}"


def report(record: dict) -> str:
    t = record["target"]
    lines = [
        (
            f"# Fine-tuning to {record['config']['gripper']} ({_lengths(record['config'])}, "
            f"preset {record['config']['preset']}, seed {record['config']['seed']})"
        ),
        "",
        (
            "Held-out (test split) objects of the gripper; errors are medians over generated grasps to the "
            "nearest labelled positive."
        ),
        "",
        (
            "| arm | start | final translation error (m) | final rotation error (rad) | final recall@1cm | "
            "first step at scratch's final translation error |"
        ),
        "|---|---|---:|---:|---:|---:|",
    ]
    for arm, a in record["arms"].items():
        f = a["final"]
        lines.append(
            f"| {arm} | {_start(a)} | {_fmt(f['translation_error'])} | "
            f"{_fmt(f['rotation_error'], '.3f')} | {_fmt(f['recall_1cm'], '.3f')} | "
            f"{_fmt(a['first_step_to_scratch_final'], 'd')} |"
        )
    verdict = "MET" if t["met"] else "MISSED"
    lines += [
        "",
        (
            f"Target: the pretrained arm reaches the scratch arm's final translation error "
            f"({_fmt(t['scratch_final_translation_error'])} m at step {t['scratch_steps']}) within "
            f"{t['fraction']:.0%} of its steps (<= {t['max_steps']:g}): first at step "
            f"{_fmt(t['pretrained_first_step'], 'd')}: **{verdict}**."
        ),
        "",
    ]
    if t.get("met_at_start"):
        err = t["pretrained_translation_error"]
        lines += [
            (
                f"The pretrained arm was there before any fine-tuning, so the target holds by its zero-shot "
                f"start alone; fine-tuning moved its translation error from {_fmt(err['start'])} to "
                f"{_fmt(err['end'])} m."
            ),
            "",
        ]
    return "\n".join(lines)


def plot(path: Path, curves: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for ax, (name, label) in zip(
        axes,
        (
            ("translation_error", "translation error (m)"),
            ("rotation_error", "rotation error (rad)"),
            ("recall_1cm", "recall at 1 cm"),
        ),
    ):
        for arm, c in curves.items():
            ax.plot(c["step"], c[name], marker="o", ms=3, label=arm)
        ax.set(xlabel="step", ylabel=label)
        ax.grid(alpha=0.3)
    final = curves["scratch"]["translation_error"][-1]
    axes[0].axhline(final, ls="--", c="0.5", lw=1, label="scratch final")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def run(
    gripper: str,
    data,
    pretrained,
    single,
    steps: int,
    eval_every: int,
    preset: str,
    out,
    seed: int = 0,
    progress: bool = False,
    encoding: str | None = None,
    disc_local_bins: int | None = None,
    scratch_steps: int | None = None,
    translation_schedule: str | None = None,
    source_steps: dict | None = None,
) -> dict:
    """Train (or resume) the three arms and write the outputs (module docstring); returns the record.
    `scratch_steps`: the scratch arm's length (default `steps`); `source_steps`: {"pretrained"
    and/or "single": checkpoint step of that source} (default: each source's latest)."""
    from experiments.evaluate import json_safe  # NaN -> null, as the evaluation records
    from gxjax._src.train import train

    scratch_steps = steps if scratch_steps is None else scratch_steps
    if min(steps, scratch_steps, eval_every) < 1:
        raise ValueError(f"--steps, --scratch-steps and --eval-every must be >= 1, got {steps}, {scratch_steps} "
                         f"and {eval_every}")
    out = Path(out)
    source_steps = dict(source_steps or {})
    sources = {"pretrained": Path(pretrained).resolve(), "single": Path(single).resolve(), "scratch": None}
    arms, curves = {}, {}
    for arm in ARMS:
        workdir = out / "arms" / arm
        cfg = arm_config(preset, gripper, scratch_steps if arm == "scratch" else steps, eval_every, seed, encoding,
                         disc_local_bins, translation_schedule)
        summary = train(cfg, data, workdir, init_from=sources[arm], init_from_step=source_steps.get(arm),
                        progress=progress)
        curves[arm] = read_curve(workdir)
        if not curves[arm]["step"]:
            raise ValueError(f"{gripper} has no held-out pair with positives in {data}: nothing to evaluate")
        arms[arm] = {
            "source": None if sources[arm] is None else str(sources[arm]),
            "source_step": (summary.get("init_from") or {}).get("step"),
            "steps": cfg.steps,
            "workdir": str(workdir),
            "curve": curves[arm],
            "final": {k: v[-1] for k, v in curves[arm].items()},
            "kappa": summary["kappa"],
            "train_pairs": summary["train_pairs"],
            "test_pairs": summary["test_pairs"],
        }
    goal = target(curves)
    for arm in ARMS:
        arms[arm]["first_step_to_scratch_final"] = first_step_at_most(
            curves[arm], goal["scratch_final_translation_error"]
        )
    record = {
        "config": {
            "gripper": gripper,
            "data": [str(Path(d).resolve()) for d in data],
            "steps": steps,
            "scratch_steps": scratch_steps,
            "eval_every": eval_every,
            "preset": preset,
            "seed": seed,
            "train": json.loads(json.dumps(dataclasses.asdict(cfg), default=str)),
        },
        "arms": arms,
        "target": goal,
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "finetune.json").write_text(json.dumps(json_safe(record), indent=1) + "\n")
    (out / "finetune.md").write_text(report(record))
    plot(out / "finetune.png", curves)
    return record


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m experiments.finetune", description=__doc__.split("\n")[0])
    p.add_argument("--gripper", required=True, help="the new gripper's name in the data")
    p.add_argument("--data", nargs="+", required=True, help="labeller output folder(s)")
    p.add_argument("--pretrained", required=True,
                   help="training workdir (or exported model, e.g. gxjax/weights/default) of the cross-embodiment model")
    p.add_argument("--single", required=True, help="training workdir of a single-gripper model")
    p.add_argument("--steps", type=int, required=True, help="steps of the pretrained and single arms")
    p.add_argument("--scratch-steps", type=int, default=None, help="steps of the scratch arm (default --steps)")
    p.add_argument("--pretrained-step", type=int, default=None, help="--pretrained's checkpoint (default latest)")
    p.add_argument("--single-step", type=int, default=None, help="--single's checkpoint (default latest)")
    p.add_argument("--eval-every", type=int, required=True)
    p.add_argument("--preset", choices=("ci", "small", "full"), default="ci")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--encoding", choices=GRIPPER_ENCODINGS, default=None, help="the sources' (default: the preset's)"
    )
    p.add_argument("--disc-local-bins", type=int, default=None,
                   help="the sources' discriminator view (default: the preset's; 0 for runs before the thirteenth session)")
    p.add_argument("--translation-schedule", choices=("scaled_linear", "cosine"), default=None,
                   help="the sources' generator noise schedule (default: the preset's; the shipped model's is cosine)")
    p.add_argument("--out", required=True)
    p.add_argument("--no-progress", action="store_true")
    return p.parse_args(argv)


def main(argv=None) -> dict:
    a = parse_args(argv)
    record = run(
        a.gripper,
        a.data,
        a.pretrained,
        a.single,
        a.steps,
        a.eval_every,
        a.preset,
        a.out,
        a.seed,
        progress=not a.no_progress,
        encoding=a.encoding,
        disc_local_bins=a.disc_local_bins,
        scratch_steps=a.scratch_steps,
        translation_schedule=a.translation_schedule,
        source_steps={"pretrained": a.pretrained_step, "single": a.single_step},
    )
    print(Path(a.out, "finetune.md").read_text())
    return record


if __name__ == "__main__":
    main()
