#!/usr/bin/env bash
# ANTIPODAL_SHARE 1.0 on val20 (the same ground truth), a separate folder: the cache identity does
# not name the share
cd /work/scratch/s26 && . /work/main/.venv/bin/activate && export PYTHONPATH=/work/main
mkdir -p val20ap1 && cp -al val20/ground_truth val20ap1/
python - <<'PY'
import gxjax._src.sample as s
s.ANTIPODAL_SHARE = 1.0
from experiments import validate
validate.main(["--model", "/work/main/gxjax/weights/default", "--planner", "moe_antipodal", "--pred-samples", "1000",
               "--grippers", "procedural:30:10,revolute_3f_0032,revolute_3f_0033,revolute_3f_0034,revolute_3f_0035",
               "--objects", "6", "--out", "val20ap1", "--no-progress", "--sample-seeds", "0", "1", "2"])
PY
date
