#!/usr/bin/env bash
# twenty-sixth session: a DTR baseline by run_dtr17's recipe (seed 0; the earlier three runs were lost
# with the scratch disk), then the zero-shot table with the new default planner (moe_antipodal, for
# gxjax and DTR alike) on the first 5 of the 10 test objects
python -m experiments.label --grippers 0 --real franka_panda --objects 48 --grasps 200 --backend c --threads 2 \
  --out labels_dtr --no-progress
python -m experiments.train --preset small --data labels_dtr --workdir run_dtr26 --translation-schedule cosine \
  --steps 2000 --checkpoint-every 500 --keep 4 --no-progress
G=procedural:25:5,franka_panda,wsg_50,xarm_gripper,robotiq_2f85,robosuite_panda,robosuite_rethink,revolute_3f_0026,revolute_3f_0027
python -m experiments.zero_shot --model gxjax/weights/default --dtr run_dtr26 --planner moe_antipodal \
  --grippers $G --objects 5 --gt-grasps 200 --pred-grasps 100 --pred-samples 1000 --backend c --threads 2 \
  --out zs_ap --no-progress --no-method-plots
