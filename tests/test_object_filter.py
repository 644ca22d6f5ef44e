"""The object filter: the open gripper's occupancy grid (procgrip), the JAX lookup (gxjax.experts),
its agreement with the labeller's initial-collision check, and `gxjax.sample` with it on and off."""

from __future__ import annotations

import jax
import numpy as np
import pytest
from scipy.spatial import ConvexHull

import gxjax
import mjx_label
import procgrip
from gxjax._src import experts
from gxjax._src import sample as sample_mod
from procgrip._src.geometry import collision_geoms, forward, geom_points


def exact_depth(gripper, points: np.ndarray) -> np.ndarray:
    """(N,) the deepest a point lies inside any collision geom's hull at s = 0 (m; < 0 outside),
    from the plain hull facets (no merging, no grid): the reference."""
    model = gripper.model()
    data = forward(model, gripper.joint_qpos_indices(model), gripper.q(0.0))
    depth = np.full(len(points), -np.inf)
    for g in collision_geoms(model):
        eq = ConvexHull(geom_points(model, data, int(g))).equations
        depth = np.maximum(depth, -(points @ eq[:, :3].T + eq[:, 3]).max(-1))
    return depth


def lookup(occ, points: np.ndarray) -> np.ndarray:
    """Grid occupancy of base-frame points through the JAX filter (one identity grasp per point)."""
    grasps = np.tile(np.eye(4), (len(points), 1, 1))
    grasps[:, :3, 3] = -points  # T = translate(-p): the origin lands on p in the gripper frame
    inside = ~np.asarray(experts.object_collision_free(grasps, np.zeros((1, 3), np.float32), occ.grid,
                                                       occ.lower, occ.voxel))
    return inside


@pytest.mark.parametrize("family", ["parallel_2f", "revolute_3f"])
def test_occupancy_matches_the_exact_hulls(family):
    g = procgrip.generate(family, 2)
    occ = g.occupancy(margin=0.001)
    assert occ.grid.shape == (128, 128, 128) and occ.grid.any() and not occ.grid.all()
    rng = np.random.default_rng(0)
    lo, hi = occ.lower, occ.lower + 128 * occ.voxel
    points = rng.uniform(lo - 0.01, hi + 0.01, (4000, 3))
    depth = exact_depth(g, points)
    inside = lookup(occ, points)
    slack = np.linalg.norm(occ.voxel) + 2 * procgrip._src.geometry.OCCUPANCY_MERGE
    sure_in, sure_out = depth >= 0.001 + slack, depth <= 0.001 - slack
    assert sure_in.sum() > 50 and sure_out.sum() > 1000  # both sides are exercised
    assert inside[sure_in].all() and not inside[sure_out].any()


def test_a_grasp_moved_with_the_cloud_keeps_its_verdict():
    g = procgrip.generate("parallel_2f", 2)
    occ = g.occupancy()
    rng = np.random.default_rng(1)
    cloud = rng.uniform(-0.06, 0.06, (300, 3)).astype(np.float32) + [0.0, 0.0, 0.1]
    grasps = np.tile(np.eye(4), (64, 1, 1))
    grasps[:, :3, 3] = rng.uniform(-0.05, 0.05, (64, 3))
    free = np.asarray(experts.object_collision_free(grasps, cloud, occ.grid, occ.lower, occ.voxel))
    assert free.any() and not free.all()
    # a rigid motion of the scene (grasps and cloud together) changes nothing
    angle = 0.7
    move = np.eye(4)
    move[:3, :3] = [[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]]
    move[:3, 3] = [0.3, -0.1, 0.2]
    moved = np.asarray(experts.object_collision_free(move @ grasps, cloud @ move[:3, :3].T + move[:3, 3], occ.grid,
                                                     occ.lower, occ.voxel))
    np.testing.assert_array_equal(free, moved)
    far = grasps.copy()
    far[:, :3, 3] += 5.0
    assert np.asarray(experts.object_collision_free(far, cloud, occ.grid, occ.lower, occ.voxel)).all()


def test_filter_agrees_with_the_labellers_initial_collision():
    """On antipodal candidates the simulator flags as colliding or not (MuJoCo, the open hand vs the
    object's convex pieces), the grid on the object's surface samples says the same almost always."""
    g = procgrip.generate("parallel_2f", 3)
    obj = mjx_label.load_object("procedural", 5)
    cands = mjx_label.sample_candidates(g, obj, 96, 0)
    collides = np.asarray(cands.collides, bool)
    assert 10 <= collides.sum() <= len(collides) - 10  # both kinds present
    free = gxjax.object_collision_free(cands.poses, obj.surface_points, g, margin=0.0)
    assert np.mean(free == ~collides) >= 0.9
    assert np.mean(~free[collides]) >= 0.9  # the filter catches the simulator's collisions


def test_sample_drops_grasps_inside_the_object(ci_model_dir):
    model = gxjax.load(ci_model_dir)
    g = procgrip.generate("parallel_2f", 2)
    rng = np.random.default_rng(2)
    cloud = rng.uniform(-1, 1, (600, 3)) * [0.03, 0.02, 0.04]
    face = rng.integers(0, 3, 600)
    cloud[np.arange(600), face] = np.sign(cloud[np.arange(600), face]) * np.array([0.03, 0.02, 0.04])[face]
    key = jax.random.key(0)
    # (16, 8): the shapes of test_gxjax_sample's calls, so the persistent XLA cache serves both
    plain = gxjax.sample(model, cloud, g, key, num_grasps=16, topk=8, planner="diffusion", object_collision=False)
    kept = gxjax.sample(model, cloud, g, key, num_grasps=16, topk=8, planner="diffusion")
    prepared = sample_mod._prepare(model, cloud, g, key).cloud  # the cloud the filter saw
    assert not gxjax.object_collision_free(plain.poses, prepared, g).all()  # the barely trained model collides
    assert len(kept) > 0 and gxjax.object_collision_free(kept.poses, prepared, g).all()
    # the filter only removes: what it keeps is what the plain call ranked, in the same order
    plain_free = np.asarray(plain.poses)[gxjax.object_collision_free(plain.poses, prepared, g)]
    n = min(len(plain_free), len(kept))
    np.testing.assert_allclose(np.asarray(kept.poses)[:n], plain_free[:n], atol=1e-5)
    descriptor = np.asarray(g.descriptor, np.float32)
    assert len(gxjax.sample(model, cloud, descriptor, key, num_grasps=16, topk=8)) == 8  # no geometry: off
    with pytest.raises(ValueError, match="geometry"):
        gxjax.sample(model, cloud, descriptor, key, num_grasps=16, topk=8, object_collision=True)
    with pytest.raises(ValueError, match="object_margin"):
        gxjax.sample(model, cloud, g, key, num_grasps=16, topk=8, object_margin=-1.0)
