#!/usr/bin/env bash
# One device-tool call (~9.5 minutes) that labels training data on the GPU host's cores and trains
# the small preset on it, then exports the model:
#   bash tools/pack_device_site.sh   # once, on the build machine
#   run(command="bash tools/gpu_train.sh", carry=[".devsite"], timeout_s=600)
#   then, on the warm machine: run(command="ONPOLICY_FROM=cosine SCHEDULES= bash tools/gpu_train.sh", ...)
# (procedural objects need no CoACD: their pieces are the generator's convex parts)
# Labels come from the C backend on the host's 16 cores with candidate sampling in 4 worker
# processes: the fifth session measured MJX on the H100 at ~180 labelled grasps/s, and C runs
# 33-53 rollouts/s per core on the 2-core build machines, so the host's CPUs should out-label its
# GPU for this protocol (measured by tools/gpu_benchmarks.sh's label_c step). Each step has its
# own time limit; a cut-off labelling run leaves its finished shards, and training uses whatever
# is there. Results under $OUT: the exported models (model_<schedule>/), the label summary, training
# metrics (run_<schedule>/).
set -o pipefail
# LOCAL=1: a smoke run on the build machine (its own venv, no device packages)
source tools/device_start.sh gpu_train || exit 1
step 20 devices bash -c 'nvidia-smi --query-gpu=name,memory.total --format=csv; nproc'
# 25 procedural grippers (10/10/5) x 48 procedural objects x 200 candidates = 240k labelled grasps
# (sizes overridable for a smoke run on the build machine: GRIPPERS=3 OBJECTS=4 GRASPS=20 PRESET=ci)
# A warm machine keeps /tmp between calls: a second call reuses the first one's labels (a cut-off
# run's too: its shards cover every gripper on the first objects, and ship marks the folder so).
if ! ls /tmp/labels_train/*.npz > /dev/null 2>&1; then
  # FIRST_OBJECT=K: objects K..K+OBJECTS-1 (new objects for a model trained on 0..K-1)
  step "${LABEL_S:-200}" label python3 -m experiments.label --grippers "${GRIPPERS:-25}" --objects "${OBJECTS:-48}" \
    --first-object "${FIRST_OBJECT:-0}" --grasps "${GRASPS:-200}" --backend c --threads "${THREADS:-12}" --sample-workers "${SAMPLERS:-4}" \
    --out /tmp/labels_train
fi
cp /tmp/labels_train/summary.json "$OUT/label_summary.json" 2>/dev/null
# the same grippers on LARGE_OBJECTS (default 16) oversized objects (mjx_label "procedural_large",
# 22-40 cm): the labels and, in the on-generator round, the negatives of hands too small for an
# object (BUILD_NOTES.md, ninth session); LARGE_OBJECTS=0 leaves them out
DATA=/tmp/labels_train
if [ "${LARGE_OBJECTS:-16}" -gt 0 ]; then
  if ! ls /tmp/labels_large/*.npz > /dev/null 2>&1; then
    step "${LARGE_S:-75}" label_large python3 -m experiments.label --grippers "${GRIPPERS:-25}" \
      --objects "${LARGE_OBJECTS:-16}" --object-source procedural_large --grasps "${LARGE_GRASPS:-100}" --backend c \
      --threads "${THREADS:-12}" --sample-workers "${SAMPLERS:-4}" --out /tmp/labels_large
  fi
  cp /tmp/labels_large/summary.json "$OUT/label_large_summary.json" 2>/dev/null
  ls /tmp/labels_large/*.npz > /dev/null 2>&1 && DATA="$DATA /tmp/labels_large"
fi
# train_and_ship NAME DATA SCHEDULE NOTE: one model from DATA into /tmp/run_NAME, its metrics to
# $OUT/run_NAME, the export to $OUT/model_NAME
# (extra arguments go to experiments.train)
train_and_ship() {
  local name=$1 data=$2 sched=$3 note=$4
  shift 4
  # shellcheck disable=SC2086  # DATA may name several folders
  step "${TRAIN_S:-230}" "train_$name" python3 -m experiments.train --preset "${PRESET:-small}" --data $data \
    --workdir "/tmp/run_$name" --no-progress --data-workers "${DATA_WORKERS:-8}" --translation-schedule "$sched" "$@"
  mkdir -p "$OUT/run_$name"
  cp "/tmp/run_$name/metrics.jsonl" "/tmp/run_$name/config.json" "$OUT/run_$name/" 2>/dev/null
  step 40 "ship_$name" python3 -m experiments.ship --workdir "/tmp/run_$name" --out "$OUT/model_$name" \
    --note "tools/gpu_train.sh: ${PRESET:-small} preset, $sched translation schedule, one GPU, $note"
}
# DTR_DATA=<carried label folder of one gripper> (e.g. .devdata/labels_dtr, labelled on the build
# machine: franka_panda's assets come from pybullet_data, which the device lacks): the zero-shot
# table's single-gripper baseline, same preset, exported to $OUT/model_dtr. Make it with
#   python -m experiments.label --grippers 0 --real franka_panda --objects 48 --grasps 200 --backend c \
#     --out .devdata/labels_dtr     # ~5 min on 2 cores, 3.9 MB; then carry=[".devsite", ".devdata"]
# (before the schedules: a second call trains the baseline first)
if [ -n "${DTR_DATA:-}" ]; then
  train_and_ship dtr "$DTR_DATA" "${DTR_SCHEDULE:-cosine}" "DTR baseline, C-labelled ($DTR_DATA)"
fi

# One model per translation noise schedule (SCHEDULES="cosine scaled_linear": gxjax.diffusion; default
# cosine, none if set empty), each exported to $OUT/model_<schedule>
# TRAIN_ARGS: more experiments.train arguments for these runs, e.g. "--init-from gxjax/weights/default
# --networks generator" to train on from the shipped model's generator and keep its discriminator
for sched in ${SCHEDULES-cosine}; do
  # shellcheck disable=SC2086  # TRAIN_ARGS is a list of arguments
  train_and_ship "$sched" "$DATA" "$sched" "C-labelled procedural data (gx-5)${TRAIN_ARGS:+, $TRAIN_ARGS}" ${TRAIN_ARGS:-}
done

# ONPOLICY_FROM=<schedule> SCHEDULES= (a later call on the same warm machine; the empty SCHEDULES
# skips the loop above): the paper's on-generator round.
# The generator of /tmp/run_<schedule> samples the training pairs, the host's cores label them
# (experiments.onpolicy), and a run started from that checkpoint trains on with them in the
# discriminator's mix, exported to $OUT/model_<schedule>_onp. The eighth session did this round on
# the CPU (BUILD_NOTES.md): the generator's own samples are 78% colliding for parallel grippers.
# ONPOLICY_S: 240 s by default. The twenty-third session's 100 s finished no summary; its 715 train
# pairs x 64 grasps at the host's ~300 labelled grasps/s need ~150 s of labelling besides the
# generator's compile and sampling. A cut-off folder still trains and ships, marked as such.
# ONPOLICY_FROM may also be an exported model folder (a carried one, for a machine that lost /tmp's
# runs); ONPOLICY_ARGS: more experiments.train arguments for the round's run, e.g. "--networks
# discriminator" (the recipe of the shipped model's discriminator, BUILD_NOTES.md seventeenth session);
# ONPOLICY_LABEL_ARGS: more experiments.onpolicy arguments, e.g. "--object-filter 0.001 --oversample 4"
# (the CPU rounds' sampling: the pairs the full pipeline would keep, as the discriminator ranks them)
if [ -n "${ONPOLICY_FROM:-}" ]; then
  src=/tmp/run_$ONPOLICY_FROM
  [ -d "$ONPOLICY_FROM" ] && src=$ONPOLICY_FROM
  # shellcheck disable=SC2086
  step "${ONPOLICY_S:-240}" onpolicy python3 -m experiments.onpolicy --data $DATA --workdir "$src" \
    --preset "${PRESET:-small}" --out /tmp/onpolicy --grasps "${ONPOLICY_GRASPS:-64}" --backend c \
    --threads "${THREADS:-12}" --no-progress ${ONPOLICY_LABEL_ARGS:-}
  cp /tmp/onpolicy/summary.json "$OUT/onpolicy_summary.json" 2>/dev/null
  # shellcheck disable=SC2086  # ONPOLICY_ARGS is a list of arguments
  train_and_ship "$(basename "$ONPOLICY_FROM")_onp" "$DATA" "${ONPOLICY_SCHEDULE:-cosine}" \
    "on-generator round from $src${ONPOLICY_ARGS:+, $ONPOLICY_ARGS}" --onpolicy /tmp/onpolicy --init-from "$src" ${ONPOLICY_ARGS:-}
fi
