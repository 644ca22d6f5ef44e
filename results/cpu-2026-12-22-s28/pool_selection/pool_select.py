"""Score top-100 selection rules offline on labelled pools (pool_label.py): mAUC per family.
python pool_select.py POOL_DIR"""
import sys, glob
import numpy as np
from gxjax._src import metrics
from experiments.evaluate import COVERAGE_RADIUS

K = 100


def spread(pos, s, r, k=K):
    order = np.argsort(-s, kind="stable")
    kept, skipped = [], []
    for i in order:
        if len(kept) < k and all(np.linalg.norm(pos[i] - pos[j]) >= r for j in kept):
            kept.append(i)
        else:
            skipped.append(i)
    return kept + skipped[: k - len(kept)]


def coverage_greedy(pos, s, alpha, r=0.02, k=K, temp=1.0, top=None):
    """pick maximizing p_j^alpha * (p-weighted pool mass within r of j not yet covered)"""
    p = np.clip(s, 1e-6, 1.0)  # gxjax.sample's scores are the discriminator's probabilities
    idx = np.argsort(-s, kind="stable")[:top] if top else np.arange(len(s))
    P, pp = pos[idx], p[idx]
    A = np.linalg.norm(P[:, None] - P[None], axis=-1) <= r
    unc = np.ones(len(idx), bool)
    chosen = []
    avail = np.ones(len(idx), bool)
    for _ in range(min(k, len(idx))):
        gain = A.astype(float) @ (pp * unc)
        val = np.where(avail, pp ** alpha * (gain + 1e-9), -1.0)
        j = int(np.argmax(val))
        chosen.append(j); avail[j] = False
        unc &= ~A[j]
    return list(idx[chosen])


SCORES = None


def auc(poses, success, gt, sym, sel, by_score=False):
    sel = np.asarray(sel, int)
    if len(gt) == 0:
        return None
    sc = SCORES[sel] if by_score else -np.arange(len(sel), dtype=float)
    return metrics.precision_coverage(poses[sel], sc, success[sel], gt, radius=COVERAGE_RADIUS, symmetric=sym)["auc"]


rules = {
    "plain": lambda pos, s: list(np.argsort(-s, kind="stable")[:K]),
    "spread 2cm": lambda pos, s: spread(pos, s, 0.02),
}
rules["cover a=4 sorted top1024"] = lambda pos, s: coverage_greedy(pos, s, 4.0, top=1024)
res = {name: {} for name in rules}
pairs = {}
for f in sorted(glob.glob(sys.argv[1] + "/*.npz")):
    z = np.load(f)
    poses, s, succ, gt, fam, sym = z["poses"], z["scores"], z["success"], z["gt"], str(z["family"]), bool(z["symmetric"])
    if len(gt) == 0 or len(poses) == 0:
        continue
    pos = poses[:, :3, 3]
    gname = f.split("/")[-1].split("_o")[0]
    SCORES = s
    for name, rule in rules.items():
        res[name].setdefault(fam, []).append(auc(poses, succ, gt, sym, rule(pos, s), by_score="sorted" in name))
        pairs.setdefault(name, []).append({"gripper": gname, "object": f, "auc": res[name][fam][-1]})
for name, d in res.items():
    cats = {k: np.mean(v) for k, v in d.items()}
    allv = np.mean([x for v in d.values() for x in v])
    print(f"{name:22s}", " ".join(f"{k[:8]} {v:.3f}" for k, v in sorted(cats.items())), f"all {allv:.3f}", f"n={sum(len(v) for v in d.values())}")

from experiments.validate import paired_difference
for name in rules:
    if name != "spread 2cm":
        d = paired_difference(pairs[name], pairs["spread 2cm"], 0)
        print(f"{name:22s} minus spread 2cm {d['mean']:+.3f} [{d['low']:+.3f}, {d['high']:+.3f}]")
