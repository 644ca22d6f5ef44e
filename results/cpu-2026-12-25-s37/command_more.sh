#!/usr/bin/env bash
# the other ten held-out procedural hands deeper than the shipped model's deepest training box
# (0.1727 m) among seeds 25-124 of each family, on the test objects: the shipped model without (a
# copy of the export with max_box_depth null: PLAIN) and with it
. /work/main/.venv/bin/activate
export PYTHONPATH=/work/main JAX_PLATFORMS=cpu
hands=parallel_2f_0055,revolute_2f_0044,revolute_3f_0053,revolute_3f_0072,revolute_3f_0097,revolute_3f_0099,revolute_3f_0100,revolute_3f_0102,revolute_3f_0121,revolute_3f_0123
run() { python -m experiments.evaluate --pred-samples 1000 --objects 10 --gt-grasps 200 --pred-grasps 100 \
  --backend c --threads 2 --no-progress --grippers $hands --out more "$@"; }
run --model "$PLAIN" --tag gxjax
run --model /work/main/gxjax/weights/default --tag gxjax_deep
run --model "$PLAIN" --planner moe --tag gxjax_moe
run --model /work/main/gxjax/weights/default --planner moe --tag gxjax_moe_deep
