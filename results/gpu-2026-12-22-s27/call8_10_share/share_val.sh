# on the device: val of the shipped model on the six 3-finger validation hands at three shares
source tools/device_env.sh || exit 1
G=${G:-revolute_3f_0030,revolute_3f_0031,revolute_3f_0032,revolute_3f_0033,revolute_3f_0034,revolute_3f_0035}
A="--model gxjax/weights/default --pred-samples 1000 --grippers $G --objects 6 --no-progress --sample-seeds 0 1 2 --threads 16 --backend c"
mkdir -p $OUT
for sh in ${SHARES:-0.5 1.0 2.0}; do
  if [ -d /tmp/v${TAG:-3f}_0.5/ground_truth ] && [ ! -d /tmp/v${TAG:-3f}_$sh ]; then mkdir -p /tmp/v${TAG:-3f}_$sh && cp -al /tmp/v${TAG:-3f}_0.5/ground_truth /tmp/v${TAG:-3f}_$sh/; fi
  t0=$(date +%s); timeout 250 python3 .devdata/share_val.py $sh -- $A --out /tmp/v${TAG:-3f}_$sh > $OUT/val_$sh.log 2>&1; echo "share $sh rc $? $(( $(date +%s) - t0 )) s"
  cp /tmp/v${TAG:-3f}_$sh/validation_sample0-1-2.md $OUT/val_$sh.md 2>/dev/null; grep "^| \*\*\|^| default" /tmp/v${TAG:-3f}_$sh/validation_sample0-1-2.md
done
