#!/usr/bin/env bash
# twenty-second session, 2-core build machine (its fast phase), ~5 min of gxjax predictions;
# ground truth and baseline caches hard-linked from the twenty-first session's zs21 folder
# (/work/scratch/s17/zs21), the gxjax caches made fresh for the new default model
# run as: command.sh --dtr run_dtr17 --dtr run_dtr18s1 --dtr run_dtr18s2 [--sample-seed 1]
G=procedural:25:5,franka_panda,wsg_50,xarm_gripper,robotiq_2f85,robosuite_panda,robosuite_rethink,revolute_3f_0026,revolute_3f_0027
python -m experiments.zero_shot --model gxjax/weights/default "$@" --grippers $G \
  --objects 10 --gt-grasps 200 --pred-grasps 100 --pred-samples 1000 --backend c --threads 2 --out zs22d --no-progress --no-method-plots
# plain pipeline: the same with --no-object-filter --min-separation 0 --out zs22dplain
