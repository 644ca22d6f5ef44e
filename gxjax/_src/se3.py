"""SE(3) helpers: the 6-d diffusion pose vector, rotation metrics and rotation augmentation.

Conventions (shared/DESIGN.md, "Frames and units"): a grasp is `T_obj_grasp`, a 4x4 homogeneous
matrix in metres; +Z approaches, +X closes. Rotations are 3x3 matrices; jaxlie (quaternions wxyz,
MuJoCo's order) does the Lie-group work. Every function is pure and batched over leading axes.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import jaxlie
import numpy as np

# 180 degrees about the grasp's own Z: a symmetric two-finger grasp and its flip are the same grasp.
# numpy, not jnp: a jnp constant would start the XLA backend at import, before a multi-process run
# can call jax.distributed.initialize()
_FLIP_Z = np.diag(np.array([-1.0, -1.0, 1.0], np.float32))


def rotation_log(R: jax.Array) -> jax.Array:
    """so(3) log map (axis * angle) of rotation matrices.

    Args:
      R: (..., 3, 3) rotation matrices.

    Returns:
      (..., 3) rotation vectors in radians, angle in [0, pi].

    jaxlie 1.5.0's `SO3.log` snaps every angle within about 2e-5 rad of pi to exactly pi (a
    `|w| < eps` branch replaces `atan2` by pi / |xyz|), an error of up to 2e-5 rad where float32
    can resolve about 1e-7. This version keeps jaxlie's matrix-to-quaternion conversion (Day's
    largest-diagonal method, accurate in absolute terms at every angle) and takes the angle with
    `atan2` on the quaternion flipped to w >= 0, which needs no branch near pi; near 0 it uses the
    Taylor series of 2 atan(n / w) / n.
    """
    q = jaxlie.SO3.from_matrix(R).wxyz
    q = jnp.where(q[..., :1] < 0, -q, q)
    w, xyz = q[..., 0], q[..., 1:]
    n_sq = jnp.sum(xyz**2, axis=-1)
    small = n_sq < 1e-8
    # Substitutes keep both where-branches finite, so reverse-mode gradients stay NaN-free.
    n_safe = jnp.sqrt(jnp.where(small, 1.0, n_sq))
    w_safe = jnp.where(small, w, 1.0)
    factor = jnp.where(
        small,
        2.0 / w_safe - (2.0 / 3.0) * n_sq / w_safe**3,
        2.0 * jnp.arctan2(n_safe, w) / n_safe,
    )
    return factor[..., None] * xyz


def pose_to_vector(T: jax.Array, kappa: float | jax.Array) -> jax.Array:
    """Pose -> the generator's 6-d vector `[t * kappa, log(R) / pi]`.

    Args:
      T: (..., 4, 4) poses, translation in metres (in the point-cloud-mean-centred frame).
      kappa: translation scale, 1/m (REFERENCE.md: 1 / mean extent of positive grasp translations).

    Returns:
      (..., 6): dims 0:3 translation * kappa (unitless), dims 3:6 the so(3) log / pi (each in
      [-1, 1]). Nothing is clamped.
    """
    t = T[..., :3, 3] * kappa
    r = rotation_log(T[..., :3, :3]) / jnp.pi
    return jnp.concatenate([t, r], axis=-1)


def vector_to_pose(v: jax.Array, kappa: float | jax.Array) -> jax.Array:
    """Inverse of `pose_to_vector`.

    Args:
      v: (..., 6) pose vectors `[t * kappa, log(R) / pi]`; not clamped here, so rotation vectors
        longer than 1 wrap around through the exponential map.
      kappa: translation scale, 1/m.

    Returns:
      (..., 4, 4) poses, translation in metres.
    """
    R = jaxlie.SO3.exp(v[..., 3:] * jnp.pi).as_matrix()
    t = v[..., :3] / kappa
    top = jnp.concatenate([R, t[..., :, None]], axis=-1)
    bottom = jnp.broadcast_to(jnp.array([0.0, 0.0, 0.0, 1.0], v.dtype), top.shape[:-2] + (1, 4))
    return jnp.concatenate([top, bottom], axis=-2)


def geodesic_angle(R1: jax.Array, R2: jax.Array) -> jax.Array:
    """Geodesic distance on SO(3): the angle of `R1^T R2`.

    Args:
      R1, R2: (..., 3, 3) rotation matrices (broadcast against each other).

    Returns:
      (...) angles in radians, in [0, pi]; symmetric in its arguments.

    `arccos((tr - 1) / 2)` loses about sqrt(eps) near 0 and near pi and has an infinite gradient
    there; atan2 of the sine (from the skew part) and the cosine (from the trace) is accurate to
    about eps at every angle.
    """
    D = jnp.swapaxes(R1, -1, -2) @ R2
    cos = 0.5 * (jnp.trace(D, axis1=-2, axis2=-1) - 1.0)
    skew = jnp.stack(
        [D[..., 2, 1] - D[..., 1, 2], D[..., 0, 2] - D[..., 2, 0], D[..., 1, 0] - D[..., 0, 1]], axis=-1
    )
    sin_sq = 0.25 * jnp.sum(skew**2, axis=-1)
    # sqrt has an infinite gradient at 0 (identical rotations); substitute there.
    sin = jnp.where(sin_sq > 0, jnp.sqrt(jnp.where(sin_sq > 0, sin_sq, 1.0)), 0.0)
    return jnp.arctan2(sin, cos)


def translation_error(T1: jax.Array, T2: jax.Array) -> jax.Array:
    """Distance between the origins of two poses.

    Args:
      T1, T2: (..., 4, 4) poses in metres (broadcast against each other).

    Returns:
      (...) distances in metres.
    """
    d = T1[..., :3, 3] - T2[..., :3, 3]
    d_sq = jnp.sum(d**2, axis=-1)
    return jnp.where(d_sq > 0, jnp.sqrt(jnp.where(d_sq > 0, d_sq, 1.0)), 0.0)


def symmetric_min_rotation_error(R_pred: jax.Array, R_gt: jax.Array) -> jax.Array:
    """Rotation error for two-finger grippers symmetric about their approach axis Z.

    The grasp and its 180-degree turn about its own Z are the same grasp (shared/DESIGN.md), so
    the error is the smaller geodesic angle to `R_gt` and to `R_gt @ Rz(pi)`.

    Args:
      R_pred, R_gt: (..., 3, 3) rotation matrices (broadcast against each other).

    Returns:
      (...) angles in radians, in [0, pi].
    """
    return jnp.minimum(geodesic_angle(R_pred, R_gt), geodesic_angle(R_pred, R_gt @ _FLIP_Z))


def random_rotation(key: jax.Array, shape: tuple[int, ...] = ()) -> jax.Array:
    """Rotations drawn uniformly (Haar measure) on SO(3).

    Args:
      key: PRNG key.
      shape: leading batch shape.

    Returns:
      (*shape, 3, 3) rotation matrices.
    """
    return jaxlie.SO3.sample_uniform(key, batch_axes=tuple(shape)).as_matrix()


def apply_to_poses(R_aug: jax.Array, poses: jax.Array) -> jax.Array:
    """Rotate poses about the frame's origin: `T' = [R_aug, 0; 0, 1] @ T`.

    With `apply_to_points` using the same `R_aug`, this is the rotation augmentation of a point
    cloud and its grasps together. Rotating about the origin keeps a mean-centred cloud centred.

    Args:
      R_aug: (3, 3) rotation.
      poses: (..., 4, 4) poses in the same frame as the points, metres.

    Returns:
      (..., 4, 4) rotated poses.
    """
    H = jnp.eye(4, dtype=poses.dtype).at[:3, :3].set(R_aug)
    return H @ poses


def apply_to_points(R_aug: jax.Array, points: jax.Array) -> jax.Array:
    """Rotate points about the frame's origin: `p' = R_aug @ p` (the partner of `apply_to_poses`).

    Args:
      R_aug: (3, 3) rotation.
      points: (..., 3) points, metres.

    Returns:
      (..., 3) rotated points.
    """
    return points @ R_aug.T
