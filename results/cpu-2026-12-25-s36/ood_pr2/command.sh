#!/usr/bin/env bash
# pybullet's PR2 gripper (imported through the gripper-folder path after the cylinder fix; its
# config in procgrip --inspect's terms is in BUILD_NOTES), zero-shot, with the shipped model under
# gxjax.sample's defaults and the two baselines; the five-finger hands' command otherwise
cd /work/scratch/s36/ood && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/main JAX_PLATFORMS=cpu
common="--grippers /work/scratch/s36/hands/pr2_gripper --objects 10 --gt-grasps 200 --pred-grasps 100 --backend c --threads 2 --out pr2 --no-progress"
python -m experiments.evaluate --model /work/main/gxjax/weights/default --pred-samples 1000 --tag gxjax $common
python -m experiments.evaluate --model /work/main/gxjax/weights/default --pred-samples 1000 --planner moe --tag gxjax_moe $common
python -m experiments.evaluate --model obb $common --tag obb
python -m experiments.evaluate --model antipodal $common --tag antipodal
# and the same with --grippers .../pr2_gripper_palm --out pr2_palm (command_palm.sh); the hand
# folders come from make_hands.py
