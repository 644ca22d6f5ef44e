#!/usr/bin/env bash
# gxjax (shipped) on the zero-shot test set on the build machine's CPU, sample seeds 0 and 1,
# against the ground truth labelled on the GPU host this session (tools/gpu_zero_shot.sh EXPORT=1;
# results/gpu-2026-12-25-s31/zero_shot_tf32), extracted into the run folder; 01:33-01:52 UTC
cd /work/scratch/s31/cpu_eval && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/main
G=procedural:25:5,franka_panda,wsg_50,xarm_gripper,robotiq_2f85,robosuite_panda,robosuite_rethink,revolute_3f_0026,revolute_3f_0027
for s in 0 1; do
python -m experiments.evaluate --model /work/main/gxjax/weights/default --grippers $G --objects 10 --gt-grasps 200 \
  --pred-grasps 100 --pred-samples 1000 --backend c --threads 2 --out . --sample-seed $s --no-progress
done
