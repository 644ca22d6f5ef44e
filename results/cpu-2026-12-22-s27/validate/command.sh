#!/usr/bin/env bash
# val20 (ground truth hard-linked from s26) for the shipped model and run_d27 step 3000, under the
# twenty-seventh session's default planner (per-family antipodal shares)
cd /work/scratch/s27 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/main
python -m experiments.validate --model /work/main/gxjax/weights/default --model run_d27@3000 --pred-samples 1000 \
  --grippers procedural:30:10,revolute_3f_0032,revolute_3f_0033,revolute_3f_0034,revolute_3f_0035 --objects 6 \
  --out val20 --no-progress --sample-seeds 0 1 2 --threads 2
