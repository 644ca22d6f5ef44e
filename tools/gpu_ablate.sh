#!/usr/bin/env bash
# The paper's ablations at GPU scale (KIND=encoding, Table 2; KIND=grippers, Fig. 6's training
# grippers), over a few device-tool calls on one warm machine (each call ~9.5 minutes; /tmp
# survives between calls while the machine is held):
#   bash tools/pack_device_site.sh   # once, on the build machine
#   run(command="bash tools/gpu_ablate.sh", carry=[".devsite"], timeout_s=600)   # again until done
# KIND=grippers also labels the 25 more procedural grippers of the 50-gripper mix
# (`--grow-from 25`) and, for the subset "real", the 6 real grippers (REAL; the packed site carries
# their asset files since the thirtieth session, tools/device_assets.py). Their labels may instead
# come from the build machine, made by the same command and packed:
#   python -m experiments.label --grippers 0 --real franka_panda wsg_50 xarm_gripper robotiq_2f85 \
#     robosuite_panda robosuite_rethink --objects 64 --grasps 32 --backend c --out /tmp/labels_real
#   tar -C /tmp -cf - labels_real | xz -9e > .devdata/labels_real.tar.xz  # the grippers share the
#   objects' clouds, which xz's window folds together: ~23 MB of shards in a few MB
#   run(command="KIND=grippers bash tools/gpu_ablate.sh", carry=[".devsite", ".devdata/labels_real.tar.xz"])
# The grown set can be made there too, whole or in part, and carried as .devdata/labels_grow.tar.xz
# (`--grippers 50 --grow-from 25 --seed 1 --objects 64 --grasps 32`): the device labels what is left.
# Call 1 labels the training data on the host's cores (C backend; 25 procedural grippers, the
# paper's mix; or carried, made here by `python -m experiments.label --grippers 25 --objects 64
# --grasps 32 --backend c --out /tmp/labels` and packed as .devdata/labels.tar.xz: 477 s on this
# 2-core machine, 222 s of device time saved), then every call runs the same `experiments.ablate`
# command, which resumes: a variant's training continues from its last checkpoint and the
# evaluation keeps its ground truth and finished predictions. Training waits until the labels are
# complete, so every variant sees the same data. $OUT gets one archive of the small outputs (the
# tool returns only a few files).
# A second training seed of either: SEED=1 OUT_NAME=ablate_seed1 KIND=... (the same labels; the
# test pairs' ground truth is labelled again for the new folder, ~1 minute on the host). The
# 50-gripper set at twice the steps: KIND=grippers SUBSETS=proc:50 STEPS=16000 OUT_NAME=ablate_p50_16k.
# Only the label sets SUBSETS draw on are made or unpacked: SUBSETS=proc:25 needs neither the grown
# set nor the real grippers' (KIND=grippers SUBSETS=proc:25 STEPS=16000 OUT_NAME=ablate_p25_16k).
# LOCAL=1 with small sizes is a smoke run on the build machine:
#   LOCAL=1 GRIPPERS=3 OBJECTS=2 GRASPS=8 PRESET=ci STEPS=4 TEST=procedural:28:1 EVAL_OBJECTS=1 \
#     GT=16 PRED=8 THREADS=2 SAMPLERS=1 DATA_WORKERS=0 ROOT=/tmp/abl_smoke bash tools/gpu_ablate.sh
set -o pipefail
source tools/device_start.sh gpu_ablate || exit 1
KIND=${KIND:-encoding}
ROOT=${ROOT:-/tmp/ablation}
# one --out for both kinds: the variants share the ground truth of the test pairs. Another training
# seed (SEED=1) or step count needs its own (OUT_NAME=ablate_seed1): a workdir refuses a changed run
name=${OUT_NAME:-ablate}
out=$ROOT/$name
step 20 devices bash -c 'nvidia-smi --query-gpu=name,memory.total --format=csv 2>/dev/null; nproc'
label_args=(--objects "${OBJECTS:-64}" --grasps "${GRASPS:-32}" --backend c --threads "${THREADS:-12}"
  --sample-workers "${SAMPLERS:-4}" --no-progress)
# a label folder made on the build machine and carried as .devdata/NAME.tar.xz (its top folder NAME)
unpack() {
  [ -f ".devdata/$1.tar.xz" ] && { [ -d "$ROOT/$1" ] || python3 -c \
    "import tarfile; tarfile.open('.devdata/$1.tar.xz').extractall('$ROOT', filter='tar')"; }
}
# the training grippers' labels may come from the build machine too (.devdata/labels.tar.xz, the
# same command; the thirty-fourth session's had the device's counts: positives, simulated grasps,
# diverged rollouts); it holds the 25 grippers' labels, so another GRIPPERS (a LOCAL smoke run's)
# labels its own. Finished shards are skipped, so a cut-off labelling run goes on where it stopped
[ "${GRIPPERS:-25}" = 25 ] && unpack labels
complete "$ROOT/labels" || step "$(left 30)" label python3 -m experiments.label --grippers "${GRIPPERS:-25}" \
  "${label_args[@]}" --out "$ROOT/labels"
cp "$ROOT/labels/summary.json" "$OUT/label_summary.json" 2> /dev/null
data=("$ROOT/labels")
subsets=${SUBSETS:-real proc:25 proc:50}
# the label sets the subsets draw on: the grown set for a proc:N past the first GRIPPERS, the real
# grippers' for "real" (proc:N is the first N procedural grippers whatever else --data holds)
need_grow=0 need_real=0
for subset in $subsets; do
  case $subset in
    proc:*) [ "${subset#proc:}" -gt "${GRIPPERS:-25}" ] && need_grow=1 ;;
    all) need_grow=1 need_real=1 ;;
    *) need_real=1 ;;
  esac
done
if [ "$KIND" = grippers ] && [ $need_grow = 1 ]; then
  # the grown set may come labelled (in part) from the build machine by the same command: the
  # labeller skips the shards it finds and labels the rest
  unpack labels_grow
  complete "$ROOT/labels_grow" || step "$(left 30)" label_grow python3 -m experiments.label \
    --grippers "${GROW_TO:-50}" --grow-from "${GRIPPERS:-25}" --seed 1 "${label_args[@]}" --out "$ROOT/labels_grow"
  cp "$ROOT/labels_grow/summary.json" "$OUT/label_grow_summary.json" 2> /dev/null
  data+=("$ROOT/labels_grow")
fi
if [ "$KIND" = grippers ] && [ $need_real = 1 ]; then
  # the real grippers' labels: carried, or made here (the packed site holds their asset files,
  # tools/device_assets.py); the same command as on the build machine, so the same labels
  # (REAL="" skips them)
  real=${REAL-franka_panda wsg_50 xarm_gripper robotiq_2f85 robosuite_panda robosuite_rethink}
  if ! unpack labels_real && [ -n "$real" ]; then
    # shellcheck disable=SC2086  # a list
    complete "$ROOT/labels_real" || step "$(left 30)" label_real python3 -m experiments.label --grippers 0 \
      --real $real "${label_args[@]}" --out "$ROOT/labels_real"
  fi
  [ -d "$ROOT/labels_real" ] && data+=("$ROOT/labels_real")
fi
ready=1
for d in "${data[@]}"; do complete "$d" || ready=0; done
if [ $ready = 1 ]; then
  # 15 held-out procedural hands no run trains, validates or tests on (5 per family) x 6 objects
  test_hands=${TEST:-parallel_2f_0025,parallel_2f_0026,parallel_2f_0027,parallel_2f_0028,parallel_2f_0029,revolute_2f_0025,revolute_2f_0026,revolute_2f_0027,revolute_2f_0028,revolute_2f_0029,revolute_3f_0025,revolute_3f_0026,revolute_3f_0027,revolute_3f_0028,revolute_3f_0029}
  variants=()
  # shellcheck disable=SC2206  # SUBSETS is a list of words
  [ "$KIND" = grippers ] && variants=(--subsets $subsets)
  step "$(left 25)" ablate python3 -m experiments.ablate "$KIND" --data "${data[@]}" --out "$out" "${variants[@]}" \
    --preset "${PRESET:-small}" --steps "${STEPS:-8000}" --seed "${SEED:-0}" --translation-schedule cosine \
    --checkpoint-every "${CHECKPOINT_EVERY:-2000}" --data-workers "${DATA_WORKERS:-8}" \
    --test-grippers "$test_hands" --objects "${EVAL_OBJECTS:-6}" --gt-grasps "${GT:-200}" \
    --pred-grasps "${PRED:-100}" --backend c --threads "${EVAL_THREADS:-16}" --no-progress --no-variant-plots
else
  echo "labels not complete yet: the next call goes on labelling" | tee -a "$OUT/all.log"
fi
# the records, the per-variant evaluations and training metrics, in one archive
archive=$(cd "$OUT" && pwd)/ablation.tar.gz
(cd "$ROOT" && { ls "$name"/ablate_*.* "$name"/eval/*.json "$name"/eval/*.md "$name"/runs/*/metrics.jsonl \
  "$name"/runs/*/config.json 2> /dev/null; } | tar czf "$archive" -T -)
ls -la "$OUT"
