"""Where the default planner's time goes for a two- and a three-finger hand, on whatever backend JAX
has: `gxjax.sample`'s whole call and its stages, the jitted core with one part changed at a time,
each part of the core jitted alone on the candidates the default call scores
(`experiments.bench_sample.core_parts`), and the host-device traffic around the core. Median of
--repeats warm calls; one JSON line per hand.

  python tools/diagnostics/default_planner_parts.py [--grasps 2000] [--repeats 20] [--whole]

Thirty-third session: the three-finger default call took 13.5 ms on an H200 where the parallel
hand's took 10.1 (issue 5's target is 10 ms); `experiments.bench_sample` splits only the moe row's
core, and the three-finger hand scores four times the antipodal candidates."""

import argparse
import json

import jax

import gxjax
import procgrip
from experiments.bench_sample import box_cloud, core_parts
from gxjax._src import sample as S

try:
    from experiments.bench_sample import median_ms
except ImportError:  # --whole on an older tree (tools/gpu_latency.sh's .base): the same timer
    from experiments.bench_sample import _median_call

    def median_ms(fn, repeats: int = 20) -> float:
        return round(1000 * _median_call(fn, repeats), 3)


def hand_row(model, cloud, name: str, hand, n: int, repeats: int, whole: bool = False) -> dict:
    row = {"hand": name, "grasps": n, "backend": jax.default_backend(), "device": str(jax.devices()[0].device_kind)}
    row["sample"] = median_ms(lambda r: gxjax.sample(model, cloud, hand, r, num_grasps=n, topk=n).poses, repeats)
    one = S._prepare(model, cloud, hand, jax.random.key(0))
    if whole:
        return whole_row(row, model, one, cloud, hand, n, repeats)
    row["prepare"] = median_ms(lambda r: S._prepare(model, cloud, hand, jax.random.key(r)).cloud, repeats)
    row["key_from_int"] = median_ms(lambda r: S._as_key(r), repeats)
    args, kwargs = S._core_arguments(model, one, n, n, S.DEFAULT_PLANNER)
    row["num_antipodal"] = kwargs["num_antipodal"]

    def core(**change):
        a = list(args)
        for i, v in change.pop("args", {}).items():
            a[i] = v
        return lambda r: S._core(*a[:6], jax.random.key(r), *a[7:], **{**kwargs, **change})

    row["core"] = median_ms(core(), repeats)
    row["core_filter_off"] = median_ms(core(args={7: S._empty_occupancy()}), repeats)
    row["core_antipodal_parallel_share"] = median_ms(core(num_antipodal=S.antipodal_count(S.DEFAULT_PLANNER, n, 0)),
                                                 repeats)
    # the core's arguments on the device first: what the per-call transfer of the numpy ones costs
    on_device = [jax.device_put(a) if i in (2, 3, 4, 5, 8) else a for i, a in enumerate(args)]
    row["core_arguments_on_device"] = median_ms(
        lambda r: S._core(*on_device[:6], jax.random.key(r), *on_device[7:], **kwargs), repeats)

    out = S._unpack_rows(S._core(*args, **kwargs))
    row["result_filter"] = median_ms(lambda r: S._grasps(*out, one.opening, None).poses, repeats)  # host work only
    # a fresh core's result fetched each time: a jax.Array keeps its host copy once fetched, so
    # fetching one result again measures nothing
    row["core_get"] = median_ms(lambda r: jax.device_get(core()(r)), repeats)

    def pipeline(r):  # `sample`'s own steps, one after the other: does their sum explain the whole call?
        prepared = S._prepare(model, cloud, hand, S._as_key(r))
        a, kw = S._core_arguments(model, prepared, n, n, S.DEFAULT_PLANNER)
        return S._grasps(*S._unpack_rows(S._core(*a, **kw)), prepared.opening, None).poses

    row["sample_steps"] = median_ms(pipeline, repeats)
    row["sample_again"] = median_ms(lambda r: gxjax.sample(model, cloud, hand, r, num_grasps=n, topk=n).poses,
                                    repeats)  # after everything else: drift between the first and last rows

    # the parts alone, on the default call's candidates (`bench_sample.core_parts`, in ms here)
    parts = core_parts(model, cloud, n, repeats, hand, S.DEFAULT_PLANNER)
    row.update({k: v if isinstance(v, int) else round(1000 * v, 3) for k, v in parts.items()})
    return row


def whole_row(row: dict, model, one, cloud, hand, n: int, repeats: int) -> dict:
    """`--whole`: the whole call, the core and the core with its result fetched, and the whole call
    again (drift); only what every tree since the thirty-third session has, so that an older tree
    (`PYTHONPATH=.base`) gives the same row. (The full row is this tree's alone: it unpacks the
    core's packed result and calls this tree's `core_parts`.)"""
    args, kwargs = S._core_arguments(model, one, n, n, S.DEFAULT_PLANNER)

    def core(r):
        return S._core(*args[:6], jax.random.key(r), *args[7:], **kwargs)

    row["core"] = median_ms(core, repeats)
    row["core_get"] = median_ms(lambda r: jax.device_get(core(r)), repeats)
    row["sample_again"] = median_ms(lambda r: gxjax.sample(model, cloud, hand, r, num_grasps=n, topk=n).poses,
                                    repeats)
    return row


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--grasps", type=int, default=2000)
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--workdir", default=None, help="default: the shipped model")
    p.add_argument("--whole", action="store_true", help="only the whole call and the core with its fetch")
    a = p.parse_args()
    model = gxjax.load(a.workdir)
    cloud = box_cloud()
    for name, hand in (("parallel_2f_0", procgrip.generate("parallel_2f", 0)),
                       ("revolute_3f_0", procgrip.generate("revolute_3f", 0))):
        print(json.dumps(hand_row(model, cloud, name, hand, a.grasps, a.repeats, a.whole)), flush=True)


if __name__ == "__main__":
    main()
