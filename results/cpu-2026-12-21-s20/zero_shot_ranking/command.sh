#!/usr/bin/env bash
# The eighteenth/nineteenth sessions' zero-shot runs recomputed from their prediction caches (nothing
# resimulated) after evaluate gained score_auroc and auc_outcome_ranked (twentieth session), in a copy of
# results/cpu-2026-12-21-s18/zero_shot's output folder; sample seeds 0 and 1:
G=procedural:25:5,franka_panda,wsg_50,xarm_gripper,robotiq_2f85,robosuite_panda,robosuite_rethink,revolute_3f_0026,revolute_3f_0027
for s in 0 1; do
  python -m experiments.zero_shot --model gxjax/weights/default --dtr run_dtr17 --dtr run_dtr18s1 --dtr run_dtr18s2 \
    --grippers $G --objects 10 --gt-grasps 200 --pred-grasps 100 --pred-samples 400 --backend c --threads 2 \
    --out zs19 --no-progress --no-method-plots --sample-seed $s
done
