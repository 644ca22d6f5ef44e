#!/usr/bin/env bash
# the shipped model on the full zero-shot test set (13 hands, 10 objects) under the default planner
# (moe_antipodal, twenty-seventh session's expert), DTR = the three GPU-trained seeds, into zs27
cd /work/scratch/s27 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/main
G=procedural:25:5,franka_panda,wsg_50,xarm_gripper,robotiq_2f85,robosuite_panda,robosuite_rethink,revolute_3f_0026,revolute_3f_0027
python -m experiments.zero_shot --model ${MODEL:-/work/main/gxjax/weights/default} --dtr dtr_gpu/model_dtr0 --dtr dtr_gpu/model_dtr1 --dtr dtr_gpu/model_dtr2 --sample-seed ${SEED:-0} --grippers $G \
  --objects 10 --gt-grasps 200 --pred-grasps 100 --pred-samples 1000 --backend c --threads 2 --out ${OUT:-zs27} --no-progress --no-method-plots
