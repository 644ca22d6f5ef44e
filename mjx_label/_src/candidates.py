"""Antipodal grasp candidates (ACRONYM / GraspDataGen style) and the open-gripper collision check.

Poses are `T_obj_grasp`: the gripper base frame (DESIGN.md: +Z approach, +X closing) in the object
frame, 4x4 float64.

2-finger grippers (parallel_2f, revolute_2f, "other" with two pads): every surface sample p1 (outward
normal n1) casts a ray along -n1 through the mesh (trimesh, no embree); the first hit p2 (face normal
n2) closes the pair. The pair is accepted when the closing axis x = (p2 - p1)/|p2 - p1| lies in the
friction cone of both normals (angle(x, -n1) and angle(x, n2) <= atan(mu); the first holds by
construction) and MIN_WIDTH < |p2 - p1| < stroke - STROKE_MARGIN. A candidate is an accepted pair
(drawn with replacement), a uniform roll about x giving the approach z (perpendicular to x), and one
of `DEPTH_FRACTIONS` approach depths: the pair midpoint c lands at (ctr_x, ctr_y, ctr_z + f ext_z)
in the base frame, (ext, ctr) = `gripper.open_box`, so it lies inside the open swept box. A depth
that would push the object into the palm (its surface samples reaching below the open box's floor,
`PALM_CLEARANCE` included) is raised until the object clears the floor, when that still keeps c
inside the box: with the sampled depths alone, 50-80% of the parallel grippers' candidates hit the
palm on the procedural objects (all of their collisions, measured), negatives that cost samples.

3-finger grippers (revolute_3f, "other" with one +X pad and several -X pads): a surface sample p with
outward normal n whose ray through the object (exit p2) spans less than the open width; the base X
axis is n tilted by up to `THUMB_JITTER` radians, so the thumb (+X) sits outside p and closes
towards -X, into the object; a uniform roll about X; the span's midpoint goes to the open box
centre shifted along X by up to `THUMB_SHIFT` of the spare width (so the thumb face stays outside
p), at a uniform depth within the open box's z extent.

Collisions: each candidate is placed in the labelling scene (`place`) and the open gripper is
flagged when any gripper-object contact has distance < -`PENETRATION` (1 mm).
"""

from __future__ import annotations

import dataclasses
import time

import mujoco
import numpy as np

from mjx_label._src.scene import Scene, build_scene, place

MU = 0.5  # friction coefficient of the antipodal cone
STROKE_MARGIN = 0.002  # m: pairs must be this much narrower than the stroke
MIN_WIDTH = 0.002  # m: narrower pairs are ray-casting artefacts (edges)
DEPTH_FRACTIONS = (-0.375, -0.125, 0.125, 0.375)  # approach depths, fractions of the open box's z extent
THUMB_SHIFT = 0.5  # the object's centre moves up to this share of the spare open width along X
THUMB_JITTER = np.deg2rad(5.0)  # rad: tilt of the 3F closing axis away from the contact normal
PENETRATION = 0.001  # m: contact depth beyond which the open gripper collides
PALM_CLEARANCE = 0.002  # m: the object stays this far in front of the open box's floor (2F depths)


@dataclasses.dataclass(frozen=True, eq=False)
class Candidates:
    """Grasp candidates for one (gripper, object).

    Attributes:
      poses: (n, 4, 4) float64, T_obj_grasp.
      collides: (n,) bool, the open gripper penetrates the object at the start (a negative without
        simulation); all False when the check was skipped.
      contact_points: (n, 2, 3) float64, object frame: the antipodal pair (p1, p2) or, for the
        thumb, (p, the far side of the object along the thumb's normal).
      kind: (n,) str, "antipodal" or "thumb".
      requested: the n that was asked for (len(poses) is smaller only when too few pairs exist).
      acceptance: share of ray-cast surface samples that form a valid pair (2F), or 1.0 (3F).
      checked: whether `collides` comes from the collision check (False: skipped).
      check_seconds: wall time of the collision check (0 when skipped).
    """

    poses: np.ndarray
    collides: np.ndarray
    contact_points: np.ndarray
    kind: np.ndarray
    requested: int
    acceptance: float
    checked: bool
    check_seconds: float

    def __len__(self) -> int:
        return len(self.poses)


def _rng(key) -> np.random.Generator:
    """A numpy generator from an int seed or a JAX PRNG key (typed or raw uint32)."""
    if isinstance(key, (int, np.integer)):
        return np.random.default_rng(int(key))
    if isinstance(key, np.ndarray) and key.dtype == np.uint32:  # raw key data: no JAX needed
        return np.random.default_rng([int(w) for w in key.ravel()])
    import jax

    try:
        data = jax.random.key_data(key)
    except (TypeError, ValueError):
        data = key
    words = np.asarray(data, dtype=np.uint32).ravel()
    return np.random.default_rng([int(w) for w in words])


def grasp_mode(gripper) -> str:
    """ "antipodal" (two opposed pads) or "thumb" (one +X thumb against -X fingers)."""
    if gripper.family in ("parallel_2f", "revolute_2f"):
        return "antipodal"
    if gripper.family == "revolute_3f":
        return "thumb"
    sides = list(gripper.pad_sides)
    if sides.count(1) == 1 and sides.count(-1) >= 2:
        return "thumb"
    return "antipodal"


def _perpendicular_basis(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (m, 3) completing each unit row of x (m, 3) to an orthonormal basis."""
    helper = np.where(np.abs(x[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    u = np.cross(x, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(x, u)
    return u, v


def _frames(x: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """Rotations (m, 3, 3) with columns [x, y, z]: z = the roll-th perpendicular of x, y = z cross x."""
    u, v = _perpendicular_basis(x)
    z = np.cos(roll)[:, None] * u + np.sin(roll)[:, None] * v
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=2)


def _poses(rot: np.ndarray, point: np.ndarray, local: np.ndarray) -> np.ndarray:
    """Poses (m, 4, 4) whose base frame maps `local` (m, 3) (base frame) onto `point` (m, 3)."""
    out = np.tile(np.eye(4), (len(rot), 1, 1))
    out[:, :3, :3] = rot
    out[:, :3, 3] = point - np.einsum("mij,mj->mi", rot, local)
    return out


def antipodal_pairs(obj, mu: float = MU, max_width: float = np.inf):
    """Ray-cast pairs from every surface sample: (p1 (N, 3), p2 (N, 3), valid (N,) bool)."""
    import trimesh
    from trimesh.ray.ray_triangle import RayMeshIntersector

    mesh = trimesh.Trimesh(np.asarray(obj.vertices), np.asarray(obj.faces), process=False)
    p1 = np.asarray(obj.surface_points, dtype=np.float64)
    n1 = np.asarray(obj.surface_normals, dtype=np.float64)
    n1 = n1 / np.linalg.norm(n1, axis=1, keepdims=True)
    tri, ray, loc = RayMeshIntersector(mesh).intersects_id(
        p1 - 1e-6 * n1, -n1, multiple_hits=True, return_locations=True
    )
    # the exit point: the nearest hit strictly ahead of p1 (the caster also reports p1's own face)
    t = np.einsum("ij,ij->i", loc - p1[ray], -n1[ray])
    ahead = t > 0.5 * MIN_WIDTH
    tri, ray, loc, t = tri[ahead], ray[ahead], loc[ahead], t[ahead]
    order = np.lexsort((t, ray))
    first = order[np.r_[True, ray[order][1:] != ray[order][:-1]]] if len(order) else order
    p2 = np.full_like(p1, np.nan)
    n2 = np.full_like(p1, np.nan)
    p2[ray[first]] = loc[first]
    n2[ray[first]] = mesh.face_normals[tri[first]]
    delta = p2 - p1
    width = np.linalg.norm(delta, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        x = delta / width[:, None]
        cos_min = np.cos(np.arctan(mu))
        valid = (
            np.isfinite(width)
            & (width > MIN_WIDTH)
            & (width < max_width)
            & (np.einsum("ij,ij->i", x, -n1) >= cos_min)
            & (np.einsum("ij,ij->i", x, n2) >= cos_min)
        )
    return p1, p2, valid


def _antipodal(gripper, obj, n: int, rng: np.random.Generator, mu: float):
    ext, ctr = (np.asarray(a, dtype=np.float64) for a in gripper.open_box)
    p1, p2, valid = antipodal_pairs(obj, mu, gripper.stroke - STROKE_MARGIN)
    good = np.flatnonzero(valid)
    acceptance = float(valid.mean())
    if len(good) == 0 or n == 0:
        return np.zeros((0, 4, 4)), np.zeros((0, 2, 3)), acceptance
    idx = good[rng.integers(len(good), size=n)]
    roll = rng.uniform(0.0, 2.0 * np.pi, size=n)
    depth = ctr[2] + np.asarray(DEPTH_FRACTIONS)[rng.integers(len(DEPTH_FRACTIONS), size=n)] * ext[2]
    a, b = p1[idx], p2[idx]
    x = (b - a) / np.linalg.norm(b - a, axis=1, keepdims=True)
    rot = _frames(x, roll)
    # how far the object reaches from the pair midpoint back towards the palm (along -approach)
    mid = 0.5 * (a + b)
    surface = np.asarray(obj.surface_points, dtype=np.float64)
    approach = rot[:, :, 2]
    behind = np.einsum("nj,nj->n", mid, approach) - np.min(surface @ approach.T, axis=0)
    floor, top = ctr[2] - 0.5 * ext[2], ctr[2] + 0.5 * ext[2]
    needed = floor + behind + PALM_CLEARANCE
    depth = np.where(needed <= top, np.maximum(depth, needed), depth)
    local = np.stack([np.full(n, ctr[0]), np.full(n, ctr[1]), depth], axis=1)
    return _poses(rot, 0.5 * (a + b), local), np.stack([a, b], axis=1), acceptance


def _thumb(gripper, obj, n: int, rng: np.random.Generator):
    ext, ctr = (np.asarray(a, dtype=np.float64) for a in gripper.open_box)
    # The object's span along the thumb's normal (the ray through it from p), so the object can be
    # put inside the grasp region: with the thumb face right at p, a small object sat beyond the
    # reach of the fingers, which close only to the palm's centre line.
    p1, p2, valid = antipodal_pairs(obj, np.inf, ext[0] - STROKE_MARGIN)
    good = np.flatnonzero(valid)
    if len(good) == 0 or n == 0:
        return np.zeros((0, 4, 4)), np.zeros((0, 2, 3))
    idx = good[rng.integers(len(good), size=n)]
    p, far = p1[idx], p2[idx]
    normal = np.asarray(obj.surface_normals, dtype=np.float64)[idx]
    normal = normal / np.linalg.norm(normal, axis=1, keepdims=True)
    # tilt the closing axis off the normal by up to THUMB_JITTER, in a uniform direction
    u, v = _perpendicular_basis(normal)
    phi = rng.uniform(0.0, 2.0 * np.pi, size=n)
    tilt = rng.uniform(0.0, THUMB_JITTER, size=n)
    side = np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v
    x = np.cos(tilt)[:, None] * normal + np.sin(tilt)[:, None] * side
    rot = _frames(x, rng.uniform(0.0, 2.0 * np.pi, size=n))
    # the span's midpoint goes to the open box centre, shifted along X by a random share of the
    # room left (the thumb face stays outside p), at a depth uniform over the open box
    width = np.linalg.norm(far - p, axis=1)
    room = np.maximum(0.0, 0.5 * (ext[0] - width))
    shift = rng.uniform(-THUMB_SHIFT, THUMB_SHIFT, size=n) * room
    depth = ctr[2] + rng.uniform(-0.5, 0.5, size=n) * ext[2]
    local = np.stack([ctr[0] + shift, np.full(n, ctr[1]), depth], axis=1)
    poses = _poses(rot, 0.5 * (p + far), local)
    return poses, np.stack([p, far], axis=1)


def collision_flags(scene: Scene, poses: np.ndarray, penetration: float = PENETRATION) -> np.ndarray:
    """(n,) bool: the open gripper at each pose (T_obj_grasp) penetrates the object by > `penetration`.

    MuJoCo C, one pose at a time: `place` (no forward), then kinematics and collision only."""
    m = scene.model
    data = mujoco.MjData(m)
    is_obj = np.zeros(m.ngeom, dtype=bool)
    is_obj[scene.object_geoms] = True
    is_hand = np.zeros(m.ngeom, dtype=bool)
    is_hand[scene.gripper_geoms] = True
    out = np.zeros(len(poses), dtype=bool)
    for i, pose in enumerate(poses):
        place(scene, data, pose, forward=False)
        mujoco.mj_kinematics(m, data)
        mujoco.mj_collision(m, data)
        nc = data.ncon
        if nc == 0:
            continue
        con = data.contact
        g1, g2, dist = con.geom1[:nc], con.geom2[:nc], con.dist[:nc]
        pair = (is_obj[g1] & is_hand[g2]) | (is_obj[g2] & is_hand[g1])
        out[i] = bool(np.any(pair & (dist < -penetration)))
    return out


def sample_candidates(
    gripper,
    obj,
    n: int,
    key,
    *,
    mu: float = MU,
    scene: Scene | None = None,
    check_collisions: bool = True,
) -> Candidates:
    """`n` grasp candidates of `gripper` on `obj`, deterministic in `key` (int seed or JAX key).

    Antipodal pairs for two-finger grippers, thumb-on-normal poses for three-finger ones (module
    docstring). Candidates are drawn with replacement among the valid pairs, each with its own roll
    and depth, so fewer than `n` come back only when the object has no valid pair for this stroke.
    `scene` (from `build_scene(gripper, obj)`) is built when not given and used for the collision
    flags; `check_collisions=False` skips them (all False)."""
    n = int(n)
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    rng = _rng(key)
    mode = grasp_mode(gripper)
    if mode == "antipodal":
        poses, contacts, acceptance = _antipodal(gripper, obj, n, rng, mu)
    else:
        poses, contacts = _thumb(gripper, obj, n, rng)
        acceptance = 1.0
    m = len(poses)
    collides = np.zeros(m, dtype=bool)
    seconds = 0.0
    checked = bool(check_collisions)
    if check_collisions and m:
        scene = scene if scene is not None else build_scene(gripper, obj)
        start = time.perf_counter()
        collides = collision_flags(scene, poses)
        seconds = time.perf_counter() - start
    return Candidates(
        poses=poses,
        collides=collides,
        contact_points=contacts,
        kind=np.full(m, mode),
        requested=n,
        acceptance=acceptance,
        checked=checked,
        check_seconds=seconds,
    )
