"""The discriminator's ranking of labelled grasps, per shard folder and family (BUILD_NOTES.md,
twentieth session):

  python tools/diagnostics/score_auroc_on_shards.py gxjax/weights/default data/onp_a data/onp_3f40

Each (gripper, object) pair of every shard in the folders is scored on 1,024 of its object's
stored surface samples (a full cloud, no noise) and the pair's AUROC of scores against the stored
outcomes taken (`metrics.score_auroc`; pairs with one outcome only, or fewer than 8 grasps, are
left out). Prints the mean AUROC and the pooled success rate per (folder, family).
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import jax
import numpy as np

import gxjax
from gxjax._src import models
from gxjax._src.data import FAMILIES
from gxjax._src.metrics import score_auroc

POINTS = 1024
PAD = 64  # grasps per call padded to a multiple of this, so few shapes compile


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("model", help="an exported model folder or a training workdir")
    p.add_argument("folders", nargs="+", type=Path)
    args = p.parse_args()
    model = gxjax.load(args.model)
    score = jax.jit(lambda params, pts, d, f, g: models.score(params, model.config, pts, d, f, g))
    rng = np.random.default_rng(0)
    rows = defaultdict(list)
    for folder in args.folders:
        for f in sorted(folder.glob("g*.npz")):
            z = np.load(f)
            family = json.loads(str(z["meta"]))["gripper_family"]
            descriptor = z["gripper_descriptor"][None].astype(np.float32)
            for m in np.unique(z["object_index"]):
                sel = z["object_index"] == m
                grasps, success = z["poses"][sel].astype(np.float32), z["success"][sel].astype(bool)
                if len(grasps) < 8:
                    continue
                surface = z["surface_points"][m]
                cloud = surface[rng.choice(len(surface), POINTS, replace=len(surface) < POINTS)].astype(np.float32)
                padded = np.concatenate([grasps, np.repeat(grasps[:1], (-len(grasps)) % PAD, axis=0)])
                logits = np.asarray(score(model.params, cloud[None], descriptor,
                                          np.array([FAMILIES.index(family)], np.int32), padded[None]))[0]
                auroc = score_auroc(logits[:len(grasps)], success)
                if np.isfinite(auroc):
                    rows[(folder.name, family)].append((auroc, success.mean(), len(grasps)))
    for (folder, family), v in sorted(rows.items()):
        a = np.array(v)
        print(f"{folder:24s} {family:12s} pairs {len(v):4d} auroc {a[:, 0].mean():.3f} "
              f"success {np.average(a[:, 1], weights=a[:, 2]):.3f}")


if __name__ == "__main__":
    main()
