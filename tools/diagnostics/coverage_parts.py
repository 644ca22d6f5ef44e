"""What `gxjax.sample`'s coverage top-k costs, on whatever backend JAX has: `experts.coverage_top_k`
jitted alone on a real call's candidates, by most picks per loop step, beside
`experts.spread_top_k`, median of 20 warm calls.

  python tools/diagnostics/coverage_parts.py [--cases 1000:100 200:200 2000:2000]

Each case N:K takes every candidate (the filtered ones at -inf) of a `gxjax.sample` call of N
samples with the shipped model, on `experiments.bench_sample`'s box cloud and its procedural hands
(`--hands`), and times the choice of K of them for every `experts.COVERAGE_BATCH` in `--batches`,
`experts.COVERAGE_UNROLL` in `--unrolls` and `experts.COVERAGE_SKIP` in `--skips`.
"every_step" runs the loop until all K picks (`stop_when_covered=False`; with batch 1, the loop of
the twenty-eighth session); "steps" is how many greedy picks were made before the pool was
covered. The same picks in every row (tests/test_gxjax_experts.py). One JSON line per case.
"""

import argparse
import itertools
import json

import jax
import jax.numpy as jnp

import gxjax
import procgrip
from experiments.bench_sample import box_cloud, median_ms
from gxjax._src import experts
from gxjax._src import sample as sample_mod

BATCHES = (1, 4, 16)
UNROLLS = (1,)  # `experts.COVERAGE_UNROLL` values (thirty-third session: 1, 2 and 4 at batch 16)
SKIPS = (0, 1)  # `experts.COVERAGE_SKIP` off and on


def shifted_ms(fn):
    """fn(d) -> arrays, d a tiny float shift of the candidates (a fresh input per call); ms."""
    return median_ms(lambda r: fn(r * 1e-9))


def candidates(model, hand, num_grasps):
    """(positions (C, 3), logits (C,)): every candidate of one default call, best first, those its
    filters drop at -inf (they take part in the loop's pool, at p = 0, as in the call)."""
    one = sample_mod._prepare(model, box_cloud(), hand, jax.random.key(0))
    args, kwargs = sample_mod._core_arguments(model, one, num_grasps, 1_000_000, sample_mod.DEFAULT_PLANNER,
                                              min_separation=0.0)
    poses, logits, _ = sample_mod._unpack_rows(sample_mod._core(*args, **kwargs))
    return poses[:, :3, 3], logits


def timings(positions, logits, k: int, radius: float, batches=BATCHES, unrolls=UNROLLS, skips=SKIPS,
            every_step: bool = True) -> dict:
    """Median ms of the coverage loop with the early stop for every (batch, unroll, skip) of the
    grid, the loop over every step by batch (unroll 1, the default skip; `every_step`), and the
    spread."""
    settings = ("COVERAGE_BATCH", "COVERAGE_UNROLL", "COVERAGE_SKIP")
    row, defaults = {}, {name: getattr(experts, name) for name in settings}
    try:
        for batch in batches:
            experts.COVERAGE_BATCH = batch  # all read when traced: a fresh jit per value
            for unroll, skip in itertools.product(unrolls, skips):
                experts.COVERAGE_UNROLL, experts.COVERAGE_SKIP = unroll, bool(skip)
                fn = jax.jit(lambda d: experts._coverage_picks(positions + d, logits, k, radius,
                                                               experts.COVERAGE_SHARPNESS)[1])
                row[f"coverage_batch{batch}_unroll{unroll}_skip{int(skip)}_ms"] = shifted_ms(fn)
            if every_step:
                experts.COVERAGE_UNROLL, experts.COVERAGE_SKIP = 1, defaults["COVERAGE_SKIP"]
                fn = jax.jit(lambda d: experts._coverage_picks(positions + d, logits, k, radius,
                                                               experts.COVERAGE_SHARPNESS, False)[1])
                row[f"every_step_batch{batch}_ms"] = shifted_ms(fn)
    finally:
        for name, value in defaults.items():
            setattr(experts, name, value)
    row["spread_ms"] = shifted_ms(jax.jit(lambda d: experts.spread_top_k(positions + d, logits, k, radius)))
    return row


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--cases", nargs="+", default=["1000:100", "200:200", "2000:2000"])
    parser.add_argument("--hands", nargs="+", default=["parallel_2f", "revolute_3f"])
    parser.add_argument("--batches", nargs="+", type=int, default=list(BATCHES))
    parser.add_argument("--unrolls", nargs="+", type=int, default=list(UNROLLS))
    parser.add_argument("--skips", nargs="+", type=int, default=list(SKIPS), choices=[0, 1])
    parser.add_argument("--no-every-step", action="store_true", help="skip the loop over every step")
    args = parser.parse_args()
    model = gxjax.load()
    radius = sample_mod.MIN_SEPARATION
    for family, case in ((f, c) for f in args.hands for c in args.cases):
        hand = procgrip.generate(family, 0)
        num_grasps, k = (int(v) for v in case.split(":"))
        positions, logits = candidates(model, hand, num_grasps)
        k = min(k, int(positions.shape[0]))
        row = {"device": jax.devices()[0].device_kind, "hand": family, "samples": num_grasps, "k": k,
               "candidates": int(positions.shape[0]),
               "finite": int(jnp.isfinite(logits).sum())}
        _, _, steps = jax.jit(experts._coverage_picks, static_argnums=(2, 4))(positions, logits, k, radius,
                                                                             experts.COVERAGE_SHARPNESS)
        row["steps"] = int(steps)
        row.update(timings(positions, logits, k, radius, args.batches, args.unrolls, args.skips,
                           not args.no_every_step))
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
