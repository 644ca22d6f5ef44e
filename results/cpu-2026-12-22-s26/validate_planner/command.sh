#!/usr/bin/env bash
# twenty-sixth session: the shipped model on val20 (rebuilt from scratch) with the official mixture
# (moe) and with the antipodal expert (moe_antipodal), sample seeds 0-2; the second folder shares the
# first one's ground truth (hard links)
G=procedural:30:10,revolute_3f_0032,revolute_3f_0033,revolute_3f_0034,revolute_3f_0035
v() { python -m experiments.validate --pred-samples 1000 --grippers $G --objects 6 --no-progress --sample-seeds 0 1 2 "$@"; }
v --model gxjax/weights/default --planner moe --out val20
mkdir -p val20ap && cp -al val20/ground_truth val20ap/
v --model gxjax/weights/default --planner moe_antipodal --out val20ap
# the paired difference, each pair's AUC averaged over the seeds (moe/ and moe_antipodal/ here hold
# the per-seed records): python paired.py moe_antipodal TAG moe TAG
python results/cpu-2026-12-22-s26/validate_planner/paired.py val20ap default_step3000_object1mm_sep20mm_samples1000 \
  val20 default_step3000_object1mm_sep20mm_samples1000
