"""`gxjax.load` and `gxjax.sample`: grasps for a point cloud and a gripper, for user code.

The pipeline (REFERENCE.md "Inference"), host side then one jitted call:
1. input checks (numpy): a (N, 3) finite cloud of at least `MIN_POINTS` points in metres (a cloud
   wider than `MAX_EXTENT` m is taken for millimetres and refused), a 12-d descriptor;
2. outlier removal: points whose mean L1 distance to their 20 nearest neighbours is 1.4 cm or more
   are dropped (the official filter), unless that would leave fewer than `MIN_POINTS`;
3. resampling to the model's fixed point count P (with replacement when fewer): a new N does not
   recompile, and the draw is a function of the key, so results are deterministic;
   on the CPU backend steps 2 and 3 run on the host (a k-d tree, numpy's generator seeded from
   the key); on an accelerator, for clouds of up to `DEVICE_FILTER_MAX_POINTS` points, they run
   inside the jitted call (a dense neighbour search, JAX's generator; `_device_points`), since on
   the host they took 5-6 ms of a 14 ms call on an H200 (BUILD_NOTES.md, twenty-third session).
   The cloud then travels padded to a power of two, so a new N compiles only when it crosses one.
   The two draws differ for the same key, so a key's grasps depend on the backend;
4. jitted: the diffusion expert (`models.generate`, `num_grasps` samples) and, with planner "moe",
   the bounding-box expert (`experts.obb_candidates` on the cloud, z-up by `gravity`); the
   discriminator scores the union; invalid box candidates score -inf; the global top-k by score.
   Planner "moe_antipodal" (ours, the default) adds the antipodal expert (`antipodal.antipodal_candidates`:
   the labeller's antipodal pairs, or thumb grasps for a three-finger hand, built from the cloud's
   estimated normals), `ANTIPODAL_SHARES[family]` x `num_grasps` of them; "antipodal" is that expert alone,
   `num_grasps` candidates ranked by the discriminator.
Scores are discriminator probabilities (sigmoid of the logit). `threshold` drops grasps below it
after the top-k (so `poses` may hold fewer than `topk` rows).

Object filter (`object_collision`, ours, on by default for a `procgrip.Gripper`): before the top-k,
a candidate whose open gripper holds a cloud point more than `object_margin` (1 mm) inside its
collision geometry is dropped (`experts.object_collision_free` on the gripper's `OCCUPANCY_SIZE`^3
occupancy grid, built once per gripper and margin and kept for the process). The simulator fails
such grasps before closing (initial collision), and they were 63-80% of the top-100 for held-out
parallel grippers. With a partial cloud only the seen points can collide. A raw descriptor has no
geometry: the filter is off for it (`object_collision=True` then raises). `object_collision=False`
gives the plain mixture of experts of the official release.

Samples (`num_grasps`, 1,000 by default against the official 200): the object filter and the
spread both skip candidates, and more candidates leave the discriminator more to choose from; on
the validation set 1,000 samples for a top-100 scored 0.171 mAUC against 0.153 with 400 (BUILD_NOTES.md,
twenty-first session), and 2,000 no more than 1,000 (`SAMPLES_PER_KEPT` samples per kept grasp).

Spread (`min_separation`, ours, 2 cm by default): the top-k is taken greedily in score order,
skipping a candidate whose base origin lies nearer than `min_separation` to one already kept
(`experts.spread_top_k`); when that leaves fewer than `topk`, the best skipped ones fill the rest.
The generator's samples crowd around a few modes, and the plain top-100 repeats a few grasps: on the
validation set the spread raised mAUC from 0.125 to 0.149 over the same candidates, for 3 points
of top-100 success (BUILD_NOTES.md, twelfth session). The best grasp is always the same.
`min_separation=0` gives the plain top-k of the official release.

Selection (`selection`, ours): "coverage" (the default since the twenty-eighth session) picks the
top-k greedily for covered success instead (`experts.coverage_top_k`): each pick maximises its
success probability to the 4th power times the probability mass of the not yet covered candidates
within `min_separation` of it. On the validation set it scored 0.300 mAUC against the spread's
0.279 (3-finger hands 0.198 -> 0.227; BUILD_NOTES.md); "spread" is the rule above. Both
return the kept grasps best-scored first, and both give the plain top-k at `min_separation=0`.

Precision (`matmul_precision`, ours): the networks' matrix products run in full float32 by
default. On an Ampere-or-later GPU, JAX's default lets XLA use TF32 (10-bit mantissa inputs) for
float32 products; the zero-shot test set on an H100 lost 0.011 mAUC [0.004, 0.018] to it against
"float32" (BUILD_NOTES.md, thirty-first session). "tensorfloat32" (or "bfloat16") trades that for
speed; on a CPU every choice computes in float32.

Scene filter (`scene_points`): the scene cloud minus the points within `TARGET_RADIUS` of the
target cloud (the target is what the fingers must touch), subsampled or padded (by repetition, which
changes no distance) to `SCENE_POINTS`, against `GRIPPER_POINTS` points on the gripper's collision
geometry at its open state (`Gripper.surface_points`; pass `gripper_points` with a raw
descriptor); a grasp with any gripper point within `collision_threshold` (2 cm, the official
value) of the scene is dropped (`experts.scene_collision_free`, chunked JAX).

`opening` is what to command before closing: for a `procgrip.Gripper` (anything with `q` and
`open`), its open joint values q(0) (K, J); for a raw descriptor, the jaw opening ext_open[0] in m
(K, 1). Frames: grasps come back as `T_caller_grasp`, in the frame of the input points.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from scipy.special import expit

from gxjax._src import antipodal, experts, models
from gxjax._src.diffusion import DiffusionConfig
from gxjax._src.encoders import PointNetConfig

MIN_POINTS = 32
MAX_EXTENT = 5.0  # m: a cloud wider than this is almost surely in millimetres
OUTLIER_NEIGHBOURS = 20
OUTLIER_DISTANCE = 0.014  # m, mean L1 distance to the nearest neighbours (the official filter)
# Clouds up to this many points get the outlier filter and the resampling on an accelerator, when
# JAX has one (module docstring): the host's work was 5-8.5 ms of a 14-16 ms call on an H100 and an
# H200 (BUILD_NOTES.md, twenty-second and twenty-third sessions). Larger clouds, and every cloud on
# a CPU backend (where a dense top-k is ~100x slower than the k-d tree), stay on the host.
DEVICE_FILTER_MAX_POINTS = 16384
DEVICE_FILTER_BLOCK = 1024  # rows of the dense search's distance matrix at a time; the least padded size
EXPERTS = ("diffusion", "obb", "antipodal")
# "moe": the official mixture (diffusion + bounding box); "moe_antipodal" (ours) adds the antipodal
# expert's candidates from the cloud (`antipodal`), `ANTIPODAL_SHARES` x num_grasps of them
PLANNERS = ("moe", "moe_antipodal", "diffusion", "obb", "antipodal")
ANTIPODAL_PLANNERS = ("moe_antipodal", "antipodal")  # the planners that call the antipodal expert
# per `FAMILIES` entry, the antipodal expert's candidates under "moe_antipodal" as a share of
# num_grasps. Three-finger 2.0: on the six 3-finger validation hands 0.168 mAUC at 0.5, 0.172 at 1.0,
# 0.189 at 2.0, 0.186 at 4.0, 0.180 at 8.0; the two-finger hands lost a little at 2.0 (parallel
# 0.397 -> 0.394, revolute 0.309 -> 0.303), so they keep 0.5 (BUILD_NOTES.md, twenty-seventh session)
ANTIPODAL_SHARES = (0.5, 0.5, 2.0)
# the default: on the validation set the antipodal expert raised the shipped model's mAUC from 0.192
# to 0.267 (+0.075 [+0.057, +0.093]; BUILD_NOTES.md, twenty-sixth session), 0.279 with the shares
DEFAULT_PLANNER = "moe_antipodal"
FAMILIES = ("parallel_2f", "revolute_2f", "revolute_3f")
SCENE_POINTS = 8192  # the official cap on the scene cloud
GRIPPER_POINTS = 2000  # points on the gripper for the scene filter (official)
TARGET_RADIUS = 0.005  # m: scene points this close to the target cloud belong to the target
OBJECT_MARGIN = 0.001  # m: the object filter's tolerated penetration (cloud noise, labeller contact margin)
OCCUPANCY_SIZE = 128  # voxels per axis of the object filter's gripper grid (~1 mm for a 13 cm hand)
MIN_SEPARATION = 0.02  # m between kept grasps' base origins (chosen on the validation set, twelfth session)
DEFAULT_TOPK = 100  # grasps kept (the official default)
SELECTIONS = ("coverage", "spread")  # how the top-k is chosen (module docstring, "Selection")
SELECTION = "coverage"
# the networks' matmul precision inside `sample` (module docstring, "Precision"); JAX's names
MATMUL_PRECISIONS = ("float32", "tensorfloat32", "bfloat16")
MATMUL_PRECISION = "float32"
# diffusion samples per kept grasp (module docstring, "Samples"; chosen on the validation set, twenty-first
# session); the evaluation commands default to the same ratio
SAMPLES_PER_KEPT = 10
DEFAULT_SAMPLES = SAMPLES_PER_KEPT * DEFAULT_TOPK


@dataclasses.dataclass(frozen=True, eq=False)
class Model:
    """A trained model: parameters (with both kappas), the network config and the cloud size P."""

    params: dict
    config: models.ModelConfig
    num_points: int
    step: int = -1
    source: str = ""


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Grasps:
    """Sampled grasps, best first, as numpy arrays on the host (where a robot's controller or a
    simulator takes them; `jnp.asarray` puts them back on a device). poses (K, 4, 4) float32
    T_caller_grasp (m); scores (K,) float32 probability; expert (K,) int32 index into `EXPERTS`;
    opening (K, J) float32 joint values or (K, 1) width in m."""

    poses: np.ndarray
    scores: np.ndarray
    expert: np.ndarray
    opening: np.ndarray

    def __len__(self) -> int:
        return int(self.poses.shape[0])


def _model_config(model: dict) -> models.ModelConfig:
    """Rebuild a `ModelConfig` from its `dataclasses.asdict` form (JSON turned tuples into lists)."""

    def tuples(d: dict) -> dict:
        return {k: tuple(tuple(x) if isinstance(x, list) else x for x in v) if isinstance(v, list) else v
                for k, v in d.items()}

    m = dict(model)
    m["pointnet"] = PointNetConfig(**tuples(m["pointnet"]))
    m["disc_pointnet"] = PointNetConfig(**tuples(m["disc_pointnet"]))
    m["diffusion"] = DiffusionConfig(**m["diffusion"])
    return models.ModelConfig(**m)


def run_model_config(record: dict) -> models.ModelConfig:
    """The `ModelConfig` a training workdir's config.json (`record`) describes, with the deepest box
    of its hands that training records beside it (`train` module docstring; None before it)."""
    cfg = _model_config(record["train"]["model"])
    depth = record.get("max_box_depth")
    return cfg if depth is None else dataclasses.replace(cfg, max_box_depth=depth)


MODEL_FORMAT = "gxjax-model-1"
SHIPPED = Path(__file__).resolve().parent.parent / "weights" / "default"


def load(path=None, step: int | None = None) -> Model:
    """A model for `sample`.

    path: None for the shipped default model (`gxjax/weights/default`, made by
      `python -m experiments.ship`; its model.json says how it was trained); a folder written by
      `save_model` (model.json + params.msgpack); or a training workdir
      (`python -m experiments.train --workdir`), whose latest checkpoint is read unless `step` is
      given (its parameter average when the run keeps one, `TrainConfig.ema_decay`).
    """
    folder = SHIPPED if path is None else Path(path).resolve()
    if (folder / "model.json").exists():
        model = _load_exported(folder)
        # its own step is no choice (a fine-tune run records its source's step and passes it again)
        if step is not None and step != model.step:
            raise ValueError(f"{folder} is an exported model of step {model.step}; step={step} applies to training "
                             "workdirs")
        return model
    if path is None:
        raise FileNotFoundError(f"the shipped gxjax model is missing from {folder}: reinstall gxjax, or pass a "
                                "training workdir (python -m experiments.train --workdir DIR)")
    from gxjax._src import train as train_mod

    config_path = folder / "config.json"
    if not config_path.exists():
        raise FileNotFoundError(f"{folder} is neither a training workdir (no config.json) nor an exported model "
                                "(no model.json)")
    record = json.loads(config_path.read_text())
    state, step = train_mod.restore(folder, step)
    num_points = int(record["train"]["data"]["num_points"])
    cfg = run_model_config(record)
    return Model(params=state.model_params(), config=cfg, num_points=num_points, step=step, source=str(folder))


def save_model(model: Model, folder, info: dict | None = None) -> Path:
    """Write `model` as an exported folder that `load(folder)` reads without orbax or the optimizer
    state: model.json (format, network config, cloud size P, step, `info` such as provenance) and
    params.msgpack (float32 parameters and both kappas, flax msgpack). Returns the folder."""
    import flax.serialization

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    params = jax.tree_util.tree_map(lambda a: np.asarray(a, np.float32), model.params)
    payload = flax.serialization.msgpack_serialize(params)
    record = {
        "format": MODEL_FORMAT,
        "model": json.loads(json.dumps(dataclasses.asdict(model.config))),
        "num_points": int(model.num_points),
        "step": int(model.step),
        "source": model.source,
        "params_bytes": len(payload),
        "info": info or {},
    }
    # params first, then the json: a folder with a model.json always has its parameters
    tmp = folder / "params.msgpack.tmp"
    tmp.write_bytes(payload)
    tmp.replace(folder / "params.msgpack")
    (folder / "model.json.tmp").write_text(json.dumps(record, indent=1) + "\n")
    (folder / "model.json.tmp").replace(folder / "model.json")
    return folder


def export_digest(folder) -> str | None:
    """16 hex digits of the sha256 of an exported model's params.msgpack, None for a folder that is
    not an export: the next `experiments.ship` into a folder may repeat the step it held, so caches
    and resumable outputs name an export by its bytes."""
    params = Path(folder) / "params.msgpack"
    return hashlib.sha256(params.read_bytes()).hexdigest()[:16] if params.is_file() else None


def _load_exported(folder: Path) -> Model:
    import flax.serialization

    record = json.loads((folder / "model.json").read_text())
    if record.get("format") != MODEL_FORMAT:
        raise ValueError(f"{folder}/model.json has format {record.get('format')!r}, expected {MODEL_FORMAT!r}")
    payload = (folder / "params.msgpack").read_bytes()
    if len(payload) != record["params_bytes"]:
        raise ValueError(f"{folder}/params.msgpack has {len(payload)} bytes, model.json says "
                         f"{record['params_bytes']}: the file is truncated or from another export")
    cfg = _model_config(record["model"])
    params = flax.serialization.msgpack_restore(payload)
    expected = jax.eval_shape(lambda: models.init_params(cfg, jax.random.key(0), 1.0, 1.0))
    got = jax.tree_util.tree_map(lambda a: jax.ShapeDtypeStruct(np.shape(a), np.asarray(a).dtype), params)
    if jax.tree_util.tree_structure(got) != jax.tree_util.tree_structure(expected) or any(
        a.shape != b.shape for a, b in zip(jax.tree_util.tree_leaves(got), jax.tree_util.tree_leaves(expected))
    ):
        raise ValueError(f"{folder}/params.msgpack does not match the network config in model.json")
    params = jax.tree_util.tree_map(jnp.asarray, params)
    return Model(params=params, config=cfg, num_points=int(record["num_points"]), step=int(record["step"]),
                 source=str(folder))


def _descriptor_of(gripper) -> tuple[np.ndarray, int, np.ndarray]:
    """(descriptor (12,), family index, opening (J,) or (1,)) of a Gripper or a raw descriptor."""
    if hasattr(gripper, "descriptor") and hasattr(gripper, "q"):
        family = FAMILIES.index(gripper.family) if gripper.family in FAMILIES else 0
        return np.asarray(gripper.descriptor, np.float32), family, np.asarray(gripper.q(0.0), np.float32)
    d = np.asarray(gripper, np.float32)
    if d.shape != (12,):
        raise ValueError(f"gripper must be a procgrip.Gripper or a 12-d descriptor, got shape {d.shape}")
    if not np.all(np.isfinite(d)):
        raise ValueError("the gripper descriptor contains NaN or inf")
    if np.any(d[:3] <= 0) or d[0] > 1.0:
        raise ValueError(f"the descriptor's open box extents {d[:3]} must be positive metres (< 1 m)")
    return d, 0, d[:1].copy()


def check_points(points) -> np.ndarray:
    """The cloud `points` as a (N, 3) float64 array, or ValueError naming what is wrong with it
    (module docstring, step 1)."""
    p = np.asarray(points, np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must be (N, 3), got {p.shape}")
    if len(p) == 0:
        raise ValueError("the point cloud is empty")
    if not np.all(np.isfinite(p)):
        raise ValueError("the point cloud contains NaN or inf")
    if len(p) < MIN_POINTS:
        raise ValueError(f"the point cloud has {len(p)} points; at least {MIN_POINTS} are needed")
    extent = float(np.max(np.ptp(p, axis=0)))
    if extent > MAX_EXTENT:
        raise ValueError(f"the point cloud spans {extent:.1f} units: it looks like millimetres; pass metres")
    return p


def prepare_points(points, num_points: int, rng: np.random.Generator) -> np.ndarray:
    """Check, filter outliers and resample a cloud to (num_points, 3) float32 on the host (module
    docstring; the neighbour search on an accelerator when there is one and the cloud fits)."""
    return _host_points(check_points(points), num_points, rng)


def _host_points(p: np.ndarray, num_points: int, rng: np.random.Generator) -> np.ndarray:
    """`prepare_points` after its checks: p (N, 3) float64 as `check_points` returns it."""
    keep = neighbour_distance(p, _points_on_device(len(p))) < OUTLIER_DISTANCE
    if keep.sum() >= MIN_POINTS:
        p = p[keep]
    idx = rng.choice(len(p), size=num_points, replace=len(p) < num_points)
    return p[idx].astype(np.float32)


def neighbour_distance(points: np.ndarray, on_device: bool) -> np.ndarray:
    """(N,) mean L1 distance (m) of each point of `points` (N, 3) m, N > OUTLIER_NEIGHBOURS, to its
    OUTLIER_NEIGHBOURS nearest others (by L1): the outlier filter's statistic. On the host a k-d tree
    (float64); `on_device` a dense search on JAX's default device (float32, the cloud padded to a
    power of two so that a new N rarely compiles): the same neighbours, the means equal to 1e-6 m."""
    if not on_device:
        from scipy.spatial import cKDTree

        dist, _ = cKDTree(points).query(points, k=OUTLIER_NEIGHBOURS + 1, p=1, workers=-1)
        return dist[:, 1:].mean(axis=1)
    n = len(points)
    padded = _padded(points, _padded_size(n))
    return np.asarray(_dense_neighbour_distance(jnp.asarray(padded), jnp.int32(n)))[:n].astype(np.float64)


def _points_on_device(n: int) -> bool:
    """Whether a cloud of n points is filtered (and, in `sample`, resampled) on JAX's device."""
    return jax.default_backend() != "cpu" and n <= DEVICE_FILTER_MAX_POINTS


def _padded_size(n: int, at_least: int = 0) -> int:
    """Rows a cloud of n points travels in to the dense search: a power of two, at least
    DEVICE_FILTER_BLOCK and `at_least` (so a new n rarely compiles)."""
    return max(DEVICE_FILTER_BLOCK, 1 << (max(n, at_least) - 1).bit_length())


def _padded(points: np.ndarray, size: int) -> np.ndarray:
    out = np.zeros((size, 3), np.float32)
    out[:len(points)] = points
    return out


@jax.jit
def _dense_neighbour_distance(points, count):
    """points (M, 3) of which the first `count` are the cloud -> (M,) `neighbour_distance` (rows past
    `count` meaningless; M a multiple of DEVICE_FILTER_BLOCK). Rows in blocks of DEVICE_FILTER_BLOCK, so
    the distance matrix is DEVICE_FILTER_BLOCK x M at a time."""
    valid = jnp.arange(points.shape[0]) < count

    def block(rows):
        dist = jnp.where(valid[None], jnp.abs(rows[:, None, :] - points[None]).sum(-1), jnp.inf)
        nearest = -jax.lax.top_k(-dist, OUTLIER_NEIGHBOURS + 1)[0]
        return nearest[:, 1:].mean(-1)  # the first is the point itself (or a duplicate), at 0

    return jax.lax.map(block, points.reshape(-1, DEVICE_FILTER_BLOCK, 3)).reshape(-1)


def _device_points(points, count, key, num_points: int):
    """`prepare_points`' outlier filter and resampling inside a jitted call: points (M, 3) of which
    the first `count` are the cloud (M >= num_points, a multiple of DEVICE_FILTER_BLOCK) ->
    (num_points, 3). The same statistic and threshold (float32), and the same kind of draw: uniform
    without replacement from the kept points, with replacement when fewer than num_points are kept."""
    m = points.shape[0]
    valid = jnp.arange(m) < count
    inlier = valid & (_dense_neighbour_distance(points, count) < OUTLIER_DISTANCE)
    keep = jnp.where(inlier.sum() >= MIN_POINTS, inlier, valid)
    kept = keep.sum()
    order_key, pick_key = jax.random.split(key)
    # the kept points first, in a uniformly random order; a draw of a fixed length, so that the
    # padding (`sample_batch` pads every pair to its largest cloud) does not change it
    u = jax.random.uniform(order_key, (max(m, DEVICE_FILTER_MAX_POINTS),))[:m]
    order = jnp.argsort(jnp.where(keep, u, 2.0))
    drawn = order[jax.random.randint(pick_key, (num_points,), 0, kept)]
    return points[jnp.where(kept >= num_points, order[:num_points], drawn)]


def antipodal_count(planner: str, num_grasps: int, family: int) -> int:
    """The antipodal expert's candidates in a `planner` call of `num_grasps` for the `FAMILIES`
    index `family` (0 for a planner without the expert)."""
    if planner not in ANTIPODAL_PLANNERS:
        return 0
    if planner == "antipodal":
        return num_grasps
    return max(1, int(ANTIPODAL_SHARES[family] * num_grasps))


_CORE_STATIC = ("cfg", "num_grasps", "topk", "planner", "gravity", "resample_to", "num_antipodal", "selection",
                "matmul_precision")


@functools.partial(jax.jit, static_argnames=_CORE_STATIC)
def _core(params, cfg, points, count, descriptor, family, key, occupancy, min_separation, *, num_grasps, topk,
          planner, gravity, resample_to=0, num_antipodal=0, selection=SELECTION,
          matmul_precision=MATMUL_PRECISION):
    """points (P, 3), count (), descriptor (12,), family (), occupancy (grid (S, S, S), lower (3,),
    voxel (3,), on ()), min_separation () m -> rows (K, 18), the ranked (poses (K, 4, 4), logits (K,),
    expert (K,)) as one array (`_pack`); with `on`,
    candidates inside the grid are dropped. The switch is data, not static (a `lax.cond`): one
    compile serves both, and an "off" call skips the lookups (87 ms of a 2,000-grasp call on the
    2-core CPU); so is `min_separation` (0: the plain top-k). `resample_to` P > 0: `points` is the
    padded raw cloud (M, 3) of `count` points, filtered and resampled to (P, 3) here with the key
    fold_in(key, 1) (`_device_points`); 0: `points` is prepared and `count` unused. `num_antipodal`:
    the antipodal expert's rows (`antipodal_count`; a batch's largest over its pairs), of which the
    first `antipodal_count(planner, num_grasps, family)` stay valid. `matmul_precision`: the
    `jax.default_matmul_precision` the whole call is traced under (module docstring, "Precision")."""
    with jax.default_matmul_precision(matmul_precision):
        if resample_to:
            points = _device_points(points, count, jax.random.fold_in(key, 1), resample_to)
        pts, desc, fam = points[None], descriptor[None], family[None]
        candidates, valid, source = [], [], []
        # one FPS pass for both encoders: the encoders' only sequential part, a loop of ~300 steps
        centres = models.shared_centres(params, cfg, pts) if planner != "obb" else None
        if planner in ("moe", "moe_antipodal", "diffusion"):
            gen = models.generate(params, cfg, pts, desc, fam, key, num_grasps, centres)[0]
            candidates.append(gen)
            valid.append(jnp.ones(num_grasps, bool))
            source.append(jnp.zeros(num_grasps, jnp.int32))
        if planner in ("moe", "moe_antipodal", "obb"):
            box, ok = experts.obb_candidates(points, descriptor, gravity=gravity)
            candidates.append(box)
            valid.append(ok)
            source.append(jnp.ones(box.shape[0], jnp.int32))
        if (num_antipodal > 0) != (planner in ANTIPODAL_PLANNERS):
            raise ValueError(f"planner {planner!r} with num_antipodal={num_antipodal}")
        if num_antipodal:
            # its own key (fold_in 2; 1 is the device resampling's), so the diffusion draws stay as without it
            pairs, ok = antipodal.antipodal_candidates(points, descriptor, family, jax.random.fold_in(key, 2),
                                                       num_antipodal)
            # row i depends on (key, i) alone, so a batch padded to its largest family's count keeps each
            # pair's own rows as a single call draws them, and drops the rest
            family_counts = jnp.asarray([antipodal_count(planner, num_grasps, f) for f in range(len(FAMILIES))])
            ok = ok & (jnp.arange(num_antipodal) < family_counts[family])
            candidates.append(pairs)
            valid.append(ok)
            source.append(jnp.full(num_antipodal, 2, jnp.int32))
        poses = jnp.concatenate(candidates)
        logits = models.score(params, cfg, pts, desc, fam, poses[None], centres)[0]
        grid, lower, voxel, on = occupancy
        free = jax.lax.cond(on, lambda: experts.object_collision_free(poses, points, grid, lower, voxel),
                            lambda: jnp.ones(poses.shape[0], bool))
        keep = jnp.concatenate(valid) & free
        logits = jnp.where(keep, logits, -jnp.inf)
        choose = experts.coverage_top_k if selection == "coverage" else experts.spread_top_k
        order = choose(poses[:, :3, 3], logits, min(topk, poses.shape[0]), min_separation)
        return _pack(poses[order], logits[order], jnp.concatenate(source)[order])


def sample(
    model: Model,
    points,
    gripper,
    key,
    num_grasps: int = DEFAULT_SAMPLES,
    topk: int = DEFAULT_TOPK,
    threshold: float | None = None,
    planner: str = DEFAULT_PLANNER,
    gravity=(0.0, 0.0, -1.0),
    scene_points=None,
    gripper_points=None,
    collision_threshold: float = 0.02,
    object_collision: bool | None = None,
    object_margin: float = OBJECT_MARGIN,
    min_separation: float = MIN_SEPARATION,
    selection: str = SELECTION,
    matmul_precision: str = MATMUL_PRECISION,
) -> Grasps:
    """Grasps for `points` (N, 3) metres and `gripper` (a procgrip.Gripper or a 12-d descriptor).

    Where the hand's family matters (the family input and the antipodal expert's construction and
    share), a Gripper of a family outside `FAMILIES` ("other", e.g. a five-finger hand imported as
    thumb against fingers) and a raw descriptor count as "parallel_2f": two-finger antipodal pairs.

    num_grasps: diffusion samples; topk: grasps kept (over the union of the experts); threshold:
    drop grasps scoring below it; planner: "moe_antipodal" (the default: diffusion, bounding box and
    antipodal experts), "moe" (the official mixture: diffusion + bounding box), "diffusion", "obb" or
    "antipodal";
    gravity: (3,) the world's down direction for the box expert (z-up by default);
    scene_points: (S, 3) scene cloud in the same frame (module docstring) to drop colliding grasps;
    gripper_points: (M, 3) points on the open gripper in its base frame (default: the Gripper's own).
    object_collision: drop grasps whose open gripper penetrates the cloud by more than `object_margin`
    m (module docstring); None: on for a Gripper, off for a raw descriptor.
    min_separation: m, the kept grasps' base-frame origins are at least this far apart where the
    candidates allow (module docstring); 0 keeps the plain top-k by score.
    selection: "coverage" (default) or "spread", how the top-k is chosen (module docstring); with
    "coverage", `min_separation` is the radius a kept grasp covers.
    matmul_precision: "float32" (default), "tensorfloat32" or "bfloat16", the networks' matrix
    products on a GPU (module docstring, "Precision").
    Repeated calls with the same sizes reuse one compile (the cloud is resampled to a fixed size).
    """
    _check_call(planner, num_grasps, topk, min_separation, selection, matmul_precision)
    one = _prepare(model, points, gripper, _as_key(key), object_collision, object_margin)
    args, kwargs = _core_arguments(model, one, num_grasps, topk, planner, min_separation, gravity, selection,
                                   matmul_precision)
    rows = _core(*args, **kwargs)
    collision_free = None
    if scene_points is not None:  # on the device, before the rows come over
        collision_free = _collision_free(_poses_of_rows(rows), gripper, gripper_points, scene_points, points,
                                         collision_threshold, one.key)
    rows, collision_free = jax.device_get((rows, collision_free))  # one transfer for both
    return _grasps(*_unpack_rows(rows), one.opening, threshold, collision_free)


def _core_arguments(model: Model, one, num_grasps: int, topk: int, planner: str,
                    min_separation: float = MIN_SEPARATION, gravity=(0.0, 0.0, -1.0), selection: str = SELECTION,
                    matmul_precision: str = MATMUL_PRECISION) -> tuple[tuple, dict]:
    """(positional, keyword) arguments of `_core` for one prepared pair `one` (`_prepare`), as `sample`
    calls it; benchmarks and tests that time or lower the core alone build their call here too."""
    # numpy arguments, not jnp.asarray: the jitted call's own transfer of them took 18 us on this
    # CPU where five jnp conversions first took 187 us (BUILD_NOTES.md, twenty-third session)
    args = (model.params, model.config, one.cloud, np.int32(one.count), one.descriptor, np.int32(one.family), one.key,
            one.occupancy, np.float32(min_separation))
    kwargs = {"num_grasps": int(num_grasps), "topk": int(topk), "planner": planner,
              "gravity": tuple(float(g) for g in gravity), "resample_to": one.resample_to,
              "num_antipodal": antipodal_count(planner, int(num_grasps), one.family), "selection": selection,
              "matmul_precision": matmul_precision}
    return args, kwargs


def _check_call(planner: str, num_grasps: int, topk: int, min_separation: float, selection: str,
                matmul_precision: str) -> None:
    if matmul_precision not in MATMUL_PRECISIONS:
        raise ValueError(f"unknown matmul_precision {matmul_precision!r}; use one of {MATMUL_PRECISIONS}")
    if planner not in PLANNERS:
        raise ValueError(f"unknown planner {planner!r}; use one of {PLANNERS}")
    if num_grasps < 1 or topk < 1:
        raise ValueError("num_grasps and topk must be >= 1")
    _check_separation(min_separation)
    _check_selection(selection)


def _check_separation(min_separation: float) -> None:
    if not (np.isfinite(min_separation) and min_separation >= 0):
        raise ValueError(f"min_separation must be a finite distance >= 0 m, got {min_separation}")


def _check_selection(selection: str) -> None:
    if selection not in SELECTIONS:
        raise ValueError(f"unknown selection {selection!r}; use one of {SELECTIONS}")


def _as_key(key) -> jax.Array:
    return jax.random.key(int(key)) if isinstance(key, (int, np.integer)) else key


class _Prepared(NamedTuple):
    """Host side of one (cloud, gripper)."""

    key: jax.Array
    cloud: np.ndarray  # (P, 3) float32 prepared, or with resample_to the padded raw cloud (M, 3)
    count: int  # points of the raw cloud in `cloud`'s first rows (resample_to > 0)
    resample_to: int  # 0, or P: `_core` filters and resamples `cloud` (`_device_points`)
    descriptor: np.ndarray  # (12,)
    family: int
    opening: np.ndarray  # (J,) or (1,)
    occupancy: tuple  # the object filter's (grid, lower, voxel, on) on the device; off: `_empty_occupancy()`


def _prepare(model: Model, points, gripper, key: jax.Array, object_collision: bool | None = None,
             object_margin: float = OBJECT_MARGIN, on_device: bool | None = None) -> _Prepared:
    """on_device: prepare the cloud in the jitted core (None: `_points_on_device` of its size)."""
    p = check_points(points)
    if _points_on_device(len(p)) if on_device is None else on_device:  # no host work, no wait for the device
        cloud, count, resample_to = _padded(p, _padded_size(len(p), model.num_points)), len(p), model.num_points
    else:
        cloud, count, resample_to = _host_points(p, model.num_points, np.random.default_rng(_seed(key))), 0, 0
    descriptor, family, opening = _descriptor_of(gripper)
    has_geometry = hasattr(gripper, "occupancy")
    if object_collision and not has_geometry:
        raise ValueError("object_collision needs the gripper's geometry: pass a procgrip.Gripper, not a raw descriptor")
    if object_collision is None:
        object_collision = has_geometry
    occupancy = _occupancy(gripper, float(object_margin)) if object_collision else _empty_occupancy()
    return _Prepared(key, cloud, count, resample_to, descriptor, family, opening, occupancy)


def _seed(key: jax.Array) -> list[int]:
    """The uint32 words of fold_in(key, 1), which seed the host's draws (resampling, scene subsample)."""
    return [int(w) for w in np.asarray(jax.random.key_data(jax.random.fold_in(key, 1)), np.uint32).ravel()]


@functools.lru_cache(maxsize=16)
def _occupancy(gripper, margin: float) -> tuple:
    """(grid, lower, voxel, on=True) of `gripper.occupancy` at s = 0 on the device, kept per (gripper, margin):
    building it takes 0.1-3 s on the CPU (mesh hulls), a sample call should not pay that twice."""
    if not (np.isfinite(margin) and margin >= 0):
        raise ValueError(f"object_margin must be >= 0 m, got {margin}")
    occ = gripper.occupancy(0.0, OCCUPANCY_SIZE, margin)
    return tuple(jax.device_put((occ.grid, np.asarray(occ.lower, np.float32), np.asarray(occ.voxel, np.float32),
                                 np.bool_(True))))


def object_collision_free(poses, points, gripper, margin: float = OBJECT_MARGIN) -> np.ndarray:
    """(K,) bool: grasps `poses` (K, 4, 4) T_frame_grasp (m) whose open `gripper` (a procgrip.Gripper)
    holds no point of `points` (N, 3) (m, same frame) more than `margin` m inside its collision
    geometry: `sample`'s object filter, for grasps from anywhere (another planner, a retargeted
    baseline). The cloud is used as given (no outlier removal or resampling)."""
    if not hasattr(gripper, "occupancy"):
        raise ValueError("object_collision_free needs the gripper's geometry: pass a procgrip.Gripper")
    poses = np.asarray(poses, np.float32).reshape(-1, 4, 4)
    cloud = np.asarray(points, np.float32)
    if cloud.ndim != 2 or cloud.shape[1] != 3 or not np.all(np.isfinite(cloud)):
        raise ValueError(f"points must be a finite (N, 3) array, got shape {cloud.shape}")
    k = len(poses)
    if k == 0:
        return np.zeros(0, bool)
    # padded to a multiple of 256 grasps: callers pass a different count each time (whatever a planner
    # kept), and every new shape would compile again
    padded = np.concatenate([poses, np.broadcast_to(np.eye(4, dtype=np.float32), ((-k) % 256, 4, 4))])
    free = _object_free(jnp.asarray(padded), jnp.asarray(cloud), *_occupancy(gripper, float(margin))[:3])
    return np.asarray(free)[:k]


_object_free = jax.jit(experts.object_collision_free)


def spread_top_k(poses, scores, k: int, min_separation: float = MIN_SEPARATION) -> np.ndarray:
    """Indices of up to k of the grasps `poses` (K, 4, 4) (m) with `scores` (K,), best first, whose
    base origins lie at least `min_separation` m apart where the grasps allow: `sample`'s top-k
    with selection "spread" (`experts.spread_top_k`), for grasps from anywhere (another planner, a
    filtered or retargeted baseline). A non-finite score is never taken. Returns (min(k, finite
    count),) int64."""
    return top_k(poses, scores, k, min_separation, "spread")


def top_k(poses, scores, k: int, min_separation: float = MIN_SEPARATION, selection: str = SELECTION) -> np.ndarray:
    """Indices of up to k of the grasps `poses` (K, 4, 4) (m), best-scored first, chosen as `sample`
    chooses its top-k (`selection`, module docstring), for grasps from anywhere (another planner, a
    filtered or retargeted baseline). `scores` (K,): success probabilities in [0, 1], as `sample`
    returns them (the spread needs only their order); a non-finite score is never taken. Returns
    (min(k, finite count),) int64."""
    poses = np.asarray(poses, np.float32).reshape(-1, 4, 4)
    scores = np.asarray(scores, np.float64).reshape(-1)
    if len(scores) != len(poses):
        raise ValueError(f"{len(poses)} poses but {len(scores)} scores")
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    _check_separation(min_separation)
    _check_selection(selection)
    finite = np.isfinite(scores)
    if selection == "coverage":
        if np.any((scores[finite] < 0) | (scores[finite] > 1)):
            raise ValueError("the coverage top-k needs scores that are success probabilities in [0, 1]")
        p = np.clip(scores, 1e-7, 1 - 1e-7)
        logits = np.where(finite, np.log(p) - np.log1p(-p), -np.inf).astype(np.float32)
    else:
        logits = np.where(finite, scores, -np.inf).astype(np.float32)
    n = len(poses)
    keep = min(int(k), int(finite.sum()))
    if keep == 0:
        return np.zeros(0, np.int64)
    # padded to a multiple of 256 (with -inf, never taken): each caller's count differs, and every
    # new shape would compile again; k is static, so it is the caller's own (one compile per k)
    pad = (-n) % 256
    positions = np.concatenate([poses[:, :3, 3], np.zeros((pad, 3), np.float32)])
    logits = np.concatenate([logits, np.full(pad, -np.inf, np.float32)])
    choose = _coverage if selection == "coverage" else _spread
    idx = choose(jnp.asarray(positions), jnp.asarray(logits), min(int(k), n + pad), jnp.float32(min_separation))
    return np.asarray(idx, np.int64)[:keep]


_coverage = jax.jit(experts.coverage_top_k, static_argnums=2)
_spread = jax.jit(experts.spread_top_k, static_argnums=2)


@functools.lru_cache(maxsize=1)
def _empty_occupancy() -> tuple:
    """An occupancy nothing is inside: the filter switched off (and batch pairs without geometry)."""
    grid = np.zeros((OCCUPANCY_SIZE,) * 3, bool)
    return tuple(jax.device_put((grid, np.zeros(3, np.float32), np.ones(3, np.float32), np.bool_(False))))


def _grasps(poses, logits, expert, opening, threshold, collision_free=None) -> Grasps:
    """The kept rows of one ranked candidate set: finite score, >= threshold, collision free.

    Filtered on the host after one transfer, and left there: the kept count changes from call to
    call, so indexing device arrays by it would compile a new gather for every count, and copying
    the rows back to the device took part of the 1.7-2.4 ms this step cost a 2,000-grasp call on
    an H200 (BUILD_NOTES.md, twenty-third session)."""
    poses, logits, expert, free = jax.device_get((poses, logits, expert, collision_free))
    keep = np.isfinite(logits)
    scores = expit(np.where(keep, logits, 0.0)).astype(np.float32)
    if threshold is not None:
        keep &= scores >= threshold
    if free is not None:
        keep &= np.asarray(free, bool)
    n = int(keep.sum())
    opening = np.broadcast_to(np.asarray(opening, np.float32), (n, np.size(opening)))
    return Grasps(poses[keep], scores[keep], expert[keep], np.ascontiguousarray(opening))


def _pack(poses: jax.Array, logits: jax.Array, expert: jax.Array) -> jax.Array:
    """(..., K, 4, 4), (..., K), (..., K) int -> one float32 array (..., K, 18), exactly (`_unpack_rows`;
    the expert codes are small integers): fetching a fresh result as three arrays cost a default call
    1.1-1.2 ms more than the core on an H200, as one 0.1-0.5 ms (BUILD_NOTES.md, thirty-fourth session)."""
    return jnp.concatenate([poses.reshape(*poses.shape[:-2], 16), logits[..., None],
                            expert[..., None].astype(jnp.float32)], axis=-1)


def _poses_of_rows(rows):
    """`_pack`'s rows (..., K, 18) -> their poses (..., K, 4, 4), where the rows are (device or host)."""
    return rows[..., :16].reshape(*rows.shape[:-1], 4, 4)


def _unpack_rows(rows) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`_pack`'s rows, fetched -> (poses (..., K, 4, 4), logits (..., K), expert (..., K) int32)."""
    rows = np.asarray(jax.device_get(rows))
    return _poses_of_rows(rows), rows[..., 16], rows[..., 17].astype(np.int32)


@functools.partial(jax.jit, static_argnames=_CORE_STATIC)
def _core_batch(params, cfg, points, counts, descriptor, family, keys, occupancy, min_separation, *, num_grasps,
                topk, planner, gravity, resample_to=0, num_antipodal=0, selection=SELECTION,
                matmul_precision=MATMUL_PRECISION):
    def one(p, c, d, f, k, o):
        return _core(params, cfg, p, c, d, f, k, o, min_separation, num_grasps=num_grasps, topk=topk,
                     planner=planner, gravity=gravity, resample_to=resample_to, num_antipodal=num_antipodal,
                     selection=selection, matmul_precision=matmul_precision)

    return jax.vmap(one)(points, counts, descriptor, family, keys, occupancy)


def sample_batch(
    model: Model,
    points,
    grippers,
    key,
    num_grasps: int = DEFAULT_SAMPLES,
    topk: int = DEFAULT_TOPK,
    threshold: float | None = None,
    planner: str = DEFAULT_PLANNER,
    gravity=(0.0, 0.0, -1.0),
    scene_points=None,
    gripper_points=None,
    collision_threshold: float = 0.02,
    object_collision: bool | None = None,
    object_margin: float = OBJECT_MARGIN,
    min_separation: float = MIN_SEPARATION,
    selection: str = SELECTION,
    matmul_precision: str = MATMUL_PRECISION,
) -> list[Grasps]:
    """`sample` for B (cloud, gripper) pairs in one jitted, vmapped call.

    points: a sequence of B clouds (N_i, 3) (or one cloud for all grippers); grippers: a sequence of
    B grippers or descriptors (or one for all clouds). Pair i uses the key `fold_in(key, i)`, so it
    gets exactly what `sample(..., key=fold_in(key, i))` gives, the scene filter included (on an
    accelerator, when one cloud is larger than `DEVICE_FILTER_MAX_POINTS`, every pair's cloud is
    prepared on the host, so the others get the host path's draw instead).
    scene_points: one scene cloud (S, 3) for every pair (several objects in one scene: each pair's
    own cloud is removed from it as its target), or a sequence of B clouds, or None;
    gripper_points: (M, 3) for every pair, or a sequence of B (None: each Gripper's own);
    object_collision, object_margin: as in `sample`, per pair (None: on for the pairs with a Gripper);
    min_separation, selection, matmul_precision: as in `sample`, one value for every pair.
    Returns B `Grasps`.
    """
    _check_call(planner, num_grasps, topk, min_separation, selection, matmul_precision)
    clouds = [points] if isinstance(points, np.ndarray) and np.ndim(points) == 2 else list(points)
    grips = list(grippers) if isinstance(grippers, (list, tuple)) else [grippers]
    b = max(len(clouds), len(grips))
    if len(clouds) not in (1, b) or len(grips) not in (1, b):
        raise ValueError(f"{len(clouds)} clouds and {len(grips)} grippers: give equal counts or one of either")
    clouds, grips = clouds * (b // len(clouds)), grips * (b // len(grips))
    scenes = _per_pair(scene_points, b, "scene_points")
    grip_points = _per_pair(gripper_points, b, "gripper_points")
    key = _as_key(key)
    # one path for every pair (they share one compiled call): the host's when a cloud is too large
    # (np.size // 3 is N for a (N, 3) cloud; any other shape gets `check_points`' error in `_prepare`)
    on_device = all(_points_on_device(np.size(c) // 3) for c in clouds)
    prepared = [_prepare(model, c, g, jax.random.fold_in(key, i), object_collision, object_margin, on_device)
                for i, (c, g) in enumerate(zip(clouds, grips))]
    rows = max(len(p.cloud) for p in prepared)
    ranked = _core_batch(
        model.params, model.config,
        np.stack([np.pad(p.cloud, ((0, rows - len(p.cloud)), (0, 0))) for p in prepared]),
        np.asarray([p.count for p in prepared], np.int32),
        np.stack([p.descriptor for p in prepared]),
        np.asarray([p.family for p in prepared], np.int32),
        jnp.stack([p.key for p in prepared]),
        tuple(jnp.stack(parts) for parts in zip(*(p.occupancy for p in prepared))),  # B grids of 2 MB, on the device
        np.float32(min_separation),
        num_grasps=int(num_grasps), topk=int(topk), planner=planner, gravity=tuple(float(g) for g in gravity),
        resample_to=prepared[0].resample_to,
        num_antipodal=max(antipodal_count(planner, int(num_grasps), p.family) for p in prepared),
        selection=selection, matmul_precision=matmul_precision,
    )
    # the scene filter runs on the device, per pair; then every pair's rows come over at once
    poses = _poses_of_rows(ranked) if any(scene is not None for scene in scenes) else None
    free = [None if scenes[i] is None else
            _collision_free(poses[i], grips[i], grip_points[i], scenes[i], clouds[i], collision_threshold, p.key)
            for i, p in enumerate(prepared)]
    ranked, free = jax.device_get((ranked, free))
    poses, logits, expert = _unpack_rows(ranked)
    return [_grasps(poses[i], logits[i], expert[i], p.opening, threshold, free[i]) for i, p in enumerate(prepared)]


def _per_pair(value, b: int, name: str) -> list:
    """B entries of a per-pair argument given once for all pairs (one (n, 3) array or None) or as B."""
    if value is None or (isinstance(value, np.ndarray) and value.ndim == 2):
        return [value] * b
    values = list(value)
    if len(values) != b:
        raise ValueError(f"{name}: {len(values)} arrays for {b} pairs; give one for all pairs or one per pair")
    return values


def _collision_free(poses, gripper, gripper_points, scene_points, target, threshold, key) -> jax.Array:
    """(K,) bool: no gripper point of a grasp within `threshold` of the scene (target removed);
    the scene subsample is drawn from the call's `key` (`_seed`)."""
    rng = np.random.default_rng(_seed(key) + [7])
    if gripper_points is None:
        if not hasattr(gripper, "surface_points"):
            raise ValueError("the scene filter needs gripper_points (M, 3) when the gripper is a raw descriptor")
        gripper_points = gripper.surface_points(GRIPPER_POINTS)
    gripper_points = np.asarray(gripper_points, np.float32)
    scene = np.asarray(scene_points, np.float64)
    if scene.ndim != 2 or scene.shape[1] != 3 or not np.all(np.isfinite(scene)):
        raise ValueError(f"scene_points must be a finite (S, 3) array, got shape {scene.shape}")
    scene = experts.remove_target(scene, np.asarray(target, np.float64), TARGET_RADIUS)
    if len(scene) == 0:
        return jnp.ones(poses.shape[0], bool)
    idx = rng.choice(len(scene), SCENE_POINTS, replace=len(scene) < SCENE_POINTS)
    return experts.scene_collision_free(poses, jnp.asarray(gripper_points), jnp.asarray(scene[idx], jnp.float32),
                                        threshold=float(threshold))
