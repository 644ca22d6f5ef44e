#!/usr/bin/env bash
# the zero-shot table with all three DTR seeds under the coverage top-k; dtr_1/rtg_1 are zs28's
# seed-0 predictions with only their method tag renamed (same keys: a rerun draws the same grasps)
cd /work/scratch/s29 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/main
G=procedural:25:5,franka_panda,wsg_50,xarm_gripper,robotiq_2f85,robosuite_panda,robosuite_rethink,revolute_3f_0026,revolute_3f_0027
D=/work/scratch/s27/dtr_gpu
python -m experiments.zero_shot --model /work/main/gxjax/weights/default --dtr $D/model_dtr0 --dtr $D/model_dtr1 --dtr $D/model_dtr2 --grippers $G \
  --objects 10 --gt-grasps 200 --pred-grasps 100 --pred-samples 1000 --backend c --threads 2 --out zs29 --no-progress --no-method-plots
