#!/usr/bin/env bash
# Precompute the CoACD decompositions of the objects tools/gpu_train.sh labels (the first N
# procedural objects; default 48) into .devcache/ (PROCGRIP_CACHE layout), so the device does not
# spend its minutes on CoACD: the decompositions are deterministic and keyed by mesh, parameters
# and coacd version, so they are valid there.
#   bash tools/pack_device_cache.sh [N]
set -euo pipefail
cd "$(git rev-parse --show-toplevel)"
PROCGRIP_CACHE=$PWD/.devcache python3 -c "
import sys, mjx_label
for i in range(int(sys.argv[1])):
    mjx_label.load_object('procedural', i)
" "${1:-48}"
du -sh .devcache
