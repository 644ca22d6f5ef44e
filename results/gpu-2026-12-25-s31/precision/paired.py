"""Paired differences (experiments.validate.paired_difference: mean over pairs, 90% interval from a
bootstrap over grippers) between the shipped model's zero-shot records drawn on the H100 at each
matmul precision and on the build machine's CPU at sample seeds 0 and 1 (same ground truth)."""
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))
from experiments.validate import paired_difference  # noqa: E402

root = Path(__file__).resolve().parents[2]
runs = {
    "gpu_float32": root / "gpu-2026-12-25-s31/precision/float32/model-moe_antipodal.json",
    "gpu_tf32": root / "gpu-2026-12-25-s31/precision/tensorfloat32/model-moe_antipodal.json",
    "cpu_seed0": root / "cpu-2026-12-25-s31/gxjax_cpu_seeds/model-moe_antipodal.json",
    "cpu_seed1": root / "cpu-2026-12-25-s31/gxjax_cpu_seeds/model-moe_antipodal_sample1.json",
}
pairs = {k: json.loads(p.read_text())["pairs"] for k, p in runs.items()}
for name, rec in pairs.items():
    cats = json.loads(runs[name].read_text())["categories"]
    print(name, " / ".join(f"{cats[c]['auc']:.3f}" for c in ("parallel_2f", "revolute_2f", "revolute_3f", "all")))
for a, b in [("gpu_float32", "gpu_tf32"), ("cpu_seed1", "cpu_seed0"), ("cpu_seed0", "gpu_float32"),
             ("cpu_seed1", "gpu_float32"), ("cpu_seed0", "gpu_tf32"), ("cpu_seed1", "gpu_tf32")]:
    row = [paired_difference(pairs[a], pairs[b])]
    for fam in ("parallel_2f", "revolute_2f", "revolute_3f"):
        row.append(paired_difference([r for r in pairs[a] if r["family"] == fam], [r for r in pairs[b] if r["family"] == fam]))
    print(f"{a} - {b}: " + "; ".join(f"{d['mean']:+.4f} [{d['low']:+.4f}, {d['high']:+.4f}]" for d in row))
