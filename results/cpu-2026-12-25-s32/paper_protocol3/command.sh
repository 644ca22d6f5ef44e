#!/usr/bin/env bash
# The paper's protocol on the whole zero-shot test set (1,000 kept of 1,000 samples per pair,
# --no-experts) with DTR seeds 0-2 (the thirty-first session's H100 runs, exported to
# /work/scratch/s31/dtr/) and RTG, in /work/scratch/s31/k1000/full3, whose ground truth and gxjax
# predictions are hard links to the thirty-first session's (results/cpu-2026-12-25-s31/paper_protocol/).
# 1. 04:02-04:52 UTC: the three-run command below; it labelled dtr_1 again (its caches named the
#    old tag, the reason for evaluate's adopt, BUILD_NOTES.md) and rtg_1, then took dtr_2 from
#    full_dtr1's caches retagged by /work/scratch/s32/retag.py (identical content; checked), and
#    was stopped there.
# 2. 04:52-05:39: DTR seed 2 alone (tags dtr / rtg) into the same folder, with the adopting evaluate.
# 3. 05:48-06:14: the three-run command again: every method reused its caches or adopted them
#    (dtr_3 / rtg_3 from step 2's dtr / rtg, 130 of 130 pairs each) but rtg_2, labelled
#    (1,539 s); it wrote zero_shot.json / .md (DTR and RTG as means of the three seeds).
# Kept here: zero_shot.*, the runs' records not in ../../cpu-2026-12-25-s31/paper_protocol/
# (dtr_seed2 = dtr_3, rtg_seed0-2 = rtg_1-3).
cd /work/scratch/s31/k1000 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/main
G=procedural:25:5,franka_panda,wsg_50,xarm_gripper,robotiq_2f85,robosuite_panda,robosuite_rethink,revolute_3f_0026,revolute_3f_0027
COMMON="--model /work/main/gxjax/weights/default --dtr-gripper franka_panda --grippers $G --objects 10 --gt-grasps 200
  --pred-grasps 1000 --pred-samples 1000 --no-experts --backend c --threads 2 --out full3 --no-progress --no-method-plots"
python -m experiments.zero_shot --dtr ../dtr/dtr0 --dtr ../dtr/dtr1 --dtr ../dtr/dtr2 $COMMON  # 1., 3.
python -m experiments.zero_shot --dtr ../dtr/dtr2 $COMMON                                     # 2.
