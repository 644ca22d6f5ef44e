cd /work/scratch/s27 && . /work/main/.venv/bin/activate && export PYTHONPATH=/work/main
G=revolute_2f_0030,revolute_2f_0031,revolute_2f_0032,revolute_2f_0033
for sh in 0.5 0.25; do
  if [ -d vrev_0.5/ground_truth ] && [ ! -d vrev_$sh ]; then mkdir -p vrev_$sh && cp -al vrev_0.5/ground_truth vrev_$sh/; fi
  python rev_share.py $sh -- --model /work/main/gxjax/weights/default --pred-samples 1000 --grippers $G --objects 6 \
    --out vrev_$sh --no-progress --sample-seeds 0 1 2 --threads 2
done
