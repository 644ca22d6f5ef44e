cd /work/scratch/s27 && . /work/main/.venv/bin/activate && export PYTHONPATH=/work/main
G=revolute_3f_0030,revolute_3f_0031,revolute_3f_0032,revolute_3f_0033,revolute_3f_0034,revolute_3f_0035
t=v3f_0.2_0.7; mkdir -p $t && cp -al v3f_-0.5_0.5/ground_truth $t/
python thumb_depth.py 0.2 0.7 -- --model /work/main/gxjax/weights/default --pred-samples 1000 --grippers $G --objects 6 \
  --out $t --no-progress --sample-seeds 0 1 2 --threads 2
