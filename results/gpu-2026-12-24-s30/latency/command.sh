bash tools/gpu_latency.sh  # carry .devsite and .base = git archive c91c327 (before COVERAGE_BATCH)
