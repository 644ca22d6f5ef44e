"""Labelling throughput, end to end (sampling + simulation + writing), for a fixed protocol.

  python -m experiments.bench_label --out out/bench_label [--backends c mjx] [--grippers 6 ...]

Each backend labels the same work list (procedural grippers in the 40/40/20 mix x procedural
objects x candidates per pair) into a fresh folder with `mjx_label.label_run`, and the figures
(labelled grasps/s, compile time apart from the rest, device, versions, config) go to
<out>/bench_label.json and a Markdown table on stdout. A backend that is not available on this
machine is reported as such, with the reason, not skipped silently.
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import tempfile
import time
from pathlib import Path

import mjx_label
from experiments.label import make_grippers, resolve_backend


def bench(backend: str, grippers, objects, grasps: int, seed: int, threads: int | None) -> dict:
    try:
        resolve_backend(backend)
    except ValueError as err:
        return {"backend": backend, "available": False, "reason": str(err)}
    folder = Path(tempfile.mkdtemp(prefix=f"bench_label_{backend}_"))
    try:
        start = time.perf_counter()
        summary = mjx_label.label_run(
            folder, grippers, objects, grasps, seed=seed, backend=backend, threads=threads, progress=False
        )
        wall = time.perf_counter() - start
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    keys = ("labelled_grasps", "grasps_per_second", "compile_seconds", "compiles", "sample_seconds",
            "sim_seconds", "write_seconds", "positive_rate", "device")
    return {"backend": backend, "available": True, "wall_seconds": wall, **{k: summary.get(k) for k in keys}}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.bench_label", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/bench_label"))
    parser.add_argument("--backends", nargs="+", default=["c", "mjx"], choices=["c", "mjx"])
    parser.add_argument("--grippers", type=int, default=6)
    parser.add_argument("--objects", type=int, default=6)
    parser.add_argument("--grasps", type=int, default=64, help="candidates per (gripper, object) pair")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=None, help="C backend threads (default: all cores)")
    args = parser.parse_args(argv)

    grippers = make_grippers(args.grippers)
    objects = [mjx_label.load_object("procedural", i) for i in range(args.objects)]
    rows = [bench(b, grippers, objects, args.grasps, args.seed, args.threads) for b in args.backends]
    result = {
        "config": vars(args) | {"out": str(args.out)},
        "protocol": mjx_label.PROTOCOL_VERSION,
        "host": platform.node(),
        "python": platform.python_version(),
        "results": rows,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench_label.json").write_text(json.dumps(result, indent=1, default=str) + "\n")
    print("| backend | device | labelled grasps | grasps/s | compile s | wall s | positives |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: |")
    for row in rows:
        if not row["available"]:
            print(f"| {row['backend']} | not available: {row['reason']} | | | | | |")
            continue
        print(
            f"| {row['backend']} | {row['device']} | {row['labelled_grasps']} | {row['grasps_per_second']:.1f} | "
            f"{row['compile_seconds']:.1f} | {row['wall_seconds']:.1f} | {row['positive_rate']:.3f} |"
        )
    print(f"wrote {args.out / 'bench_label.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
