#!/usr/bin/env bash
# the from-scratch GPU model (twenty-third session) on the zero-shot test set, full pipeline;
# ground truth and baseline caches hard-linked from zs22d
cd /work/scratch/s17 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/main
G=procedural:25:5,franka_panda,wsg_50,xarm_gripper,robotiq_2f85,robosuite_panda,robosuite_rethink,revolute_3f_0026,revolute_3f_0027
python -m experiments.zero_shot --model /work/scratch/s22/gpu/model_scratch23 "$@" --grippers $G \
  --objects 10 --gt-grasps 200 --pred-grasps 100 --pred-samples 1000 --backend c --threads 2 --out zs23s --no-progress --no-method-plots
