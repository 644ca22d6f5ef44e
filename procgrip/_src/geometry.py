"""Kinematic geometry of a compiled gripper: forward kinematics along q(s), geom point sets,
the gripper's bounding box, and the swept-volume boxes.

Everything here is in the gripper base frame, which is the world frame of the gripper's own
model (its root body `base` sits at the origin with identity orientation).
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np

from procgrip._src.errors import GripperError

# Pads whose inner surface lies within this distance of the side's innermost point form the
# contact face of a two-finger gripper (the flat pad of a Franka finger, the whole inner face of a
# straight parallel finger). 3 mm absorbs mesh facets without taking in recessed finger parts.
PAD_FACE_TOLERANCE = 0.003
RAY_GRID = 48  # rays per axis over each side's pads (a second, 24-ray pass refines the face edges)
FINE_GRID = 24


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
    kind, size = model.geom_type[geom_id], model.geom_size[geom_id]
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


def _face_rect(model, data, ids, side, x_centre, inner, tolerance, lo_yz, hi_yz, n=RAY_GRID):
    """(2, 2) [min, max] of (y, z) over the rays of a grid on [lo_yz, hi_yz] that meet the side's
    pads within `tolerance` of the innermost X; None when no ray does."""
    ys, zs = np.linspace(lo_yz[0], hi_yz[0], n), np.linspace(lo_yz[1], hi_yz[1], n)
    surface = _inner_surface(model, data, ids, side, x_centre, ys, zs)
    face = ~np.isnan(surface) & (np.abs(surface - inner) <= tolerance)
    if not face.any():
        return None
    iy, iz = np.nonzero(face)
    return np.array([[ys[iy.min()], zs[iz.min()]], [ys[iy.max()], zs[iz.max()]]])


def swept_box(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    pad_ids: np.ndarray,
    pad_sides: np.ndarray,
    union_across: bool,
    finger_ids: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The axis-aligned box of free space between the two sides' pads at the posture in `data`.

    X spans from the innermost pad surface of side -1 to that of side +1, found by casting rays
    along X from the plane midway between them. Y and Z span the pad faces: for two-finger hands
    (`union_across=False`) the part of each inner face within `PAD_FACE_TOLERANCE` of its innermost
    point, intersected across the two sides (where the pads face each other); for three-finger
    hands (`union_across=True`) the whole distal links, Y united over the fingers (the space they
    sweep), Z intersected where both sides have material at that height. Other finger geoms
    (`finger_ids`, e.g. a proximal link reaching further in than a tilted distal one) then shrink
    the X span so that the box stays free of the whole hand.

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
        tolerance = np.inf if union_across else PAD_FACE_TOLERANCE
        rect = _face_rect(model, data, ids, side, x_centre, inner[side], tolerance, lo[1:], hi[1:])
        if rect is None:
            raise GripperError(f"no pad surface of side {side:+d} faces the closing axis")
        # second pass: a fine grid around the coarse edges (one coarse spacing either side)
        spacing = (hi[1:] - lo[1:]) / (RAY_GRID - 1)
        fine = _face_rect(
            model, data, ids, side, x_centre, inner[side], tolerance,
            np.maximum(rect[0] - spacing, lo[1:]), np.minimum(rect[1] + spacing, hi[1:]), FINE_GRID,
        )
        rects[side] = rect if fine is None else fine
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
        lo, hi = _clear_of_fingers(model, data, np.asarray(finger_ids), x_centre, lo, hi)
    return hi - lo, 0.5 * (hi + lo)


def _clear_of_fingers(model, data, finger_ids, x_centre, lo, hi, rounds: int = 6):
    """Shrink the box (lo, hi) until no finger geom reaches into it. Each round finds, per side, the
    finger surface inside the box by rays along X and cuts a slab off: the Z rows at the bottom or
    top where the intrusion sits (a proximal link's corner at the foot of a tilted distal link costs
    a few rows, not millimetres of opening), or the X side when that would halve the height."""
    lo, hi = lo.copy(), hi.copy()
    for _ in range(rounds):
        changed = False
        for side in (-1, 1):
            ids = finger_ids[np.sign(data.geom_xpos[finger_ids, 0] - x_centre) == side]
            if len(ids) == 0:
                continue
            ys, zs = np.linspace(lo[1], hi[1], RAY_GRID), np.linspace(lo[2], hi[2], RAY_GRID)
            surface = _inner_surface(model, data, ids, side, x_centre, ys, zs)
            face = lo[0] if side < 0 else hi[0]
            inside = ~np.isnan(surface) & ((surface > face + 1e-7) if side < 0 else (surface < face - 1e-7))
            if not inside.any():
                continue
            rows = np.flatnonzero(inside.any(axis=0))
            step = zs[1] - zs[0]
            x_cut = np.nanmax(surface[inside]) if side < 0 else np.nanmin(surface[inside])
            # Keep the opening (the descriptor's key number, the stroke) unless cutting rows would
            # take away more than half of the box's height.
            keep_bottom = hi[2] - (zs[rows.max()] + step)
            keep_top = (zs[rows.min()] - step) - lo[2]
            best = "bottom" if keep_bottom >= keep_top else "top"
            if max(keep_bottom, keep_top) < 0.5 * (hi[2] - lo[2]):
                best = "x"
            if best == "x" and ((hi[0] - x_cut) if side < 0 else (x_cut - lo[0])) <= 0:
                raise GripperError("the fingers leave no free space between them at this posture")
            if best == "x":
                lo[0], hi[0] = (x_cut, hi[0]) if side < 0 else (lo[0], x_cut)
            elif best == "bottom":
                lo[2] = zs[rows.max()] + step
            else:
                hi[2] = zs[rows.min()] - step
            changed = True
        if not changed:
            return lo, hi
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
