"""gxjax evaluation metrics on hand-computed cases: precision-coverage AUC, top-k success, errors to
the nearest positive, recall, the per-category summary."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gxjax._src.data import uniform_rotations
from gxjax._src.metrics import (
    geodesic_angle,
    mean_auc,
    nearest_errors,
    outcome_first_scores,
    precision_coverage,
    rank,
    recall,
    rotation_error,
    score_auroc,
    summarize,
    topk_success,
)


def rot(axis: str, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return {"x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
            "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


def pose(t, R=None) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = t
    if R is not None:
        T[:3, :3] = R
    return T


def random_poses(rng, n, scale=0.1) -> np.ndarray:
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = uniform_rotations(rng, n)
    T[:, :3, 3] = rng.uniform(-scale, scale, size=(n, 3))
    return T


# Three positives 10 cm apart on X; four predictions given out of rank order.
GT = np.stack([pose([0.0, 0, 0]), pose([0.1, 0, 0]), pose([0.2, 0, 0])])
PRED = np.stack([
    pose([0.11, 0, 0]),    # rank 3 (score 0.7), success, 1 cm from positive 1
    pose([0.5, 0, 0]),     # rank 2 (score 0.8), failure, far from everything
    pose([0.215, 0, 0]),   # rank 4 (score 0.6), failure, 1.5 cm from positive 2: covers it anyway
    pose([0.005, 0, 0]),   # rank 1 (score 0.9), success, 5 mm from positive 0
])
SCORES = np.array([0.7, 0.8, 0.6, 0.9])
SUCCESS = np.array([True, False, False, True])


def test_hand_case_precision_coverage_auc():
    out = precision_coverage(PRED, SCORES, SUCCESS, GT)
    np.testing.assert_array_equal(out["order"], [3, 1, 0, 2])
    # Top-k outcomes: S, F, S, F.
    np.testing.assert_allclose(out["precision"], [1, 1 / 2, 2 / 3, 2 / 4], atol=1e-12)
    # Covered: positive 0 at k=1, positive 1 at k=3, positive 2 (by a failure) at k=4.
    np.testing.assert_allclose(out["coverage"], [1 / 3, 1 / 3, 2 / 3, 1], atol=1e-12)
    np.testing.assert_array_equal(out["first_cover"], [0, 2, 3])
    # Points (0,1) (1/3,1) (1/3,1/2) (2/3,2/3) (1,1/2):
    # 1/3 * 1 + 0 + 1/3 * (1/2 + 2/3)/2 + 1/3 * (2/3 + 1/2)/2 = 12/36 + 7/36 + 7/36 = 13/18.
    assert out["auc"] == pytest.approx(13 / 18, abs=1e-12)


def test_radius_is_the_coverage_threshold():
    # At 1.2 cm the failure 1.5 cm from positive 2 no longer covers it: coverage tops out at 2/3.
    out = precision_coverage(PRED, SCORES, SUCCESS, GT, radius=0.012)
    np.testing.assert_allclose(out["coverage"], [1 / 3, 1 / 3, 2 / 3, 2 / 3], atol=1e-12)
    assert out["auc"] == pytest.approx(1 / 3 + 7 / 36, abs=1e-12)


def test_perfect_predictions_give_auc_one():
    rng = np.random.default_rng(0)
    gt = random_poses(rng, 7)
    extra = random_poses(rng, 5)
    extra[:, :3, 3] += 1.0  # about 1.7 m from every positive: covers nothing, but succeeds
    pred = np.concatenate([gt, extra])
    scores = np.concatenate([np.linspace(1.0, 0.9, 7), np.linspace(0.5, 0.1, 5)])
    out = precision_coverage(pred, scores, np.ones(12, bool), gt)
    np.testing.assert_allclose(out["precision"], 1.0)
    np.testing.assert_allclose(out["coverage"][6:], 1.0)
    np.testing.assert_allclose(out["coverage"][:7], np.arange(1, 8) / 7)
    assert abs(out["auc"] - 1.0) < 1e-9


def test_all_failures_give_auc_zero_even_with_full_coverage():
    rng = np.random.default_rng(1)
    gt = random_poses(rng, 6)
    out = precision_coverage(gt, rng.uniform(size=6), np.zeros(6, bool), gt)
    assert out["coverage"][-1] == 1.0
    np.testing.assert_array_equal(out["precision"], 0.0)
    assert out["auc"] == 0.0


def test_auc_is_not_normalised_by_final_coverage():
    # Precision 1 throughout but only 2 of 4 positives covered: the area is 0.5, not 1.
    gt = np.stack([pose([x, 0, 0]) for x in (0.0, 0.1, 0.2, 0.3)])
    out = precision_coverage(gt[:2], [0.9, 0.8], [True, True], gt)
    assert out["auc"] == pytest.approx(0.5, abs=1e-12)


def test_ties_broken_by_input_order_and_nan_last():
    np.testing.assert_array_equal(rank([0.5, 0.9, 0.5, np.nan, 0.9]), [1, 4, 0, 2, 3])
    # Equal scores: the failure given first ranks first.
    out = precision_coverage(np.stack([pose([0, 0, 0])] * 2), [0.5, 0.5], [False, True], GT[:1])
    np.testing.assert_allclose(out["precision"], [0.0, 0.5])


def test_edge_cases_no_positives_no_predictions():
    out = precision_coverage(PRED, SCORES, SUCCESS, np.zeros((0, 4, 4)))
    assert math.isnan(out["auc"])
    assert np.isnan(out["coverage"]).all() and out["coverage"].shape == (4,)
    np.testing.assert_allclose(out["precision"], [1, 1 / 2, 2 / 3, 2 / 4])
    out = precision_coverage(np.zeros((0, 4, 4)), np.zeros(0), np.zeros(0, bool), GT)
    assert out["auc"] == 0.0 and out["precision"].shape == (0,) and out["coverage"].shape == (0,)
    np.testing.assert_array_equal(out["first_cover"], [0, 0, 0])
    with pytest.raises(ValueError):
        precision_coverage(PRED, SCORES[:3], SUCCESS, GT)


def test_random_rankings_have_expected_precision_equal_to_base_rate():
    rng = np.random.default_rng(2)
    K, trials = 40, 3000
    success = rng.uniform(size=K) < 0.3
    base = success.mean()
    gt = random_poses(rng, 10)
    pred = random_poses(rng, K)
    curves = np.stack([precision_coverage(pred, rng.uniform(size=K), success, gt)["precision"]
                       for _ in range(trials)])
    # E[precision(k)] = base rate for every k (hypergeometric mean); the std of the k = 1 mean is
    # sqrt(p(1-p)/trials), about 0.008, so 0.04 is a 5-sigma band.
    np.testing.assert_allclose(curves.mean(0), base, atol=0.04)
    assert curves[:, -1] == pytest.approx(base)
    # A score that knows the outcome beats random ranking: precision(1..n_success) = 1.
    informed = precision_coverage(pred, success.astype(float), success, gt)["precision"]
    np.testing.assert_allclose(informed[:success.sum()], 1.0)


def test_mean_auc_ignores_nan():
    assert mean_auc([0.2, math.nan, 0.4]) == pytest.approx(0.3)
    assert math.isnan(mean_auc([math.nan])) and math.isnan(mean_auc([]))


def test_topk_success():
    scores = np.arange(200, 0, -1, dtype=float)  # already best first
    success = np.zeros(200, bool)
    success[:5] = True
    success[50:60] = True
    assert topk_success(scores, success, 10) == pytest.approx(0.5)
    assert topk_success(scores, success, 100) == pytest.approx(0.15)
    assert topk_success(scores[:4], success[:4], 10) == 1.0  # fewer than k: all K count
    assert math.isnan(topk_success(np.zeros(0), np.zeros(0, bool), 10))


def test_score_auroc_hand_cases_and_ties():
    # successes scored 0.9, 0.5; failures 0.7, 0.1: of the 4 (success, failure) pairs, 3 are won
    assert score_auroc([0.9, 0.7, 0.5, 0.1], [1, 0, 1, 0]) == pytest.approx(0.75)
    assert score_auroc([0.1, 0.2, 0.8], [0, 0, 1]) == 1.0
    assert score_auroc([0.8, 0.2, 0.1], [0, 0, 1]) == 0.0
    # a tie between a success and a failure counts half; NaN scores rank below every number
    assert score_auroc([0.5, 0.5], [1, 0]) == pytest.approx(0.5)
    assert score_auroc([np.nan, 0.3], [0, 1]) == 1.0
    for success in ([1, 1], [0, 0], []):
        assert math.isnan(score_auroc(np.zeros(len(success)), success))
    with pytest.raises(ValueError, match="must match"):
        score_auroc([0.1, 0.2], [1])


def test_score_auroc_matches_pairwise_count_on_random_scores():
    rng = np.random.default_rng(3)
    scores = rng.integers(0, 5, 40).astype(float)  # many ties
    success = rng.random(40) < 0.4
    pos, neg = scores[success], scores[~success]
    wins = (pos[:, None] > neg[None]).sum() + 0.5 * (pos[:, None] == neg[None]).sum()
    assert score_auroc(scores, success) == pytest.approx(wins / (len(pos) * len(neg)))


def test_outcome_first_scores_give_the_ranking_ceiling():
    rng = np.random.default_rng(4)
    gt = random_poses(rng, 30)
    pred = random_poses(rng, 25)
    success = rng.random(25) < 0.5
    scores = rng.random(25)
    ranked = outcome_first_scores(scores, success)
    order = rank(ranked)
    # successes first, each group in the original score order
    assert success[order[:success.sum()]].all() and not success[order[success.sum():]].any()
    for group in (success, ~success):
        kept = [i for i in order if group[i]]
        assert kept == list(np.flatnonzero(group)[np.argsort(-scores[group], kind="stable")])
    ceiling = precision_coverage(pred, ranked, success, gt, radius=0.05)["auc"]
    actual = precision_coverage(pred, scores, success, gt, radius=0.05)["auc"]
    assert ceiling >= actual
    # a ranker already perfect is its own ceiling
    perfect = success + scores * 1e-3
    assert precision_coverage(pred, perfect, success, gt, radius=0.05)["auc"] == pytest.approx(ceiling)


def test_geodesic_matches_se3_and_closed_form():
    rng = np.random.default_rng(3)
    R1, R2 = uniform_rotations(rng, 64), uniform_rotations(rng, 64)
    jnp = pytest.importorskip("jax.numpy")
    from gxjax._src import se3

    ref = np.asarray(se3.geodesic_angle(jnp.asarray(R1, jnp.float32), jnp.asarray(R2, jnp.float32)))
    np.testing.assert_allclose(geodesic_angle(R1, R2), ref, atol=1e-5)
    for a in (1e-7, 0.3, 2.0, math.pi - 1e-7):
        assert geodesic_angle(np.eye(3), rot("y", a)) == pytest.approx(a, rel=1e-9, abs=1e-15)


def test_symmetric_rotation_error_of_half_turn_about_z():
    rng = np.random.default_rng(4)
    R = uniform_rotations(rng, 16)
    flipped = R @ rot("z", math.pi)  # the grasp's own Z (right-multiplied)
    np.testing.assert_allclose(rotation_error(flipped, R, symmetric=True), 0.0, atol=1e-7)
    np.testing.assert_allclose(rotation_error(flipped, R, symmetric=False), math.pi, atol=1e-7)
    # Other rotations are not forgiven: 90 degrees about Z stays 90 either way.
    quarter = R @ rot("z", math.pi / 2)
    np.testing.assert_allclose(rotation_error(quarter, R, symmetric=True), math.pi / 2, atol=1e-7)
    gt = np.stack([pose([0, 0, 0], r) for r in R])
    pred = np.stack([pose([0, 0, 0.001 * i], r) for i, r in enumerate(flipped)])
    _, r_sym = nearest_errors(pred[:1], gt[:1], symmetric=True)
    _, r_asym = nearest_errors(pred[:1], gt[:1], symmetric=False)
    assert r_sym[0] < 1e-7 and r_asym[0] == pytest.approx(math.pi, abs=1e-7)


def test_nearest_errors_hand_case():
    gt = np.stack([pose([0, 0, 0]), pose([0.1, 0, 0], rot("z", math.pi / 2))])
    pred = np.stack([
        pose([0.092, 0, 0]),                        # nearest positive 1 (8 mm), 90 degrees off
        pose([0, 0.03, 0], rot("x", math.pi / 6)),  # nearest positive 0 (3 cm), 30 degrees off
        pose([0.06, 0, 0], rot("z", math.pi / 2)),  # nearest positive 1 (4 cm), same rotation
    ])
    t, r = nearest_errors(pred, gt, symmetric=False)
    np.testing.assert_allclose(t, [0.008, 0.03, 0.04], atol=1e-12)
    np.testing.assert_allclose(r, [math.pi / 2, math.pi / 6, 0.0], atol=1e-9)
    t, r = nearest_errors(pred, np.zeros((0, 4, 4)))
    assert np.isnan(t).all() and np.isnan(r).all() and t.shape == (3,)


def test_recall_hand_case():
    gt = np.stack([pose([0, 0, 0]), pose([0.1, 0, 0]), pose([0.2, 0, 0]), pose([0.3, 0, 0])])
    pred = np.stack([
        pose([0.004, 0, 0], rot("z", math.pi)),     # 4 mm from positive 0, half turn about Z
        pose([0.108, 0, 0], rot("x", 0.5)),         # 8 mm from positive 1, 0.5 rad about X
        pose([0.215, 0, 0]),                        # 1.5 cm from positive 2: too far
        pose([0.0, 0.006, 0]),                      # positive 0 again: counted once
    ])
    assert recall(pred, gt) == pytest.approx(2 / 4)
    assert recall(pred, gt, radius=0.02) == pytest.approx(3 / 4)
    # With a 0.3 rad tolerance: positive 1 drops (0.5 rad); positive 0 still matched by the
    # unrotated prediction 3 (and by the half-turned prediction 0 only when symmetric).
    assert recall(pred, gt, max_angle=0.3) == pytest.approx(1 / 4)
    assert recall(pred[:2], gt, max_angle=0.3, symmetric=False) == 0.0
    assert recall(pred[:2], gt, max_angle=0.3, symmetric=True) == pytest.approx(1 / 4)
    assert recall(np.zeros((0, 4, 4)), gt) == 0.0
    assert math.isnan(recall(pred, np.zeros((0, 4, 4))))


def test_coverage_with_max_angle_uses_symmetry():
    R = rot("y", 0.4)
    gt = np.stack([pose([0, 0, 0], R)])
    pred = np.stack([pose([0.005, 0, 0], R @ rot("z", math.pi))])
    assert precision_coverage(pred, [1.0], [True], gt)["auc"] == pytest.approx(1.0)  # translation only
    assert precision_coverage(pred, [1.0], [True], gt, max_angle=0.1)["auc"] == 0.0
    assert precision_coverage(pred, [1.0], [True], gt, max_angle=0.1, symmetric=True)["auc"] == pytest.approx(1.0)


def test_chunked_distances_match_brute_force(monkeypatch):
    from gxjax._src import metrics

    monkeypatch.setattr(metrics, "_CHUNK_ELEMENTS", 50)  # 2 predictions per chunk for Q = 7
    rng = np.random.default_rng(5)
    pred, gt = random_poses(rng, 50, 0.05), random_poses(rng, 7, 0.05)
    d = np.linalg.norm(pred[:, None, :3, 3] - gt[None, :, :3, 3], axis=-1)
    t, _ = nearest_errors(pred, gt)
    np.testing.assert_allclose(t, d.min(1))
    assert recall(pred, gt, radius=0.03) == pytest.approx((d <= 0.03).any(0).mean())
    scores = rng.uniform(size=50)
    out = precision_coverage(pred, scores, rng.uniform(size=50) < 0.5, gt)
    order = np.argsort(-scores, kind="stable")
    brute = [(d[order[:k]] <= 0.02).any(0).mean() for k in range(1, 51)]
    np.testing.assert_allclose(out["coverage"], brute)


def test_summarize_category_means_and_table():
    rows = [
        {"family": "parallel_2f", "auc": 0.2, "top10": 0.5, "gripper": "franka"},
        {"family": "parallel_2f", "auc": 0.4, "top10": 0.7, "gripper": "robotiq"},
        {"family": "revolute_2f", "auc": math.nan, "top10": 0.1},
        {"family": "revolute_2f", "auc": 0.6, "top10": 0.3},
        {"family": "revolute_3f", "auc": 0.9, "top10": 1.0},
    ]
    means, table = summarize(rows)
    assert list(means) == ["parallel_2f", "revolute_2f", "revolute_3f", "all"]
    assert means["parallel_2f"]["auc"] == pytest.approx(0.3)
    assert means["revolute_2f"]["auc"] == pytest.approx(0.6)  # the NaN pair is left out
    assert means["revolute_2f"]["top10"] == pytest.approx(0.2)
    assert means["all"]["auc"] == pytest.approx((0.2 + 0.4 + 0.6 + 0.9) / 4)
    assert means["all"]["n"] == 5 and means["parallel_2f"]["n"] == 2
    assert "gripper" not in means["all"]
    lines = table.strip().splitlines()
    assert lines[0] == "| metric | parallel_2f | revolute_2f | revolute_3f | all |"
    assert "| auc | 0.300 | 0.600 | 0.900 | 0.525 |" in lines
    assert "| top10 | 0.600 | 0.200 | 1.000 | 0.520 |" in lines
    assert lines[-1] == "| pairs | 2 | 2 | 1 | 5 |"
