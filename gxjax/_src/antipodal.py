"""The antipodal expert (ours): the labeller's antipodal and thumb candidates, built from the point cloud.

Why: the discriminator is trained on the labeller's candidates (`mjx_label.sample_candidates`:
antipodal pairs for two-finger hands, a thumb against the far side for three-finger ones), and on
held-out objects it ranks those better than the generator's own samples (AUROC 0.74-0.80 against
0.60-0.62, BUILD_NOTES.md twentieth session). The labeller needs the mesh; this expert rebuilds the
same construction from the cloud the model sees, so `gxjax.sample` can offer such candidates to the
discriminator beside the diffusion and bounding-box experts (planner "moe_antipodal").

Conventions as in `experts` (shared/DESIGN.md): metres; a grasp is `T_frame_grasp` of the gripper
base frame (+Z approaches, +X closes); the descriptor's open box `(ext_open, ctr_open)` =
`descriptor[0:3], descriptor[3:6]` is the region the open fingers sweep, `ext_open[0]` the opening.

Normals: the smallest principal axis of each point's `NEIGHBOURS` nearest cloud points, turned to
point away from the cloud's centroid (a guess that holds on convex parts; a cloud has no inside).
Pairs: from every point p1 a ray along -n1 (into the object); its exit p2 is the nearest cloud point
ahead of p1 by more than `MIN_WIDTH` within `LINE_RADIUS` x the cloud's median neighbour spacing of
the ray, among those whose own normal lies within 60 degrees of the ray (an exit, not p1's own
surface nor a side face the ray grazes).
  two-finger  the pair is kept when the closing axis x = (p2 - p1) / |p2 - p1| lies in the
              friction cone (`MU`) of both normals and |p2 - p1| < opening - `STROKE_MARGIN`; a
              candidate is a kept pair, a uniform roll about x, and one of `DEPTH_FRACTIONS` of the
              open box's depth for the pair's midpoint, raised so the cloud clears the open box's
              floor by `PALM_CLEARANCE` where the box allows (the labeller's rule).
  three-finger (family "revolute_3f") the thumb (+X) sits outside p1: X is n1 tilted by up to
              `THUMB_JITTER`, a uniform roll about X; the span's midpoint goes to the open box's
              centre shifted along X by up to `THUMB_SHIFT` of the spare opening, at a uniform depth
              within `THUMB_DEPTH` of the open box's z extent; kept when the span is below the opening.
Every array has a static shape (P x P for the pairs), so the expert jits and vmaps; a cloud with no
valid pair (a single-view cloud of a wide object) gives candidates that are all invalid.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from gxjax._src import experts

NEIGHBOURS = 12  # points per normal estimate (PCA)
LINE_RADIUS = 2.0  # a ray's hit: within this many median neighbour spacings of the ray
EXIT_COS = 0.5  # an exit's normal lies within 60 degrees of the ray
MU = 0.5  # friction coefficient of the antipodal cone (the labeller's)
MIN_WIDTH = 0.002  # m: narrower pairs are artefacts
STROKE_MARGIN = 0.002  # m: pairs this much narrower than the opening
DEPTH_FRACTIONS = (-0.375, -0.125, 0.125, 0.375)  # two-finger depths, fractions of the open box's z extent
PALM_CLEARANCE = 0.002  # m: the cloud stays this far in front of the open box's floor (two-finger)
THUMB_SHIFT = 0.5  # three-finger: the span's midpoint moves up to this share of the spare opening along X
THUMB_JITTER = float(np.deg2rad(5.0))  # rad: tilt of the three-finger closing axis off the normal
THUMB_DEPTH = (-0.5, 0.5)  # three-finger: the span's midpoint depth, fractions of the open box's z extent
THREE_FINGER = 2  # `sample.FAMILIES.index("revolute_3f")`: the thumb construction
# bumped whenever a key's candidates change, so evaluation caches (`experiments.evaluate`'s
# model identity) do not reuse older ones; 2: per-candidate draws (twenty-seventh session)
CANDIDATES_VERSION = 2


def square_distances(points: jax.Array) -> jax.Array:
    """(P, P) squared distances (m^2) between the rows of `points` (P, 3)."""
    sq = jnp.sum(points**2, axis=1)
    return jnp.maximum(sq[:, None] + sq[None, :] - 2.0 * points @ points.T, 0.0)


def smallest_eigenvectors(cov: jax.Array) -> jax.Array:
    """Unit eigenvectors (N, 3) of the smallest eigenvalue of symmetric PSD matrices `cov` (N, 3, 3).

    Closed form, not `jnp.linalg.eigh`: the eigenvalue from the trigonometric solution of the
    characteristic cubic, the vector as the longest cross product of two rows of `cov - lambda I`.
    8x faster for 2,048 matrices on the 2-core CPU (0.41 against 3.19 ms; BUILD_NOTES.md,
    twenty-seventh session). Where the two smallest eigenvalues coincide (a neighbourhood along a
    line) any vector across the line is returned; a zero matrix gives +Z.
    """
    # scaled to unit mean eigenvalue: the entries are ~1e-6 m^2, the cubic's terms their cubes
    scale = jnp.trace(cov, axis1=1, axis2=2)[:, None, None] / 3.0
    c = cov / jnp.maximum(scale, 1e-30)
    eye = jnp.eye(3, dtype=c.dtype)
    q = jnp.trace(c, axis1=1, axis2=2) / 3.0
    off = c[:, 0, 1] ** 2 + c[:, 0, 2] ** 2 + c[:, 1, 2] ** 2
    diag = (c[:, 0, 0] - q) ** 2 + (c[:, 1, 1] - q) ** 2 + (c[:, 2, 2] - q) ** 2
    p = jnp.sqrt((diag + 2.0 * off) / 6.0)
    b = (c - q[:, None, None] * eye) / jnp.maximum(p, 1e-30)[:, None, None]
    phi = jnp.arccos(jnp.clip(jnp.linalg.det(b) / 2.0, -1.0, 1.0)) / 3.0
    smallest = q + 2.0 * p * jnp.cos(phi + 2.0 * jnp.pi / 3.0)
    m = c - smallest[:, None, None] * eye
    crosses = jnp.stack([jnp.cross(m[:, 0], m[:, 1]), jnp.cross(m[:, 0], m[:, 2]), jnp.cross(m[:, 1], m[:, 2])], 1)
    lengths = jnp.linalg.norm(crosses, axis=2)
    best = jnp.argmax(lengths, axis=1)
    vector = jnp.take_along_axis(crosses, best[:, None, None], 1)[:, 0]
    length = jnp.take_along_axis(lengths, best[:, None], 1)
    # rank 1 (a line): every cross product vanishes; a vector across the row that remains
    row = jnp.take_along_axis(m, jnp.argmax(jnp.linalg.norm(m, axis=2), axis=1)[:, None, None], 1)[:, 0]
    row_length = jnp.linalg.norm(row, axis=1, keepdims=True)
    across = _perpendicular(row / jnp.maximum(row_length, 1e-30))[0]
    return jnp.where(length > 1e-6, vector / jnp.maximum(length, 1e-30),
                     jnp.where(row_length > 1e-6, across, jnp.array([0.0, 0.0, 1.0], c.dtype)))


def cloud_normals(points: jax.Array, neighbours: int = NEIGHBOURS,
                  d2: jax.Array | None = None) -> tuple[jax.Array, jax.Array]:
    """Unit normals of a cloud and its spacing.

    Args:
      points: (P, 3) metres.
      neighbours: points per PCA estimate (P > neighbours).
      d2: (P, P) `square_distances(points)`, when the caller has them.

    Returns:
      normals: (P, 3) unit, pointing away from the cloud's centroid.
      spacing: () m, the median distance from a point to its nearest other point (copies of a
        point do not count).
    """
    d2 = square_distances(points) if d2 is None else d2
    # a cloud resampled with replacement repeats points: its copies are no neighbours (they left
    # the spacing at 0, so no ray hit anything, and the PCA with too few distinct points)
    distinct = jnp.where(d2 > 1e-12, d2, jnp.inf)
    idx = lax.top_k(-distinct, neighbours)[1]
    nb = jnp.concatenate([points[:, None], points[idx]], axis=1)
    centred = nb - jnp.mean(nb, axis=1, keepdims=True)
    normals = smallest_eigenvectors(jnp.einsum("pki,pkj->pij", centred, centred))
    outward = jnp.sum(normals * (points - jnp.mean(points, axis=0)), axis=1) >= 0.0
    normals = jnp.where(outward[:, None], normals, -normals)
    # from the gathered neighbours, not top_k's values: using those made the call 20x slower on the
    # CPU (0.38 s against 0.02 s for 1,024 points); the median as order statistics (`experts`)
    spacing = experts.lower_quantile(jnp.linalg.norm(nb[:, 1] - points, axis=1), 0.5)
    return normals, spacing


def exits(points: jax.Array, normals: jax.Array, radius: jax.Array, d2: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Each point's ray exit (module docstring, "Pairs").

    Args:
      points, normals: (P, 3); radius: () m, the ray's thickness; d2: (P, P) `square_distances(points)`.

    Returns:
      exit: (P,) int32 index of the exit point (0 where there is none);
      width: (P,) m, the distance along the ray to it (inf where there is none).
    """
    inward = -normals
    ahead = inward @ points.T - jnp.sum(inward * points, axis=1)[:, None]  # (P, P) along ray i to point j
    off_ray = d2 - ahead**2
    # point j's normal points along ray i, within 60 degrees: an exit (at 90 degrees, points of a side
    # face within the radius of a ray along a box's edge passed for exits, the span a few mm)
    faces_along = inward @ normals.T > EXIT_COS
    hit = (ahead > MIN_WIDTH) & (off_ray <= radius**2) & faces_along
    distance = jnp.where(hit, ahead, jnp.inf)
    exit_index = jnp.argmin(distance, axis=1).astype(jnp.int32)
    return exit_index, jnp.min(distance, axis=1)


def _perpendicular(x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Two unit vectors (C, 3) completing each unit row of x (C, 3) to an orthonormal basis."""
    helper = jnp.where(jnp.abs(x[:, :1]) < 0.9, jnp.array([[1.0, 0.0, 0.0]]), jnp.array([[0.0, 1.0, 0.0]]))
    u = jnp.cross(x, helper)
    u = u / jnp.linalg.norm(u, axis=1, keepdims=True)
    return u, jnp.cross(x, u)


def _frames(x: jax.Array, roll: jax.Array) -> jax.Array:
    """Rotations (C, 3, 3) with columns [x, y, z]: z the roll-th perpendicular of unit x (C, 3), y = z x x."""
    u, v = _perpendicular(x)
    z = jnp.cos(roll)[:, None] * u + jnp.sin(roll)[:, None] * v
    return jnp.stack([x, jnp.cross(z, x), z], axis=2)


def _poses(rot: jax.Array, point: jax.Array, local: jax.Array) -> jax.Array:
    """Poses (C, 4, 4) whose base frame maps `local` (C, 3) onto `point` (C, 3)."""
    translation = point - jnp.einsum("cij,cj->ci", rot, local)
    top = jnp.concatenate([rot, translation[:, :, None]], axis=2)
    bottom = jnp.broadcast_to(jnp.array([0.0, 0.0, 0.0, 1.0], rot.dtype), (rot.shape[0], 1, 4))
    return jnp.concatenate([top, bottom], axis=1)


def uniform_choice(u: jax.Array, mask: jax.Array) -> jax.Array:
    """Indices (C,) int32, one per uniform `u` (C,) in [0, 1), uniform over the True entries of
    `mask` (P,); with none True, indices < P that the caller must treat as invalid.

    By the inverse of the mask's running count, not `jax.random.categorical` over masked logits:
    that draws C x P Gumbel variates, 23 of the expert's 35 ms on the 2-core CPU (1,024 points,
    500 candidates; BUILD_NOTES.md, twenty-seventh session)."""
    counts = jnp.cumsum(mask.astype(jnp.int32))
    total = jnp.maximum(counts[-1], 1)
    rank = jnp.minimum(jnp.floor(u * total).astype(jnp.int32), total - 1)
    return jnp.minimum(jnp.searchsorted(counts, rank, side="right"), mask.shape[0] - 1).astype(jnp.int32)


def candidate_uniforms(key: jax.Array, num: int, draws: int) -> jax.Array:
    """(num, draws) uniforms in [0, 1), row i drawn from fold_in(key, i): candidate i is the same
    whatever `num`, so a call that asks for more candidates (a batch padded to its largest count,
    `sample.antipodal_count`) extends a smaller call's rows instead of redrawing them."""
    return jax.vmap(lambda i: jax.random.uniform(jax.random.fold_in(key, i), (draws,)))(jnp.arange(num))


def antipodal_candidates(points: jax.Array, descriptor: jax.Array, family: jax.Array, key: jax.Array,
                         num: int) -> tuple[jax.Array, jax.Array]:
    """`num` antipodal (two-finger) or thumb (three-finger) candidates from a cloud (module docstring).

    Args:
      points: (P, 3) metres, the cloud in the caller's frame.
      descriptor: (12,) the gripper descriptor (only the open box is used).
      family: () int32, `sample.FAMILIES` index: `THREE_FINGER` builds thumb grasps, any other
        antipodal pairs.
      key: PRNG key; num: candidates (static); row i depends on (key, i) only (`candidate_uniforms`).

    Returns:
      poses: (num, 4, 4) float32 T_frame_grasp; valid: (num,) bool (False for every row when the
      cloud holds no valid pair).
    """
    points = jnp.asarray(points, jnp.float32)
    ext, ctr = descriptor[0:3], descriptor[3:6]
    d2 = square_distances(points)  # both the normals and the rays need it
    normals, spacing = cloud_normals(points, d2=d2)
    exit_index, width = exits(points, normals, LINE_RADIUS * spacing, d2)
    far = points[exit_index]
    three_finger = family == THREE_FINGER
    limit = ext[0] - STROKE_MARGIN
    span = jnp.linalg.norm(far - points, axis=1)
    axis = (far - points) / jnp.maximum(span, MIN_WIDTH)[:, None]
    cos_cone = float(np.cos(np.arctan(MU)))
    in_cone = (jnp.sum(axis * -normals, axis=1) >= cos_cone) & (jnp.sum(axis * normals[exit_index], axis=1) >= cos_cone)
    pair_ok = jnp.isfinite(width) & (span < limit) & (three_finger | in_cone)

    u_pick, u_roll, u_depth, u_tilt, u_phi, u_shift, u_thumb_depth = candidate_uniforms(key, num, 7).T
    pick = uniform_choice(u_pick, pair_ok)
    valid = pair_ok[pick] & jnp.any(pair_ok)
    near, opposite = points[pick], far[pick]
    mid = 0.5 * (near + opposite)
    roll = 2.0 * jnp.pi * u_roll

    # two-finger: the closing axis through the pair, the midpoint at a sampled depth, raised off the palm
    rot2 = _frames(axis[pick], roll)
    fractions = jnp.asarray(DEPTH_FRACTIONS, jnp.float32)
    depth = ctr[2] + fractions[jnp.minimum((u_depth * len(DEPTH_FRACTIONS)).astype(jnp.int32), len(DEPTH_FRACTIONS) - 1)] * ext[2]
    approach = rot2[:, :, 2]
    behind = jnp.sum(mid * approach, axis=1) - jnp.min(points @ approach.T, axis=0)
    floor, top = ctr[2] - 0.5 * ext[2], ctr[2] + 0.5 * ext[2]
    needed = floor + behind + PALM_CLEARANCE
    depth = jnp.where(needed <= top, jnp.maximum(depth, needed), depth)
    local2 = jnp.stack([jnp.full(num, ctr[0]), jnp.full(num, ctr[1]), depth], axis=1)
    two = _poses(rot2, mid, local2)

    # three-finger: X is the outward normal at p1, tilted; the span's midpoint near the open box's centre
    normal = normals[pick]
    u, v = _perpendicular(normal)
    phi = 2.0 * jnp.pi * u_phi
    tilt = THUMB_JITTER * u_tilt
    side = jnp.cos(phi)[:, None] * u + jnp.sin(phi)[:, None] * v
    rot3 = _frames(jnp.cos(tilt)[:, None] * normal + jnp.sin(tilt)[:, None] * side, roll)
    room = jnp.maximum(0.0, 0.5 * (ext[0] - span[pick]))
    shift = THUMB_SHIFT * (2.0 * u_shift - 1.0) * room
    depth3 = ctr[2] + (THUMB_DEPTH[0] + (THUMB_DEPTH[1] - THUMB_DEPTH[0]) * u_thumb_depth) * ext[2]
    local3 = jnp.stack([ctr[0] + shift, jnp.full(num, ctr[1]), depth3], axis=1)
    three = _poses(rot3, mid, local3)

    poses = jnp.where(three_finger, three, two)
    # a row drawn from no valid pair may be NaN (a zero closing axis has no perpendicular): the
    # identity instead, flagged invalid
    return jnp.where(valid[:, None, None], poses, jnp.eye(4, dtype=poses.dtype)), valid
