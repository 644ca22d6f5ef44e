"""mjx_label objects: procedural kinds, mass properties, surface samples, MJX piece template,
splits, user meshes, errors and the pybullet random objects."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull

import mjx_label
from mjx_label import (
    LONGEST_EXTENT_MAX,
    LONGEST_EXTENT_MIN,
    MAX_PIECE_VERTICES,
    MAX_PIECES,
    NUM_SURFACE_POINTS,
    SHORTEST_EXTENT_MIN,
    Object,
    ObjectError,
    load_object,
)

KINDS = mjx_label.procedural_kinds()
COMPOSITES = ("l_shape", "t_shape", "mug", "ring", "bowl")
HAS_PYBULLET_DATA = importlib.util.find_spec("pybullet_data") is not None


def test_registry():
    assert mjx_label.object_sources()[0] == "procedural"
    assert "pybullet_random" in mjx_label.object_sources()
    assert mjx_label.source_size("procedural") is None
    assert mjx_label.source_size("pybullet_random") == 1000
    assert mjx_label.source_size("procedural_large") is None
    assert set(COMPOSITES) <= set(KINDS) and len(KINDS) == 11
    with pytest.raises(ObjectError, match="unknown object source"):
        load_object("nope", 0)
    with pytest.raises(ObjectError, match="seed"):
        load_object("procedural", -1)


@pytest.mark.parametrize("seed", range(len(KINDS)))
def test_procedural_kind(seed):
    obj = load_object("procedural", seed)
    kind = KINDS[seed]
    assert obj.name.endswith(kind) and obj.source == "procedural"
    # deterministic: a fresh build gives the same content
    again = mjx_label._src.procedural.procedural(seed)
    assert again.hash == obj.hash and np.array_equal(again.surface_points, obj.surface_points)
    assert load_object("procedural", seed + len(KINDS)).hash != obj.hash  # same kind, other dimensions

    # size range
    extents = obj.extents
    assert LONGEST_EXTENT_MIN - 1e-9 <= extents.max() <= LONGEST_EXTENT_MAX + 1e-9
    assert extents.min() >= SHORTEST_EXTENT_MIN - 1e-9
    assert obj.in_size_range

    # mass properties of the closed mesh
    assert obj.mass_from == "mesh"
    mesh = trimesh.Trimesh(obj.vertices, obj.faces, process=False)
    assert mesh.is_volume
    assert obj.mass > 0 and np.isclose(obj.mass, mesh.volume * obj.density)
    assert np.allclose(obj.inertia, obj.inertia.T) and np.linalg.eigvalsh(obj.inertia).min() > 0
    lo, hi = obj.vertices.min(0), obj.vertices.max(0)
    assert np.all(obj.com > lo) and np.all(obj.com < hi)

    # surface samples: on the mesh, unit outward normals
    points, normals = obj.surface_points, obj.surface_normals
    assert points.shape == normals.shape == (NUM_SURFACE_POINTS, 3)
    assert np.all(np.isfinite(points)) and np.allclose(np.linalg.norm(normals, axis=1), 1.0)
    sub = slice(0, 256)
    _, distance, tri = trimesh.proximity.closest_point(mesh, points[sub])
    assert distance.max() < 1e-6
    # the closest face's normal (a point on an edge may find the neighbouring face)
    assert np.mean(np.einsum("ij,ij->i", normals[sub], mesh.face_normals[tri]) > 0.99) > 0.95
    # outward: a point pushed 0.5 mm along its normal is outside the mesh, 0.5 mm against it inside
    # (trimesh: signed distance > 0 inside); composites' parts overlap a little, which leaves ~1 mm^2
    # notch faces where an inward push can leave the solid again
    outside = trimesh.proximity.signed_distance(mesh, points[sub] + 5e-4 * normals[sub])
    inside = trimesh.proximity.signed_distance(mesh, points[sub] - 5e-4 * normals[sub])
    assert np.all(outside < 0)
    assert np.mean(inside > 0) >= 0.97 and inside.min() > -3e-4

    # MJX template and MuJoCo C pieces
    assert obj.pieces.shape == (MAX_PIECES, MAX_PIECE_VERTICES, 3) and obj.pieces.dtype == np.float32
    assert obj.piece_mask.shape == (MAX_PIECES,) and obj.vertex_mask.shape == (MAX_PIECES, MAX_PIECE_VERTICES)
    n_pieces = int(obj.piece_mask.sum())
    assert n_pieces == len(obj.parts) >= 1
    assert not obj.vertex_mask[~obj.piece_mask].any() and obj.vertex_mask[obj.piece_mask].any(axis=1).all()
    assert np.all(obj.piece_mask[:n_pieces])
    for k in range(n_pieces):
        piece = obj.pieces[k][obj.vertex_mask[k]].astype(np.float64)
        assert 4 <= len(piece) <= MAX_PIECE_VERTICES
        assert len(ConvexHull(piece).vertices) == len(piece)  # convex position: every vertex extreme
        assert np.all(piece >= lo - 1e-3) and np.all(piece <= hi + 1e-3)
        assert len(obj.parts[k][0]) == len(piece) and trimesh.Trimesh(*obj.parts[k]).is_volume
        padded = obj.pieces[k][~obj.vertex_mask[k]]
        assert np.all(padded == obj.pieces[k][0])
    if kind in COMPOSITES:
        assert n_pieces > 1 and obj.decomposition == "parts"
    else:
        assert n_pieces == 1 and obj.decomposition == "hull"

    # immutable
    with pytest.raises(ValueError):
        obj.vertices[0, 0] = 1.0


@pytest.mark.parametrize("index", [1, 7])  # a sphere (one hull) and a mug (parts)
def test_procedural_large_is_the_procedural_shape_scaled_past_the_size_range(index):
    from mjx_label._src.procedural import LARGE_LONGEST_MAX, LARGE_LONGEST_MIN, LARGE_SEED_OFFSET

    big = load_object("procedural_large", index)
    base = load_object("procedural", LARGE_SEED_OFFSET + index)
    assert big.source == "procedural_large" and big.name.startswith("procedural_large_")
    assert LARGE_LONGEST_MIN <= big.extents.max() <= LARGE_LONGEST_MAX and not big.in_size_range
    factor = big.extents.max() / base.extents.max()
    assert np.allclose(big.extents, base.extents * factor, rtol=1e-6)
    # the mass stays the unscaled object's, so a failure means "does not fit", not "too heavy"
    assert np.isclose(big.mass, base.mass, rtol=1e-6)
    assert big.decomposition == base.decomposition and len(big.parts) == len(base.parts)
    assert np.all(big.pieces[big.vertex_mask] <= big.vertices.max(0) + 1e-3)
    assert mjx_label._src.procedural.procedural_large(index).hash == big.hash  # deterministic
    with pytest.raises(ObjectError, match="index"):
        load_object("procedural_large", -1)


def test_split_stable_and_roughly_80_20():
    objs = [load_object("procedural", s) for s in range(200)]
    splits = [obj.split for obj in objs]
    assert splits == [mjx_label.split_of(obj) for obj in objs]
    assert len({obj.hash for obj in objs}) == 200
    share = splits.count("train") / len(splits)
    assert 0.7 <= share <= 0.9, share
    # tiny float noise (well below the 1e-7 m hashing grid) does not change the hash
    obj = objs[1]
    noisy = mjx_label._src.objects.build_object(
        obj.vertices + 1e-12, obj.faces, name="noisy", source="mesh", parts=[p[0] for p in obj.parts]
    )
    assert noisy.hash == obj.hash and noisy.split == obj.split


@pytest.mark.parametrize("ext", ["stl", "obj", "ply"])
def test_from_mesh_round_trip(tmp_path, ext):
    obj = load_object("procedural", 1)  # a cylinder prism: convex, one piece
    path = tmp_path / f"thing.{ext}"
    trimesh.Trimesh(obj.vertices, obj.faces, process=False).export(path)
    loaded = Object.from_mesh(path, density=obj.density)
    assert loaded.name == "thing" and loaded.source == "mesh" and loaded.decomposition == "hull"
    assert np.isclose(loaded.mass, obj.mass, rtol=1e-5)
    assert np.allclose(loaded.com, obj.com, atol=1e-6)
    assert np.allclose(loaded.inertia, obj.inertia, rtol=1e-4, atol=1e-12)
    assert np.allclose(np.sort(loaded.vertices, axis=0), np.sort(obj.vertices, axis=0), atol=1e-6)
    # scale and name
    big = Object.from_mesh(path, scale=2.0, name="big", density=obj.density)
    assert big.name == "big" and np.isclose(big.mass, 8 * loaded.mass, rtol=1e-5)


def test_errors(tmp_path):
    with pytest.raises(ObjectError, match="does not exist"):
        Object.from_mesh(tmp_path / "missing.stl")
    empty = tmp_path / "empty.obj"
    empty.write_bytes(b"")
    with pytest.raises(ObjectError, match="empty"):
        Object.from_mesh(empty)
    no_faces = tmp_path / "points.obj"
    no_faces.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    with pytest.raises(ObjectError):
        Object.from_mesh(no_faces)
    box = trimesh.creation.box([80.0, 50.0, 30.0])  # millimetres
    mm = tmp_path / "box_mm.stl"
    box.export(mm)
    with pytest.raises(ObjectError, match=r"millimetres\? pass scale=0.001"):
        Object.from_mesh(mm)
    assert Object.from_mesh(mm, scale=0.001).in_size_range
    vertices = np.asarray(box.vertices, np.float64) * 1e-3
    vertices[3, 1] = np.nan
    with pytest.raises(ObjectError, match="NaN"):
        mjx_label._src.objects.build_object(vertices, box.faces, name="nan", source="mesh")
    flat = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0.1, 0.1, 0]], float)
    with pytest.raises(ObjectError, match="degenerate"):
        mjx_label._src.objects.build_object(
            flat, np.array([[0, 1, 2], [1, 3, 2]]), name="flat", source="mesh"
        )
    text = tmp_path / "mesh.txt"
    text.write_text("x")
    with pytest.raises(ObjectError, match="unsupported format"):
        Object.from_mesh(text)


def test_open_mesh_uses_hull_volume(tmp_path):
    box = trimesh.creation.box([0.06, 0.04, 0.03])
    open_box = trimesh.Trimesh(box.vertices, box.faces[:-2], process=False)  # one side missing
    obj = mjx_label._src.objects.build_object(open_box.vertices, open_box.faces, name="open", source="mesh")
    assert obj.mass_from == "hull" and np.isclose(obj.mass, 0.06 * 0.04 * 0.03 * obj.density)


def test_merge_keeps_at_most_k_pieces():
    from mjx_label._src.objects import merge_pieces

    cubes = [trimesh.creation.box([0.01] * 3).vertices + [0.011 * k, 0, 0] for k in range(11)]
    merged, merges = merge_pieces(cubes, MAX_PIECES, MAX_PIECE_VERTICES)
    assert len(merged) == MAX_PIECES and merges == 3
    assert all(len(p) <= MAX_PIECE_VERTICES for p in merged)
    all_points = np.concatenate(cubes)
    covered = np.concatenate(merged)
    assert np.allclose(covered.min(0), all_points.min(0)) and np.allclose(covered.max(0), all_points.max(0))


@pytest.mark.skipif(not HAS_PYBULLET_DATA, reason="pybullet_data not installed (pip install -e .[objects])")
def test_pybullet_random():
    """Objects 0 and 1; the first ever run decomposes them with CoACD (seconds each, then cached)."""
    for index in (0, 1):
        obj = load_object("pybullet_random", index)
        assert obj.name == f"pybullet_random_{index:03d}" and obj.source == "pybullet_random"
        assert obj.in_size_range and obj.mass > 0 and obj.mass_from == "mesh"
        assert obj.decomposition == "coacd" and 1 <= obj.piece_mask.sum() <= MAX_PIECES
        assert obj.pieces.shape == (MAX_PIECES, MAX_PIECE_VERTICES, 3)
        assert np.isfinite(obj.surface_points).all()
    with pytest.raises(ObjectError, match="0..999"):
        load_object("pybullet_random", 1000)
