#!/usr/bin/env bash
# Pack the device machine's missing packages as one installed tree, xz-compressed:
#   bash tools/pack_device_site.sh     # -> .devsite/site.tar.xz (~30 MB; the wheels are ~54 MB)
# (run it in the build machine's venv with the grippers extra: it copies the real grippers' files)
# then run(command="source tools/device_env.sh && ...", carry=[".devsite"]).
# A device call carries at most 64 MiB with the repo (12 MB); the wheels' zip compression leaves
# the mujoco library nearly raw, xz halves it, which leaves room for label shards or checkpoints.
# The wheels come from ../shared/tools/device_wheels.sh (fetched here when .whl/ has no mujoco
# wheel) with the pins the device image lacks; the device has Python 3.12 on x86-64 and already
# holds jax, numpy, scipy, lxml, absl-py, etils and tqdm.
set -euo pipefail
cd "$(git rev-parse --show-toplevel)"
if ! ls .whl/mujoco-3.17.0-*.whl > /dev/null 2>&1; then
  bash ../shared/tools/device_wheels.sh jaxlie==1.5.0 jax-dataclasses==1.6.3 tyro==1.0.17 docstring-parser \
    typeguard tensorboardX==2.6.5 rtree manifold3d==3.5.5 coacd==1.0.14 yourdfpy==0.0.60 > /dev/null
  rm -f .whl/etils-* .whl/absl_py-* .whl/pyopengl-* .whl/glfw-*  # in the image, or never used there
fi
# embreex (trimesh's embree ray caster, 6 MB packed) is never used: the candidate sampler casts its
# rays with trimesh's own `ray_triangle` on purpose, and nothing else casts any
rm -f .whl/embreex-*
site=$(mktemp -d)
trap 'rm -rf "$site"' EXIT
python3 -m pip install -q --no-deps --no-index --no-compile --target "$site" --python-version 3.12 \
  --implementation cp --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 \
  --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 --platform manylinux1_x86_64 \
  --only-binary=:all: .whl/*.whl
# mujoco's experimental studio (a GUI: a 6.8 MB wasm web client, native viewer, imgui; ~7 MB packed)
# is imported by neither mujoco nor mjx, and a device call's 64 MiB holds the repo and its data too
rm -rf "$site/mujoco/experimental"
# the real grippers' asset files (~4 MB packed), which the device's missing pybullet and
# robosuite would otherwise hold: the device then builds every shipped real gripper itself
python3 tools/device_assets.py "$site"
mkdir -p .devsite
tar cf - -C "$site" . | xz -T0 -9 > .devsite/site.tar.xz.tmp
mv .devsite/site.tar.xz.tmp .devsite/site.tar.xz
du -h .devsite/site.tar.xz
