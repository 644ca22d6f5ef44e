"""Label shards: one `.npz` per (gripper, object chunk), hashed, written atomically.

Why npz: numpy alone writes and reads it (no extra dependency: no zarr, array_record or pyarrow),
so the training loader reads shards with numpy and no mujoco/procgrip import; `np.load` opens the
zip lazily and reads a member only when it is asked for (a loader that wants only `poses` and
`success` never touches the point clouds); the members are plain `.npy` files any tool can read.
Shards are stored uncompressed (`np.savez`): the bulk is float32 geometry that compresses poorly,
and uncompressed members read fastest.

Members (N grasps, M objects in the chunk, S finger sides, P = `NUM_SURFACE_POINTS` = 2048):
  poses                (N, 4, 4) float32  T_obj_grasp: the gripper base frame in the frame of the
                                          grasp's object (DESIGN.md); 4x4, not t + wxyz, so the
                                          loader converts to whatever rotation format it wants
  success              (N,) bool          held at the end of the protocol
  initial_collision    (N,) bool          the open gripper penetrated the object (not simulated)
  simulated            (N,) bool
  contacts_per_side    (N, S) int16       contacts per finger side at the end (`sides` order)
  sides                (S,) int8          the finger side keys (-1 / +1)
  slip_translation     (N,) float32       m (NaN when not simulated)
  slip_rotation        (N,) float32       rad (NaN when not simulated)
  time_held            (N,) float32       s
  final_relative_pose  (N, 4, 4) float32  the object frame in the hand frame at the end (NaN ...)
  contact_points       (N, 2, 3) float32  the sampler's contact points, object frame (NaN unused)
  object_index         (N,) int32         index of the grasp's object in the chunk (0..M-1)
  gripper_descriptor   (12,) float32      `Gripper.descriptor`
  object_names         (M,) str           `Object.name`
  object_hashes        (M,) str           `Object.hash` (content hash of the mesh)
  object_ids           (M,) int64         object id: the run's first_object + list index (experiments.label: the source index)
  object_mass          (M,) float32       kg, as simulated (`scene.simulated_mass`: the object's own,
                                          or the protocol's minimum for a lighter one)
  object_com           (M, 3) float32     object frame, m
  surface_points       (M, P, 3) float32  object frame, m (training point clouds)
  surface_normals      (M, P, 3) float32  outward unit normals
  pair_keys            (M, 2) uint32      the JAX key data each (gripper, object) was sampled with
  meta                 () str             JSON: format version, gripper name/family/seed/index/sha256,
                                          protocol version, seed, backend, grasps per pair, ...
  sha256               () str             hex sha256 of every other member (see `payload_hash`)

The hash covers the payload, not the zip bytes: for every member but `sha256`, in sorted name
order, its name, dtype, shape and raw bytes. `read_shard` recomputes it, so a flipped bit in any
array, a truncated file or a missing member raises `ShardError` naming the file; nothing corrupted
is ever returned. Writes go to a temp file in the same folder, are fsynced and then `os.replace`d
onto the final name, so a killed writer leaves either the old shard, the new one, or a stray
`.<name>.*.tmp` file, never a half-written `.npz`.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np

SHARD_FORMAT = "mjx_label-shard-1"
HASH_KEY = "sha256"
META_KEY = "meta"

REQUIRED = (
    "poses",
    "success",
    "initial_collision",
    "simulated",
    "contacts_per_side",
    "sides",
    "slip_translation",
    "slip_rotation",
    "time_held",
    "final_relative_pose",
    "object_index",
    "gripper_descriptor",
    "object_names",
    "object_hashes",
    "surface_points",
    "surface_normals",
    META_KEY,
)


class ShardError(Exception):
    """A shard is missing, truncated, corrupted (hash mismatch) or malformed; the message names it."""


def payload_hash(arrays: dict[str, np.ndarray]) -> str:
    """sha256 over the members (all but `sha256`) in sorted name order: name, dtype, shape, bytes."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        if name == HASH_KEY:
            continue
        a = np.ascontiguousarray(arrays[name])
        h.update(name.encode() + b"\0" + a.dtype.str.encode() + b"\0" + repr(a.shape).encode() + b"\0")
        h.update(a.tobytes())
    return h.hexdigest()


def gripper_digest(gripper) -> str:
    """sha256 of a `procgrip.Gripper` as simulated: its MJCF and mesh files (meta "gripper_sha256").
    A gripper folder edited under the same name (another force limit, another pad) then labels
    again instead of resuming."""
    h = hashlib.sha256(gripper.xml.encode())
    for name in sorted(gripper.assets):
        h.update(name.encode() + b"\0" + gripper.assets[name])
    return h.hexdigest()


def _as_arrays(payload: dict) -> dict[str, np.ndarray]:
    out = {}
    for name, value in payload.items():
        if name == META_KEY and isinstance(value, dict):
            value = json.dumps(value, sort_keys=True)
        a = np.asarray(value)
        if a.dtype == object:
            raise ShardError(f"member {name!r} has dtype object (not storable without pickle)")
        out[name] = a
    return out


def _file_mode() -> int:
    """0o666 less the umask (mkstemp creates 0o600 files; shards should be readable like any file)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def write_shard(path, payload: dict) -> str:
    """Write `payload` (member name -> array; `meta` may be a dict, stored as JSON) to `path`
    atomically and return its payload sha256. Missing required members raise `ShardError`."""
    path = Path(path)
    arrays = _as_arrays(payload)
    missing = [k for k in REQUIRED if k not in arrays]
    if missing:
        raise ShardError(f"{path}: payload lacks {missing}")
    arrays.pop(HASH_KEY, None)
    digest = payload_hash(arrays)
    arrays[HASH_KEY] = np.asarray(digest)
    _atomic_write(path, "wb", lambda f: np.savez(f, **arrays))
    return digest


def read_shard(path, verify: bool = True) -> dict:
    """All members of the shard at `path` as numpy arrays, `meta` parsed into a dict.

    verify: recompute the payload hash and compare it with the stored one (default). Raises
    `ShardError` naming the file when it is missing, truncated, not a shard, or does not match."""
    path = Path(path)
    if not path.is_file():
        raise ShardError(f"{path}: no such shard")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {name: z[name] for name in z.files}
    except Exception as e:  # zipfile.BadZipFile, EOFError, ValueError, OSError, zlib.error, CRC errors ...
        raise ShardError(f"{path}: unreadable shard (truncated or corrupted): {type(e).__name__}: {e}") from e
    if HASH_KEY not in arrays:
        raise ShardError(f"{path}: no {HASH_KEY!r} member (truncated or not a shard)")
    missing = [k for k in REQUIRED if k not in arrays]
    if missing:
        raise ShardError(f"{path}: missing members {missing}")
    stored = str(arrays.pop(HASH_KEY))
    if verify:
        actual = payload_hash(arrays)
        if actual != stored:
            raise ShardError(f"{path}: sha256 mismatch (stored {stored[:12]}..., payload {actual[:12]}...): corrupted")
    try:
        meta = json.loads(str(arrays[META_KEY]))
    except ValueError as e:
        raise ShardError(f"{path}: meta is not JSON: {e}") from e
    arrays[META_KEY] = meta
    arrays[HASH_KEY] = stored
    return arrays


def _atomic_write(path: Path, mode: str, write) -> None:
    """Write `path` through `write(file)` into a temp file in the same folder, fsync, then
    `os.replace`: readers see the old file or the whole new one, never a part."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode) as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, _file_mode())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path, text: str) -> None:
    """Write a text file atomically (temp file in the same folder, fsync, `os.replace`)."""
    _atomic_write(Path(path), "w", lambda f: f.write(text))


def diverged(simulated, slip_translation, slip_rotation) -> np.ndarray:
    """(N,) bool, simulated grasps whose rollout blew up (a non-finite slip). The protocol's verdict
    labels them failures, but the simulation said nothing about the grasp, so training leaves them
    out and run summaries count them. Takes the shard fields (or `Labels`' own)."""
    finite = np.isfinite(np.asarray(slip_translation, np.float64)) & np.isfinite(np.asarray(slip_rotation, np.float64))
    return np.asarray(simulated, bool) & ~finite
