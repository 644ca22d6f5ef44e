"""Convex decomposition of non-convex collision meshes (CoACD), cached on disk.

MuJoCo and MJX collide a mesh geom as the convex hull of its vertices, so a non-convex collision
mesh (a forked knuckle, a finger with a hollow back, a flange with a step) fills its concavities
and reports contacts where there is free space. The importer replaces such geoms by a few small
convex parts computed here:

- a mesh is decomposed when it is a closed volume (trimesh `is_volume`) and its volume is below
  `convex_threshold` times its hull's volume (`RealGripperConfig.convex_threshold`); open meshes
  are left alone (their volume, hence their convexity, is undefined);
- CoACD runs with `COACD_PARAMS` (coarser and faster than its defaults: every shipped real
  gripper decomposes in about 40 s on 2 cores), at most `max_parts` parts, each decimated to at most
  `max_vertices` hull vertices (the importer passes `hull_vertices`, 32: MJX's convex collision
  cost grows with it), seeded, so the same mesh bytes give the same parts;
- each part is clipped to the mesh's own convex hull (CoACD's parts stand up to ~0.5 mm proud
  of the surface), re-hulled with qhull (outward faces, at most `max_vertices` vertices) and
  returned in the mesh file's own coordinates (unscaled: the frame the MJCF's
  `<mesh scale refpos refquat>` applies to);
- results are memoised in-process and cached on disk under `cache_dir()` (one `.npz` per mesh,
  keyed by the sha256 of the mesh bytes and the parameters, written atomically), so repeated
  imports and the test suite do not run CoACD again.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import struct
import tempfile
from importlib import metadata
from pathlib import Path

import numpy as np

CACHE_VERSION = 2  # bump when the post-processing of CoACD's output changes
# CoACD 1.0.14 settings (`threshold` here is CoACD's concavity bound, not `convex_threshold`).
# Its defaults (threshold 0.05, 150 MCTS iterations, 2000 samples) took 216 s for the eight
# shipped non-convex collision meshes on 2 cores; these take about 38 s, and the parts' union is
# 1.05-1.26 x the mesh volume (their hulls: 1.8-3.0 x) on the xArm and WSG meshes.
# `preprocess_mode="auto"` remeshes self-intersecting inputs (the xArm meshes are unions of
# overlapping shells) into a manifold at `preprocess_resolution`.
COACD_PARAMS = {
    "threshold": 0.1,
    "max_convex_hull": 8,  # the default; `RealGripperConfig.convex_parts` sets it
    "preprocess_mode": "auto",
    "preprocess_resolution": 50,
    "resolution": 800,
    "mcts_nodes": 10,
    "mcts_iterations": 40,
    "mcts_max_depth": 2,
    "pca": False,
    "merge": True,
    "decimate": True,
    "seed": 0,
}
MIN_PART_VOLUME = 1e-6  # parts below this fraction of the mesh hull's volume are dropped (slivers)

_MEMO: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
_CONVEXITY: dict[str, float | None] = {}


def cache_dir() -> Path:
    """`$PROCGRIP_CACHE/coacd`, else `$XDG_CACHE_HOME/procgrip/coacd`, else `~/.cache/procgrip/coacd`."""
    root = os.environ.get("PROCGRIP_CACHE")
    if root:
        return Path(root).expanduser() / "coacd"
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "procgrip" / "coacd"


def load_mesh(data: bytes, ext: str):
    """A trimesh of a mesh file's bytes (positions only: OBJ vertices split by texture coordinates
    or normals are merged back, so the surface is closed where the file's is)."""
    import trimesh

    mesh = trimesh.load(io.BytesIO(data), file_type=ext.lower().lstrip("."), force="mesh", process=True)
    mesh.merge_vertices(merge_tex=True, merge_norm=True)
    return mesh


def _digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def convexity(data: bytes, ext: str) -> float | None:
    """volume / convex-hull volume of a mesh file, or None where it is not a closed volume. For a
    mesh made of overlapping closed shells the volume counts the overlaps twice, so the ratio is
    an upper bound: such a mesh is decomposed only when it is clearly non-convex."""
    key = _digest(data) + ext.lower()
    if key not in _CONVEXITY:
        try:
            mesh = load_mesh(data, ext)
            hull = mesh.convex_hull.volume if mesh.is_volume else 0.0
            _CONVEXITY[key] = float(mesh.volume / hull) if hull > 0 else None
        except Exception:  # noqa: BLE001 - an unreadable mesh is MuJoCo's to report, not ours
            _CONVEXITY[key] = None
    return _CONVEXITY[key]


def coacd_params(max_vertices: int = 32, max_parts: int | None = None) -> dict:
    """The keyword arguments of `coacd.run_coacd`: `COACD_PARAMS` with the vertex and part caps."""
    params = {**COACD_PARAMS, "max_ch_vertex": int(max_vertices)}
    if max_parts is not None:
        params["max_convex_hull"] = int(max_parts)
    return params


def cache_key(data: bytes, max_vertices: int = 32, max_parts: int | None = None) -> str:
    try:
        version = metadata.version("coacd")
    except metadata.PackageNotFoundError:
        version = "unknown"
    tag = json.dumps(
        {"params": coacd_params(max_vertices, max_parts), "coacd": version, "cache": CACHE_VERSION},
        sort_keys=True,
    )
    return hashlib.sha256(data + tag.encode()).hexdigest()


def _run_coacd(data: bytes, ext: str, max_vertices: int, max_parts: int | None = None):
    import coacd
    from scipy.spatial import ConvexHull

    mesh = load_mesh(data, ext)
    coacd.set_log_level("error")
    raw = coacd.run_coacd(
        coacd.Mesh(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)),
        **coacd_params(max_vertices, max_parts),
    )
    bound = ConvexHull(np.asarray(mesh.vertices, np.float64))
    parts = []
    for vertices, _ in raw:
        part = _clip_to_hull(np.asarray(vertices, np.float64), bound, max_vertices)
        if part is not None and part.volume > MIN_PART_VOLUME * bound.volume:
            parts.append((np.asarray(part.vertices, np.float64), np.asarray(part.faces, np.int32)))
    return parts


def _clip_to_hull(vertices: np.ndarray, bound, max_vertices: int):
    """The convex part `vertices` intersected with the original mesh's hull `bound` (a scipy
    ConvexHull), as a trimesh with outward faces and at most `max_vertices` vertices; None for a
    sliver. CoACD's manifold remeshing and hull decimation let parts stand up to about 0.5 mm
    proud of the mesh (measured on WSG-FMF.stl): clipped, a flat face flush with the mesh's hull
    (the WSG flange and finger inner faces) stays flush. Too many vertices after clipping: the
    hull of the first `max_vertices` qhull picks (qhull's TA option, as MuJoCo's maxhullvert), a
    subset, so the part stays inside the mesh's hull."""
    import trimesh
    from scipy.optimize import linprog
    from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError

    try:
        own = ConvexHull(vertices)
    except (QhullError, ValueError):  # flat or degenerate point set
        return None
    scale = float(np.max(np.ptp(vertices, axis=0)))
    points = vertices[own.vertices]
    if np.max(points @ bound.equations[:, :3].T + bound.equations[:, 3]) > 1e-7 * scale:
        halfspaces = np.concatenate([own.equations, bound.equations])  # rows (n, d): n.x + d <= 0
        # Chebyshev centre: the point deepest inside both, the interior point qhull needs
        norms = np.linalg.norm(halfspaces[:, :3], axis=1)
        lp = linprog(
            c=[0.0, 0.0, 0.0, -1.0],
            A_ub=np.column_stack([halfspaces[:, :3], norms]),
            b_ub=-halfspaces[:, 3],
            bounds=[(None, None)] * 3 + [(0.0, None)],
            method="highs",
        )
        if not lp.success or lp.x[3] < 1e-6 * scale:
            return None
        try:
            points = HalfspaceIntersection(halfspaces, lp.x[:3]).intersections
        except (QhullError, ValueError):
            return None
        # coplanar planes meet in clusters of nearly equal points: keep one of each
        _, first = np.unique(np.round(points / (1e-6 * scale)), axis=0, return_index=True)
        points = points[np.sort(first)]
    try:
        clipped = ConvexHull(points)
        if len(clipped.vertices) > max_vertices:
            clipped = ConvexHull(points, qhull_options=f"TA{max(max_vertices - 4, 1)}")
    except (QhullError, ValueError):
        return None
    hull = trimesh.convex.convex_hull(points[clipped.vertices])
    return hull if hull.is_volume else None


def _read_cache(path: Path) -> list[tuple[np.ndarray, np.ndarray]] | None:
    try:
        with np.load(path, allow_pickle=False) as npz:
            n = int(npz["count"])
            return [(npz[f"v{k}"].astype(np.float64), npz[f"f{k}"].astype(np.int32)) for k in range(n)]
    except Exception:  # noqa: BLE001 - missing, truncated or foreign cache file: recompute
        return None


def _write_cache(path: Path, parts: list[tuple[np.ndarray, np.ndarray]]) -> None:
    """Atomically: a temp file in the cache folder renamed into place (concurrent writers of the
    same key write the same bytes; the last rename wins)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {"count": np.array(len(parts))}
        for k, (v, f) in enumerate(parts):
            arrays[f"v{k}"], arrays[f"f{k}"] = v, f
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as out:
                np.savez(out, **arrays)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError:  # a read-only or full cache folder only costs speed
        pass


def convex_parts(
    data: bytes, ext: str, max_vertices: int = 32, max_parts: int | None = None
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Convex parts [(vertices (N, 3) float64, faces (M, 3) int32)] of a mesh file, in the file's
    coordinates; memoised, then read from / written to the disk cache, else computed by CoACD."""
    key = cache_key(data, max_vertices, max_parts)
    if key in _MEMO:
        return _MEMO[key]
    path = cache_dir() / f"{key}.npz"
    parts = _read_cache(path)
    if parts is None:
        parts = _run_coacd(data, ext, max_vertices, max_parts)
        _write_cache(path, parts)
    _MEMO[key] = parts
    return parts


def clear_memo() -> None:
    """Forget the in-process results (the disk cache stays)."""
    _MEMO.clear()
    _CONVEXITY.clear()


def stl_bytes(vertices: np.ndarray, faces: np.ndarray) -> bytes:
    """A binary STL of a triangle mesh (float32 coordinates, facet normals from the winding)."""
    vertices = np.asarray(vertices, np.float64)
    tri = vertices[np.asarray(faces)]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(normal, axis=1, keepdims=True)
    normal = np.divide(normal, length, out=np.zeros_like(normal), where=length > 0)
    record = np.zeros(len(tri), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    record["n"], record["v"] = normal, tri
    header = b"procgrip convex part".ljust(80, b" ")
    return header + struct.pack("<I", len(tri)) + record.tobytes()
