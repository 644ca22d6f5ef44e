"""Where the antipodal expert's time goes, on whatever backend JAX has: each stage of
`antipodal.antipodal_candidates` jitted alone on the same cloud, median of 20 warm calls.

  python tools/diagnostics/antipodal_parts.py [--points 2048] [--num 1000]

The cloud is `experiments.bench_sample`'s box surface resampled to --points; --num candidates
(`gxjax.sample`'s moe_antipodal makes `ANTIPODAL_SHARES[family]` x num_grasps of them). Prints one
JSON line. Twenty-seventh session: the whole expert 1.4 ms on an H100 (2,048 points, 1,000
candidates), ~20 ms on the 2-core CPU (1,024, 500); "pick_categorical" is the draw it replaced."""

import argparse
import json

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from experiments.bench_sample import DESCRIPTOR, box_cloud, median_ms
from gxjax._src import antipodal

p = argparse.ArgumentParser()
p.add_argument("--points", type=int, default=2048)
p.add_argument("--num", type=int, default=1000)
a = p.parse_args()
points = jnp.asarray(box_cloud()[np.random.default_rng(0).choice(3000, a.points, replace=a.points > 3000)],
                     jnp.float32)
descriptor = jnp.asarray(DESCRIPTOR)
d2 = antipodal.square_distances(points)
normals, spacing = antipodal.cloud_normals(points, d2=d2)
idx = lax.top_k(-jnp.where(d2 > 1e-12, d2, jnp.inf), antipodal.NEIGHBOURS)[1]
nb = jnp.concatenate([points[:, None], points[idx]], axis=1)
centred = nb - jnp.mean(nb, axis=1, keepdims=True)
cov = jnp.einsum("pki,pkj->pij", centred, centred)


def stage_ms(fn, *args):
    """fn(k, *args) jitted; `k` is a tiny shift that varies per call so nothing is hoisted as a
    constant. `bench_sample.median_ms` of it."""
    f = jax.jit(fn)
    return median_ms(lambda r: f(1e-9 * r, *args))


row = {
    "backend": jax.default_backend(), "device": str(jax.devices()[0].device_kind), "points": a.points, "num": a.num,
    "square_distances": stage_ms(lambda k, x: antipodal.square_distances(x + k), points),
    "neighbour_top_k": stage_ms(lambda k, d: lax.top_k(-jnp.where(d + k > 1e-12, d, jnp.inf), antipodal.NEIGHBOURS)[1],
                                 d2),
    "eigh": stage_ms(lambda k, c: jnp.linalg.eigh(c + k)[1][:, :, 0], cov),
    "closed_form_eigenvector": stage_ms(lambda k, c: antipodal.smallest_eigenvectors(c + k), cov),
    "cloud_normals": stage_ms(lambda k, x, d: antipodal.cloud_normals(x + k, d2=d), points, d2),
    "pick_categorical": stage_ms(lambda k, d: jax.random.categorical(
        jax.random.key(0), jnp.where(d[0] + k > 0.0, 0.0, -jnp.inf), shape=(a.num,)), d2),
    "pick": stage_ms(lambda k, d: antipodal.uniform_choice(jax.random.uniform(jax.random.key(0), (a.num,)),
                                                            d[0] + k > 0.0), d2),
    "exits": stage_ms(lambda k, x, n, d: antipodal.exits(x + k, n, antipodal.LINE_RADIUS * spacing, d),
                       points, normals, d2),
    "candidates": stage_ms(lambda k, x: antipodal.antipodal_candidates(x + k, descriptor, jnp.int32(0),
                                                                        jax.random.key(0), a.num), points),
    "candidates_three_finger": stage_ms(lambda k, x: antipodal.antipodal_candidates(
        x + k, descriptor, jnp.int32(antipodal.THREE_FINGER), jax.random.key(0), a.num), points),
}
print(json.dumps(row), flush=True)
