#!/usr/bin/env bash
# the fine-tuning experiment (paper Fig. 7) with the current shipped model and the GPU-trained DTR seed 0
cd /work/scratch/s29 && . /work/main/.venv/bin/activate && export PYTHONPATH=/work/main
[ -f labels_robotiq/summary.json ] || python -m experiments.label --grippers 0 --real robotiq_2f85 --objects 48 --grasps 200 \
  --backend c --threads 2 --out labels_robotiq --no-progress
python -m experiments.finetune --gripper robotiq_2f85 --data labels_robotiq --pretrained /work/main/gxjax/weights/default \
  --single /work/scratch/s27/dtr_gpu/model_dtr0 --steps 600 --scratch-steps 3000 --eval-every 100 --preset small \
  --translation-schedule cosine --out ft29 --no-progress
