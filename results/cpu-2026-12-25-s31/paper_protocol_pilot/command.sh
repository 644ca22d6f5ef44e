#!/usr/bin/env bash
# Pilot of the paper's protocol (every generated grasp ranked; REFERENCE.md "Evaluation") against
# the README's top-100: the zero-shot test grippers x the first 2 held-out objects (the same pair
# keys as the full table's pairs), gxjax (shipped) against one DTR (seed 0, this session's H100
# run, exported), --no-experts; 100 then 1,000 kept of 1,000 samples, one ground truth.
# 01:57-02:20 UTC; ../dtr holds the EXPORT=1 tars of results/gpu-2026-12-25-s31/zero_shot_tf32
cd /work/scratch/s31/k1000 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/main
G=procedural:25:5,franka_panda,wsg_50,xarm_gripper,robotiq_2f85,robosuite_panda,robosuite_rethink,revolute_3f_0026,revolute_3f_0027
for k in 100 1000; do
  mkdir -p k$k
  [ -d k$k/ground_truth ] || { [ -d k100/ground_truth ] && cp -al k100/ground_truth k$k/; }
  python -m experiments.zero_shot --model /work/main/gxjax/weights/default --dtr ../dtr/dtr0 --dtr-gripper franka_panda \
    --grippers $G --objects 2 --gt-grasps 200 --pred-grasps $k --pred-samples 1000 --no-experts --backend c --threads 2 \
    --out k$k --no-progress --no-method-plots
done
