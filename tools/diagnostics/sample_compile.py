"""First-call (compile) and warm time of `gxjax.sample` for one way of preparing the cloud and one
FPS loop unroll, in a fresh process each (compiles do not carry over):

  python tools/diagnostics/sample_compile.py {host,device} UNROLL [--grasps N] [--model DIR]

host: the cloud filtered and resampled in numpy (a CPU backend's path); device: inside the jitted
call (an accelerator's path, forced on a CPU too). Prints one JSON line. Twenty-fourth session:
the accelerator's first call took 6.7-9.8 s against 2.8-3.7 s before the twenty-third session's
changes, on the same H200."""

import argparse
import functools
import json
import time

import jax
import jax.numpy as jnp
import numpy as np

import gxjax
from gxjax._src import encoders
from gxjax._src import sample as sample_mod

p = argparse.ArgumentParser()
p.add_argument("path", choices=("host", "device"))
p.add_argument("unroll", type=int)
p.add_argument("--grasps", type=int, default=2000)
p.add_argument("--model", default=None)
a = p.parse_args()
encoders.farthest_point_sample = functools.partial(encoders.farthest_point_sample, unroll=a.unroll)
sample_mod._points_on_device = lambda n: a.path == "device"
jax.block_until_ready(jax.jit(lambda x: x + 1)(jnp.zeros(3)))  # the backend's start-up, not the compile
model = gxjax.load(a.model) if a.model else gxjax.load()
cloud = np.random.default_rng(0).uniform(-0.04, 0.04, (3000, 3))
descriptor = np.array([0.02, 0.08, 0.04, 0, 0, 0.1, 0.02, 0.05, 0.04, 0, 0, 0.1], np.float32)


def call(seed):
    t0 = time.perf_counter()
    gxjax.sample(model, cloud, descriptor, jax.random.key(seed), num_grasps=a.grasps)
    return time.perf_counter() - t0


first = call(0)
warm = sorted(call(s) for s in range(1, 6))[2]
print(json.dumps({"path": a.path, "unroll": a.unroll, "grasps": a.grasps, "backend": jax.default_backend(),
                  "first_call_s": round(first, 3), "warm_median_s": round(warm, 4)}))
