"""Export a training run as the shipped default model (`gxjax.load()` with no path).

  python -m experiments.ship --workdir runs/ship --out gxjax/weights/default [--step N] [--recentre-gripper]

Writes <out>/model.json + params.msgpack (`gxjax.save_model`: parameters and kappas only, no
optimizer state) and <out>/MANIFEST.md. model.json's "info" holds the provenance a user needs to
trust or reproduce the model: the training config and command line, the final metrics line of
metrics.jsonl, and the data manifest of every label folder the run read (grippers by family,
objects, labelled grasps, positives rate, protocol version, backend, label throughput), taken
from the folders' summary.json files written by `mjx_label.label_run`.

`--recentre-gripper` exports a run trained in the base frame with the box frame switched on
(`ModelConfig.recentre_gripper`; no parameter depends on it). That is an approximation: the
networks learnt in the base frame, where the procedural grippers' open boxes sit within 7 mm of
the axis, so it changes their grasps by at most that; a hand whose box sits further off (the
Fourier hand, 4.7 cm) is then seen as the centred box it is. model.json's info and MANIFEST.md say
so.

The exported model carries the run's deepest training box (`ModelConfig.max_box_depth`, recorded
by training). `python -m experiments.ship --fill-max-box-depth EXPORT` gives an export of a run
from before it one: the deepest open-box centre among the hands its data manifest names
(procedural or shipped names; a gripper folder's hand is not known by name, and is refused),
written into its model.json and MANIFEST.md. The parameters do not change.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import gxjax


def _partial_entries(folder: Path) -> list[dict]:
    """Entries for a label run cut off before its summary (a time-limited job): what its
    manifest*.json files record of the shards that did finish (labelled or resumed: the
    manifest's own running counts), marked "complete": False."""
    out = []
    for path in sorted(folder.glob("manifest*.json")):
        m = json.loads(path.read_text())
        counts = m["counts"]
        grasps = counts["grasps"]
        out.append({
            "folder": str(folder),
            "summary": None,
            "manifest": path.name,
            "complete": False,
            "protocol": m.get("protocol_version"),
            "backend": m.get("backend"),
            "grippers": len({s["gripper"] for s in m["shards"]}),
            # so a cut-off run's export still names the hands it trained on (zero-shot and
            # validation keep them out of their test and validation sets)
            "gripper_names": sorted({s["gripper"] for s in m["shards"]}),
            "objects": len({i for s in m["shards"] for i in range(*s["objects"])}),
            "shards": counts["shards_done"],
            "total_grasps": grasps,
            "positive_rate": counts["positives"] / grasps if grasps else None,
        })
    return out


def data_manifest(data_dirs) -> list[dict]:
    """One entry per label folder: what `label_run` recorded in its summary*.json, or, for a run cut
    off before it wrote one, what its manifest*.json says of the finished shards."""
    out = []
    for folder in map(Path, data_dirs):
        summaries = sorted(folder.glob("summary*.json"))
        if not summaries:
            partial = _partial_entries(folder)
            if not partial:
                raise FileNotFoundError(f"{folder} has neither summary.json nor manifest.json: not a label_run folder")
            out += partial
            continue
        for path in summaries:
            s = json.loads(path.read_text())
            cfg = s.get("config", {})
            out.append({
                "folder": str(folder),
                "summary": path.name,
                "complete": True,
                "protocol": cfg.get("protocol_version"),
                "backend": s.get("backend"),
                "device": s.get("device"),
                "grippers": len(cfg.get("grippers", [])),
                "objects": len(cfg.get("objects", [])),
                "gripper_names": cfg.get("grippers"),
                "object_names": cfg.get("objects"),
                "grasps_per_pair": cfg.get("grasps_per_pair"),
                "total_grasps": s.get("total_grasps"),
                "positive_rate": s.get("positive_rate"),
                "per_family": s.get("per_family"),
                # over every call that labelled (a later no-op resume reports 0 at the top level)
                "grasps_per_second": s.get("labelling", s).get("grasps_per_second"),
                "wall_seconds": s.get("labelling", s).get("wall_seconds"),
            })
    return out


def onpolicy_manifest(onpolicy_dirs) -> list[dict]:
    """One entry per on-generator folder (`experiments.onpolicy`): its summary.json's counts and the
    checkpoint whose generator sampled it; for a run cut off before its summary (training reads
    the shards it finished), its manifest.json's running counts, marked "complete": False."""
    out = []
    for folder in map(Path, onpolicy_dirs):
        path = folder / "summary.json"
        if path.is_file():
            s = json.loads(path.read_text())
            out.append({
                "folder": str(folder),
                "source": "on_generator",
                "complete": True,
                "protocol": s.get("protocol_version"),
                "backend": s.get("backend"),
                "device": s.get("device"),
                "pairs": s.get("pairs"),
                "grasps_per_pair": s.get("grasps_per_pair"),
                "total_grasps": s.get("total_grasps"),
                "positive_rate": s.get("positive_rate"),
                "per_family": s.get("per_family"),
                "sampled_by": {"workdir": s.get("workdir"), "checkpoint_step": s.get("checkpoint_step")},
                "grasps_per_second": s.get("grasps_per_second"),
                "wall_seconds": s.get("wall_seconds"),
            })
            continue
        path = folder / "manifest.json"
        if not path.is_file():
            raise FileNotFoundError(f"{folder} has neither summary.json nor manifest.json: "
                                    "not an experiments.onpolicy folder")
        m = json.loads(path.read_text())
        counts = m["counts"]
        out.append({
            "folder": str(folder),
            "source": "on_generator",
            "complete": False,
            "protocol": m.get("protocol_version"),
            "backend": m.get("backend"),
            "shards": counts["shards_done"],
            "pairs": counts["pairs"],
            "grasps_per_pair": m.get("grasps_per_pair"),
            "total_grasps": counts["grasps"],
            "positive_rate": counts["positives"] / counts["grasps"] if counts["grasps"] else None,
            "sampled_by": {"workdir": m.get("workdir"), "checkpoint_step": m.get("checkpoint_step")},
        })
    return out


def _lineage(record: dict) -> str:
    """The MANIFEST line saying where a run's networks started, "" for a run from scratch."""
    source = record.get("init_from")
    if not source:
        return ""
    trained = record["train"].get("networks", ["generator", "discriminator"])
    kept = [n for n in ("generator", "discriminator") if n not in trained]
    fresh = source.get("fresh", [])
    parts = [f"started from `{source['workdir']}` step {source['step']}"]
    if fresh:
        parts.append(f"the {' and '.join(fresh)} from fresh parameters")
    if kept:
        parts.append(f"the {' and '.join(kept)} kept as that step's (not trained here)")
    return "- " + "; ".join(parts)


def training_hands(info: dict) -> list[str]:
    """The names of the hands an export's data manifest (model.json "info") says it trained on."""
    names = sorted({n for d in info.get("data", []) for n in (d.get("gripper_names") or [])})
    if not names:
        raise ValueError("the model's data manifest names no training hands (info.data[*].gripper_names)")
    return names


def fill_max_box_depth(folder) -> float:
    """Give the export in `folder` the deepest box of the hands its manifest names (module
    docstring); returns it (m). ValueError when a name is not a procedural or shipped hand, or the
    export already has one (the one its training recorded is kept)."""
    import procgrip
    from experiments.label import gripper_by_name, procedural_name
    from gxjax._src.sample import MODEL_FORMAT
    from gxjax._src.train import max_box_depth

    folder = Path(folder)
    path = folder / "model.json"
    record = json.loads(path.read_text())
    if record.get("format") != MODEL_FORMAT:
        raise ValueError(f"{path} is not an exported gxjax model (format {record.get('format')!r})")
    if record["model"].get("max_box_depth") is not None:
        raise ValueError(f"{path} already has max_box_depth {record['model']['max_box_depth']}")
    names = training_hands(record.get("info", {}))
    unknown = [n for n in names if procedural_name(n) is None and n not in procgrip.real_gripper_names()]
    if unknown:
        raise ValueError(f"{path}: the training hands {unknown} are neither procedural nor shipped, so their "
                         "descriptors are not known by name")
    depth = max_box_depth([gripper_by_name(n).descriptor for n in names])
    record["model"]["max_box_depth"] = depth
    record.setdefault("info", {})["max_box_depth_filled_from"] = names
    tmp = folder / "model.json.tmp"
    tmp.write_text(json.dumps(record, indent=1) + "\n")
    tmp.replace(path)
    manifest = folder / "MANIFEST.md"
    if manifest.is_file():  # beside the export's own lines, above the lineage of earlier models
        lines = manifest.read_text().splitlines()
        at = next((i + 1 for i, ln in enumerate(lines) if ln.startswith("- networks:")), len(lines))
        lines.insert(at, _depth_line(depth, f"filled in later from the {len(names)} hands the manifest names"))
        manifest.write_text("\n".join(lines) + "\n")
    return depth


def _depth_line(depth: float, how: str) -> str:
    return (f"- deepest training box: {depth:.4f} m (open box centre z; {how}); a deeper hand is "
            "presented to the networks moved forward along its approach axis to it")


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(prog="python -m experiments.ship", description=__doc__.splitlines()[0])
    p.add_argument("--workdir", type=Path, help="a training workdir")
    p.add_argument("--fill-max-box-depth", type=Path, metavar="EXPORT",
                   help="give an exported model from before it its training hands' deepest box "
                        "(module docstring), and do nothing else")
    p.add_argument("--out", type=Path, default=Path("gxjax/weights/default"))
    p.add_argument("--step", type=int, default=None, help="checkpoint step (default: the latest)")
    p.add_argument("--note", default="", help="free text for MANIFEST.md (hardware, wall time, command)")
    p.add_argument("--recentre-gripper", action="store_true",
                   help="switch the box frame on for a run trained without it (module docstring)")
    args = p.parse_args(argv)
    if args.fill_max_box_depth is not None:
        depth = fill_max_box_depth(args.fill_max_box_depth)
        print(f"{args.fill_max_box_depth}: max_box_depth {depth:.4f} m")
        return {"max_box_depth": depth}
    if args.workdir is None:
        p.error("--workdir is required (or --fill-max-box-depth EXPORT)")

    model = gxjax.load(args.workdir, step=args.step)
    switched = args.recentre_gripper and not model.config.recentre_gripper
    if switched:
        model = dataclasses.replace(model, config=dataclasses.replace(model.config, recentre_gripper=True))
    record = json.loads((args.workdir / "config.json").read_text())
    metrics = [json.loads(ln) for ln in (args.workdir / "metrics.jsonl").read_text().splitlines() if ln.strip()]
    last = [m for m in metrics if m["step"] <= model.step]
    evals = [m for m in last if any(k.startswith("eval") for k in m)]
    info = {
        "train_config": record["train"],
        "kappa_gen": record["kappa_gen"],
        "kappa_disc": record["kappa_disc"],
        "versions": record.get("versions"),
        "last_metrics": last[-1] if last else None,
        "last_eval": evals[-1] if evals else None,
        "data": data_manifest(record["data_dirs"]),
        "onpolicy": onpolicy_manifest(record.get("onpolicy_dirs", [])),
        "note": args.note,
        "recentre_gripper_switched_on_at_export": switched,
        "init_from": record.get("init_from"),
    }
    gxjax.save_model(model, args.out, info)
    lines = [
        "# The shipped gxjax model",
        "",
        f"- exported from `{args.workdir}` at step {model.step} (`python -m experiments.ship`)",
        (f"- networks: {json.dumps(record['train']['model']['gripper_encoding'])} gripper encoding, "
         f"{model.num_points} cloud points, kappa_gen {record['kappa_gen']:.3f}"),
        f"- note: {args.note}" if args.note else "",
        ("- box frame (`recentre_gripper`) switched on at export; the run trained in the base frame"
         if switched else ""),
        _lineage(record),
        (_depth_line(model.config.max_box_depth, "the run's training hands") if model.config.max_box_depth
         is not None else "- no deepest training box (a run from before it; `--fill-max-box-depth` gives one)"),
        "",
        "| label folder | protocol | backend | grippers | objects | grasps | positives |",
        "| --- | --- | --- | ---: | ---: | ---: | ---: |",
    ]
    for d in info["data"]:
        rate = d["positive_rate"]
        name = Path(d["folder"]).name + ("" if d["complete"] else f" (cut off: {d['shards']} shards)")
        lines.append(f"| {name} | {d['protocol']} | {d['backend']} | {d['grippers']} | "
                     f"{d.get('objects', '?')} | {d['total_grasps']} | {rate if rate is None else f'{rate:.3f}'} |")
    if info["onpolicy"]:
        lines += ["", "On-generator discriminator data (`experiments.onpolicy`):", "",
                  "| folder | sampled by | protocol | backend | pairs | grasps | positives |",
                  "| --- | --- | --- | --- | ---: | ---: | ---: |"]
        for d in info["onpolicy"]:
            by = d["sampled_by"]
            name = Path(d["folder"]).name + ("" if d["complete"] else f" (cut off: {d['shards']} shards)")
            lines.append(f"| {name} | {Path(str(by['workdir'])).name} step {by['checkpoint_step']} | "
                         f"{d['protocol']} | {d['backend']} | {d['pairs']} | {d['total_grasps']} | "
                         f"{'?' if d['positive_rate'] is None else format(d['positive_rate'], '.3f')} |")
    if info["last_eval"]:
        lines += ["", "Last evaluation on the held-out objects: `" + json.dumps(info["last_eval"]) + "`"]
    (args.out / "MANIFEST.md").write_text("\n".join(ln for ln in lines if ln is not None) + "\n")
    print(f"wrote {args.out} ({(args.out / 'params.msgpack').stat().st_size / 1e6:.1f} MB)")
    return info


if __name__ == "__main__":
    main()
