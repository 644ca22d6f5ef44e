#!/usr/bin/env bash
# One device-tool call (~5-8 minutes): what the coverage top-k's loop costs on the GPU by its
# settings and by XLA's command buffers, to choose `experts.COVERAGE_BATCH` / `COVERAGE_UNROLL`
# (thirty-third session: the loop is 7.4 ms of the three-finger default call's 12.4 ms core on an
# H100; batch 4 beat 16 at 2,000:2,000, the default call's 1,000:100 was not measured; then
# `experts.COVERAGE_SKIP` halved the loop's steps, timed on the CPU only).
#   run(command="bash tools/gpu_coverage.sh", carry=[".devsite"], timeout_s=590)
# For each XLA_FLAGS variant in VARIANTS (the first, "default", is JAX's own): coverage_parts.py on
# the shipped model's real candidates (both hands, CASES, the BATCHES x UNROLLS x skip grid), then
# default_planner_parts.py (the whole default call and its parts). A WHILE command buffer runs the
# loop as a CUDA graph with a conditional node, without the per-iteration device-to-host round
# trip; a variant XLA refuses just fails its step. Results: $OUT/<variant>_coverage.jsonl and
# $OUT/<variant>_parts.jsonl.
set -o pipefail
source tools/device_start.sh gpu_coverage || exit 1
step 20 devices bash -c 'nvidia-smi --query-gpu=name,driver_version --format=csv; python3 -c "import jax; print(jax.__version__)"'
declare -A flags=([default]="" [while_graphs]="--xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL")
for variant in ${VARIANTS:-default while_graphs}; do
  export XLA_FLAGS="${flags[$variant]}"
  step "${COVERAGE_S:-150}" "${variant}_coverage" bash -c "python3 tools/diagnostics/coverage_parts.py \
    --cases ${CASES:-1000:100 2000:2000} --batches ${BATCHES:-16 64} --unrolls ${UNROLLS:-1 4} --no-every-step \
    > '$OUT/${variant}_coverage.jsonl'"
  step "${PARTS_S:-120}" "${variant}_parts" bash -c "python3 tools/diagnostics/default_planner_parts.py \
    > '$OUT/${variant}_parts.jsonl'"
done
unset XLA_FLAGS
