"""Procedural objects, deterministic from a seed, needing no data.

`seed % len(KINDS)` picks the kind, so seeds 0..10 cover every kind once; the dimensions are then
drawn from `numpy.random.default_rng(seed)`, inside the graspable size range (longest extent
0.05-0.20 m, shortest at least 0.01 m; `objects.LONGEST_EXTENT_*`). The object frame is the centre
of the bounding box. Convex kinds are built as the convex hull of a point set (a cylinder is a
16-sided prism: MJX has no cylinder-mesh or cylinder-box collision); composites are unions of convex
parts, which are kept as the collision pieces (at most 8, so no merging and no CoACD):

  box, cylinder, sphere, capsule, superquadric, convex_hull   one piece
  l_shape, t_shape      2 boxes
  mug                   5 wall sectors + base + 2-bar handle = 8 pieces
  ring                  8 straight torus segments (octagonal cross-section)
  bowl                  16-gon base + 6 flared wall sectors = 7 pieces

The surface mesh of a composite is the boolean union of its parts (trimesh with manifold3d), so
its surface samples never lie on hidden inner faces and its mass counts overlaps once.

`procedural_large(i)` is the shape of seed 1,000,000 + i scaled past the size range (longest
extent 0.22-0.40 m) with the unscaled mass: objects a hand may be too small for.
"""

from __future__ import annotations

import numpy as np

from mjx_label._src.errors import ObjectError
from mjx_label._src.objects import (
    DEFAULT_DENSITY,
    LONGEST_EXTENT_MAX,
    LONGEST_EXTENT_MIN,
    SHORTEST_EXTENT_MIN,
    Object,
    build_object,
    in_size_range,
)

LO, HI, THIN = LONGEST_EXTENT_MIN, LONGEST_EXTENT_MAX, SHORTEST_EXTENT_MIN
# `procedural_large`: longest extent range (m) and where its seeds start
LARGE_LONGEST_MIN, LARGE_LONGEST_MAX = 0.22, 0.40
LARGE_SEED_OFFSET = 1_000_000
# Neighbouring sectors / ring segments overlap by this fraction of their angle: parts that only
# touch along a shared face leave double inner walls in manifold3d's union (measured: 5-16% of
# the surface samples of rings and bowls landed on such hidden faces); overlapping parts do not.
OVERLAP = 0.03


def _ring(radius: float, n: int, z: float, start: float = 0.0, stop: float = 2 * np.pi, closed=True):
    angles = np.linspace(start, stop, n, endpoint=not closed)
    return np.stack([radius * np.cos(angles), radius * np.sin(angles), np.full(n, z)], axis=1)


def _box_points(lo, hi) -> np.ndarray:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], float)
    return lo + corners * (hi - lo)


def _sector(r_in0, r_out0, r_in1, r_out1, z0, z1, a0, a1, n=4) -> np.ndarray:
    """Points of an annular sector between angles a0..a1, radii at z0 and z1 (hull = the piece)."""
    return np.concatenate(
        [
            _ring(r_in0, n, z0, a0, a1, closed=False),
            _ring(r_out0, n, z0, a0, a1, closed=False),
            _ring(r_in1, n, z1, a0, a1, closed=False),
            _ring(r_out1, n, z1, a0, a1, closed=False),
        ]
    )


# --- convex kinds: (points whose hull is the object) ---


def _box(rng):
    extents = rng.permutation(
        np.array([rng.uniform(LO, 0.16), rng.uniform(0.02, 0.09), rng.uniform(0.015, 0.06)])
    )
    return _box_points(-extents / 2, extents / 2)


def _cylinder(rng):
    radius, height = rng.uniform(0.015, 0.05), rng.uniform(LO, 0.18)
    return np.concatenate([_ring(radius, 16, -height / 2), _ring(radius, 16, height / 2)])


def _sphere(rng):
    import trimesh

    return trimesh.creation.icosphere(subdivisions=2, radius=rng.uniform(LO / 2, 0.05)).vertices


def _capsule(rng):
    import trimesh

    radius, length = rng.uniform(0.01, 0.035), rng.uniform(0.0, 0.12)
    return trimesh.creation.capsule(height=length, radius=radius, count=[16, 16]).vertices


def _superquadric(rng):
    """Signed-power superquadric, exponents in [0.3, 1.6] (below 2: convex; 1: ellipsoid)."""
    a = rng.permutation(
        np.array([rng.uniform(0.03, 0.08), rng.uniform(0.015, 0.05), rng.uniform(0.01, 0.04)])
    )
    e1, e2 = rng.uniform(0.3, 1.6, size=2)
    eta, omega = np.meshgrid(
        np.linspace(-np.pi / 2, np.pi / 2, 13), np.linspace(-np.pi, np.pi, 24, endpoint=False)
    )

    def spow(x, e):
        x = np.where(np.abs(x) < 1e-9, 0.0, x)  # cos(pi/2) is 6e-17, whose 0.3th power is not small
        return np.sign(x) * np.abs(x) ** e

    points = np.stack(
        [
            a[0] * spow(np.cos(eta), e1) * spow(np.cos(omega), e2),
            a[1] * spow(np.cos(eta), e1) * spow(np.sin(omega), e2),
            a[2] * spow(np.sin(eta), e1) * np.ones_like(omega),
        ],
        axis=-1,
    ).reshape(-1, 3)
    return np.unique(np.round(points, 9), axis=0)


def _convex_hull(rng):
    extents = rng.permutation(
        np.array([rng.uniform(0.06, HI * 0.8), rng.uniform(0.03, 0.09), rng.uniform(0.02, 0.06)])
    )
    return rng.uniform(-0.5, 0.5, size=(int(rng.integers(10, 25)), 3)) * extents


# --- composites: lists of convex parts (point sets) ---


def _l_shape(rng):
    a, b = rng.uniform(0.06, 0.16, size=2)
    w, t = rng.uniform(0.015, 0.035), rng.uniform(0.015, 0.04)
    return [_box_points([0, 0, 0], [a, w, t]), _box_points([0, w * 0.9, 0], [w, b, t])]


def _t_shape(rng):
    a, b = rng.uniform(0.06, 0.16, size=2)
    w, t = rng.uniform(0.015, 0.035), rng.uniform(0.015, 0.04)
    return [
        _box_points([-a / 2, b - w, 0], [a / 2, b, t]),
        _box_points([-w / 2, 0, 0], [w / 2, b - w * 0.9, t]),
    ]


def _mug(rng):
    r_out, height = rng.uniform(0.03, 0.05), rng.uniform(0.07, 0.13)
    wall = rng.uniform(0.004, 0.008)
    r_in, base = r_out - wall, rng.uniform(0.005, 0.01)
    # five wall sectors; the handle side (+X) sits in the middle of sector 0
    step = 2 * np.pi / 5
    lap = OVERLAP * step
    parts = [
        _sector(r_in, r_out, r_in, r_out, 0.0, height, (k - 0.5) * step - lap, (k + 0.5) * step + lap, n=5)
        for k in range(5)
    ]
    parts.append(np.concatenate([_ring(r_in + wall / 2, 16, 0.0), _ring(r_in + wall / 2, 16, base)]))
    # handle: two straight bars forming a "<" from the wall out to a tip, square section
    half, reach, tube = rng.uniform(0.25, 0.35) * height, rng.uniform(0.02, 0.035), rng.uniform(0.004, 0.007)
    mid = height / 2
    root = r_out - wall / 2
    for sign in (1.0, -1.0):
        ends = np.array([[root, 0.0, mid + sign * half], [r_out + reach, 0.0, mid]])
        offsets = (
            np.array([[dx, dy, dz] for dx in (-tube, tube) for dy in (-tube, tube) for dz in (-tube, tube)])
            / 2
        )
        parts.append((ends[:, None, :] + offsets[None]).reshape(-1, 3))
    return parts


def _torus_ring(rng):
    outer = rng.uniform(0.06, 0.16)
    tube = rng.uniform(max(THIN / 2 + 0.001, 0.08 * outer), 0.16 * outer)
    major = outer / 2 - tube
    phi = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    parts = []
    for k in range(8):
        points = []
        for theta in (2 * np.pi * (k - OVERLAP) / 8, 2 * np.pi * (k + 1 + OVERLAP) / 8):
            radius = major + tube * np.cos(phi)
            points.append(
                np.stack([radius * np.cos(theta), radius * np.sin(theta), tube * np.sin(phi)], axis=1)
            )
        parts.append(np.concatenate(points))
    return parts


def _bowl(rng):
    top = rng.uniform(0.035, 0.08)
    bottom = top * rng.uniform(0.4, 0.7)
    height, wall = rng.uniform(0.03, 0.07), rng.uniform(0.004, 0.008)
    base = rng.uniform(0.004, 0.008)
    parts = [np.concatenate([_ring(bottom, 16, 0.0), _ring(bottom, 16, base)])]
    step = 2 * np.pi / 6
    for k in range(6):
        a0, a1 = (k - OVERLAP) * step, (k + 1 + OVERLAP) * step
        parts.append(_sector(bottom - wall, bottom, top - wall, top, 0.0, height, a0, a1, n=4))
    return parts


CONVEX_KINDS = {
    "box": _box,
    "cylinder": _cylinder,
    "sphere": _sphere,
    "capsule": _capsule,
    "superquadric": _superquadric,
    "convex_hull": _convex_hull,
}
COMPOSITE_KINDS = {"l_shape": _l_shape, "t_shape": _t_shape, "mug": _mug, "ring": _torus_ring, "bowl": _bowl}
KINDS = tuple(CONVEX_KINDS) + tuple(COMPOSITE_KINDS)


def kind_of(seed: int) -> str:
    """The kind that `procedural(seed)` builds."""
    return KINDS[int(seed) % len(KINDS)]


def _union(parts: list[np.ndarray]):
    import trimesh

    hulls = [trimesh.convex.convex_hull(p) for p in parts]
    try:
        union = trimesh.boolean.union(hulls, engine="manifold")
    except (ImportError, ModuleNotFoundError) as err:  # manifold3d ships with trimesh's extras
        raise ObjectError(
            "procedural composites need manifold3d for mesh unions: pip install manifold3d"
        ) from err
    # parts meeting along coincident faces leave zero-volume sliver shells beside the solid: drop them
    bodies = union.split(only_watertight=False)
    scale = float(np.max(union.extents))
    keep = [b for b in bodies if abs(b.volume) > 1e-9 * scale**3]
    return keep[0] if len(keep) == 1 else trimesh.util.concatenate(keep)


def _shape(seed: int):
    """(kind, vertices (V, 3), faces (F, 3), convex parts or None) of a seed's object, in its
    bounding-box frame, clamped into the size range (uniform scale)."""
    import trimesh

    if int(seed) != seed or seed < 0:
        raise ObjectError(f"procedural objects take a seed >= 0, got {seed!r}")
    seed = int(seed)
    kind = kind_of(seed)
    rng = np.random.default_rng([seed, 0x0B1EC7])
    if kind in CONVEX_KINDS:
        parts = None
        mesh = trimesh.convex.convex_hull(np.asarray(CONVEX_KINDS[kind](rng), np.float64))
    else:
        parts = [np.asarray(p, np.float64) for p in COMPOSITE_KINDS[kind](rng)]
        mesh = _union(parts)
    centre = mesh.bounds.mean(axis=0)
    vertices = np.asarray(mesh.vertices) - centre
    extents = np.ptp(vertices, axis=0)
    factor = float(np.clip(extents.max(), LO, HI) / extents.max())
    vertices = vertices * factor
    if parts is not None:
        parts = [(p - centre) * factor for p in parts]
    if not in_size_range(np.ptp(vertices, axis=0)):
        raise ObjectError(
            f"procedural seed {seed} ({kind}) fell outside the size range: {np.ptp(vertices, axis=0)}"
        )
    return kind, vertices, np.asarray(mesh.faces), parts


def procedural(seed: int, density: float = DEFAULT_DENSITY) -> Object:
    """The procedural object of a seed (>= 0): kind `kind_of(seed)`, dimensions from the seed."""
    kind, vertices, faces, parts = _shape(seed)
    return build_object(
        vertices,
        faces,
        name=f"procedural_{int(seed):05d}_{kind}",
        source="procedural",
        density=density,
        parts=parts,
    )


def procedural_large(index: int, density: float = DEFAULT_DENSITY) -> Object:
    """An oversized object: procedural seed `LARGE_SEED_OFFSET + index` scaled up uniformly so that
    its longest extent is uniform in [LARGE_LONGEST_MIN, LARGE_LONGEST_MAX] m (drawn from the index).

    Why: the size range stops at 0.20 m, so no training object is wider than a wide hand's opening
    in every direction and the discriminator never sees "this hand cannot hold this object" (the
    non-graspable check). The labeller's verdicts on these objects are the missing negatives (and
    the positives where a thin side still fits). The mass is kept at the unscaled object's
    (`density` / factor^3): a failure then says the hand does not fit, not that the object got
    heavy. The offset keeps the seeds apart from `procedural`'s, so no held-out shape comes back
    scaled up in training.
    """
    if int(index) != index or index < 0:
        raise ObjectError(f"procedural_large objects take an index >= 0, got {index!r}")
    kind, vertices, faces, parts = _shape(LARGE_SEED_OFFSET + int(index))
    rng = np.random.default_rng([int(index), 0x1A4CE])
    factor = float(rng.uniform(LARGE_LONGEST_MIN, LARGE_LONGEST_MAX) / np.ptp(vertices, axis=0).max())
    return build_object(
        vertices * factor,
        faces,
        name=f"procedural_large_{int(index):05d}_{kind}",
        source="procedural_large",
        density=density / factor**3,
        parts=None if parts is None else [p * factor for p in parts],
    )
