"""The antipodal expert (gxjax._src.antipodal): normals, pairs and the labeller's two constructions."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gxjax._src import antipodal

HALF = np.array([0.02, 0.03, 0.045])  # a 4 x 6 x 9 cm box
# opening 8 cm: pairs across x (4 cm) and y (6 cm) fit, across z (9 cm) they do not
DESCRIPTOR = np.array([0.08, 0.02, 0.04, 0.0, 0.0, 0.1, 0.04, 0.02, 0.04, 0.0, 0.0, 0.1], np.float32)
candidates = jax.jit(antipodal.antipodal_candidates, static_argnames="num")


def _box_cloud(n=1024, seed=0, half=HALF) -> np.ndarray:
    rng = np.random.default_rng(seed)
    p = rng.uniform(-1, 1, (n, 3)) * half
    face = rng.integers(0, 3, n)
    p[np.arange(n), face] = rng.choice([-1.0, 1.0], n) * half[face]
    return p.astype(np.float32)


def _to_base(poses, point):
    """(C, 3): `point` (C, 3) in each grasp's base frame."""
    inv = np.linalg.inv(np.asarray(poses, np.float64))
    return np.einsum("cij,cj->ci", inv[:, :3, :3], point) + inv[:, :3, 3]


def test_normals_point_out_of_a_sphere():
    rng = np.random.default_rng(0)
    p = rng.normal(size=(800, 3))
    p = (0.05 * p / np.linalg.norm(p, axis=1, keepdims=True)).astype(np.float32)
    normals, spacing = jax.jit(antipodal.cloud_normals)(jnp.asarray(p))
    radial = p / np.linalg.norm(p, axis=1, keepdims=True)
    assert np.mean(np.sum(np.asarray(normals) * radial, axis=1) > 0.98) > 0.97
    assert 0.0005 < float(spacing) < 0.01


def test_two_finger_pairs_close_across_the_faces_that_fit():
    cloud = _box_cloud()
    poses, valid = candidates(cloud, DESCRIPTOR, jnp.int32(0), jax.random.key(0), num=400)
    poses, valid = np.asarray(poses), np.asarray(valid)
    assert valid.mean() > 0.95
    rot = poses[valid, :3, :3]
    np.testing.assert_allclose(np.einsum("cji,cjk->cik", rot, rot), np.broadcast_to(np.eye(3), rot.shape), atol=1e-5)
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-5)
    closing = np.abs(rot[:, :, 0])
    along_a_face_normal = closing.max(axis=1) > np.cos(np.arctan(antipodal.MU))
    assert along_a_face_normal.mean() > 0.9  # the rest close across an edge, between tilted normals
    # x (4 cm) and y (6 cm) fit the 7.8 cm limit; z (9 cm) does not
    assert set(np.unique(np.argmax(closing[along_a_face_normal], axis=1))) == {0, 1}
    # the object fits between the fingers: its extent along the closing axis lies inside the open box
    ext, ctr = DESCRIPTOR[0:3], DESCRIPTOR[3:6]
    x = np.stack([_to_base(np.broadcast_to(T, (len(cloud), 4, 4)), cloud)[:, 0] for T in poses[valid]])
    inside = (x.min(axis=1) >= ctr[0] - 0.5 * ext[0] - 0.002) & (x.max(axis=1) <= ctr[0] + 0.5 * ext[0] + 0.002)
    assert inside.mean() > 0.9  # 0.93: pairs from points near an edge, whose estimated normal tilts


def test_palm_clearance_keeps_the_cloud_in_front_of_the_open_box_floor():
    cloud = _box_cloud()
    deep = DESCRIPTOR.copy()
    deep[2] = deep[8] = 0.12  # an open box deep enough to raise every candidate off the palm
    poses, valid = candidates(cloud, deep, jnp.int32(0), jax.random.key(3), num=200)
    poses, valid = np.asarray(poses)[np.asarray(valid)], np.asarray(valid)
    floor = deep[5] - 0.5 * deep[2]
    lowest = np.array([_to_base(np.broadcast_to(T, (len(cloud), 4, 4)), cloud)[:, 2].min() for T in poses])
    assert np.all(lowest >= floor + antipodal.PALM_CLEARANCE - 1e-4)


def test_an_opening_narrower_than_the_object_gives_no_candidates():
    narrow = DESCRIPTOR.copy()
    narrow[0] = 0.03  # the box's narrowest side is 4 cm
    for family in (0, antipodal.THREE_FINGER):
        poses, valid = candidates(_box_cloud(), narrow, jnp.int32(family), jax.random.key(0), num=64)
        assert not np.any(np.asarray(valid)) and np.all(np.isfinite(np.asarray(poses)))


def test_three_finger_thumb_sits_outside_the_object():
    cloud = _box_cloud()
    poses, valid = candidates(cloud, DESCRIPTOR, jnp.int32(antipodal.THREE_FINGER), jax.random.key(1), num=400)
    poses, valid = np.asarray(poses)[np.asarray(valid)], np.asarray(valid)
    assert valid.mean() > 0.95
    # the object lies between the thumb (+X) and the fingers (-X) of the open box
    ext, ctr = DESCRIPTOR[0:3], DESCRIPTOR[3:6]
    x = np.stack([_to_base(np.broadcast_to(T, (len(cloud), 4, 4)), cloud)[:, 0] for T in poses])
    assert np.mean(x.max(axis=1) <= ctr[0] + 0.5 * ext[0] + 0.002) > 0.9
    # 0.81: the span is measured along the ray from the thumb's contact (the labeller's rule), and
    # near an edge the object reaches further along the tilted X than along the ray
    assert np.mean(x.min(axis=1) >= ctr[0] - 0.5 * ext[0] - 0.002) > 0.75
    centre = _to_base(poses, np.zeros((len(poses), 3)))
    assert np.all(np.abs(centre[:, 0] - ctr[0]) <= 0.5 * antipodal.THUMB_SHIFT * ext[0] + 0.006)


@pytest.mark.parametrize("family", [0, antipodal.THREE_FINGER])
def test_candidates_are_a_function_of_the_key_and_vmap(family):
    cloud = jnp.asarray(_box_cloud())
    a = candidates(cloud, DESCRIPTOR, jnp.int32(family), jax.random.key(5), num=32)
    b = candidates(cloud, DESCRIPTOR, jnp.int32(family), jax.random.key(5), num=32)
    c = candidates(cloud, DESCRIPTOR, jnp.int32(family), jax.random.key(6), num=32)
    np.testing.assert_array_equal(np.asarray(a[0]), np.asarray(b[0]))
    assert not np.allclose(np.asarray(a[0]), np.asarray(c[0]))
    # both jitted, as `gxjax.sample` runs them: op-by-op they cost 20 s of primitive compiles. (The
    # same closure on both sides: jitted with the cloud as a constant, rounding differs from `candidates`
    # with it as an argument, enough to move a discrete pick.)
    keys = jax.random.split(jax.random.key(5), 2)
    one_call = lambda k: antipodal.antipodal_candidates(cloud, DESCRIPTOR, jnp.int32(family), k, 32)
    batched = jax.jit(jax.vmap(one_call))(keys)
    one = jax.jit(one_call)(keys[1])
    np.testing.assert_allclose(np.asarray(batched[0][1]), np.asarray(one[0]), atol=1e-5)


def test_a_cloud_with_repeated_points_still_gives_pairs():
    # `gxjax.sample` resamples a small cloud to the model's size with replacement
    cloud = _box_cloud(400)[np.random.default_rng(1).integers(0, 400, 1024)]
    assert float(jax.jit(antipodal.cloud_normals)(jnp.asarray(cloud))[1]) > 0.001
    _, valid = candidates(cloud, DESCRIPTOR, jnp.int32(0), jax.random.key(0), num=64)
    assert np.asarray(valid).mean() > 0.9


def test_closed_form_eigenvectors_match_eigh_and_handle_degenerate_patches():
    rng = np.random.default_rng(1)
    # flat 1 mm patches, thin along a random axis, as a surface's neighbourhoods are
    local = rng.normal(size=(400, 13, 3)) * np.array([1e-3, 6e-4, 2e-5])
    rot = np.linalg.qr(rng.normal(size=(400, 3, 3)))[0]
    patch = np.einsum("nij,nkj->nki", rot, local)
    centred = patch - patch.mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", centred, centred).astype(np.float32)
    eig = jax.jit(antipodal.smallest_eigenvectors)  # op by op, its primitives' compiles cost seconds
    closed = np.asarray(eig(jnp.asarray(cov)))
    exact = np.linalg.eigh(cov.astype(np.float64))[1][:, :, 0]
    assert np.all(np.abs(np.sum(closed * exact, axis=1)) > 0.9999)
    # points on a line: any unit vector across it; no points apart: +Z, never NaN
    line = np.outer(np.linspace(-1e-3, 1e-3, 13), [0.6, 0.8, 0.0])
    line_cov = (line.T @ line)[None].astype(np.float32)
    across = np.asarray(eig(jnp.asarray(line_cov)))[0]
    assert abs(np.linalg.norm(across) - 1.0) < 1e-5 and abs(across @ [0.6, 0.8, 0.0]) < 1e-4
    zero = np.asarray(eig(jnp.zeros((1, 3, 3))))[0]
    np.testing.assert_allclose(zero, [0.0, 0.0, 1.0])


def test_uniform_choice_draws_only_and_evenly_from_the_mask():
    mask = jnp.asarray(np.arange(50) % 5 == 2)
    u = jax.random.uniform(jax.random.key(0), (20000,))
    picks = np.asarray(antipodal.uniform_choice(u, mask))
    assert np.all(picks % 5 == 2)
    counts = np.bincount(picks, minlength=50)[2::5]
    assert counts.min() > 0.8 * 2000 and counts.max() < 1.2 * 2000
    empty = np.asarray(antipodal.uniform_choice(u[:10], jnp.zeros(50, bool)))
    assert np.all((empty >= 0) & (empty < 50))


@pytest.mark.parametrize("family", [0, antipodal.THREE_FINGER])
def test_a_larger_call_extends_a_smaller_ones_candidates(family):
    # what lets `sample_batch` pad its pairs to the largest family's count
    cloud = jnp.asarray(_box_cloud())
    few = candidates(cloud, DESCRIPTOR, jnp.int32(family), jax.random.key(3), num=16)
    many = candidates(cloud, DESCRIPTOR, jnp.int32(family), jax.random.key(3), num=48)
    np.testing.assert_allclose(np.asarray(many[0][:16]), np.asarray(few[0]), atol=1e-6)
    np.testing.assert_array_equal(np.asarray(many[1][:16]), np.asarray(few[1]))
