# one device-tool call on the same warm H100 (01:28-01:32 UTC), at commit 6252cee; .devdata held the
# ground truth of zero_shot_tf32 (tools/gpu_zero_shot.sh EXPORT=1); the run's `experiments.evaluate`
# is the zero-shot table's gxjax row (its records are identical to zero_shot_tf32/gxjax.json at the
# default precision). float32 = JAX_DEFAULT_MATMUL_PRECISION=highest, tensorfloat32 = JAX's default.
source tools/device_env.sh || exit 1; G=procedural:25:5,franka_panda,wsg_50,xarm_gripper,robotiq_2f85,robosuite_panda,robosuite_rethink,revolute_3f_0026,revolute_3f_0027; for p in highest default; do mkdir -p /tmp/e_$p && tar xzf .devdata/ground_truth.tar.gz -C /tmp/e_$p; ( [ $p = highest ] && export JAX_DEFAULT_MATMUL_PRECISION=highest; timeout 270 python3 -m experiments.evaluate --model gxjax/weights/default --grippers $G --objects 10 --gt-grasps 200 --pred-grasps 100 --pred-samples 1000 --backend c --threads 16 --out /tmp/e_$p --no-progress 2>&1 | grep -v warp | tail -12 ); (cd /tmp/e_$p && tar czf $OUT/e_$p.tar.gz --exclude=ground_truth .); done
# paired.py / paired.txt: the paired differences against the CPU draws of ../../cpu-2026-12-25-s31/gxjax_cpu_seeds
