#!/usr/bin/env bash
# Second device call of a session (after tools/gpu_benchmarks.sh): MJX labelling with float32
# matmuls at full precision (XLA's GPU default rounds f32 dots to TF32), its step profile, and a
# smaller MJX-vs-C agreement. Results under $OUT.
set -o pipefail
source tools/device_env.sh || exit 1
OUT=${OUT:-out/gpu2}
mkdir -p "$OUT"
log="$OUT/all.log"
step() {  # step SECONDS NAME COMMAND...
  local limit=$1 name=$2
  shift 2
  echo "== $name ($(date -u +%H:%M:%S), limit ${limit}s)" | tee -a "$log"
  timeout "$limit" "$@" 2>&1 | grep -v "^$\|warp" | tail -n 30 | tee -a "$log"
  echo "== $name: rc ${PIPESTATUS[0]}" | tee -a "$log"
}
export JAX_DEFAULT_MATMUL_PRECISION=highest
step 150 bench_label_highest python3 -m experiments.bench_label --backends mjx --grippers 1 --objects 16 \
  --grasps 1024 --max-pieces 1 --batch-sizes 4096 --out "$OUT/bench_label_highest"
step 170 profile_label python3 -m experiments.profile_label --max-pieces 1 --max-contacts 0 \
  --batch 4096 --out "$OUT/profile_label"
step 240 agreement python3 -m experiments.bench_label --backends --grippers 3 --objects 6 \
  --agreement 330 --max-pieces 1 --batch-sizes 1024 --out "$OUT/agreement"
