# Source this first in a device-tool script: `source tools/device_start.sh NAME || exit 1`.
# Unless LOCAL is set (a smoke run on the build machine, with its own venv), it sets up the
# device's packages (tools/device_env.sh). Then $OUT (default out/NAME) exists and `step`
# (tools/device_steps.sh) logs into it.
[ -n "${LOCAL:-}" ] || source tools/device_env.sh || return 1
OUT=${OUT:-out/$1}
mkdir -p "$OUT"
source tools/device_steps.sh
