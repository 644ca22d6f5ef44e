"""The paper-protocol table from full3's records: gxjax, DTR as the mean of seeds 0-2 (dtr_1,
dtr_2, and the single-run dtr = seed 2), RTG of seed 0 (rtg_1), through zero_shot's own
mean_record and compare."""
import json, sys
from pathlib import Path
sys.path.insert(0, "/work/main")
from experiments import zero_shot as zs

d = Path("/work/scratch/s31/k1000/full3")
rec = {t: json.loads((d / f"{t}.json").read_text()) for t in ("gxjax", "dtr_1", "dtr_2", "dtr", "rtg_1")}
rtg_runs = [rec["rtg_1"]] + [json.loads((d / f"{t}.json").read_text()) for t in ("rtg_2", "rtg") if (d / f"{t}.json").exists()]
records = {"gxjax": rec["gxjax"], "dtr": zs.mean_record([rec["dtr_1"], rec["dtr_2"], rec["dtr"]]),
           "rtg": zs.mean_record(rtg_runs) if len(rtg_runs) > 1 else rtg_runs[0],
           "dtr_seed0": rec["dtr_1"], "dtr_seed1": rec["dtr_2"], "dtr_seed2": rec["dtr"]}
out = zs.compare(records)
out["rtg_runs"] = len(rtg_runs)
Path(sys.argv[1]).write_text(json.dumps(zs.json_safe(out) if hasattr(zs, "json_safe") else out, indent=1, default=float) + "\n")
cats = ["parallel_2f", "revolute_2f", "revolute_3f", "all"]
lines = ["| method | " + " | ".join(cats) + " |", "|---|" + "---:|" * len(cats)]
for t, m in out["methods"].items():
    lines.append(f"| {t} | " + " | ".join(f"{m['categories'][c]:.3f}" for c in cats) + " |")
for k, r in out["ratios"].items():
    lines.append(f"| {k} | " + " | ".join(f"{r[c]:.2f}" for c in cats) + " |")
lines.append("")
lines.append(f"gxjax >= 1.25 RTG (all): {out['targets']['gxjax_vs_rtg']['met']} ({out['targets']['gxjax_vs_rtg']['ratio']:.2f}, RTG runs: {len(rtg_runs)})")
lines.append(f"gxjax >= 3 DTR in every category: {out['targets']['gxjax_vs_dtr']['met']} " +
             str({c: v['met'] for c, v in out['targets']['gxjax_vs_dtr']['per_category'].items()}))
Path(sys.argv[1]).with_suffix(".md").write_text("\n".join(lines) + "\n")
print("\n".join(lines))
