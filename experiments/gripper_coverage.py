"""Do the procedural grippers cover the real ones? (paper Fig. 5: swept-volume extents, fully open)

  python -m experiments.gripper_coverage --n 50 --out /tmp/coverage

Generates N procedural grippers (40% parallel_2f, 40% revolute_2f, 20% revolute_3f, seeds 0.. in
each family), loads every shipped real gripper, and writes into --out:
  coverage.png   scatter plots of the open-box extents (x-y, x-z, y-z) and a histogram per extent;
  coverage.md    per-family min / median / max of each open extent and of the half-open x ratio
                 (ext_half_x / ext_open_x), and per real gripper its values and whether each lies
                 inside the procedural [min, max] range (all families together);
  coverage.json  the same numbers, every gripper's descriptor, wall time, versions and the config.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

import procgrip

FRACTIONS = {"parallel_2f": 0.4, "revolute_2f": 0.4, "revolute_3f": 0.2}
COLOURS = {"parallel_2f": "tab:blue", "revolute_2f": "tab:green", "revolute_3f": "tab:purple"}
QUANTITIES = ("ext_x", "ext_y", "ext_z", "half_x_ratio")  # open-box extents (m) and a ratio


def family_counts(n: int) -> dict[str, int]:
    """N split over the families by `FRACTIONS` (largest remainders get the leftovers)."""
    raw = {f: n * w for f, w in FRACTIONS.items()}
    counts = {f: int(np.floor(v)) for f, v in raw.items()}
    for f in sorted(raw, key=lambda f: raw[f] - counts[f], reverse=True)[: n - sum(counts.values())]:
        counts[f] += 1
    return counts


def quantities(gripper: procgrip.Gripper) -> dict[str, float]:
    ext_open, _ = gripper.open_box
    ext_half, _ = gripper.half_box
    return {
        "ext_x": float(ext_open[0]),
        "ext_y": float(ext_open[1]),
        "ext_z": float(ext_open[2]),
        "half_x_ratio": float(ext_half[0] / ext_open[0]),
    }


def load_real() -> tuple[list[procgrip.Gripper], list[str]]:
    grippers, notes = [], []
    for name in procgrip.real_gripper_names():
        try:
            grippers.append(procgrip.real_gripper(name))
        except Exception as err:  # noqa: BLE001 - report a broken asset, keep the benchmark
            notes.append(f"real gripper {name!r} failed to load: {type(err).__name__}: {err}")
    return grippers, notes


def summarise(values: np.ndarray) -> dict[str, float]:
    return {"min": float(values.min()), "median": float(np.median(values)), "max": float(values.max())}


def coverage_stats(proc: list[dict], real: list[dict]) -> dict:
    """Per-family and overall min/median/max, and per real gripper whether it is inside the range."""
    stats: dict[str, dict] = {}
    groups = {f: [r for r in proc if r["family"] == f] for f in FRACTIONS}
    groups["all procedural"] = proc
    for group, rows in groups.items():
        if rows:
            stats[group] = {"n": len(rows)}
            stats[group] |= {q: summarise(np.array([r[q] for r in rows])) for q in QUANTITIES}
    overall = stats["all procedural"]
    covered = []
    for r in real:
        inside = {q: bool(overall[q]["min"] <= r[q] <= overall[q]["max"]) for q in QUANTITIES}
        same = stats.get(r["family"])
        inside_family = None
        if same is not None:
            inside_family = {q: bool(same[q]["min"] <= r[q] <= same[q]["max"]) for q in QUANTITIES}
        covered.append(
            {
                "name": r["name"],
                "family": r["family"],
                "values": {q: r[q] for q in QUANTITIES},
                "covered": inside,
                "covered_all_open_extents": all(inside[q] for q in QUANTITIES[:3]),
                "covered_by_same_family": inside_family,
            }
        )
    return {"families": stats, "real": covered}


def _fmt(q: str, v: float) -> str:
    return f"{v:.2f}" if q == "half_x_ratio" else f"{1000 * v:.1f}"


def markdown(result: dict) -> str:
    lines = [
        "### Procedural swept volume, fully open (extents in mm; half_x_ratio = ext_half_x / ext_open_x)",
        "",
        "| family | n | " + " | ".join(f"{q} min / med / max" for q in QUANTITIES) + " |",
        "| --- | ---: | " + " | ".join("---" for _ in QUANTITIES) + " |",
    ]
    for fam, s in result["families"].items():
        cells = [" / ".join(_fmt(q, s[q][k]) for k in ("min", "median", "max")) for q in QUANTITIES]
        lines.append(f"| {fam} | {s['n']} | " + " | ".join(cells) + " |")
    lines += ["", "### Real grippers against the procedural [min, max] range (all families)", ""]
    if not result["real"]:
        lines.append("(no real grippers available)")
    else:
        lines += [
            "| real gripper | family | " + " | ".join(QUANTITIES) + " | covered | covered by same family |",
            "| --- | --- | " + " | ".join("---:" for _ in QUANTITIES) + " | --- | --- |",
        ]
        for r in result["real"]:
            mark = lambda d: "-" if d is None else (  # noqa: E731
                "yes" if all(d.values()) else "no: " + ", ".join(q for q in QUANTITIES if not d[q])
            )
            vals = " | ".join(_fmt(q, r["values"][q]) for q in QUANTITIES)
            covered, by_family = mark(r["covered"]), mark(r["covered_by_same_family"])
            lines.append(f"| {r['name']} | {r['family']} | {vals} | {covered} | {by_family} |")
        n_cov = sum(r["covered_all_open_extents"] for r in result["real"])
        lines += ["", f"{n_cov} of {len(result['real'])} real grippers have all three open extents covered."]
    return "\n".join(lines) + "\n"


def plot(proc: list[dict], real: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(15, 9))
    pairs = (("ext_x", "ext_y"), ("ext_x", "ext_z"), ("ext_y", "ext_z"))
    for ax, (a, b) in zip(axes[0], pairs):
        for fam in FRACTIONS:
            rows = [r for r in proc if r["family"] == fam]
            if rows:
                ax.scatter(
                    [1000 * r[a] for r in rows], [1000 * r[b] for r in rows], s=22, alpha=0.75,
                    color=COLOURS[fam], label=f"{fam} ({len(rows)})",
                )
        for r in real:
            xy = (1000 * r[a], 1000 * r[b])
            ax.scatter(*xy, marker="*", s=160, color="tab:red", edgecolor="black", zorder=5)
            ax.annotate(r["name"], xy, fontsize=7, xytext=(4, 4), textcoords="offset points")
        ax.set_xlabel(f"open {a} (mm)")
        ax.set_ylabel(f"open {b} (mm)")
        ax.grid(alpha=0.3)
    if real:
        axes[0, 0].scatter(
            [], [], marker="*", s=160, color="tab:red", edgecolor="black", label=f"real ({len(real)})"
        )
    axes[0, 0].legend(fontsize=8)
    for ax, q in zip(axes[1], ("ext_x", "ext_y", "ext_z")):
        everything = [1000 * r[q] for r in proc + real]
        bins = np.linspace(min(everything), max(everything), 21)
        ax.hist(
            [[1000 * r[q] for r in proc if r["family"] == f] for f in FRACTIONS], bins=bins, stacked=True,
            color=[COLOURS[f] for f in FRACTIONS], label=list(FRACTIONS), alpha=0.8,
        )
        for r in real:
            ax.axvline(1000 * r[q], color="tab:red", lw=1.2, alpha=0.8)
        ax.set_xlabel(f"open {q} (mm)  (red lines: real grippers)")
        ax.set_ylabel("procedural grippers")
        ax.grid(alpha=0.3)
    axes[1, 0].legend(fontsize=8)
    fig.suptitle(f"Swept volume of the fully open gripper: {len(proc)} procedural, {len(real)} real")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m experiments.gripper_coverage", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--n", type=int, default=50, help="procedural grippers (default: %(default)s)")
    parser.add_argument("--out", default="coverage", help="output folder (default: %(default)s)")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    counts = family_counts(args.n)
    proc, failures = [], []
    t0 = time.perf_counter()
    for fam, count in counts.items():
        for seed in range(count):
            try:
                g = procgrip.generate(fam, seed)
            except procgrip.GripperError as err:
                failures.append(f"{fam} seed {seed}: {err}")
                continue
            row = {"name": g.name, "family": g.family, "seed": seed, "descriptor": list(g.swept_volume)}
            proc.append(row | quantities(g))
    gen_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    real_grippers, notes = load_real()
    real = [
        {"name": g.name, "family": g.family, "descriptor": list(g.swept_volume)} | quantities(g)
        for g in real_grippers
    ]
    real_s = time.perf_counter() - t0
    for note in notes + failures:
        print(f"note: {note}", file=sys.stderr)
    if not proc:
        print("error: no procedural gripper could be generated", file=sys.stderr)
        return 2

    result = coverage_stats(proc, real)
    plot(proc, real, out / "coverage.png")
    table = markdown(result)
    (out / "coverage.md").write_text(table)
    wall = time.perf_counter() - start
    import matplotlib
    import mujoco

    report = {
        "config": {"n": args.n, "fractions": FRACTIONS, "counts": counts, "out": str(out)},
        "wall_s": wall,
        "generate_s": gen_s,
        "real_load_s": real_s,
        "throughput_grippers_per_s": len(proc) / gen_s if gen_s > 0 else None,
        "device": platform.processor() or platform.machine(),
        "versions": {
            "python": platform.python_version(),
            "mujoco": mujoco.__version__,
            "numpy": np.__version__,
            "matplotlib": matplotlib.__version__,
        },
        "notes": notes,
        "failures": failures,
        **result,
        "procedural": proc,
        "real_grippers": real,
    }
    tmp = out / ".coverage.json.tmp"
    tmp.write_text(json.dumps(report, indent=1) + "\n")
    tmp.replace(out / "coverage.json")
    print(table)
    print(f"wrote {out / 'coverage.png'}, {out / 'coverage.md'}, {out / 'coverage.json'}")
    print(
        f"wall time {wall:.2f} s (generating {len(proc)} procedural grippers {gen_s:.2f} s, "
        f"loading {len(real)} real {real_s:.2f} s)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
