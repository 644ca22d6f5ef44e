#!/usr/bin/env bash
# the shipped model after `ship --fill-max-box-depth` (0.1727 m) on hands deeper than that, against
# the same model without it (the tags without _deep, run before the fill from a copy of the export):
# the eight held-out procedural hands outside the training hands' depths (oor/: six deeper than
# 0.1727 m, two shallower than the shallowest 0.0455 m, which the rule leaves alone), the PR2 gripper
# with its base at the end of its pole (pr2/, 0.292 m) and wsg_50 (0.187 m, wsg/); each folder's
# ground truth (not kept here) is the one its "without" run labelled
. /work/main/.venv/bin/activate
export PYTHONPATH=/work/main JAX_PLATFORMS=cpu
M=/work/main/gxjax/weights/default
run() { python -m experiments.evaluate --model $M --pred-samples 1000 --objects 10 --gt-grasps 200 --pred-grasps 100 \
  --backend c --threads 2 --no-progress "$@"; }
hands=parallel_2f_0059,parallel_2f_0124,parallel_2f_0070,revolute_2f_0065,revolute_2f_0079,revolute_3f_0046,revolute_3f_0090,revolute_3f_0035
for planner in default moe; do
  p=(); t=gxjax_deep; [ $planner = moe ] && p=(--planner moe) && t=gxjax_moe_deep
  run --grippers /work/scratch/s36/hands/pr2_gripper --out pr2 --tag $t "${p[@]}"
  run --grippers wsg_50 --out wsg --tag $t "${p[@]}"
  run --grippers $hands --out oor --tag $t "${p[@]}"
done
