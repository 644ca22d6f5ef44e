#!/usr/bin/env bash
# the zero-shot table with DTR as a mean over seed runs (eighteenth session)
cd /work/scratch/s17 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/main
G=procedural:25:5,franka_panda,wsg_50,xarm_gripper,robotiq_2f85,robosuite_panda,robosuite_rethink,revolute_3f_0026,revolute_3f_0027
python -m experiments.zero_shot --model /work/main/gxjax/weights/default "$@" --grippers $G \
  --objects 10 --gt-grasps 200 --pred-grasps 100 --pred-samples 1000 --backend c --threads 2 --out zs21plain --no-object-filter --min-separation 0 --no-progress --no-method-plots
