"""Coverage of the ground-truth positives (2 cm, base origins) by the whole candidate pool of
gxjax.sample against its spread top-100, per validation pair: is coverage lost in generation or in
selection?  python pool_coverage.py GT_DIR GRIPPER [GRIPPER ...]"""
import sys, glob
import numpy as np
import gxjax
from experiments import evaluate

gt_dir, names = sys.argv[1], sys.argv[2:]
model = gxjax.load()
for name in names:
    (gripper,) = evaluate.parse_grippers(name)
    (f,) = glob.glob(f"{gt_dir}/g*_{name}_o*.npz")
    z = np.load(f)
    rows = []
    for oi in range(len(z["object_names"])):
        pts = z["surface_points"][oi]
        sel = (z["object_index"] == oi) & z["success"]
        pos = z["poses"][sel][:, :3, 3]
        if len(pos) == 0:
            continue
        pool = gxjax.sample(model, pts, gripper, key=oi, num_grasps=1000, topk=5000, min_separation=0.0)
        top = gxjax.sample(model, pts, gripper, key=oi, num_grasps=1000, topk=100)
        def cov(p, k=None):
            p = p[:k] if k else p
            d = np.linalg.norm(pos[:, None] - p[None, :, :3, 3], axis=-1)
            return float(np.mean(d.min(axis=1) <= 0.02))
        rows.append((len(pos), len(pool.poses), cov(pool.poses), cov(pool.poses, 300), cov(top.poses)))
    r = np.array(rows)
    print(f"{name}: positives {r[:,0].mean():.0f}, pool {r[:,1].mean():.0f} kept candidates; coverage: whole pool "
          f"{r[:,2].mean():.3f}, pool top-300 by score {r[:,3].mean():.3f}, spread top-100 {r[:,4].mean():.3f}", flush=True)
