# two device-tool calls on one warm H100 (01:11-01:27 UTC), at commit 6252cee, before gxjax.sample's
# float32 default: the networks ran at JAX's GPU default (TF32 products)
#   run(command="EXPORT=1 bash tools/gpu_zero_shot.sh", carry=[".devsite"], timeout_s=600)   # twice
# dtr_runs/: the three DTR runs' metrics and configs and their data's label summary
