"""Scene builder and antipodal candidate sampler (mjx_label.build_scene / sample_candidates)."""

import jax
import mujoco
import numpy as np
import pytest
import trimesh

import mjx_label
import procgrip
from mjx_label._src.candidates import MU, THUMB_JITTER, THUMB_SHIFT, collision_flags
from mjx_label._src.scene import object_world_pose, place

N = 300


def _obj(kind):
    return mjx_label.load_object("procedural", mjx_label.procedural_kinds().index(kind))


@pytest.fixture(scope="module")
def box():
    return _obj("box")


@pytest.fixture(scope="module")
def mug():
    return _obj("mug")


@pytest.fixture(scope="module")
def grippers():
    # parallel seed 1: 10 cm stroke (wider than the box's 3.4 x 2.5 cm sides)
    return {
        "parallel": procgrip.generate("parallel_2f", 1),
        "revolute": procgrip.generate("revolute_2f", 0),
        "three": procgrip.generate("revolute_3f", 0),
    }


def _face_normals(obj, points):
    mesh = trimesh.Trimesh(obj.vertices, obj.faces, process=False)
    _, _, tri = trimesh.proximity.closest_point(mesh, points)
    return mesh.face_normals[tri]


def _assert_rigid(poses):
    rot = poses[:, :3, :3]
    np.testing.assert_allclose(
        np.einsum("nji,njk->nik", rot, rot), np.broadcast_to(np.eye(3), rot.shape), atol=1e-9
    )
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-9)
    np.testing.assert_array_equal(poses[:, 3], np.broadcast_to([0, 0, 0, 1], (len(poses), 4)))


def test_scene_layout_and_place(grippers, mug):
    g = grippers["revolute"]
    scene = mjx_label.build_scene(g, mug)
    m = scene.model
    np.testing.assert_allclose(m.body_ipos[scene.object_body], 0.0, atol=1e-12)
    # light objects are simulated at the protocol's minimum mass, inertia scaled with it
    floor = mjx_label.SceneOptions().min_object_mass
    scale = max(1.0, floor / mug.mass)
    np.testing.assert_allclose(m.body_mass[scene.object_body], max(mug.mass, floor))
    np.testing.assert_allclose(np.sort(m.body_inertia[scene.object_body]), np.linalg.eigvalsh(mug.inertia) * scale,
                               rtol=1e-6)
    np.testing.assert_allclose(m.body_pos[scene.object_body], mug.com)
    assert m.opt.timestep == pytest.approx(mjx_label.Protocol().timestep) == pytest.approx(0.004)
    np.testing.assert_allclose(m.opt.gravity, 0.0)
    assert m.eq_type[scene.weld_id] == mujoco.mjtEq.mjEQ_WELD
    assert set(scene.finger_geoms) == {-1, 1}
    assert len(scene.gripper_qpos) == len(g.joints)
    assert np.all(m.geom_contype[scene.object_geoms] == 1) and np.all(
        m.geom_conaffinity[scene.object_geoms] == 2
    )

    rng = np.random.default_rng(0)
    grasp = np.eye(4)
    grasp[:3, :3] = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    if np.linalg.det(grasp[:3, :3]) < 0:
        grasp[:3, 0] *= -1
    grasp[:3, 3] = [0.03, -0.02, 0.2]
    data = scene.make_data()
    place(scene, data, grasp)
    rot = data.xmat[scene.object_body].reshape(3, 3)
    origin = data.xpos[scene.object_body] - rot @ mug.com  # the object frame's origin in the world
    world = object_world_pose(grasp)
    np.testing.assert_allclose(rot, world[:3, :3], atol=1e-9)
    np.testing.assert_allclose(origin, world[:3, 3], atol=1e-9)
    np.testing.assert_allclose(world @ grasp, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(data.xpos[scene.base_body], 0.0, atol=1e-12)
    np.testing.assert_allclose(data.qpos[scene.gripper_qpos], g.q(0.0))


def test_scene_mass_floor_keeps_heavy_objects(grippers):
    from mjx_label._src.procedural import procedural

    g = grippers["parallel"]
    kind = mjx_label.procedural_kinds().index("box")
    light = procedural(kind)  # ACRONYM's density: a few grams
    heavy = procedural(kind, density=50 * light.density)
    floor = mjx_label.SceneOptions().min_object_mass
    assert light.mass < floor < heavy.mass
    for obj, want in ((light, floor), (heavy, heavy.mass)):
        scene = mjx_label.build_scene(g, obj)
        assert scene.model.body_mass[scene.object_body] == pytest.approx(want, rel=1e-9)
    # the floor is a scene option: zero simulates the object's own mass
    scene = mjx_label.build_scene(g, light, mjx_label.SceneOptions(min_object_mass=0.0))
    assert scene.model.body_mass[scene.object_body] == pytest.approx(light.mass, rel=1e-9)


def test_scene_mjx_put_model(grippers, box):
    from mujoco import mjx

    scene = mjx_label.build_scene(grippers["parallel"], box)
    mjx_model = mjx.put_model(scene.model)
    assert mjx_model.ngeom == scene.model.ngeom


@pytest.mark.parametrize("name", ["parallel", "revolute"])
@pytest.mark.parametrize("kind", ["box", "mug"])
def test_two_finger_candidates(grippers, name, kind):
    g, obj = grippers[name], _obj(kind)
    cand = mjx_label.sample_candidates(g, obj, N, 0)
    assert len(cand) == N and cand.requested == N
    assert set(cand.kind) == {"antipodal"}
    _assert_rigid(cand.poses)
    p1, p2 = cand.contact_points[:, 0], cand.contact_points[:, 1]
    width = np.linalg.norm(p2 - p1, axis=1)
    assert np.all(width < g.stroke)
    x = cand.poses[:, :3, 0]
    np.testing.assert_allclose(x, (p2 - p1) / width[:, None], atol=1e-9)
    cos_cone = np.cos(np.arctan(MU)) - 1e-6
    assert np.all(np.einsum("ij,ij->i", x, -_face_normals(obj, p1)) >= cos_cone)
    assert np.all(np.einsum("ij,ij->i", x, _face_normals(obj, p2)) >= cos_cone)
    # the pair's midpoint lies inside the open swept box, in the grasp frame
    ext, ctr = g.open_box
    mid = 0.5 * (p1 + p2)
    local = np.einsum("nji,nj->ni", cand.poses[:, :3, :3], mid - cand.poses[:, :3, 3])
    assert np.all(np.abs(local - ctr) <= 0.5 * ext + 1e-9)
    assert 0.0 < cand.acceptance <= 1.0


def test_determinism_and_keys(grippers, box):
    g = grippers["parallel"]
    a = mjx_label.sample_candidates(g, box, 50, 7, check_collisions=False)
    b = mjx_label.sample_candidates(g, box, 50, 7, check_collisions=False)
    c = mjx_label.sample_candidates(g, box, 50, 8, check_collisions=False)
    np.testing.assert_array_equal(a.poses, b.poses)
    assert not np.allclose(a.poses, c.poses)
    k1 = mjx_label.sample_candidates(g, box, 50, jax.random.key(3), check_collisions=False)
    k2 = mjx_label.sample_candidates(g, box, 50, jax.random.PRNGKey(3), check_collisions=False)
    k3 = mjx_label.sample_candidates(g, box, 50, jax.random.key(4), check_collisions=False)
    np.testing.assert_array_equal(k1.poses, k2.poses)
    assert not np.allclose(k1.poses, k3.poses)
    assert not a.collides.any()


def test_collision_flags(grippers, box):
    g = grippers["parallel"]
    scene = mjx_label.build_scene(g, box)
    deep = np.eye(4)
    deep[:3, 3] = box.com  # the base origin at the box centre
    away = np.eye(4)
    away[:3, 3] = box.com + [1.0, 0.0, 0.0]
    flags = collision_flags(scene, np.stack([deep, away]))
    assert flags.tolist() == [True, False]
    cand = mjx_label.sample_candidates(g, box, N, 1, scene=scene)
    assert (~cand.collides).sum() > 0  # some collision-free grasps on a 3.4 cm-wide box, 10 cm stroke
    assert cand.collides.sum() > 0
    assert cand.check_seconds > 0


def test_unreachable_object_returns_fewer(box):
    g = procgrip.generate("parallel_2f", 0)  # 5.1 cm stroke
    sphere = _obj("sphere")  # 6.8 cm across: no pair fits
    cand = mjx_label.sample_candidates(g, sphere, 20, 0)
    assert len(cand) == 0 and cand.requested == 20 and cand.poses.shape == (0, 4, 4)


@pytest.mark.parametrize("kind", ["box", "mug"])
def test_three_finger_thumb_outside(grippers, kind):
    g, obj = grippers["three"], _obj(kind)
    assert g.pad_sides[0] == 1  # the thumb pad faces from +X
    cand = mjx_label.sample_candidates(g, obj, N, 2)
    assert len(cand) == N and set(cand.kind) == {"thumb"}
    _assert_rigid(cand.poses)
    p, far = cand.contact_points[:, 0], cand.contact_points[:, 1]
    assert np.all(np.isfinite(far))  # the object's far side along the thumb's normal
    normal = _face_normals(obj, p)
    x = cand.poses[:, :3, 0]
    assert np.all(np.einsum("ij,ij->i", x, normal) >= np.cos(THUMB_JITTER) - 1e-6)
    ext, ctr = g.open_box
    local = np.einsum("nji,nj->ni", cand.poses[:, :3, :3], p - cand.poses[:, :3, 3])
    local_far = np.einsum("nji,nj->ni", cand.poses[:, :3, :3], far - cand.poses[:, :3, 3])
    # the object's span along X lies inside the open region: the thumb face outside p, the
    # fingers' side beyond the far point, the span's middle near the box centre
    assert np.all(local[:, 0] <= ctr[0] + 0.5 * ext[0] + 1e-9)
    assert np.all(local_far[:, 0] >= ctr[0] - 0.5 * ext[0] - 1e-9)
    middle = 0.5 * (local[:, 0] + local_far[:, 0])
    assert np.all(np.abs(middle - ctr[0]) <= THUMB_SHIFT * 0.5 * ext[0] + 1e-6)
    mid = 0.5 * (local + local_far)
    assert np.all(np.abs(mid[:, 2] - ctr[2]) <= 0.5 * ext[2] + 1e-9)
