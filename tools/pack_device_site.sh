#!/usr/bin/env bash
# Pack the device machine's missing packages as one installed tree, xz-compressed:
#   bash tools/pack_device_site.sh     # -> .devsite/site.tar.xz (~26 MB; the wheels are ~54 MB)
# then run(command="source tools/device_env.sh && ...", carry=[".devsite"]).
# A device call carries at most 64 MiB with the repo (12 MB); the wheels' zip compression leaves
# the mujoco library nearly raw, xz halves it, which leaves room for label shards or checkpoints.
# Needs .whl/ from ../shared/tools/device_wheels.sh plus the pins the device image lacks (see
# tools/device_env.sh); the device has Python 3.12 on x86-64.
set -euo pipefail
cd "$(git rev-parse --show-toplevel)"
ls .whl/*.whl > /dev/null
site=$(mktemp -d)
trap 'rm -rf "$site"' EXIT
python3 -m pip install -q --no-deps --no-index --no-compile --target "$site" --python-version 3.12 \
  --implementation cp --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 \
  --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 --platform manylinux1_x86_64 \
  --only-binary=:all: .whl/*.whl
mkdir -p .devsite
tar cf - -C "$site" . | xz -T0 -9 > .devsite/site.tar.xz.tmp
mv .devsite/site.tar.xz.tmp .devsite/site.tar.xz
du -h .devsite/site.tar.xz
