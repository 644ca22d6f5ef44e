#!/usr/bin/env bash
# One device-tool call (~9.5 minutes) that labels training data on the GPU host's cores and trains
# the small preset on it, then exports the model:
#   bash tools/pack_device_site.sh   # once, on the build machine
#   run(command="bash tools/gpu_train.sh", carry=[".devsite"], timeout_s=600)
# (procedural objects need no CoACD: their pieces are the generator's convex parts)
# Labels come from the C backend on the host's 16 cores with candidate sampling in 4 worker
# processes: the fifth session measured MJX on the H100 at ~180 labelled grasps/s, and C runs
# 33-53 rollouts/s per core on the 2-core build machines, so the host's CPUs should out-label its
# GPU for this protocol (measured by tools/gpu_benchmarks.sh's label_c step). Each step has its
# own time limit; a cut-off labelling run leaves its finished shards, and training uses whatever
# is there. Results under $OUT: the exported model (model/), the label summary, training metrics.
set -o pipefail
# LOCAL=1: a smoke run on the build machine (its own venv, no device packages)
[ -n "${LOCAL:-}" ] || source tools/device_env.sh || exit 1
OUT=${OUT:-out/gpu_train}
mkdir -p "$OUT"
source tools/device_steps.sh
step 20 devices bash -c 'nvidia-smi --query-gpu=name,memory.total --format=csv; nproc'
# 25 procedural grippers (10/10/5) x 48 procedural objects x 200 candidates = 240k labelled grasps
# (sizes overridable for a smoke run on the build machine: GRIPPERS=3 OBJECTS=4 GRASPS=20 PRESET=ci)
step 270 label python3 -m experiments.label --grippers "${GRIPPERS:-25}" --objects "${OBJECTS:-48}" \
  --grasps "${GRASPS:-200}" --backend c --threads "${THREADS:-12}" --sample-workers "${SAMPLERS:-4}" \
  --out /tmp/labels_train
cp /tmp/labels_train/summary.json "$OUT/label_summary.json" 2>/dev/null
step 270 train python3 -m experiments.train --preset "${PRESET:-small}" --data /tmp/labels_train \
  --workdir /tmp/run_small --no-progress --data-workers "${DATA_WORKERS:-8}"
cp /tmp/run_small/metrics.jsonl /tmp/run_small/config.json "$OUT/" 2>/dev/null
step 40 ship python3 -m experiments.ship --workdir /tmp/run_small --out "$OUT/model" \
  --note "tools/gpu_train.sh: small preset on one GPU, C-labelled procedural data (gx-5)"
