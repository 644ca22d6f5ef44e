#!/usr/bin/env bash
# The gripper-encoding ablation (paper Table 2) at GPU scale, over a few device-tool calls on one
# warm machine (each call ~9.5 minutes; /tmp survives between calls while the machine is held):
#   bash tools/pack_device_site.sh   # once, on the build machine
#   run(command="bash tools/gpu_ablate.sh", carry=[".devsite"], timeout_s=600)   # again until done
# Call 1 labels the training data on the host's cores (C backend; 25 procedural grippers, the
# paper's mix), then every call runs the same `experiments.ablate encoding` command, which resumes:
# a variant's training continues from its last checkpoint and the evaluation keeps its ground truth
# and finished predictions. Training waits until the labels are complete, so every variant sees the
# same data. $OUT gets one archive of the small outputs (the tool returns only a few files).
# LOCAL=1 with small sizes is a smoke run on the build machine:
#   LOCAL=1 GRIPPERS=3 OBJECTS=2 GRASPS=8 PRESET=ci STEPS=4 TEST=procedural:28:1 EVAL_OBJECTS=1 \
#     GT=16 PRED=8 THREADS=2 SAMPLERS=1 DATA_WORKERS=0 ROOT=/tmp/abl_smoke bash tools/gpu_ablate.sh
set -o pipefail
source tools/device_start.sh gpu_ablate || exit 1
deadline=$(( $(date +%s) + ${CALL_S:-555} ))
left() { echo $(( deadline - $(date +%s) - ${1:-0} )); }
ROOT=${ROOT:-/tmp/ablation}
labels=$ROOT/labels
out=$ROOT/encoding
step 20 devices bash -c 'nvidia-smi --query-gpu=name,memory.total --format=csv 2>/dev/null; nproc'
# finished shards are skipped, so a cut-off labelling run goes on where it stopped
if ! python3 -c "import json,sys; sys.exit(not json.load(open('$labels/manifest.json'))['complete'])" 2> /dev/null; then
  step "$(left 30)" label python3 -m experiments.label --grippers "${GRIPPERS:-25}" --objects "${OBJECTS:-64}" \
    --grasps "${GRASPS:-32}" --backend c --threads "${THREADS:-12}" --sample-workers "${SAMPLERS:-4}" \
    --no-progress --out "$labels"
fi
cp "$labels/summary.json" "$OUT/label_summary.json" 2> /dev/null
if python3 -c "import json,sys; sys.exit(not json.load(open('$labels/manifest.json'))['complete'])" 2> /dev/null; then
  # 15 held-out procedural hands no run trains, validates or tests on (5 per family) x 6 objects
  test_hands=${TEST:-parallel_2f_0025,parallel_2f_0026,parallel_2f_0027,parallel_2f_0028,parallel_2f_0029,revolute_2f_0025,revolute_2f_0026,revolute_2f_0027,revolute_2f_0028,revolute_2f_0029,revolute_3f_0025,revolute_3f_0026,revolute_3f_0027,revolute_3f_0028,revolute_3f_0029}
  step "$(left 25)" ablate python3 -m experiments.ablate encoding --data "$labels" --out "$out" \
    --preset "${PRESET:-small}" --steps "${STEPS:-8000}" --translation-schedule cosine \
    --checkpoint-every "${CHECKPOINT_EVERY:-2000}" --data-workers "${DATA_WORKERS:-8}" \
    --test-grippers "$test_hands" --objects "${EVAL_OBJECTS:-6}" --gt-grasps "${GT:-200}" \
    --pred-grasps "${PRED:-100}" --backend c --threads "${EVAL_THREADS:-16}" --no-progress --no-variant-plots
else
  echo "labels not complete yet: the next call goes on labelling" | tee -a "$OUT/all.log"
fi
# the records, the per-variant evaluations and training metrics, in one archive
archive=$(cd "$OUT" && pwd)/ablation.tar.gz
(cd "$ROOT" && { ls encoding/ablate_encoding.* encoding/eval/*.json encoding/eval/*.md \
  encoding/runs/*/metrics.jsonl encoding/runs/*/config.json 2> /dev/null; } | tar czf "$archive" -T -)
ls -la "$OUT"
