"""The 25- against the 50-gripper training set at 16,000 steps, paired over the test pairs both rate
(`experiments.validate.paired_difference`: mean AUC difference, 90% bootstrap over grippers), per
family, and the same without the pairs whose ground truth differs. Run from the repo root:
  python results/gpu-2026-12-25-s34/ablate_16k_paired/paired.py > results/gpu-2026-12-25-s34/ablate_16k_paired/paired.txt
"""

import json

from experiments.validate import paired_difference

P25 = "results/gpu-2026-12-25-s34/ablate_grippers_p25_16k/eval/grippers-proc_25.json"
P50 = "results/gpu-2026-12-25-s33/ablate_grippers_p50_16k/eval/grippers-proc_50.json"
EIGHT_K = "results/gpu-2026-12-22-s29/ablate_grippers/eval/grippers-{}.json"


def pairs(path):
    return json.load(open(path))["pairs"]


def line(name, a, b):
    d = paired_difference(a, b)
    print(f"{name}: {d['mean']:+.3f} [{d['low']:+.3f}, {d['high']:+.3f}]")


p25, p50 = pairs(P25), pairs(P50)
positives = {(r["gripper"], r["object"]): r["positives"] for r in p50}
differ = {(r["gripper"], r["object"]) for r in p25 if r["positives"] != positives[(r["gripper"], r["object"])]}
print(f"pairs: {len(p25)} and {len(p50)}; ground-truth positives differ in {len(differ)}: {sorted(differ)}")
for family in ("all", "parallel_2f", "revolute_2f", "revolute_3f"):
    keep = [r for r in p25 if family in ("all", r["family"])]
    line(f"proc:25 minus proc:50 at 16,000 steps, {family}", keep, p50)
line("the same, all, without the differing pairs", [r for r in p25 if (r["gripper"], r["object"]) not in differ], p50)
for variant in ("real", "proc_25", "proc_50"):
    line(f"proc:25 at 16,000 minus {variant} at 8,000 (seed 0)", p25, pairs(EIGHT_K.format(variant)))
