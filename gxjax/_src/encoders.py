"""Object and gripper encoders: a fixed-shape PointNet++ and the swept-volume gripper MLP.

Everything here is a pure function or a flax linen module with no mutable collections, so the
parameters are one plain pytree (orbax, `jax.sharding`) and `apply` needs no `mutable=`.

Normalisation. The official networks use BatchNorm (Conv2d/Linear without bias, then BN). We use
LayerNorm: BatchNorm's running statistics are mutable state that a pure train step would have to
thread through, its batch statistics couple the examples of a (sharded) batch, and the gripper MLP
would normalise over the few grippers of a batch (official_impl_notes.md, section 10). A per-example
norm has one trap BatchNorm does not: after a bias-free linear map, LayerNorm(W x) is blind to the
magnitude of x (an SA1 group would see only the directions of its neighbours; the gripper MLP only
the direction of the descriptor, every positive z offset alike). So the first Dense of each chain
keeps a bias that starts random rather than zero, and its inputs are brought to O(1) (relative xyz
divided by the ball radius; metres read as decimetres) so that bias does not drown them.
"""

from __future__ import annotations

import dataclasses

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

GRIPPER_TYPES = ("parallel_2f", "revolute_2f", "revolute_3f")
GRIPPER_ENCODINGS = ("swept_volume", "open_box", "type_onehot", "z_offset", "type_swept")

# Metric gripper features enter the MLP in decimetres: box sizes and depths of 2 cm to 20 cm become
# 0.2 to 2, the scale of the first layer's random bias (see the module docstring).
_METRIC_SCALE = 10.0
_FIRST_BIAS_INIT = nn.initializers.normal(stddev=1.0)


def _is_concrete(*xs) -> bool:
    return not any(isinstance(x, jax.core.Tracer) for x in xs if x is not None)


# ---------------------------------------------------------------------------------------------
# Sampling and grouping


# picks per compiled-loop iteration of `farthest_point_sample` on an accelerator: the first level's
# 256 picks took 2.0-2.4 ms at 1 and 1.4-1.7 ms at 8 (no faster at 32) on an H100 and an H200
# (BUILD_NOTES.md, twenty-third session); the CPU gains nothing from it and pays more compile (0.2 s
# for FPS alone, 1.3-2.7 s of a 2,000-grasp `gxjax.sample` compile: twenty-fourth session)
FPS_UNROLL_ACCELERATOR = 8


def farthest_point_sample(points, num: int, valid=None, unroll: int | None = None):
    """Farthest point sampling with fixed shapes.

    Args:
      points: (B, N, 3) float.
      num: number of points to pick (static).
      valid: (B, N) bool or None (all valid). Invalid (padding) points are never picked while a
        valid one exists; a cloud with no valid point at all is sampled as if every point were valid.
      unroll: picks per iteration of the compiled loop (static; the same result for any value). A
        GPU pays a fixed cost per loop iteration, which can dominate FPS's tiny per-pick work.
        None: 1 on a CPU backend, `FPS_UNROLL_ACCELERATOR` on an accelerator.

    Returns:
      (B, num) int32 indices into N. The first pick is the first valid point (index 0 without
      padding), the next is always the valid point farthest (Euclidean) from those already picked,
      ties going to the lowest index. Once every valid point is picked (num > valid count) the
      remaining picks repeat valid points.
    """
    points = jnp.asarray(points)
    if points.ndim != 3 or points.shape[-1] != 3:
        raise ValueError(f"points must be (B, N, 3), got {points.shape}")
    if num < 1:
        raise ValueError(f"num must be >= 1, got {num}")
    b, n, _ = points.shape
    valid = jnp.ones((b, n), bool) if valid is None else jnp.asarray(valid, bool)
    if valid.shape != (b, n):
        raise ValueError(f"valid must be {(b, n)}, got {valid.shape}")
    valid = valid | ~jnp.any(valid, axis=-1, keepdims=True)

    start = jnp.argmax(valid, axis=-1).astype(jnp.int32)
    # Invalid points sit at -1 so argmax reaches them only if no valid distance (>= 0) exists.
    dist = jnp.where(valid, jnp.inf, -1.0).astype(points.dtype)
    idx = jnp.zeros((b, num), jnp.int32).at[:, 0].set(start)

    def body(i, carry):
        idx, dist, last = carry
        last_pt = jnp.take_along_axis(points, last[:, None, None], axis=1)
        d = jnp.sum((points - last_pt) ** 2, axis=-1)
        dist = jnp.where(valid, jnp.minimum(dist, d), dist)
        nxt = jnp.argmax(dist, axis=-1).astype(jnp.int32)
        return idx.at[:, i].set(nxt), dist, nxt

    if unroll is None:
        unroll = 1 if jax.default_backend() == "cpu" else FPS_UNROLL_ACCELERATOR
    idx, _, _ = lax.fori_loop(1, num, body, (idx, dist, start), unroll=max(1, min(int(unroll), num - 1)))
    return idx


def ball_query(points, centroids, radius: float, num_samples: int, valid=None):
    """The first `num_samples` points (in index order) strictly within `radius` of each centroid.

    Args:
      points: (B, N, 3) float.
      centroids: (B, M, 3) float, same units as `points`.
      radius: ball radius, in the units of `points`.
      num_samples: K, neighbours per centroid (static).
      valid: (B, N) bool or None; invalid points are never returned while a valid one exists.

    Returns:
      (B, M, K) int32 indices into N. PointNet++ padding: when fewer than K points are in the ball,
      the remaining slots repeat the first one found; when none is, every slot holds the nearest
      (valid) point, so each group is a real point and needs no mask downstream.
    """
    points = jnp.asarray(points)
    centroids = jnp.asarray(centroids)
    if points.ndim != 3 or points.shape[-1] != 3:
        raise ValueError(f"points must be (B, N, 3), got {points.shape}")
    if centroids.ndim != 3 or centroids.shape[-1] != 3 or centroids.shape[0] != points.shape[0]:
        raise ValueError(f"centroids must be (B, M, 3) with B = {points.shape[0]}, got {centroids.shape}")
    if num_samples < 1:
        raise ValueError(f"num_samples must be >= 1, got {num_samples}")
    b, n, _ = points.shape
    valid = jnp.ones((b, n), bool) if valid is None else jnp.asarray(valid, bool)
    valid = valid | ~jnp.any(valid, axis=-1, keepdims=True)

    d2 = jnp.sum((centroids[:, :, None, :] - points[:, None, :, :]) ** 2, axis=-1)  # (B, M, N)
    inside = (d2 < radius * radius) & valid[:, None, :]
    # The k smallest indices inside the ball: outside points get the key n, which sorts last.
    key = jnp.where(inside, jnp.arange(n, dtype=jnp.int32), n)
    k = min(num_samples, n)
    idx = -lax.top_k(-key, k)[0]
    if k < num_samples:
        idx = jnp.concatenate([idx, jnp.repeat(idx[..., :1], num_samples - k, axis=-1)], axis=-1)
    count = jnp.sum(inside, axis=-1, keepdims=True)
    idx = jnp.where(jnp.arange(num_samples) < count, idx, idx[..., :1])
    nearest = jnp.argmin(jnp.where(valid[:, None, :], d2, jnp.inf), axis=-1).astype(jnp.int32)
    return jnp.where(count > 0, idx, nearest[..., None]).astype(jnp.int32)


def _gather(x, idx):
    """x (B, N, C), idx (B, ...) -> (B, ..., C)."""
    return jax.vmap(lambda xb, ib: xb[ib])(x, idx)


# ---------------------------------------------------------------------------------------------
# PointNet++


class SetAbstraction(nn.Module):
    """One PointNet++ set-abstraction level (single scale).

    FPS picks `num_centroids` centroids, a ball query takes `num_samples` neighbours of each, every
    neighbour's xyz relative to its centroid (divided by `radius`) is concatenated with its features,
    a shared MLP (Dense, LayerNorm, ReLU per layer) runs on each, and a max over the group pools it.
    With `group_all` the whole cloud is one group around the origin and the xyz are absolute
    (the PointNet++ convention), so that level sees where points are, not only their local shape.

    Attributes:
      num_centroids, radius, num_samples: unused (leave None) when `group_all`.
      mlp: output widths of the shared MLP layers.
    """

    num_centroids: int | None = None
    radius: float | None = None
    num_samples: int | None = None
    mlp: tuple[int, ...] = ()
    group_all: bool = False

    @nn.compact
    def __call__(self, xyz, features=None, valid=None, centre_idx=None):
        """xyz (B, N, 3), features (B, N, C) or None, valid (B, N) bool or None, centre_idx
        (B, num_centroids) int or None: the FPS picks, when the caller computed them already.

        Returns (new_xyz, new_features): (B, M, 3) and (B, M, mlp[-1]); M = 1 with `group_all`,
        whose new_xyz is the origin. Without `group_all` every output row is a real centroid.
        """
        if not self.mlp:
            raise ValueError("SetAbstraction needs at least one MLP width")
        b = xyz.shape[0]
        keep = None
        if self.group_all:
            grouped = xyz[:, None]
            new_xyz = jnp.zeros((b, 1, 3), xyz.dtype)
            if features is not None:
                grouped = jnp.concatenate([grouped, features[:, None]], axis=-1)
            if valid is not None:
                # Only group-all can meet padding (ball-query groups hold valid points alone). Zero it
                # as well as masking the max: NaN padding would otherwise reach the weight gradients.
                keep = jnp.asarray(valid, bool)
                keep = (keep | ~jnp.any(keep, axis=-1, keepdims=True))[:, None, :, None]
                grouped = jnp.where(keep, grouped, 0.0)
        else:
            if not (self.num_centroids and self.radius and self.num_samples):
                raise ValueError("num_centroids, radius and num_samples must be positive without group_all")
            if centre_idx is None:
                centre_idx = farthest_point_sample(xyz, self.num_centroids, valid)
            new_xyz = _gather(xyz, centre_idx)
            nbr = ball_query(xyz, new_xyz, self.radius, self.num_samples, valid)
            grouped = (_gather(xyz, nbr) - new_xyz[:, :, None]) / self.radius
            if features is not None:
                grouped = jnp.concatenate([grouped, _gather(features, nbr)], axis=-1)

        h = grouped
        for i, width in enumerate(self.mlp):
            h = nn.Dense(width, use_bias=i == 0, bias_init=_FIRST_BIAS_INIT)(h)
            h = nn.relu(nn.LayerNorm()(h))
        if keep is not None:
            h = jnp.where(keep, h, -jnp.inf)
        return new_xyz, jnp.max(h, axis=2)


@dataclasses.dataclass(frozen=True)
class PointNetConfig:
    """PointNet++ (single-scale grouping) object encoder; `full()` is the paper's network.

    Two radius levels then one group-all level, then a head of Dense layers (ReLU between them,
    linear last). Radii are in the units of the encoder's input: kappa-scaled metres.
    """

    num_centroids: tuple[int, int] = (256, 64)
    radii: tuple[float, float] = (0.02, 0.04)
    num_samples: tuple[int, int] = (64, 128)
    sa_mlps: tuple[tuple[int, ...], tuple[int, ...], tuple[int, ...]] = ((64, 128), (128, 256), (256, 512))
    head: tuple[int, ...] = (1024, 1024, 512)

    @classmethod
    def ci(cls) -> PointNetConfig:
        """Tiny (about 11K parameters, 32-d output), for CPU tests."""
        return cls(num_centroids=(32, 8), num_samples=(8, 16), sa_mlps=((8, 16), (16, 32), (32, 64)),
                   head=(64, 32))

    @classmethod
    def small(cls) -> PointNetConfig:
        """Half the centroids and widths of `full`: about 0.33M parameters, 256-d output."""
        return cls(num_centroids=(128, 32), num_samples=(32, 64), sa_mlps=((32, 64), (64, 128), (128, 256)),
                   head=(512, 256))

    @classmethod
    def full(cls) -> PointNetConfig:
        """The paper's encoder (REFERENCE.md, "Generator"): about 2.4M parameters, 512-d output."""
        return cls()

    @property
    def out_dim(self) -> int:
        return self.head[-1]


class PointNetPP(nn.Module):
    """PointNet++ object encoder: (B, N, 3) points -> (B, out_dim) embedding.

    Input: the object cloud centred on its mean and multiplied by kappa. The radii (paper: 0.02 and
    0.04) apply to that kappa-scaled cloud, as in the official code (official_impl_notes.md, 1.3).
    Local levels see relative positions only, so their features do not move with the cloud; the
    group-all level sees absolute positions, so the embedding depends on the centring.
    """

    config: PointNetConfig = PointNetConfig()

    @nn.compact
    def __call__(self, points, valid=None, centres=None):
        """points (B, N, 3) float, valid (B, N) bool or None, centres: `fps_centres(points, config,
        valid)` or None (computed here) -> (B, config.out_dim)."""
        points = jnp.asarray(points)
        if points.ndim != 3 or points.shape[-1] != 3:
            raise ValueError(f"points must be (B, N, 3), got {points.shape}")
        if _is_concrete(points, valid):
            check_points(points, valid)
        cfg = self.config
        first, second = (None, None) if centres is None else centres
        xyz, feat = SetAbstraction(cfg.num_centroids[0], cfg.radii[0], cfg.num_samples[0], cfg.sa_mlps[0])(
            points, None, valid, first)
        # Centroids come from valid points only, so no mask is needed after the first level.
        xyz, feat = SetAbstraction(cfg.num_centroids[1], cfg.radii[1], cfg.num_samples[1], cfg.sa_mlps[1])(
            xyz, feat, None, second)
        _, feat = SetAbstraction(mlp=cfg.sa_mlps[2], group_all=True)(xyz, feat)
        h = feat[:, 0]
        for i, width in enumerate(cfg.head):
            h = nn.Dense(width)(h)
            if i < len(cfg.head) - 1:
                h = nn.relu(h)
        return h


def fps_centres(points, config: PointNetConfig, valid=None):
    """The farthest-point picks of both radius levels of `PointNetPP(config)` on `points`, as it
    makes them: ((B, num_centroids[0]), (B, num_centroids[1])) int32, the second indexing the first
    level's centroids.

    FPS needs no weights and is the encoder's only sequential part, so two encoders of the same
    centroid counts can share one pass (`gxjax.sample` scores with the discriminator what the
    generator sampled, on the same cloud). The picks do not change with a uniform scale or a shift
    of the cloud but for float rounding, and are exactly the encoder's own on the cloud given here.
    """
    first = farthest_point_sample(points, config.num_centroids[0], valid)
    second = farthest_point_sample(_gather(jnp.asarray(points), first), config.num_centroids[1])
    return first, second


def check_points(points, valid=None) -> None:
    """Raise ValueError unless `points` is a usable (N, 3) or (B, N, 3) cloud (numpy, API edge).

    Rejects a wrong shape, an empty cloud (N = 0, B = 0, or no valid point in some cloud) and
    NaN/inf coordinates among the valid points.
    """
    p = np.asarray(points)
    if p.ndim not in (2, 3) or p.shape[-1] != 3:
        raise ValueError(f"points must be (N, 3) or (B, N, 3), got shape {p.shape}")
    if p.size == 0:
        raise ValueError(f"empty point cloud, shape {p.shape}")
    v = np.ones(p.shape[:-1], bool) if valid is None else np.asarray(valid, bool)
    if v.shape != p.shape[:-1]:
        raise ValueError(f"valid must have shape {p.shape[:-1]}, got {v.shape}")
    if not v.any(axis=-1).all():
        raise ValueError("a point cloud has no valid point")
    if not np.isfinite(p[v]).all():
        raise ValueError("point cloud has NaN or inf coordinates")


# ---------------------------------------------------------------------------------------------
# Gripper encoder


def gripper_feature_size(encoding: str) -> int:
    """Width F of `gripper_features(..., encoding)`."""
    sizes = {"swept_volume": 12, "open_box": 6, "type_onehot": 3, "z_offset": 1, "type_swept": 15}
    if encoding not in sizes:
        raise ValueError(f"unknown gripper encoding {encoding!r}; choose from {GRIPPER_ENCODINGS}")
    return sizes[encoding]


def gripper_features(descriptor, gripper_type=None, z_offset=None, encoding: str = "swept_volume"):
    """The gripper's conditioning vector for one of the paper's encodings.

    Args:
      descriptor: (..., 12) swept-volume descriptor `[ext_open, ctr_open, ext_half, ctr_half]`,
        metres, gripper base frame.
      gripper_type: (...,) int index into GRIPPER_TYPES; needed by "type_onehot" and "type_swept".
        Inside jit an out-of-range index gives an all-zero one-hot.
      z_offset: (...,) fingertip depth along +Z, metres (the retargeting offset); "z_offset" only.
        None uses the top face of the open box, ctr_open.z + ext_open.z / 2 (the official
        params-only default).
      encoding: "swept_volume" (12-d, default), "open_box" (the open box, 6-d), "type_onehot"
        (3-d), "z_offset" (1-d), "type_swept" (one-hot then the 12-d descriptor, 15-d).

    Returns:
      (..., F) float; metric entries in metres, F = gripper_feature_size(encoding).
    """
    gripper_feature_size(encoding)  # rejects an unknown encoding first
    descriptor = jnp.asarray(descriptor)
    if descriptor.ndim < 1 or descriptor.shape[-1] != 12:
        raise ValueError(f"descriptor must be (..., 12), got shape {descriptor.shape}")
    lead = descriptor.shape[:-1]
    needs_type = encoding in ("type_onehot", "type_swept")
    if needs_type and gripper_type is None:
        raise ValueError(f"encoding {encoding!r} needs gripper_type")
    for name, x in (("gripper_type", gripper_type if needs_type else None),
                    ("z_offset", z_offset if encoding == "z_offset" else None)):
        if x is not None and jnp.shape(x) != lead:
            raise ValueError(f"{name} must have shape {lead} to match the descriptor, got {jnp.shape(x)}")
    if _is_concrete(descriptor) and not np.isfinite(np.asarray(descriptor)).all():
        raise ValueError("gripper descriptor has NaN or inf entries")
    if encoding == "z_offset" and z_offset is not None and _is_concrete(z_offset) \
            and not np.isfinite(np.asarray(z_offset)).all():
        raise ValueError("z_offset has NaN or inf entries")
    if needs_type and _is_concrete(gripper_type):
        t = np.asarray(gripper_type)
        if not np.issubdtype(t.dtype, np.integer) or ((t < 0) | (t >= len(GRIPPER_TYPES))).any():
            raise ValueError(f"gripper_type must be integers in [0, {len(GRIPPER_TYPES)}), got {t}")

    dtype = descriptor.dtype if jnp.issubdtype(descriptor.dtype, jnp.floating) else jnp.float32
    descriptor = descriptor.astype(dtype)
    if encoding == "swept_volume":
        out = descriptor
    elif encoding == "open_box":
        out = descriptor[..., :6]
    elif encoding == "z_offset":
        z = descriptor[..., 5] + 0.5 * descriptor[..., 2] if z_offset is None else jnp.asarray(z_offset, dtype)
        out = z[..., None]
    else:
        onehot = jax.nn.one_hot(jnp.asarray(gripper_type), len(GRIPPER_TYPES), dtype=dtype)
        out = onehot if encoding == "type_onehot" else jnp.concatenate([onehot, descriptor], axis=-1)
    return out


def _metric_mask(encoding: str) -> np.ndarray:
    """(F,) 1 where gripper_features(..., encoding) holds metres, 0 for one-hot entries."""
    if encoding in ("type_onehot", "type_swept"):
        return np.r_[np.zeros(3), np.ones(gripper_feature_size(encoding) - 3)]
    return np.ones(gripper_feature_size(encoding))


class GripperEncoder(nn.Module):
    """Gripper embedding: gripper_features -> Dense, LN, ReLU -> Dense, LN, ReLU -> Dense.

    The paper's 3-layer MLP (12 -> 512 -> 512 -> 512) with LayerNorm for BatchNorm; the last
    layer is linear, as in the official MLP. Metric inputs are read in decimetres.
    """

    encoding: str = "swept_volume"
    width: int = 512

    @nn.compact
    def __call__(self, descriptor, gripper_type=None, z_offset=None):
        """descriptor (..., 12) metres, gripper_type (...,) int, z_offset (...,) metres -> (..., width).

        See `gripper_features` for which encodings use which inputs.
        """
        f = gripper_features(descriptor, gripper_type, z_offset, self.encoding)
        scale = 1.0 + (_METRIC_SCALE - 1.0) * _metric_mask(self.encoding)
        h = f * jnp.asarray(scale, f.dtype)
        h = nn.relu(nn.LayerNorm()(nn.Dense(self.width, bias_init=_FIRST_BIAS_INIT)(h)))
        h = nn.relu(nn.LayerNorm()(nn.Dense(self.width)(h)))
        return nn.Dense(self.width)(h)
