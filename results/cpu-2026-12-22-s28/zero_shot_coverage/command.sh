#!/usr/bin/env bash
# the shipped model on the full zero-shot test set under the default planner and the coverage top-k,
# DTR = the GPU-trained seed 0 (the three seeds agreed within 0.008 under the spread), into zs28
cd /work/scratch/s28 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/main
G=procedural:25:5,franka_panda,wsg_50,xarm_gripper,robotiq_2f85,robosuite_panda,robosuite_rethink,revolute_3f_0026,revolute_3f_0027
python -m experiments.zero_shot --model /work/main/gxjax/weights/default --dtr /work/scratch/s27/dtr_gpu/model_dtr0 --grippers $G \
  --objects 10 --gt-grasps 200 --pred-grasps 100 --pred-samples 1000 --backend c --threads 2 --out zs28 --no-progress --no-method-plots
