"""AUROC of simple geometric features of cached predictions against their simulated outcomes, per
family, beside the discriminator's own score (BUILD_NOTES.md, twenty-first session):

  python tools/diagnostics/feature_auroc.py OUT TAG [TAG ...]

OUT is an `experiments.evaluate` / `validate` / `zero_shot` folder (its ground_truth/ shards give
each pair's gripper descriptor and object surface samples), TAG a predictions/ subfolder. For
each pair with both outcomes: the score; the share of the object's surface samples inside each
grasp's half-open box and fully open box (descriptor[6:12], [0:6], gripper base frame); the
logit plus W x the half-box share for a few W. Prints the mean per-pair AUROC per family.
"""

from __future__ import annotations

import json
import re
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
from scipy.special import logit as to_logit

from gxjax._src.data import _points_in_box
from gxjax._src.metrics import score_auroc

WEIGHTS = (1.0, 2.0, 6.0)


def share_inside(poses: np.ndarray, points: np.ndarray, extents: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """(G,) share of `points` (P, 3) inside the box (extents, centre; base frame) of each pose (G, 4, 4)."""
    return _points_in_box(poses, points, extents, centre).mean(axis=1)


def main() -> None:
    out, tags = Path(sys.argv[1]), sys.argv[2:]
    shards = {}
    for f in sorted((out / "ground_truth").glob("g*.npz")):
        z = np.load(f)
        shards[f.name.split("_")[0]] = (json.loads(str(z["meta"]))["gripper_family"], z["gripper_descriptor"],
                                        z["surface_points"])
    rows = defaultdict(list)
    for tag in tags:
        for f in sorted((out / "predictions" / tag).glob("g*.npz")):
            family, desc, surfaces = shards[f.name.split("_")[0]]
            z = np.load(f)
            poses, success, scores = z["poses"], z["success"].astype(bool), z["scores"]
            if success.all() or not success.any():
                continue
            points = surfaces[int(re.search(r"_o(\d+)\.npz", f.name).group(1))]
            half = share_inside(poses, points, desc[6:9], desc[9:12])
            feats = {"score": scores, "share in half box": half,
                     "share in open box": share_inside(poses, points, desc[0:3], desc[3:6])}
            # the cached scores are probabilities: back to logits
            logit = to_logit(np.clip(scores, 1e-7, 1 - 1e-7))
            feats.update({f"logit + {w:g} x half share": logit + w * half for w in WEIGHTS})
            for name, values in feats.items():
                auroc = score_auroc(np.asarray(values, float), success)
                rows[(family, name)].append(auroc)
                rows[("all", name)].append(auroc)
    for (family, name), v in sorted(rows.items()):
        print(f"{family:12s} {name:26s} pairs {len(v):4d} auroc {np.nanmean(v):.3f}")


if __name__ == "__main__":
    main()
