"""Property tests for gxjax's SE(3) helpers (float32, as the model runs)."""

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gxjax._src import se3

SETTINGS = settings(max_examples=60, deadline=None)

unit_axis = (
    st.tuples(*[st.floats(-1, 1)] * 3)
    .map(np.array)
    .filter(lambda a: np.linalg.norm(a) > 0.1)
    .map(lambda a: a / np.linalg.norm(a))
)
# Angles right at 0 and just above it get their own branches: the log map has a Taylor branch there.
angle = st.one_of(st.just(0.0), st.floats(0.0, 1e-3), st.floats(0.0, np.pi - 1e-4))
translation = st.tuples(*[st.floats(-0.5, 0.5)] * 3).map(np.array)


def rodrigues(axis, theta):
    """Rotation by theta about a unit axis, in float64."""
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(theta) * K + (1 - np.cos(theta)) * K @ K


def pose(R, t):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


f32 = np.float32
# Jitted once per shape: eager jaxlie compiles every primitive separately, which is slower here.
pose_to_vector = jax.jit(se3.pose_to_vector)
vector_to_pose = jax.jit(se3.vector_to_pose)
rotation_log = jax.jit(se3.rotation_log)
geodesic_angle = jax.jit(se3.geodesic_angle)
symmetric_min_rotation_error = jax.jit(se3.symmetric_min_rotation_error)


@SETTINGS
@given(unit_axis, angle, translation, st.floats(0.5, 5.0))
def test_pose_vector_round_trip(axis, theta, t, kappa):
    T = pose(rodrigues(axis, theta), t)
    v = pose_to_vector(jnp.asarray(T, f32), kappa)
    expected = np.concatenate([t * kappa, axis * theta / np.pi])
    np.testing.assert_allclose(v, expected, atol=2e-6)
    np.testing.assert_allclose(vector_to_pose(v, kappa), T, atol=2e-6)
    np.testing.assert_allclose(pose_to_vector(vector_to_pose(v, kappa), kappa), v, atol=2e-6)


@SETTINGS
@given(unit_axis, st.floats(1e-6, 1e-3))
def test_log_map_accurate_near_pi(axis, gap):
    # jaxlie 1.5.0's own SO3.log is off by up to 2e-5 rad in this range (it rounds the angle to pi).
    theta = np.pi - gap
    log = rotation_log(jnp.asarray(rodrigues(axis, theta), f32))
    np.testing.assert_allclose(log, axis * theta, atol=2e-6)


def test_log_map_tiny_angles_and_gradient_at_identity():
    for theta in (0.0, 1e-9, 1e-7, 1e-5, 2e-4):
        axis = np.array([0.6, -0.8, 0.0])
        np.testing.assert_allclose(
            rotation_log(jnp.asarray(rodrigues(axis, theta), f32)), axis * theta, atol=1e-9 + 1e-5 * theta
        )
    g = jax.jit(jax.grad(lambda R: se3.rotation_log(R).sum()))(jnp.eye(3))
    assert np.isfinite(g).all()


def test_batched_shapes_and_jit():
    key = jax.random.key(0)
    R = se3.random_rotation(key, (2, 5))
    T = jnp.zeros((2, 5, 4, 4)).at[..., :3, :3].set(R).at[..., 3, 3].set(1.0)
    v = se3.pose_to_vector(T, 2.0)
    assert v.shape == (2, 5, 6)
    np.testing.assert_allclose(pose_to_vector(T, 2.0), v, atol=1e-6)
    np.testing.assert_allclose(vector_to_pose(v, 2.0), T, atol=2e-6)
    assert geodesic_angle(R, R[:1]).shape == (2, 5)


@SETTINGS
@given(unit_axis, unit_axis, st.floats(0.0, np.pi), st.floats(0.0, np.pi))
def test_geodesic_angle_symmetric_and_known(axis1, axis2, theta1, theta2):
    R1 = rodrigues(axis1, theta1)
    R2 = R1 @ rodrigues(axis2, theta2)
    a12 = geodesic_angle(jnp.asarray(R1, f32), jnp.asarray(R2, f32))
    a21 = geodesic_angle(jnp.asarray(R2, f32), jnp.asarray(R1, f32))
    np.testing.assert_allclose(a12, a21, atol=1e-6)
    np.testing.assert_allclose(a12, theta2, atol=2e-6)


def test_geodesic_angle_gradient_finite_at_zero():
    g = jax.grad(se3.geodesic_angle)(jnp.eye(3), jnp.eye(3))
    assert np.isfinite(g).all()


@SETTINGS
@given(unit_axis, st.floats(0.0, np.pi), st.floats(-np.pi / 2, np.pi / 2), translation)
def test_symmetric_error_about_z(axis, theta, delta, t):
    R_gt = rodrigues(axis, theta)
    flipped = R_gt @ rodrigues(np.array([0.0, 0.0, 1.0]), np.pi)
    assert float(symmetric_min_rotation_error(jnp.asarray(flipped, f32), jnp.asarray(R_gt, f32))) < 2e-6
    # A turn of pi + delta about Z is |delta| away from the grasp (through the flip), not pi - |delta|.
    turned = R_gt @ rodrigues(np.array([0.0, 0.0, 1.0]), np.pi + delta)
    err = symmetric_min_rotation_error(jnp.asarray(turned, f32), jnp.asarray(R_gt, f32))
    np.testing.assert_allclose(err, abs(delta), atol=2e-6)
    np.testing.assert_allclose(
        geodesic_angle(jnp.asarray(turned, f32), jnp.asarray(R_gt, f32)), np.pi - abs(delta), atol=2e-6
    )
    np.testing.assert_allclose(
        se3.translation_error(jnp.asarray(pose(R_gt, t), f32), jnp.asarray(pose(turned, 0 * t), f32)),
        np.linalg.norm(t),
        atol=1e-6,
    )


def test_random_rotation_is_uniform():
    R = np.asarray(se3.random_rotation(jax.random.key(3), (20000,)), np.float64)
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-5)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-5)
    # Haar measure on SO(3): E[R] = 0, and the angle has density (1 - cos a) / pi, mean pi/2 + 2/pi.
    assert np.abs(R.mean(axis=0)).max() < 0.02
    angles = np.asarray(geodesic_angle(jnp.eye(3), jnp.asarray(R, f32)))
    assert abs(angles.mean() - (np.pi / 2 + 2 / np.pi)) < 0.02


def test_augmentation_keeps_relative_poses():
    k_rot, k_pose, k_pts, k_t = jax.random.split(jax.random.key(4), 4)
    R_aug = se3.random_rotation(k_rot)
    poses = jnp.zeros((7, 4, 4)).at[:, :3, :3].set(se3.random_rotation(k_pose, (7,)))
    poses = poses.at[:, :3, 3].set(0.2 * jax.random.normal(k_t, (7, 3))).at[:, 3, 3].set(1.0)
    points = 0.1 * jax.random.normal(k_pts, (50, 3))
    poses_aug = se3.apply_to_poses(R_aug, poses)
    points_aug = se3.apply_to_points(R_aug, points)

    def in_grasp_frames(T, p):  # (7, 50, 3): every point in every grasp's frame
        Rt = jnp.swapaxes(T[:, :3, :3], -1, -2)
        return jnp.einsum("gij,gpj->gpi", Rt, p[None] - T[:, None, :3, 3])

    np.testing.assert_allclose(
        in_grasp_frames(poses_aug, points_aug), in_grasp_frames(poses, points), atol=1e-5
    )
    # Rotation about the origin: the cloud's distances to the origin (its centring) are unchanged,
    # and the grasps stay valid rigid transforms.
    np.testing.assert_allclose(
        jnp.linalg.norm(points_aug, axis=-1), jnp.linalg.norm(points, axis=-1), atol=1e-6
    )
    np.testing.assert_allclose(jnp.linalg.det(poses_aug[:, :3, :3]), 1.0, atol=1e-5)
    assert not np.allclose(poses_aug, poses, atol=1e-3)
