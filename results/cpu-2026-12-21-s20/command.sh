#!/usr/bin/env bash
# Twentieth session's validation runs (in /work/scratch/s17; val20 = val17's 10 hands plus four more
# three-finger validation hands, the same 6 objects; val17's ground truth and shipped-model caches copied in):
v() { python -m experiments.validate "$@" --pred-samples 400 \
  --grippers procedural:30:10,revolute_3f_0032,revolute_3f_0033,revolute_3f_0034,revolute_3f_0035 \
  --objects 6 --out val20 --no-progress --sample-seeds 0 1 2; }
v --model run_d17b@500 --model run_d20@500 --model run_d20@1500            # validate_d20/
v --model run_d17b@500 --model run_g18@1500 --model run_g19c_bak1500@1500  # validate_gen/
v --model run_d17b@500 --model run_d21@500 --model run_d21@1500            # validate_d21/
