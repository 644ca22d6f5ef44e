#!/usr/bin/env bash
# the five-finger Inspire hand, zero-shot, with the shipped model under gxjax.sample's defaults
# (1,000 samples, moe_antipodal, object filter, coverage top-k) and the two baselines
cd /work/scratch/s30/ood && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/main JAX_PLATFORMS=cpu
common="--grippers inspire_right_hand --objects 10 --gt-grasps 200 --pred-grasps 100 --backend c --threads 2 --out inspire --no-progress"
python -m experiments.evaluate --model /work/main/gxjax/weights/default --pred-samples 1000 --tag gxjax $common
python -m experiments.evaluate --model /work/main/gxjax/weights/default --pred-samples 1000 --planner moe --tag gxjax_moe $common
python -m experiments.evaluate --model obb $common --tag obb
python -m experiments.evaluate --model antipodal $common --tag antipodal
