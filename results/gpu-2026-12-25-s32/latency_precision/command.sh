#!/usr/bin/env bash
# The shipped model's latency in float32 and TF32 (gxjax.sample's matmul_precision), every planner,
# 2,000 grasps, one device-tool call (it ran on an H200, 04:03-04:09 UTC, 333 s):
#   run(command='RANDOM_WEIGHTS=0 PRECISIONS="float32 tensorfloat32" BENCH_S=255 bash tools/gpu_latency.sh',
#       carry=[".devsite"], timeout_s=590)
RANDOM_WEIGHTS=0 PRECISIONS="float32 tensorfloat32" BENCH_S=255 bash tools/gpu_latency.sh
