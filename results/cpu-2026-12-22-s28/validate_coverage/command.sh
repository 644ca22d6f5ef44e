cd /work/scratch/s28 && . /work/main/.venv/bin/activate && export PYTHONPATH=/work/main
python -m experiments.validate --model /work/main/gxjax/weights/default --pred-samples 1000 \
  --grippers procedural:30:10,revolute_3f_0032,revolute_3f_0033,revolute_3f_0034,revolute_3f_0035 --objects 6 \
  --out vcov --no-progress --sample-seeds 0 1 2 --threads 2
