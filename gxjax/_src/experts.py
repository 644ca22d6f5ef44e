"""The oriented-bounding-box grasp expert, the scene collision filter (REFERENCE.md, "Inference"),
the object filter (ours: `object_collision_free`) and the spread-out top-k (ours: `spread_top_k`).

Conventions (shared/DESIGN.md, "Frames and units"): metres; a grasp is the 4x4 pose `T_frame_grasp`
of the gripper base frame (+Z approaches, +X closes) in the frame of the point cloud. The gripper
descriptor is `[ext_open(3), ctr_open(3), ext_half(3), ctr_half(3)]` in the gripper base frame;
this module uses the open box only: `ext_open[0]` is the jaw opening and `ctr_open` is the anchor
point (the TCP) that the expert puts at the object's grasp location.

Box expert. The world frame is assumed z-up; `gravity` (any non-zero vector, only its direction
matters) says where "down" is, and the box is built in the frame whose +z is `-gravity`. The box's
footprint is the minimum-area rectangle of the cloud's projection on the horizontal plane. Rotating
calipers over the convex hull needs a data-dependent number of hull edges, so instead the area is
evaluated on a fixed grid: 90 angles in [0, pi/2) (a rectangle's area has period pi/2 in its angle),
then 41 angles within +-1 coarse step of the best one, a resolution of about 0.05 degrees. Extents
along each box axis (and along up) are the 2nd-98th percentile ranges of the points, so a few
outliers neither inflate the box nor rotate it (the area that is minimised uses the same percentile
extents). Everything has static shapes, so `obb_candidates` jits and vmaps.

Candidates. Face f has outward normal n (box frame), an in-face axis t1 and a second in-face axis t2
(top: n = +z, t1 = box x, t2 = box y; sides: n = +-x or +-y, t1 = up x n, t2 = up). At yaw psi the
gripper's closing axis is X = cos(psi) t1 + sin(psi) t2, its approach is Z = -n (towards the box),
Y = Z x X. Depth d: the anchor is `face centre + d * n`, so d <= 0 moves the open-box centre into
the object; for the top face "d = -0.04" means the anchor lies 4 cm below the top face, on the
vertical line through the top face's centre. The pose is `T = [R, anchor - R @ ctr_open]`, so
`T @ ctr_open = anchor`.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

COARSE_ANGLES = 90  # grid over [0, pi/2) for the footprint rectangle's orientation
FINE_ANGLES = 41  # refinement grid within +-1 coarse step of the coarse optimum
PERCENTILES = (2.0, 98.0)  # extents are percentile ranges (REFERENCE.md: 2nd-98th)
DEFAULT_DEPTHS = (0.0, -0.02, -0.04, -0.06, -0.08)
COVERAGE_POOL = 1024  # candidates `coverage_top_k` considers (the validation pools: 1,000 give what all give)
# `coverage_top_k`'s most greedy picks per loop step (any value gives the same picks); None: by the
# backend, since a GPU pays per loop step and a CPU per pick (`_coverage_batch`)
COVERAGE_BATCH = None
COVERAGE_UNROLL = 1  # `coverage_top_k`'s loop steps per while-loop iteration (any value gives the same picks)
COVERAGE_SKIP = True  # a loop step passes over candidates whose value its earlier picks change (the same picks)
SKIP_MARGIN = 1e-5  # relative: how far a passed-over candidate must have fallen below a pick (float rounding)
COVERAGE_SHARPNESS = 4.0  # `coverage_top_k`'s exponent on the success probability (chosen on the validation pools)
SPREAD_POOL = 4096  # candidates `spread_top_k` always considers (a (4096, 4096) mask at most, for k <= 512)


def up_frame(gravity) -> jax.Array:
    """Rotation `R_world_up` whose third column is the up direction `-gravity / |gravity|`.

    Args:
      gravity: (3,) gravity direction in the world frame (any non-zero length).

    Returns:
      (3, 3) rotation; for gravity (0, 0, -1) it is the identity (the world is already z-up). The
      first axis is world x projected on the horizontal plane (world y when up is within about 25
      degrees of world x, where the projection would be short and ill-conditioned).
    """
    g = jnp.asarray(gravity, dtype=jnp.float32)
    up = -g / jnp.linalg.norm(g)
    helper = jnp.where(jnp.abs(up[0]) > 0.9, jnp.array([0.0, 1.0, 0.0]), jnp.array([1.0, 0.0, 0.0]))
    e1 = helper - jnp.dot(helper, up) * up
    e1 = e1 / jnp.linalg.norm(e1)
    e2 = jnp.cross(up, e1)
    return jnp.stack([e1, e2, up], axis=1)


def lower_quantile(x: jax.Array, q: float) -> jax.Array:
    """`jnp.quantile(x, q, axis=-1)` (linear method) for q <= 0.5, from the order statistics next to
    it: `lax.top_k` of the few smallest values instead of a full sort."""
    n = x.shape[-1]
    pos = q * (n - 1)
    lower = int(np.floor(pos))
    upper = min(lower + 1, n - 1)
    smallest = -lax.top_k(-x, upper + 1)[0]  # ascending order statistics 0..upper
    a, b = smallest[..., lower], smallest[..., upper]
    return a + (pos - lower) * (b - a)


def _percentile_range(x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The `PERCENTILES` of x (..., P) along its last axis, as `jnp.quantile` gives them. The
    footprint search takes 2 x 131 percentile ranges of P points per call, and a full sort per row
    cost 15.5 ms against 1.4 ms for these order statistics (45 x 2,048 values, this CPU)."""
    lo, hi = PERCENTILES[0] / 100.0, PERCENTILES[1] / 100.0
    return lower_quantile(x, lo), -lower_quantile(-x, 1.0 - hi)


def min_area_rectangle(xy: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Minimum-area rectangle of 2-d points, searched on a fixed angle grid (module docstring).

    Args:
      xy: (P, 2) points, metres.

    Returns:
      angle: () radians in [0, pi/2), the direction of the rectangle's first axis u = (cos, sin).
      centre: (2,) the rectangle centre (midpoint of the percentile ranges), in xy's frame.
      extents: (2,) percentile extents along u and along v = (-sin, cos), metres.
    """

    def area(angles):
        c, s = jnp.cos(angles), jnp.sin(angles)
        a = xy[:, 0][None] * c[:, None] + xy[:, 1][None] * s[:, None]  # (A, P) along u
        b = -xy[:, 0][None] * s[:, None] + xy[:, 1][None] * c[:, None]  # (A, P) along v
        (alo, ahi), (blo, bhi) = _percentile_range(a), _percentile_range(b)
        return (ahi - alo) * (bhi - blo)

    step = (jnp.pi / 2) / COARSE_ANGLES
    coarse = jnp.arange(COARSE_ANGLES, dtype=xy.dtype) * step
    best = coarse[jnp.argmin(area(coarse))]
    fine = best + jnp.linspace(-step, step, FINE_ANGLES, dtype=xy.dtype)
    # The area has period pi/2, so wrapping the refined angle back into [0, pi/2) only swaps
    # which axis is called u; the extents below are measured at the wrapped angle.
    angle = jnp.mod(fine[jnp.argmin(area(fine))], jnp.pi / 2)
    c, s = jnp.cos(angle), jnp.sin(angle)
    u, v = jnp.stack([c, s]), jnp.stack([-s, c])
    (alo, ahi), (blo, bhi) = _percentile_range(xy @ u), _percentile_range(xy @ v)
    centre = 0.5 * (alo + ahi) * u + 0.5 * (blo + bhi) * v
    return angle, centre, jnp.stack([ahi - alo, bhi - blo])


def oriented_box(points: jax.Array, gravity=(0.0, 0.0, -1.0)) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Gravity-aligned oriented bounding box of a cloud.

    Args:
      points: (P, 3) metres, world frame.
      gravity: (3,) gravity direction in the world frame.

    Returns:
      R_world_box: (3, 3) columns u, v (horizontal footprint axes) and up.
      centre: (3,) box centre in the world frame, metres.
      extents: (3,) percentile extents along u, v and up, metres.
    """
    points = jnp.asarray(points, dtype=jnp.float32)
    R_up = up_frame(gravity)
    p = points @ R_up  # rows are the points in the up frame
    angle, centre_xy, ext_xy = min_area_rectangle(p[:, :2])
    zlo, zhi = _percentile_range(p[:, 2])
    c, s = jnp.cos(angle), jnp.sin(angle)
    R_up_box = jnp.stack(
        [jnp.stack([c, s, 0.0 * c]), jnp.stack([-s, c, 0.0 * c]), jnp.array([0.0, 0.0, 1.0])], axis=1
    )
    centre_up = jnp.concatenate([centre_xy, (0.5 * (zlo + zhi))[None]])
    extents = jnp.concatenate([ext_xy, (zhi - zlo)[None]])
    return R_up @ R_up_box, R_up @ centre_up, extents


# Faces in the box frame: (outward normal n, in-face axis t1, in-face axis t2), t1 = up x n for sides.
_TOP_FACE = ((0, 0, 1), (1, 0, 0), (0, 1, 0))
_SIDE_FACES = (
    ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
    ((-1, 0, 0), (0, -1, 0), (0, 0, 1)),
    ((0, 1, 0), (-1, 0, 0), (0, 0, 1)),
    ((0, -1, 0), (1, 0, 0), (0, 0, 1)),
)


@functools.partial(jax.jit, static_argnames=("sides", "yaws", "depths"))
def obb_candidates(
    points: jax.Array,
    descriptor: jax.Array,
    *,
    gravity=(0.0, 0.0, -1.0),
    sides: bool = False,
    yaws: int = 36,
    depths: tuple[float, ...] = DEFAULT_DEPTHS,
) -> tuple[jax.Array, jax.Array]:
    """Grasp candidates on the faces of the cloud's gravity-aligned bounding box.

    Args:
      points: (P, 3) object cloud, metres, in the (z-up unless `gravity` says otherwise) world frame.
      descriptor: (12,) gripper descriptor `[ext_open, ctr_open, ext_half, ctr_half]`, metres.
      gravity: (3,) gravity direction in the world frame; the default means z-up.
      sides: also the four side faces (horizontal approaches pointing into the box).
      yaws: number of rotations about the approach axis, evenly spaced over [0, 2 pi) (static).
      depths: anchor offsets along the face's outward normal, metres; <= 0 is into the object
        (static; see the module docstring for the exact meaning).

    Returns:
      poses: (C, 4, 4) `T_world_grasp`, C = F * yaws * len(depths), F = 5 with sides else 1; the
        index is `(face * yaws + yaw) * len(depths) + depth`, face 0 the top, then +u, -u, +v, -v.
      valid: (C,) bool, False where the box's width along the closing axis (|cos psi| e_t1 +
        |sin psi| e_t2) exceeds the opening `ext_open[0]`, and everywhere when all three box extents
        exceed the opening (the release skips the expert then; per-candidate widths already imply it,
        since every width is at least the smaller of its face's two extents).
    """
    descriptor = jnp.asarray(descriptor, dtype=jnp.float32)
    opening, ctr_open = descriptor[0], descriptor[3:6]
    R_wb, centre, ext = oriented_box(points, gravity)

    faces = (_TOP_FACE,) + (_SIDE_FACES if sides else ())
    n, t1, t2 = (jnp.array([f[i] for f in faces], dtype=jnp.float32) for i in range(3))  # (F, 3) each
    half_n = 0.5 * jnp.abs(n) @ ext  # (F,) distance from the centre to each face
    e1, e2 = jnp.abs(t1) @ ext, jnp.abs(t2) @ ext  # (F,) face extents along t1 and t2

    psi = jnp.arange(yaws, dtype=jnp.float32) * (2 * jnp.pi / yaws)
    cos, sin = jnp.cos(psi), jnp.sin(psi)
    X = cos[None, :, None] * t1[:, None] + sin[None, :, None] * t2[:, None]  # (F, Y, 3), box frame
    Z = jnp.broadcast_to(-n[:, None], X.shape)
    Y = jnp.cross(Z, X)
    R = R_wb @ jnp.stack([X, Y, Z], axis=-1)  # (F, Y, 3, 3) gripper axes in the world frame

    d = jnp.asarray(depths, dtype=jnp.float32)
    anchor_box = (half_n[:, None] + d[None])[..., None] * n[:, None]  # (F, D, 3)
    anchor = centre + anchor_box @ R_wb.T  # (F, D, 3) world
    t = anchor[:, None] - jnp.einsum("fyij,j->fyi", R, ctr_open)[:, :, None]  # (F, Y, D, 3)

    F, Yn, D = len(faces), yaws, len(depths)
    T = jnp.zeros((F, Yn, D, 4, 4), jnp.float32)
    T = T.at[..., :3, :3].set(jnp.broadcast_to(R[:, :, None], (F, Yn, D, 3, 3)))
    T = T.at[..., :3, 3].set(t).at[..., 3, 3].set(1.0)

    width = jnp.abs(cos)[None] * e1[:, None] + jnp.abs(sin)[None] * e2[:, None]  # (F, Y)
    fits = (width <= opening) & ~jnp.all(ext > opening)
    valid = jnp.broadcast_to(fits[:, :, None], (F, Yn, D))
    return T.reshape(-1, 4, 4), valid.reshape(-1)


@functools.partial(jax.jit, static_argnames=("chunk",))
def scene_collision_free(
    grasps: jax.Array,
    gripper_points: jax.Array,
    scene: jax.Array,
    threshold: float = 0.02,
    chunk: int = 256,
) -> jax.Array:
    """Grasps whose gripper points keep at least `threshold` from every scene point.

    Args:
      grasps: (K, 4, 4) `T_frame_grasp`, metres.
      gripper_points: (M, 3) points on the open gripper in its base frame (REFERENCE.md: 2000 on
        the mesh), metres.
      scene: (S, 3) obstacle points in the grasps' frame with the target removed (`remove_target`;
        REFERENCE.md caps it at 8192), metres.
      threshold: minimum clearance, metres (strict: a point exactly at `threshold` is free).
      chunk: grasps per `lax.map` step (static). K is padded with identity poses to a multiple.

    Returns:
      (K,) bool, True when no transformed gripper point is within `threshold` of a scene point.

    Memory: one step holds at most chunk * M * S squared distances (float32, 4 bytes each): with
    the release's M = 2000 and S = 8192 that is 65 MB per grasp, 16.8 GB at chunk = 256, so lower
    `chunk` on small devices. The distance is written per coordinate (elementwise ops feeding one
    min-reduction) so XLA can fuse it into the reduction instead of materialising the block; on
    CPU (jaxlib 0.10.2) it does: M = 2000, S = 8192 compile to 0.5 MB of temporaries at chunk = 8
    and 1.6 MB at chunk = 32 (`.lower(...).compile().memory_analysis()`); GPU is not yet checked.
    """
    grasps = jnp.asarray(grasps, dtype=jnp.float32)
    gripper_points = jnp.asarray(gripper_points, dtype=jnp.float32)
    scene = jnp.asarray(scene, dtype=jnp.float32)
    K, M, S = grasps.shape[0], gripper_points.shape[0], scene.shape[0]
    if K == 0 or M == 0 or S == 0:  # nothing to collide with (shapes are static)
        return jnp.ones((K,), bool)
    chunk = max(1, min(chunk, K))
    pad = (-K) % chunk
    padded = jnp.concatenate([grasps, jnp.broadcast_to(jnp.eye(4, dtype=jnp.float32), (pad, 4, 4))])

    def min_sq_dist(Ts):  # (chunk, 4, 4) -> (chunk,)
        g = jnp.einsum("kij,mj->kmi", Ts[:, :3, :3], gripper_points) + Ts[:, None, :3, 3]  # (c, M, 3)
        d2 = sum((g[:, :, None, i] - scene[None, None, :, i]) ** 2 for i in range(3))  # (c, M, S)
        return jnp.min(d2, axis=(1, 2))

    d2 = lax.map(min_sq_dist, padded.reshape(-1, chunk, 4, 4)).reshape(-1)[:K]
    return d2 >= jnp.asarray(threshold, jnp.float32) ** 2


def object_collision_free(
    grasps: jax.Array,
    points: jax.Array,
    grid: jax.Array,
    lower: jax.Array,
    voxel: jax.Array,
    min_points: int = 1,
) -> jax.Array:
    """Grasps whose open gripper leaves the object's own cloud outside its collision geometry.

    The labeller fails a grasp whose open hand already penetrates the object (`Labels.
    initial_collision`), and the generator proposes many: 63-80% of the shipped model's top-100 on
    the held-out parallel grippers (BUILD_NOTES.md, eleventh session). The discriminator, seeing
    only a cloud and a 12-number box, lets most through; this test is exact up to the grid.

    Args:
      grasps: (K, 4, 4) `T_frame_grasp`, metres.
      points: (P, 3) the object's cloud in the grasps' frame, metres.
      grid: (S, S, S) bool occupancy of the open gripper in its base frame (`Gripper.occupancy`:
        a voxel is set when its centre lies more than the grid's margin inside the hand).
      lower: (3,) the grid's lower corner, metres; voxel: (3,) voxel size per axis, metres.
      min_points: a grasp collides when at least this many points fall in occupied voxels.

    Returns:
      (K,) bool, True when fewer than `min_points` cloud points lie inside the open gripper.

    One gather per (grasp, point): K * P lookups, no distance matrix (2000 grasps x 2048 points is
    4 M lookups), and the grid's shape is the same for every gripper, so one compile serves all.
    """
    grasps = jnp.asarray(grasps, jnp.float32)
    rot, trans = grasps[:, :3, :3], grasps[:, :3, 3]
    # R^T (p - t), one (K, P) plane per axis written out: a batched (P, 3) x (3, 3) einsum in
    # (K, P, 3) took 112 of the filter's 118 ms for 3,000 grasps on the 2-core CPU, the planes 16
    offset = [points[None, :, j] - trans[:, j, None] for j in range(3)]
    idx = []
    for i in range(3):
        local = offset[0] * rot[:, 0, i, None] + offset[1] * rot[:, 1, i, None] + offset[2] * rot[:, 2, i, None]
        idx.append(jnp.floor((local - lower[i]) / voxel[i]).astype(jnp.int32))
    within = functools.reduce(jnp.logical_and, [(v >= 0) & (v < n) for v, n in zip(idx, grid.shape)])
    idx = [jnp.clip(v, 0, n - 1) for v, n in zip(idx, grid.shape)]
    inside = grid[idx[0], idx[1], idx[2]] & within
    return jnp.sum(inside, axis=-1) < min_points


def spread_top_k(positions: jax.Array, logits: jax.Array, k: int, min_separation: jax.Array) -> jax.Array:
    """Indices of k high-scoring candidates at least `min_separation` apart, best first.

    The generator's samples crowd around a few modes: the plain top-100 for a held-out gripper often
    repeats a handful of grasps, which covers little of the object (a motion planner then has few
    real alternatives, and the coverage half of mAUC stays low). This is greedy non-maximum
    suppression in score order: a candidate is kept when no kept candidate that scores higher lies
    nearer than `min_separation`. When fewer than k are kept, the free slots go to the best
    suppressed candidates, so the count stays k (as long as k candidates have a finite logit). The
    best candidate is always kept; `min_separation` <= 0 gives exactly `lax.top_k`'s set.

    Greedy NMS is sequential in its plain form (k steps of argmax-and-suppress, each a device
    round trip in a while loop on a GPU). Here it is the fixed point of a parallel update (as in
    Cluster-NMS): keep_i = finite_i and no j ranked above i with keep_j is near i, iterated from
    "all kept". Rank r is final after r + 1 rounds, and in practice a few rounds converge, each one
    (M, M) masked reduction. Only the top M = min(N, max(`SPREAD_POOL`, 8 k)) candidates by logit
    take part, which bounds the (M, M) matrix.

    Args:
      positions: (N, 3) the candidates' base-frame origins, metres.
      logits: (N,) scores; -inf marks a candidate that must not be taken (it fills a slot only when
        fewer than k are finite, and then ends up last, with its -inf).
      k: static, 1 <= k <= N.
      min_separation: () metres, data (one compile for every value).

    Returns:
      (k,) int32 indices into the candidates, ordered by logit (best first).
    """
    n = logits.shape[0]
    m = min(n, max(SPREAD_POOL, 8 * k))
    pool_logits, pool = lax.top_k(logits, m)  # rank order
    limit = jnp.asarray(min_separation, jnp.float32) ** 2

    def spread():
        p = positions[pool]
        finite = jnp.isfinite(pool_logits)
        near = jnp.sum((p[:, None, :] - p[None, :, :]) ** 2, axis=-1) < limit
        above = jnp.arange(m)[:, None] < jnp.arange(m)[None, :]
        suppressor = near & above & finite[:, None]  # [j, i]: j ranks above i and lies near it

        def round_(state):
            keep, _, rounds = state
            new = finite & ~jnp.any(suppressor & keep[:, None], axis=0)
            return new, jnp.any(new != keep), rounds + 1

        keep, _, _ = lax.while_loop(lambda s: s[1] & (s[2] < m), round_, (finite, jnp.bool_(True), 0))
        tier = jnp.where(keep, 0, jnp.where(finite, 1, 2))  # kept, then suppressed, then -inf
        slots = jnp.sort(jnp.argsort(tier, stable=True)[:k])  # back to rank order
        return pool[slots].astype(jnp.int32)

    return lax.cond(limit > 0, spread, lambda: pool[:k].astype(jnp.int32))


def coverage_top_k(positions: jax.Array, logits: jax.Array, k: int, radius: jax.Array,
                   sharpness: float = COVERAGE_SHARPNESS) -> jax.Array:
    """Indices of k candidates chosen greedily to cover the likely successes, best-scored first.

    Why: mAUC, and a motion planner, reward k grasps that are both likely to hold and spread over
    the object's graspable regions. `spread_top_k` spreads by a hard distance in score order, which
    still spends most slots next to the best mode. Here the candidate pool itself stands in for
    where successes lie: each candidate i carries its success probability p_i = sigmoid(logit_i).
    Step t picks the j maximising p_j ** `sharpness` x (the p-mass of not yet covered candidates
    within `radius` of j, its own included), then marks that neighbourhood covered. `sharpness`
    trades precision (high: the best-scored first) against coverage (low). Once everything is
    covered, the best-scored rest fill the slots; a -inf logit (p = 0) is taken only when fewer
    than k are finite. `radius` <= 0 gives `lax.top_k`'s set. On the validation set (twenty-eighth
    session) this raised the default planner's mAUC from the spread's 0.279 to 0.300, most for
    3-finger hands.

    Only the top M = min(N, max(`COVERAGE_POOL`, k)) by logit take part. The greedy loop makes up
    to `_coverage_batch()` exact picks per step of an (M, M) mask-vector product and stops once
    all is covered (`_coverage_picks`): on the shipped model's candidates for a box, 13-36 steps
    at 16 picks (a CPU's) and 9-19 at 64 (an accelerator's) where k = 100-2,000 took 100-2,000
    picks (BUILD_NOTES.md, twenty-ninth, thirty-third and thirty-fourth sessions).

    Args:
      positions: (N, 3) the candidates' base-frame origins, metres.
      logits: (N,) scores; -inf marks a candidate that must not be taken.
      k: static, 1 <= k <= N.
      radius: () metres, data (one compile for every value).
      sharpness: static exponent on p.

    Returns:
      (k,) int32 indices into the candidates, ordered by logit (best first).
    """
    pool, chosen, _ = _coverage_picks(positions, logits, k, radius, sharpness)
    return pool[jnp.sort(chosen)].astype(jnp.int32)  # back to rank order


def _coverage_batch() -> int:
    """`COVERAGE_BATCH`, or by JAX's default backend (the one a plain jit runs on): the shipped
    model's candidates for a box took 9-19 loop steps at 64 against 13-36 at 16, which on an H200
    halved the loop (0.7-1.6 against 1.2-3.5 ms), while on a CPU 64 was up to 1.7x slower than 16
    (BUILD_NOTES.md, thirty-fourth session)."""
    if COVERAGE_BATCH is not None:
        return COVERAGE_BATCH
    return 16 if jax.default_backend() == "cpu" else 64


def _coverage_picks(positions, logits, k: int, radius, sharpness: float, stop_when_covered: bool = True):
    """`coverage_top_k`'s picks before sorting: (pool (M,) candidate indices in rank order,
    chosen (k,) positions in the pool in pick order, steps () the greedy picks made before the
    pool was all covered (the rest are filled in rank order without the loop)).

    Each loop step makes up to `_coverage_batch()` of the greedy's picks at once, exactly: taking
    the best-valued candidate a changes the value of b only if some uncovered mass lies within the
    radius of both, and values only fall, so the next greedy pick is the next in value order as
    long as it shares no uncovered mass with any pick before it in the step. Without
    `COVERAGE_SKIP` the step takes that prefix of its top `_coverage_batch()`. With it, the step
    passes over a candidate that an earlier pick changes and goes on: a later candidate that
    shares nothing with any before it is still the greedy's next pick when every candidate passed
    over has fallen below it, which one more (batch, M) x (M, batch) product tells (the shipped
    model's candidates for a box: 13 steps instead of 27 for a 3-finger hand's 1,000:100, 36
    instead of 65 for its 2,000:2,000). Each while-loop iteration makes `COVERAGE_UNROLL` steps.
    `stop_when_covered` False (static) runs the loop until all k picks, one per step once the pool
    is covered; with `COVERAGE_BATCH` 1 it is the plain greedy loop (tests and
    tools/diagnostics/coverage_parts.py)."""
    n = logits.shape[0]
    m = min(n, max(COVERAGE_POOL, k))
    pool_logits, pool = lax.top_k(logits, m)  # rank order: value ties go to the better-scored
    p = jax.nn.sigmoid(pool_logits)  # -inf -> 0
    weight = p ** sharpness
    pts = positions[pool]
    limit = jnp.asarray(radius, jnp.float32) ** 2
    near = (jnp.sum((pts[:, None, :] - pts[None, :, :]) ** 2, axis=-1) < limit).astype(jnp.float32)
    batch = max(1, min(_coverage_batch(), m))

    def picks(state):
        t, uncovered, available, chosen, _ = state
        mass = p * uncovered
        best, top = lax.top_k(jnp.where(available, weight * (near @ mass), -1.0), batch)
        rows = near[top]  # (batch, M)
        shares = (rows * mass) @ rows.T > 0.0  # [a, b]: taking a changes b's value
        # a candidate sharing nothing with any before it keeps its value whatever of those is taken
        free = ~jnp.any(jnp.tril(shares, -1), axis=1) & (best > 0.0)
        if COVERAGE_SKIP:
            # the others are passed over, not stopped at: a free candidate is the greedy's next pick
            # when every passed-over one before it has fallen below it once the free ones before it
            # are taken (what follows it in value order is no higher). Those values, exact, are one
            # (batch, M) x (M, batch) product; a margin leaves near-ties, where the two ways of
            # summing could round apart, to the next step.
            taken_rows = rows * free[:, None]
            covered_before = jnp.cumsum(taken_rows, axis=0) - taken_rows > 0.0  # [i, l]: by free ones before i
            fallen = weight[top][None, :] * (~covered_before @ (rows * mass).T)  # [i, d]: d's value at i's turn
            passed = jnp.tril(jnp.ones((batch, batch), bool), -1) & ~free[None, :] & (best >= 0.0)[None, :]
            highest = jnp.max(jnp.where(passed, fallen, -1.0), axis=1)
            ok = free & (best > highest + SKIP_MARGIN * jnp.abs(highest))
            taken = free & jnp.cumprod(ok | ~free).astype(bool)
        else:
            taken = jnp.cumprod(free).astype(bool)
        # the best is the greedy's pick even at value 0 (nothing left to cover: then it is the
        # best-scored still available, which the fill below gives for the rest without the loop)
        taken = taken.at[0].set(True)
        covered_now = taken.astype(jnp.float32) @ rows > 0.0
        # the taken ones, in value order, go to slots t, t + 1, ...
        slot = jnp.where(taken, t + jnp.cumsum(taken) - 1, chosen.shape[0])
        chosen = chosen.at[slot].set(top.astype(jnp.int32), mode="drop")
        return (t + jnp.sum(taken, dtype=jnp.int32), uncovered * (1.0 - covered_now),
                available.at[top].set(available[top] & ~taken), chosen, best[0] <= 0.0)

    def going(state):
        t, *_, covered = state
        return (t < k) & ~(covered & stop_when_covered)

    def unrolled(state):
        # a GPU pays a device-to-host round trip per while-loop iteration (its condition); steps
        # after the end are computed and discarded, so that no iteration branches
        state = picks(state)
        for _ in range(max(1, COVERAGE_UNROLL) - 1):
            state = jax.tree.map(functools.partial(jnp.where, going(state)), picks(state), state)
        return state

    # a step may run past k; its extra picks land in the padding and are dropped
    init = (jnp.int32(0), jnp.ones(m, jnp.float32), jnp.ones(m, bool), jnp.zeros(k + batch, jnp.int32),
            jnp.bool_(False))
    steps, _, available, chosen, _ = lax.while_loop(going, unrolled, init)
    slot = steps + jnp.cumsum(available) - 1  # the i-th still available (rank order) fills slot steps + i
    chosen = chosen.at[jnp.where(available & (slot < k), slot, k + batch)].set(jnp.arange(m), mode="drop")
    return pool, chosen[:k], steps


def remove_target(scene: np.ndarray, target: np.ndarray, radius: float) -> np.ndarray:
    """Scene points farther than `radius` from every target point (the target is no obstacle).

    Args:
      scene: (S, 3) scene cloud, metres.
      target: (P, 3) target object's cloud in the same frame, metres.
      radius: metres; a scene point at distance <= radius from the target is dropped.

    Returns:
      (S', 3) the kept scene points, in their original order (a variable count: numpy, not jit).
    """
    from scipy.spatial import cKDTree

    scene = np.asarray(scene).reshape(-1, 3)
    target = np.asarray(target, dtype=np.float64).reshape(-1, 3)
    if len(scene) == 0 or len(target) == 0:
        return scene.copy()
    # The bound is a hair above radius so points at exactly radius are found (and dropped);
    # points beyond it come back with distance inf.
    bound = radius * (1 + 1e-9) + 1e-12
    dist, _ = cKDTree(target).query(scene.astype(np.float64), k=1, distance_upper_bound=bound)
    return scene[~(dist <= radius)]
