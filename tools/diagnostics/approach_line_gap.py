"""How far a method's predictions sit from the ground-truth positives, and along which axis
(BUILD_NOTES.md, eighteenth and twentieth sessions):

  python tools/diagnostics/approach_line_gap.py zs19 gxjax

Per gripper, over the pairs of OUT/predictions/TAG against OUT/ground_truth: the share of positives
with a prediction within 2 cm of their base origin (the AUC's coverage), the share with one "on
their approach line" (within 2 cm of the line through the positive's origin along its +Z, approach
axes within 30 degrees), and for those the signed depth offset along the line (prediction minus
positive, metres along the positive's +Z: > 0 is deeper toward the object): quartiles in cm.
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

import numpy as np

LINE_RADIUS = 0.02
LINE_ANGLE = np.radians(30.0)


def positives(out: Path) -> dict:
    """{(gripper name, object position): (Q, 4, 4) successful ground-truth poses}."""
    gt = {}
    for f in sorted((out / "ground_truth").glob("g*.npz")):
        z = np.load(f)
        name = f.name[6:].rsplit("_o", 1)[0]
        for j in range(len(z["object_ids"])):
            gt[(name, j)] = z["poses"][(z["object_index"] == j) & z["success"].astype(bool)]
    return gt


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out", type=Path)
    p.add_argument("tag")
    args = p.parse_args()
    gt = positives(args.out)
    rows = defaultdict(list)
    for f in sorted((args.out / "predictions" / args.tag).glob("g*.npz")):
        name, oi = f.stem[6:].rsplit("_o", 1)
        pos, pred = gt[(name, int(oi))], np.load(f)["poses"]
        if len(pos) == 0 or len(pred) == 0:
            continue
        z_pos, z_pred = pos[:, :3, 2], pred[:, :3, 2]
        rel = pred[None, :, :3, 3] - pos[:, None, :3, 3]
        along = np.einsum("qpk,qk->qp", rel, z_pos)
        off_line = np.linalg.norm(rel - along[..., None] * z_pos[:, None, :], axis=-1)
        on_line = (off_line <= LINE_RADIUS) & (z_pos @ z_pred.T >= np.cos(LINE_ANGLE))
        depth = [along[q][on_line[q]][np.argmin(np.abs(along[q][on_line[q]]))] for q in np.flatnonzero(on_line.any(1))]
        coverage = (np.linalg.norm(pos[:, None, :3, 3] - pred[None, :, :3, 3], axis=-1).min(1) <= LINE_RADIUS).mean()
        rows[name].append((coverage, on_line.any(1).mean(), np.asarray(depth)))
    for name, v in sorted(rows.items()):
        depth = np.concatenate([d for *_, d in v])
        q = np.percentile(depth, [25, 50, 75]) * 100 if len(depth) else [np.nan] * 3
        print(f"{name:20s} coverage {np.mean([c for c, _, _ in v]):.3f} on-line {np.mean([o for _, o, _ in v]):.3f} "
              f"depth offset cm q25/50/75 {q[0]:+.1f} {q[1]:+.1f} {q[2]:+.1f}")


if __name__ == "__main__":
    main()
