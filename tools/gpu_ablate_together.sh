#!/usr/bin/env bash
# `tools/gpu_ablate.sh` once per entry of SUBSETS, all at the same time on one GPU: a small-preset
# training leaves most of an H100/H200 idle (about 19 ms a step at 16,000 steps), so two runs side
# by side take less device time than one after the other (thirty-sixth session, one H200: proc:25
# and proc:50 at 16,000 steps in ~395 s together, where one alone took 375 s). Each run has its own
# ROOT (/tmp/ablation_<subset>), its own $OUT/<subset>/ and its own share of GPU memory (JAX would
# otherwise take 75% for the first process and leave the second too little); every other setting
# (SEED, STEPS, KIND, OUT_NAME, ...) passes through. Calls resume, as gpu_ablate.sh's do:
#   run(command='SEED=1 STEPS=16000 KIND=grippers SUBSETS="proc:25 proc:50" OUT_NAME=ablate_16k_seed1 \
#     bash tools/gpu_ablate_together.sh', carry=[".devsite", ".devdata/labels.tar.xz",
#     ".devdata/labels_grow.tar.xz"], timeout_s=600)   # again until both are done
# The host's cores are shared too: each run gets half the data workers and evaluation threads.
set -o pipefail
# the packages once, before the runs (each would unpack them into the same /tmp/site); LOCAL=1: a smoke
# run on the build machine, in its own venv, e.g. LOCAL=1 KIND=grippers SUBSETS="proc:2 proc:3" plus
# gpu_ablate.sh's smoke sizes
[ -n "${LOCAL:-}" ] || source tools/device_env.sh || exit 1
OUT=${OUT:-out/gpu_ablate_together}
# shellcheck disable=SC2206  # SUBSETS is a list of words
subsets=(${SUBSETS:-proc:25 proc:50})
n=${#subsets[@]}
share=$(python3 -c "print(round(0.9 / $n, 2))")
pids=()
for subset in "${subsets[@]}"; do
  tag=${subset//:/}
  mkdir -p "$OUT/$tag"
  # LOCAL=1: the packages are set up already (device_start.sh would unpack them again)
  LOCAL=1 OUT="$OUT/$tag" ROOT="/tmp/ablation_$tag" SUBSETS="$subset" XLA_PYTHON_CLIENT_MEM_FRACTION=$share \
    DATA_WORKERS=$(( ${DATA_WORKERS:-8} / n )) EVAL_THREADS=$(( ${EVAL_THREADS:-16} / n )) \
    THREADS=$(( ${THREADS:-12} / n )) bash tools/gpu_ablate.sh > "$OUT/$tag/stdout.log" 2>&1 &
  pids+=($!)
done
rc=0
for pid in "${pids[@]}"; do wait "$pid" || rc=$?; done
for subset in "${subsets[@]}"; do
  echo "== ${subset}"
  tail -n 30 "$OUT/${subset//:/}/all.log"
done
exit $rc
