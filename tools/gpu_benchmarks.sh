#!/usr/bin/env bash
# One device-tool call that measures the pending GPU figures (issues 3, 4 and 5), ~9.5 minutes:
#   run(command="bash tools/gpu_benchmarks.sh", carry=[".devsite"], timeout_s=600)  # tools/pack_device_site.sh
# Each step has its own time limit, so one that hangs or runs long does not cost the others;
# everything lands under $OUT (the log, one JSON folder per benchmark).
set -o pipefail
source tools/device_start.sh gpu || exit 1
step 20 devices bash -c 'nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv;
  python3 -c "import jax, mujoco; print(jax.__version__, jax.devices(), mujoco.__version__)"'
# issue 3: MJX labelling throughput with the shared-model rollout (fifth session before it: 175
# labelled grasps/s at 4096 on an H100), then where the step time goes
step 120 bench_label python3 -m experiments.bench_label --backends mjx --grippers 1 --objects 16 \
  --grasps 1024 --max-pieces 1 --batch-sizes 4096 --out "$OUT/bench_label"
step 75 profile_label python3 -m experiments.profile_label --max-pieces 1 --max-contacts 0 32 \
  --batch 4096 --out "$OUT/profile_label"
# issue 5: gxjax.sample latency (200 and 2000 grasps, MoE on and off; fifth session: 27-31 ms)
step 100 bench_sample python3 -m experiments.bench_sample --grasps 200 2000 --out "$OUT/bench_sample"
# issue 4: is training host-bound on the GPU? labels from the C backend on the host's cores (its
# 16-core throughput is a figure too), then the small preset with the batches built in-process
# and in 8 worker processes (the H100's device step: 156 steps/s; this CPU's host: 59 / 110-118)
step 100 label_c python3 -m experiments.label --grippers 3 --objects 16 --grasps 200 --backend c \
  --out /tmp/labels_c
step 90 train_workers0 python3 -m experiments.train --preset small --data /tmp/labels_c \
  --workdir /tmp/run_w0 --stop-at 1500 --no-progress
step 90 train_workers8 python3 -m experiments.train --preset small --data /tmp/labels_c \
  --workdir /tmp/run_w8 --stop-at 1500 --no-progress --data-workers 8
cp /tmp/labels_c/summary.json "$OUT/label_c_summary.json" 2>/dev/null
for w in 0 8; do tail -n 3 /tmp/run_w$w/metrics.jsonl > "$OUT/train_workers$w.jsonl" 2>/dev/null; done
