"""Tests for the oriented-bounding-box grasp expert and the scene collision filter."""

from unittest import mock

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gxjax._src import experts

DEPTHS = experts.DEFAULT_DEPTHS
YAWS = 36


def box_cloud(dims, yaw_deg=0.0, centre=(0.0, 0.0, 0.0), n=3000, seed=0):
    """(n, 3) float32 points sampled uniformly by area on the surface of a box yawed about z."""
    rng = np.random.default_rng(seed)
    dims = np.asarray(dims, float)
    areas = np.array([dims[1] * dims[2], dims[0] * dims[2], dims[0] * dims[1]])
    axis = rng.choice(3, n, p=areas / areas.sum())
    p = rng.uniform(-0.5, 0.5, (n, 3)) * dims
    p[np.arange(n), axis] = rng.choice([-0.5, 0.5], n) * dims[axis]
    return (p @ rot_z(np.deg2rad(yaw_deg)).T + np.asarray(centre)).astype(np.float32)


def rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def descriptor(opening=0.08, ctr_open=(0.0, 0.0, 0.10)):
    """A two-finger open box: `opening` wide along X, 2 cm along Y, 4 cm along Z, centred at ctr_open."""
    return jnp.array([opening, 0.02, 0.04, *ctr_open, opening / 2, 0.02, 0.04, *ctr_open], jnp.float32)


@pytest.mark.parametrize("yaw_deg", [0.0, 30.0])
def test_rectangle_recovers_yaw_and_extents(yaw_deg):
    dims, centre = (0.12, 0.06, 0.08), (0.1, -0.2, 0.3)
    R, c, ext = (np.asarray(x) for x in experts.oriented_box(box_cloud(dims, yaw_deg, centre)))
    found = np.degrees(np.arctan2(R[1, 0], R[0, 0]))
    err = (found - yaw_deg + 45.0) % 90.0 - 45.0  # yaw is defined mod 90 degrees
    assert abs(err) < 0.2
    # Which footprint axis is called u depends on the angle mod 90: compare the sorted XY extents.
    np.testing.assert_allclose(np.sort(ext[:2]), np.sort(dims[:2]), atol=3e-3)
    np.testing.assert_allclose(ext[2], dims[2], atol=3e-3)
    np.testing.assert_allclose(c, centre, atol=3e-3)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-5)
    np.testing.assert_allclose(R[:, 2], [0, 0, 1], atol=1e-6)


@pytest.mark.parametrize("n", [1, 2, 3, 51, 256, 2048])
def test_percentile_range_equals_numpy_quantile(n):
    rng = np.random.default_rng(n)
    x = rng.normal(size=(4, n)).astype(np.float32)
    x[1] = np.round(x[1], 1)  # ties
    lo, hi = experts._percentile_range(jnp.asarray(x))
    want_lo, want_hi = np.quantile(x.astype(np.float64), np.array(experts.PERCENTILES) / 100.0, axis=-1)
    np.testing.assert_allclose(np.asarray(lo), want_lo, atol=1e-6)
    np.testing.assert_allclose(np.asarray(hi), want_hi, atol=1e-6)


def test_rectangle_ignores_a_few_outliers():
    p = box_cloud((0.12, 0.06, 0.08), 30.0)
    p[:20] = np.array([0.5, 0.5, 0.5], np.float32)  # 0.7% of the points, far away: below the 2%
    _, _, ext = experts.oriented_box(p)
    np.testing.assert_allclose(np.sort(np.asarray(ext[:2])), [0.06, 0.12], atol=3e-3)


def check_rigid(T):
    T = np.asarray(T, np.float64)
    R = T[:, :3, :3]
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-5)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-5)
    np.testing.assert_allclose(T[:, 3], np.broadcast_to([0, 0, 0, 1], (len(T), 4)), atol=0)


@pytest.mark.parametrize("gravity", [(0.0, 0.0, -1.0), (0.0, -9.81, 0.0)])
def test_top_face_candidates(gravity):
    dims, centre = np.array([0.05, 0.04, 0.10]), np.array([0.2, 0.1, 0.05])
    up = -np.asarray(gravity) / np.linalg.norm(gravity)
    # Build the cloud in a z-up frame, then rotate it so that `up` is the world's up direction.
    R_world_zup = np.asarray(experts.up_frame(gravity), np.float64)
    pts = (box_cloud(dims, 30.0) @ R_world_zup.T + centre).astype(np.float32)
    ctr_open = np.array([0.01, -0.005, 0.12])
    T, valid = experts.obb_candidates(pts, descriptor(0.08, ctr_open), gravity=gravity)
    T = np.asarray(T, np.float64)
    assert T.shape == (YAWS * len(DEPTHS), 4, 4) and valid.shape == (len(T),)
    check_rigid(T)
    np.testing.assert_allclose(T[:, :3, 2], np.broadcast_to(-up, (len(T), 3)), atol=1e-5)  # down
    anchor = np.einsum("kij,j->ki", T[:, :3, :3], ctr_open) + T[:, :3, 3]
    top_centre = centre + up * dims[2] / 2
    depth = np.tile(np.asarray(DEPTHS), YAWS)  # index = yaw * len(depths) + depth
    np.testing.assert_allclose(anchor, top_centre + depth[:, None] * up, atol=3e-3)
    # The yaws are evenly spaced rotations about the approach: closing axes 10 degrees apart.
    X = T[:: len(DEPTHS), :3, 0]
    np.testing.assert_allclose(np.sum(X[1:] * X[:-1], axis=1), np.cos(np.deg2rad(10.0)), atol=1e-5)
    assert valid.all()  # 5 x 4 cm footprint: every yaw fits an 8 cm opening (width <= 6.4 cm)


def test_opening_filter():
    wide = box_cloud((0.12, 0.10, 0.05))
    _, valid = experts.obb_candidates(wide, descriptor(0.08), sides=False)
    assert not np.asarray(valid).any()

    # 4 cm along u, 20 cm along v: only closing (nearly) along u fits an 8 cm opening. Keep the
    # box lower than the opening so the side faces stay usable, then check the skip rule.
    narrow = box_cloud((0.04, 0.20, 0.06))
    T, valid = experts.obb_candidates(narrow, descriptor(0.08))
    T, valid = np.asarray(T), np.asarray(valid)
    R_box, _, ext = (np.asarray(x) for x in experts.oriented_box(narrow))
    narrow_axis = R_box[:, int(np.argmin(ext[:2]))]
    cos_to_narrow = np.abs(T[:, :3, 0] @ narrow_axis)
    assert valid.any() and not valid.all()
    # width = 0.04 |cos| + 0.20 |sin| <= 0.08  <=>  the closing axis is within ~12 degrees of u.
    sin = np.sqrt(np.clip(1 - cos_to_narrow**2, 0, 1))
    np.testing.assert_array_equal(valid, 0.04 * cos_to_narrow + 0.20 * sin <= 0.08 + 1e-3)
    assert (cos_to_narrow[valid] > np.cos(np.deg2rad(15))).all()

    # Every extent wider than the opening: the whole expert is skipped, side faces included.
    _, valid = experts.obb_candidates(box_cloud((0.12, 0.10, 0.09)), descriptor(0.08), sides=True)
    assert not np.asarray(valid).any()


def test_sides_add_horizontal_approaches():
    dims, centre = np.array([0.05, 0.04, 0.06]), np.array([0.0, 0.0, 0.03])
    pts = box_cloud(dims, 0.0, centre)
    ctr_open = np.array([0.0, 0.0, 0.1])
    T, valid = experts.obb_candidates(pts, descriptor(0.08, ctr_open), sides=True)
    T, valid = np.asarray(T, np.float64), np.asarray(valid)
    per_face = YAWS * len(DEPTHS)
    assert T.shape == (5 * per_face, 4, 4) and valid.all()
    check_rigid(T)
    side = T[per_face:]
    approach = side[:, :3, 2]
    np.testing.assert_allclose(approach[:, 2], 0.0, atol=1e-5)  # horizontal
    anchor = np.einsum("kij,j->ki", side[:, :3, :3], ctr_open) + side[:, :3, 3]
    # Pointing inward: from the anchor at depth 0 the approach heads for the box centre.
    depth0 = np.arange(len(side)) % len(DEPTHS) == 0
    to_centre = centre - anchor[depth0]
    cos = np.sum(to_centre * approach[depth0], axis=1) / np.linalg.norm(to_centre, axis=1)
    np.testing.assert_allclose(cos, 1.0, atol=1e-4)
    # The four faces, outward normals +u, -u, +v, -v of the box found (u may be world x or y: a
    # yaw of 0 and of 90 degrees are the same rectangle): anchors at the face's mid-height, on its
    # centre line, `depth` inside the face.
    R_box, _, ext = (np.asarray(x, np.float64) for x in experts.oriented_box(pts))
    normals_box = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]], float)
    normals = normals_box @ R_box.T
    assert np.allclose(np.abs(normals), np.eye(3)[[0, 0, 1, 1]], atol=1e-3) or np.allclose(
        np.abs(normals), np.eye(3)[[1, 1, 0, 0]], atol=1e-3
    )
    face = np.arange(len(side)) // per_face
    half = np.abs(normals_box) @ ext / 2
    depth = np.tile(np.asarray(DEPTHS), 4 * YAWS)
    expected = centre + normals[face] * (half[face] + depth)[:, None]
    np.testing.assert_allclose(anchor, expected, atol=3e-3)
    np.testing.assert_allclose(approach, -normals[face], atol=1e-3)


def wall_scene():
    """A 30 x 30 cm wall of points in the plane x = 0.3 (5 mm spacing)."""
    y, z = np.meshgrid(np.linspace(-0.15, 0.15, 61), np.linspace(-0.15, 0.15, 61))
    return np.stack([np.full(y.size, 0.3), y.ravel(), z.ravel()], axis=1).astype(np.float32)


def gripper_cloud():
    """(M, 3) points on a crude gripper: a palm and two fingers up to 12 cm along +Z."""
    z = np.linspace(0.0, 0.12, 25)
    fingers = np.concatenate([np.stack([np.full_like(z, s * 0.045), 0 * z, z], 1) for s in (-1, 1)])
    palm = np.stack([np.linspace(-0.05, 0.05, 21), np.zeros(21), np.zeros(21)], 1)
    return np.concatenate([fingers, palm]).astype(np.float32)


def pose(R, t):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def approach_along_x(origin):
    """Gripper +Z along world +x, +X along world y."""
    R = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    return pose(R, origin)


def test_scene_filter_wall():
    scene, grip = wall_scene(), gripper_cloud()
    through = approach_along_x([0.25, 0.0, 0.0])  # fingertips reach x = 0.37: through the wall
    far = approach_along_x([-0.2, 0.0, 0.0])  # fingertips at x = -0.08
    beside = approach_along_x([0.25, 0.0, 0.5])  # above the wall's top edge by 35 cm
    near = approach_along_x([0.3 - 0.12 - 0.015, 0.0, 0.0])  # tips 1.5 cm short of the wall
    grasps = np.stack([through, far, beside, near]).astype(np.float32)
    free = np.asarray(experts.scene_collision_free(grasps, grip, scene))
    np.testing.assert_array_equal(free, [False, True, True, False])
    free = np.asarray(experts.scene_collision_free(grasps, grip, scene, threshold=0.01))
    np.testing.assert_array_equal(free, [False, True, True, True])


def brute_force_free(grasps, grip, scene, threshold):
    g = np.einsum("kij,mj->kmi", grasps[:, :3, :3], grip) + grasps[:, None, :3, 3]
    d = np.linalg.norm(g[:, :, None] - scene[None, None], axis=-1)
    return d.min(axis=(1, 2)) >= threshold


def random_grasps(n, seed):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    R = np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        1,
    )
    T = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    T[:, :3, :3], T[:, :3, 3] = R, rng.uniform([0.05, -0.15, -0.15], [0.45, 0.15, 0.15], (n, 3))
    return T.astype(np.float32)


def test_scene_filter_chunked_equals_unchunked_and_brute_force():
    scene, grip = wall_scene(), gripper_cloud()
    grasps = random_grasps(37, seed=1)  # 37: not a multiple of the chunk, so padding is exercised
    whole = np.asarray(experts.scene_collision_free(grasps, grip, scene, chunk=37))
    for chunk in (1, 8, 256):
        np.testing.assert_array_equal(
            np.asarray(experts.scene_collision_free(grasps, grip, scene, chunk=chunk)), whole
        )
    np.testing.assert_array_equal(whole, brute_force_free(grasps, grip, scene, 0.02))
    assert 0 < whole.sum() < len(whole)  # the random poses hit both outcomes


def test_remove_target():
    target = box_cloud((0.05, 0.05, 0.05), centre=(0.0, 0.0, 0.0), n=500)
    wall = wall_scene()
    scene = np.concatenate([wall, target + np.float32(0.001)])  # the target, seen again, slightly off
    kept = experts.remove_target(scene, target, radius=0.01)
    np.testing.assert_array_equal(kept, wall)  # the wall is > 25 cm away; every target point goes
    assert experts.remove_target(scene, target[:0], 0.01).shape == scene.shape


def test_jit_does_not_retrace():
    traces = []

    @jax.jit
    def planner(points, desc, grasps, grip, scene):
        traces.append(None)  # runs only while tracing
        T, valid = experts.obb_candidates(points, desc, sides=True)
        return T, valid, experts.scene_collision_free(grasps, grip, scene, chunk=16)

    grip, scene = gripper_cloud(), wall_scene()
    out1 = planner(box_cloud((0.05, 0.04, 0.06), seed=0), descriptor(0.08), random_grasps(20, 0), grip, scene)
    out2 = planner(
        box_cloud((0.03, 0.09, 0.05), 20.0, seed=1),
        descriptor(0.06),
        random_grasps(20, 1),
        grip + 0.001,
        scene - 0.001,
    )
    jax.block_until_ready((out1, out2))
    assert len(traces) == 1
    assert not np.array_equal(np.asarray(out1[0]), np.asarray(out2[0]))  # the new data was used


def greedy_spread(positions, scores, k, separation):
    """Reference: greedy NMS in score order, then the best suppressed ones fill the free slots."""
    order = [i for i in np.argsort(-scores, kind="stable") if np.isfinite(scores[i])]
    kept, skipped = [], []
    for i in order:
        near = [np.linalg.norm(positions[j] - positions[i]) < separation for j in kept]
        (skipped if any(near) else kept).append(i)
    return sorted((kept + skipped)[:k], key=lambda i: -scores[i])


def crowded_candidates(seed, max_n, half_width, crowd_divisor, crowd_sigma, score_sigma):
    """n random candidates (20 <= n < max_n) in a box of +-half_width m, the first n // crowd_divisor
    of them a crowded mode (crowd_sigma m around one), logits N(0, score_sigma) with a fifth -inf
    (dropped by a filter), and a k in [1, n): (k, positions (n, 3), logits (n,)) float32."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(20, max_n))
    k = int(rng.integers(1, n))
    positions = rng.uniform(-half_width, half_width, (n, 3)).astype(np.float32)
    crowd = n // crowd_divisor
    positions[:crowd] = positions[0] + rng.normal(0, crowd_sigma, (crowd, 3))
    scores = (score_sigma * rng.normal(size=n)).astype(np.float32)
    scores[rng.random(n) < 0.2] = -np.inf
    return k, positions, scores


@pytest.mark.parametrize("seed", range(4))
def test_spread_top_k_is_greedy_suppression_with_refill(seed):
    k, positions, scores = crowded_candidates(seed, 300, 0.1, 4, 0.003, 1.0)
    for separation in (0.01, 0.04):
        got = np.asarray(experts.spread_top_k(jnp.asarray(positions), jnp.asarray(scores), k, separation))
        want = greedy_spread(positions, scores, k, separation)
        assert list(got[: len(want)]) == want and len(set(got.tolist())) == k  # no candidate twice
        assert np.all(np.isneginf(scores[got[len(want):]]))  # only when fewer than k are finite
    plain = experts.spread_top_k(jnp.asarray(positions), jnp.asarray(scores), k, 0.0)
    np.testing.assert_array_equal(np.asarray(plain), np.asarray(jax.lax.top_k(jnp.asarray(scores), k)[1]))


def greedy_coverage(positions, probabilities, k, radius, sharpness=experts.COVERAGE_SHARPNESS):
    """Reference: k picks, each maximising p ** sharpness x the uncovered p-mass within radius (ties,
    e.g. 0 once all is covered, to the higher p)."""
    rank = np.argsort(-np.asarray(probabilities, np.float64), kind="stable")
    p = np.asarray(probabilities, np.float64)[rank]
    pos = np.asarray(positions)[rank]
    near = np.linalg.norm(pos[:, None] - pos[None], axis=-1) < radius
    uncovered, chosen = np.ones(len(p), bool), []
    for _ in range(k):
        value = p ** sharpness * (near.astype(float) @ (p * uncovered))
        value[chosen] = -1.0
        j = int(np.argmax(value))
        chosen.append(j)
        uncovered &= ~near[j]
    return [int(rank[j]) for j in sorted(chosen)]


def test_coverage_top_k_prefers_a_second_region_to_an_isolated_best():
    """Five near-identical candidates at p 0.9, one isolated at 0.95, five more at 0.85 elsewhere:
    the spread keeps the isolated best and the first crowd; coverage keeps both crowds' best, as
    two likely regions cover more of the object than one grasp, and returns them best first."""
    rng = np.random.default_rng(0)
    crowd_a = np.array([0.0, 0.0, 0.0]) + rng.normal(0, 0.0005, (5, 3))
    crowd_b = np.array([0.1, 0.0, 0.0]) + rng.normal(0, 0.0005, (5, 3))
    positions = np.concatenate([crowd_a, [[0.0, 0.1, 0.0]], crowd_b]).astype(np.float32)
    p = np.array([0.9, 0.89, 0.88, 0.87, 0.86, 0.95, 0.85, 0.84, 0.83, 0.82, 0.81])
    logits = jnp.asarray(np.log(p / (1 - p)), jnp.float32)
    spread = np.asarray(experts.spread_top_k(jnp.asarray(positions), logits, 2, 0.02))
    cover = np.asarray(experts.coverage_top_k(jnp.asarray(positions), logits, 2, 0.02))
    assert list(spread) == [5, 0] and list(cover) == [0, 6]
    assert list(cover) == greedy_coverage(positions, p, 2, 0.02)


@pytest.mark.parametrize("seed", range(3))
def test_coverage_top_k_matches_the_greedy_reference(seed):
    k, positions, logits = crowded_candidates(seed, 200, 0.05, 3, 0.004, 2.0)
    finite = np.isfinite(logits)
    got = np.asarray(experts.coverage_top_k(jnp.asarray(positions), jnp.asarray(logits), k, 0.02))
    assert len(set(got.tolist())) == k  # no candidate twice
    chosen = got[np.isfinite(logits[got])]
    assert len(chosen) == min(k, finite.sum())  # a dropped one only when fewer than k are finite
    idx = np.flatnonzero(finite)
    want = idx[greedy_coverage(positions[idx], 1 / (1 + np.exp(-logits[idx].astype(np.float64))), len(chosen), 0.02)]
    assert set(chosen.tolist()) == set(want.tolist())
    assert np.all(np.diff(logits[chosen]) <= 0)  # best-scored first
    plain = experts.coverage_top_k(jnp.asarray(positions), jnp.asarray(logits), k, 0.0)
    assert set(np.asarray(plain).tolist()) == set(np.asarray(jax.lax.top_k(jnp.asarray(logits), k)[1]).tolist())


# (`COVERAGE_BATCH`, `COVERAGE_UNROLL`, `COVERAGE_SKIP`): the stop at the first changed candidate and the
# skip rule, at a CPU's batch (16) and an accelerator's (64)
SETTINGS = ((1, 1, False), (3, 1, False), (16, 1, False), (3, 4, False), (16, 3, False), (3, 1, True), (16, 1, True),
            (64, 1, True), (16, 3, True))


@pytest.mark.parametrize("seed", range(3))
def test_coverage_top_k_batched_steps_make_the_plain_greedy_picks(seed):
    """Several picks per loop step (stopping at the first candidate an earlier pick changes, or
    passing over it), several steps per loop iteration and the stop once all is covered change
    nothing: the picks, in order, are those of the plain loop (one pick per step, every step),
    with k near the pool (most slots filled after the stop) and with crowded candidates (most
    picks share their mass)."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(40, 120))
    positions = rng.uniform(-0.03, 0.03, (n, 3)).astype(np.float32)
    logits = np.where(rng.random(n) < 0.2, -np.inf, rng.normal(size=n)).astype(np.float32)
    cases = [(n - int(rng.integers(0, 5)), positions, logits), crowded_candidates(seed, 200, 0.05, 3, 0.004, 2.0)]
    for case, (k, pos, lg) in enumerate(cases):
        pos, lg = jnp.asarray(pos), jnp.asarray(lg)
        with mock.patch.object(experts, "COVERAGE_BATCH", 1):
            _, plain, _ = experts._coverage_picks(pos, lg, k, 0.02, 4.0, stop_when_covered=False)
        for batch, unroll, skip in SETTINGS[seed::3]:  # a third each: every setting is an eager compile
            with (mock.patch.object(experts, "COVERAGE_BATCH", batch),
                  mock.patch.object(experts, "COVERAGE_UNROLL", unroll),
                  mock.patch.object(experts, "COVERAGE_SKIP", skip)):
                _, early, steps = experts._coverage_picks(pos, lg, k, 0.02, 4.0)
                _, every, _ = experts._coverage_picks(pos, lg, k, 0.02, 4.0, stop_when_covered=False)
            np.testing.assert_array_equal(np.asarray(early), np.asarray(plain))
            np.testing.assert_array_equal(np.asarray(every), np.asarray(plain))
        if case == 0:
            assert int(steps) < k  # the loop stopped before the last slot: the fill made the rest


def test_spread_top_k_public_pads_and_refuses_bad_input():
    import gxjax

    rng = np.random.default_rng(7)
    n = 37  # not a multiple of the padding
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, :3, 3] = rng.uniform(-0.05, 0.05, (n, 3))
    scores = rng.random(n)
    scores[3] = np.nan  # never taken
    idx = gxjax.spread_top_k(poses, scores, 10, 0.03)
    assert list(idx) == greedy_spread(poses[:, :3, 3], np.where(np.isnan(scores), -np.inf, scores), 10, 0.03)
    assert len(gxjax.spread_top_k(poses, scores, 100, 0.03)) == n - 1  # every finite one, none twice
    for bad in ({"k": 0}, {"min_separation": -0.01}, {"min_separation": float("nan")}):
        with pytest.raises(ValueError):
            gxjax.spread_top_k(poses, scores, **{"k": 5, **bad})
    # the coverage rule, sample's default, for grasps from anywhere: probabilities in, best first
    cover = gxjax.top_k(poses, scores, 10, 0.03)
    finite = np.flatnonzero(~np.isnan(scores))
    assert list(cover) == [int(finite[i]) for i in greedy_coverage(poses[finite, :3, 3], scores[finite], 10, 0.03)]
    with pytest.raises(ValueError, match="probabilities"):
        gxjax.top_k(poses, scores * 3.0, 10, 0.03)
    with pytest.raises(ValueError, match="unknown selection"):
        gxjax.top_k(poses, scores, 10, 0.03, selection="nms")
