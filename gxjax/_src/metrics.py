"""Evaluation metrics: precision-coverage AUC, top-k success, errors to the nearest positive, recall.

Pure numpy; evaluation runs on the host after simulation has labelled the predictions, so nothing
here needs JAX or MuJoCo. Conventions (shared/DESIGN.md, "Frames and units"): a grasp is the 4x4
pose `T_obj_grasp` of the gripper base frame (origin at the flange, +Z approaches, +X closes) in
metres; angles are radians. Predictions and ground truth must be in the same frame.

Ranking rule shared by every ranked metric: predictions are sorted by descending score, ties broken
stably by input order (the earlier prediction ranks first); NaN scores rank last. Distances are
compared inclusively (`<= radius`, `<= max_angle`).

Definitions (shared/REFERENCE.md, "Evaluation"):

- precision(k): simulated success rate of the k best-scored predictions.
- coverage(k): share of ground-truth positives whose base-frame origin lies within `radius`
  (2 cm) of the base-frame origin of at least one of the k best-scored predictions, successful or
  not. Translation only, by default, as REFERENCE.md defines it; the optional `max_angle` also
  requires the same prediction to be within that geodesic rotation angle.
- AUC: trapezoid area under precision (y) over coverage (x), the curve starting at
  (0, precision(1)). It is not normalised by the final coverage: a method that covers half the
  positives at precision 1 scores 0.5, so the area rewards both precision and coverage.
- mAUC: mean of the per-(object, gripper) AUCs, pairs without ground-truth positives left out.
- Ranking diagnostics (ours, not the paper's): the AUROC of a method's scores over its own
  predictions' outcomes, and the AUC those predictions would reach ranked successes first. Their
  gap to the AUC says how much is the ranker's and how much the proposals'.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable, Mapping, Sequence

import numpy as np

# Paper categories (Tables 1 and A1), in the order the tables show them; data.FAMILIES adds "other".
CATEGORIES = ("parallel_2f", "revolute_2f", "revolute_3f")

# 180 degrees about the grasp's own Z (right-multiplied: the gripper's own axis, not the object's).
_FLIP_Z = np.diag([-1.0, -1.0, 1.0])

# Cap on the elements of one (chunk, Q, 3) difference array, so 2K x 10K pairs stay near 100 MB.
_CHUNK_ELEMENTS = 4_000_000


def _poses(x, name: str) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 3 or x.shape[1:] != (4, 4):
        raise ValueError(f"{name} must have shape (N, 4, 4), got {x.shape}")
    return x


def rank(pred_scores) -> np.ndarray:
    """Ranking of predictions by score.

    Args:
      pred_scores: (K,) scores, higher is better.

    Returns:
      (K,) int indices into the predictions, best first; ties keep input order (stable sort), NaN
      scores come last.
    """
    s = np.asarray(pred_scores, dtype=np.float64)
    if s.ndim != 1:
        raise ValueError(f"pred_scores must have shape (K,), got {s.shape}")
    # Negate so a stable ascending sort gives descending scores with ties in input order;
    # numpy sorts NaN (and so -NaN) to the end.
    return np.argsort(-s, kind="stable")


def geodesic_angle(R1, R2) -> np.ndarray:
    """Geodesic distance on SO(3), the angle of `R1^T R2` (numpy twin of `se3.geodesic_angle`).

    Args:
      R1, R2: (..., 3, 3) rotation matrices (broadcast against each other).

    Returns:
      (...) angles in radians, in [0, pi]. atan2 of the sine (skew part) and cosine (trace) is
      accurate at every angle, where arccos of the trace loses about sqrt(eps) near 0 and pi.
    """
    D = np.swapaxes(np.asarray(R1, np.float64), -1, -2) @ np.asarray(R2, np.float64)
    cos = 0.5 * (np.trace(D, axis1=-2, axis2=-1) - 1.0)
    skew = np.stack([D[..., 2, 1] - D[..., 1, 2], D[..., 0, 2] - D[..., 2, 0], D[..., 1, 0] - D[..., 0, 1]],
                    axis=-1)
    sin = 0.5 * np.linalg.norm(skew, axis=-1)
    return np.arctan2(sin, cos)


def rotation_error(R_pred, R_gt, symmetric: bool = False) -> np.ndarray:
    """Geodesic rotation error, optionally modulo the 180-degree turn about the grasp's own Z.

    Args:
      R_pred, R_gt: (..., 3, 3) rotation matrices (broadcast against each other).
      symmetric: True for two-finger grippers symmetric about their approach axis: a grasp and its
        turn `R_gt @ Rz(pi)` are the same grasp (shared/DESIGN.md), so the error is the smaller
        angle to either.

    Returns:
      (...) angles in radians, in [0, pi] (a symmetric error can still reach pi, e.g. for a half
      turn about X).
    """
    err = geodesic_angle(R_pred, R_gt)
    if symmetric:
        err = np.minimum(err, geodesic_angle(R_pred, np.asarray(R_gt, np.float64) @ _FLIP_Z))
    return err


def _close_pairs(pred: np.ndarray, gt: np.ndarray, radius: float, symmetric: bool,
                 max_angle: float | None) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j) with prediction i within `radius` m of positive j (and `max_angle` rad).

    Chunked over predictions so the (chunk, Q, 3) differences stay bounded; differences rather than
    the |a|^2 + |b|^2 - 2ab expansion, which cancels badly at centimetre distances from the origin.
    Rotation is checked only on the (few) pairs that pass the translation test.
    """
    K, Q = len(pred), len(gt)
    if K == 0 or Q == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    tp, tg = pred[:, :3, 3], gt[:, :3, 3]
    chunk = max(1, _CHUNK_ELEMENTS // (3 * Q))
    rows, cols = [], []
    for start in range(0, K, chunk):
        d = np.linalg.norm(tp[start:start + chunk, None, :] - tg[None, :, :], axis=-1)
        i, j = np.nonzero(d <= radius)
        rows.append(i + start)
        cols.append(j)
    i, j = np.concatenate(rows), np.concatenate(cols)
    if max_angle is not None and len(i):
        keep = rotation_error(pred[i, :3, :3], gt[j, :3, :3], symmetric) <= max_angle
        i, j = i[keep], j[keep]
    return i, j


def precision_coverage(pred_poses, pred_scores, pred_success, gt_positives, radius: float = 0.02,
                       symmetric: bool = False, max_angle: float | None = None) -> dict:
    """Precision-coverage curve of score-ranked predictions and the area under it.

    Args:
      pred_poses: (K, 4, 4) predicted grasps `T_obj_grasp`, metres.
      pred_scores: (K,) discriminator scores, higher is better (see the module's ranking rule).
      pred_success: (K,) bool, the simulated outcome of each prediction.
      gt_positives: (Q, 4, 4) ground-truth positive grasps in the same frame, metres.
      radius: coverage radius in metres between base-frame origins (REFERENCE.md: 2 cm).
      symmetric: treat a grasp and its 180-degree turn about its own Z as one; used only with
        `max_angle` (the REFERENCE.md coverage is translation only, so by default it has no effect).
      max_angle: None (REFERENCE.md's definition) or a rotation tolerance in radians that the
        covering prediction must also meet.

    Returns:
      dict with
        precision: (K,) float, precision[k-1] = (number of successes among the top k) / k.
        coverage: (K,) float, coverage[k-1] = (number of positives within `radius` of some top-k
          prediction) / Q. Every prediction counts, successful or not: REFERENCE.md and the paper
          define coverage by nearness to the top-k, and precision already charges the failures;
          counting only successes would make a failure near a positive cost twice.
        auc: float, trapezoid area of the points (0, precision[0]), (coverage[0], precision[0]),
          (coverage[1], precision[1]), ..., (coverage[K-1], precision[K-1]). Coverage never
          decreases with k, so the x values are monotone; steps where coverage is flat add nothing.
          In [0, 1]; 1 exactly (up to rounding) when every prediction succeeds and the
          predictions cover every positive; 0 when every prediction fails.
        order: (K,) int, the ranking used (indices into the predictions, best first).
        first_cover: (Q,) int, for each positive the 0-based rank of the first prediction covering
          it, K if none does.
      Edge cases: Q = 0 (no ground-truth positives): coverage is all NaN and auc is NaN, since
      coverage is undefined; `mean_auc` leaves such pairs out. K = 0 (no predictions) with Q > 0:
      empty curves and auc 0.0, so that producing no grasps scores as covering nothing rather than
      being skipped.
    """
    pred = _poses(pred_poses, "pred_poses")
    gt = _poses(gt_positives, "gt_positives")
    success = np.asarray(pred_success).astype(bool)
    K, Q = len(pred), len(gt)
    if success.shape != (K,) or np.shape(pred_scores) != (K,):
        raise ValueError(f"pred_scores {np.shape(pred_scores)} and pred_success {success.shape} must be ({K},)")
    order = rank(pred_scores)
    ks = np.arange(1, K + 1)
    precision = np.cumsum(success[order]) / ks if K else np.zeros(0)

    # Rank position of each prediction, then for each positive the best rank among its coverers.
    position = np.empty(K, np.int64)
    position[order] = np.arange(K)
    i, j = _close_pairs(pred, gt, radius, symmetric, max_angle)
    first_cover = np.full(Q, K, np.int64)
    np.minimum.at(first_cover, j, position[i])

    if Q == 0:
        return {"precision": precision, "coverage": np.full(K, np.nan), "auc": math.nan,
                "order": order, "first_cover": first_cover}
    if K == 0:
        return {"precision": precision, "coverage": np.zeros(0), "auc": 0.0, "order": order,
                "first_cover": first_cover}
    # Positives first covered at rank r join the coverage from cutoff k = r + 1 on.
    coverage = np.cumsum(np.bincount(first_cover, minlength=K + 1)[:K]) / Q
    x = np.concatenate([[0.0], coverage])
    y = np.concatenate([precision[:1], precision])
    auc = float(np.sum(np.diff(x) * 0.5 * (y[1:] + y[:-1])))
    return {"precision": precision, "coverage": coverage, "auc": auc, "order": order,
            "first_cover": first_cover}


def mean_auc(aucs: Iterable[float]) -> float:
    """mAUC: the mean of per-(object, gripper) AUCs, ignoring NaN entries.

    Args:
      aucs: per-pair AUCs from `precision_coverage`; NaN marks a pair without ground-truth
        positives, where coverage (and so the AUC) is undefined. Such pairs can't be scored for
        any method, so they are left out of the mean rather than counted as 0.

    Returns:
      The mean over the finite entries; NaN when there are none (or no entries at all).
    """
    a = np.asarray(list(aucs), dtype=np.float64)
    a = a[~np.isnan(a)]
    return float(a.mean()) if len(a) else math.nan


def _outcomes(pred_scores, pred_success) -> np.ndarray:
    """`pred_success` as a (K,) bool array, checked against the (K,) `pred_scores` it goes with."""
    success = np.asarray(pred_success).astype(bool)
    if success.shape != np.shape(pred_scores) or success.ndim != 1:
        raise ValueError(f"pred_scores {np.shape(pred_scores)} and pred_success {success.shape} must match, (K,)")
    return success


def score_auroc(pred_scores, pred_success) -> float:
    """How well the scores sort a method's own predictions: AUROC of scores against outcomes.

    The chance that a random successful prediction outscores a random failed one (ties count
    half), so 0.5 is a ranker that knows nothing and 1 one that puts every success first. It
    separates the ranker from the proposals: the AUC rewards both, this only the ordering.

    Args:
      pred_scores: (K,) scores, higher is better; NaN scores rank below every number.
      pred_success: (K,) bool outcomes.

    Returns:
      The AUROC in [0, 1]; NaN when the predictions are all successes, all failures, or none.
    """
    success = _outcomes(pred_scores, pred_success)
    n_pos, n_neg = int(success.sum()), int((~success).sum())
    if n_pos == 0 or n_neg == 0:
        return math.nan
    s = np.asarray(pred_scores, dtype=np.float64)
    # Mann-Whitney U from mid-ranks (1-based, ascending), so tied scores split their credit
    _, inverse, counts = np.unique(np.where(np.isnan(s), -np.inf, s), return_inverse=True, return_counts=True)
    ranks = (np.cumsum(counts) - (counts - 1) / 2)[inverse]
    return float((ranks[success].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def outcome_first_scores(pred_scores, pred_success) -> np.ndarray:
    """Scores that rank the successful predictions first, each group in its own score order.

    Ranking a method's predictions by these gives the AUC a perfect ranker would reach with the
    same proposals: the ceiling of what a better discriminator alone could add.

    Args:
      pred_scores: (K,) scores (the module's ranking rule).
      pred_success: (K,) bool outcomes.

    Returns:
      (K,) float64: outcome (1 or 0) plus a value in (0, 1] that falls with the rank by score.
    """
    success = _outcomes(pred_scores, pred_success)
    K = len(success)
    position = np.empty(K, np.int64)
    position[rank(pred_scores)] = np.arange(K)
    return success + (K - position) / (K + 1.0)


def topk_success(pred_scores, pred_success, k: int) -> float:
    """Top-k success: the simulated success rate of the k best-scored predictions.

    Args:
      pred_scores: (K,) scores (ranking rule in the module docstring).
      pred_success: (K,) bool outcomes.
      k: cutoff (the harness uses 10 and 100); with fewer than k predictions all K are used, so
        the rate stays a rate rather than being diluted by missing grasps.

    Returns:
      Successes among the top min(k, K) divided by min(k, K); NaN when K = 0.
    """
    success = _outcomes(pred_scores, pred_success)
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    top = rank(pred_scores)[:k]
    return float(success[top].mean()) if len(top) else math.nan


def nearest_errors(pred_poses, gt_positives, symmetric: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Errors of each prediction to its nearest ground-truth positive.

    Args:
      pred_poses: (K, 4, 4) predictions, metres.
      gt_positives: (Q, 4, 4) positives in the same frame, metres.
      symmetric: two-finger gripper symmetric about Z: the rotation error is the smaller of the
        errors to the positive and to its 180-degree turn about its own Z.

    Returns:
      translation: (K,) metres, distance between the base-frame origins of the prediction and of
        the positive nearest to it by translation (ties: the first such positive).
      rotation: (K,) radians, geodesic angle between the prediction and that same positive (the
        nearest by translation, not the one nearest in rotation, so both errors describe one match).
      Both are all NaN when Q = 0; empty when K = 0.
    """
    pred = _poses(pred_poses, "pred_poses")
    gt = _poses(gt_positives, "gt_positives")
    K, Q = len(pred), len(gt)
    if Q == 0:
        return np.full(K, np.nan), np.full(K, np.nan)
    if K == 0:
        return np.zeros(0), np.zeros(0)
    chunk = max(1, _CHUNK_ELEMENTS // (3 * Q))
    trans = np.empty(K)
    nearest = np.empty(K, np.int64)
    for start in range(0, K, chunk):
        d = np.linalg.norm(pred[start:start + chunk, None, :3, 3] - gt[None, :, :3, 3], axis=-1)
        nearest[start:start + chunk] = d.argmin(1)
        trans[start:start + chunk] = d[np.arange(len(d)), nearest[start:start + chunk]]
    rot = rotation_error(pred[:, :3, :3], gt[nearest, :3, :3], symmetric)
    return trans, rot


def recall(pred_poses, gt_positives, radius: float = 0.01, symmetric: bool = False,
           max_angle: float | None = None) -> float:
    """Recall: share of ground-truth positives with a prediction within `radius` (and `max_angle`).

    Args:
      pred_poses: (K, 4, 4) predictions, metres (all of them; recall ignores scores and outcomes).
      gt_positives: (Q, 4, 4) positives, metres.
      radius: metres between base-frame origins (REFERENCE.md: 1 cm).
      symmetric: with `max_angle`, the rotation test is modulo the 180-degree turn about Z.
      max_angle: None (translation only, REFERENCE.md's definition) or radians; when given, one and
        the same prediction must meet both tolerances.

    Returns:
      (number of positives matched) / Q; NaN when Q = 0, 0.0 when K = 0 and Q > 0.
    """
    pred = _poses(pred_poses, "pred_poses")
    gt = _poses(gt_positives, "gt_positives")
    if len(gt) == 0:
        return math.nan
    _, j = _close_pairs(pred, gt, radius, symmetric, max_angle)
    return float(len(np.unique(j)) / len(gt))


def _is_number(v) -> bool:
    return isinstance(v, (numbers.Real, np.number)) and not isinstance(v, (bool, np.bool_))


def summarize(rows: Sequence[Mapping], key: str = "family") -> tuple[dict, str]:
    """Per-category means of per-pair metrics, laid out like the paper's Tables 1 and A1.

    Args:
      rows: one dict per (object, gripper) pair, holding `key` (the category: parallel_2f,
        revolute_2f, revolute_3f, or another label) and numeric metrics (e.g. auc, top10, recall).
        Non-numeric and boolean values are ignored; a metric may be missing from some rows.
      key: the dict key of the category.

    Returns:
      means: {category: {metric: mean, ..., "n": number of rows}} for the three paper categories
        that occur (in the paper's order), then any other categories (sorted), then "all". Each
        mean ignores NaN values and rows lacking the metric (so "auc" is the mAUC of that
        category); NaN when nothing is left. "all" is the mean over all pairs, not the mean of the
        category means, as the paper's "all" column averages test objects and grippers.
      table: Markdown table, one row per metric, one column per category plus "all", values to
        3 decimals, a final row "pairs" with the counts.
    """
    metrics: list[str] = []
    for row in rows:
        for name, value in row.items():
            if name != key and name not in metrics and _is_number(value):
                metrics.append(name)
    present = {str(row[key]) for row in rows}
    cats = [c for c in CATEGORIES if c in present] + sorted(present - set(CATEGORIES))

    def means_of(subset):
        out = {}
        for name in metrics:
            vals = np.array([float(r[name]) for r in subset if name in r and _is_number(r[name])])
            vals = vals[~np.isnan(vals)]
            out[name] = float(vals.mean()) if len(vals) else math.nan
        out["n"] = len(subset)
        return out

    means = {c: means_of([r for r in rows if str(r[key]) == c]) for c in cats}
    means["all"] = means_of(list(rows))
    cols = [*cats, "all"]
    lines = ["| metric | " + " | ".join(cols) + " |", "|---|" + "---:|" * len(cols)]
    for name in metrics:
        cells = ["nan" if math.isnan(means[c][name]) else f"{means[c][name]:.3f}" for c in cols]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines.append("| pairs | " + " | ".join(str(means[c]["n"]) for c in cols) + " |")
    return means, "\n".join(lines) + "\n"
