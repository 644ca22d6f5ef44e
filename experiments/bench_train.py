"""Training and sampling speed of the gxjax networks, per preset, on this machine's JAX devices.

  python -m experiments.bench_train --presets small full --steps 10 --out out/bench_train

For each preset: one jitted `train_step` (generator + discriminator update) on batches of the
preset's shapes (objects x grasps x points; random but valid data, since speed does not depend on
the values), compiled ahead of time (compile seconds reported apart), then timed over --steps steps
after one warm-up step; and `generate` (the whole DDPM chain) for --sample-grasps grasps on one
object. Reports steps/s, training grasps/s (generator + discriminator grasps per second) and
sampled grasps/s, to <out>/bench_train.json and a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import jax
import numpy as np

from gxjax._src import models
from gxjax._src.data import uniform_rotations
from gxjax._src.train import TrainConfig, init_state, train_step


def _batch(rng: np.random.Generator, b: int, g: int, p: int, labels: bool) -> dict:
    points = rng.normal(scale=0.03, size=(b, p, 3)).astype(np.float32)
    grasps = np.zeros((b, g, 4, 4), np.float32)
    grasps[..., :3, :3] = uniform_rotations(rng, b * g).reshape(b, g, 3, 3)
    grasps[..., :3, 3] = rng.normal(scale=0.05, size=(b, g, 3))
    grasps[..., 3, 3] = 1.0
    out = {"points": points, "grasps": grasps, "descriptor": rng.uniform(0.01, 0.1, (b, 12)).astype(np.float32),
           "family": rng.integers(0, 3, b).astype(np.int32)}
    if labels:
        out["labels"] = rng.integers(0, 2, (b, g)).astype(np.float32)
    return out


def bench(preset: str, steps: int, sample_grasps: int) -> dict:
    cfg = TrainConfig.preset(preset)
    d = cfg.data
    rng = np.random.default_rng(0)
    gen = _batch(rng, d.objects_per_batch, d.grasps_per_object, d.num_points, False)
    disc = _batch(rng, d.objects_per_batch, d.discriminator_grasps_per_object, d.num_points, True)
    state = init_state(cfg, 4.0, 4.0)
    t0 = time.perf_counter()
    step = jax.jit(train_step, static_argnums=0, donate_argnums=1).lower(cfg, state, gen, disc).compile()
    compile_s = time.perf_counter() - t0
    state, m = step(state, gen, disc)  # warm-up
    jax.block_until_ready(m)
    t0 = time.perf_counter()
    for _ in range(steps):
        state, m = step(state, gen, disc)
    jax.block_until_ready(m)
    step_s = (time.perf_counter() - t0) / steps
    grasps_per_step = d.objects_per_batch * (d.grasps_per_object + d.discriminator_grasps_per_object)

    params = state.model_params()
    pts, desc, fam = gen["points"][:1], gen["descriptor"][:1], gen["family"][:1]
    t0 = time.perf_counter()
    sample = jax.jit(lambda p, x, dd, f, k: models.generate(p, cfg.model, x, dd, f, k, sample_grasps)).lower(
        params, pts, desc, fam, jax.random.key(0)).compile()
    sample_compile_s = time.perf_counter() - t0
    jax.block_until_ready(sample(params, pts, desc, fam, jax.random.key(1)))
    t0 = time.perf_counter()
    reps = 5
    for i in range(reps):
        out = sample(params, pts, desc, fam, jax.random.key(2 + i))
    jax.block_until_ready(out)
    sample_s = (time.perf_counter() - t0) / reps
    return {
        "preset": preset,
        "device": f"{jax.devices()[0].platform}:{jax.devices()[0].device_kind}",
        "devices": jax.device_count(),
        "batch": {"objects": d.objects_per_batch, "generator_grasps": d.grasps_per_object,
                  "discriminator_grasps": d.discriminator_grasps_per_object, "points": d.num_points},
        "compile_seconds": compile_s,
        "step_seconds": step_s,
        "steps_per_second": 1.0 / step_s,
        "training_grasps_per_second": grasps_per_step / step_s,
        "sample_compile_seconds": sample_compile_s,
        "sample_seconds": sample_s,
        "sampled_grasps_per_second": sample_grasps / sample_s,
        "sample_grasps": sample_grasps,
        "diffusion_steps": cfg.model.diffusion.num_steps,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.bench_train", description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="+", default=["small", "full"], choices=["ci", "small", "full"])
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--sample-grasps", type=int, default=200)
    parser.add_argument("--out", type=Path, default=Path("out/bench_train"))
    args = parser.parse_args(argv)
    rows = []
    for preset in args.presets:
        rows.append(bench(preset, args.steps, args.sample_grasps))
        print(json.dumps(rows[-1]), flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    result = {"host": platform.node(), "jax": jax.__version__, "config": vars(args) | {"out": str(args.out)},
              "results": rows}
    (args.out / "bench_train.json").write_text(json.dumps(result, indent=1) + "\n")
    print("| preset | device | compile s | steps/s | training grasps/s | sample compile s | sampled grasps/s |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: |")
    for r in rows:
        print(f"| {r['preset']} | {r['device']} | {r['compile_seconds']:.1f} | {r['steps_per_second']:.2f} | "
              f"{r['training_grasps_per_second']:.0f} | {r['sample_compile_seconds']:.1f} | "
              f"{r['sampled_grasps_per_second']:.0f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
