"""The `Object` description: a mesh in metres, its content hash, mass properties, convex collision
pieces for MuJoCo C and a fixed-shape padded template of them for MJX, and surface samples.

Frames and units: metres, kilograms. The object frame is the mesh's own origin (DESIGN.md); the
centre of mass `com` is given in that frame. A scene builder must put the free body's frame at
`com` (a free body whose frame lies far from its COM is ill-conditioned and gets ejected) and
offset the collision geoms by `-com`; grasps stay expressed in the object frame.

Collision pieces:
- procedural composites keep the convex parts they were built from; convex shapes are one piece
  (their hull); any other mesh is one piece when volume / hull volume >= `CONVEX_RATIO`, else it is
  decomposed by CoACD (`procgrip.convex_parts`, cached on disk by content);
- every piece is the convex hull of at most `MAX_PIECE_VERTICES` vertices: a hull with more is cut
  down to a farthest-point subset of its own vertices (so the piece stays inside the mesh's hull);
- more than `MAX_PIECES` pieces: the smallest piece (by hull volume) is merged with the piece whose
  merged hull grows least (a neighbour), repeatedly, until `MAX_PIECES` remain. Merging keeps the
  whole object covered (no piece is dropped), at the price of filling some concavity; the number
  of merges is recorded in `Object.merged_pieces`.

Mass properties come from the watertight mesh at `density` (trimesh). A mesh that is not a closed
volume is not rejected: its convex hull's volume and inertia are used instead and
`Object.mass_from` says "hull" (an over-estimate; "mesh" otherwise).
"""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

import numpy as np

from mjx_label._src.errors import ObjectError

MAX_PIECES = 8  # K: pieces in the MJX template
MAX_PIECE_VERTICES = 32  # V: vertices per piece (MJX's convex collision cost grows with it)
NUM_SURFACE_POINTS = 2048  # N: surface samples per object
DEFAULT_DENSITY = 150.0  # kg/m^3, ACRONYM's object density
CONVEX_RATIO = 0.9  # volume / hull volume at or above which a mesh is used as one convex piece
HASH_RESOLUTION = 1e-7  # m: vertices are rounded to this before hashing
TRAIN_FRACTION = 0.8  # share of hashes in the "train" split
# Graspable size range (our grippers' strokes span 3 to 19 cm): the longest extent of every object
# a source yields lies in [LONGEST_EXTENT_MIN, LONGEST_EXTENT_MAX] and its shortest extent is at
# least SHORTEST_EXTENT_MIN (thinner plates are hard to resolve in contact and to pick up).
LONGEST_EXTENT_MIN = 0.05
LONGEST_EXTENT_MAX = 0.20
SHORTEST_EXTENT_MIN = 0.01
MILLIMETRE_EXTENT = 2.0  # m: a mesh longer than this was almost surely written in millimetres


@dataclasses.dataclass(frozen=True, eq=False)
class Object:
    """A rigid object to grasp, in its own frame (the mesh origin), metres and kilograms.

    Attributes:
      name: unique name, e.g. "procedural_00007_mug" or "pybullet_random_042".
      source: the source it came from ("procedural", "pybullet_random", "mesh").
      vertices: mesh vertices (V, 3) float64, m, object frame.
      faces: triangles (F, 3) int32 indexing `vertices`, counter-clockwise seen from outside.
      hash: sha256 hex digest of the vertices rounded to `HASH_RESOLUTION` and the faces.
      density: kg/m^3.
      mass: kg.
      com: centre of mass (3,), m, object frame.
      inertia: inertia tensor about `com` (3, 3), kg m^2, object-frame axes.
      mass_from: "mesh" (the closed mesh) or "hull" (the mesh was not a closed volume).
      parts: convex collision pieces for MuJoCo C, a tuple of (vertices (n, 3) float64, faces (m, 3)
        int32), each the convex hull of its n <= V vertices, object frame.
      pieces: the same pieces as a fixed-shape template (K, V, 3) float32 for MJX; unused vertex
        slots repeat the piece's first vertex, unused pieces are zero.
      piece_mask: (K,) bool, True for the pieces in use.
      vertex_mask: (K, V) bool, True for the vertex slots in use.
      decomposition: how the pieces were made: "parts" (kept from a procedural composite), "hull"
        (one convex piece) or "coacd".
      merged_pieces: how many merges brought the pieces down to K (0 when none were needed).
      surface_points: (N, 3) float64, m, area-weighted samples on the mesh, seeded by `hash`.
      surface_normals: (N, 3) float64, unit outward normals of the faces the points lie on.
    """

    name: str
    source: str
    vertices: np.ndarray
    faces: np.ndarray
    hash: str
    density: float
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    mass_from: str
    parts: tuple
    pieces: np.ndarray
    piece_mask: np.ndarray
    vertex_mask: np.ndarray
    decomposition: str
    merged_pieces: int
    surface_points: np.ndarray
    surface_normals: np.ndarray

    @property
    def extents(self) -> np.ndarray:
        """Axis-aligned bounding-box size (3,), m."""
        return np.ptp(self.vertices, axis=0)

    @property
    def volume(self) -> float:
        """m^3 (of the hull when `mass_from` is "hull")."""
        return self.mass / self.density

    @property
    def split(self) -> str:
        """ "train" or "test", fixed by the content hash (`TRAIN_FRACTION` train)."""
        return split_of(self)

    @property
    def in_size_range(self) -> bool:
        """Whether the object lies in the documented graspable size range."""
        return in_size_range(self.extents)

    @staticmethod
    def from_mesh(
        path: str | Path,
        scale: float = 1.0,
        density: float = DEFAULT_DENSITY,
        name: str | None = None,
    ) -> Object:
        """An object from a mesh file (.obj, .stl, .ply; read by trimesh), its vertices times `scale`.

        The mesh is not rescaled to the size range (a user's object keeps its size; see
        `in_size_range`), but a mesh longer than 2 m is rejected as probably in millimetres.
        Non-convex meshes are decomposed by CoACD (cached on disk by content).
        """
        import trimesh

        path = Path(path)
        if not path.is_file():
            raise ObjectError(f"mesh file {str(path)!r} does not exist")
        ext = path.suffix.lower().lstrip(".")
        if ext not in ("obj", "stl", "ply"):
            raise ObjectError(f"mesh file {str(path)!r}: unsupported format {ext!r} (use obj, stl or ply)")
        if path.stat().st_size == 0:
            raise ObjectError(f"mesh file {str(path)!r} is empty")
        try:
            mesh = trimesh.load(str(path), file_type=ext, force="mesh", process=True)
        except Exception as err:
            raise ObjectError(f"mesh file {str(path)!r} cannot be read: {err}") from err
        if not isinstance(mesh, trimesh.Trimesh):
            raise ObjectError(f"mesh file {str(path)!r} holds no triangles")
        mesh.merge_vertices(merge_tex=True, merge_norm=True)
        if not np.isfinite(scale) or scale <= 0:
            raise ObjectError(f"scale must be a positive number, got {scale!r}")
        return build_object(
            np.asarray(mesh.vertices, np.float64) * float(scale),
            np.asarray(mesh.faces),
            name=name or path.stem,
            source="mesh",
            density=density,
        )


def in_size_range(extents: np.ndarray) -> bool:
    """Whether a bounding box (3,) m lies in the graspable size range (1e-9 m slack)."""
    extents = np.asarray(extents, np.float64)
    return bool(
        LONGEST_EXTENT_MIN - 1e-9 <= extents.max() <= LONGEST_EXTENT_MAX + 1e-9
        and extents.min() >= SHORTEST_EXTENT_MIN - 1e-9
    )


def size_factor(extents: np.ndarray) -> float:
    """The uniform scale that brings a bounding box's longest extent into the size range (1.0 when
    it already is); the shortest extent is checked by `build_object` callers that need it."""
    longest = float(np.max(extents))
    if longest < LONGEST_EXTENT_MIN:
        return LONGEST_EXTENT_MIN / longest
    if longest > LONGEST_EXTENT_MAX:
        return LONGEST_EXTENT_MAX / longest
    return 1.0


def split_of(obj) -> str:
    """ "train" or "test" for an object (or its content hash, a hex str), from the hash's first 8 bytes."""
    digest = obj if isinstance(obj, str) else obj.hash
    return "train" if int(digest[:16], 16) / 2.0**64 < TRAIN_FRACTION else "test"


def content_hash(vertices: np.ndarray, faces: np.ndarray) -> str:
    """sha256 of the vertices (float64, rounded to `HASH_RESOLUTION` m, as int64) and faces (int64)."""
    quantised = np.round(np.asarray(vertices, np.float64) / HASH_RESOLUTION).astype(np.int64)
    digest = hashlib.sha256()
    digest.update(np.int64(len(quantised)).tobytes())
    digest.update(np.ascontiguousarray(quantised).tobytes())
    digest.update(np.ascontiguousarray(np.asarray(faces, np.int64)).tobytes())
    return digest.hexdigest()


def _check_mesh(vertices: np.ndarray, faces: np.ndarray, name: str) -> None:
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) == 0:
        raise ObjectError(f"object {name!r}: vertices must be (V, 3) with V > 0, got {vertices.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        raise ObjectError(f"object {name!r}: the mesh has no triangles (faces {faces.shape})")
    if not np.all(np.isfinite(vertices)):
        raise ObjectError(
            f"object {name!r}: {int(np.sum(~np.isfinite(vertices)))} vertex coordinates are NaN or inf"
        )
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise ObjectError(f"object {name!r}: faces index vertices outside 0..{len(vertices) - 1}")
    longest = float(np.max(np.ptp(vertices, axis=0)))
    if longest > MILLIMETRE_EXTENT:
        raise ObjectError(
            f"object {name!r} is {longest:.4g} m long: millimetres? pass scale=0.001 "
            f"(objects are in metres; graspable objects are {LONGEST_EXTENT_MIN}-{LONGEST_EXTENT_MAX} m)"
        )


def _mass_properties(mesh, density: float, name: str):
    """(mass, com (3,), inertia about com (3, 3), "mesh" | "hull") of a trimesh at `density`."""
    if mesh.area <= 0:
        raise ObjectError(f"object {name!r} is degenerate: zero surface area")
    source, body = "mesh", mesh
    with np.errstate(divide="ignore", invalid="ignore"):  # trimesh divides by a zero volume
        closed = bool(mesh.is_volume)
    if not closed:
        source = "hull"
        try:
            with np.errstate(divide="ignore", invalid="ignore"):
                body = mesh.convex_hull
        except Exception as err:
            raise ObjectError(f"object {name!r} is degenerate: it encloses no volume ({err})") from err
    volume = float(body.volume)
    scale = float(np.max(mesh.extents))
    if not volume > 1e-9 * scale**3:
        raise ObjectError(f"object {name!r} is degenerate: zero volume (flat or open surface)")
    body = body.copy()
    body.density = float(density)
    inertia = np.asarray(body.moment_inertia, np.float64)  # trimesh: about the centre of mass
    inertia = 0.5 * (inertia + inertia.T)
    return float(body.mass), np.asarray(body.center_mass, np.float64), inertia, source


def decimate(points: np.ndarray, max_vertices: int = MAX_PIECE_VERTICES) -> np.ndarray:
    """The vertices (n, 3), n <= max_vertices, of a convex piece spanning `points`: the hull's own
    vertices, cut down to a farthest-point subset of them (started from the vertex farthest from
    the centroid) when there are too many. A subset, so the piece lies inside the points' hull."""
    from scipy.spatial import ConvexHull

    points = np.asarray(points, np.float64)
    hull = points[np.sort(ConvexHull(points).vertices)]
    if len(hull) > max_vertices:
        chosen = [int(np.argmax(np.linalg.norm(hull - hull.mean(0), axis=1)))]
        dist = np.linalg.norm(hull - hull[chosen[0]], axis=1)
        for _ in range(max_vertices - 1):
            k = int(np.argmax(dist))
            chosen.append(k)
            dist = np.minimum(dist, np.linalg.norm(hull - hull[k], axis=1))
        hull = hull[np.sort(chosen)]
        hull = hull[np.sort(ConvexHull(hull).vertices)]
    return hull


def _hull_volume(points: np.ndarray) -> float:
    from scipy.spatial import ConvexHull

    return float(ConvexHull(points).volume)


def merge_pieces(
    pieces: list[np.ndarray], max_pieces: int, max_vertices: int
) -> tuple[list[np.ndarray], int]:
    """Merge convex pieces (vertex sets) until at most `max_pieces` remain: the smallest piece goes
    into the piece whose merged hull adds the least volume. Returns (pieces, merges)."""
    pieces = list(pieces)
    merges = 0
    while len(pieces) > max_pieces:
        volumes = [_hull_volume(p) for p in pieces]
        small = int(np.argmin(volumes))
        best, best_growth = -1, np.inf
        for j, other in enumerate(pieces):
            if j == small:
                continue
            growth = _hull_volume(np.concatenate([pieces[small], other])) - volumes[small] - volumes[j]
            if growth < best_growth:
                best, best_growth = j, growth
        merged = decimate(np.concatenate([pieces[small], pieces[best]]), max_vertices)
        pieces = [p for k, p in enumerate(pieces) if k not in (small, best)] + [merged]
        merges += 1
    return pieces, merges


def template(pieces: list[np.ndarray], max_pieces: int = MAX_PIECES, max_vertices: int = MAX_PIECE_VERTICES):
    """(pieces (K, V, 3) float32, piece_mask (K,) bool, vertex_mask (K, V) bool) of <= K vertex sets."""
    if len(pieces) > max_pieces:
        raise ObjectError(f"{len(pieces)} pieces do not fit a template of {max_pieces}")
    out = np.zeros((max_pieces, max_vertices, 3), np.float32)
    piece_mask = np.zeros(max_pieces, bool)
    vertex_mask = np.zeros((max_pieces, max_vertices), bool)
    for k, piece in enumerate(pieces):
        n = len(piece)
        if n > max_vertices:
            raise ObjectError(f"piece {k} has {n} vertices, more than {max_vertices}")
        out[k, :n] = piece
        out[k, n:] = piece[0]  # padding repeats a real vertex: the hull of the padded set is unchanged
        piece_mask[k] = True
        vertex_mask[k, :n] = True
    return out, piece_mask, vertex_mask


def _surface_samples(mesh, count: int, seed: int):
    """(points (N, 3), unit normals (N, 3)) area-weighted on the mesh's faces."""
    rng = np.random.default_rng(seed)
    areas = np.asarray(mesh.area_faces, np.float64)
    keep = areas > 0
    faces = np.flatnonzero(keep)
    cdf = np.cumsum(areas[keep])
    picks = faces[np.minimum(np.searchsorted(cdf, rng.random(count) * cdf[-1], side="right"), len(faces) - 1)]
    u, v = rng.random(count), rng.random(count)
    flip = u + v > 1.0
    u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
    tri = np.asarray(mesh.vertices, np.float64)[np.asarray(mesh.faces)[picks]]
    points = tri[:, 0] + u[:, None] * (tri[:, 1] - tri[:, 0]) + v[:, None] * (tri[:, 2] - tri[:, 0])
    normals = np.asarray(mesh.face_normals, np.float64)[picks]
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return points, normals


def _readonly(array: np.ndarray) -> np.ndarray:
    array = np.ascontiguousarray(array)
    array.setflags(write=False)
    return array


def build_object(
    vertices: np.ndarray,
    faces: np.ndarray,
    name: str,
    source: str,
    density: float = DEFAULT_DENSITY,
    parts: list[np.ndarray] | None = None,
    num_points: int = NUM_SURFACE_POINTS,
) -> Object:
    """An `Object` from a triangle mesh (metres, object frame) and, for composites, the convex
    parts (vertex sets, same frame) it was built from; without `parts` the pieces come from the
    hull (convex meshes) or CoACD."""
    import trimesh

    vertices = np.asarray(vertices, np.float64)
    faces = np.asarray(faces)
    _check_mesh(vertices, faces, name)
    if not (np.isfinite(density) and density > 0):
        raise ObjectError(f"object {name!r}: density must be positive (kg/m^3), got {density!r}")
    # process=False: merging near-duplicate vertices would break the closed unions manifold3d
    # writes for composites (they hold vertices a few nm apart along coincident faces)
    mesh = trimesh.Trimesh(vertices, faces.astype(np.int64), process=False)
    mesh.remove_unreferenced_vertices()
    if not np.any(mesh.area_faces > 0):
        raise ObjectError(f"object {name!r} is degenerate: every triangle has zero area")
    if mesh.is_volume and mesh.volume < 0:
        mesh.invert()
    mass, com, inertia, mass_from = _mass_properties(mesh, density, name)
    vertices = np.asarray(mesh.vertices, np.float64)
    faces = np.asarray(mesh.faces, np.int32)
    digest = content_hash(vertices, faces)

    if parts is not None:
        decomposition = "parts"
        pieces = [decimate(p) for p in parts]
    else:
        hull_volume = _hull_volume(vertices)
        ratio = float(mesh.volume) / hull_volume if mass_from == "mesh" and hull_volume > 0 else 1.0
        if ratio >= CONVEX_RATIO:
            decomposition, pieces = "hull", [decimate(vertices)]
        else:
            decomposition, pieces = "coacd", _coacd_pieces(vertices, faces, name)
    pieces, merges = merge_pieces(pieces, MAX_PIECES, MAX_PIECE_VERTICES)
    padded, piece_mask, vertex_mask = template(pieces)
    part_meshes = []
    for piece in pieces:
        hull = trimesh.convex.convex_hull(piece)
        part_meshes.append(
            (_readonly(np.asarray(hull.vertices, np.float64)), _readonly(np.asarray(hull.faces, np.int32)))
        )
    points, normals = _surface_samples(mesh, num_points, int(digest[16:32], 16))
    return Object(
        name=name,
        source=source,
        vertices=_readonly(vertices),
        faces=_readonly(faces),
        hash=digest,
        density=float(density),
        mass=mass,
        com=_readonly(com),
        inertia=_readonly(inertia),
        mass_from=mass_from,
        parts=tuple(part_meshes),
        pieces=_readonly(padded),
        piece_mask=_readonly(piece_mask),
        vertex_mask=_readonly(vertex_mask),
        decomposition=decomposition,
        merged_pieces=merges,
        surface_points=_readonly(points),
        surface_normals=_readonly(normals),
    )


def _coacd_pieces(vertices: np.ndarray, faces: np.ndarray, name: str) -> list[np.ndarray]:
    from procgrip import convex_parts, stl_bytes

    parts = convex_parts(
        stl_bytes(vertices, faces), "stl", max_vertices=MAX_PIECE_VERTICES, max_parts=MAX_PIECES
    )
    if not parts:
        raise ObjectError(f"object {name!r}: CoACD returned no convex parts")
    return [decimate(v) for v, _ in parts]
