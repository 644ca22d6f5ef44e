cd /work/scratch/s27 && . /work/main/.venv/bin/activate && export PYTHONPATH=/work/main
G=revolute_3f_0030,revolute_3f_0031,revolute_3f_0032,revolute_3f_0033,revolute_3f_0034,revolute_3f_0035
for r in ${RANGES:-"-0.5 0.5" "0.0 0.5"}; do
  t=v3f_$(echo $r | tr ' ' '_')
  if [ -d v3f_-0.5_0.5/ground_truth ] && [ ! -d $t ]; then mkdir -p $t && cp -al v3f_-0.5_0.5/ground_truth $t/; fi
  python thumb_depth.py $r -- --model /work/main/gxjax/weights/default --pred-samples 1000 --grippers $G --objects 6 \
    --out $t --no-progress --sample-seeds 0 1 2 --threads 2
done
