#!/usr/bin/env bash
# the shipped model (twenty-fifth session, exported as d25_3000) on the zero-shot test set, full
# pipeline, sample seeds 0 and 1, into zs25; ground truth and baseline caches hard-linked from zs24
# (the twenty-second session's)
cd /work/scratch/s17 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/main
G=procedural:25:5,franka_panda,wsg_50,xarm_gripper,robotiq_2f85,robosuite_panda,robosuite_rethink,revolute_3f_0026,revolute_3f_0027
for s in 0 1; do
python -m experiments.zero_shot --model /work/scratch/s25/models/d25_3000 --dtr run_dtr17 --dtr run_dtr18s1 --dtr run_dtr18s2 --sample-seed $s --grippers $G \
  --objects 10 --gt-grasps 200 --pred-grasps 100 --pred-samples 1000 --backend c --threads 2 --out zs25 --no-progress --no-method-plots
done
