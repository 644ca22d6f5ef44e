#!/usr/bin/env bash
# One device-tool call (~4 minutes): training steps per second of the small preset at FPS loop
# unroll 1 and 8 (gxjax.encoders.FPS_UNROLL_ACCELERATOR, the accelerator's default since the
# twenty-third session) on the same machine and data, in the order 8, 1, 8 so that a drift of the
# machine shows. Each run trains STEPS steps from scratch; the figure is the run's own
# steps_per_second (compile and evaluation excluded).
#   run(command="bash tools/gpu_train_speed.sh", carry=[".devsite"], timeout_s=400)
# Results under $OUT: speed_u<unroll>_<n>.json (each run's summary) and all.log.
set -o pipefail
# LOCAL=1: a smoke run on the build machine, e.g. GRIPPERS=2 OBJECTS=2 GRASPS=8 PRESET=ci STEPS=4
source tools/device_start.sh gpu_train_speed || exit 1
step 20 devices nvidia-smi --query-gpu=name,memory.total --format=csv
data=/tmp/labels_speed
step "${LABEL_S:-90}" label python3 -m experiments.label --grippers "${GRIPPERS:-25}" --objects "${OBJECTS:-10}" \
  --grasps "${GRASPS:-32}" --backend c --threads "${THREADS:-12}" --sample-workers "${SAMPLERS:-4}" \
  --out "$data" --no-progress
n=0
for unroll in 8 1 8; do
  n=$((n + 1))
  rm -rf "/tmp/run_speed_$n"
  step "${TRAIN_S:-90}" "train_u${unroll}_$n" python3 -c "
import sys
import gxjax._src.encoders as encoders
encoders.FPS_UNROLL_ACCELERATOR = int(sys.argv[1])
from experiments import train
train.main(sys.argv[2:])
" "$unroll" --preset "${PRESET:-small}" --data "$data" --workdir "/tmp/run_speed_$n" --steps "${STEPS:-3000}" \
    --no-progress --data-workers "${DATA_WORKERS:-8}"
  cp "/tmp/run_speed_$n/summary.json" "$OUT/speed_u${unroll}_$n.json" 2>/dev/null
done
