"""Fixed-topology convex meshes for MJX: any object piece becomes arrays of one shape.

MJX (mujoco-mjx 3.17, JAX implementation) collides meshes by SAT over a `ConvexMesh` (vertices,
polygon faces, face normals, edges and the two face normals beside each edge) that `put_model`
derives from each mesh; the array shapes follow the mesh, so a new object would mean a new compile.
Here every piece of at most V vertices is laid out in the same shapes: V vertices, F = 2V - 4 faces
(the most a hull of V points has) of P vertices each, E = 3V - 6 edges. Padding repeats a real
element (vertex 0, face 0, edge 0, a polygon's last vertex), which changes no support value, face
or edge test of the SAT, so the padded mesh collides exactly like the unpadded one.

Coplanar triangles are merged into one polygon (as MJX does), because SAT picks the first face
with the best normal as the reference for clipping the contact manifold: with a flat side split
into triangles the chosen triangle need not be under the contact. A merged polygon with more than
P vertices keeps every k-th vertex (again as MJX does), a slightly smaller convex face.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, QhullError

FACE_VERTICES = 12  # P: vertices per polygon face; the manifold clipping costs O(P^2) per pair
_COPLANAR_COS = 1.0 - 1e-6


def template_sizes(max_vertices: int) -> tuple[int, int, int]:
    """(F, E, P): faces, edges and polygon vertices of the template for V = max_vertices."""
    return 2 * max_vertices - 4, 3 * max_vertices - 6, FACE_VERTICES


def _ccw_polygon(points: np.ndarray, ids: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """`ids` ordered counter-clockwise about `normal` (right-handed), as MJX's clipping expects."""
    p = points[ids]
    centre = p.mean(0)
    u = p[0] - centre
    u = u - normal * (u @ normal)
    if np.linalg.norm(u) < 1e-12:
        u = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    angle = np.arctan2((p - centre) @ v, (p - centre) @ u)
    return ids[np.argsort(angle)]


def convex_template(points: np.ndarray, max_vertices: int) -> dict[str, np.ndarray]:
    """The fixed-shape convex mesh of the hull of `points` (n <= max_vertices, 3), metres.

    Returns {"vert" (V, 3), "face" (F, P, 3) polygon vertex positions, "face_normal" (F, 3) outward
    unit normals, "edge" (E, 2) int vertex ids, "edge_face_normal" (E, 2, 3)}, float64 except edge.
    Raises ValueError for more than V points or a flat point set.
    """
    points = np.asarray(points, dtype=np.float64)
    n_faces, n_edges, n_poly = template_sizes(max_vertices)
    try:
        hull = ConvexHull(points)
    except (QhullError, ValueError) as exc:
        raise ValueError(f"convex piece of {len(points)} points has no 3-d hull: {exc}") from None
    used = np.unique(hull.simplices)
    if len(used) > max_vertices:
        raise ValueError(f"convex piece has {len(used)} hull vertices, more than {max_vertices}")
    remap = np.full(len(points), -1)
    remap[used] = np.arange(len(used))
    vert = points[used]
    centre = vert.mean(0)

    # triangles with outward normals (qhull's equations point outward), grouped by plane
    tri = remap[hull.simplices]
    normals = hull.equations[:, :3] / np.linalg.norm(hull.equations[:, :3], axis=1, keepdims=True)
    offsets = np.einsum("ij,ij->i", normals, vert[tri[:, 0]])
    groups: list[list[int]] = []
    for t in range(len(tri)):
        for grp in groups:
            g0 = grp[0]
            if normals[t] @ normals[g0] > _COPLANAR_COS and abs(offsets[t] - offsets[g0]) < 1e-7:
                grp.append(t)
                break
        else:
            groups.append([t])

    polygons, poly_normals = [], []
    for grp in groups:
        normal = normals[grp].mean(0)
        normal /= np.linalg.norm(normal)
        ids = _ccw_polygon(vert, np.unique(tri[grp]), normal)
        if len(ids) > n_poly:
            ids = ids[:: len(ids) // n_poly + 1]
        polygons.append(ids)
        poly_normals.append(normal)

    # edges between two different faces, each with its two face normals
    edge_faces: dict[tuple[int, int], list[int]] = {}
    for f, ids in enumerate(polygons):
        for a, b in zip(ids, np.roll(ids, -1)):
            if a != b:
                edge_faces.setdefault((min(a, b), max(a, b)), []).append(f)
    edges = [(e, fs) for e, fs in edge_faces.items() if len(fs) == 2]

    face = np.empty((n_faces, n_poly, 3))
    face_normal = np.empty((n_faces, 3))
    for f in range(n_faces):
        ids = polygons[f if f < len(polygons) else 0]
        padded = np.concatenate([ids, np.full(n_poly - len(ids), ids[-1])])
        face[f] = vert[padded]
        face_normal[f] = poly_normals[f if f < len(polygons) else 0]
    edge = np.empty((n_edges, 2), dtype=np.int32)
    edge_face_normal = np.empty((n_edges, 2, 3))
    for k in range(n_edges):
        (a, b), fs = edges[k if k < len(edges) else 0]
        edge[k] = (a, b)
        edge_face_normal[k] = (poly_normals[fs[0]], poly_normals[fs[1]])
    vert_out = np.concatenate([vert, np.repeat(vert[:1], max_vertices - len(vert), axis=0)])
    if np.any((face_normal * (face[:, 0] - centre)).sum(1) <= 0):
        raise ValueError("convex piece has an inward face normal (degenerate hull)")
    return {
        "vert": vert_out,
        "face": face,
        "face_normal": face_normal,
        "edge": edge,
        "edge_face_normal": edge_face_normal,
    }
