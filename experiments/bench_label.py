"""Labelling throughput, end to end (sampling + simulation + writing), for a fixed protocol, and the
MJX-vs-C label agreement.

  python -m experiments.bench_label --out out/bench_label [--backends c mjx] [--grippers 6 ...]
  python -m experiments.bench_label --backends mjx --batch-sizes 1024 4096 8192   # on a GPU
  python -m experiments.bench_label --agreement 600 --backends                     # MJX vs C only
  python -m experiments.bench_label --agreement 540 --backends --max-pieces 1 --batch-sizes 64  # CPU

Throughput: each backend (and, for MJX, each batch size) labels the same work list (procedural
grippers in the 40/40/20 mix x procedural objects x candidates per pair) into a fresh folder with
`mjx_label.label_run`; the figures (labelled grasps/s with compile time apart, compiles, device,
versions, config) go to <out>/bench_label.json and a Markdown table on stdout. A backend that is not
available on this machine is reported as such, with the reason, not skipped silently.

Agreement (`--agreement N`): N simulated grasps (non-colliding candidates, spread over the grippers
and objects) are labelled by both backends; the share of equal success bits, a confusion table and
the disagreeing grasps' graded outcomes go to <out>/agreement.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

import mjx_label
from experiments.label import make_grippers, resolve_backend


def bench(backend: str, grippers, objects, grasps: int, seed: int, threads: int | None, batch_size=None,
          max_pieces=None, sample_workers=None) -> dict:
    try:
        resolve_backend(backend)
    except ValueError as err:
        return {"backend": backend, "available": False, "reason": str(err)}
    folder = Path(tempfile.mkdtemp(prefix=f"bench_label_{backend}_"))
    try:
        start = time.perf_counter()
        summary = mjx_label.label_run(
            folder, grippers, objects, grasps, seed=seed, backend=backend, threads=threads, progress=False,
            batch_size=batch_size, max_pieces=max_pieces, sample_workers=sample_workers,
        )
        wall = time.perf_counter() - start
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    keys = ("labelled_grasps", "grasps_per_second", "compile_seconds", "compiles", "sample_seconds",
            "sim_seconds", "write_seconds", "positive_rate", "device", "simulated_grasps")
    row = {"backend": backend, "batch_size": batch_size, "sample_workers": summary["config"].get("sample_workers"),
           "available": True, "wall_seconds": wall,
           **{k: summary.get(k) for k in keys}}
    # the folder is fresh, so all its grasps are this run's: rollouts per second, compile apart
    row["simulated_per_second"] = row["simulated_grasps"] / max(wall - row["compile_seconds"], 1e-9)
    return row


def agreement(grippers, objects, n: int, seed: int, batch_size=None, max_pieces=None) -> dict:
    """Label the same simulated grasps with both backends and compare the success bits."""
    from mjx_label._src.protocol import Protocol, label_batch
    from mjx_label._src.scene import build_scene

    protocol = Protocol()
    per_pair = max(1, -(-n // (len(grippers) * len(objects))))
    rows, total = [], 0
    for gi, g in enumerate(grippers):
        scenes, poses = [], []
        for oi, obj in enumerate(objects):
            scene = build_scene(g, obj, protocol.scene_options())
            cands = mjx_label.sample_candidates(g, obj, 4 * per_pair, seed + 1000 * gi + oi, scene=scene)
            scenes.append(scene)
            poses.append(cands.poses[~cands.collides][:per_pair])
        flags = [np.zeros(len(p), bool) for p in poses]
        c = label_batch(g, objects, poses, "c", protocol, collides=flags, scenes=scenes)
        m = label_batch(g, objects, poses, "mjx", protocol, collides=flags, scenes=scenes, batch_size=batch_size,
                        max_pieces=max_pieces)
        for oi, (lc, lm) in enumerate(zip(c, m)):
            for i in range(len(lc)):
                rows.append({
                    "gripper": g.name, "family": g.family, "object": objects[oi].name, "index": i,
                    "c": bool(lc.success[i]), "mjx": bool(lm.success[i]),
                    "c_slip": [float(lc.slip_translation[i]), float(lc.slip_rotation[i])],
                    "mjx_slip": [float(lm.slip_translation[i]), float(lm.slip_rotation[i])],
                    "c_contacts": lc.contacts_per_side[i].tolist(), "mjx_contacts": lm.contacts_per_side[i].tolist(),
                })
        total = len(rows)
    c_bits = np.array([r["c"] for r in rows])
    m_bits = np.array([r["mjx"] for r in rows])
    per_family = {}
    for fam in sorted({r["family"] for r in rows}):
        sel = np.array([r["family"] == fam for r in rows])
        per_family[fam] = {"grasps": int(sel.sum()), "agreement": float((c_bits[sel] == m_bits[sel]).mean())}
    # a rollout that ended non-finite is labelled a failure, but says nothing about the grasp
    everyone = np.ones(len(rows), bool)  # every compared grasp was simulated
    c_nan, m_nan = (mjx_label.diverged(everyone, *np.array([r[key] for r in rows]).reshape(-1, 2).T)
                    for key in ("c_slip", "mjx_slip"))
    finite = ~c_nan & ~m_nan
    return {
        "grasps": total,
        "agreement": float((c_bits == m_bits).mean()) if total else None,
        "diverged": {"c": int(c_nan.sum()), "mjx": int(m_nan.sum())},
        "agreement_finite": float((c_bits[finite] == m_bits[finite]).mean()) if finite.any() else None,
        "confusion": {
            "both_success": int((c_bits & m_bits).sum()),
            "both_fail": int((~c_bits & ~m_bits).sum()),
            "c_only": int((c_bits & ~m_bits).sum()),
            "mjx_only": int((~c_bits & m_bits).sum()),
        },
        "per_family": per_family,
        "disagreements": [r for r in rows if r["c"] != r["mjx"]],
        "rows": rows,  # every compared grasp, so other success bounds can be checked offline
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.bench_label", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/bench_label"))
    parser.add_argument("--backends", nargs="*", default=["c", "mjx"], choices=["c", "mjx"])
    parser.add_argument("--grippers", type=int, default=6)
    parser.add_argument("--objects", type=int, default=6)
    parser.add_argument("--grasps", type=int, default=64, help="candidates per (gripper, object) pair")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=None, help="C backend threads (default: all cores)")
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[None],
                        help="MJX grasps per compiled call (default: the platform's default)")
    parser.add_argument("--sample-workers", type=int, default=None,
                        help="candidate sampling processes beside the simulation (default: label_run's)")
    parser.add_argument("--agreement", type=int, default=0, help="also compare MJX and C on this many grasps")
    parser.add_argument("--max-pieces", type=int, default=None,
                        help="MJX template pieces; objects are the first procedural ones that fit (default: all fit)")
    args = parser.parse_args(argv)

    grippers = make_grippers(args.grippers)
    objects, index = [], 0
    while len(objects) < args.objects:
        obj = mjx_label.load_object("procedural", index)
        index += 1
        if args.max_pieces is None or int(obj.piece_mask.sum()) <= args.max_pieces:
            objects.append(obj)
    rows = []
    for b in args.backends:
        for bs in args.batch_sizes if b == "mjx" else [None]:
            rows.append(bench(b, grippers, objects, args.grasps, args.seed, args.threads, bs, args.max_pieces,
                              args.sample_workers))
            print(json.dumps(rows[-1], default=str), flush=True)
    result = {
        "config": vars(args) | {"out": str(args.out)},
        "protocol": mjx_label.PROTOCOL_VERSION,
        "host": platform.node(),
        "python": platform.python_version(),
        "results": rows,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    if args.agreement:
        start = time.perf_counter()
        agree = agreement(grippers, objects, args.agreement, args.seed, args.batch_sizes[0], args.max_pieces)
        agree["seconds"] = time.perf_counter() - start
        (args.out / "agreement.json").write_text(json.dumps(agree, indent=1) + "\n")
        result["agreement"] = {k: v for k, v in agree.items() if k not in ("disagreements", "rows")}
    (args.out / "bench_label.json").write_text(json.dumps(result, indent=1, default=str) + "\n")
    print("| backend | batch | device | labelled grasps | grasps/s | simulated/s | compiles | compile s | wall s | positives |")
    print("| --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for row in rows:
        if not row["available"]:
            print(f"| {row['backend']} | | not available: {row['reason']} | | | | | | | |")
            continue
        print(
            f"| {row['backend']} | {row['batch_size'] or 'default'} | {row['device']} | {row['labelled_grasps']} | "
            f"{row['grasps_per_second']:.1f} | {row['simulated_per_second']:.1f} | {row['compiles']} | {row['compile_seconds']:.1f} | "
            f"{row['wall_seconds']:.1f} | {row['positive_rate']:.3f} |"
        )
    if args.agreement:
        a = result["agreement"]
        print(f"MJX vs C: {a['agreement']:.3f} of {a['grasps']} grasps agree; {a['confusion']}; {a['per_family']}")
    print(f"wrote {args.out / 'bench_label.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
