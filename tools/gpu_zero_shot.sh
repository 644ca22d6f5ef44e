#!/usr/bin/env bash
# The zero-shot table (experiments.zero_shot, paper Tables 1 / A1) on a GPU host, over a few
# device-tool calls on one warm machine (/tmp survives between calls while it is held):
#   bash tools/pack_device_site.sh   # once, on the build machine (it carries the real grippers' files)
#   run(command="bash tools/gpu_zero_shot.sh", carry=[".devsite"], timeout_s=600)   # again until done
# Every call runs the same steps, each of which resumes: the DTR baseline's data (franka_panda,
# labelled on the host's cores), its training runs (DTR_SEEDS, the twenty-seventh session's recipe:
# small preset, cosine schedule, 2,000 steps), then the table, whose harness keeps its ground
# truth and finished predictions, so a call cut off by its limit loses at most the pair in hand.
# The test set is the README's: 7 held-out procedural hands and the 6 real grippers x 10 held-out
# objects, 200 ground-truth candidates and 100 of 1,000 samples per pair, every prediction labelled
# on the host. MODEL (default the shipped one) is the cross-embodiment model. $OUT gets one archive
# of the tables, records and plots (the tool returns only a few files).
# The paper's protocol ranks every generated grasp (REFERENCE.md "Evaluation"): e.g.
#   TABLE=out_k1000 PRED=1000 NO_EXPERTS=1 DTR_SEEDS=0 bash tools/gpu_zero_shot.sh
# (~130k labelled grasps per method; NO_EXPERTS skips the experts-alone rows).
# LOCAL=1 with small sizes is a smoke run on the build machine:
#   LOCAL=1 DTR_OBJECTS=4 DTR_GRASPS=16 PRESET=ci DTR_STEPS=4 DTR_SEEDS=0 TEST=procedural:28:1 \
#     OBJECTS=1 GT=16 PRED=8 SAMPLES=16 THREADS=2 DATA_WORKERS=0 ROOT=/tmp/zs_smoke bash tools/gpu_zero_shot.sh
set -o pipefail
source tools/device_start.sh gpu_zero_shot || exit 1
ROOT=${ROOT:-/tmp/zero_shot}
step 20 devices bash -c 'nvidia-smi --query-gpu=name,memory.total --format=csv 2>/dev/null; nproc'
# DTR's data: one real gripper, labelled by the build machine's command of the earlier sessions
complete "$ROOT/labels_dtr" || step "$(left 30)" label_dtr python3 -m experiments.label --grippers 0 \
  --real "${DTR_GRIPPER:-franka_panda}" --objects "${DTR_OBJECTS:-48}" --grasps "${DTR_GRASPS:-200}" --backend c \
  --threads "${THREADS:-16}" --no-progress --out "$ROOT/labels_dtr"
dtrs=()
if complete "$ROOT/labels_dtr"; then
  for seed in ${DTR_SEEDS:-0 1 2}; do
    # a finished run returns at once; a cut-off one resumes from its last checkpoint
    step "$(left 30)" "train_dtr$seed" python3 -m experiments.train --preset "${PRESET:-small}" \
      --data "$ROOT/labels_dtr" --workdir "$ROOT/run_dtr$seed" --translation-schedule cosine \
      --steps "${DTR_STEPS:-2000}" --checkpoint-every "${DTR_CHECKPOINT_EVERY:-500}" --seed "$seed" \
      --data-workers "${DATA_WORKERS:-4}" --no-progress
    dtrs+=(--dtr "$ROOT/run_dtr$seed")
  done
fi
# EXPORT=1: each finished DTR run exported (experiments.ship, ~10 MB, one tar each) and the table's
# ground truth, so the build machine can score more predictions against the same labels
if [ -n "${EXPORT:-}" ]; then
  for seed in ${DTR_SEEDS:-0 1 2}; do
    [ -f "$ROOT/run_dtr$seed/metrics.jsonl" ] || continue
    [ -f "$ROOT/export/dtr$seed/params.msgpack" ] || step 120 "export_dtr$seed" python3 -m experiments.ship \
      --workdir "$ROOT/run_dtr$seed" --out "$ROOT/export/dtr$seed" \
      --note "DTR seed $seed, tools/gpu_zero_shot.sh on $(hostname)"
    [ -f "$ROOT/export/dtr$seed/params.msgpack" ] && tar cf "$OUT/dtr$seed.tar" -C "$ROOT/export" "dtr$seed"
  done
fi
# TABLE: the table's folder under ROOT (default out); another one (e.g. for PRED=1000, the paper's
# many grasps per pair) starts from out's ground truth, or from the archive GT_TAR (a ground_truth
# folder, as EXPORT=1 returns it), when it has none: the harness relabels only what does not match
table=${TABLE:-out}
if [ ! -d "$ROOT/$table/ground_truth" ]; then
  mkdir -p "$ROOT/$table"
  if [ "$table" != out ] && [ -d "$ROOT/out/ground_truth" ]; then
    cp -al "$ROOT/out/ground_truth" "$ROOT/$table/"
  elif [ -n "${GT_TAR:-}" ]; then
    tar xzf "$GT_TAR" -C "$ROOT/$table"
  fi
fi
if [ ${#dtrs[@]} -gt 0 ]; then
  grippers=${TEST:-procedural:25:5,franka_panda,wsg_50,xarm_gripper,robotiq_2f85,robosuite_panda,robosuite_rethink,revolute_3f_0026,revolute_3f_0027}
  step "$(left 25)" zero_shot python3 -m experiments.zero_shot --model "${MODEL:-gxjax/weights/default}" \
    "${dtrs[@]}" --grippers "$grippers" --objects "${OBJECTS:-10}" --gt-grasps "${GT:-200}" \
    --pred-grasps "${PRED:-100}" --pred-samples "${SAMPLES:-1000}" --backend c --threads "${THREADS:-16}" \
    --out "$ROOT/$table" --no-progress --no-method-plots ${NO_EXPERTS:+--no-experts}
else
  echo "DTR's labels not complete yet: the next call goes on labelling" | tee -a "$OUT/all.log"
fi
[ -n "${EXPORT:-}" ] && [ -f "$ROOT/$table/ground_truth/manifest.json" ] && \
  tar czf "$OUT/ground_truth.tar.gz" -C "$ROOT/$table" ground_truth
# the tables, records and plots (not the prediction caches or the ground truth's shards)
archive=$(cd "$OUT" && pwd)/zero_shot.tar.gz
(cd "$ROOT" && { ls "$table"/*.json "$table"/*.md "$table"/*.png run_dtr*/metrics.jsonl run_dtr*/config.json \
  labels_dtr/summary.json 2> /dev/null; } | tar czf "$archive" -T -)
ls -la "$OUT"
