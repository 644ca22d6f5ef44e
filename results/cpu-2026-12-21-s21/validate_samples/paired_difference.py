import json, sys
import numpy as np
from collections import defaultdict
base = sys.argv[1]; tags = sys.argv[2:]
def load(tag):
    per = defaultdict(list)
    for suf in ["", "_sample1", "_sample2"]:
        d = json.load(open(f"/work/scratch/s17/val20/{tag}{suf}.json"))
        for p in d["pairs"]:
            if p["auc"] is not None: per[(p["gripper"], p["object"])].append(p["auc"])
    return {k: np.mean(v) for k, v in per.items()}
b = load(base)
rng = np.random.default_rng(0)
for t in tags:
    c = load(t)
    keys = sorted(b)
    grippers = sorted({k[0] for k in keys})
    diff = {g: np.mean([c[k] - b[k] for k in keys if k[0] == g]) for g in grippers}
    fam = defaultdict(list)
    for k in keys: fam[k[0].rsplit("_", 1)[0]].append(c[k] - b[k])
    n = {g: sum(1 for k in keys if k[0] == g) for g in grippers}
    boot = []
    for _ in range(2000):
        s = rng.choice(grippers, len(grippers))
        boot.append(sum(diff[g] * n[g] for g in s) / sum(n[g] for g in s))
    allm = np.mean([c[k] - b[k] for k in keys])
    print(t, "minus", base, f"all {allm:+.4f} [{np.percentile(boot,5):+.4f}, {np.percentile(boot,95):+.4f}]",
          {f: round(float(np.mean(v)), 4) for f, v in fam.items()}, "grippers up", sum(v > 0 for v in diff.values()), "/", len(diff))
