#!/usr/bin/env bash
# DTR seed 1 (killed once dtr.json was written; its RTG not run). The paper-s protocol on the whole zero-shot test set: 1,000 kept of 1,000 samples per pair (every
# filtered candidate ranked), gxjax (shipped) against DTR seed 0 (this session's H100 run,
# exported) and its RTG, --no-experts; the ground truth of the GPU table (tools/gpu_zero_shot.sh
# EXPORT=1), and the 2-object pilot's prediction caches (the same pair keys) copied in first.
# 03:07-03:26 UTC; stopped once dtr.json was written (its RTG row not run); full_dtr1 started
# with hard links to full's ground truth and gxjax predictions, which it reused
cd /work/scratch/s31/k1000 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/main
G=procedural:25:5,franka_panda,wsg_50,xarm_gripper,robotiq_2f85,robosuite_panda,robosuite_rethink,revolute_3f_0026,revolute_3f_0027
python -m experiments.zero_shot --model /work/main/gxjax/weights/default --dtr ../dtr/dtr1 --dtr-gripper franka_panda \
  --grippers $G --objects 10 --gt-grasps 200 --pred-grasps 1000 --pred-samples 1000 --no-experts --backend c --threads 2 \
  --out full_dtr1 --no-progress --no-method-plots
