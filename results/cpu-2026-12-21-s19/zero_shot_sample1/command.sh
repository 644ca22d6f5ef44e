#!/usr/bin/env bash
# nineteenth session, 2-core build machine (10:47-11:20 UTC, partly beside validation runs):
# the eighteenth session's zero-shot table redrawn at sample seed 1 on the same ground truth
# (a copy of its output folder, so nothing was relabelled)
G=procedural:25:5,franka_panda,wsg_50,xarm_gripper,robotiq_2f85,robosuite_panda,robosuite_rethink,revolute_3f_0026,revolute_3f_0027
python -m experiments.zero_shot --model gxjax/weights/default --dtr run_dtr17 --dtr run_dtr18s1 --dtr run_dtr18s2 \
  --sample-seed 1 --grippers $G --objects 10 --gt-grasps 200 --pred-grasps 100 --pred-samples 400 --backend c \
  --threads 2 --out zs19 --no-progress --no-method-plots
