#!/usr/bin/env bash
# held-out procedural hands whose open-box centre depth lies outside the shipped model's training
# span (0.0455-0.1727 m; seeds 25-124 scanned, 21 of 300 outside): the shipped model as exported
# before `ship --fill-max-box-depth` (PLAIN: tags gxjax, gxjax_moe) and a copy of it with the first,
# two-sided rule, which also moved hands shallower than 0.0455 m back to it (DEPTH, model.json
# "depth_range": [0.0455, 0.1727]; tags *_depth, kept here as *_twosided; the rule was dropped
# for the one-sided max_box_depth). The PR2 (pole) and wsg_50 folders were run the same way with
# --grippers .../pr2_gripper and --grippers wsg_50
. /work/main/.venv/bin/activate
export PYTHONPATH=/work/main JAX_PLATFORMS=cpu
hands=parallel_2f_0059,parallel_2f_0124,parallel_2f_0070,revolute_2f_0065,revolute_2f_0079,revolute_3f_0046,revolute_3f_0090,revolute_3f_0035
common="--grippers $hands --objects 10 --gt-grasps 200 --pred-grasps 100 --backend c --threads 2 --out oor --no-progress"
python -m experiments.evaluate --model "$PLAIN" --pred-samples 1000 --tag gxjax $common
python -m experiments.evaluate --model "$DEPTH" --pred-samples 1000 --tag gxjax_depth $common
python -m experiments.evaluate --model "$PLAIN" --pred-samples 1000 --planner moe --tag gxjax_moe $common
python -m experiments.evaluate --model "$DEPTH" --pred-samples 1000 --planner moe --tag gxjax_moe_depth $common
