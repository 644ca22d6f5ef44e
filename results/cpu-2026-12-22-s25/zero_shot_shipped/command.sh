#!/usr/bin/env bash
# $1 (a model export) on the zero-shot test set, full pipeline, sample seed $2 into zs25 / zs25s1;
# ground truth and baseline caches hard-linked from zs24 (the twenty-second session's)
cd /work/scratch/s17 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/main
G=procedural:25:5,franka_panda,wsg_50,xarm_gripper,robotiq_2f85,robosuite_panda,robosuite_rethink,revolute_3f_0026,revolute_3f_0027
out=zs25
python -m experiments.zero_shot --model "$1" --dtr run_dtr17 --dtr run_dtr18s1 --dtr run_dtr18s2 --sample-seed $2 --grippers $G \
  --objects 10 --gt-grasps 200 --pred-grasps 100 --pred-samples 1000 --backend c --threads ${3:-2} --out $out --no-progress --no-method-plots
