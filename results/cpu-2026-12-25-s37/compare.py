"""The shipped model with and without its deepest training box (max_box_depth 0.1727 m), per hand,
from the evaluate records in this folder: mAUC, top-100 success and the discriminator's AUROC, and
the paired difference of the per-pair AUCs with its 90% bootstrap interval over hands
(`experiments.validate.paired_difference`). Run from the repo root:
  python results/cpu-2026-12-25-s37/compare.py > results/cpu-2026-12-25-s37/compare.md"""
import json
from pathlib import Path

from experiments.validate import paired_difference

HERE = Path(__file__).parent
print("| set | planner | hand | box depth (m) | mAUC without / with | top-100 without / with | AUROC without / with |")
print("|---|---|---|---:|---:|---:|---:|")
# open-box centre depths (descriptor z, m; procgrip); the two shallow hands are untouched by construction
DEPTH = {"pr2_gripper": 0.292, "wsg_50": 0.187, "parallel_2f_0059": 0.182, "parallel_2f_0070": 0.040,
         "parallel_2f_0124": 0.032, "revolute_2f_0065": 0.188, "revolute_2f_0079": 0.183, "revolute_3f_0035": 0.190,
         "revolute_3f_0046": 0.204, "revolute_3f_0090": 0.202, "parallel_2f_0037": 0.181, "revolute_3f_0032": 0.189,
         "parallel_2f_0055": 0.180, "revolute_2f_0044": 0.178, "revolute_3f_0053": 0.177, "revolute_3f_0072": 0.181,
         "revolute_3f_0097": 0.201, "revolute_3f_0099": 0.179, "revolute_3f_0100": 0.202, "revolute_3f_0102": 0.176,
         "revolute_3f_0121": 0.177, "revolute_3f_0123": 0.184}
pooled = {}
for folder in ("pr2", "wsg", "oor", "val2", "more"):
    for planner, plain, deep in (("default", "gxjax", "gxjax_deep"), ("moe", "gxjax_moe", "gxjax_moe_deep")):
        a = json.loads((HERE / folder / f"{plain}.json").read_text())
        b = json.loads((HERE / folder / f"{deep}.json").read_text())
        for hand, row in a["per_gripper"].items():
            other = b["per_gripper"][hand]
            depth = DEPTH.get(hand, "")
            print(f"| {folder} | {planner} | {hand} | {depth} | {row['auc']:.3f} / {other['auc']:.3f} | "
                  f"{row['top100']:.3f} / {other['top100']:.3f} | {row['score_auroc']:.3f} / {other['score_auroc']:.3f} |")
        deeper = [r for r in b["pairs"] if DEPTH[r["gripper"]] > 0.1727]
        if folder in ("oor", "val2", "more"):  # the 18 held-out procedural hands deeper than 0.1727 m
            rows_a, rows_b = pooled.setdefault(planner, ([], []))
            rows_a += a["pairs"]
            rows_b += deeper
        for what, rows in (("with minus without", b["pairs"]), ("the same, deeper hands only", deeper)):
            if folder != "oor" and rows is deeper:
                continue
            d = paired_difference(rows, a["pairs"])
            print(f"| {folder} | {planner} | **{what}** | | {d['mean']:+.3f} [{d['low']:+.3f}, {d['high']:+.3f}] | | |")
for planner, (rows_a, rows_b) in pooled.items():
    d = paired_difference(rows_b, rows_a)
    print(f"| oor + val2 + more | {planner} | **the 18 deeper held-out hands, with minus without** | | "
          f"{d['mean']:+.3f} [{d['low']:+.3f}, {d['high']:+.3f}] | | |")
