#!/usr/bin/env bash
# One device-tool call that measures the pending GPU figures (issues 3 and 5), ~9.7 minutes:
#   run(command="bash tools/gpu_benchmarks.sh", carry=[".whl"], timeout_s=600)
# Each step has its own time limit, so one that hangs or runs long does not cost the others;
# everything lands under $OUT (the log, one JSON folder per benchmark).
set -o pipefail
source tools/device_env.sh || exit 1
OUT=${OUT:-out/gpu}
mkdir -p "$OUT"
log="$OUT/all.log"
step() {  # step SECONDS NAME COMMAND...
  local limit=$1 name=$2
  shift 2
  echo "== $name ($(date -u +%H:%M:%S), limit ${limit}s)" | tee -a "$log"
  timeout "$limit" "$@" 2>&1 | grep -v "^$\|warp" | tail -n 25 | tee -a "$log"
  echo "== $name: rc ${PIPESTATUS[0]}" | tee -a "$log"
}
step 20 devices bash -c 'nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv;
  python3 -c "import jax, mujoco; print(jax.__version__, jax.devices(), mujoco.__version__)"'
# issue 3: MJX labelling throughput with the shared-model rollout (fifth session before it: 175
# labelled grasps/s at 4096 on an H100), then where the step time goes
step 120 bench_label python3 -m experiments.bench_label --backends mjx --grippers 1 --objects 16 \
  --grasps 1024 --max-pieces 1 --batch-sizes 4096 --out "$OUT/bench_label"
step 75 profile_label python3 -m experiments.profile_label --max-pieces 1 --max-contacts 0 32 \
  --batch 4096 --out "$OUT/profile_label"
# issue 5: gxjax.sample latency (200 and 2000 grasps, MoE on and off; fifth session: 27-31 ms)
step 70 bench_sample python3 -m experiments.bench_sample --grasps 200 2000 --out "$OUT/bench_sample"
# issue 3: MJX vs C agreement on the GPU (C on the host's 16 cores); 240 s was too short for 330
step 300 agreement python3 -m experiments.bench_label --backends --grippers 3 --objects 6 \
  --agreement 330 --max-pieces 1 --batch-sizes 1024 --out "$OUT/agreement"
