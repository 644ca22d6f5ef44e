"""The labelling job: (gripper x object chunk) work items -> shards, a manifest and a summary.

Work list (object chunk by object chunk, every gripper on each): for gripper g (index gi in
`grippers`) and the object chunk [start, end) of `objects` (chunks of `objects_per_shard`), one
item, one shard `g{gi:04d}_{name}_o{start:05d}-{end:05d}.npz`.
Each (gripper, object) pair is sampled with the key `fold_in(fold_in(key(seed), gi), oi)`, so a
pair's grasps depend only on the seed and the two indices (not on chunking, order or resumption).

Resume: an item whose shard exists, verifies (`read_shard`) and matches the item (protocol
version, seed, backend, grasps per pair, gripper name, object hashes) and whose hand is the one
given (`gripper_digest` of its MJCF and meshes) is skipped without sampling or simulating; a
corrupted or truncated shard is redone; a valid shard from a different config or another hand of
the same name is redone too (counted as `stale` and warned about). Stray temp files of this
process's items (from a killed run) are removed.

Scale-out: the work list is split round-robin by `jax.process_index()` / `jax.process_count()`
(call `jax.distributed.initialize()` first for several hosts; one process needs nothing). With one
process the job writes `manifest.json` and `summary.json`; with several, each process writes
`manifest-<i>-of-<n>.json` and `summary-<i>-of-<n>.json` (no collectives, no shared file).
The manifest is rewritten (atomically) after every shard, with `complete` false until the end.

Summary: its top-level timings and counts describe this call (a rerun that finds every shard done
reports 0 labelled grasps); its "labelling" entry describes the folder's labelling over every call
that labelled something (`_labelling_history`), so a resumed folder's throughput and wall time
survive the reruns that only verified it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import platform
import signal
import sys
import threading
import time
import warnings
from pathlib import Path

import numpy as np

from mjx_label._src.candidates import sample_candidates
from mjx_label._src.protocol import PROTOCOL_VERSION, Protocol, label_batch, require_closing, resolve_backend
from mjx_label._src.scene import build_scene
from mjx_label._src.shards import (
    SHARD_FORMAT,
    ShardError,
    atomic_write_text,
    diverged,
    gripper_digest,
    read_shard,
    write_shard,
)

DEFAULT_OBJECTS_PER_SHARD = 10


@dataclasses.dataclass(frozen=True)
class WorkItem:
    gripper_index: int
    object_start: int
    object_end: int
    file: str


def work_list(grippers, num_objects: int, objects_per_shard: int, first_object: int = 0) -> list[WorkItem]:
    """All (gripper, object chunk) items, object-chunk-major, in a fixed order.

    Object ids run first_object..first_object + num_objects - 1, so a dataset grown over new
    objects of a source (ids K.. in another --out) keeps each object's key, file name and
    source index.

    Chunk-major so that a job cut off by a time limit has labelled every gripper on its first
    objects (training wants all the embodiments more than all the objects), not every object for
    its first grippers. The order changes neither the shards nor their keys, so resumption works
    across orders."""
    if objects_per_shard < 1:
        raise ValueError(f"objects_per_shard must be >= 1, got {objects_per_shard}")
    if first_object < 0:
        raise ValueError(f"first_object must be >= 0, got {first_object}")
    items = []
    stop = first_object + num_objects
    for start in range(first_object, stop, objects_per_shard):
        for gi, g in enumerate(grippers):
            end = min(start + objects_per_shard, stop)
            items.append(WorkItem(gi, start, end, f"g{gi:04d}_{g.name}_o{start:05d}-{end:05d}.npz"))
    return items


def pair_key(seed: int, gripper_index: int, object_index: int):
    """The JAX key of one (gripper, object) pair."""
    import jax

    key = jax.random.key(int(seed))
    return jax.random.fold_in(jax.random.fold_in(key, int(gripper_index)), int(object_index))


def versions() -> dict:
    import jax
    import mujoco

    from mjx_label._src import mjx_fixes

    out = {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "mujoco": mujoco.__version__,
        "jax": jax.__version__,
        "protocol": PROTOCOL_VERSION,
        "shard_format": SHARD_FORMAT,
        "mjx_fixes": list(mjx_fixes.FIXES),
    }
    from importlib.metadata import PackageNotFoundError, version

    with contextlib.suppress(PackageNotFoundError):  # not installed as a distribution
        out["gxjax"] = version("gxjax")
    return out


def _same_hand(shard: dict, gripper, digest: str) -> bool:
    """Whether `shard` was labelled with `gripper` (whose `gripper_digest` is `digest`): by digest;
    shards from before the digest (the thirty-sixth session) by their stored descriptor, which any
    change of geometry moves."""
    recorded = shard["meta"].get("gripper_sha256")
    if recorded is not None:
        return recorded == digest
    return np.array_equal(shard["gripper_descriptor"], np.asarray(gripper.descriptor, np.float32))


def _item_meta(item, gripper, digest, objects, grasps_per_pair, seed, backend, protocol) -> dict:
    return {
        "format": SHARD_FORMAT,
        "protocol_version": protocol.version,
        "seed": int(seed),
        "backend": backend,
        "grasps_per_pair": int(grasps_per_pair),
        "gripper_index": item.gripper_index,
        "gripper_name": gripper.name,
        "gripper_family": gripper.family,
        "gripper_seed": gripper.seed,
        "gripper_sha256": digest,
        "object_start": item.object_start,
        "object_end": item.object_end,
        "object_names": [o.name for o in objects],
        "object_hashes": [o.hash for o in objects],
        "object_sources": [o.source for o in objects],
    }


_MATCH_KEYS = ("format", "protocol_version", "seed", "backend", "grasps_per_pair", "gripper_name",
               "gripper_index", "object_start", "object_end", "object_hashes")


def _sample_workers(requested: int | None, backend: str) -> int:
    if requested is not None:
        return max(0, int(requested))
    import os

    return max(0, (os.cpu_count() or 1) - 1) if backend == "mjx" else 0


def _worker_init() -> None:
    """Sampling workers use numpy and MuJoCo only; keep JAX (if anything imports it) off the GPU."""
    import jax

    jax.config.update("jax_platforms", "cpu")


@contextlib.contextmanager
def _sampling_pool(workers: int):
    """A spawn pool of `workers` candidate-sampling processes (None for 0) whose workers do not
    outlive the labelling: an exception (Ctrl-C) terminates them instead of leaving them to finish
    their items, and so does SIGTERM (a job's time limit, `timeout`), before it ends this process
    through the handler there was before. A worker left running keeps its cores busy for whatever
    the host runs next (the twenty-third session's GPU training ran at a third of its speed)."""
    if workers <= 0:
        yield None
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    others = set(multiprocessing.active_children())
    # spawn, not fork: this process may hold JAX's threads and an accelerator
    pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"), initializer=_worker_init)

    def terminate_workers():
        for process in set(multiprocessing.active_children()) - others:
            process.terminate()

    def end_workers():
        pool.shutdown(wait=False, cancel_futures=True)
        terminate_workers()

    def on_sigterm(signum, frame):
        # No pool.shutdown here: the handler runs between two bytecodes of the main thread, which
        # may be inside pool.submit holding the pool's non-reentrant shutdown lock, and shutdown
        # takes that lock: the handler hung there and the labeller outlived `timeout` with its
        # workers (an intermittent CI failure, twenty-ninth session). This process is about to
        # die by the signal, so its pool needs no orderly shutdown; only the workers must end.
        terminate_workers()
        signal.signal(signum, previous)
        os.kill(os.getpid(), signum)

    # Python delivers signals to the main thread only
    in_main = threading.current_thread() is threading.main_thread()
    if in_main:
        previous = signal.signal(signal.SIGTERM, on_sigterm)
        if previous is None:  # installed outside Python: the default is the best stand-in
            previous = signal.SIG_DFL
    try:
        yield pool
    except BaseException:
        end_workers()
        raise
    else:
        pool.shutdown(wait=False, cancel_futures=True)
    finally:
        if in_main:
            signal.signal(signal.SIGTERM, previous)


def _sample_item(gripper, objects, keys, grasps_per_pair, protocol):
    """Candidates of every (gripper, object) pair of one item, from raw uint32 keys; runs in a
    worker process or inline. Returns (candidates, seconds)."""
    start = time.perf_counter()
    out = []
    for obj, key in zip(objects, keys):
        scene = build_scene(gripper, obj, protocol.scene_options())
        out.append(sample_candidates(gripper, obj, grasps_per_pair, key, scene=scene))
    return out, time.perf_counter() - start


def _item_keys(item, seed) -> list[np.ndarray]:
    import jax

    return [
        np.asarray(jax.random.key_data(pair_key(seed, item.gripper_index, oi)), dtype=np.uint32).reshape(-1)[:2]
        for oi in range(item.object_start, item.object_end)
    ]


def _label_item(item, gripper, objects, keys, sampled, backend, protocol, threads, on_pair, batch_size=None,
                max_pieces=None):
    """Label the sampled candidates of one item; returns (payload, timings)."""
    candidates, t_sample = sampled
    start = time.perf_counter()
    scenes = [build_scene(gripper, obj, protocol.scene_options()) for obj in objects]
    if backend == "mjx":  # one batched call mixes the grasps of all objects
        labels = label_batch(gripper, objects, candidates, backend, protocol, scenes=scenes, batch_size=batch_size,
                             max_pieces=max_pieces)
    else:
        labels = [
            label_batch(gripper, [o], [c], backend, protocol, threads=threads, scenes=[s])[0]
            for o, c, s in zip(objects, candidates, scenes)
        ]
    t_sim = time.perf_counter() - start
    sides = np.asarray(labels[0].sides, dtype=np.int8) if labels else None
    parts = list(zip(range(len(objects)), candidates, labels))
    for c in candidates:
        on_pair(len(c))

    def cat(fn, dtype, shape):
        arrays = [np.asarray(fn(c, lab)).astype(dtype) for _, c, lab in parts]
        arrays = [a for a in arrays if len(a)]
        return np.concatenate(arrays) if arrays else np.zeros((0,) + shape, dtype)

    n_sides = 0 if sides is None else len(sides)
    payload = {
        "poses": cat(lambda c, lab: c.poses, np.float32, (4, 4)),
        "success": cat(lambda c, lab: lab.success, bool, ()),
        "initial_collision": cat(lambda c, lab: lab.initial_collision, bool, ()),
        "simulated": cat(lambda c, lab: lab.simulated, bool, ()),
        "contacts_per_side": cat(lambda c, lab: lab.contacts_per_side, np.int16, (n_sides,)),
        "sides": sides if sides is not None else np.zeros(0, np.int8),
        "slip_translation": cat(lambda c, lab: lab.slip_translation, np.float32, ()),
        "slip_rotation": cat(lambda c, lab: lab.slip_rotation, np.float32, ()),
        "time_held": cat(lambda c, lab: lab.time_held, np.float32, ()),
        "final_relative_pose": cat(lambda c, lab: lab.final_relative_pose, np.float32, (4, 4)),
        "contact_points": cat(lambda c, lab: c.contact_points, np.float32, (2, 3)),
        "object_index": np.concatenate(
            [np.full(len(c), j, np.int32) for j, c, _ in parts] or [np.zeros(0, np.int32)]
        ),
        "gripper_descriptor": np.asarray(gripper.descriptor, np.float32),
        "object_names": np.asarray([o.name for o in objects]),
        "object_hashes": np.asarray([o.hash for o in objects]),
        "object_ids": np.arange(item.object_start, item.object_end, dtype=np.int64),
        "object_mass": np.asarray([s.model.body_mass[s.object_body] for s in scenes], np.float32),
        "object_com": np.asarray([o.com for o in objects], np.float32).reshape(-1, 3),
        "surface_points": np.stack([np.asarray(o.surface_points, np.float32) for o in objects]),
        "surface_normals": np.stack([np.asarray(o.surface_normals, np.float32) for o in objects]),
        "pair_keys": np.stack(keys).astype(np.uint32),
    }
    return payload, {"sample_seconds": t_sample, "sim_seconds": t_sim}


def _shard_record(item, gripper, shard_or_payload, digest, status) -> dict:
    success = np.asarray(shard_or_payload["success"])
    return {
        "file": item.file,
        "gripper_index": item.gripper_index,
        "gripper": gripper.name,
        "family": gripper.family,
        "objects": [item.object_start, item.object_end],
        "grasps": len(success),
        "positives": int(success.sum()),
        "initial_collisions": int(np.asarray(shard_or_payload["initial_collision"]).sum()),
        "diverged": int(diverged(~np.asarray(shard_or_payload["initial_collision"], bool),
                                 shard_or_payload["slip_translation"], shard_or_payload["slip_rotation"]).sum()),
        "sha256": digest,
        "status": status,
    }


def _per_family(records) -> dict[str, dict]:
    """{family: {"grasps", "positives", "initial_collisions", "diverged", "positive_rate"}} over
    shard records."""
    per_family: dict[str, dict] = {}
    for rec in records:
        f = per_family.setdefault(rec["family"], {"grasps": 0, "positives": 0, "initial_collisions": 0, "diverged": 0})
        for key in ("grasps", "positives", "initial_collisions", "diverged"):
            f[key] += rec.get(key, 0)
    for f in per_family.values():
        f["positive_rate"] = f["positives"] / f["grasps"] if f["grasps"] else None
    return per_family


def _labelling_history(summary_path: Path, this_run: dict) -> dict:
    """The folder's labelling over all calls: the runs of the previous summary.json (a summary
    written before histories were kept counts as one run, if it labelled anything) plus `this_run`
    when it labelled something. Returns {"runs": [...], "labelled_grasps", "wall_seconds",
    "compile_seconds", "grasps_per_second"} (grasps/s end to end over those runs, compile apart)."""
    runs = []
    try:
        previous = json.loads(summary_path.read_text())
    except (OSError, ValueError):  # no summary yet, or one cut off mid-write by an older version
        previous = {}
    if isinstance(previous.get("labelling"), dict):
        runs = list(previous["labelling"].get("runs", []))
    elif previous.get("labelled_grasps"):
        runs = [{k: previous.get(k) for k in ("wall_seconds", "compile_seconds", "labelled_grasps", "backend",
                                              "device", "host")}]
    if this_run["labelled_grasps"]:
        runs.append(this_run)
    wall = sum(r["wall_seconds"] or 0.0 for r in runs)
    compile_s = sum(r["compile_seconds"] or 0.0 for r in runs)
    grasps = sum(r["labelled_grasps"] for r in runs)
    return {"runs": runs, "labelled_grasps": grasps, "wall_seconds": wall, "compile_seconds": compile_s,
            "grasps_per_second": grasps / max(wall - compile_s, 1e-9) if grasps else 0.0}


def label_run(
    out_dir,
    grippers,
    objects,
    grasps_per_pair: int,
    seed: int = 0,
    backend: str = "auto",
    objects_per_shard: int = DEFAULT_OBJECTS_PER_SHARD,
    protocol: Protocol | None = None,
    threads: int | None = None,
    progress: bool = True,
    config: dict | None = None,
    batch_size: int | None = None,
    max_pieces: int | None = None,
    sample_workers: int | None = None,
    first_object: int = 0,
) -> dict:
    """Label `grasps_per_pair` candidates of every (gripper, object) pair into shards in `out_dir`.

    grippers: `procgrip.Gripper`s; objects: `mjx_label.Object`s (object id: first_object plus the
    list index; for objects of a source loaded by index, pass the first one's index so the shards
    record source indices);
    backend: "auto" (MJX on an accelerator, else C), "c" or "mjx"; config: extra entries for the
    summary (the CLI's arguments); batch_size: MJX grasps per compiled call (default
    `default_batch_size()`: 8192 on an accelerator, 64 on CPU); max_pieces: MJX template pieces
    (default: the most pieces any of `objects` has, so a run of convex objects pays for one;
    labels do not depend on it); sample_workers: processes that sample candidates ahead of the
    simulation (default: all cores but one with MJX, none with C, whose rollout threads use the
    cores). Returns the summary dict (also written to summary.json).
    """
    import jax
    from tqdm import tqdm

    wall_start = time.perf_counter()
    protocol = protocol or Protocol()
    backend = resolve_backend(backend)
    from mjx_label._src import mjx_backend

    compiles_before, compile_seconds_before = mjx_backend.compile_count(), mjx_backend.compile_seconds()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    grippers, objects = list(grippers), list(objects)
    names = [g.name for g in grippers]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:  # training keys a hand's descriptor by its name
        import procgrip

        raise procgrip.GripperError(f"gripper names must be unique in a labelling run; given more than once: {twice}")
    digests = [gripper_digest(g) for g in grippers]  # once: a real hand's meshes are megabytes
    # before any work: a hand that cannot close fails here, not hours in
    for gripper, digest in zip(grippers, digests):
        require_closing(gripper, protocol, digest)
    if backend == "mjx" and max_pieces is None and objects:
        # the smallest template every object fits: MJX pays for every template piece each step
        max_pieces = max(int(np.sum(o.piece_mask)) for o in objects)
    first_object = int(first_object)
    items = work_list(grippers, len(objects), int(objects_per_shard), first_object)

    def chunk_of(item: WorkItem) -> list:
        return objects[item.object_start - first_object:item.object_end - first_object]

    pid, nproc = jax.process_index(), jax.process_count()
    mine = items[pid::nproc]
    suffix = "" if nproc == 1 else f"-{pid:03d}-of-{nproc:03d}"
    manifest_path, summary_path = out / f"manifest{suffix}.json", out / f"summary{suffix}.json"

    for item in mine:  # temp files a killed run of this process left behind
        for stray in out.glob(f".{item.file}.*.tmp"):
            stray.unlink()

    run_config = {
        "grippers": [g.name for g in grippers],
        "num_objects": len(objects),
        "first_object": first_object,
        "objects": [o.name for o in objects],
        "grasps_per_pair": int(grasps_per_pair),
        "seed": int(seed),
        "backend": backend,
        "objects_per_shard": int(objects_per_shard),
        "protocol_version": protocol.version,
        "protocol": dataclasses.asdict(protocol),
        "threads": threads,
        "batch_size": batch_size,
        "sample_workers": _sample_workers(sample_workers, backend),
        "max_pieces": max_pieces,
        "process_index": pid,
        "process_count": nproc,
        **(config or {}),
    }

    # resume: which items are done already
    records: dict[str, dict] = {}
    todo = []
    counts = {"skipped": 0, "corrupted": 0, "stale": 0, "labelled": 0}
    for item in mine:
        g = grippers[item.gripper_index]
        chunk = chunk_of(item)
        path = out / item.file
        if not path.exists():
            todo.append(item)
            continue
        try:
            shard = read_shard(path)
        except ShardError as e:
            warnings.warn(f"redoing corrupted shard: {e}", stacklevel=2)
            counts["corrupted"] += 1
            todo.append(item)
            continue
        want = _item_meta(item, g, digests[item.gripper_index], chunk, grasps_per_pair, seed, backend, protocol)
        if any(shard["meta"].get(k) != want[k] for k in _MATCH_KEYS):
            stale = "a different config"
        elif not _same_hand(shard, g, want["gripper_sha256"]):
            stale = f"another hand named {g.name!r}"
        else:
            stale = None
        if stale:
            warnings.warn(f"redoing {path}: it was labelled with {stale}", stacklevel=2)
            counts["stale"] += 1
            todo.append(item)
            continue
        counts["skipped"] += 1
        records[item.file] = _shard_record(item, g, shard, shard["sha256"], "resumed")

    def write_manifest(complete: bool) -> None:
        shards = [records[i.file] for i in mine if i.file in records]
        manifest = {
            "format": SHARD_FORMAT,
            "protocol_version": protocol.version,
            "seed": int(seed),
            "backend": backend,
            "complete": complete,
            "process_index": pid,
            "process_count": nproc,
            "counts": {
                "items": len(mine),
                "shards_done": len(shards),
                "grasps": sum(s["grasps"] for s in shards),
                "positives": sum(s["positives"] for s in shards),
                **counts,
            },
            "shards": shards,
        }
        atomic_write_text(manifest_path, json.dumps(manifest, indent=1) + "\n")

    write_manifest(complete=not todo)
    total_todo = sum(len(range(i.object_start, i.object_end)) for i in todo) * int(grasps_per_pair)
    timings = {"sample_seconds": 0.0, "sim_seconds": 0.0, "write_seconds": 0.0}
    labelled = 0
    workers = _sample_workers(sample_workers, backend) if todo else 0
    pending: dict[int, object] = {}

    def sampled(k: int):
        """The sampled candidates of todo[k]; with workers, keeps up to 2 x workers items ahead."""
        if pool is None:
            item = todo[k]
            chunk = chunk_of(item)
            return _sample_item(grippers[item.gripper_index], chunk, _item_keys(item, seed), grasps_per_pair, protocol)
        for j in range(k, min(len(todo), k + 2 * workers)):
            if j not in pending:
                item = todo[j]
                chunk = chunk_of(item)
                pending[j] = pool.submit(_sample_item, grippers[item.gripper_index], chunk, _item_keys(item, seed),
                                         grasps_per_pair, protocol)
        return pending.pop(k).result()

    with _sampling_pool(workers) as pool, tqdm(total=total_todo, unit="grasp", unit_scale=True,
                                               disable=not progress or not todo, desc="labelling",
                                               dynamic_ncols=True) as bar:
        for k, item in enumerate(todo):
            g = grippers[item.gripper_index]
            chunk = chunk_of(item)

            def on_pair(n, bar=bar):
                # a pair with fewer valid candidates still advances by the requested count
                bar.update(int(grasps_per_pair))

            keys = _item_keys(item, seed)
            payload, t = _label_item(
                item, g, chunk, keys, sampled(k), backend, protocol, threads, on_pair, batch_size, max_pieces
            )
            payload["meta"] = _item_meta(item, g, digests[item.gripper_index], chunk, grasps_per_pair, seed,
                                         backend, protocol)
            start = time.perf_counter()
            digest = write_shard(out / item.file, payload)
            timings["write_seconds"] += time.perf_counter() - start
            timings["sample_seconds"] += t["sample_seconds"]
            timings["sim_seconds"] += t["sim_seconds"]
            labelled += len(payload["success"])
            counts["labelled"] += 1
            records[item.file] = _shard_record(item, g, payload, digest, "labelled")
            write_manifest(complete=False)
    write_manifest(complete=True)
    wall = time.perf_counter() - wall_start

    per_family = _per_family(records.values())
    total = sum(r["grasps"] for r in records.values())
    positives = sum(r["positives"] for r in records.values())
    device = jax.devices()[0]
    compile_s = mjx_backend.compile_seconds() - compile_seconds_before  # 0 for C: it compiles nothing
    this_run = {
        "wall_seconds": wall,
        "compile_seconds": compile_s,
        "labelled_grasps": labelled,
        "backend": backend,
        "device": f"{device.platform}:{getattr(device, 'device_kind', '')}",
        "host": platform.node(),
        "finished": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    summary = {
        "wall_seconds": this_run["wall_seconds"],
        "compile_seconds": this_run["compile_seconds"],
        "compiles": mjx_backend.compile_count() - compiles_before,
        **timings,
        "labelled_grasps": labelled,
        # end to end (sampling + simulation + writing), compile time apart
        "grasps_per_second": labelled / max(wall - compile_s, 1e-9) if labelled else 0.0,
        "total_grasps": total,
        # all grasps of the folder that needed a rollout (initial collisions are labelled without one)
        "simulated_grasps": total - sum(r["initial_collisions"] for r in records.values()),
        # rollouts that ended non-finite: failures in the shards, left out of training (`diverged`)
        "diverged_rollouts": sum(r.get("diverged", 0) for r in records.values()),
        "positive_rate": positives / total if total else None,
        "per_family": per_family,
        "shards": {"items": len(mine), **counts},
        "backend": this_run["backend"],
        "device": this_run["device"],
        "host": this_run["host"],
        "argv": sys.argv,
        "versions": versions(),
        "config": run_config,
        "manifest": manifest_path.name,
        "labelling": _labelling_history(summary_path, this_run),
    }
    atomic_write_text(summary_path, json.dumps(summary, indent=1, default=str) + "\n")
    if summary["diverged_rollouts"]:
        warnings.warn(f"{out_dir}: {summary['diverged_rollouts']} of {summary['simulated_grasps']} rollouts ended "
                      "non-finite; they are labelled failures and left out of training (mjx_label.diverged)",
                      stacklevel=2)
    return summary


MERGED_MANIFEST = "merged_manifest.json"  # not "manifest*.json": readers glob those per process


def merge_manifests(out_dir) -> dict:
    """One manifest for a folder labelled by several processes (`label_run` under
    `jax.distributed`): checks that the manifest of every process 0..N-1 is there, that they come
    from the same run (process count, protocol, seed, backend) and that no shard was labelled
    twice, and writes `<out_dir>/merged_manifest.json`.

    Returns {"format", "protocol_version", "seed", "backend", "process_count", "complete" (every
    process finished), "incomplete_processes", "counts" (summed), "per_family" (as in label_run's
    summary), "shards" (every process's shard records, sorted by file, each with its
    "process_index")}. A folder labelled by one process gives its own manifest, merged.
    Raises FileNotFoundError (no manifest) or ValueError (missing processes, mixed runs, overlap)."""
    out = Path(out_dir)
    paths = sorted(out.glob("manifest*.json"))
    if not paths:
        raise FileNotFoundError(f"{out}: no manifest*.json (not a label_run output folder)")
    manifests = [json.loads(p.read_text()) for p in paths]
    for key in ("process_count", "protocol_version", "seed", "backend", "format"):
        values = {p.name: m.get(key) for p, m in zip(paths, manifests)}
        if len(set(map(json.dumps, values.values()))) > 1:
            raise ValueError(f"{out}: manifests of different runs ({key}: {values}); label into separate folders")
    nproc = int(manifests[0].get("process_count", 1))
    have = sorted(int(m.get("process_index", 0)) for m in manifests)
    missing = sorted(set(range(nproc)) - set(have))
    if missing or len(have) != len(set(have)):
        raise ValueError(f"{out}: {nproc} processes but manifests of processes {have}: "
                         f"missing {missing} (not started yet, or writing elsewhere)")
    shards, owner = [], {}
    for m in manifests:
        pid = int(m.get("process_index", 0))
        for rec in m["shards"]:
            if rec["file"] in owner:
                raise ValueError(f"{out}: shard {rec['file']} is in the manifests of processes "
                                 f"{owner[rec['file']]} and {pid}: the work lists overlap")
            owner[rec["file"]] = pid
            shards.append({**rec, "process_index": pid})
    shards.sort(key=lambda r: r["file"])
    counts: dict[str, int] = {}
    for m in manifests:
        for k, v in m["counts"].items():
            counts[k] = counts.get(k, 0) + int(v)
    per_family = _per_family(shards)
    incomplete = sorted(int(m.get("process_index", 0)) for m in manifests if not m.get("complete"))
    merged = {
        "format": manifests[0]["format"],
        "protocol_version": manifests[0]["protocol_version"],
        "seed": manifests[0]["seed"],
        "backend": manifests[0]["backend"],
        "process_count": nproc,
        "complete": not incomplete,
        "incomplete_processes": incomplete,
        "counts": counts,
        "per_family": per_family,
        "shards": shards,
    }
    atomic_write_text(out / MERGED_MANIFEST, json.dumps(merged, indent=1) + "\n")
    return merged
