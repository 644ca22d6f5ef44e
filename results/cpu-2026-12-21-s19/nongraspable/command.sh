# nineteenth session, 2-core build machine, beside one training job (3 min 21 s)
python -m experiments.nongraspable --model gxjax/weights/default \
  --real franka_panda,wsg_50,xarm_gripper,robotiq_2f85,robosuite_panda,robosuite_rethink \
  --simulate --threads 2 --out results/cpu-2026-12-21-s19/nongraspable   # --repeats 5 is the default
