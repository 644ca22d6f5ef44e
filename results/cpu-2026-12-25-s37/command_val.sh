#!/usr/bin/env bash
# the two deeper hands of the validation pool procedural:30:20 (parallel_2f_0037 0.181 m,
# revolute_3f_0032 0.189 m) on the test objects, the shipped model without (a copy of the export
# with max_box_depth null: PLAIN) and with its deepest training box
. /work/main/.venv/bin/activate
export PYTHONPATH=/work/main JAX_PLATFORMS=cpu
run() { python -m experiments.evaluate --pred-samples 1000 --objects 10 --gt-grasps 200 --pred-grasps 100 \
  --backend c --threads 2 --no-progress --grippers parallel_2f_0037,revolute_3f_0032 --out val2 "$@"; }
run --model "$PLAIN" --tag gxjax
run --model /work/main/gxjax/weights/default --tag gxjax_deep
run --model "$PLAIN" --planner moe --tag gxjax_moe
run --model /work/main/gxjax/weights/default --planner moe --tag gxjax_moe_deep
