"""Train the generator and the discriminator from labeller shards (issue 4).

  python -m experiments.train --preset ci --data data/labels --workdir runs/ci
  python -m experiments.train --preset small --data data/labels --workdir runs/small   # one GPU

Rerunning the same command resumes from the last checkpoint in --workdir, with the same data order.
The summary (steps/s, compile time apart, kappa, last metrics) is printed and written to
<workdir>/summary.json; per-step metrics are in <workdir>/metrics.jsonl and <workdir>/tb.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Literal

import tyro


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
    onpolicy: tuple[Path, ...] = ()
    """Folders of on-generator labelled shards for the discriminator mix."""
    stop_at: int | None = None
    """Stop (with a checkpoint) at this step, e.g. at the end of a job's time slice."""
    distributed: bool = False
    """Call jax.distributed.initialize() first (several hosts)."""
    no_progress: bool = False


def main(argv: list[str] | None = None) -> dict:
    args = tyro.cli(Args, args=argv)
    import jax

    if args.distributed:
        jax.distributed.initialize()
    from gxjax._src.train import TrainConfig, train

    cfg = TrainConfig.preset(args.preset)
    overrides = {k: v for k, v in (("steps", args.steps), ("seed", args.seed)) if v is not None}
    cfg = dataclasses.replace(cfg, **overrides)
    summary = train(cfg, args.data, args.workdir, onpolicy_dirs=args.onpolicy, stop_at=args.stop_at,
                    progress=not args.no_progress)
    summary["preset"] = args.preset
    if jax.process_index() == 0:
        (args.workdir / "summary.json").write_text(json.dumps(summary, indent=1, default=str) + "\n")
    print(json.dumps(summary, indent=1, default=str))
    return summary


if __name__ == "__main__":
    main()
