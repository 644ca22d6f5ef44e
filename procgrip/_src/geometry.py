"""Kinematic geometry of a compiled gripper: forward kinematics along q(s), geom point sets,
the gripper's bounding box, and the swept-volume boxes.

Everything here is in the gripper base frame, which is the world frame of the gripper's own
model (its root body `base` sits at the origin with identity orientation).
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np
from scipy.spatial import ConvexHull, QhullError

from procgrip._src.errors import GripperError

FACE_SPACING = 5e-4  # m between the rays that map a pad face (up to MAX_FACE_RAYS per axis)
MAX_FACE_RAYS = 96
GRAZING_DEPTH = 1e-3  # m: a finger surface this close to the box face trims X, not Z
INTRUSION_SLACK = 2e-5  # m: mesh vertices go through the MJCF text with 6 to 9 significant digits


def forward(model: mujoco.MjModel, qpos_index: np.ndarray, q: np.ndarray) -> mujoco.MjData:
    """Kinematics at joint values `q` (J,) written at qpos addresses `qpos_index` (J,)."""
    data = mujoco.MjData(model)
    data.qpos[:] = model.qpos0
    data.qpos[qpos_index] = q
    mujoco.mj_kinematics(model, data)
    return data


def _unit_sphere(n_lat: int = 5, n_lon: int = 8) -> np.ndarray:
    lat = np.linspace(-np.pi / 2, np.pi / 2, n_lat)
    lon = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    la, lo = np.meshgrid(lat, lon, indexing="ij")
    return np.stack([np.cos(la) * np.cos(lo), np.cos(la) * np.sin(lo), np.sin(la)], -1).reshape(-1, 3)


def geom_local_points(model: mujoco.MjModel, geom_id: int) -> np.ndarray:
    """Points (N, 3) in the geom frame whose convex hull is (or tightly bounds) the geom."""
    # as the enum: `numpy int in (enum, enum)` is False (the tuple compares enum == numpy int), which
    # had refused every cylinder and capsule geom as an unsupported type (thirty-sixth session)
    kind, size = mujoco.mjtGeom(int(model.geom_type[geom_id])), model.geom_size[geom_id]
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T
        return corners * size
    if kind == mujoco.mjtGeom.mjGEOM_MESH:
        mesh = model.geom_dataid[geom_id]
        start, count = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
        return np.asarray(model.mesh_vert[start : start + count], dtype=np.float64)
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return _unit_sphere() * size[0]
    if kind == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        return _unit_sphere() * size
    if kind in (mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_CAPSULE):
        angle = np.linspace(0, 2 * np.pi, 16, endpoint=False)
        ring = np.stack([np.cos(angle), np.sin(angle), np.zeros_like(angle)], -1) * size[0]
        pts = [ring + [0, 0, size[1]], ring - [0, 0, size[1]]]
        if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
            cap = _unit_sphere() * size[0]
            pts += [cap + [0, 0, size[1]], cap - [0, 0, size[1]]]
        return np.concatenate(pts)
    raise GripperError(f"geom {model.geom(geom_id).name!r} has unsupported type {kind} for a gripper")


def geom_points(model: mujoco.MjModel, data: mujoco.MjData, geom_id: int) -> np.ndarray:
    """`geom_local_points` in the base frame, (N, 3)."""
    local = geom_local_points(model, geom_id)
    rot = data.geom_xmat[geom_id].reshape(3, 3)
    return local @ rot.T + data.geom_xpos[geom_id]


def geoms_aabb(model: mujoco.MjModel, data: mujoco.MjData, geom_ids) -> np.ndarray:
    """(2, 3) axis-aligned box of the given geoms."""
    pts = np.concatenate([geom_points(model, data, g) for g in geom_ids])
    return np.stack([pts.min(0), pts.max(0)])


def collision_geoms(model: mujoco.MjModel) -> np.ndarray:
    """Ids of geoms that take part in contacts (contype or conaffinity set)."""
    return np.flatnonzero((model.geom_contype != 0) | (model.geom_conaffinity != 0))


def _inner_surface(model, data, pad_ids, side: int, x_centre: float, ys, zs) -> np.ndarray:
    """Per (y, z) line, the x where a ray from the centre plane towards `side` first meets a pad
    of that side; NaN where it meets none. Returns (len(ys), len(zs))."""
    probe = copy.copy(model)
    probe.geom_group[:] = 0
    probe.geom_rgba[:, 3] = 1.0
    probe.geom_group[pad_ids] = 5
    groups = np.array([0, 0, 0, 0, 0, 1], dtype=np.uint8)
    direction = np.array([float(side), 0.0, 0.0])
    hit = np.full((len(ys), len(zs)), np.nan)
    geom = np.zeros(1, np.int32)
    for i, y in enumerate(ys):
        for k, z in enumerate(zs):
            dist = mujoco.mj_ray(probe, data, np.array([x_centre, y, z]), direction, groups, 1, -1, geom)
            if dist >= 0:
                hit[i, k] = x_centre + side * dist
    return hit


def _face_rect(model, data, ids, side, x_centre, lo_yz, hi_yz):
    """(2, 2) [min, max] of (y, z) of the side's pads as seen along X from the centre plane, or
    None when no ray meets them. Rays on a grid of about `FACE_SPACING` inset from the pads' AABB
    (rays along an edge graze it, and hit or miss by rounding); the face edge lies between the
    last ray that hits and the first that misses, so the rect reaches half a spacing past the hits."""
    spans = hi_yz - lo_yz
    counts = np.clip(np.ceil(spans / FACE_SPACING).astype(int) + 1, 8, MAX_FACE_RAYS)
    inset = np.minimum(1e-6, spans / 4)
    ys = np.linspace(lo_yz[0] + inset[0], hi_yz[0] - inset[0], counts[0])
    zs = np.linspace(lo_yz[1] + inset[1], hi_yz[1] - inset[1], counts[1])
    face = ~np.isnan(_inner_surface(model, data, ids, side, x_centre, ys, zs))
    if not face.any():
        return None
    iy, iz = np.nonzero(face)
    half = 0.5 * np.array([ys[1] - ys[0], zs[1] - zs[0]])
    rect = np.array([[ys[iy.min()], zs[iz.min()]], [ys[iy.max()], zs[iz.max()]]]) + [[-1], [1]] * half
    return np.clip(rect, lo_yz, hi_yz)


def swept_box(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    pad_ids: np.ndarray,
    pad_sides: np.ndarray,
    union_across: bool,
    finger_ids: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The axis-aligned box of free space between the two sides' pads at the posture in `data`.

    X spans from the innermost pad point of side -1 to that of side +1. Y and Z span the pad
    faces seen from the plane midway between them (rays along X that meet a pad of that side):
    for two-finger hands (`union_across=False`) intersected across the two sides, where the pads
    face each other; for three-finger hands (`union_across=True`) Y united over the fingers (the
    space they sweep) and Z intersected where both sides have distal-link material at that height.
    Other finger geoms (`finger_ids`, e.g. a proximal link reaching further in than a tilted
    distal one) then shrink the box so that it stays free of the whole hand.

    Returns (extents (3,), centre (3,)) in metres.
    """
    pad_ids, pad_sides = np.asarray(pad_ids), np.asarray(pad_sides)
    boxes = {s: geoms_aabb(model, data, pad_ids[pad_sides == s]) for s in (-1, 1)}
    x_lo, x_hi = boxes[-1][1, 0], boxes[1][0, 0]
    if x_hi <= x_lo:
        raise GripperError("the finger pads overlap along X: the gripper is not open at this posture")
    x_centre = 0.5 * (x_lo + x_hi)
    rects, inner = {}, {}
    for side in (-1, 1):
        lo, hi = boxes[side][0], boxes[side][1]
        ids = pad_ids[pad_sides == side]
        # The AABB face is the exact innermost point of convex pads; rays only find the face region.
        inner[side] = hi[0] if side < 0 else lo[0]
        rects[side] = _face_rect(model, data, ids, side, x_centre, lo[1:], hi[1:])
        if rects[side] is None:
            raise GripperError(f"no pad surface of side {side:+d} faces the closing axis")
    a, b = rects[-1], rects[1]
    if union_across:
        y_range = (min(a[0, 0], b[0, 0]), max(a[1, 0], b[1, 0]))
    else:
        y_range = (max(a[0, 0], b[0, 0]), min(a[1, 0], b[1, 0]))
    z_range = (max(a[0, 1], b[0, 1]), min(a[1, 1], b[1, 1]))
    if y_range[1] <= y_range[0] or z_range[1] <= z_range[0]:
        if not union_across:
            raise GripperError("the two fingers' pads do not face each other (no overlap in Y/Z)")
        z_range = (min(a[0, 1], b[0, 1]), max(a[1, 1], b[1, 1]))
    lo = np.array([inner[-1], y_range[0], z_range[0]])
    hi = np.array([inner[1], y_range[1], z_range[1]])
    if finger_ids is not None and len(finger_ids):
        lo, hi = _clear_of_fingers(model, data, pad_ids, np.asarray(finger_ids), x_centre, lo, hi)
    return hi - lo, 0.5 * (hi + lo)


class _Hull:
    """A convex geom as vertices, edges and half-spaces, for exact extremes within a box."""

    def __init__(self, points: np.ndarray):
        try:
            hull = ConvexHull(points)
        except QhullError:  # flat point sets: joggle them into a thin solid
            hull = ConvexHull(points, qhull_options="QJ")
        self.vertices = points[hull.vertices]
        simplices = hull.simplices
        edges = np.concatenate([simplices[:, [0, 1]], simplices[:, [1, 2]], simplices[:, [2, 0]]])
        edges = np.unique(np.sort(edges, axis=1), axis=0)
        self.edges = (points[edges[:, 0]], points[edges[:, 1]])
        self.normals, self.offsets = hull.equations[:, :3], hull.equations[:, 3]  # n.x + d <= 0 inside

    def extreme(self, axis: int, maximise: bool, limits: dict[int, tuple[float | None, float | None]]):
        """Max (or min) of coordinate `axis` over the hull within the axis-aligned `limits`
        {axis: (low, high)} (None: unbounded); None where the two do not meet. The extreme lies
        at a vertex of the clipped solid: a hull vertex inside the box, a hull edge through a box
        face, a box edge through the hull, or a box corner inside the hull."""
        low = np.full(3, -np.inf)
        high = np.full(3, np.inf)
        for ax, (a, b) in limits.items():
            low[ax] = -np.inf if a is None else a
            high[ax] = np.inf if b is None else b
        tol = 1e-9
        inside_box = lambda p: np.all((p >= low - tol) & (p <= high + tol), axis=-1)  # noqa: E731
        candidates = [self.vertices[inside_box(self.vertices)]]
        start, stop = self.edges
        for ax in range(3):
            for plane in (low[ax], high[ax]):
                if not np.isfinite(plane):
                    continue
                delta = stop[:, ax] - start[:, ax]
                with np.errstate(divide="ignore", invalid="ignore"):
                    t = (plane - start[:, ax]) / delta
                hit = (t >= 0) & (t <= 1) & (np.abs(delta) > 1e-15)
                p = start[hit] + t[hit, None] * (stop[hit] - start[hit])
                candidates.append(p[inside_box(p)])
        for free in range(3):  # box edges: lines along `free` with the two other coordinates fixed
            a, b = [ax for ax in range(3) if ax != free]
            for va in (low[a], high[a]):
                for vb in (low[b], high[b]):
                    if not (np.isfinite(va) and np.isfinite(vb)):
                        continue
                    base = np.zeros(3)
                    base[a], base[b] = va, vb
                    # n.(base + t e) + d <= 0 for every face: an interval of t
                    rate = self.normals[:, free]
                    rest = self.normals @ base + self.offsets
                    t_lo, t_hi = low[free], high[free]
                    up, down = rate > 1e-15, rate < -1e-15
                    if np.any(~up & ~down & (rest > tol)):
                        continue
                    if up.any():
                        t_hi = min(t_hi, np.min(-rest[up] / rate[up]))
                    if down.any():
                        t_lo = max(t_lo, np.max(-rest[down] / rate[down]))
                    if t_lo <= t_hi + tol:
                        for t in (t_lo, t_hi):
                            if np.isfinite(t):
                                point = base.copy()
                                point[free] = t
                                candidates.append(point[None])
        points = np.concatenate(candidates)
        if len(points) == 0:
            return None
        values = points[:, axis]
        return float(values.max() if maximise else values.min())


def _clear_of_fingers(model, data, pad_ids, finger_ids, x_centre, lo, hi, rounds: int = 8):
    """Fit the box (lo, hi) between the pads and keep it free of every finger geom.

    Each round, per side, the X face goes to the innermost pad surface within the box's Y-Z
    slab, and any finger geom reaching past it is dealt with: one that only grazes the face
    (<= `GRAZING_DEPTH`) trims X; a deeper one (a proximal link's corner at the foot of a tilted
    distal link) costs the Z rows where it sits, unless that would halve the box, when X is
    trimmed after all. Extremes within the slab are exact (from each geom's convex hull). At the
    end each X face sits on the innermost finger surface over the final slab: the box is free
    and touches the hand on both sides."""
    lo, hi = lo.copy(), hi.copy()
    hulls, pads = {}, {}
    pad_set = set(int(g) for g in pad_ids)
    for gid in finger_ids:
        side = int(np.sign(data.geom_xpos[gid, 0] - x_centre))
        if side:
            hull = _Hull(geom_points(model, data, gid))
            hulls.setdefault(side, []).append(hull)
            if int(gid) in pad_set:
                pads.setdefault(side, []).append(hull)

    def slab():
        return {1: (lo[1], hi[1]), 2: (lo[2], hi[2])}

    def innermost(side, among):
        found = [hull.extreme(0, side < 0, slab()) for hull in among.get(side, [])]
        found = [x for x in found if x is not None]
        if not found:
            return None
        return max(found) if side < 0 else min(found)

    def set_face(side, x):
        if side < 0:
            lo[0] = x
        else:
            hi[0] = x

    for _ in range(rounds):
        cut = False
        for side in (-1, 1):
            target = innermost(side, pads)
            if target is not None:
                set_face(side, target)
            face = lo[0] if side < 0 else hi[0]
            deepest = innermost(side, hulls)
            if deepest is None or side * (face - deepest) <= INTRUSION_SLACK:
                continue
            if side * (face - deepest) <= GRAZING_DEPTH:
                set_face(side, deepest)
                continue
            beyond = slab()
            beyond[0] = (face + INTRUSION_SLACK, None) if side < 0 else (None, face - INTRUSION_SLACK)
            z_low = min(z for z in (h.extreme(2, False, beyond) for h in hulls[side]) if z is not None)
            z_high = max(z for z in (h.extreme(2, True, beyond) for h in hulls[side]) if z is not None)
            keep_bottom, keep_top = hi[2] - z_high, z_low - lo[2]
            if max(keep_bottom, keep_top) >= 0.5 * (hi[2] - lo[2]):
                cut = True
                if keep_bottom >= keep_top:
                    lo[2] = z_high
                else:
                    hi[2] = z_low
            else:
                set_face(side, deepest)
        if not cut:
            break
    for side in (-1, 1):
        deepest = innermost(side, hulls)
        if deepest is not None:
            set_face(side, deepest)
    if hi[0] - lo[0] <= 0:
        raise GripperError("the fingers leave no free space between them at this posture")
    return lo, hi


def moving_bodies(model: mujoco.MjModel, qpos_index, q_open, q_closed, tol: float = 1e-6) -> list[int]:
    """Ids of bodies whose pose differs between the open and closed configurations."""
    d0, d1 = forward(model, qpos_index, q_open), forward(model, qpos_index, q_closed)
    moved = np.linalg.norm(d0.xpos - d1.xpos, axis=1) > tol
    moved |= np.abs(np.abs(np.sum(d0.xquat * d1.xquat, axis=1)) - 1.0) > tol
    return [int(b) for b in np.flatnonzero(moved)]


def self_penetrations(model: mujoco.MjModel, data: mujoco.MjData, depth: float = 1e-4) -> list[tuple[str, str, float]]:
    """Pairs of the gripper's own geoms that interpenetrate by more than `depth` m at the posture in
    `data`. Links joined by a joint (parent and child body) are allowed to touch, as MuJoCo allows
    once the base is free. The collision bits that normally switch self-contacts off are overridden
    on a copy of the model."""
    probe = copy.copy(model)
    probe.geom_contype[:] = 1
    probe.geom_conaffinity[:] = 1
    probe.body_contype[:] = 1  # the broadphase filters on these per-body unions first
    probe.body_conaffinity[:] = 1
    probe.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    scratch = mujoco.MjData(probe)
    scratch.qpos[:] = data.qpos
    mujoco.mj_forward(probe, scratch)
    pairs = []
    for contact in scratch.contact[: scratch.ncon]:
        b1, b2 = probe.geom_bodyid[contact.geom1], probe.geom_bodyid[contact.geom2]
        if probe.body_parentid[b1] == b2 or probe.body_parentid[b2] == b1:
            continue
        if contact.dist < -depth:
            pairs.append((probe.geom(contact.geom1).name, probe.geom(contact.geom2).name, float(contact.dist)))
    return pairs


OCCUPANCY_MERGE = 2e-4  # m: Qhull's centrum pre-merge for the occupancy hulls (`_hull_planes`)


def _hull_planes(points: np.ndarray) -> np.ndarray:
    """(F, 4) distinct outward facet planes [n, d] of the convex hull of `points` (n . x + d <= 0
    inside), largest facet first: the large ones cut away most of the hull's bounding box.
    Facets within `OCCUPANCY_MERGE` of coplanar are merged first (Qhull's C-n): a scanned mesh's
    hull of ~2000 facets keeps ~400, and the grid moves by a fraction of a voxel."""
    for options in (f"Qt C-{OCCUPANCY_MERGE}", "Qt"):  # merging fails on hulls of a few points
        try:
            hull = ConvexHull(points, qhull_options=options)
            break
        except QhullError:
            hull = None
    if hull is None:  # a flat or degenerate geom encloses no volume
        return np.zeros((0, 4))
    tri = hull.points[hull.simplices]
    area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=-1)
    planes = hull.equations[np.argsort(-area, kind="stable")]
    _, first = np.unique(np.round(planes, 9), axis=0, return_index=True)  # triangles of one merged facet
    return planes[np.sort(first)]


def occupancy_grid(gripper, s: float, size: int, margin: float):
    """`Gripper.occupancy`: an (size, size, size) bool grid over the bounding box of the collision
    geoms at closing state `s`, a voxel set when its centre is inside some geom's convex hull by at
    least `margin` m. Each hull only visits the voxels of its own bounding box, and its facets go
    in growing chunks, largest first, each on the voxels still inside: a mesh hull of thousands of
    facets stays cheap."""
    from procgrip._src.gripper import Occupancy

    if size < 2 or not (np.isfinite(margin) and margin >= 0):
        raise GripperError(f"occupancy: size must be >= 2 and margin >= 0 m, got size={size}, margin={margin}")
    model = gripper.model()
    data = forward(model, gripper.joint_qpos_indices(model), gripper.q(s))
    hulls = [geom_points(model, data, int(g)) for g in collision_geoms(model)]
    if not hulls:
        raise GripperError(f"gripper {gripper.name!r} has no collision geom")
    every = np.concatenate(hulls)
    lower, upper = every.min(0), every.max(0)
    voxel = np.maximum(upper - lower, 1e-6) / size
    grid = np.zeros((size, size, size), bool)
    for pts in hulls:
        planes = _hull_planes(pts)
        if len(planes) == 0:
            continue
        lo = np.clip(np.floor((pts.min(0) - lower) / voxel).astype(int), 0, size)
        hi = np.clip(np.ceil((pts.max(0) - lower) / voxel).astype(int), 0, size)
        index = np.stack(np.meshgrid(*[np.arange(lo[a], hi[a]) for a in range(3)], indexing="ij"), -1).reshape(-1, 3)
        centres = lower + (index + 0.5) * voxel
        start, chunk = 0, 4
        while start < len(planes) and len(index):
            eq = planes[start : start + chunk]
            inside = (centres @ eq[:, :3].T + eq[:, 3]).max(-1) <= -margin
            index, centres = index[inside], centres[inside]
            start, chunk = start + chunk, 2 * chunk
        grid[index[:, 0], index[:, 1], index[:, 2]] = True
    return Occupancy(grid, lower, voxel, float(margin))
