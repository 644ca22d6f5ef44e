#!/usr/bin/env bash
cd /work/scratch/s17 && . /work/main/.venv/bin/activate
export PYTHONPATH=/work/main
for n in "$@"; do
python -m experiments.validate --model /work/main/gxjax/weights/default --pred-samples $n \
  --grippers procedural:30:10,revolute_3f_0032,revolute_3f_0033,revolute_3f_0034,revolute_3f_0035 \
  --objects 6 --out val20 --no-progress --sample-seeds 0 1 2
cp val20/validation_sample0-1-2.md /work/scratch/s21/validation_samples$n.md
cp val20/validation_sample0-1-2.json /work/scratch/s21/validation_samples$n.json
done
# #!/usr/bin/env bash
# cd /work/scratch/s17 && . /work/main/.venv/bin/activate
# export PYTHONPATH=/work/main
# python -m experiments.validate --model /work/main/gxjax/weights/default --pred-samples 1000 --min-separation 0.02 0.03 \
#   --grippers procedural:30:10,revolute_3f_0032,revolute_3f_0033,revolute_3f_0034,revolute_3f_0035 \
#   --objects 6 --out val20 --no-progress --sample-seeds 0 1 2
# cp val20/validation_sample0-1-2.md /work/scratch/s21/validation_sep.md
# cp val20/validation_sample0-1-2.json /work/scratch/s21/validation_sep.json
