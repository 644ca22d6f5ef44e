"""Latency of `gxjax.sample` (whole call: input checks, outlier filter, resampling, experts,
discriminator ranking, top-k), for 200 and 2000 grasps, MoE on and off, compile time apart.

Rows "diffusion" and "moe" take a raw descriptor (no object filter: what the official release
does); row "moe+object" takes a procedural parallel gripper with the object filter on (its grid
is built before the timed calls: once per gripper in a process); row "moe_antipodal+object" is the
same with the antipodal expert (`gxjax.sample`'s default since the twenty-sixth session), and
"moe_antipodal+object_3f" the same for a procedural three-finger hand, which gets four times the
antipodal candidates (`ANTIPODAL_SHARES`).

  python -m experiments.bench_sample --workdir runs/small --out out/bench_sample
  python -m experiments.bench_sample --preset full --out out/bench_sample   # untrained weights

Without --workdir the preset's networks are initialised at random (kappa 4). Speed depends on the
weights only through the coverage top-k (`gxjax.sample`'s default selection), whose loop ends once
the candidates are covered: a trained generator's samples crowd onto graspable regions and are
covered in fewer steps than random networks' scattered ones, so the random rows were the slower
in the twenty-ninth session (BUILD_NOTES.md); `--workdir gxjax/weights/default` times the shipped
model. `--matmul-precision` is `gxjax.sample`'s (full float32 by default; "tensorfloat32" is JAX's
own default on an Ampere-or-later GPU). The cloud is a 3000-point box surface. Median of --repeats calls after one warm-up call per
configuration; results to <out>/bench_sample.json and a Markdown table.

Each row also splits a call into its three stages, timed apart on the same inputs (medians):
host preparation (on the CPU backend: checks, outlier filter, resampling, numpy/scipy; on an
accelerator: the checks and the padding, the filter and resampling being the core's), the jitted
core (experts, discriminator, top-k; to `block_until_ready`) and the host-side result filter, so
a latency above target says which stage to work on. The "moe+object" row's core is split further
(`core_parts_seconds`, `core_parts`, which `tools/diagnostics/default_planner_parts.py` runs for
the default planner): the generator alone (reverse chain, given the shared FPS centres), the box
expert alone, the shared FPS pass alone, the discriminator alone on the real moe candidates, the
generator's conditioning alone (its PointNet++ pass and gripper MLP, computed once per call before
the reverse chain), the object filter, the spread-out top-k and the coverage top-k (the default
selection) alone on the same candidates and their scores (`gxjax.sample`'s default
`min_separation`), and the encoder's first farthest-point-sampling level alone at a few loop
unrolls. Since the thirty-fifth session the parts use the hand's own descriptor and its real
candidates (before: the raw descriptor's, the discriminator on tiled generator poses, the generator
with its own FPS pass). The host preparation is split too
(`host_parts_seconds`: the input checks, and the host path's parts: the key's seed, the outlier
filter's neighbour search on the device and on the host, the whole of `prepare_points`).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import jax
import numpy as np

import gxjax
import procgrip
from gxjax._src import antipodal, encoders, experts, models
from gxjax._src import sample as sample_mod
from gxjax._src.sample import Model
from gxjax._src.train import TrainConfig
from mjx_label._src.shards import atomic_write_text

FPS_UNROLLS = (1, 8, 32)
DESCRIPTOR = np.array([0.08, 0.02, 0.02, 0.0, 0.0, 0.1, 0.04, 0.02, 0.02, 0.0, 0.0, 0.1], np.float32)


def box_cloud(n: int = 3000, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    half = np.array([0.03, 0.02, 0.04])
    p = rng.uniform(-1, 1, (n, 3)) * half
    face = rng.integers(0, 3, n)
    p[np.arange(n), face] = np.sign(p[np.arange(n), face]) * half[face]
    return p


def stages(model, cloud, gripper, n: int, planner: str, repeats: int,
           matmul_precision: str = sample_mod.MATMUL_PRECISION) -> dict:
    """Median seconds of `gxjax.sample`'s three stages (module docstring), called as `sample` calls them."""
    times = {"host_prepare": [], "core": [], "result_filter": []}
    for r in range(repeats):
        t0 = time.perf_counter()
        one = sample_mod._prepare(model, cloud, gripper, jax.random.key(r + 1))
        t1 = time.perf_counter()
        args, kwargs = sample_mod._core_arguments(model, one, n, n, planner, matmul_precision=matmul_precision)
        out = jax.block_until_ready(sample_mod._core(*args, **kwargs))
        t2 = time.perf_counter()
        sample_mod._grasps(*sample_mod._unpack_rows(out), one.opening, None)
        t3 = time.perf_counter()
        for stage, seconds in zip(times, (t1 - t0, t2 - t1, t3 - t2)):
            times[stage].append(seconds)
    return {k: float(np.median(v)) for k, v in times.items()}


def _median_call(fn, repeats: int) -> float:
    jax.block_until_ready(fn(0))  # compile
    times = []
    for r in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(r + 1))
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def median_ms(fn, repeats: int = 20) -> float:
    """fn(r) -> arrays, r an int that changes per call (so no result is reused): the median of
    `repeats` warm calls after one compiling call, in milliseconds. The diagnostics' timer."""
    return round(1000 * _median_call(fn, repeats), 3)


def core_parts(model, cloud, n: int, repeats: int, gripper=DESCRIPTOR, planner: str = "moe") -> dict:
    """Median seconds of the core's parts, each jitted alone (module docstring), on what a `planner`
    call of `n` grasps for `gripper` (a procgrip.Gripper, with its object filter, or a raw descriptor)
    scores: the generator's n poses, the box expert's and, for an antipodal planner, the antipodal
    expert's, as `sample_mod._core` builds them. Also the candidate count and the coverage top-k's
    loop iterations on these candidates (`coverage_steps`, which depend on how they crowd)."""
    if planner not in ("moe", "moe_antipodal"):
        raise ValueError(f"core_parts times the mixture planners' parts, not {planner!r}")
    jnp = jax.numpy
    cfg, params = model.config, model.params
    one = sample_mod._prepare(model, cloud, gripper, jax.random.key(0), on_device=False)
    pts = jnp.asarray(one.cloud)
    desc, fam = jnp.asarray(one.descriptor), jnp.int32(one.family)
    num_antipodal = sample_mod.antipodal_count(planner, n, one.family)
    centred = jax.jit(lambda k: models.shared_centres(params, cfg, pts[None] + 0.0 * k))
    centres = centred(0.0)
    gen = jax.jit(lambda k: models.generate(params, cfg, pts[None], desc[None], fam[None], k, n, centres)[0])
    box = jax.jit(lambda k: experts.obb_candidates(pts + 0.0 * k, desc))
    anti = jax.jit(lambda k: antipodal.antipodal_candidates(pts, desc, fam, k, num_antipodal))
    generated = gen(jax.random.key(0))
    box_poses, box_ok = box(0.0)
    candidates, valid = [generated, box_poses], [jnp.ones(n, bool), box_ok]
    parts = {"generator": _median_call(lambda r: gen(jax.random.key(r)), repeats),
             "obb_expert": _median_call(lambda r: box(float(r)), repeats)}
    if num_antipodal:
        pairs, pairs_ok = anti(jax.random.key(1))
        candidates.append(pairs)
        valid.append(pairs_ok)
        parts["antipodal_expert"] = _median_call(lambda r: anti(jax.random.key(r)), repeats)
    poses, valid = jnp.concatenate(candidates), jnp.concatenate(valid)
    parts["discriminator_candidates"] = int(poses.shape[0])
    parts["shared_centres"] = _median_call(lambda r: centred(float(r)), repeats)
    disc = jax.jit(lambda k: models.score(params, cfg, pts[None] + 0.0 * k, desc[None], fam[None], poses[None],
                                          centres)[0])
    parts["discriminator"] = _median_call(lambda r: disc(float(r)), repeats)
    if cfg.disc_local_bins:
        view = jax.jit(lambda k: models.grasp_occupancy(pts[None] + 0.0 * k, poses[None], desc[None],
                                                        cfg.disc_local_bins, cfg.disc_local_extent))
        parts["grasp_occupancy"] = _median_call(lambda r: view(float(r)), repeats)
    denoiser = models.Denoiser(cfg)
    condition = jax.jit(lambda k: denoiser.apply(params["generator"], pts[None] + 0.0 * k, desc[None], fam[None],
                                                 centres, method=models.Denoiser.condition))
    parts["generator_condition"] = _median_call(lambda r: condition(float(r)), repeats)
    grid, lower, voxel, filter_on = one.occupancy
    if bool(filter_on):
        free = jax.jit(lambda k: experts.object_collision_free(poses, pts + 0.0 * k, grid, lower, voxel))
        parts["object_filter"] = _median_call(lambda r: free(float(r)), repeats)
        valid = valid & free(0.0)
    # the top-k selections on the real candidates and their scores: their rounds depend on how the
    # candidates crowd, so tiled copies would not do
    logits = jnp.where(valid, disc(0.0), -jnp.inf)
    centre = poses[:, :3, 3]
    for name, choose in (("spread_top_k", experts.spread_top_k), ("coverage_top_k", experts.coverage_top_k)):
        select = jax.jit(lambda k, c=choose: c(centre + 0.0 * k, logits, n, sample_mod.MIN_SEPARATION))
        parts[name] = _median_call(lambda r, f=select: f(float(r)), repeats)
    parts["coverage_steps"] = int(experts._coverage_picks(centre, logits, n, sample_mod.MIN_SEPARATION,
                                                          experts.COVERAGE_SHARPNESS)[2])
    # the encoder's first FPS level alone, by loop unroll: a GPU pays per loop iteration
    for unroll in FPS_UNROLLS:
        fps = jax.jit(lambda k, u=unroll: encoders.farthest_point_sample(pts[None] + 0.0 * k,
                                                                        cfg.pointnet.num_centroids[0], unroll=u))
        parts[f"fps_unroll{unroll}"] = _median_call(lambda r, f=fps: f(float(r)), repeats)
    return parts


def host_parts(model, cloud, repeats: int) -> dict:
    """Median seconds of the host preparation's parts on the same inputs: the input checks
    (`sample.check_points`: all an accelerator's `gxjax.sample` does to the cloud on the host, its
    filter and resampling run in the jitted core), and the host path's parts: the key's seed for the
    resampling (a device op and a copy back), the outlier statistic (`sample.neighbour_distance`)
    on the device and on the host's k-d tree, and the checks, filter and resampling together
    (`sample.prepare_points`, which takes the device's search when JAX has an accelerator)."""
    points = np.asarray(cloud, np.float64)
    return {
        "check_points": _median_call(lambda r: sample_mod.check_points(points), repeats),
        "key_seed": _median_call(lambda r: sample_mod._seed(jax.random.key(r)), repeats),
        "neighbours_device": _median_call(lambda r: sample_mod.neighbour_distance(points, on_device=True), repeats),
        "neighbours_host": _median_call(lambda r: sample_mod.neighbour_distance(points, on_device=False), repeats),
        "prepare_points": _median_call(lambda r: sample_mod.prepare_points(points, model.num_points,
                                                                           np.random.default_rng(r)), repeats),
    }


def _write_json(path: Path, rows: list[dict], complete: bool) -> None:
    atomic_write_text(path, json.dumps({"host": platform.node(), "complete": complete, "results": rows}, indent=1)
                      + "\n")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.bench_sample", description=__doc__.splitlines()[0])
    parser.add_argument("--workdir", type=Path, default=None, help="a training workdir (default: random weights)")
    parser.add_argument("--preset", default="full", choices=["ci", "small", "full"])
    parser.add_argument("--grasps", type=int, nargs="+", default=[200, 2000])
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--out", type=Path, default=Path("out/bench_sample"))
    parser.add_argument("--matmul-precision", default=sample_mod.MATMUL_PRECISION, choices=sample_mod.MATMUL_PRECISIONS,
                        help="gxjax.sample's matmul_precision; the core's parts run under the same")
    args = parser.parse_args(argv)
    with jax.default_matmul_precision(args.matmul_precision):
        return _bench(args)


def _bench(args) -> int:
    if args.workdir is not None:
        model = gxjax.load(args.workdir)
    else:
        cfg = TrainConfig.preset(args.preset)
        model = Model(params=models.init_params(cfg.model, jax.random.key(0), 4.0, 4.0), config=cfg.model,
                      num_points=cfg.data.num_points, source=f"random {args.preset}")
    cloud = box_cloud()
    hand = procgrip.generate("parallel_2f", 0)
    three_finger = procgrip.generate("revolute_3f", 0)
    t0 = time.perf_counter()
    sample_mod._occupancy(hand, sample_mod.OBJECT_MARGIN)
    grid_seconds = time.perf_counter() - t0
    sample_mod._occupancy(three_finger, sample_mod.OBJECT_MARGIN)
    rows = []
    args.out.mkdir(parents=True, exist_ok=True)
    precision = args.matmul_precision
    for n in args.grasps:
        for name, planner, gripper in (("diffusion", "diffusion", DESCRIPTOR), ("moe", "moe", DESCRIPTOR),
                                       ("moe+object", "moe", hand), ("moe_antipodal+object", "moe_antipodal", hand),
                                       ("moe_antipodal+object_3f", "moe_antipodal", three_finger)):
            t0 = time.perf_counter()
            jax.block_until_ready(gxjax.sample(model, cloud, gripper, 0, num_grasps=n, topk=n, planner=planner,
                                               matmul_precision=precision).poses)
            first = time.perf_counter() - t0
            times = []
            for r in range(args.repeats):
                t0 = time.perf_counter()
                jax.block_until_ready(gxjax.sample(model, cloud, gripper, r + 1, num_grasps=n, topk=n,
                                                   planner=planner, matmul_precision=precision).poses)
                times.append(time.perf_counter() - t0)
            median = float(np.median(times))
            rows.append({"grasps": n, "planner": name, "first_call_seconds": first, "median_seconds": median,
                         "grasps_per_second": n / median, "device": str(jax.devices()[0].device_kind),
                         "model": model.source, "points": model.num_points, "matmul_precision": precision,
                         "stages_seconds": stages(model, cloud, gripper, n, planner, args.repeats, precision)})
            if name == "moe+object":
                rows[-1]["object_grid_seconds"] = grid_seconds
                rows[-1]["core_parts_seconds"] = core_parts(model, cloud, n, args.repeats, hand, "moe")
                rows[-1]["host_parts_seconds"] = host_parts(model, cloud, args.repeats)
            print(json.dumps(rows[-1]), flush=True)
            # after every row: a GPU job's step limit can cut the run off, and the rows done stay
            _write_json(args.out / "bench_sample.json", rows, complete=False)
    _write_json(args.out / "bench_sample.json", rows, complete=True)
    print("| grasps | planner | device | first call s (compile) | median ms | grasps/s | host prep ms | core ms | filter ms |")
    print("| ---: | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for r in rows:
        st = r["stages_seconds"]
        print(f"| {r['grasps']} | {r['planner']} | {r['device']} | {r['first_call_seconds']:.1f} | "
              f"{1000 * r['median_seconds']:.1f} | {r['grasps_per_second']:.0f} | {1000 * st['host_prepare']:.1f} | "
              f"{1000 * st['core']:.1f} | {1000 * st['result_filter']:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
