# one device-tool call on a fresh H100 (01:42-01:47 UTC), at commit 88c6fd9; the float32 run was cut
# off by its 150 s step limit after two rows (its first compile took 36 s on the fresh machine)
RANDOM_WEIGHTS=0 PRECISIONS="float32 tensorfloat32" bash tools/gpu_latency.sh   # carry .devsite
