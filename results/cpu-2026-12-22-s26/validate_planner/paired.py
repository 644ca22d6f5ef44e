"""a - b over pairs (90% bootstrap over grippers), each pair's AUC averaged over sample seeds 0-2 as
`validate` does: python paired.py A_DIR A_TAG B_DIR B_TAG"""
import json, sys
from pathlib import Path
from experiments.validate import paired_difference
from experiments.zero_shot import mean_record

def load(folder, tag):
    rec = mean_record([json.loads((Path(folder) / f"{tag}{s}.json").read_text()) for s in ("", "_sample1", "_sample2")])
    return rec["pairs"], {k: round(v["auc"], 4) for k, v in rec["categories"].items()}

a, ca = load(sys.argv[1], sys.argv[2])
b, cb = load(sys.argv[3], sys.argv[4])
print("a", ca); print("b", cb); print("a - b", paired_difference(a, b))
