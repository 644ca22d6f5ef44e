"""gxjax encoders: FPS and ball query against NumPy references, PointNet++ and gripper MLP shapes,
invariances, input checks and no-retrace under jit. Tiny shapes, `ci` preset, CPU."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gxjax._src.encoders import (
    GRIPPER_ENCODINGS,
    GripperEncoder,
    PointNetConfig,
    PointNetPP,
    SetAbstraction,
    ball_query,
    check_points,
    farthest_point_sample,
    gripper_feature_size,
    gripper_features,
)

# A Franka-like descriptor (open box 8 x 1.8 x 1.8 cm, half-open box half as wide) and a wider one.
FRANKA = np.array([0.08, 0.018, 0.018, 0, 0, 0.1, 0.04, 0.018, 0.018, 0, 0, 0.1], np.float32)
WIDE = np.array([0.14, 0.03, 0.04, 0, 0, 0.16, 0.07, 0.03, 0.05, 0, 0, 0.15], np.float32)


def fps_ref(points, num, valid=None):
    """Textbook FPS on one cloud, float64."""
    p = points.astype(np.float64)
    v = np.ones(len(p), bool) if valid is None else valid.copy()
    if not v.any():
        v[:] = True
    last = int(np.argmax(v))
    dist = np.where(v, np.inf, -1.0)
    out = [last]
    for _ in range(num - 1):
        dist = np.where(v, np.minimum(dist, ((p - p[last]) ** 2).sum(-1)), dist)
        last = int(np.argmax(dist))
        out.append(last)
    return np.array(out)


def ball_query_ref(points, centroids, radius, k, valid=None):
    """Loop over points in index order for each centroid, PointNet++ padding rules, float64."""
    p = points.astype(np.float64)
    v = np.ones(len(p), bool) if valid is None else valid
    out = np.zeros((len(centroids), k), np.int64)
    for m, c in enumerate(centroids.astype(np.float64)):
        d2 = ((p - c) ** 2).sum(-1)
        found = [j for j in range(len(p)) if v[j] and d2[j] < radius**2][:k]
        if not found:
            found = [int(np.argmin(np.where(v, d2, np.inf)))]
        out[m] = found + [found[0]] * (k - len(found))
    return out


def cloud(rng, b, n, scale=0.1):
    return (rng.normal(size=(b, n, 3)) * scale).astype(np.float32)


# ----------------------------------------------------------------------------------------- FPS


def test_fps_matches_reference():
    rng = np.random.default_rng(0)
    pts = cloud(rng, 3, 200)
    idx = np.asarray(farthest_point_sample(pts, 32))
    assert idx.shape == (3, 32) and idx.dtype == np.int32
    for b in range(3):
        np.testing.assert_array_equal(idx[b], fps_ref(pts[b], 32))


def test_fps_padding_never_picked():
    rng = np.random.default_rng(1)
    pts = cloud(rng, 4, 120)
    valid = rng.random((4, 120)) < 0.6
    valid[1, :10] = False  # the first valid point is not index 0
    valid[2] = False
    valid[2, [5, 17, 40]] = True  # fewer valid points than picks
    valid[3] = False  # no valid point at all: plain FPS
    pts[~valid] = 1e3  # padding far away would be FPS's first choice if it were considered
    idx = np.asarray(farthest_point_sample(pts, 24, jnp.asarray(valid)))
    for b in range(4):
        np.testing.assert_array_equal(idx[b], fps_ref(pts[b], 24, valid[b]))
    assert valid[0][idx[0]].all() and valid[1][idx[1]].all() and idx[1, 0] == np.argmax(valid[1])
    assert set(idx[2]) == {5, 17, 40}
    assert len(set(idx[0])) == 24  # distinct while valid points remain


def test_fps_spreads_points():
    # Gonzalez: picks are at least as far apart as the largest distance of any point to the picks.
    rng = np.random.default_rng(2)
    pts = cloud(rng, 2, 300)
    idx = np.asarray(farthest_point_sample(pts, 20))
    for b in range(2):
        s = pts[b][idx[b]].astype(np.float64)
        pair = np.linalg.norm(s[:, None] - s[None], axis=-1)
        min_pair = pair[~np.eye(len(s), dtype=bool)].min()
        cover = np.linalg.norm(pts[b][:, None].astype(np.float64) - s[None], axis=-1).min(1).max()
        assert min_pair >= cover - 1e-6
        # A random subset of the same size is far more clumped.
        r = pts[b][np.random.default_rng(b).choice(300, 20, replace=False)].astype(np.float64)
        rpair = np.linalg.norm(r[:, None] - r[None], axis=-1)
        assert min_pair > rpair[~np.eye(20, dtype=bool)].min()


# ---------------------------------------------------------------------------------- ball query


def test_ball_query_matches_reference():
    rng = np.random.default_rng(3)
    pts = cloud(rng, 2, 150)
    cen = pts[:, :12].copy()
    cen[:, -3:] += 5.0  # no neighbour: nearest point everywhere
    valid = rng.random((2, 150)) < 0.8
    valid[:, :12] = True
    for v in (None, valid):
        idx = np.asarray(ball_query(pts, cen, 0.08, 8, None if v is None else jnp.asarray(v)))
        assert idx.shape == (2, 12, 8) and idx.dtype == np.int32
        for b in range(2):
            np.testing.assert_array_equal(idx[b], ball_query_ref(pts[b], cen[b], 0.08, 8,
                                                                 None if v is None else v[b]))
    # The reference really exercises full balls, padded balls and empty balls.
    counts = [(np.linalg.norm(pts[0] - c, axis=-1) < 0.08).sum() for c in cen[0]]
    assert max(counts) > 8 and any(1 < c < 8 for c in counts) and max(counts[-3:]) == 0


def test_ball_query_more_samples_than_points():
    rng = np.random.default_rng(4)
    pts = cloud(rng, 1, 5)
    idx = np.asarray(ball_query(pts, pts[:, :2], 10.0, 8))
    np.testing.assert_array_equal(idx[0], ball_query_ref(pts[0], pts[0, :2], 10.0, 8))
    np.testing.assert_array_equal(idx[0, 0], [0, 1, 2, 3, 4, 0, 0, 0])


# ------------------------------------------------------------------------------- PointNet++


def test_set_abstraction_shapes_and_translation():
    rng = np.random.default_rng(5)
    pts, feat = cloud(rng, 2, 64), rng.normal(size=(2, 64, 5)).astype(np.float32)
    sa = SetAbstraction(16, 0.1, 8, (8, 12))
    params = jax.jit(sa.init)(jax.random.key(0), pts, feat)
    apply = jax.jit(sa.apply)
    xyz, f = apply(params, pts, feat)
    assert xyz.shape == (2, 16, 3) and f.shape == (2, 16, 12) and f.dtype == jnp.float32
    # Local levels see relative positions only: a translated cloud gives the same features.
    shift = np.array([0.3, -0.2, 0.5], np.float32)
    xyz2, f2 = apply(params, pts + shift, feat)
    np.testing.assert_allclose(xyz2, xyz + shift, atol=1e-5)
    np.testing.assert_allclose(f2, f, atol=1e-4)
    # ... but they see distances, not only directions (the LayerNorm-after-Dense trap): with one
    # ball holding the whole cloud, halving the cloud changes nothing but the offsets' lengths.
    sa1 = SetAbstraction(1, 10.0, 8, (8, 12))
    p1 = sa1.init(jax.random.key(1), pts[:, :8])
    f_full, f_half = (sa1.apply(p1, x)[1] for x in (pts[:, :8], pts[:, :8] * 0.5))
    assert np.abs(np.asarray(f_full) - np.asarray(f_half)).max() > 1e-2


def test_group_all_permutation_invariant_and_masks_padding():
    rng = np.random.default_rng(6)
    pts, feat = cloud(rng, 2, 40), rng.normal(size=(2, 40, 4)).astype(np.float32)
    sa = SetAbstraction(mlp=(8, 16), group_all=True)
    params = jax.jit(sa.init)(jax.random.key(0), pts, feat)
    apply = jax.jit(sa.apply)
    xyz, f = apply(params, pts, feat)
    assert xyz.shape == (2, 1, 3) and f.shape == (2, 1, 16)
    perm = rng.permutation(40)
    np.testing.assert_allclose(apply(params, pts[:, perm], feat[:, perm])[1], f, atol=1e-5)
    pad_pts = np.concatenate([pts, np.full((2, 7, 3), np.nan, np.float32)], 1)
    pad_feat = np.concatenate([feat, np.full((2, 7, 4), 9.0, np.float32)], 1)
    valid = jnp.asarray(np.arange(47)[None].repeat(2, 0) < 40)
    np.testing.assert_allclose(apply(params, pad_pts, pad_feat, valid)[1], f, atol=1e-5)
    grads = jax.grad(lambda p: apply(p, pad_pts, pad_feat, valid)[1].sum())(params)
    assert all(np.isfinite(np.asarray(g)).all() for g in jax.tree.leaves(grads))


@pytest.fixture(scope="module")
def ci_encoder():
    """The `ci` PointNet++, its parameters and a jitted apply that records each trace's shapes."""
    model = PointNetPP(PointNetConfig.ci())
    params = jax.jit(model.init)(jax.random.key(0), cloud(np.random.default_rng(9), 2, 64))
    traces = []

    @jax.jit
    def encode(params, pts, valid=None):
        traces.append(pts.shape)
        return model.apply(params, pts, valid)

    return model, params, encode, traces


def test_pointnet_ci_shapes_and_padding(ci_encoder):
    model, params, encode, _ = ci_encoder
    rng = np.random.default_rng(7)
    pts = cloud(rng, 2, 64)
    out = encode(params, pts)
    assert out.shape == (2, model.config.out_dim) and out.dtype == jnp.float32
    assert np.isfinite(np.asarray(out)).all()
    # Padding appended after the cloud changes nothing, even where it lies inside the balls.
    pad = pts[:, :16] + rng.normal(size=(2, 16, 3)).astype(np.float32) * 0.005
    padded = np.concatenate([pts, pad], 1)
    valid = jnp.asarray(np.arange(80)[None].repeat(2, 0) < 64)
    np.testing.assert_allclose(encode(params, padded, valid), out, atol=1e-4)


def test_pointnet_jit_does_not_retrace(ci_encoder):
    _, params, encode, traces = ci_encoder
    rng = np.random.default_rng(8)
    a = encode(params, cloud(rng, 2, 64))
    b = encode(params, cloud(rng, 2, 64))
    assert traces.count((2, 64, 3)) == 1 and not np.allclose(a, b)


def test_pointnet_full_parameter_count():
    shapes = jax.eval_shape(PointNetPP(PointNetConfig.full()).init, jax.random.key(0),
                            jax.ShapeDtypeStruct((2, 1024, 3), jnp.float32))
    n = sum(x.size for x in jax.tree.leaves(shapes))
    print(f"PointNetPP full preset: {n:,} parameters")
    assert 1.5e6 < n < 4e6
    out = jax.eval_shape(PointNetPP(PointNetConfig.full()).apply, shapes,
                         jax.ShapeDtypeStruct((2, 1024, 3), jnp.float32))
    assert out.shape == (2, 512)


def test_check_points():
    check_points(np.zeros((4, 3)))
    bad = np.zeros((1, 4, 3))
    bad[0, 1, 2] = np.nan
    for p, v in ((np.zeros((4, 2)), None), (np.zeros((0, 3)), None), (bad, None),
                 (np.zeros((2, 4, 3)), np.array([[1, 0, 0, 0], [0, 0, 0, 0]], bool))):
        with pytest.raises(ValueError):
            check_points(p, v)
    check_points(bad, np.array([[1, 0, 1, 1]], bool))  # NaN only in padding is fine
    with pytest.raises(ValueError):
        PointNetPP(PointNetConfig.ci()).init(jax.random.key(0), bad)


# ----------------------------------------------------------------------------------- gripper


@pytest.mark.parametrize("encoding", GRIPPER_ENCODINGS)
def test_gripper_encoder_every_encoding(encoding):
    desc = np.stack([FRANKA, WIDE, FRANKA * 1.5]).reshape(3, 12)
    gtype = np.array([0, 1, 2])
    z = np.array([0.11, 0.18, 0.15], np.float32)
    f = gripper_features(desc, gtype, z, encoding)
    assert f.shape == (3, gripper_feature_size(encoding))
    enc = GripperEncoder(encoding, width=64)
    params = enc.init(jax.random.key(0), desc, gtype, z)
    out = np.asarray(enc.apply(params, desc, gtype, z))
    assert out.shape == (3, 64) and out.dtype == np.float32
    # Every encoding tells these three grippers apart from the first step (at init), including a
    # uniformly scaled copy and offsets of the same sign, which a bias-free Dense + LayerNorm cannot.
    for i in range(3):
        for j in range(i):
            assert np.abs(out[i] - out[j]).max() > 1e-2, (encoding, i, j)
    batched = enc.apply(params, np.broadcast_to(desc, (2, 3, 12)), np.broadcast_to(gtype, (2, 3)),
                        np.broadcast_to(z, (2, 3)))
    assert batched.shape == (2, 3, 64)


def test_gripper_features_values():
    d = jnp.asarray(FRANKA)
    np.testing.assert_array_equal(gripper_features(d, encoding="open_box"), FRANKA[:6])
    np.testing.assert_allclose(gripper_features(d, encoding="z_offset"), [0.1 + 0.009])
    np.testing.assert_array_equal(gripper_features(d, 1, encoding="type_swept"), np.r_[0, 1, 0, FRANKA])
    shapes = jax.eval_shape(GripperEncoder().init, jax.random.key(0), jax.ShapeDtypeStruct((2, 12), jnp.float32))
    n = sum(x.size for x in jax.tree.leaves(shapes))
    assert 5.2e5 < n < 5.4e5  # the paper's MLP, about 0.53M


def test_gripper_features_errors_and_tracing():
    with pytest.raises(ValueError, match="unknown gripper encoding"):
        gripper_features(FRANKA, encoding="tsdf")
    with pytest.raises(ValueError, match="12"):
        gripper_features(FRANKA[:6])
    with pytest.raises(ValueError, match="NaN"):
        gripper_features(np.where(np.arange(12) == 3, np.nan, FRANKA))
    with pytest.raises(ValueError, match="needs gripper_type"):
        gripper_features(FRANKA, encoding="type_onehot")
    with pytest.raises(ValueError, match="gripper_type"):
        gripper_features(FRANKA, 3, encoding="type_onehot")
    with pytest.raises(ValueError, match="shape"):
        gripper_features(np.stack([FRANKA, WIDE]), np.array([0, 1, 2]), encoding="type_swept")
    # Inside jit the checks that need values are skipped, so the function stays traceable.
    out = jax.jit(lambda d: gripper_features(d, encoding="swept_volume"))(jnp.full(12, jnp.nan))
    assert np.isnan(np.asarray(out)).all()
