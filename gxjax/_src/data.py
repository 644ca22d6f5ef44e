"""Training batches from the labeller's shards: point clouds (full or partial), augmentation, kappa.

Source. One or more `mjx_label.label_run` output folders (shards listed by their `manifest*.json`;
a folder without a manifest contributes every `*.npz` in it), plus optional on-generator folders in
the same shard format (the generator's own samples labelled in simulation). A training example is a
(shard, object) pair, i.e. one (gripper, object) pair with all its labelled grasps. Shards are read
only through `mjx_label.read_shard`, which verifies each one's sha256: a corrupted or truncated
shard raises `ShardError` naming the file, nothing is read silently. This module needs numpy alone
(never mujoco, not even jax), so data workers stay light.

Frames and units: metres. Shards hold grasps as `T_obj_grasp` and surface samples in the object
frame. A batch is expressed in the frame of the cloud's mean after augmentation: the object frame
rotated by the augmentation rotation `R` about its origin, then translated by `-centre`. So a point
maps back as `x_obj = R.T @ (x_batch + centre)`, and a grasp by adding `centre` to its translation
and then left-multiplying by R.T (as a 4x4 rotation). The loader applies NO kappa scaling (the
model multiplies points and translations by `kappa` itself).

Point clouds (REFERENCE.md "Training (official recipe)"): a fraction `partial_fraction` are partial
views, the rest random subsets of the 2048 surface samples. A partial view puts a camera 0.3-0.6 m
from the object's bounding-box centre (direction uniform on the sphere) and keeps the samples that
`partial_view` finds visible; a fraction `table_fraction` of the partial views stand the object on a
table (the plane at its lowest z, the object frame's z up), look from `table_elevation` above the
plane and add the visible table points of a `table_margin` band around the footprint: the official
renderer segments the object out of a table scene and its edge noise leaks table pixels into the
object cloud, so only a band near the object, not the whole table, belongs in the cloud. Gaussian
noise (`point_noise`) is added to every cloud; each is resampled to exactly `num_points` (with
replacement when fewer are visible).

Generator batches hold only positives, drawn with replacement; for partial clouds only positives
whose open box (descriptor[0:6]) holds at least one cloud point (GGX's visible-grasp filter, without
its standoff), so the generator is not asked for grasps on the unseen side. Discriminator batches
mix five sources (`SOURCES`, `DataConfig.discriminator_mix`); see `mix_counts` for what happens
when a source is empty.

Determinism: a batch is a pure function of (dataset content, config, seed, step, process_index).
The pairs of step k are positions [k*B, (k+1)*B) of an endless sequence of per-epoch permutations
(epoch e's permutation from `SeedSequence([seed, process_index, stream, 0, e])`), and each object's
draws come from `SeedSequence([seed, process_index, stream, 1, step])` spawned per object; the
augmentation rotation has its own child stream, so turning augmentation off leaves the cloud and the
grasps unchanged. A run restarted at step k therefore gets the batch an uninterrupted run had at k.
No global random state is touched.

Memory: each process keeps the grasps of its own pairs and one copy of each object's surface
samples (shared by the pairs of that object); every process reads (and verifies) every shard once at
start-up, because kappa and the counts are global.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from mjx_label import ShardError, diverged, read_shard, split_of

FAMILIES = ("parallel_2f", "revolute_2f", "revolute_3f", "other")
SOURCES = ("dataset_positive", "dataset_negative", "free_space", "generator_positive", "generator_negative")
_POSITIVE_SOURCES = (0, 3)

# Partial views with fewer visible object samples than this are replaced by a full cloud: too few
# points to describe the object (the official renderer rejects views under 150 of ~10^4 points).
_MIN_VISIBLE = 32
# Surface samples the grasp-visibility test checks: enough to hit a finger-gap box of a few cm on
# a 2048-point cloud, a quarter of the cost of checking them all.
_VISIBILITY_POINTS = 512
_MAX_SLOPE = 3.0  # depth tolerance cap of `partial_view`, in pixels beyond the first (72 degrees)
_STREAM_GENERATOR, _STREAM_DISCRIMINATOR = 0, 1


@dataclasses.dataclass(frozen=True)
class DataConfig:
    """What a batch holds and how clouds are made (defaults: the official recipe, `full()`).

    objects_per_batch: B, objects ((gripper, object) pairs) per batch on each process.
    grasps_per_object: G of generator batches (positives per object).
    discriminator_grasps_per_object: G of discriminator batches.
    num_points: P, points per cloud.
    partial_fraction: share of clouds that are partial camera views.
    table_fraction: share of the partial views that stand on a table.
    camera_distance: (min, max) m from the object's bounding-box centre to the camera.
    table_elevation: (min, max) rad of the camera above the table plane (table views only).
    table_margin: m, width of the table band around the footprint kept in table views.
    point_noise: m, std of the Gaussian noise added to every point.
    rotation_augmentation: rotate each example (cloud and grasps together) uniformly at random.
    visible_grasps_only: generator positives of partial clouds must see a cloud point (module doc).
    discriminator_mix: fractions of `SOURCES` (dataset positives, dataset negatives, random
      free-space poses, on-generator positives, on-generator negatives), summing to 1. Sources a
      pair lacks are dropped and the rest renormalised (`mix_counts`): with no on-generator shards
      the official 25/24/1/25/25 becomes 50/48/2 (and 0/96/4 for an object with no positives).
    free_space_margin: m, free-space poses are uniform in the object's bounding sphere grown by this.
    split: "train" or "test" (by object hash, `mjx_label.split_of`).
    grippers: None (every gripper of the data) or the names of the grippers whose pairs are used
      (fine-tuning on one gripper, ablations over gripper subsets); both splits apply it, and so
      does kappa. A name the data lacks is an error that lists the data's grippers.
    """

    objects_per_batch: int = 8
    grasps_per_object: int = 500
    discriminator_grasps_per_object: int = 300
    num_points: int = 2048
    partial_fraction: float = 0.5
    table_fraction: float = 0.25
    camera_distance: tuple[float, float] = (0.3, 0.6)
    table_elevation: tuple[float, float] = (math.radians(15.0), math.radians(75.0))
    table_margin: float = 0.01
    point_noise: float = 0.001
    rotation_augmentation: bool = True
    visible_grasps_only: bool = True
    discriminator_mix: tuple[float, float, float, float, float] = (0.25, 0.24, 0.01, 0.25, 0.25)
    # The official free-space box is [-0.4, 0.4]^3 m about the cloud mean; a ball of the object's
    # size plus 0.2 m covers the same poses for the 5-20 cm objects we label.
    free_space_margin: float = 0.2
    split: str = "train"
    grippers: tuple[str, ...] | None = None

    def __post_init__(self):
        for name in ("objects_per_batch", "grasps_per_object", "discriminator_grasps_per_object", "num_points"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"DataConfig.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("partial_fraction", "table_fraction"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"DataConfig.{name} must be in [0, 1], got {getattr(self, name)}")
        lo, hi = self.camera_distance
        if not 0.0 < lo <= hi:
            raise ValueError(f"DataConfig.camera_distance must satisfy 0 < min <= max, got {self.camera_distance}")
        lo, hi = self.table_elevation
        if not 0.0 < lo <= hi < math.pi / 2:
            raise ValueError(f"DataConfig.table_elevation must lie in (0, pi/2), got {self.table_elevation}")
        mix = np.asarray(self.discriminator_mix, float)
        if mix.shape != (len(SOURCES),) or np.any(mix < 0) or not np.isclose(mix.sum(), 1.0):
            raise ValueError(f"DataConfig.discriminator_mix must be {len(SOURCES)} fractions >= 0 summing to 1, "
                             f"got {self.discriminator_mix}")
        if self.point_noise < 0 or self.table_margin < 0 or self.free_space_margin < 0:
            raise ValueError("DataConfig.point_noise, table_margin and free_space_margin must be >= 0")
        if self.split not in ("train", "test"):
            raise ValueError(f"DataConfig.split must be 'train' or 'test', got {self.split!r}")
        if self.grippers is not None:
            if isinstance(self.grippers, str) or not all(isinstance(n, str) and n for n in self.grippers):
                raise ValueError(f"DataConfig.grippers must be None or a tuple of gripper names, got {self.grippers!r}")
            if not self.grippers:
                raise ValueError("DataConfig.grippers is empty: pass None to use every gripper")
            # a tuple whatever came in (a list from JSON or a CLI), so the config stays hashable
            object.__setattr__(self, "grippers", tuple(self.grippers))

    @classmethod
    def ci(cls) -> DataConfig:
        """Tiny batches for tests: 2 objects x 16 grasps, 256 points."""
        return cls(objects_per_batch=2, grasps_per_object=16, discriminator_grasps_per_object=16, num_points=256)

    @classmethod
    def small(cls) -> DataConfig:
        """One-GPU experiments: 8 objects x 128 (generator) / 96 (discriminator) grasps, 1024 points."""
        return cls(grasps_per_object=128, discriminator_grasps_per_object=96, num_points=1024)

    @classmethod
    def full(cls) -> DataConfig:
        """The official per-GPU batch: 8 objects x 500 / 300 grasps, 2048 points."""
        return cls()


# ---------------------------------------------------------------------------------------------
# Pure pieces


def uniform_rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 3, 3) rotation matrices, uniform on SO(3) (normalised Gaussian quaternions)."""
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def mean_spacing(points: np.ndarray, probe: int = 256) -> float:
    """Mean nearest-neighbour distance (m) of `probe` evenly strided points of `points` (N, 3)."""
    p = np.asarray(points, np.float64)
    sub = p[:: max(1, len(p) // probe)]
    d2 = np.sum((sub[:, None, :] - p[None, :, :]) ** 2, axis=-1)
    d2[np.arange(len(sub)), np.arange(len(sub)) * max(1, len(p) // probe)] = np.inf
    return float(np.mean(np.sqrt(d2.min(axis=1))))


def partial_view(points: np.ndarray, normals: np.ndarray, camera: np.ndarray, pixel: float,
                 target: np.ndarray | None = None) -> np.ndarray:
    """Which surface samples a pinhole camera at `camera` sees: a coarse z-buffer, no renderer.

    Args:
      points: (N, 3) surface samples, m.
      normals: (N, 3) outward unit normals.
      camera: (3,) camera position, same frame.
      pixel: m, side of a depth-image pixel at the target's depth. It must exceed the sample
        spacing, or the gaps between samples let hidden points through: 4 x `mean_spacing` gives
        about 4 samples per pixel on a surface seen face on (an empty pixel 2% of the time).
      target: (3,) where the camera looks (default: the points' mean).

    Returns:
      (N,) bool: the point's normal faces the camera, and no other camera-facing point in its pixel
      is nearer by more than the depth tolerance pixel * (1 + min(tan(theta), 3)), theta the angle
      between the point's normal and its line of sight (one surface seen obliquely spreads its
      samples over that much depth in a pixel). Only camera-facing points write the depth image: a
      ray from outside a closed surface always enters through a facing side first.
    """
    points = np.asarray(points, np.float64)
    normals = np.asarray(normals, np.float64)
    camera = np.asarray(camera, np.float64)
    target = points.mean(axis=0) if target is None else np.asarray(target, np.float64)
    forward = target - camera
    dist = np.linalg.norm(forward)
    forward /= dist
    helper = np.eye(3)[np.argmin(np.abs(forward))]
    right = np.cross(forward, helper)
    right /= np.linalg.norm(right)
    up = np.cross(forward, right)
    rel = points - camera
    depth = rel @ forward
    facing = (np.sum(normals * rel, axis=-1) < 0) & (depth > 1e-9)
    out = np.zeros(len(points), bool)
    if not facing.any():
        return out
    # Perspective projection, in metres at the target's depth.
    uv = (rel[facing] @ np.stack([right, up], -1)) * (dist / depth[facing, None])
    ij = np.floor((uv - uv.min(axis=0)) / pixel).astype(np.int64)
    cell = ij[:, 0] * (ij[:, 1].max() + 1) + ij[:, 1]
    zbuf = np.full(int(cell.max()) + 1, np.inf)
    np.minimum.at(zbuf, cell, depth[facing])
    # Slope-scaled depth tolerance (as shadow maps bias depth): samples of one surface seen at an
    # angle theta spread over pixel * tan(theta) of depth within a pixel; capped so that grazing
    # samples cannot see through an occluder a few pixels in front of them.
    cos = -np.sum(normals[facing] * rel[facing], axis=-1) / np.linalg.norm(rel[facing], axis=-1)
    slope = np.sqrt(np.clip(1.0 - cos**2, 0.0, 1.0)) / np.maximum(cos, 1e-6)
    out[facing] = depth[facing] <= zbuf[cell] + pixel * (1.0 + np.minimum(slope, _MAX_SLOPE))
    return out


def mix_counts(total: int, fractions, available) -> np.ndarray:
    """How many of `total` grasps each source gives: (S,) int, summing to `total`.

    Sources that are not available (no grasps of that kind for this pair: no on-generator shards,
    an object without positives or without negatives) get 0 and the remaining fractions are
    renormalised to sum to 1; free-space poses are always available. So without on-generator data
    the official 25/24/1/25/25 mix becomes 50% positives, 48% negatives, 2% free space. If every
    available source has fraction 0 they share `total` equally. Rounding: largest remainder (ties
    to the lower source index), so the counts are exact and deterministic.
    """
    avail = np.asarray(available, bool)
    f = np.where(avail, np.asarray(fractions, float), 0.0)
    if f.sum() <= 0:
        f = avail.astype(float)
    raw = total * f / f.sum()
    counts = np.floor(raw).astype(np.int64)
    order = np.argsort(-(raw - counts), kind="stable")
    counts[order[: total - counts.sum()]] += 1
    return counts


def _points_in_box(grasps: np.ndarray, points: np.ndarray, extents: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """(N, P) bool: point p lies in grasp n's box (`extents` (3,), `centre` (3,), m, base frame);
    grasps (N, 4, 4) and points (P, 3) in one frame."""
    rot, trans = grasps[:, :3, :3], grasps[:, :3, 3]
    local = np.matmul(points[None, :, :] - trans[:, None, :], rot)  # R^T (p - t); 3-4x einsum's speed
    return np.all(np.abs(local - centre) <= extents / 2, axis=-1)


def _grasps_see_points(grasps: np.ndarray, points: np.ndarray, descriptor: np.ndarray) -> np.ndarray:
    """(N,) bool: grasp n's open box (descriptor[0:3] extents, [3:6] centre, base frame) holds a point."""
    return _points_in_box(grasps, points, descriptor[0:3], descriptor[3:6]).any(axis=-1)


def _free_space_poses(rng: np.random.Generator, n: int, centre: np.ndarray, radius: float) -> np.ndarray:
    """(n, 4, 4) poses: uniform rotations, translations uniform in the ball (centre, radius)."""
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
    t = centre + direction * radius * rng.random((n, 1)) ** (1.0 / 3.0)
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, :3, :3] = uniform_rotations(rng, n)
    poses[:, :3, 3] = t
    return poses


# ---------------------------------------------------------------------------------------------
# Index


@dataclasses.dataclass(frozen=True, eq=False)
class _Surface:
    points: np.ndarray  # (2048, 3) object frame, m
    normals: np.ndarray  # (2048, 3)
    centre: np.ndarray  # (3,) bounding-box centre
    radius: float  # bounding sphere about `centre`, m
    pixel: float  # depth-image pixel for partial views, m


@dataclasses.dataclass(frozen=True, eq=False)
class _Pair:
    shard: str
    object_index: int
    gripper: str
    object_hash: str
    family: int
    descriptor: np.ndarray  # (12,) float32
    surface: _Surface
    positives: np.ndarray  # (n, 4, 4) float32, object frame
    negatives: np.ndarray
    generator_positives: np.ndarray
    generator_negatives: np.ndarray


def _as_dirs(dirs) -> list[Path]:
    if isinstance(dirs, (str, Path)):
        return [Path(dirs)]
    return [Path(d) for d in dirs]


def _shard_files(folder: Path) -> list[tuple[Path, str | None]]:
    """(path, sha256 the manifest recorded or None) for every shard of a folder, sorted by name."""
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such data folder")
    manifests = sorted(folder.glob("manifest*.json"))
    if not manifests:
        return [(p, None) for p in sorted(folder.glob("*.npz"))]
    records = {}
    for m in manifests:
        for rec in json.loads(m.read_text())["shards"]:
            records[rec["file"]] = rec.get("sha256")
    return [(folder / name, records[name]) for name in sorted(records)]


def _read(path: Path, recorded: str | None) -> dict:
    shard = read_shard(path)
    if recorded is not None and recorded != shard["sha256"]:
        raise ShardError(f"{path}: sha256 {shard['sha256'][:12]}... differs from the manifest's {recorded[:12]}...")
    return shard


def _unknown(shard: dict) -> np.ndarray:
    """(N,) bool, the shard's grasps whose rollout diverged: not negatives, not anything."""
    return diverged(~np.asarray(shard["initial_collision"], bool), shard["slip_translation"], shard["slip_rotation"])


def _surface(points: np.ndarray, normals: np.ndarray) -> _Surface:
    points = np.asarray(points, np.float64)
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre = (lo + hi) / 2
    return _Surface(points=points, normals=np.asarray(normals, np.float64), centre=centre,
                    radius=float(np.linalg.norm(points - centre, axis=-1).max()),
                    pixel=4.0 * mean_spacing(points))


class GraspDataset:
    """The (gripper, object) pairs of one split of labeller shards, and fixed-shape batches of them.

    Args:
      data_dirs: a folder or a sequence of folders written by `mjx_label.label_run`.
      split: "train" or "test"; None takes `config.split`. An object belongs to the split
        `mjx_label.split_of(object_hash)` says, whichever gripper it was labelled with.
      process_index, process_count: this process gets the pairs at positions
        process_index, process_index + process_count, ... of the split's pairs in a fixed order
        (folders in the order given, shards by file name, objects by index), so processes hold
        disjoint slices that together cover the split.
      config: `DataConfig` (default `DataConfig()`, the official recipe).
      seed: batches depend on (seed, step, process_index) only.
      onpolicy_dirs: folders of on-generator shards (the same format); their grasps join the pair
        with the same gripper name and object hash (grasps of other pairs are ignored).

    Attributes (whole split, every process alike):
      kappa: 1 / the mean, over pairs with positives and over the 3 axes, of the extent
        (max - min) of the positive grasps' translations, 1/m. This is GraspGen's
        `dataset.py::calculate_dataset_kappa` (official_impl_notes.md 1.2: per pair, the per-axis
        extent of its positives; the mean over all pairs and axes; its inverse). Translation
        extents do not depend on the centring, so object-frame translations give the same number.
        A pair with one positive adds zero extents, as in the official code. NaN when no pair has
        two distinct positives. Train the model with the train split's kappa.
      num_pairs, num_objects (distinct hashes), num_grippers, num_grasps, num_positives.
      num_diverged: grasps left out because their rollout ended non-finite (`mjx_label.diverged`;
        the shards label them failures); not counted in num_grasps.
      available_grippers: sorted names of every gripper in the data (any split, before the
        `DataConfig.grippers` filter).
      gripper_names: (K,) sorted; gripper_descriptors (K, 12) float32; gripper_families (K,) int32
        (index into `FAMILIES`).
      pairs: this process's pairs as (shard path, object index within the shard), batch key "pair"
        indexes it.
    """

    def __init__(self, data_dirs, split: str | None = None, process_index: int = 0, process_count: int = 1, *,
                 config: DataConfig | None = None, seed: int = 0, onpolicy_dirs=()):
        self.config = config = DataConfig() if config is None else config
        self.split = split = config.split if split is None else split
        # how to build this dataset again, in a batch worker (`prefetched_batches`)
        self._init_args = ((data_dirs, split, process_index, process_count),
                           {"config": config, "seed": seed, "onpolicy_dirs": tuple(_as_dirs(onpolicy_dirs))})
        if split not in ("train", "test"):
            raise ValueError(f"split must be 'train' or 'test', got {split!r}")
        if not 0 <= process_index < process_count:
            raise ValueError(f"process_index must be in [0, {process_count}), got {process_index}")
        self.seed, self.process_index, self.process_count = int(seed), int(process_index), int(process_count)

        onpolicy = self._read_onpolicy(onpolicy_dirs)
        empty = np.zeros((0, 4, 4), np.float32)
        surfaces: dict[str, _Surface] = {}
        grippers: dict[str, tuple[np.ndarray, int, Path]] = {}
        extents, pairs, hashes, available = [], [], set(), set()
        wanted = None if config.grippers is None else set(config.grippers)
        self.num_grasps = self.num_positives = self.num_diverged = 0
        position = 0
        for folder in _as_dirs(data_dirs):
            for path, recorded in _shard_files(folder):
                shard = _read(path, recorded)
                name, family, descriptor = self._gripper_of(path, shard)
                available.add(name)
                if wanted is not None and name not in wanted:
                    continue
                if name in grippers and not np.array_equal(grippers[name][0], descriptor):
                    raise ValueError(f"{path}: gripper {name!r} has a different descriptor in {grippers[name][2]}")
                success = np.asarray(shard["success"], bool)
                unknown = _unknown(shard)
                object_index, poses = shard["object_index"], shard["poses"]
                for m, digest in enumerate(str(h) for h in shard["object_hashes"]):
                    if split_of(digest) != split:
                        continue
                    grippers.setdefault(name, (descriptor, family, path))
                    hashes.add(digest)
                    mine = object_index == m
                    pos, neg = poses[mine & success], poses[mine & ~success & ~unknown]
                    self.num_grasps += int((mine & ~unknown).sum())
                    self.num_diverged += int((mine & unknown).sum())
                    self.num_positives += len(pos)
                    if len(pos):
                        t = pos[:, :3, 3].astype(np.float64)
                        extents.append(t.max(axis=0) - t.min(axis=0))
                    if position % process_count == process_index:
                        if digest not in surfaces:
                            surfaces[digest] = _surface(shard["surface_points"][m], shard["surface_normals"][m])
                        gen_pos, gen_neg = onpolicy.get((name, digest), (empty, empty))
                        pairs.append(_Pair(
                            shard=str(path), object_index=m, gripper=name, object_hash=digest, family=family,
                            descriptor=descriptor, surface=surfaces[digest],
                            positives=np.asarray(pos, np.float32), negatives=np.asarray(neg, np.float32),
                            generator_positives=gen_pos, generator_negatives=gen_neg,
                        ))
                    position += 1
        self.available_grippers = tuple(sorted(available))
        if wanted is not None and wanted - available:
            raise ValueError(f"DataConfig.grippers: {sorted(wanted - available)} not in {_as_dirs(data_dirs)}; "
                             f"the data has {list(self.available_grippers)}")
        self.num_pairs, self.num_objects, self.num_grippers = position, len(hashes), len(grippers)
        mean_extent = float(np.mean(extents)) if extents else 0.0
        self.kappa = 1.0 / mean_extent if mean_extent > 0 else float("nan")
        names = sorted(grippers)
        self.gripper_names = tuple(names)
        self.gripper_descriptors = np.array([grippers[n][0] for n in names], np.float32).reshape(-1, 12)
        self.gripper_families = np.array([grippers[n][1] for n in names], np.int32)
        self._pairs = pairs
        self.pairs = tuple((p.shard, p.object_index) for p in pairs)
        self._with_positives = np.array([i for i, p in enumerate(pairs) if len(p.positives)], np.int64)

    @staticmethod
    def _gripper_of(path: Path, shard: dict) -> tuple[str, int, np.ndarray]:
        meta = shard["meta"]
        family = meta.get("gripper_family")
        if family not in FAMILIES or "gripper_name" not in meta:
            raise ShardError(f"{path}: meta lacks a gripper_name or a gripper_family in {FAMILIES} (got {family!r})")
        return str(meta["gripper_name"]), FAMILIES.index(family), np.asarray(shard["gripper_descriptor"], np.float32)

    @classmethod
    def _read_onpolicy(cls, dirs) -> dict[tuple[str, str], tuple[np.ndarray, np.ndarray]]:
        """(gripper name, object hash) -> (positives, negatives) of the on-generator shards."""
        found: dict[tuple[str, str], tuple[list, list]] = {}
        for folder in _as_dirs(dirs):
            for path, recorded in _shard_files(folder):
                shard = _read(path, recorded)
                name = cls._gripper_of(path, shard)[0]
                success = np.asarray(shard["success"], bool)
                unknown = _unknown(shard)
                for m, digest in enumerate(str(h) for h in shard["object_hashes"]):
                    mine = shard["object_index"] == m
                    pos, neg = found.setdefault((name, digest), ([], []))
                    pos.append(shard["poses"][mine & success])
                    neg.append(shard["poses"][mine & ~success & ~unknown])
        return {k: (np.concatenate(p).astype(np.float32), np.concatenate(n).astype(np.float32))
                for k, (p, n) in found.items()}

    # -----------------------------------------------------------------------------------------
    # Batches

    def generator_batch(self, step: int) -> dict[str, np.ndarray]:
        """The generator's batch of `step` (B = objects_per_batch, G = grasps_per_object, P = num_points).

        Returns numpy arrays, all in the batch frame (module docstring: augmented, centred on the
        cloud mean, metres, no kappa):
          points (B, P, 3) float32; centre (B, 3) float32 (the cloud mean in the rotated object
          frame); rotation (B, 3, 3) float32 (the augmentation, identity when off); camera (B, 3)
          float32 (NaN for full clouds); grasps (B, G, 4, 4) float32, positives only, drawn with
          replacement; descriptor (B, 12) float32; family (B,) int32 (`FAMILIES`); pair (B,) int32
          (index into `pairs`). Pairs without positives are never drawn.
        """
        chosen = self._pick(self._with_positives, step, _STREAM_GENERATOR)
        return self._batch(chosen, step, _STREAM_GENERATOR, self._generator_example)

    def positives_of(self, batch: dict, b: int) -> np.ndarray:
        """Every labelled positive of example `b` of a batch of this dataset, in that example's batch
        frame (rotated by batch["rotation"][b], centred by batch["centre"][b]): (Q, 4, 4) float64, m.
        The ground truth that errors and recall of generated grasps are measured against (a batch's
        own "grasps" are a draw with replacement from these)."""
        pair = self._pairs[int(batch["pair"][b])]
        rot = np.asarray(batch["rotation"][b], np.float64)
        out = pair.positives.astype(np.float64)
        out[:, :3, :] = np.einsum("ij,njk->nik", rot, out[:, :3, :])
        out[:, :3, 3] -= np.asarray(batch["centre"][b], np.float64)
        return out

    def discriminator_batch(self, step: int) -> dict[str, np.ndarray]:
        """The discriminator's batch of `step`: `generator_batch`'s keys (G = discriminator_grasps_per_object)
        plus labels (B, G) float32 (1 = held in simulation) and source (B, G) int8 (index into
        `SOURCES`), the grasps of each object grouped by source in `SOURCES` order, in the
        proportions `mix_counts` gives."""
        chosen = self._pick(np.arange(len(self._pairs)), step, _STREAM_DISCRIMINATOR)
        return self._batch(chosen, step, _STREAM_DISCRIMINATOR, self._discriminator_example)

    def _pick(self, eligible: np.ndarray, step: int, stream: int) -> np.ndarray:
        """(B,) pair indices of `step`: positions [step*B, (step+1)*B) of per-epoch permutations."""
        if step < 0:
            raise ValueError(f"step must be >= 0, got {step}")
        n = len(eligible)
        if n == 0:
            raise ValueError(f"process {self.process_index} of {self.process_count} has no usable pairs in the "
                             f"{self.split!r} split (the generator needs pairs with positives)")
        flat = step * self.config.objects_per_batch + np.arange(self.config.objects_per_batch)
        epoch, pos = flat // n, flat % n
        out = np.empty_like(flat)
        for e in np.unique(epoch):
            ss = np.random.SeedSequence([self.seed, self.process_index, stream, 0, int(e)])
            perm = np.random.default_rng(ss).permutation(n)
            out[epoch == e] = eligible[perm[pos[epoch == e]]]
        return out

    def _batch(self, chosen: np.ndarray, step: int, stream: int, example) -> dict[str, np.ndarray]:
        ss = np.random.SeedSequence([self.seed, self.process_index, stream, 1, int(step)])
        parts = []
        for i, child in zip(chosen, ss.spawn(len(chosen))):
            pair = self._pairs[i]
            draw, turn = (np.random.default_rng(s) for s in child.spawn(2))
            points, camera, grasps, extra = example(pair, draw)
            rot = uniform_rotations(turn, 1)[0] if self.config.rotation_augmentation else np.eye(3)
            points = points @ rot.T
            centre = points.mean(axis=0)
            grasps = grasps.astype(np.float64)
            grasps[:, :3, :] = np.einsum("ij,njk->nik", rot, grasps[:, :3, :])
            grasps[:, :3, 3] -= centre
            parts.append({"points": points - centre, "centre": centre, "rotation": rot,
                          "camera": rot @ camera - centre, "grasps": grasps, "descriptor": pair.descriptor,
                          "family": pair.family, "pair": i, **extra})
        dtypes = {"family": np.int32, "pair": np.int32, "source": np.int8}
        return {k: np.stack([p[k] for p in parts]).astype(dtypes.get(k, np.float32)) for k in parts[0]}

    def _cloud(self, surface: _Surface, rng: np.random.Generator, partial: bool) -> tuple[np.ndarray, np.ndarray]:
        """(P, 3) cloud in the object frame (noise included) and the camera (3,) (NaN if full)."""
        cfg = self.config
        points, camera = surface.points, np.full(3, np.nan)
        if partial:
            table = rng.random() < cfg.table_fraction
            dist = rng.uniform(*cfg.camera_distance)
            if table:
                elevation, azimuth = rng.uniform(*cfg.table_elevation), rng.uniform(-np.pi, np.pi)
                direction = np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth),
                                      np.sin(elevation)])
            else:
                direction = rng.normal(size=3)
                direction /= np.linalg.norm(direction)
            camera = surface.centre + dist * direction
            cand, normals = surface.points, surface.normals
            if table:
                table_pts = self._table_points(surface, rng)
                cand = np.concatenate([cand, table_pts])
                normals = np.concatenate([normals, np.tile([0.0, 0.0, 1.0], (len(table_pts), 1))])
            seen = partial_view(cand, normals, camera, surface.pixel, target=surface.centre)
            if seen[: len(surface.points)].sum() >= _MIN_VISIBLE:
                points = cand[seen]
            else:
                camera = np.full(3, np.nan)
        idx = rng.choice(len(points), cfg.num_points, replace=len(points) < cfg.num_points)
        return points[idx] + rng.normal(scale=cfg.point_noise, size=(cfg.num_points, 3)), camera

    def _table_points(self, surface: _Surface, rng: np.random.Generator) -> np.ndarray:
        """Table samples at the object's density on its footprint box grown by `table_margin`, z = min z."""
        lo, hi = surface.points.min(axis=0), surface.points.max(axis=0)
        lo_xy, hi_xy = lo[:2] - self.config.table_margin, hi[:2] + self.config.table_margin
        # `pixel` is 4 mean-NN spacings, i.e. 2 / sqrt(density) for uniform samples.
        density = (2.0 / surface.pixel) ** 2
        n = int(np.prod(hi_xy - lo_xy) * density)
        xy = rng.uniform(lo_xy, hi_xy, size=(n, 2))
        return np.concatenate([xy, np.full((n, 1), lo[2])], axis=1)

    def _generator_example(self, pair: _Pair, rng: np.random.Generator):
        cfg = self.config
        partial = rng.random() < cfg.partial_fraction
        points, camera = self._cloud(pair.surface, rng, partial)
        pool = pair.positives
        if np.all(np.isfinite(camera)) and cfg.visible_grasps_only:
            probe = points[:: max(1, len(points) // _VISIBILITY_POINTS)]
            seen = _grasps_see_points(pool.astype(np.float64), probe, pair.descriptor.astype(np.float64))
            if seen.any():
                pool = pool[seen]
            else:  # nothing graspable in view: fall back to a full cloud, as GG drops such views
                points, camera = self._cloud(pair.surface, rng, partial=False)
        grasps = pool[rng.integers(0, len(pool), cfg.grasps_per_object)]
        return points, camera, grasps, {}

    def _discriminator_example(self, pair: _Pair, rng: np.random.Generator):
        cfg = self.config
        points, camera = self._cloud(pair.surface, rng, rng.random() < cfg.partial_fraction)
        pools = (pair.positives, pair.negatives, None, pair.generator_positives, pair.generator_negatives)
        counts = mix_counts(cfg.discriminator_grasps_per_object, cfg.discriminator_mix,
                            [pool is None or len(pool) > 0 for pool in pools])
        grasps, source = [], []
        for s, (pool, k) in enumerate(zip(pools, counts)):
            if k == 0:
                continue
            if pool is None:
                chunk = _free_space_poses(rng, k, pair.surface.centre, pair.surface.radius + cfg.free_space_margin)
            else:
                chunk = pool[rng.choice(len(pool), k, replace=len(pool) < k)]
            grasps.append(chunk)
            source.append(np.full(k, s))
        source = np.concatenate(source)
        labels = np.isin(source, _POSITIVE_SOURCES).astype(np.float32)
        return points, camera, np.concatenate(grasps), {"labels": labels, "source": source}


# ---------------------------------------------------------------------------------------------
# Batches built in worker processes

_worker_dataset: GraspDataset | None = None


def _init_batch_worker(args: tuple, kwargs: dict) -> None:
    global _worker_dataset
    _worker_dataset = GraspDataset(*args, **kwargs)


def _batches(dataset: GraspDataset, step: int, networks) -> tuple[dict | None, dict | None]:
    return (dataset.generator_batch(step) if "generator" in networks else None,
            dataset.discriminator_batch(step) if "discriminator" in networks else None)


def _batches_of(step: int, networks) -> tuple[dict | None, dict | None]:
    return _batches(_worker_dataset, step, networks)


def prefetched_batches(dataset: GraspDataset, start: int, end: int, workers: int, ahead: int = 0,
                       networks=("generator", "discriminator")):
    """Yield (generator_batch(step), discriminator_batch(step)) of `dataset` for step in
    [start, end), None in place of the batch of a network not in `networks` (a run that trains one
    of them). With workers > 0 they are built by that many spawned processes, each building its
    own copy of `dataset` from the same shards; batches are functions of the step alone, so these
    are the batches `dataset` would give, in order, with `ahead` (default 2 x workers) steps in
    flight. With workers = 0 they are built here, one at a time."""
    networks = tuple(networks)
    if workers <= 0:
        for step in range(start, end):
            yield _batches(dataset, step, networks)
        return
    import collections
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    ahead = max(1, ahead or 2 * workers)
    pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_init_batch_worker, initargs=dataset._init_args)
    try:
        pending = collections.deque()
        submitted = start
        for step in range(start, end):
            while submitted < end and len(pending) < ahead:
                pending.append(pool.submit(_batches_of, submitted, networks))
                submitted += 1
            yield pending.popleft().result()
    finally:
        pool.shutdown(wait=False, cancel_futures=True)
