"""Train the generator and the discriminator from labeller shards (issue 4).

  python -m experiments.train --preset ci --data data/labels --workdir runs/ci
  python -m experiments.train --preset small --data data/labels --workdir runs/small   # one GPU

  python -m experiments.train --preset ci --data data/labels --workdir runs/ft \
      --init-from runs/ci --grippers parallel_2f_0000          # fine-tune one gripper
  python -m experiments.train --preset ci --data data/labels --workdir runs/box --encoding open_box
  python -m experiments.train --preset ci --data data/labels --workdir runs/disc --init-from runs/ci \
      --networks discriminator --init-fresh discriminator --disc-local-bins 8   # a new discriminator

Rerunning the same command resumes from the last checkpoint in --workdir, with the same data order
(a fine-tune run resumes from its own checkpoint, not from --init-from again). Ctrl-C or SIGTERM
stops a one-process run after a checkpoint of its last finished step, so nothing done is lost
(after SIGTERM the exit status is 143).
The summary (steps/s, compile time apart, kappa, last metrics) is printed and written to
<workdir>/summary.json; per-step metrics are in <workdir>/metrics.jsonl and <workdir>/tb.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path
from typing import Literal

import tyro

from gxjax._src.diffusion import TRANSLATION_SCHEDULES
from gxjax._src.encoders import GRIPPER_ENCODINGS

# tyro turns a Literal into choices; built from the registry so a new encoding needs no CLI edit
Encoding = Literal[GRIPPER_ENCODINGS]  # type: ignore[valid-type]
TranslationSchedule = Literal[TRANSLATION_SCHEDULES]  # type: ignore[valid-type]


@dataclasses.dataclass(frozen=True)
class Args:
    """Train gxjax from labeller shards."""

    data: tuple[Path, ...]
    """Labeller output folder(s) (`python -m experiments.label --out`)."""
    workdir: Path
    """Run folder: checkpoints, config.json, metrics.jsonl, tb/ (reruns resume here)."""
    preset: Literal["ci", "small", "full"] = "ci"
    """Model and batch sizes (TrainConfig.ci / small / full)."""
    steps: int | None = None
    """Total steps (default: the preset's)."""
    seed: int | None = None
    """Seed of parameters, data order and noise (default: the preset's)."""
    learning_rate: float | None = None
    """AdamW's learning rate (default: the preset's; a fine-tune may want less)."""
    learning_rate_end: float | None = None
    """Decay the rate (cosine) to this value at the last step (default: a constant rate, as the
    paper; TrainConfig.learning_rate_end). Such a run resumes only with the same --steps."""
    onpolicy: tuple[Path, ...] = ()
    """Folders of on-generator labelled shards for the discriminator mix."""
    stop_at: int | None = None
    """Stop (with a checkpoint) at this step, e.g. at the end of a job's time slice."""
    init_from: Path | None = None
    """Start from another training workdir's latest checkpoint, or from an exported model folder
    (`experiments.ship`, e.g. the shipped gxjax/weights/default): its parameters and kappas, a fresh
    optimiser; the widths and --encoding must match."""
    init_from_step: int | None = None
    """The --init-from checkpoint step to start from (default: its latest)."""
    networks: tuple[Literal["generator", "discriminator"], ...] | None = None
    """Train only these networks (default both); the other keeps --init-from's parameters (the
    paper trains the two as separate runs)."""
    init_fresh: tuple[Literal["generator", "discriminator"], ...] = ()
    """Networks that start from fresh parameters instead of --init-from's (e.g. a discriminator
    of another architecture for an existing generator)."""
    disc_local_bins: int | None = None
    """Bins per axis of the discriminator's grasp-frame occupancy grid (0: off, the paper's
    discriminator; default: the preset's, 8 in small and full; gxjax models "Local view"; runs
    before the thirteenth session had none: resume those with 0)."""
    grippers: tuple[str, ...] | None = None
    """Train (and evaluate) only on the pairs of these gripper names (default: every gripper)."""
    encoding: Encoding | None = None
    """Gripper encoding of both networks (default: the preset's, swept_volume)."""
    translation_schedule: TranslationSchedule | None = None
    """The generator's translation noise schedule (default: the preset's; gxjax.diffusion)."""
    checkpoint_every: int | None = None
    """Steps between checkpoints (default: the preset's)."""
    keep: int | None = None
    """Checkpoints kept (default: the preset's 3; keep more to choose one by validation afterwards,
    python -m experiments.validate)."""
    recentre_gripper: bool | None = None
    """Both networks in the frame centred on the gripper's open box in x, y (default: the preset's,
    on; runs before the tenth session were trained without: resume those with it False)."""
    ema_decay: float | None = None
    """Decay of the parameter average that evaluation and sampling use (default: the preset's;
    0 keeps none, as runs before the tenth session did: resume those with --ema-decay 0)."""
    distributed: bool = False
    """Call jax.distributed.initialize() first (several processes or hosts)."""
    coordinator: str | None = None
    """With --distributed off a cluster: process 0's HOST:PORT."""
    num_processes: int | None = None
    """With --distributed off a cluster: how many processes."""
    process_id: int | None = None
    """With --distributed off a cluster: this process's index."""
    no_progress: bool = False
    data_workers: int = 0
    """Processes building batches ahead of the device (same batches); use several on a GPU host."""


def config_of(args: Args):
    """The `TrainConfig` of the command line: the preset with --steps, --seed, --learning-rate[-end], --encoding,
    --translation-schedule, --recentre-gripper, --disc-local-bins, --grippers, --ema-decay,
    --networks, --checkpoint-every, --keep."""
    from gxjax._src.train import TrainConfig

    cfg = TrainConfig.preset(args.preset)
    overrides = {k: v for k, v in (("steps", args.steps), ("seed", args.seed), ("checkpoint_every", args.checkpoint_every),
                                   ("max_to_keep", args.keep), ("learning_rate", args.learning_rate),
                                   ("learning_rate_end", args.learning_rate_end)) if v is not None}
    model = cfg.model
    if args.encoding is not None:
        model = dataclasses.replace(model, gripper_encoding=args.encoding)
    if args.recentre_gripper is not None:
        model = dataclasses.replace(model, recentre_gripper=args.recentre_gripper)
    if args.disc_local_bins is not None:
        model = dataclasses.replace(model, disc_local_bins=args.disc_local_bins)
    if args.translation_schedule is not None:
        model = dataclasses.replace(
            model, diffusion=dataclasses.replace(model.diffusion, translation_schedule=args.translation_schedule))
    if model != cfg.model:
        overrides["model"] = model
    if args.grippers is not None:
        overrides["data"] = dataclasses.replace(cfg.data, grippers=args.grippers)
    if args.ema_decay is not None:
        overrides["ema_decay"] = args.ema_decay or None
    if args.networks is not None:
        overrides["networks"] = args.networks
    return dataclasses.replace(cfg, **overrides)


def main(argv: list[str] | None = None) -> dict:
    args = tyro.cli(Args, args=argv)
    import jax

    from experiments import distributed

    problem = distributed.check(args.coordinator, args.num_processes, args.process_id, args.distributed)
    if problem:
        raise SystemExit(f"error: {problem}")
    if args.distributed:
        distributed.initialize(args.coordinator, args.num_processes, args.process_id)
    from gxjax._src.train import Stopped, train

    cfg = config_of(args)
    try:
        summary = train(cfg, args.data, args.workdir, onpolicy_dirs=args.onpolicy, stop_at=args.stop_at,
                        progress=not args.no_progress, init_from=args.init_from,
                        init_from_step=args.init_from_step, init_fresh=args.init_fresh,
                        data_workers=args.data_workers)
    except KeyboardInterrupt:
        raise SystemExit(f"interrupted; rerun the same command to resume in {args.workdir}") from None
    except Stopped as stopped:  # the shell's status for a signal, so `timeout` and schedulers see one
        print(f"{stopped}; rerun the same command to resume in {args.workdir}", file=sys.stderr)
        raise SystemExit(128 + stopped.signum) from None
    summary["preset"] = args.preset
    if jax.process_index() == 0:
        (args.workdir / "summary.json").write_text(json.dumps(summary, indent=1, default=str) + "\n")
    print(json.dumps(summary, indent=1, default=str))
    return summary


if __name__ == "__main__":
    main()
