"""procgrip command line.

  python -m procgrip --family revolute_2f --seeds 0:10 --out DIR   procedural gripper folders
  python -m procgrip --list                                        families and shipped real grippers
  python -m procgrip --real franka_panda --out DIR                 a real gripper as a gripper folder
  python -m procgrip --check DIR [DIR ...]                         load gripper folders, close each in
                                                                   free space; exit 2 if one fails
  python -m procgrip --inspect FILE [--root NAME] [--angle radian] a URDF / MJCF's joints, bodies and
                                                                   collision geoms, for its config
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import procgrip
from procgrip._src.real.inspect import describe
from procgrip._src.registry import parse_seeds


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m procgrip", description=__doc__.splitlines()[0])
    parser.add_argument("--family", choices=procgrip.family_names(), help="procedural family to generate")
    parser.add_argument("--seeds", default="0:1", help="seeds: N, START:STOP (STOP excluded) or N,M,... (default 0:1)")
    parser.add_argument("--real", nargs="+", metavar="NAME", help="shipped real gripper(s) to write, or 'all'")
    parser.add_argument("--list", action="store_true", help="list families and shipped real grippers")
    parser.add_argument("--out", type=Path, help="output directory: one gripper folder per gripper")
    parser.add_argument("--check", nargs="+", type=Path, metavar="DIR", help="gripper folders to load and check")
    parser.add_argument("--inspect", type=Path, metavar="FILE", help="a URDF or MJCF to describe for its config")
    parser.add_argument("--root", help="with --inspect: the link / body to cut the hand at")
    parser.add_argument("--angle", choices=("radian", "degree"), help="with --inspect: an MJCF's compiler angle")
    parser.add_argument("--json", action="store_true", help="with --inspect: print the report as JSON")
    args = parser.parse_args(argv)

    if args.inspect:
        if args.family or args.real or args.list or args.out or args.check:
            parser.error("--inspect takes one file (and --root, --angle, --json)")
        try:
            report = procgrip.inspect_asset(args.inspect, root=args.root, angle=args.angle)
        except procgrip.GripperError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        print(json.dumps(report, indent=1) if args.json else describe(report))
        return 0

    if args.check:
        if args.family or args.real or args.list or args.out or args.inspect:
            parser.error("--check takes only gripper folders")
        return _check(args.check)

    if args.list:
        print("procedural families:", ", ".join(procgrip.family_names()))
        print("real grippers:", ", ".join(procgrip.real_gripper_names()))
        return 0
    if (args.family is None) == (args.real is None):
        parser.error("give exactly one of --family, --real, --check, --inspect or --list")
    if args.out is None:
        parser.error("--out DIR is required")
    from tqdm import tqdm

    if args.family:
        jobs = [(f"{args.family}_{s:04d}", lambda s=s: procgrip.generate(args.family, s)) for s in parse_seeds(args.seeds)]
    else:
        names = procgrip.real_gripper_names() if args.real == ["all"] else args.real
        jobs = [(name, lambda name=name: procgrip.real_gripper(name)) for name in names]
    start = time.perf_counter()
    summary = []
    for name, make in tqdm(jobs, desc="grippers", unit="gripper", disable=len(jobs) < 2):
        try:
            gripper = make()
        except procgrip.GripperError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        gripper.save(args.out / gripper.name)
        summary.append({"name": gripper.name, "swept_volume": list(gripper.swept_volume), "stroke": gripper.stroke})
    wall = time.perf_counter() - start
    print(json.dumps({"written": len(summary), "out": str(args.out), "wall_s": round(wall, 3)}))
    return 0


def _check(folders: list[Path]) -> int:
    """One JSON line per folder that loads and closes; an error line for each one that does not."""
    failed = 0
    for folder in folders:
        try:
            gripper = procgrip.load(folder)
            progress = procgrip.check_closing(gripper)
        except procgrip.GripperError as err:
            print(f"error: {folder}: {err}", file=sys.stderr)
            failed += 1
            continue
        print(json.dumps({
            "folder": str(folder), "name": gripper.name, "family": gripper.family,
            "stroke_m": round(gripper.stroke, 5), "depth_m": round(gripper.depth, 5),
            "swept_volume": [round(float(v), 5) for v in gripper.swept_volume],
            "closing_progress_min": round(float(progress.min()), 4),
        }))
    return 2 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
