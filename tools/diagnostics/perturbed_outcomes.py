"""Is a grasp's simulated outcome a smooth function of its pose? (BUILD_NOTES.md, twentieth session)

  python tools/diagnostics/perturbed_outcomes.py val20 run_d17b_step500_object1mm_sep20mm_samples400 \\
      procedural:30:10 --hands revolute_3f_0030,revolute_2f_0030 --objects 6 --object-skip 10

Each cached prediction of the evaluation tag (OUT/predictions/TAG) is moved by N(0, --trans-mm)
per axis and turned by N(0, --rot-deg) about a random axis, then simulated again (C backend). Prints
per hand the success rate, the share of outcomes that survive the move, the share two independent
outcomes with these rates would share, and P(success | the moved grasp held / failed).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import mjx_label
from experiments import evaluate as ev


def small_rotations(rng, n: int, sigma_deg: float) -> np.ndarray:
    """(n, 3, 3) rotations about uniform random axes by N(0, sigma_deg) degrees (Rodrigues)."""
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = np.radians(sigma_deg) * rng.normal(size=(n, 1, 1))
    K = np.zeros((n, 3, 3))
    x, y, z = axis.T
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 0], K[:, 1, 2], K[:, 2, 0], K[:, 2, 1] = -z, y, z, -x, -y, x
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out", type=Path)
    p.add_argument("tag")
    p.add_argument("grippers", help="the evaluation's --grippers")
    p.add_argument("--hands", help="comma-separated gripper names to test (default: all)")
    p.add_argument("--objects", type=int, default=6)
    p.add_argument("--object-skip", type=int, default=10)
    p.add_argument("--trans-mm", type=float, default=2.0)
    p.add_argument("--rot-deg", type=float, default=2.0)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()
    rng = np.random.default_rng(0)
    objects = ev.test_objects(args.objects, skip=args.object_skip)
    hands = set(args.hands.split(",")) if args.hands else None
    for gi, gripper in enumerate(ev.parse_grippers(args.grippers)):
        if hands and gripper.name not in hands:
            continue
        objs, moved, before = [], [], []
        for oi, obj in enumerate(objects):
            f = args.out / "predictions" / args.tag / f"g{gi:04d}_{gripper.name}_o{oi:05d}.npz"
            if not f.exists():
                continue
            z = np.load(f)
            if len(z["poses"]) == 0:
                continue
            q = np.array(z["poses"], np.float64)
            q[:, :3, 3] += rng.normal(scale=args.trans_mm / 1000, size=(len(q), 3))
            q[:, :3, :3] = q[:, :3, :3] @ small_rotations(rng, len(q), args.rot_deg)
            objs.append(obj)
            moved.append(q)
            before.append(z["success"].astype(bool))
        if not objs:
            continue
        labels = mjx_label.label_batch(gripper, objs, moved, "c", threads=args.threads)
        s0 = np.concatenate(before)
        s1 = np.concatenate([np.asarray(lab.success, bool) for lab in labels])
        independent = s0.mean() * s1.mean() + (1 - s0.mean()) * (1 - s1.mean())
        failed = s0[~s1].mean() if (~s1).any() else float("nan")
        print(f"{gripper.name:20s} n {len(s0)} success {s0.mean():.3f} moved {s1.mean():.3f} "
              f"agree {(s0 == s1).mean():.3f} (independent {independent:.3f}) "
              f"P(s | moved held) {s0[s1].mean():.3f} P(s | moved failed) {failed:.3f}")


if __name__ == "__main__":
    main()
