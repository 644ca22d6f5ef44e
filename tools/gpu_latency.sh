#!/usr/bin/env bash
# One device-tool call (~6-8 minutes): gxjax.sample's latency (experiments.bench_sample, 2,000
# grasps, the target's size; GRASPS="2000 200" with BENCH_S=260 adds the 200 rows, for one tree)
# for this checkout (random and shipped weights) and, on the same machine, for an older tree in
# .base (random weights), so the two are a before/after pair (machines of one kind differ:
# BUILD_NOTES.md, twenty-third session).
#   mkdir -p .base && git archive REV gxjax experiments procgrip mjx_label ':(exclude)gxjax/weights' \
#     | tar -x -C .base   (1 MB: its bench's networks are random, so no weights)
#   (with .base/ in .git/info/exclude; leave .base out for this checkout alone)
#   run(command="bash tools/gpu_latency.sh", carry=[".devsite", ".base"], timeout_s=560)
#   run(command="WHOLE=1 bash tools/gpu_latency.sh", carry=[".devsite", ".base"], timeout_s=560)
# Results under $OUT: bench_sample/, bench_sample_shipped/ (the shipped model) and bench_sample_base/
# (JSON written after every row).
set -o pipefail
# LOCAL=1: a smoke run on the build machine (its own venv), e.g. GRASPS=16 BENCH_ARGS="--preset ci --repeats 1"
source tools/device_start.sh gpu_latency || exit 1
step 20 devices nvidia-smi --query-gpu=name,memory.total --format=csv
# WHOLE=1 instead (three steps of at most WHOLE_S, 170 s, each): the default planner's whole
# call and its core with the result fetch (`default_planner_parts.py --whole`, the shipped model)
# for this tree, for .base and for this tree again (drift), into $OUT/whole_{new,base,new_again}.jsonl
# (WHOLE_ARGS: more arguments, e.g. LOCAL=1 WHOLE_ARGS="--grasps 100 --repeats 2" for a smoke run)
if [ "${WHOLE:-0}" = 1 ]; then
  whole() {  # NAME [PYTHONPATH]
    step "${WHOLE_S:-170}" "whole_$1" bash -c "PYTHONPATH='${2:-$PYTHONPATH}' python3 \
      tools/diagnostics/default_planner_parts.py --whole --workdir gxjax/weights/default \
      ${WHOLE_ARGS:-} > '$OUT/whole_$1.jsonl'"
  }
  whole new
  [ -d .base/gxjax ] && whole base "/tmp/site:$PWD/.base"
  whole new_again
  exit 0
fi
# RANDOM_WEIGHTS=0 skips the random networks' rows
if [ "${RANDOM_WEIGHTS:-1}" != 0 ]; then
  # shellcheck disable=SC2086  # GRASPS is a list
  step "${BENCH_S:-150}" bench_sample python3 -m experiments.bench_sample --grasps ${GRASPS:-2000} \
    ${BENCH_ARGS:-} --out "$OUT/bench_sample"
fi
# the shipped model too: the coverage top-k's loop length depends on the weights (bench_sample's
# docstring); once per PRECISIONS entry (gxjax.sample's matmul_precision; folders past the first
# get the precision's name: bench_sample_shipped_tensorfloat32)
first=1
for precision in ${PRECISIONS:-float32}; do
  folder=bench_sample_shipped$([ $first = 1 ] || echo "_$precision")
  first=0
  # shellcheck disable=SC2086
  step "${BENCH_S:-150}" "$folder" python3 -m experiments.bench_sample --workdir gxjax/weights/default \
    --grasps ${GRASPS:-2000} --matmul-precision "$precision" ${BENCH_ARGS:-} --out "$OUT/$folder"
done
if [ -d .base/gxjax ]; then
  # `python -m` puts the working folder first on sys.path, so the old tree runs from its own folder
  # shellcheck disable=SC2086
  step "${BENCH_S:-150}" bench_sample_base bash -c "cd .base && PYTHONPATH=/tmp/site python3 -m \
    experiments.bench_sample --grasps ${GRASPS:-2000} ${BENCH_ARGS:-} --out '$OUT/bench_sample_base'"
fi
