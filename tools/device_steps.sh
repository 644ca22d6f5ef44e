# Source this in a device-tool script: `step SECONDS NAME COMMAND...` runs one step under its own
# time limit (a step that hangs or runs long does not cost the others), keeps the last 25 lines
# of its output and its exit status in "$OUT/all.log". OUT must be set and exist.
log="$OUT/all.log"
step() {
  local limit=$1 name=$2
  shift 2
  echo "== $name ($(date -u +%H:%M:%S), limit ${limit}s)" | tee -a "$log"
  timeout "$limit" "$@" 2>&1 | grep -v "^$\|warp" | tail -n 25 | tee -a "$log"
  echo "== $name: rc ${PIPESTATUS[0]}" | tee -a "$log"
}
# The call's own limit, for scripts that split one call into steps: `left S` is the seconds from
# now to CALL_S (default 555) after this was sourced, less S.
deadline=$(( $(date +%s) + ${CALL_S:-555} ))
left() { echo $(( deadline - $(date +%s) - ${1:-0} )); }
# `complete DIR`: the labeller's output folder DIR is finished (its manifest says so)
complete() { python3 -c "import json,sys; sys.exit(not json.load(open('$1/manifest.json'))['complete'])" 2> /dev/null; }
