"""Label the generator's own samples: on-generator shards for the discriminator's training mix.

  python -m experiments.onpolicy --data data/labels --workdir runs/small --preset small \\
      --out data/onpolicy --grasps 2000 --backend auto

GraspGen trains its discriminator "on-generator" (shared/REFERENCE.md "Discriminator"): the
generator's own samples for the training grippers and objects are labelled in simulation and mixed
with the dataset's grasps. For every shard of the labeller folders (`--data`) and every
(gripper, object) pair of it whose object is in the train split (`mjx_label.split_of`), this
command takes a random subset of `--points` of the object's stored surface samples (object frame,
a full cloud, no noise), samples `--grasps` grasps with the generator of the latest checkpoint in
`--workdir` (object frame in, object frame out) and labels them with `mjx_label.label_batch`
(open-gripper collisions recomputed, so colliding samples are negatives without simulation).
`--workdir` may also be an exported model folder (`experiments.ship`; the shipped model is
`gxjax/weights/default`), whose recorded step stands for the checkpoint step and whose parameters'
sha256 ("export_sha256" in the meta) tells a later export of the same step apart.

Object filter (`--object-filter MARGIN`, ours): `gxjax.sample` drops every proposal whose open hand
already holds cloud points (its object filter), so the discriminator only ever ranks grasps that
clear the object, and among the generator's raw samples most of those on a large object collide
(91-93% in the shipped model's onpolicy_large): negatives it learns nothing from. With the filter
each pair generates `--oversample` x `--grasps` grasps and keeps the first `--grasps` whose open
hand clears the object's stored surface samples by MARGIN m (`gxjax.object_collision_free`); a pair
keeps fewer when fewer pass (none, for an object the hand cannot approach at all). The shards
record "object_filter", "oversample" and "generated_grasps" in their meta; the summary's
"kept_rate" per family is kept / generated.

Output (`--out`): one shard per input shard that has train objects, with the input's file name
and the labeller's payload layout, so `gxjax.GraspDataset(..., onpolicy_dirs=[out])` reads them:
  - the object members (names, hashes, ids, mass, COM, surface samples) are the input's, all of
    its objects; test-split objects are kept but get no grasps (`object_index` never names them);
  - `contact_points` are NaN (generated grasps have no sampler contacts); `pair_keys` (M, 2) are
    the key data each pair was generated with;
  - `meta` is the input's, plus "source": "on_generator", the checkpoint step, the run's workdir
    and preset, the point count, the input shard's folder/file/sha256 and the positions of the
    generated objects; `seed`, `backend` and `grasps_per_pair` describe this shard's grasps (the
    input's values are kept under meta["input"]).
  - manifest.json (rewritten atomically after every shard, like `label_run`'s) and summary.json
    (pairs, grasps, positive rate per family, wall time, generate vs label seconds; also printed).

Determinism: the pair (input shard s, object position m) uses the key
`fold_in(fold_in(key(seed), s), m)`, split into a cloud key and a sampling key; s is the input's
position in the list of all input shards (folders in the order given, files by name, the order
`GraspDataset` uses). The generator runs as one compiled call over a fixed number of objects (the
most train objects any input shard has; short shards are padded), so a pair's grasps do not depend
on which other pairs are done in the same call, on resumption or on the order of work.

Resume: an output shard that verifies (`read_shard`) and whose meta matches this run (input shard
sha256, checkpoint step, workdir, preset, points, grasps, seed, backend, protocol, object filter and
oversampling) is skipped
without loading the model; a corrupted or truncated one is redone, and so is a valid one from
another config (a newer checkpoint, say), with a warning. A rerun after training on does the
work again for the new step.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import sys
import time
import warnings
from pathlib import Path

import numpy as np

SOURCE = "on_generator"
# meta keys that must equal this run's for an existing output shard to be kept
_MATCH_KEYS = ("source", "format", "protocol_version", "checkpoint_step", "workdir", "preset", "points",
               "grasps_per_pair", "seed", "backend", "shard_index", "input_sha256", "object_filter", "oversample",
               "export_sha256")


class OnPolicyError(Exception):
    """Bad input for the on-generator labelling (missing checkpoint, wrong preset, no train objects,
    a gripper or object that cannot be rebuilt); the message names the problem."""


# ---- inputs --------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True, eq=False)
class InputShard:
    """One labeller shard, as far as planning needs it (the arrays are read again when it is done).

    index: position in the list of all input shards (the key's first fold_in).
    train: positions (within the shard) of its train-split objects, ascending.
    """

    index: int
    path: Path
    sha256: str
    meta: dict
    object_hashes: tuple[str, ...]
    object_ids: tuple[int, ...]
    train: tuple[int, ...]
    descriptor: np.ndarray  # (12,) float32, the gripper's

    @property
    def file(self) -> str:
        return self.path.name


def find_inputs(data_dirs) -> list[InputShard]:
    """Every shard of the labeller folders, verified, in `GraspDataset`'s order (folders as given,
    shards by file name; a folder's manifest lists its shards, else every *.npz in it)."""
    from gxjax._src.data import _read, _shard_files  # the loader's listing, so both agree on the order
    from mjx_label import ShardError, split_of

    inputs, names = [], {}
    for folder in [Path(d) for d in data_dirs]:
        try:
            files = _shard_files(folder)
        except FileNotFoundError as e:
            raise OnPolicyError(str(e)) from None
        for path, recorded in files:
            try:
                shard = _read(path, recorded)
            except ShardError as e:
                raise OnPolicyError(f"input shard unusable: {e}") from None
            if path.name in names:
                raise OnPolicyError(f"{path} and {names[path.name]} have the same file name, so their outputs "
                                    "would collide in one --out; run them into separate --out folders")
            names[path.name] = path
            hashes = tuple(str(h) for h in shard["object_hashes"])
            ids = shard["object_ids"] if "object_ids" in shard else \
                shard["meta"].get("object_start", 0) + np.arange(len(hashes))
            inputs.append(InputShard(
                index=len(inputs), path=path, sha256=str(shard["sha256"]), meta=shard["meta"],
                object_hashes=hashes, object_ids=tuple(int(i) for i in ids),
                train=tuple(m for m, h in enumerate(hashes) if split_of(h) == "train"),
                descriptor=np.asarray(shard["gripper_descriptor"], np.float32),
            ))
    return inputs


# ---- the checkpoint ------------------------------------------------------------------------------
# ModelConfig fields that do not change parameter shapes
_SHAPELESS = ("diffusion", "hard_fraction", "recentre_gripper", "max_box_depth")


def _plain(x):
    return json.loads(json.dumps(x, default=str))


def checkpoint_step(workdir: Path, preset: str):
    """(TrainConfig of `preset` with the run's own model config, the latest checkpoint step) of the run
    in `workdir`, without loading it; `workdir` may also be an exported model folder
    (`experiments.ship`, e.g. the shipped `gxjax/weights/default`: model.json + params.msgpack), whose
    recorded step stands for the checkpoint. Raises OnPolicyError when there is no run, checkpoint or
    model, or the preset's networks are not the ones the run trained (config.json or model.json
    records them).

    Only the networks must match the preset: settings that leave the parameters' shapes alone (the
    diffusion schedules and steps, hard mining) are the run's, so a run trained with
    `--translation-schedule cosine` samples with the cosine schedule it learnt."""
    import orbax.checkpoint as ocp

    from gxjax._src.sample import MODEL_FORMAT, _model_config, run_model_config
    from gxjax._src.train import TrainConfig

    cfg = TrainConfig.preset(preset)
    config, exported = workdir / "config.json", workdir / "model.json"
    if exported.is_file():
        record = json.loads(exported.read_text())
        if record.get("format") != MODEL_FORMAT:
            raise OnPolicyError(f"{exported} is not a gxjax model (format {record.get('format')!r}, "
                                f"want {MODEL_FORMAT!r})")
        trained, step = _model_config(record["model"]), int(record.get("step", -1))
    elif config.is_file():
        trained, step = run_model_config(json.loads(config.read_text())), None
    else:
        raise OnPolicyError(f"no checkpoint in {workdir}: neither a training run's config.json nor an exported "
                            "model's model.json (train a run there first: python -m experiments.train --workdir ...)")

    def networks(model) -> dict:
        return {k: v for k, v in _plain(dataclasses.asdict(model)).items() if k not in _SHAPELESS}

    if networks(trained) != networks(cfg.model):
        match = [p for p in ("ci", "small", "full") if networks(TrainConfig.preset(p).model) == networks(trained)]
        hint = f"it was trained with --preset {match[0]}" if match else "its networks match no preset"
        raise OnPolicyError(f"--preset {preset} does not match the checkpoint's shapes in {workdir}: {hint}")
    cfg = dataclasses.replace(cfg, model=trained)
    if step is not None:
        return cfg, step
    if not (workdir / "checkpoints").is_dir():
        raise OnPolicyError(f"no checkpoint in {workdir}: no checkpoints/ folder")
    manager = ocp.CheckpointManager(workdir / "checkpoints")
    step = manager.latest_step()
    manager.close()
    if step is None:
        raise OnPolicyError(f"no checkpoint in {workdir}: checkpoints/ is empty")
    return cfg, int(step)


def load_params(workdir: Path, cfg, step: int) -> dict:
    """The model parameters (with both kappas; the run's parameter average when it keeps one) of
    checkpoint `step`, restored without computing an initialisation (`train.restore`); an exported
    model folder's own parameters."""
    from gxjax._src.train import restore

    if (workdir / "model.json").is_file():
        from gxjax._src.sample import load

        return load(workdir).params
    try:
        state, _ = restore(workdir, step, cfg.model)
    except (ValueError, TypeError, KeyError) as e:  # orbax's shape / structure mismatches
        raise OnPolicyError(f"checkpoint {step} in {workdir} does not fit --preset's shapes: {e}") from e
    return state.model_params()


# ---- rebuilding what the labeller simulated -------------------------------------------------------
def rebuild_gripper(meta: dict, descriptor: np.ndarray, where: Path, folders: dict | None = None):
    """The `procgrip.Gripper` a shard was labelled with: one of `folders` ({name: Gripper} of the
    gripper folders given) by name, else procedural ones from (family, seed), real ones by name. Its
    name and descriptor, and its digest where the shard records one, must equal the shard's (else
    the labels would be for another hand)."""
    import procgrip
    from experiments.label import procedural_name
    from mjx_label._src.shards import gripper_digest

    name, family, seed = meta.get("gripper_name"), meta.get("gripper_family"), meta.get("gripper_seed")
    if name in (folders or {}):
        gripper = folders[name]
    elif seed is not None and procedural_name(str(name)) == (family, seed):
        gripper = procgrip.generate(family, int(seed))
    elif name in procgrip.real_gripper_names():
        gripper = procgrip.real_gripper(name)
    else:
        raise OnPolicyError(f"{where}: cannot rebuild gripper {name!r} (family {family!r}, seed {seed!r}): "
                            "it is neither procedural nor a shipped real gripper; pass its gripper folder "
                            "(--folders)")
    if gripper.name != name:
        raise OnPolicyError(f"{where}: rebuilding gripper {name!r} gave {gripper.name!r}")
    digest = meta.get("gripper_sha256")
    if digest is not None and digest != gripper_digest(gripper):
        raise OnPolicyError(f"{where}: gripper {name!r} is not the hand the shard was labelled with (its MJCF "
                            "or meshes differ: the folder edited, or procgrip changed since labelling?)")
    if not np.allclose(np.asarray(gripper.descriptor, np.float32), descriptor, atol=1e-6):
        raise OnPolicyError(f"{where}: gripper {name!r} rebuilt with another descriptor than the shard's "
                            "(procgrip changed since labelling?)")
    return gripper


def rebuild_object(inp: InputShard, m: int):
    """Object `m` of an input shard, from its source and id; its hash must equal the shard's."""
    import mjx_label

    sources = inp.meta.get("object_sources") or []
    if m >= len(sources):
        raise OnPolicyError(f"{inp.path}: meta lacks the source of object {m}")
    source, index = sources[m], inp.object_ids[m]
    try:
        obj = mjx_label.load_object(source, index)
    except Exception as e:  # ObjectError, a missing optional dependency ...
        raise OnPolicyError(f"{inp.path}: cannot rebuild object {m} ({source!r} #{index}): {e}") from e
    if obj.hash != inp.object_hashes[m]:
        raise OnPolicyError(f"{inp.path}: object {m} rebuilt from {source!r} #{index} ({obj.name}) has hash "
                            f"{obj.hash[:12]}..., the shard has {inp.object_hashes[m][:12]}... (the labeller's "
                            "object list was not indices 0..M-1 of one source, or the source changed)")
    return obj


# ---- sampling -------------------------------------------------------------------------------------
def pair_key(seed: int, shard_index: int, object_index: int):
    """The JAX key of one (input shard, object) pair."""
    import jax

    return jax.random.fold_in(jax.random.fold_in(jax.random.key(int(seed)), int(shard_index)), int(object_index))


def key_data(key) -> np.ndarray:
    """(2,) uint32 raw data of a key (the shard's `pair_keys` row)."""
    import jax

    return np.asarray(jax.random.key_data(key), np.uint32).reshape(-1)[:2]


def make_sampler(cfg, params, objects: int, surface_points: int, points: int, grasps: int):
    """A compiled `sample(params, surfaces (B, S, 3), descriptor (B, 12), family (B,), keys (B,))
    -> (B, G, 4, 4)` for B = `objects`, S = `surface_points`, P = `points`, G = `grasps`.

    Each row takes a random subset of P of its S surface samples (with replacement only when
    P > S) from its own key and generates G grasps from another split of it, so a row's output
    depends on its own inputs only (padding rows change nothing). Returns (fn, compile seconds).
    """
    import jax
    import jax.numpy as jnp

    from gxjax._src import models
    from gxjax._src.sample import MATMUL_PRECISION

    def one(p, surface, descriptor, family, key):
        k_cloud, k_sample = jax.random.split(key)
        idx = jax.random.choice(k_cloud, surface.shape[0], (points,), replace=points > surface.shape[0])
        return models.generate(p, cfg.model, surface[idx][None], descriptor[None], family[None], k_sample, grasps)[0]

    batched = jax.vmap(one, in_axes=(None, 0, 0, 0, 0))
    keys = jnp.stack([pair_key(0, 0, i) for i in range(objects)])  # only their type and shape matter
    start = time.perf_counter()
    # the precision `gxjax.sample` generates at, so that the discriminator trains on the samples
    # users get (on a GPU, JAX's own default would let the products run in TF32)
    with jax.default_matmul_precision(MATMUL_PRECISION):
        fn = jax.jit(batched).lower(params, jnp.zeros((objects, surface_points, 3), jnp.float32),
                                    jnp.zeros((objects, 12), jnp.float32), jnp.zeros((objects,), jnp.int32),
                                    keys).compile()
    return fn, time.perf_counter() - start


def generate_shard(sample, params, batch: int, shard: dict, positions, family: int, keys) -> dict[int, np.ndarray]:
    """{object position: (G, 4, 4) float32 grasps in the object frame} for `positions` of `shard`,
    `batch` objects per compiled call (the last call padded with copies of its first row, whose
    outputs are dropped). keys: one JAX key per object position of the shard."""
    import jax.numpy as jnp

    surfaces = np.asarray(shard["surface_points"], np.float32)
    descriptor = np.tile(np.asarray(shard["gripper_descriptor"], np.float32), (batch, 1))
    family = np.full(batch, family, np.int32)
    out = {}
    for start in range(0, len(positions), batch):
        chunk = list(positions[start:start + batch])
        rows = chunk + [chunk[0]] * (batch - len(chunk))
        grasps = np.asarray(sample(params, surfaces[rows], descriptor, family, jnp.stack([keys[m] for m in rows])))
        for j, m in enumerate(chunk):
            out[m] = grasps[j].astype(np.float32)
    return out


# ---- labelling and the shard ----------------------------------------------------------------------
def label_pairs(gripper, objects, poses, backend: str, threads=None, batch_size=None, max_pieces=None):
    """`mjx_label.label_batch` with the default protocol and the collision flags computed (colliding
    samples become negatives without simulation). A module-level seam, so tests can count calls."""
    from mjx_label import label_batch

    return label_batch(gripper, objects, poses, backend, None, threads=threads, collides=None,
                       batch_size=batch_size, max_pieces=None if backend == "c" else max_pieces)


# object members copied from the input shard unchanged (the loader keys pairs on `object_hashes`)
_OBJECT_MEMBERS = ("object_names", "object_hashes", "object_ids", "object_mass", "object_com", "surface_points",
                   "surface_normals")


def shard_payload(shard: dict, grasps: dict[int, np.ndarray], labels: list, keys: np.ndarray) -> dict:
    """The labeller's payload (`mjx_label._src.run._label_item`'s members and dtypes) for the
    generated grasps of the object positions in `grasps` (ascending) and their `labels`.

    keys: (M, 2) uint32 the key data of every object position (the `pair_keys` member). Object
    members are the input's; contact points are NaN (generated grasps have none)."""
    positions = sorted(grasps)
    n_sides = len(labels[0].sides)

    def cat(fn, dtype, shape):
        arrays = [np.asarray(fn(m, lab)).astype(dtype).reshape((-1,) + shape) for m, lab in zip(positions, labels)]
        return np.concatenate(arrays) if arrays else np.zeros((0,) + shape, dtype)

    n = sum(len(grasps[m]) for m in positions)
    payload = {
        "poses": cat(lambda m, lab: grasps[m], np.float32, (4, 4)),
        "success": cat(lambda m, lab: lab.success, bool, ()),
        "initial_collision": cat(lambda m, lab: lab.initial_collision, bool, ()),
        "simulated": cat(lambda m, lab: lab.simulated, bool, ()),
        "contacts_per_side": cat(lambda m, lab: lab.contacts_per_side, np.int16, (n_sides,)),
        "sides": np.asarray(labels[0].sides, np.int8),
        "slip_translation": cat(lambda m, lab: lab.slip_translation, np.float32, ()),
        "slip_rotation": cat(lambda m, lab: lab.slip_rotation, np.float32, ()),
        "time_held": cat(lambda m, lab: lab.time_held, np.float32, ()),
        "final_relative_pose": cat(lambda m, lab: lab.final_relative_pose, np.float32, (4, 4)),
        "contact_points": np.full((n, 2, 3), np.nan, np.float32),
        "object_index": np.concatenate([np.full(len(grasps[m]), m, np.int32) for m in positions]),
        "gripper_descriptor": np.asarray(shard["gripper_descriptor"], np.float32),
        "pair_keys": np.asarray(keys, np.uint32),
    }
    payload.update({k: shard[k] for k in _OBJECT_MEMBERS if k in shard})
    return payload


def output_meta(inp: InputShard, run: dict) -> dict:
    """The input's meta with this run's on-generator fields (module docstring)."""
    base = inp.meta
    return {
        **base,
        **run,
        "source": SOURCE,
        "shard_index": inp.index,
        "input_sha256": inp.sha256,
        "generated_objects": list(inp.train),
        "input": {"dir": str(inp.path.parent.resolve()), "file": inp.file, "sha256": inp.sha256,
                  **{k: base.get(k) for k in ("seed", "backend", "grasps_per_pair", "protocol_version")}},
    }


def _record(inp: InputShard, payload_or_shard: dict, digest: str, status: str) -> dict:
    success = np.asarray(payload_or_shard["success"], bool)
    meta = payload_or_shard["meta"]
    return {
        "file": inp.file,
        "input": str(inp.path),
        "gripper": inp.meta.get("gripper_name"),
        "family": inp.meta.get("gripper_family"),
        "objects": list(inp.train),
        "pairs": len(inp.train),
        "grasps": len(success),
        # before the object filter (= grasps without it)
        "generated": int(meta.get("generated_grasps", len(success))),
        "positives": int(success.sum()),
        "initial_collisions": int(np.asarray(payload_or_shard["initial_collision"], bool).sum()),
        "sha256": digest,
        "status": status,
    }


def _existing(path: Path, want: dict) -> tuple[str, dict | None]:
    """("missing" | "corrupted" | "stale" | "resumed", the shard when resumed) for an output path."""
    from mjx_label import ShardError, read_shard

    if not path.exists():
        return "missing", None
    try:
        shard = read_shard(path)
    except ShardError as e:
        warnings.warn(f"redoing corrupted on-generator shard: {e}", stacklevel=3)
        return "corrupted", None
    # .get on both sides: shards from before the object filter carry no filter keys, and match a run without it
    if any(shard["meta"].get(k) != want.get(k) for k in _MATCH_KEYS):
        warnings.warn(f"redoing {path}: it was made with another checkpoint or config", stacklevel=3)
        return "stale", None
    return "resumed", shard


def _check_protocol(inputs) -> None:
    """The inputs' labels and ours must come from one protocol, or the discriminator would learn two
    success rules at once."""
    from mjx_label import Protocol

    ours = Protocol().version
    for inp in inputs:
        if inp.meta.get("protocol_version") != ours:
            raise OnPolicyError(f"{inp.path} was labelled with protocol {inp.meta.get('protocol_version')!r}, "
                                f"this build labels with {ours!r}: relabel the input first")


def _load_folders(paths) -> dict:
    """{name: Gripper} of the gripper folders `paths`; OnPolicyError for one that does not load or
    a name given twice."""
    import procgrip

    folders = {}
    for path in paths:
        try:
            gripper = procgrip.load(path)
        except procgrip.GripperError as e:
            raise OnPolicyError(f"--folders: {e}") from None
        if gripper.name in folders:
            raise OnPolicyError(f"--folders: two folders hold a hand named {gripper.name!r}")
        folders[gripper.name] = gripper
    return folders


def _prepare(todo, backend: str, folders: dict):
    """Rebuild (and check) every gripper and object the work needs before any long computation, so a
    bad input fails in seconds. Returns ({gripper name: Gripper}, MJX template pieces or None)."""
    grippers, pieces = {}, 0
    for inp in todo:
        name = inp.meta.get("gripper_name")
        if name not in grippers:
            grippers[name] = rebuild_gripper(inp.meta, inp.descriptor, inp.path, folders)
        for m in inp.train:
            pieces = max(pieces, int(np.sum(rebuild_object(inp, m).piece_mask)))
    # MJX pays for every template piece each step: use the smallest template every object fits
    return grippers, (pieces if backend == "mjx" else None)


def _family_index(inp: InputShard) -> int:
    from gxjax._src.data import FAMILIES

    family = inp.meta.get("gripper_family")
    if family not in FAMILIES:
        raise OnPolicyError(f"{inp.path}: gripper family {family!r} is not one of {FAMILIES}")
    return FAMILIES.index(family)


# ---- the job -------------------------------------------------------------------------------------
def label_onpolicy(
    data_dirs,
    workdir,
    out_dir,
    preset: str = "ci",
    grasps: int = 2000,
    backend: str = "auto",
    seed: int = 0,
    points: int | None = None,
    threads: int | None = None,
    batch_size: int | None = None,
    progress: bool = True,
    config: dict | None = None,
    object_filter: float | None = None,
    oversample: int = 4,
    gripper_folders=(),
) -> dict:
    """Generate `grasps` grasps per train-split (gripper, object) pair of the labeller folders with
    the latest checkpoint of `workdir` (or the exported model there), label them and write
    on-generator shards to `out_dir`.

    points: P, surface samples per cloud (default: the preset's `DataConfig.num_points`); threads:
    C rollout threads; batch_size: MJX grasps per compiled call.
    object_filter: None, or a margin in m: generate `oversample` x `grasps` per pair and keep the
    first `grasps` of those whose open hand clears the object's stored surface samples by it
    (`gxjax.object_collision_free`, the planner's object filter), so the discriminator learns on
    what `gxjax.sample` asks it to rank; a pair keeps fewer when fewer pass (module docstring).
    gripper_folders: gripper folders of hands that are neither procedural nor shipped (labelled
    with `experiments.label --folders`), found by name.
    Returns the summary (also written to `out_dir`/summary.json). Raises OnPolicyError for bad input
    (module docstring).
    """
    from tqdm import tqdm

    from gxjax._src.sample import export_digest
    from mjx_label import Protocol, write_shard
    from mjx_label._src.protocol import resolve_backend
    from mjx_label._src.shards import SHARD_FORMAT

    wall_start = time.perf_counter()
    grasps = int(grasps)
    if grasps < 1 or (points is not None and points < 1):
        raise OnPolicyError(f"--grasps and --points must be >= 1, got {grasps} and {points}")
    if object_filter is not None:
        object_filter, oversample = float(object_filter), int(oversample)
        if not (np.isfinite(object_filter) and object_filter >= 0) or oversample < 1:
            raise OnPolicyError(f"--object-filter must be a margin >= 0 m and --oversample >= 1, got "
                                f"{object_filter} and {oversample}")
    try:
        backend = resolve_backend(backend)
    except ValueError as e:
        raise OnPolicyError(str(e)) from None
    folders = _load_folders(gripper_folders)
    workdir, out = Path(workdir).resolve(), Path(out_dir)
    data_dirs = [data_dirs] if isinstance(data_dirs, (str, Path)) else list(data_dirs)
    if any(out.resolve() == Path(d).resolve() for d in data_dirs):
        raise OnPolicyError(f"--out {out} is one of the --data folders: its shards would replace the labeller's")
    cfg, step = checkpoint_step(workdir, preset)
    points = int(points or cfg.data.num_points)
    inputs = find_inputs(data_dirs)
    usable = [i for i in inputs if i.train]
    if not usable:
        raise OnPolicyError(f"no train-split objects in the {len(inputs)} shards of {[str(d) for d in data_dirs]}: "
                            "on-generator data is made for training objects only")
    _check_protocol(usable)
    protocol_version = Protocol().version
    run_meta = {"format": SHARD_FORMAT, "protocol_version": protocol_version, "checkpoint_step": step,
                "workdir": str(workdir), "preset": preset, "points": points, "grasps_per_pair": int(grasps),
                "seed": int(seed), "backend": backend, "object_filter": object_filter,
                "oversample": oversample if object_filter is not None else None}
    digest = export_digest(workdir)
    if digest is not None:  # an export: the next `ship` may write the same step again
        run_meta["export_sha256"] = digest

    out.mkdir(parents=True, exist_ok=True)
    counts = {"inputs": len(inputs), "without_train_objects": len(inputs) - len(usable), "resumed": 0,
              "corrupted": 0, "stale": 0, "labelled": 0}
    records, todo = _plan(out, usable, run_meta, counts)
    _write_manifest(out, usable, records, counts, run_meta, complete=not todo)
    times = {"prepare_seconds": 0.0, "compile_seconds": 0.0, "generate_seconds": 0.0, "filter_seconds": 0.0,
             "label_seconds": 0.0, "write_seconds": 0.0}
    labelled = {"pairs": 0, "grasps": 0}
    if todo:
        start = time.perf_counter()
        grippers, max_pieces = _prepare(todo, backend, folders)
        params = load_params(workdir, cfg, step)
        times["prepare_seconds"] = time.perf_counter() - start
        batch = max(len(i.train) for i in todo)  # one compile for the run (per surface sample count)
        samplers: dict[int, object] = {}
        per_pair = grasps * (oversample if object_filter is not None else 1)  # before the object filter

        def sampler(surface_count: int):
            if surface_count not in samplers:
                samplers[surface_count], seconds = make_sampler(cfg, params, batch, surface_count, points, per_pair)
                times["compile_seconds"] += seconds
            return samplers[surface_count]

        with tqdm(total=sum(len(i.train) for i in todo) * grasps, unit="grasp", unit_scale=True,
                  disable=not progress, desc="on-generator", dynamic_ncols=True) as bar:
            for inp in todo:
                payload, generated_count = _do_shard(inp, sampler, params, batch, grippers, seed, backend, threads,
                                                     batch_size, max_pieces, times, object_filter, grasps)
                payload["meta"] = {**output_meta(inp, run_meta), "generated_grasps": generated_count}
                start = time.perf_counter()
                digest = write_shard(out / inp.file, payload)
                times["write_seconds"] += time.perf_counter() - start
                counts["labelled"] += 1
                labelled["pairs"] += len(inp.train)
                labelled["grasps"] += len(payload["success"])
                records[inp.file] = _record(inp, payload, digest, "labelled")
                _write_manifest(out, usable, records, counts, run_meta, complete=False)
                bar.update(len(inp.train) * grasps)
    _write_manifest(out, usable, records, counts, run_meta, complete=True)
    return _summary(out, records, counts, times, run_meta, labelled, time.perf_counter() - wall_start, config)


def _plan(out: Path, usable, run_meta: dict, counts: dict) -> tuple[dict[str, dict], list[InputShard]]:
    """Records of the output shards that stand (status "resumed") and the inputs still to do;
    removes temp files a killed run left and counts corrupted / stale outputs in `counts`."""
    records, todo = {}, []
    for inp in usable:
        for stray in out.glob(f".{inp.file}.*.tmp"):
            stray.unlink()
        status, shard = _existing(out / inp.file, output_meta(inp, run_meta))
        if status == "resumed":
            counts["resumed"] += 1
            records[inp.file] = _record(inp, shard, shard["sha256"], "resumed")
            continue
        if status != "missing":
            counts[status] += 1
        todo.append(inp)
    return records, todo


def _write_manifest(out: Path, usable, records: dict, counts: dict, run_meta: dict, complete: bool) -> None:
    """manifest.json (atomically): the run's settings, counts and one record per output shard done,
    in input order; `GraspDataset` lists an on-generator folder's shards from it."""
    from mjx_label._src.shards import atomic_write_text

    shards = [records[i.file] for i in usable if i.file in records]
    manifest = {**run_meta, "source": SOURCE, "complete": complete,
                "counts": {**counts, "shards_done": len(shards), "pairs": sum(s["pairs"] for s in shards),
                           "grasps": sum(s["grasps"] for s in shards),
                           "positives": sum(s["positives"] for s in shards)},
                "shards": shards}
    atomic_write_text(out / "manifest.json", json.dumps(manifest, indent=1) + "\n")


def _do_shard(inp: InputShard, sampler, params, batch: int, grippers: dict, seed: int, backend: str, threads,
              batch_size, max_pieces, times: dict, object_filter: float | None, grasps: int) -> tuple[dict, int]:
    """Generate, filter (`object_filter` not None: the first `grasps` clear of the object's surface
    samples) and label the train pairs of one input shard; returns (its payload (no meta yet), the
    number of grasps generated) and adds to `times`' generate / filter / label seconds."""
    from mjx_label import read_shard

    shard = read_shard(inp.path)
    if shard["sha256"] != inp.sha256:
        raise OnPolicyError(f"{inp.path} changed while this job ran")
    keys = [pair_key(seed, inp.index, m) for m in range(len(inp.object_hashes))]
    sample = sampler(int(np.asarray(shard["surface_points"]).shape[1]))  # compiles on first use, timed apart
    start = time.perf_counter()
    generated = generate_shard(sample, params, batch, shard, inp.train, _family_index(inp), keys)
    times["generate_seconds"] += time.perf_counter() - start
    for m, g in generated.items():
        if not np.all(np.isfinite(g)):
            raise OnPolicyError(f"{inp.path}: the generator gave non-finite grasps for object {m}")
    count = sum(len(g) for g in generated.values())
    gripper = grippers[inp.meta["gripper_name"]]
    if object_filter is not None:
        from gxjax import object_collision_free

        start = time.perf_counter()
        surfaces = np.asarray(shard["surface_points"], np.float32)
        generated = {m: g[object_collision_free(g, surfaces[m], gripper, object_filter)][:grasps]
                     for m, g in generated.items()}
        times["filter_seconds"] += time.perf_counter() - start
    start = time.perf_counter()
    objects = [rebuild_object(inp, m) for m in inp.train]  # memoised by load_object
    labels = label_pairs(gripper, objects, [generated[m] for m in inp.train], backend,
                         threads=threads, batch_size=batch_size, max_pieces=max_pieces)
    times["label_seconds"] += time.perf_counter() - start
    return shard_payload(shard, generated, labels, np.stack([key_data(k) for k in keys])), count


def _summary(out: Path, records: dict, counts: dict, times: dict, run_meta: dict, labelled: dict, wall: float,
             config: dict | None) -> dict:
    """summary.json (also returned): totals over every output shard (resumed ones too) and per
    family, this call's times (s) and throughput, the run's settings."""
    import jax

    from mjx_label._src.run import versions
    from mjx_label._src.shards import atomic_write_text

    per_family: dict[str, dict] = {}
    for rec in records.values():
        f = per_family.setdefault(rec["family"], {"pairs": 0, "grasps": 0, "generated": 0, "positives": 0,
                                                  "initial_collisions": 0})
        for k in f:
            f[k] += rec[k]
    for f in per_family.values():
        f["positive_rate"] = f["positives"] / f["grasps"] if f["grasps"] else None
        f["collision_rate"] = f["initial_collisions"] / f["grasps"] if f["grasps"] else None
        f["kept_rate"] = f["grasps"] / f["generated"] if f["generated"] else None  # 1 without the object filter
    total = sum(r["grasps"] for r in records.values())
    positives = sum(r["positives"] for r in records.values())
    device = jax.devices()[0]
    busy = times["generate_seconds"] + times["label_seconds"]
    summary = {
        "wall_seconds": wall,
        **times,
        "pairs_labelled": labelled["pairs"],
        "grasps_labelled": labelled["grasps"],
        # generation + simulation only (compile, checkpoint loading and writing apart)
        "grasps_per_second": labelled["grasps"] / busy if labelled["grasps"] and busy > 0 else 0.0,
        "pairs": sum(r["pairs"] for r in records.values()),
        "total_grasps": total,
        "positive_rate": positives / total if total else None,
        "per_family": per_family,
        "shards": counts,
        **{k: run_meta[k] for k in ("checkpoint_step", "workdir", "preset", "points", "grasps_per_pair", "seed",
                                    "backend", "protocol_version", "object_filter", "oversample")},
        "device": f"{device.platform}:{getattr(device, 'device_kind', '')}",
        "host": platform.node(),
        "argv": sys.argv,
        "versions": versions(),
        "config": config or {},
    }
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=1, default=str) + "\n")
    return summary


# ---- the command ---------------------------------------------------------------------------------
def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m experiments.onpolicy", description=__doc__.split("\n")[0])
    p.add_argument("--data", nargs="+", required=True, help="labeller output folder(s)")
    p.add_argument("--workdir", required=True,
                   help="training run folder (its latest checkpoint samples) or an exported model folder")
    p.add_argument("--preset", choices=("ci", "small", "full"), default="ci", help="the run's preset (default ci)")
    p.add_argument("--out", required=True, help="output folder of on-generator shards")
    p.add_argument("--grasps", type=int, default=2000, help="generated grasps per pair (default 2000, the paper's)")
    p.add_argument("--backend", choices=("auto", "c", "mjx"), default="auto",
                   help="auto: MJX on an accelerator, else MuJoCo C")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--points", type=int, default=None, help="points per cloud (default: the preset's num_points)")
    p.add_argument("--threads", type=int, default=None, help="C rollout threads (default: all cores)")
    p.add_argument("--batch-size", type=int, default=None, help="MJX grasps per compiled call")
    p.add_argument("--object-filter", type=float, default=None, metavar="MARGIN",
                   help="keep only grasps whose open hand clears the object by MARGIN m (gxjax.sample's object "
                        "filter; e.g. 0.001); default off")
    p.add_argument("--oversample", type=int, default=4,
                   help="with --object-filter: generate this many times --grasps per pair (default 4)")
    p.add_argument("--folders", nargs="+", default=[], metavar="DIR",
                   help="gripper folders of the data's hands that are neither procedural nor shipped")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p.parse_args(argv)


def main(argv=None) -> dict:
    args = parse_args(argv)
    try:
        summary = label_onpolicy(args.data, args.workdir, args.out, preset=args.preset, grasps=args.grasps,
                                 backend=args.backend, seed=args.seed, points=args.points, threads=args.threads,
                                 batch_size=args.batch_size, progress=not args.no_progress,
                                 config={"cli": vars(args)}, object_filter=args.object_filter,
                                 oversample=args.oversample, gripper_folders=args.folders)
    except OnPolicyError as e:
        raise SystemExit(f"error: {e}") from None
    print(json.dumps({k: v for k, v in summary.items() if k not in ("config", "argv", "versions")}, indent=1,
                     default=str))
    print(f"summary: {Path(args.out) / 'summary.json'}")
    return summary


if __name__ == "__main__":
    main()
