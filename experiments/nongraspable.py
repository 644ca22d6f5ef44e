"""Non-graspable check: does the discriminator score a cube wider than the gripper's opening below one that fits?

  python -m experiments.nongraspable --model DIR --out OUT [--families parallel_2f,revolute_2f,revolute_3f]
      [--seed-offset 25] [--real franka_panda,...] [--grasps 64] [--points 2048] [--seed 0] [--repeats 5]

Grippers: one procedural gripper per family in `--families`, procgrip seed `--seed-offset` (25: out of
the training sets of `experiments.label.make_grippers`, as in `experiments.evaluate`), plus the
real grippers named by `--real`.

Cubes, per gripper: the maximum opening is the widest side of the gripper's fully open box in its
closing plane, max(open_box extents x, y) (m; x is the closing axis, so for two fingers it is the
stroke). Every cross-section of a cube is at least its side wide, so a cube of side
`--wide-factor` (default 1.5) x that opening cannot be held by any grasp; a cube of side
`--fit-fraction` (default 0.5) x the open box's x extent fits between the fingers with room to
spare. Each cloud is `--points` samples, uniform over the cube's surface, centred at the origin
(object frame = cloud frame, z up), deterministic in `--seed`.

Scores: `gxjax.sample(model, cloud, gripper, key, num_grasps=--grasps, topk=--grasps, planner=--planner)`
(object filter at `--object-margin`, or off with `--no-object-filter`: with it a wide cube keeps only
the proposals whose open hand clears the cube; kept grasps spread `--min-separation` apart, as
`gxjax.sample` does by default);
each grasp's score is the discriminator's success probability in [0, 1]. Each cube is drawn
`--repeats` times (default 5), every draw with its own key and cloud, and the scores are pooled:
a wide cube often keeps only the 5-30 proposals that clear it, so one draw's mean moves by about
0.08 with the key (the shipped model on franka_panda's wide cube: 0.28-0.56 over 11 keys, two of
them above 0.5), and a verdict on one draw is the key's as much as the model's. Per cube: n
(grasps returned, all draws), mean, max and share above 0.5 of the pooled scores (NaN / null when
n = 0), and draw_means / draw_n, each draw's own mean (NaN for a draw without grasps) and count.
`--repeats 1` is the single draw of the records before the nineteenth session.

Rule (per gripper): pass when the wide cube's scores are clearly lower, i.e. mean(wide) < mean(fit)
and mean(wide) < 0.5; a wide cube that gets no grasp at all (n = 0) while the fitting cube gets some
also passes (nothing proposed is the right answer). The check passes when every gripper passes.
It is meaningful only for a trained model: a barely trained one scores both cubes about alike.

--simulate (C backend, `--threads`): the cubes become objects (`mjx_label.Object.from_mesh`, the
default density, so the wide cube weighs what a solid of that size would) and every proposed grasp
is labelled by the labeller's protocol. That tests the premise: a hand whose fingertips pinch a
cube's edge or corner can hold a cube wider than its opening, and then high scores on the wide cube
are the discriminator being right. Per cube, "sim": {"success_rate" (share of the proposed grasps
held), "precision_above_0.5" (share held among those scored above 0.5; NaN when none is), "mass"
(kg)}. The rule does not read them: it is the issue's check on the scores; the simulated rates say
whether a failed check is a wrong score. At the default density a wide cube weighs 0.25-1.6 kg and
a fitting one 1-60 g; `--density` (kg/m^3) sets both, so a light wide cube tests size alone.

Outputs in OUT: nongraspable.json {"config", "rule", "grippers": {name: {"family", "max_opening",
"fit_side", "wide_side" (m), "fit": stats, "wide": stats, "pass"[, "sim": {"fit", "wide"}]}}, "pass"}
(NaN as null; stats as above, draw_means and draw_n included) and nongraspable.md (one row per gripper and
cube, with the range of the draws' means).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

import procgrip
from gxjax._src.sample import DEFAULT_PLANNER, PLANNERS

FAMILIES = ("parallel_2f", "revolute_2f", "revolute_3f")
THRESHOLD = 0.5  # a score above it is a predicted success


def max_opening(gripper) -> float:
    """Widest open-box side in the closing plane, max(extents x, y) of `gripper.open_box` (m)."""
    ext = np.asarray(gripper.open_box[0], np.float64)
    return float(max(ext[0], ext[1]))


def cube_cloud(side: float, n: int, seed: int) -> np.ndarray:
    """(n, 3) points uniform over the surface of an axis-aligned cube of `side` m centred at the origin."""
    if not side > 0 or n < 1:
        raise ValueError(f"side must be > 0 and n >= 1, got side={side}, n={n}")
    rng = np.random.default_rng(seed)
    p = rng.uniform(-0.5, 0.5, (n, 3))
    axis = rng.integers(0, 3, n)  # six faces of equal area: pick an axis, then a sign
    p[np.arange(n), axis] = np.where(rng.random(n) < 0.5, -0.5, 0.5)
    return p * float(side)


def score_stats(scores) -> dict:
    """{"n", "mean", "max", "share_above_0.5"} of (K,) scores in [0, 1]; NaN statistics for K = 0."""
    s = np.asarray(scores, np.float64).ravel()
    if len(s) == 0:
        return {"n": 0, "mean": math.nan, "max": math.nan, "share_above_0.5": math.nan}
    return {
        "n": len(s),
        "mean": float(s.mean()),
        "max": float(s.max()),
        "share_above_0.5": float(np.mean(s > THRESHOLD)),
    }


def verdict(fit: dict, wide: dict) -> bool:
    """The rule of the module docstring on two `score_stats` results."""
    if wide["n"] == 0:
        return fit["n"] > 0
    if fit["n"] == 0:
        return False
    return bool(wide["mean"] < fit["mean"] and wide["mean"] < THRESHOLD)


def cube_object(side: float, name: str, density: float | None = None):
    """The `mjx_label.Object` of an axis-aligned cube of `side` m centred at the origin (the frame of
    `cube_cloud`), made through the mesh import a user's object takes; `density` kg/m^3 (None:
    the import's default)."""
    import tempfile

    import trimesh

    import mjx_label

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"{name}.obj"
        trimesh.creation.box(extents=(side, side, side)).export(path)
        return mjx_label.Object.from_mesh(
            path, name=name, **({} if density is None else {"density": float(density)}))


def simulated_stats(gripper, side: float, poses, scores, threads: int | None = None,
                    density: float | None = None) -> dict:
    """{"success_rate", "precision_above_0.5", "mass"} of (K, 4, 4) grasp `poses` (cube frame) with
    (K,) `scores` on a cube of `side` m and `density` kg/m^3 (None: the import's default),
    labelled by the C backend (module docstring, --simulate)."""
    import mjx_label

    obj = cube_object(side, f"cube_{side * 1000:.1f}mm", density)
    poses, scores = np.asarray(poses, np.float64), np.asarray(scores, np.float64)
    if len(poses) == 0:
        return {"success_rate": math.nan, "precision_above_0.5": math.nan, "mass": float(obj.mass)}
    held = np.asarray(mjx_label.label_grasps(gripper, obj, poses, backend="c", threads=threads).success, bool)
    above = scores > THRESHOLD
    return {
        "success_rate": float(held.mean()),
        "precision_above_0.5": float(held[above].mean()) if above.any() else math.nan,
        "mass": float(obj.mass),
    }


def check_gripper(
    model,
    gripper,
    key,
    grasps: int,
    points: int,
    seed: int,
    planner: str = DEFAULT_PLANNER,
    wide_factor: float = 1.5,
    fit_fraction: float = 0.5,
    simulate: bool = False,
    threads: int | None = None,
    object_margin: float | None = None,
    min_separation: float = 0.0,
    density: float | None = None,
    repeats: int = 1,
) -> dict:
    """The per-gripper record of nongraspable.json: each cube sampled `repeats` times with
    independent keys and clouds, the scores pooled (module docstring); with `simulate` the pooled
    proposals are also labelled on the cubes."""
    import jax

    import gxjax
    from experiments.evaluate import object_filter_kwargs

    opening = max_opening(gripper)
    sides = {"fit": fit_fraction * float(np.asarray(gripper.open_box[0])[0]), "wide": wide_factor * opening}
    row = {
        "family": gripper.family,
        "max_opening": opening,
        "fit_side": sides["fit"],
        "wide_side": sides["wide"],
    }
    for i, (which, side) in enumerate(sides.items()):
        draw_poses, draw_scores = [], []
        for r in range(repeats):
            # draw r of cube i takes key and cloud seed i + 2r: draw 0 is the single draw of earlier records
            g = gxjax.sample(
                model,
                cube_cloud(side, points, seed + i + 2 * r),
                gripper,
                jax.random.fold_in(key, i + 2 * r),
                num_grasps=grasps,
                topk=grasps,
                planner=planner,
                min_separation=min_separation,
                **object_filter_kwargs(object_margin),
            )
            draw_poses.append(np.asarray(g.poses, np.float64).reshape(-1, 4, 4))
            draw_scores.append(np.asarray(g.scores, np.float64).ravel())
        poses, scores = np.concatenate(draw_poses), np.concatenate(draw_scores)
        row[which] = score_stats(scores) | {"draw_means": [score_stats(s)["mean"] for s in draw_scores],
                                            "draw_n": [len(s) for s in draw_scores]}
        if simulate:
            row.setdefault("sim", {})[which] = simulated_stats(gripper, side, poses, scores, threads, density)
    row["pass"] = verdict(row["fit"], row["wide"])
    return row


def _cell(x) -> str:
    return "nan" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.3f}"


def _draw_range(means) -> str:
    """'lo-hi' of the draws' means (NaN draws left out), one value for one draw, 'nan' for none."""
    finite = [m for m in means if m is not None and not math.isnan(m)]
    if not finite:
        return "nan"
    lo, hi = min(finite), max(finite)
    return _cell(lo) if len(finite) == 1 else f"{_cell(lo)}-{_cell(hi)}"


def markdown(record: dict) -> str:
    lines = [
        f"# Non-graspable check: {'pass' if record['pass'] else 'fail'}",
        "",
        record["rule"],
        "",
    ]
    simulated = any("sim" in r for r in record["grippers"].values())
    extra = " simulated success | held among > 0.5 | mass (kg) |" if simulated else ""
    lines += [
        "| gripper | family | cube | side (m) | n | mean | draw means | max | share > 0.5 | pass |" + extra,
        "|---|---|---|---:|---:|---:|---:|---:|---:|---|" + ("---:|---:|---:|" if simulated else ""),
    ]
    for name, r in record["grippers"].items():
        for which in ("fit", "wide"):
            s = r[which]
            row = (
                f"| {name} | {r['family']} | {which} | {r[which + '_side']:.4f} | {s['n']} | {_cell(s['mean'])} "
                f"| {_draw_range(s.get('draw_means', []))} | {_cell(s['max'])} | {_cell(s['share_above_0.5'])} | {'yes' if r['pass'] else 'no'} |"
            )
            if simulated:
                m = r["sim"][which]
                row += f" {_cell(m['success_rate'])} | {_cell(m['precision_above_0.5'])} | {m['mass']:.3f} |"
            lines.append(row)
    return "\n".join(lines) + "\n"


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m experiments.nongraspable", description=__doc__.split("\n")[0])
    p.add_argument("--model", required=True, help="a training workdir or exported model")
    p.add_argument("--out", required=True)
    p.add_argument(
        "--families", default=",".join(FAMILIES), help="procedural families, one gripper each ('' for none)"
    )
    p.add_argument("--seed-offset", type=int, default=25, help="procgrip seed of the procedural grippers")
    p.add_argument("--real", default="", help="real gripper names, comma separated")
    p.add_argument("--grasps", type=int, default=64, help="grasps sampled (and kept) per cube")
    p.add_argument("--points", type=int, default=2048, help="cloud points per cube")
    p.add_argument("--planner", choices=PLANNERS, default=DEFAULT_PLANNER)
    p.add_argument("--wide-factor", type=float, default=1.5, help="wide side / max opening (> 1)")
    p.add_argument(
        "--fit-fraction", type=float, default=0.5, help="fitting side / open box x extent (in (0, 1))"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--repeats", type=int, default=5,
                   help="independent draws per cube (key and cloud), their scores pooled (module docstring)")
    from experiments.evaluate import (
        add_min_separation_argument,
        add_object_filter_arguments,
        check_min_separation,
        object_margin_of,
    )

    add_object_filter_arguments(p)
    add_min_separation_argument(p)
    p.add_argument("--simulate", action="store_true", help="also label the proposals on the cubes (C backend)")
    p.add_argument("--threads", type=int, default=None, help="--simulate's rollout threads (default all cores)")
    p.add_argument("--density", type=float, default=None,
                   help="--simulate's cube density, kg/m^3 (default: the mesh import's); a low one makes the wide "
                        "cube as light as the fitting one, so only its size is tested")
    args = p.parse_args(argv)
    if args.grasps < 1 or args.points < 1 or args.repeats < 1:
        p.error("--grasps, --points and --repeats must be >= 1")
    if not args.wide_factor > 1.0:
        p.error("--wide-factor must be > 1 (the wide cube must exceed the opening)")
    if not 0.0 < args.fit_fraction < 1.0:
        p.error("--fit-fraction must be in (0, 1)")
    families = [f.strip() for f in args.families.split(",") if f.strip()]
    unknown = sorted(set(families) - set(procgrip.family_names()))
    if unknown:
        p.error(f"unknown families {unknown}; choose from {procgrip.family_names()}")
    if args.seed_offset < 0:
        p.error("--seed-offset must be >= 0")
    args.families = families
    args.real = [r.strip() for r in args.real.split(",") if r.strip()]
    unknown = sorted(set(args.real) - set(procgrip.real_gripper_names()))
    if unknown:
        p.error(f"unknown real grippers {unknown}; choose from {procgrip.real_gripper_names()}")
    if not families and not args.real:
        p.error("no gripper: give --families or --real")
    args.object_margin = object_margin_of(p, args)
    check_min_separation(p, args.min_separation)
    if args.density is not None and not (math.isfinite(args.density) and args.density > 0):
        p.error(f"--density must be a positive number of kg/m^3, got {args.density}")
    if args.density is not None and not args.simulate:
        p.error("--density goes with --simulate")
    return args


def main(argv=None) -> dict:
    args = parse_args(argv)
    import jax

    import gxjax

    model = gxjax.load(args.model)
    grippers = [procgrip.generate(f, args.seed_offset) for f in args.families]
    grippers += [procgrip.real_gripper(name) for name in args.real]
    key = jax.random.key(args.seed)
    rows = {
        g.name: check_gripper(
            model,
            g,
            jax.random.fold_in(key, i),
            args.grasps,
            args.points,
            args.seed,
            args.planner,
            args.wide_factor,
            args.fit_fraction,
            args.simulate,
            args.threads,
            args.object_margin,
            args.min_separation,
            args.density,
            args.repeats,
        )
        for i, g in enumerate(grippers)
    }
    record = {
        "config": {"cli": vars(args), "model": model.source, "step": model.step},
        "rule": f"per gripper: mean(wide) < mean(fit) and mean(wide) < {THRESHOLD} (or no grasp on the wide cube); "
        "pass when every gripper passes",
        "grippers": rows,
        "pass": all(r["pass"] for r in rows.values()),
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from experiments.evaluate import json_safe

    (out / "nongraspable.json").write_text(json.dumps(json_safe(record), indent=1) + "\n")
    (out / "nongraspable.md").write_text(markdown(record))
    print((out / "nongraspable.md").read_text())
    return record


if __name__ == "__main__":
    main()
