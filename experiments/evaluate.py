"""Evaluate a grasp method on held-out grippers and objects, every prediction labelled in simulation.

  python -m experiments.evaluate --model DIR|obb|antipodal --grippers procedural:25:5 --objects 10 \\
      --gt-grasps 200 --pred-grasps 100 [--pred-samples 1000] --out eval/ [--backend c|mjx|auto] [--seed 0]
      [--sample-seed S]

Test set (REFERENCE.md "Evaluation"):
  grippers  `--grippers procedural:OFFSET:N`: N procedural grippers in the training mix (40% parallel_2f,
            40% revolute_2f, 20% revolute_3f, largest remainders), procgrip seeds OFFSET.. in each
            family. `experiments.label.make_grippers(n)` uses seeds 0.. per family, so an offset of
            25 keeps every test gripper out of any training set of up to 62 grippers (its largest
            family then holds 25 seeds, 0..24). Items of a comma list may mix such specs, single
            procedural grippers by name (`revolute_3f_0026`), real names (`procgrip.real_gripper`) and
            gripper folders (your own hand: `Gripper.save`, `python -m procgrip --out`).
  objects   the first M objects of `--object-source` (default procedural; pybullet_random, ...) whose
            `mjx_label.split_of` is "test" (the held-out 20%). Ground truth and predictions are cached
            per pair position, so another source is evaluated into another --out.

Views (`--view`): "full" (default) gives every method the object's 2048 surface samples; "camera"
gives each one what a single depth camera sees of the object (`view_cloud`: 0.3-0.6 m away, 15-75
degrees above the horizontal, one view per object and seed, no noise), as a robot's segmented
depth image would. The ground truth is the whole object's either way, and the antipodal baseline
keeps its privileged access to the mesh. Outputs and caches of a camera run are tagged
"<tag>_camera", beside the full-cloud ones in the same <out>.

Ground truth: `mjx_label.label_run` with `--gt-grasps` antipodal candidates per (gripper, object)
into <out>/ground_truth; its successful grasps are the positives. label_run resumes, so a rerun (or
another method evaluated into the same <out>) reuses the shards and only labels what is missing.

Methods (predictions per pair, on the object's 2048 surface samples in the object frame):
  DIR        `gxjax.sample(model, cloud, gripper, key, num_grasps=S, topk=K, planner=--planner,
             object_margin=--object-margin, min_separation=--min-separation)` with K = --pred-grasps
             and S = --pred-samples (default 10 K): the discriminator's scores rank the grasps; the
             object filter is on unless `--no-object-filter` (then the plain mixture of experts).
             The filter needs S > K to refill the top-K (eleventh session: at S = K it keeps ~60%
             and mAUC falls). The kept grasps are spread out (`gxjax.sample`'s default 2 cm between
             base origins; `--min-separation 0`: the plain top-K by score).
  obb        the bounding-box expert alone (`experts.obb_candidates`, top face, 36 yaws x 5 depths,
             valid candidates only, so at most 180 grasps). With `--ranker DIR` the model's
             discriminator ranks them (`gxjax.sample(..., planner="obb")`); without a model there is
             nothing to score with, so a fixed order ranks them: yaws in van der Corput order (0,
             180, 90, 270, 45, ... degrees, so any prefix spreads over the turn instead of
             clustering at yaw 0), and for each yaw the depths in the expert's order (0, -2, -4,
             -6, -8 cm). The order does not look at the object, so it is a floor for the ranking.
  antipodal  the labeller's own sampler (`mjx_label.sample_candidates`, K candidates) with a uniform
             random score: the data-generating distribution without any learned ranking. Its key
             is a separate stream from the ground truth's, so it does not replay the GT candidates.
Every prediction is labelled by the same simulator and protocol as the ground truth
(`mjx_label.label_batch`) and cached as <out>/predictions/<tag>/g{gi:04d}_{gripper}_o{oi:05d}.npz;
a rerun reuses every cache whose metadata matches (no relabelling). A caller whose tags are only
positions (`experiments.zero_shot`'s dtr_1..dtr_N) names the sibling tags in `adopt`: a pair missing
under its own tag is taken from a sibling's cache whose metadata is the same but for the tag (the
same model, keys and settings) and copied under its own, so one run listed elsewhere is not
labelled again.

Keys: the pair (gi, oi) samples its ground truth with `run.pair_key(seed, gi, oi)` (label_run's own
rule) and its predictions with `fold_in(pair_key(seed, gi, oi), 1)`; the object cloud is the same
for every method. Everything is deterministic given `--seed`. `--sample-seed S` (S other than
--seed) draws the predictions with `fold_in(pair_key(S, gi, oi), 1)` instead, on the same clouds and
ground truth, into outputs and caches tagged "<tag>_sample<S>": how much of a score is the method's
sampling luck. The shipped model on the 60 validation pairs: 0.186, 0.164 and 0.175 mAUC at sample
seeds 0, 1, 2 (3-finger: 0.125, 0.092, 0.123); on the 130 zero-shot test pairs 0.269 and 0.270
(BUILD_NOTES.md, nineteenth session).

Outputs in <out> (tag = "antipodal", "obb", "obb-ranked" or "model-<planner>", or `--tag`):
  ground_truth/            label_run shards, manifest.json, summary.json
  predictions/<tag>/*.npz  per pair: poses (K, 4, 4) float64 T_obj_grasp, scores (K,) float64,
                           success (K,) bool, initial_collision (K,) bool, meta (JSON string:
                           method, seed, K, backend, protocol version, gripper, object name and hash)
  <tag>.json               {"config", "pairs": one row per (gripper, object) with the metrics below,
                           "per_gripper": {gripper: means}, "categories": {family | "all": means},
                           "mAUC"}; NaN is written as null
  <tag>.md                 the per-gripper table (one column per gripper, like the paper's Table A1)
                           and the category table (parallel_2f / revolute_2f / revolute_3f / all,
                           like Table 1), both from `metrics.summarize`
  <tag>_pc_<family>.png    precision (y) over coverage (x) of every pair of that family, one line each
  <tag>_gallery_<gripper>.png
                           per test gripper, one 3-D panel per object: the cloud and the approach
                           axes (+Z from the base origin to the open-box centre depth) of the top-5
                           predictions, green where the simulator held the object, red where not
Per-pair metrics (`gxjax._src.metrics`; the rows' means are the tables' cells):
  auc         area under the precision-coverage curve, coverage radius 2 cm (mAUC = its mean over
              pairs with at least one GT positive; pairs without positives are NaN and left out)
  top10, top100
              simulated success rate of the 10 / 100 best-scored predictions (all if fewer)
  trans_err   median over predictions of the distance (m) to the nearest GT positive
  rot_err     median over predictions of the geodesic angle (rad) to that same positive, modulo the
              180-degree turn about Z for two-finger families
  recall_1cm  share of GT positives with a prediction within 1 cm
  success_rate  simulated success rate of all predictions; predictions, positives: counts
  score_auroc how well the scores sort the pair's own predictions: the chance that a successful one
              outscores a failed one (0.5: no better than chance; NaN when all share one outcome)
  auc_outcome_ranked
              the AUC of the same predictions ranked successes first: what a perfect ranker would
              reach with these proposals, so auc_outcome_ranked - auc is the ranker's share of the gap
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import tempfile
import time
from pathlib import Path

import numpy as np

import mjx_label
import procgrip
from experiments.gripper_coverage import family_counts
from experiments.label import gripper_by_name, hand_identity
from gxjax._src import metrics
from gxjax._src.sample import DEFAULT_PLANNER, MIN_SEPARATION, OBJECT_MARGIN, PLANNERS, SAMPLES_PER_KEPT
from gxjax._src.sample import _check_separation as check_separation

OBB_YAWS = 36
TOP_GALLERY = 5
COVERAGE_RADIUS = 0.02  # m, REFERENCE.md
RECALL_RADIUS = 0.01  # m, REFERENCE.md
PREDICTION_FORMAT = "gxjax-eval-prediction-1"


# ----------------------------------------------------------------------------------------------
# Test set


def parse_grippers(spec: str) -> list:
    """Test grippers of a `--grippers` value: a comma list whose items are "procedural:OFFSET:N"
    (N procedural grippers in the training mix, seeds from OFFSET), one procedural gripper by its
    own name ("revolute_3f_0026": family and seed), real gripper names or gripper folders
    (`experiments.label.gripper_by_name`), e.g. "procedural:25:5,revolute_3f_0026,wsg_50,hands/mine"."""
    items = [s.strip() for s in spec.split(",") if s.strip()]
    if not items:
        raise ValueError("--grippers is empty")
    grippers = []
    for item in items:
        if not item.startswith("procedural:"):
            grippers.append(gripper_by_name(item))
            continue
        parts = item.split(":")
        if len(parts) != 3:
            raise ValueError(f"--grippers {item!r}: expected procedural:OFFSET:N")
        offset, n = int(parts[1]), int(parts[2])
        if offset < 0 or n < 1:
            raise ValueError(f"--grippers {item!r}: OFFSET must be >= 0 and N >= 1")
        # the mix and the family-major order of make_grippers, seeds shifted off the training ones
        grippers += [procgrip.generate(f, offset + s) for f, k in family_counts(n).items() for s in range(k)]
    return grippers


def test_objects(m: int, source: str = "procedural", skip: int = 0) -> list:
    """The first `m` objects of `source` (index order) whose split is "test", after the first `skip`
    of them (`experiments.validate` takes the ones after the reported test objects)."""
    out, seen, i = [], 0, 0
    while len(out) < m:
        obj = mjx_label.load_object(source, i)
        if mjx_label.split_of(obj) == "test":
            if seen >= skip:
                out.append(obj)
            seen += 1
        i += 1
    return out


VIEWS = ("full", "camera")
CAMERA_DISTANCE = (0.3, 0.6)  # m from the object's box centre, the training views' range (REFERENCE.md)
CAMERA_ELEVATION = (np.radians(15.0), np.radians(75.0))  # above the object frame's horizontal plane
_VIEW_STREAM = 7  # the camera draws' own random stream, apart from the ground truth and predictions
MIN_VIEW_POINTS = 64  # a view that sees fewer samples is refused rather than scored


def view_cloud(obj, view: str, seed: int, oi: int) -> tuple[np.ndarray, np.ndarray | None]:
    """The cloud a method sees of test object `oi`: (N, 3) m in the object frame, and the camera (3,)
    (None for the full cloud).

    "full": the object's 2048 surface samples. "camera": the samples a camera sees
    (`gxjax._src.data.partial_view`, the training views' z-buffer with a 4-spacing pixel) from
    `CAMERA_DISTANCE` m away at an elevation in `CAMERA_ELEVATION` above the object frame's
    horizontal plane (z up, as the box expert assumes) and a uniform azimuth, looking at the box
    centre: one view per object and seed, the same for every gripper and method. No noise and no
    table: what a segmented single depth image gives. The ground truth stays the whole object's,
    so grasps on the unseen side count for coverage (and the view hides where they are)."""
    points = np.asarray(obj.surface_points, np.float64)
    if view == "full":
        return points, None
    if view != "camera":
        raise ValueError(f"unknown view {view!r}; use one of {VIEWS}")
    from gxjax._src.data import mean_spacing, partial_view

    rng = np.random.default_rng([int(seed), int(oi), _VIEW_STREAM])
    elevation, azimuth = rng.uniform(*CAMERA_ELEVATION), rng.uniform(-np.pi, np.pi)
    direction = np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
    centre = (points.min(axis=0) + points.max(axis=0)) / 2
    camera = centre + rng.uniform(*CAMERA_DISTANCE) * direction
    seen = partial_view(points, obj.surface_normals, camera, 4.0 * mean_spacing(points), target=centre)
    if seen.sum() < MIN_VIEW_POINTS:
        raise ValueError(f"the camera view of {obj.name} sees {int(seen.sum())} of {len(points)} surface samples "
                         f"(fewer than {MIN_VIEW_POINTS})")
    return points[seen], camera


def is_symmetric(gripper) -> bool:
    """Two-finger grippers: a grasp and its half turn about Z are one grasp (DESIGN.md)."""
    return str(gripper.family).endswith("_2f")


# ----------------------------------------------------------------------------------------------
# Ground truth


def ground_truth(out_dir, grippers, objects, grasps: int, seed: int, backend: str, threads=None,
                 progress: bool = False) -> dict:
    """Label the GT candidates (resumable) and return {(gi, oi): positives (Q, 4, 4) float64}."""
    out_dir = Path(out_dir)
    mjx_label.label_run(out_dir, grippers, objects, grasps_per_pair=grasps, seed=seed, backend=backend,
                        threads=threads, progress=progress)
    manifest = json.loads((out_dir / "manifest.json").read_text())
    positives = {}
    for rec in manifest["shards"]:
        shard = mjx_label.read_shard(out_dir / rec["file"])
        gi, (start, end) = rec["gripper_index"], rec["objects"]
        for j in range(end - start):
            mask = (shard["object_index"] == j) & shard["success"]
            positives[(gi, start + j)] = np.asarray(shard["poses"][mask], np.float64)
    return positives


# ----------------------------------------------------------------------------------------------
# Methods: each returns (poses (K', 4, 4) T_obj_grasp, scores (K',), collides (K',) bool or None)


def _pair_key(seed: int, gi: int, oi: int):
    import jax

    from mjx_label._src.run import pair_key

    # stream 1 of the GT pair key: independent of the GT candidates, same rule for every method
    return jax.random.fold_in(pair_key(seed, gi, oi), 1)


def _key_ints(key) -> list[int]:
    import jax

    return [int(w) for w in np.asarray(jax.random.key_data(key), np.uint32).ravel()]


def van_der_corput_order(n: int) -> np.ndarray:
    """0..n-1 in the order floor(n * radical_inverse_2(k)), k = 0, 1, ..., duplicates dropped."""
    order, seen, k = [], set(), 0
    while len(order) < n:
        r, f, x = 0.0, 0.5, k
        while x:
            r += f * (x & 1)
            x >>= 1
            f *= 0.5
        i = int(r * n)
        if i not in seen:
            seen.add(i)
            order.append(i)
        k += 1
    return np.asarray(order)


def obb_fixed_scores(yaws: int, depths: int) -> np.ndarray:
    """(yaws * depths,) scores of the expert's candidates (index yaw * depths + depth) for the fixed
    order (module docstring): higher first, distinct, in (0, 1]."""
    position = np.empty(yaws * depths)
    for rank, yaw in enumerate(van_der_corput_order(yaws)):
        for d in range(depths):
            position[yaw * depths + d] = rank * depths + d
    return 1.0 - position / (yaws * depths)


def make_method(name: str, model_dir=None, ranker_dir=None, planner: str = DEFAULT_PLANNER, step: int | None = None,
                object_margin: float | None = None, samples: int | None = None, min_separation: float = 0.0):
    """(tag, predict, identity) for `--model`: predict(gripper, obj, cloud, k, key) -> (poses, scores,
    collides); identity (a JSON dict: the model's workdir, step and planner) goes into the cache
    metadata, so a retrained model never reuses an older model's predictions. `step`: the model
    workdir's checkpoint (default: its latest). `object_margin`: the model methods' object filter
    (m, `gxjax.sample`'s object_margin; None: off), named in the identity when on. `samples`: the
    model methods' diffusion samples per pair, of which the top k are kept (None: k, the plain
    protocol); named in the identity when given. `min_separation`: `gxjax.sample`'s (m; 0, the
    default here, is the plain top-k of the earlier tables), named in the identity when > 0."""
    if name == "antipodal":
        def predict(gripper, obj, cloud, k, key):
            cands = mjx_label.sample_candidates(gripper, obj, k, key)
            rng = np.random.default_rng(_key_ints(key))
            return np.asarray(cands.poses, np.float64), rng.random(len(cands.poses)), cands.collides
        return "antipodal", predict, {}

    if name == "obb" and ranker_dir is None:
        import jax.numpy as jnp

        from gxjax._src import experts

        depths = len(experts.DEFAULT_DEPTHS)
        fixed = obb_fixed_scores(OBB_YAWS, depths)

        def predict(gripper, obj, cloud, k, key):
            poses, valid = experts.obb_candidates(jnp.asarray(cloud, jnp.float32),
                                                  jnp.asarray(gripper.descriptor, jnp.float32), yaws=OBB_YAWS)
            poses, valid = np.asarray(poses, np.float64), np.asarray(valid)
            idx = np.flatnonzero(valid)
            idx = idx[np.argsort(-fixed[idx], kind="stable")][:k]
            return poses[idx], fixed[idx], None
        return "obb", predict, {"obb_yaws": OBB_YAWS}

    import gxjax

    model = gxjax.load(ranker_dir, None) if name == "obb" else gxjax.load(model_dir, step)
    planner = "obb" if name == "obb" else planner

    def predict(gripper, obj, cloud, k, key):
        g = gxjax.sample(model, cloud, gripper, key, num_grasps=k if samples is None else samples, topk=k,
                         planner=planner, min_separation=min_separation, **object_filter_kwargs(object_margin))
        return np.asarray(g.poses, np.float64), np.asarray(g.scores, np.float64), None
    return ("obb-ranked" if name == "obb" else f"model-{planner}"), predict, model_identity(
        model, planner, object_margin, samples, min_separation)


def model_identity(model, planner: str, object_margin: float | None = None, samples: int | None = None,
                   min_separation: float = 0.0) -> dict:
    """The cache identity of a model method (`make_method`): the model's workdir, step and planner
    (and for an exported model the hash of its parameters), and each sampling option only when used,
    so that caches from before an option existed stay valid."""
    from gxjax._src import antipodal
    from gxjax._src.sample import ANTIPODAL_PLANNERS, ANTIPODAL_SHARES, SELECTION, export_digest

    identity = {"model": model.source, "step": model.step, "planner": planner}
    digest = export_digest(model.source)
    if digest is not None:
        # an export folder is overwritten by the next `experiments.ship`, whose step may repeat (the
        # thirteenth session's model is step 3000 of a run, as any model could be): its bytes name it
        identity["export"] = digest
    else:
        # a workdir removed and trained again at the same path repeats its (source, step) too, maybe
        # with another config (seventeenth session: a run redone with the right noise schedule reused
        # the first one's predictions): its parameters and network config name it
        identity["content"] = _content_hash(model)
    if planner in ANTIPODAL_PLANNERS:
        # the expert's candidates for a key changed with its draw (version) and its shares per family
        identity["antipodal"] = {"version": antipodal.CANDIDATES_VERSION, "shares": list(ANTIPODAL_SHARES)}
    if object_margin is not None:
        identity["object_margin"] = float(object_margin)
    if samples is not None:
        identity["samples"] = int(samples)
    if min_separation > 0:
        identity["min_separation"] = float(min_separation)
        if SELECTION != "spread":
            # the top-k rule (`gxjax.sample`'s selection); the spread's caches, from before the rule
            # had a name, stay valid
            identity["selection"] = SELECTION
    if model.config.recentre_gripper:
        # the box frame changes the grasps of one (source, step): an export of a base-frame run with
        # it switched on (`ship --recentre-gripper`) must not reuse that run's caches; only named when
        # on, so the caches of earlier (base-frame) models stay valid
        identity["recentre_gripper"] = True
    if model.config.max_box_depth is not None:
        # moves the grasps of a deeper hand; set in model.json, which the export digest (the
        # parameters' bytes) does not cover
        identity["max_box_depth"] = model.config.max_box_depth
    return identity


def _content_hash(model) -> str:
    """16 hex digits of sha256 over a model's parameter leaves (bytes, in tree order) and its config."""
    import dataclasses

    import jax

    config = dataclasses.asdict(model.config)
    if config.get("max_box_depth") is None:  # a field added later: the hashes from before it stay valid
        config.pop("max_box_depth", None)
    digest = hashlib.sha256(json.dumps(config, sort_keys=True, default=str).encode())
    for leaf in jax.tree_util.tree_leaves(model.params):
        digest.update(np.ascontiguousarray(np.asarray(leaf)).tobytes())
    return digest.hexdigest()[:16]


def object_filter_kwargs(object_margin: float | None) -> dict:
    """`gxjax.sample` keywords for an object filter margin (m), or the filter off for None."""
    return {"object_collision": False} if object_margin is None else {"object_margin": float(object_margin)}


def sampling_note(identity: dict) -> str:
    """How a model method sampled, for a table's header ("" for the baselines without a model):
    e.g. "; the top of 400 diffusion samples, object filter 1 mm"."""
    if "model" not in identity:
        return ""
    samples = identity.get("samples")
    parts = [] if samples is None else [f"the top of {samples} diffusion samples"]
    margin = identity.get("object_margin")
    parts.append("no object filter" if margin is None else f"object filter {1000 * margin:g} mm")
    separation = identity.get("min_separation")
    if separation is not None:
        rule = identity.get("selection", "spread")
        parts.append(f"kept grasps {1000 * separation:g} mm apart" if rule == "spread"
                     else f"kept grasps chosen for {rule} within {1000 * separation:g} mm")
    return "; " + ", ".join(parts)


def oracle_predictions(gt_positives) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A perfect method for sanity checks: the GT positives themselves, scored in input order
    (1, 1 - 1/Q, ...), all successful by construction (they are the simulator's own positives).
    Returns (poses (Q, 4, 4), scores (Q,), success (Q,)); `pair_metrics` of them gives AUC 1."""
    gt = np.asarray(gt_positives, np.float64).reshape(-1, 4, 4)
    q = len(gt)
    return gt.copy(), 1.0 - np.arange(q) / max(q, 1), np.ones(q, bool)


# ----------------------------------------------------------------------------------------------
# Predictions, labelled and cached


def _write_npz(path: Path, **arrays) -> None:
    """Atomic: a killed run leaves the old file or none, never half of one."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **arrays)
        os.chmod(tmp, 0o644)  # mkstemp makes it owner-only; caches are plain readable outputs
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _read_cache(path: Path, meta: dict):
    """(poses, scores, success) of the cache at `path`, or None when it is missing, unreadable
    (a killed or corrupted write: redone, like a corrupted shard) or made with other settings."""
    arrays = _read_arrays(path, meta)
    return None if arrays is None else (arrays["poses"], arrays["scores"], arrays["success"])


def _read_arrays(path: Path, meta: dict) -> dict | None:
    """Every array of the cache at `path` but its meta, or None (as `_read_cache`)."""
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            if json.loads(str(z["meta"])) != meta:
                return None
            arrays = {name: z[name] for name in z.files if name != "meta"}
            if not {"poses", "scores", "success"} <= set(arrays):
                return None
            return arrays
    except Exception:  # noqa: BLE001 - zipfile, EOF, missing-member and JSON errors alike
        return None


def labelled_predictions(path: Path, meta: dict, predict, gripper, obj, cloud, k, key, backend, threads=None,
                         siblings=()):
    """The cached predictions of one pair at `path` if its meta matches, else those of a sibling tag's
    cache (`siblings`: (tag, path) pairs) whose meta matches but for "method", copied to `path`, else
    predict, label, write. Returns (poses, scores, success, reused)."""
    cached = _read_cache(path, meta)
    if cached is not None:
        return (*cached, True)
    for tag, sibling in siblings:
        arrays = _read_arrays(sibling, {**meta, "method": tag})
        if arrays is not None:
            _write_npz(path, **{**arrays, "meta": np.asarray(json.dumps(meta, sort_keys=True))})
            return arrays["poses"], arrays["scores"], arrays["success"], True
    poses, scores, collides = predict(gripper, obj, cloud, k, key)
    poses = np.asarray(poses, np.float64).reshape(-1, 4, 4)
    scores = np.asarray(scores, np.float64).reshape(len(poses))
    if len(poses):
        label = mjx_label.label_batch(gripper, [obj], [poses], backend,
                                      collides=None if collides is None else [collides], threads=threads)[0]
        success, initial = np.asarray(label.success, bool), np.asarray(label.initial_collision, bool)
    else:
        success, initial = np.zeros(0, bool), np.zeros(0, bool)
    _write_npz(path, poses=poses, scores=scores, success=success, initial_collision=initial,
               meta=np.asarray(json.dumps(meta, sort_keys=True)))
    return poses, scores, success, False


# ----------------------------------------------------------------------------------------------
# Metrics and reports


def pair_metrics(poses, scores, success, gt_positives, symmetric: bool) -> tuple[dict, dict]:
    """Metrics of one pair (module docstring) and its precision-coverage curve."""
    poses = np.asarray(poses, np.float64).reshape(-1, 4, 4)
    gt = np.asarray(gt_positives, np.float64).reshape(-1, 4, 4)
    success = np.asarray(success, bool)
    pc = metrics.precision_coverage(poses, scores, success, gt, radius=COVERAGE_RADIUS, symmetric=symmetric)
    trans, rot = metrics.nearest_errors(poses, gt, symmetric=symmetric)
    k = len(poses)

    def median(x):
        x = x[~np.isnan(x)]
        return float(np.median(x)) if len(x) else math.nan

    row = {
        "auc": pc["auc"],
        "top10": metrics.topk_success(scores, success, 10) if k else math.nan,
        "top100": metrics.topk_success(scores, success, 100) if k else math.nan,
        "trans_err": median(trans),
        "rot_err": median(rot),
        "recall_1cm": metrics.recall(poses, gt, radius=RECALL_RADIUS, symmetric=symmetric),
        "success_rate": float(success.mean()) if k else math.nan,
        "score_auroc": metrics.score_auroc(scores, success) if k else math.nan,
        "auc_outcome_ranked": metrics.precision_coverage(
            poses, metrics.outcome_first_scores(scores, success), success, gt, radius=COVERAGE_RADIUS,
            symmetric=symmetric)["auc"],
        "predictions": k,
        "positives": len(gt),
    }
    return row, {"precision": pc["precision"], "coverage": pc["coverage"], "order": pc["order"]}


def json_safe(x):
    """`x` with NaN as None (JSON null), numpy scalars as Python numbers and tuples as lists."""
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return None if math.isnan(float(x)) else float(x)
    if isinstance(x, np.integer):
        return int(x)
    return x


def plot_precision_coverage(path: Path, family: str, curves: list[tuple[str, dict]], mauc: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 4))
    for label, c in curves:
        if len(c["coverage"]) and not np.all(np.isnan(c["coverage"])):
            ax.plot(np.concatenate([[0.0], c["coverage"]]), np.concatenate([c["precision"][:1], c["precision"]]),
                    lw=1, alpha=0.7, label=label)
    ax.set(xlim=(0, 1), ylim=(0, 1.02), xlabel="coverage (2 cm)", ylabel="precision",
           title=f"{family}: mAUC {mauc:.3f}")
    if len(curves) <= 10 and ax.get_legend_handles_labels()[0]:  # pairs without predictions draw no line
        ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_gallery(path: Path, gripper, panels: list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]) -> None:
    """panels: (object name, cloud (P, 3), top poses (<=5, 4, 4), their success (<=5,))."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # the approach axis is drawn up to the open box's centre depth: where the fingers close
    length = float(abs(np.asarray(gripper.descriptor)[5])) or 0.1
    n = max(1, len(panels))
    fig = plt.figure(figsize=(3.2 * n, 3.4))
    for i, (name, cloud, poses, success) in enumerate(panels):
        ax = fig.add_subplot(1, n, i + 1, projection="3d")
        ax.scatter(cloud[:, 0], cloud[:, 1], cloud[:, 2], s=1, c="0.6", depthshade=False)
        for T, ok in zip(poses, success):
            a, b = T[:3, 3], T[:3, 3] + length * T[:3, 2]
            ax.plot(*zip(a, b), c="tab:green" if ok else "tab:red", lw=2)
            ax.scatter(*a, c="k", s=8)
        pts = np.concatenate([cloud, poses[:, :3, 3]]) if len(poses) else cloud
        centre, half = pts.mean(0), 0.5 * float(np.max(np.ptp(pts, 0))) + 1e-3
        ax.set(xlim=(centre[0] - half, centre[0] + half), ylim=(centre[1] - half, centre[1] + half),
               zlim=(centre[2] - half, centre[2] + half))
        ax.set_title(name, fontsize=7)
        ax.tick_params(labelsize=5)
    fig.suptitle(f"{gripper.name} ({gripper.family}): top-{TOP_GALLERY}", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def evaluate(out, grippers, objects, predict, tag: str, gt_grasps: int, pred_grasps: int, seed: int = 0,
             backend: str = "c", threads=None, progress: bool = False, config: dict | None = None,
             identity: dict | None = None, plots: bool = True, view: str = "full",
             sample_seed: int | None = None, adopt=()) -> dict:
    """The whole harness (module docstring); returns the <tag>.json record (plus "timing": seconds
    for the ground truth and the predictions, and how many prediction caches were reused, adopted
    ones included). adopt: sibling tags (as `tag`, before the view and seed suffixes) whose caches
    this method takes where their metadata matches but for the tag (module docstring).
    plots=False skips the <tag>_pc_*.png and <tag>_gallery_*.png figures (a caller that draws its
    own, as experiments.zero_shot can). view: the cloud the methods see (`view_cloud`); any view
    but "full" writes its outputs and caches as "<tag>_<view>" (one --out holds both, one ground
    truth). sample_seed: the predictions' key seed (module docstring, "Keys"; None or `seed`: the
    default), outputs and caches as "<tag>_sample<S>"."""
    out = Path(out)
    clouds = [view_cloud(obj, view, seed, oi)[0] for oi, obj in enumerate(objects)]
    seed_suffix = sample_suffix(seed, [sample_seed])
    suffix = ("" if view == "full" else f"_{view}") + seed_suffix
    siblings = [f"{a}{suffix}" for a in adopt if a != tag]
    if view != "full":
        identity = {**(identity or {}), "view": view}
    if seed_suffix:
        identity = {**(identity or {}), "sample_seed": int(sample_seed)}
    else:
        sample_seed = seed
    tag += suffix
    t0 = time.perf_counter()
    positives = ground_truth(out / "ground_truth", grippers, objects, gt_grasps, seed, backend, threads, progress)
    t_gt = time.perf_counter() - t0
    protocol_version = mjx_label.PROTOCOL_VERSION
    rows, curves, galleries = [], {}, {}
    reused = 0
    t1 = time.perf_counter()
    for gi, g in enumerate(grippers):
        hand = hand_identity(g)  # a folder hand's digest: its meshes hashed once, not once per object
        for oi, obj in enumerate(objects):
            cloud = clouds[oi]
            meta = {"format": PREDICTION_FORMAT, "method": tag, "seed": int(seed), "k": int(pred_grasps),
                    "backend": backend, "protocol_version": protocol_version, "gripper": g.name,
                    "gripper_index": gi, "object": obj.name, "object_hash": obj.hash, "object_index": oi,
                    **hand, **(identity or {})}
            name = f"g{gi:04d}_{g.name}_o{oi:05d}.npz"
            path = out / "predictions" / tag / name
            poses, scores, success, hit = labelled_predictions(
                path, meta, predict, g, obj, cloud, pred_grasps, _pair_key(sample_seed, gi, oi), backend, threads,
                siblings=[(t, out / "predictions" / t / name) for t in siblings])
            reused += hit
            row, curve = pair_metrics(poses, scores, success, positives.get((gi, oi), np.zeros((0, 4, 4))),
                                      is_symmetric(g))
            rows.append({"gripper": g.name, "family": g.family, "object": obj.name, **row})
            curves.setdefault(g.family, []).append((f"{g.name} / {obj.name}", curve))
            top = curve["order"][:TOP_GALLERY]
            galleries.setdefault(gi, []).append((obj.name, cloud, np.asarray(poses)[top], np.asarray(success)[top]))
    t_pred = time.perf_counter() - t1

    numeric = [{k: v for k, v in r.items() if k != "object"} for r in rows]
    per_gripper, gripper_md = metrics.summarize([{k: v for k, v in r.items() if k != "family"} for r in numeric],
                                                key="gripper")
    categories, category_md = metrics.summarize([{k: v for k, v in r.items() if k != "gripper"} for r in numeric],
                                                key="family")
    mauc = metrics.mean_auc(r["auc"] for r in rows)
    record = {
        "config": {"method": tag, "grippers": [g.name for g in grippers], "objects": [o.name for o in objects],
                   "gt_grasps": int(gt_grasps), "pred_grasps": int(pred_grasps), "seed": int(seed),
                   "sample_seed": int(sample_seed),
                   "backend": backend, "protocol_version": protocol_version, "view": view,
                   "view_points": [len(c) for c in clouds], **(config or {})},
        "mAUC": mauc,
        "pairs": rows,
        "per_gripper": per_gripper,
        "categories": categories,
        "timing": {"ground_truth_seconds": t_gt, "predictions_seconds": t_pred, "predictions_reused": reused,
                   "pairs": len(rows)},
    }
    (out / f"{tag}.json").write_text(json.dumps(json_safe(record), indent=1) + "\n")
    (out / f"{tag}.md").write_text(
        f"# {tag}: mAUC {mauc:.3f}\n\n{len(grippers)} grippers x {len(objects)} held-out objects, "
        f"{gt_grasps} GT candidates and {pred_grasps} predictions per pair{sampling_note(identity or {})}, "
        f"{'full clouds' if view == 'full' else f'{view} views ({int(np.mean([len(c) for c in clouds]))} points on average)'}, "
        f"seed {seed}, backend {backend}.\n\n"
        f"## Per gripper\n\n{gripper_md}\n## Per category\n\n{category_md}")
    if plots:
        for family, cs in curves.items():
            plot_precision_coverage(out / f"{tag}_pc_{family}.png", family, cs, categories[family]["auc"])
        for gi, panels in galleries.items():
            plot_gallery(out / f"{tag}_gallery_{grippers[gi].name}.png", grippers[gi], panels)
    return record


# ----------------------------------------------------------------------------------------------
# CLI


def add_object_filter_arguments(p: argparse.ArgumentParser) -> None:
    """--object-margin / --no-object-filter: the model methods' object filter (`gxjax.sample`)."""
    p.add_argument("--object-margin", type=float, default=OBJECT_MARGIN,
                   help=f"the object filter's tolerated penetration, m (default {OBJECT_MARGIN})")
    p.add_argument("--no-object-filter", action="store_true", help="the plain mixture of experts (no object filter)")


def add_min_separation_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--min-separation", type=float, default=MIN_SEPARATION,
                   help=f"m between the kept grasps' base origins where the candidates allow (gxjax.sample's "
                        f"default {MIN_SEPARATION}); 0: the plain top-k by score")


def check_min_separation(p: argparse.ArgumentParser, value: float) -> None:
    """`p.error` for a --min-separation value `gxjax.sample` would refuse (its own check)."""
    try:
        check_separation(value)
    except ValueError as e:
        p.error(f"--min-separation: {e}")


def sample_suffix(seed: int, sample_seeds) -> str:
    """"" when the predictions are drawn at `seed` (`sample_seeds` is [seed] or [None]), else
    "_sample<S1>[-<S2>...]": the name suffix of outputs and caches drawn at other sample seeds."""
    seeds = [seed if s is None else int(s) for s in sample_seeds]
    return "" if seeds == [int(seed)] else "_sample" + "-".join(map(str, seeds))


def add_sample_seed_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sample-seed", type=int, default=None,
                   help="the predictions' key seed, on the same clouds and ground truth (default: --seed); "
                        "outputs tagged <tag>_sample<S>")


def add_pred_samples_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--pred-samples", type=int, default=None,
                   help=f"diffusion samples per pair, of which the top --pred-grasps are kept (default: "
                        f"{SAMPLES_PER_KEPT} x --pred-grasps; the paper samples 2000): room for the object "
                        "filter to refill the top-k")


def check_pred_samples(p: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Resolves the --pred-samples default and refuses fewer samples than grasps kept."""
    if args.pred_samples is None:  # gxjax.sample's own ratio of samples to kept grasps
        args.pred_samples = SAMPLES_PER_KEPT * args.pred_grasps
    if args.pred_samples < args.pred_grasps:
        p.error(f"--pred-samples ({args.pred_samples}) must be >= --pred-grasps ({args.pred_grasps})")


def object_margin_of(p: argparse.ArgumentParser, args: argparse.Namespace) -> float | None:
    """The `make_method` object_margin the arguments ask for (None: off); refuses a negative margin."""
    if not args.object_margin >= 0:
        p.error("--object-margin must be >= 0 m")
    return None if args.no_object_filter else args.object_margin


def add_test_set_arguments(p: argparse.ArgumentParser, grippers_flag: str = "--grippers") -> None:
    """The test-set and labelling flags of every command built on this harness (evaluate,
    zero_shot, ablate): test grippers, held-out objects, GT / prediction counts, backend, threads."""
    p.add_argument(grippers_flag, default="procedural:25:5",
                   help="procedural:OFFSET:N, procedural names (revolute_3f_0026) and/or real gripper names, "
                   "comma separated")
    p.add_argument("--objects", type=int, default=10, help="the first M held-out objects of --object-source (default 10)")
    p.add_argument("--object-source", default="procedural", choices=mjx_label.object_sources(),
                   help="where the held-out objects come from (default procedural; a new source needs its own --out)")
    p.add_argument("--gt-grasps", type=int, default=200, help="GT candidates per pair (default 200)")
    p.add_argument("--pred-grasps", type=int, default=100, help="predictions per pair (default 100)")
    p.add_argument("--backend", choices=("auto", "mjx", "c"), default="auto")
    p.add_argument("--threads", type=int, default=None, help="C rollout threads (default: all cores)")
    p.add_argument("--view", choices=VIEWS, default="full",
                   help="the cloud the methods see: the full surface samples or one camera view per object "
                        "(outputs tagged _camera; the ground truth is the same)")


def check_test_set_arguments(p: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """`p.error` unless the counts of `add_test_set_arguments` are positive."""
    for name in ("objects", "gt_grasps", "pred_grasps"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1")


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m experiments.evaluate", description=__doc__.split("\n")[0])
    p.add_argument("--model", required=True, help="a training workdir, or the baseline obb or antipodal")
    p.add_argument("--planner", choices=PLANNERS, default=DEFAULT_PLANNER,
                   help=f"with a model (default {DEFAULT_PLANNER}, gxjax.sample's)")
    p.add_argument("--ranker", default=None, help="with --model obb: a workdir whose discriminator ranks the boxes")
    add_object_filter_arguments(p)
    add_min_separation_argument(p)
    add_pred_samples_argument(p)
    add_test_set_arguments(p)
    p.add_argument("--out", required=True)
    p.add_argument("--seed", type=int, default=0)
    add_sample_seed_argument(p)
    p.add_argument("--tag", default=None, help="name of the outputs (default from the method)")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    check_test_set_arguments(p, args)
    if args.ranker is not None and args.model != "obb":
        p.error("--ranker goes with --model obb")
    args.object_margin = object_margin_of(p, args)
    check_min_separation(p, args.min_separation)
    check_pred_samples(p, args)
    return args


def main(argv=None) -> dict:
    args = parse_args(argv)
    from mjx_label._src.protocol import resolve_backend

    backend = resolve_backend(args.backend)
    grippers = parse_grippers(args.grippers)
    objects = test_objects(args.objects, args.object_source)
    name = args.model if args.model in ("obb", "antipodal") else "model"
    tag, predict, identity = make_method(name, model_dir=args.model, ranker_dir=args.ranker, planner=args.planner,
                                         object_margin=args.object_margin, samples=args.pred_samples,
                                         min_separation=args.min_separation)
    tag = args.tag or tag
    record = evaluate(args.out, grippers, objects, predict, tag, args.gt_grasps, args.pred_grasps, args.seed,
                      backend, args.threads, progress=not args.no_progress, config={"cli": vars(args), **identity},
                      identity=identity, view=args.view, sample_seed=args.sample_seed)
    print(Path(args.out, f"{record['config']['method']}.md").read_text())
    return record


if __name__ == "__main__":
    main()
