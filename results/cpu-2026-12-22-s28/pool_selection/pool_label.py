"""Label the whole filtered candidate pool of gxjax.sample (default planner, 1,000 samples, object
filter 1 mm, no spread) on validation pairs, with the validation's keys (sample seed 0), so that
selection rules can be scored offline.  python pool_label.py OUT GT_OUT GRIPPERS"""
import sys
from pathlib import Path
import numpy as np
import gxjax, mjx_label
from experiments import evaluate as ev
from experiments.validate import REPORTED_TEST_OBJECTS

out, gt_out, spec = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3]
out.mkdir(parents=True, exist_ok=True)
model = gxjax.load()
grippers = ev.parse_grippers(spec)
objects = ev.test_objects(6, "procedural", skip=REPORTED_TEST_OBJECTS)
positives = ev.ground_truth(gt_out, grippers, objects, 200, 0, "c", 2, False)
for gi, g in enumerate(grippers):
    for oi, obj in enumerate(objects):
        path = out / f"g{gi:04d}_{g.name}_o{oi:05d}.npz"
        if path.exists():
            continue
        cloud = ev.view_cloud(obj, "full", 0, oi)[0]
        s = gxjax.sample(model, cloud, g, ev._pair_key(0, gi, oi), num_grasps=1000, topk=5000, min_separation=0.0,
                         object_margin=0.001)
        poses = np.asarray(s.poses, np.float64)
        lab = mjx_label.label_batch(g, [obj], [poses], "c", threads=2)[0]
        np.savez(path, poses=poses, scores=np.asarray(s.scores, np.float64), expert=np.asarray(s.expert),
                 success=np.asarray(lab.success, bool), gt=positives.get((gi, oi), np.zeros((0, 4, 4))),
                 family=g.family, symmetric=ev.is_symmetric(g))
        print(g.name, obj.name, len(poses), float(np.mean(lab.success)), flush=True)
