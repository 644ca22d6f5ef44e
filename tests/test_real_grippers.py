"""Real grippers imported from pybullet_data and robosuite: import, folder round trip, MJX, closing
in simulation, descriptor plausibility, the Franka acceptance check, and the importers' errors."""

from __future__ import annotations

import importlib.util

import mujoco
import numpy as np
import pytest

import procgrip
from procgrip._src import build, decompose, geometry
from procgrip._src.real import CONFIGS, importers
from procgrip._src.sim import simulate_closing

HAS = {pkg: importlib.util.find_spec(pkg) is not None for pkg in ("pybullet_data", "robosuite")}
NAMES = procgrip.real_gripper_names()


def _needs(name: str):
    package = CONFIGS[name].asset[0]
    reason = f"{package} not installed (pip install -e .[grippers])"
    return pytest.mark.skipif(not HAS[package], reason=reason)


PARAMS = [pytest.param(n, marks=_needs(n)) for n in NAMES]
needs_pybullet = pytest.mark.skipif(not HAS["pybullet_data"], reason="pybullet_data not installed")
needs_robosuite = pytest.mark.skipif(not HAS["robosuite"], reason="robosuite not installed")

_CACHE: dict[str, procgrip.Gripper] = {}


def _gripper(name: str) -> procgrip.Gripper:
    if name not in _CACHE:
        _CACHE[name] = procgrip.real_gripper(name)
    return _CACHE[name]


def _franka_urdf():
    return importers.package_file("pybullet_data", "franka_panda/panda.urdf")


# ---- every shipped gripper ----------------------------------------------------------------------
def test_names():
    shipped = {"franka_panda", "wsg_50", "xarm_gripper", "robosuite_panda", "robosuite_rethink"}
    assert set(NAMES) >= shipped | {"robotiq_2f85", "fourier_right_hand", "inspire_right_hand"}


@pytest.mark.parametrize("name", PARAMS)
def test_imports_with_conventions(name):
    g = _gripper(name)
    assert g.name == name and g.family == CONFIGS[name].family
    # the shipped set: slide jaws and linkages (symmetric about Z), and the five-finger hands
    assert g.family in ("parallel_2f", "revolute_2f", "other")
    assert g.symmetric == (g.family in ("parallel_2f", "revolute_2f"))
    model = g.model()
    assert model.body(1).name == "base" and model.body_parentid[1] == 0 and model.body_jntnum[1] == 0
    assert np.allclose(model.body_pos[1], 0) and np.allclose(model.body_quat[1], [1, 0, 0, 0])
    assert model.nu == len(g.actuators) >= 1
    assert np.allclose(model.actuator_ctrlrange, [[0.0, 1.0]])
    collision = geometry.collision_geoms(model)
    assert np.all(model.geom_contype[collision] == build.GRIPPER_CONTYPE)
    assert np.all(model.geom_conaffinity[collision] == build.GRIPPER_CONAFFINITY)
    assert np.all(model.geom_group[collision] == build.COLLISION_GROUP)
    visual = np.setdiff1d(np.arange(model.ngeom), collision)
    assert np.all(model.geom_group[visual] == build.VISUAL_GROUP)
    assert mujoco.mjtGeom.mjGEOM_CYLINDER not in set(model.geom_type[collision])
    for g_id in collision:  # collision hulls are MJX-sized
        if model.geom_type[g_id] == mujoco.mjtGeom.mjGEOM_MESH:
            mesh = model.geom_dataid[g_id]
            assert model.mesh_graph[model.mesh_graphadr[mesh]] <= 32
    # every mesh file the MJCF names is in the assets, under meshes/
    files = {model.mesh(i).name for i in range(model.nmesh)}
    assert files and all(k.startswith("meshes/") for k in g.assets)
    assert "package://" not in g.xml and "procgrip_asset__" not in g.xml
    # the closing trajectory is a full hand configuration
    jnt = [model.joint(i).name for i in range(model.njnt)]
    assert sorted(jnt) == sorted(g.joints)


@pytest.mark.parametrize("name", PARAMS)
def test_save_load_roundtrip(name, tmp_path):
    g = _gripper(name)
    folder = g.save(tmp_path / name)
    assert (folder / "gripper.xml").is_file() and (folder / "gripper.json").is_file()
    assert all((folder / rel).is_file() for rel in g.assets)
    back = procgrip.load(folder)
    assert back == g
    model = mujoco.MjModel.from_xml_path(str(folder / "gripper.xml"))
    assert model.nu == len(g.actuators)


@pytest.mark.parametrize("name", PARAMS)
def test_mjx_put_model_with_object(name):
    from mujoco import mjx

    g = _gripper(name)
    mjx.put_model(g.model())
    # With an object that collides with the hand, every gripper-object pair must have an MJX
    # collision function (the rethink base cylinder would fail here).
    spec = g.spec()
    body = spec.worldbody.add_body(name="object", pos=list(g.open_box[1]))
    body.add_freejoint()
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.01] * 3, contype=1, conaffinity=2)
    mjx.put_model(spec.compile())


@pytest.mark.parametrize("name", PARAMS)
def test_labels_grasps_on_a_box(name):
    """An imported gripper's mesh files reach the labelling scene (they live in `Gripper.assets`,
    not on disk), and centred antipodal grasps on a box hold it (C backend)."""
    import mjx_label

    g, box = _gripper(name), mjx_label.load_object("procedural", 0)
    cands = mjx_label.sample_candidates(g, box, 24, 0)
    labels = mjx_label.label_grasps(g, box, cands.poses[~cands.collides][:8], backend="c")
    assert len(labels.success) > 0 and labels.success.mean() >= 0.5, labels.success


@pytest.mark.parametrize("name", PARAMS)
def test_closes_in_simulation(name):
    g = _gripper(name)
    run = simulate_closing(g, duration=1.0, ramp=0.5, every=1)
    gaps, qs = run["gap"], run["q"]
    assert np.all(np.isfinite(gaps)) and np.all(np.isfinite(qs))
    assert gaps[-1] < gaps[0] - 0.6 * g.stroke, (gaps[0], gaps[-1], g.stroke)
    # it got (nearly) to the closed configuration and stays there
    span = np.abs(np.asarray(g.closed) - np.asarray(g.open))
    assert np.all(np.abs(qs[-1] - np.asarray(g.closed)) < 0.1 * span + 1e-3)
    assert abs(gaps[-1] - gaps[-50]) < 1e-3


@pytest.mark.parametrize("name", PARAMS)
def test_descriptor_plausible(name):
    g = _gripper(name)
    ext_open, ctr_open = g.open_box
    ext_half, _ = g.half_box
    assert g.descriptor.shape == (12,) and np.all(np.isfinite(g.descriptor))
    assert np.all(ext_open > 0) and np.all(ext_half > 0)
    assert 0.02 <= g.stroke <= 0.25
    assert ext_half[0] < ext_open[0]
    assert 0.0 < ctr_open[2] < g.depth <= 0.3
    if g.symmetric:  # symmetric hands: the box is centred on the closing axis
        assert abs(ctr_open[0]) < 2e-3
    lo, hi = np.asarray(g.bbox)
    assert np.all(hi - lo > 0) and np.max(hi - lo) < 0.5


@pytest.mark.skipif(not HAS["pybullet_data"], reason="pybullet_data not installed")
def test_franka_open_box():
    """The issue's acceptance check: Franka open box within 5 mm of 80 x 18 x 18 mm."""
    g = _gripper("franka_panda")
    assert np.allclose(g.open_box[0], [0.08, 0.018, 0.018], atol=0.005), g.open_box[0]
    assert abs(g.stroke - 0.08) < 0.002


@needs_pybullet
@needs_robosuite
def test_two_franka_sources_agree():
    a, b = _gripper("franka_panda"), _gripper("robosuite_panda")
    assert np.allclose(a.open_box[0], b.open_box[0], atol=0.003)


# (name, joints, the thumb's pad, the fingertip pads' pattern, the joint held to oppose the thumb)
FIVE_FINGER_HANDS = [
    ("fourier_right_hand", 11, "R_thumb_distal_link_col", "R_{}_intermediate_link_col", "R_thumb_proximal_yaw_joint"),
    ("inspire_right_hand", 12, "r_thumb_distal_col", "r_{}_distal_col", "joint_r_thumb_proximal_1"),
]


@needs_robosuite
@pytest.mark.parametrize("name, joints, thumb_pad, finger_pad, held", FIVE_FINGER_HANDS)
def test_five_finger_hand_thumb_against_fingers(name, joints, thumb_pad, finger_pad, held):
    """robosuite's five-finger hands: one thumb pad on +X against the four fingertips on -X (the
    candidate sampler's thumb mode), a human-sized opening in front of the palm, one actuator
    driving every joint, and closing brings the thumb and the fingertips together along X."""
    from mjx_label._src.candidates import grasp_mode

    g = _gripper(name)
    assert g.family == "other" and not g.symmetric and len(g.joints) == joints and g.actuators == ("close",)
    sides = dict(zip(g.pad_geoms, g.pad_sides))
    assert sides.pop(thumb_pad) == 1
    assert set(sides) == {finger_pad.format(f) for f in ("index", "middle", "ring", "pinky")}
    assert set(sides.values()) == {-1} and grasp_mode(g) == "thumb"
    ext, ctr = g.open_box
    assert 0.06 <= ext[0] <= 0.12 and np.all(ext[1:] >= 0.01), ext  # opening 6-12 cm
    assert 0.06 < ctr[2] < g.depth, ctr  # the box sits in front of the palm, below the fingertips
    model = g.model()
    pads = np.array([model.geom(p).id for p in g.pad_geoms])
    thumb = np.asarray(g.pad_sides) > 0

    def gap(s):  # thumb pad centre X minus the fingertips' mean centre X
        x = geometry.forward(model, g.joint_qpos_indices(model), g.q(s)).geom_xpos[pads, 0]
        return x[thumb].mean() - x[~thumb].mean()

    gaps = [gap(s) for s in np.linspace(0.0, 1.0, 11)]
    assert np.all(np.diff(gaps) < 0) and gaps[0] > 0.08 and gaps[-1] < 0.03, gaps
    # one leader: the closed posture is the config's, every finger curls and the thumb flexes
    q_open, q_closed = dict(zip(g.joints, g.open)), dict(zip(g.joints, g.closed))
    for joint in g.joints:
        if joint == held:  # turned to oppose the fingers
            assert q_closed[joint] == q_open[joint] > 1.2, joint
        else:
            assert q_closed[joint] > q_open[joint], joint


# ---- the importer's pieces ------------------------------------------------------------------------
def test_split_obj():
    text = b"o a\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\no b\nv 0 0 1\nv 1 0 1\nv 0 1 1\nf -3 -2 -1\n"
    parts = importers.split_obj(text)
    assert len(parts) == 2
    assert parts[1].decode().splitlines() == ["v 0 0 1", "v 1 0 1", "v 0 1 1", "f 1 2 3"]
    single = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"
    assert importers.split_obj(single) == [single]


def test_config_validation():
    with pytest.raises(procgrip.GripperError, match="same joints"):
        procgrip.RealGripperConfig(name="x", open={"a": 1.0}, closed={"b": 0.0})
    with pytest.raises(procgrip.GripperError, match="actuated joint"):
        procgrip.RealGripperConfig(name="x", open={"a": 1.0}, closed={"a": 0.0}, actuated=("b",))
    config = procgrip.RealGripperConfig(name="x", open={"a": 1.0}, closed={"a": 0.0})
    assert config.actuated == ("a",) and config == config.replace()
    with pytest.raises(TypeError):
        config.open["a"] = 2.0


def test_missing_package(monkeypatch):
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None)
    with pytest.raises(procgrip.GripperError, match=r"pip install -e \.\[grippers\]"):
        importers.package_dir("robosuite")


def test_unknown_gripper():
    with pytest.raises(procgrip.GripperError, match="unknown real gripper"):
        procgrip.real_gripper("nope")


# ---- bad input ------------------------------------------------------------------------------------
def test_broken_urdf(tmp_path):
    path = tmp_path / "broken.urdf"
    path.write_text("this is <robot not a URDF")
    config = CONFIGS["franka_panda"]
    with pytest.raises(procgrip.GripperError, match=r"broken\.urdf does not parse"):
        procgrip.import_urdf(path, config)


def test_broken_mjcf(tmp_path):
    path = tmp_path / "broken.xml"
    path.write_text("<mujoco><worldbody><body></mujoco>")
    with pytest.raises(procgrip.GripperError, match=r"broken\.xml does not parse"):
        procgrip.import_mjcf(path, CONFIGS["robosuite_panda"])


def test_invalid_urdf(tmp_path):
    path = tmp_path / "invalid.urdf"
    path.write_text(
        '<robot name="r"><link name="a"/><link name="b"/>'
        '<joint name="j" type="prismatic"><parent link="a"/><child link="b"/></joint></robot>'
    )
    config = procgrip.RealGripperConfig(name="x", open={"j": 0.01}, closed={"j": 0.0})
    with pytest.raises(procgrip.GripperError, match=r"invalid\.urdf is not valid: .*limit"):
        procgrip.import_urdf(path, config)


@needs_pybullet
def test_unknown_joint_urdf():
    config = CONFIGS["franka_panda"].replace(open={"finger": 0.04}, closed={"finger": 0.0}, actuated=())
    with pytest.raises(procgrip.GripperError, match=r"no joint named \['finger'\].*panda_finger_joint1"):
        procgrip.import_urdf(_franka_urdf(), config)


@needs_pybullet
def test_unknown_root_link():
    config = CONFIGS["franka_panda"].replace(root="panda_palm")
    with pytest.raises(procgrip.GripperError, match=r"no link named 'panda_palm'.*panda_hand"):
        procgrip.import_urdf(_franka_urdf(), config)


@needs_robosuite
def test_unknown_root_body_mjcf():
    path = importers.package_file("robosuite", CONFIGS["robosuite_panda"].asset[1])
    with pytest.raises(procgrip.GripperError, match=r"no body named 'palm'.*right_gripper"):
        procgrip.import_mjcf(path, CONFIGS["robosuite_panda"].replace(root="palm"))


def test_missing_mesh_file(tmp_path):
    path = tmp_path / "hand.urdf"
    path.write_text(
        '<robot name="r"><link name="a"><visual><geometry><mesh filename="package://meshes/nope.stl"/>'
        '</geometry></visual></link><link name="b"/><joint name="j" type="prismatic"><parent link="a"/>'
        '<child link="b"/><axis xyz="1 0 0"/><limit lower="0" upper="0.04" effort="10" velocity="1"/>'
        "</joint></robot>"
    )
    config = procgrip.RealGripperConfig(name="x", open={"j": 0.04}, closed={"j": 0.0}, pad_bodies=("b",))
    with pytest.raises(procgrip.GripperError, match=r"mesh file 'package://meshes/nope.stl' not found"):
        procgrip.import_urdf(path, config)


@needs_robosuite
def test_unknown_joint_mjcf():
    config = CONFIGS["robosuite_panda"].replace(
        open={"j1": 0.04}, closed={"j1": 0.0}, actuated=(), couplings=()
    )
    path = importers.package_file("robosuite", CONFIGS["robosuite_panda"].asset[1])
    with pytest.raises(procgrip.GripperError, match=r"no joint named \['j1'\].*finger_joint1"):
        procgrip.import_mjcf(path, config)


@needs_pybullet
def test_open_equals_closed():
    config = CONFIGS["franka_panda"].replace(closed={"panda_finger_joint1": 0.04})
    with pytest.raises(procgrip.GripperError, match="open and closed joint values are equal"):
        procgrip.import_urdf(_franka_urdf(), config)


@needs_pybullet
def test_fingers_do_not_move():
    config = CONFIGS["franka_panda"].replace(closed={"panda_finger_joint1": 0.0398})
    with pytest.raises(procgrip.GripperError, match=r"panda\.urdf.*fingers do not move"):
        procgrip.import_urdf(_franka_urdf(), config)


@needs_pybullet
def test_value_outside_joint_range():
    config = CONFIGS["franka_panda"].replace(open={"panda_finger_joint1": 0.06})
    match = r"open value 0\.06 of joint 'panda_finger_joint1' is outside"
    with pytest.raises(procgrip.GripperError, match=match):
        procgrip.import_urdf(_franka_urdf(), config)


@needs_pybullet
def test_inconsistent_coupled_values():
    config = CONFIGS["franka_panda"].replace(
        open={"panda_finger_joint1": 0.04, "panda_finger_joint2": 0.03},
        closed={"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0},
    )
    with pytest.raises(procgrip.GripperError, match="panda_finger_joint2' is coupled"):
        procgrip.import_urdf(_franka_urdf(), config)


@needs_pybullet
def test_uncoupled_joint():
    # the Panda hand with its mimic equality taken away: the second finger joint dangles
    config = CONFIGS["franka_panda"].replace(root="panda_hand")
    spec, assets, root = importers._load_urdf(_franka_urdf(), config)
    for eq in list(spec.equalities):
        spec.delete(eq)
    with pytest.raises(procgrip.GripperError, match=r"\['panda_finger_joint2'\] are neither"):
        importers.assemble(spec, assets, root, config, what="panda", source="test")


@needs_pybullet
def test_millimetre_asset():
    with pytest.raises(procgrip.GripperError, match="millimetres"):
        procgrip.real_gripper("franka_panda", mesh_scale=1000.0)


@needs_robosuite
def test_millimetre_asset_mjcf():
    with pytest.raises(procgrip.GripperError, match="millimetres"):
        procgrip.real_gripper("robosuite_panda", mesh_scale=1000.0)


@needs_pybullet
@pytest.mark.parametrize("weakness", [{"kp": 5.0}, {"force_limit": 0.05}])
def test_a_hand_too_weak_to_close_is_refused_at_import(weakness):
    """A valid model whose actuator cannot move its fingers against their damping closes on
    nothing; the importer names it and the joints, rather than returning a hand that fails
    every grasp."""
    with pytest.raises(procgrip.GripperError, match=r"'franka_panda' does not close.*panda_finger_joint1 \d+%"):
        procgrip.real_gripper("franka_panda", **weakness)


@needs_pybullet
def test_bad_pad_geom():
    config = CONFIGS["franka_panda"].replace(pad_geoms=("panda_hand_visual_part0",), pad_from_visual={})
    with pytest.raises(procgrip.GripperError, match="are not collision geoms"):
        procgrip.import_urdf(_franka_urdf(), config)


@needs_robosuite
def test_robotiq_duplicate_mesh_needs_fix():
    """Without dropping the duplicate mesh entry the robosuite robotiq-85 file does not load."""
    with pytest.raises(procgrip.GripperError, match="robotiq_arg2f_base_link_vis.stl"):
        procgrip.real_gripper("robotiq_2f85", drop_duplicate_meshes=False)


@pytest.mark.skipif(not HAS["pybullet_data"], reason="pybullet_data not installed")
def test_cli_writes_a_real_gripper_folder(tmp_path):
    from procgrip.__main__ import main as cli_main

    assert cli_main(["--real", "franka_panda", "--out", str(tmp_path)]) == 0
    assert procgrip.load(tmp_path / "franka_panda") == _gripper("franka_panda")


# ---- convex decomposition of non-convex collision meshes ----------------------------------------
def _mesh_files(g: procgrip.Gripper) -> dict[str, str]:
    """mesh name -> asset file of a gripper's MJCF."""
    return {m.name: m.file for m in g.spec().meshes if m.file}


@pytest.mark.parametrize("name", PARAMS)
def test_collision_meshes_convex_or_decomposed(name):
    """No collision mesh of a shipped gripper is a closed volume far from its hull: the non-convex
    ones were replaced by convex parts, each within the MJX vertex cap."""
    g = _gripper(name)
    config = CONFIGS[name]
    model, files = g.model(), _mesh_files(g)
    for g_id in geometry.collision_geoms(model):
        if model.geom_type[g_id] != mujoco.mjtGeom.mjGEOM_MESH:
            continue
        mesh = model.geom_dataid[g_id]
        assert model.mesh_graph[model.mesh_graphadr[mesh]] <= config.hull_vertices
        file = files.get(model.mesh(mesh).name)
        if file is None:
            continue  # inline vertices (cylinder prisms)
        ratio = decompose.convexity(g.assets[file], file.rsplit(".", 1)[1])
        if config.convex_threshold:  # a config may opt out, saying why (the Franka pad)
            assert ratio is None or ratio >= config.convex_threshold, (model.geom(g_id).name, file, ratio)
        if "_cvx" in model.geom(g_id).name:
            assert ratio is not None and ratio > 0.99  # a part is convex
            assert model.mesh_vertnum[mesh] <= config.hull_vertices
    decomposed = g.params.get("decomposed", {})
    expected = {"xarm_gripper": 6, "wsg_50": 2}.get(name, 0)
    assert len(decomposed) == expected, decomposed
    for geom, n in decomposed.items():  # parts replace the geom, pads stay pads
        names = [f"{geom}_cvx{k}" for k in range(n)]
        assert all(model.geom(p).id >= 0 for p in names) and f'name="{geom}"' not in g.xml
        pads = [p in g.pad_geoms for p in names]
        assert all(pads) or not any(pads)
        if all(pads):
            assert all(model.geom_condim[model.geom(p).id] == build.PAD_CONDIM for p in names)


@pytest.mark.parametrize("name", PARAMS)
def test_decomposed_parts_cover_the_mesh(name):
    """The union of a geom's parts spans the original geom (same pose, same mesh frame): their
    AABBs agree within 2 mm at the open posture, and the parts stay inside the original's hull."""
    g = _gripper(name)
    decomposed = g.params.get("decomposed", {})
    if not decomposed:
        pytest.skip("no non-convex collision mesh")
    whole = procgrip.real_gripper(name, convex_threshold=None)
    assert "decomposed" not in whole.params and not any("_cvx" in k for k in whole.assets)
    m_parts, m_whole = g.model(), whole.model()
    d_parts = geometry.forward(m_parts, g.joint_qpos_indices(m_parts), np.asarray(g.open))
    d_whole = geometry.forward(m_whole, whole.joint_qpos_indices(m_whole), np.asarray(whole.open))
    for geom, n in decomposed.items():
        ids = [m_parts.geom(f"{geom}_cvx{k}").id for k in range(n)]
        union = geometry.geoms_aabb(m_parts, d_parts, ids)
        original = geometry.geoms_aabb(m_whole, d_whole, [m_whole.geom(geom).id])
        assert np.allclose(union, original, atol=2e-3), (geom, union - original)
        assert np.all(union[0] >= original[0] - 1e-5) and np.all(union[1] <= original[1] + 1e-5), geom


@pytest.mark.parametrize("name", PARAMS)
def test_reimport_is_reproducible(name, monkeypatch):
    """real_gripper(name) is reproducible: a fresh import (in-process memo cleared, parts read back
    from the disk cache) gives an equal gripper."""
    g = _gripper(name)
    monkeypatch.setattr(decompose, "_MEMO", {})
    assert procgrip.real_gripper(name) == g


def _l_finger_stl() -> bytes:
    """An L-shaped finger (a 10 mm plate on a foot reaching outwards), 20 mm deep in Y: volume /
    hull volume 8/13. Left-finger frame: the flat inner face at x = -5 mm, the foot towards -X."""
    import trimesh

    outline = np.array([[-5, 20], [-5, 80], [-15, 80], [-15, 30], [-35, 30], [-35, 20]]) * 1e-3  # (x, z)
    n = len(outline)
    vertices = np.concatenate([np.insert(outline, 1, y, axis=1) for y in (-0.01, 0.01)])
    faces = [[0, 1, 2], [0, 2, 3], [0, 3, 5], [3, 4, 5]]  # the L's two convex pieces, triangulated
    faces += [[a + n, c + n, b + n] for a, b, c in faces]
    for i in range(n):
        j = (i + 1) % n
        faces += [[i, j + n, j], [i, i + n, j + n]]
    mesh = trimesh.Trimesh(vertices, faces)
    mesh.fix_normals()
    assert mesh.is_volume and abs(mesh.volume / mesh.convex_hull.volume - 8 / 13) < 1e-6
    return mesh.export(file_type="stl")


def _l_hand(folder) -> tuple:
    """A two-finger URDF whose fingers (one mesh file, the right finger turned about Z) are Ls."""
    (folder / "finger.stl").write_bytes(_l_finger_stl())
    inertial = '<inertial><mass value="0.1"/><inertia ixx="1e-5" iyy="1e-5" izz="1e-5" ixy="0" ixz="0" iyz="0"/></inertial>'
    finger = f'<collision><geometry><mesh filename="finger.stl"/></geometry></collision>{inertial}'
    limit = '<limit lower="0" upper="0.02" effort="10" velocity="1"/>'
    path = folder / "l_hand.urdf"
    path.write_text(
        f'<robot name="l_hand"><link name="palm"><collision><origin xyz="0 0 0.01"/><geometry>'
        f'<box size="0.1 0.03 0.02"/></geometry></collision>{inertial}</link>'
        f'<link name="left">{finger}</link><link name="right">{finger}</link>'
        f'<joint name="left_joint" type="prismatic"><parent link="palm"/><child link="left"/>'
        f'<axis xyz="-1 0 0"/>{limit}</joint>'
        f'<joint name="right_joint" type="prismatic"><parent link="palm"/><child link="right"/>'
        f'<origin rpy="0 0 3.141592653589793"/><axis xyz="-1 0 0"/>{limit}<mimic joint="left_joint"/></joint>'
        "</robot>"
    )
    config = procgrip.RealGripperConfig(
        name="l_hand", family="parallel_2f", open={"left_joint": 0.02}, closed={"left_joint": 0.0},
        pad_bodies=("left", "right"),
    )  # fmt: skip
    return path, config


def test_decomposition_cache(tmp_path, monkeypatch):
    """CoACD runs once per mesh file: the second finger reuses the first's parts (in-process memo),
    a second import reads them from the disk cache (CoACD made to fail proves it is not called)."""
    import coacd

    path, config = _l_hand(tmp_path)
    monkeypatch.setenv("PROCGRIP_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(decompose, "_MEMO", {})
    assert decompose.cache_dir() == tmp_path / "cache" / "coacd"
    calls = []
    run_coacd = coacd.run_coacd
    monkeypatch.setattr(coacd, "run_coacd", lambda *a, **k: calls.append(1) or run_coacd(*a, **k))
    g = procgrip.import_urdf(path, config)
    assert len(calls) == 1  # two fingers, one mesh file
    assert [p.suffix for p in (tmp_path / "cache" / "coacd").iterdir()] == [".npz"]  # no temp file left

    def fail(*args, **kwargs):
        raise AssertionError("CoACD called although the decomposition is cached")

    monkeypatch.setattr(coacd, "run_coacd", fail)
    monkeypatch.setattr(decompose, "_MEMO", {})
    again = procgrip.import_urdf(path, config)
    assert again == g  # same bytes -> same parts -> equal grippers

    # the parts: convex, pads, inside the MJX cap, together the L's volume, in a saved folder
    n = g.params["decomposed"]["left_collision"]
    assert g.params["decomposed"] == {"left_collision": n, "right_collision": n}
    assert 2 <= n <= config.convex_parts
    assert g.params["coacd"]["max_convex_hull"] == config.convex_parts and g.params["coacd"]["seed"] == 0
    assert set(g.pad_geoms) == {f"{side}_collision_cvx{k}" for side in ("left", "right") for k in range(n)}
    assert sorted(g.assets) == [f"meshes/finger_cvx{k}.stl" for k in range(n)]  # the L file itself is gone
    model = mujoco.MjModel.from_xml_path(str(g.save(tmp_path / "saved") / "gripper.xml"))
    ids = [model.geom(f"left_collision_cvx{k}").id for k in range(n)]
    volume = sum(decompose.load_mesh(g.assets[f"meshes/finger_cvx{k}.stl"], "stl").volume for k in range(n))
    assert 0.9 < volume / (8e-4 * 0.02) < 1.2  # the L: 8 cm^2 cross-section, 2 cm deep
    assert all(model.mesh_vertnum[model.geom_dataid[i]] <= 32 for i in ids)
    d = geometry.forward(model, g.joint_qpos_indices(model), np.asarray(g.open))
    union = geometry.geoms_aabb(model, d, ids)
    assert np.allclose(union, [[-0.055, -0.01, 0.02], [-0.025, 0.01, 0.08]], atol=1e-4), union
    # the swept box spans the plates' flat inner faces: 60 mm high, 50 mm apart
    assert np.isclose(g.open_box[0][2], 0.06, atol=1e-3) and np.isclose(g.stroke, 0.05, atol=1e-4)

    # switched off: one hull per finger, as before
    whole = procgrip.import_urdf(path, config.replace(convex_threshold=None))
    assert "decomposed" not in whole.params and sorted(whole.assets) == ["meshes/finger.stl"]


def test_convex_decomposition_config():
    with pytest.raises(procgrip.GripperError, match="convex_threshold"):
        procgrip.RealGripperConfig(name="x", open={"a": 1.0}, closed={"a": 0.0}, convex_threshold=1.5)
    with pytest.raises(procgrip.GripperError, match="convex_parts"):
        procgrip.RealGripperConfig(name="x", open={"a": 1.0}, closed={"a": 0.0}, convex_parts=0)
    config = procgrip.RealGripperConfig(name="x", open={"a": 1.0}, closed={"a": 0.0})
    assert config.convex_threshold == 0.8 and config.convex_parts == 8
    assert config.replace(convex_threshold=None).convex_threshold is None
    # the cache key covers every CoACD setting: another part cap is another decomposition
    assert decompose.cache_key(b"mesh", 32, 8) == decompose.cache_key(b"mesh", 32)
    keys = {decompose.cache_key(b"mesh", *caps) for caps in ((32, 4), (16,), (32,))}
    assert len(keys) == 3


@pytest.mark.parametrize("name", PARAMS)
def test_points_in_the_open_box_are_free_and_between_the_fingers(name):
    """The issue's check on every real hand: points inside the open box collide with no finger
    (the convex hull MuJoCo collides each finger geom as) and lie between the two sides' pads."""
    from scipy.spatial import ConvexHull

    g = _gripper(name)
    model = g.model()
    data = geometry.forward(model, g.joint_qpos_indices(model), g.q(0.0))
    ext, ctr = g.open_box
    points = ctr + (np.random.default_rng(0).uniform(size=(2000, 3)) - 0.5) * ext * 0.999
    for geom in g.finger_geoms:
        eq = ConvexHull(geometry.geom_points(model, data, model.geom(geom).id)).equations
        inside = np.all(points @ eq[:, :3].T + eq[:, 3] < -1e-6, axis=1)
        assert not inside.any(), (geom, int(inside.sum()))
    pads = np.array([model.geom(p).id for p in g.pad_geoms])
    sides = np.asarray(g.pad_sides)
    if g.symmetric:  # flat pads facing each other: the box lies between their AABBs
        left = geometry.geoms_aabb(model, data, pads[sides < 0])
        right = geometry.geoms_aabb(model, data, pads[sides > 0])
        assert np.all(points[:, 0] > left[1, 0] - 1e-6) and np.all(points[:, 0] < right[0, 0] + 1e-6)
    else:  # tilted fingertips (the hand): their AABB corners reach past the box outside its Y-Z
        # slab, so the box lies between the pads' centres (the freedom check above is the exact one)
        x = data.geom_xpos[pads, 0]
        assert np.all(points[:, 0] > x[sides < 0].max()) and np.all(points[:, 0] < x[sides > 0].min())
    span = geometry.geoms_aabb(model, data, pads)
    assert np.all(points[:, 1:] >= span[0, 1:] - 1e-6) and np.all(points[:, 1:] <= span[1, 1:] + 1e-6)


@needs_pybullet
def test_inspect_asset_lists_what_a_config_names(capsys):
    """A user writing a RealGripperConfig for their own URDF needs the joints with their ranges and
    couplings and the bodies with their collision geoms below the cut; the suggested values import."""
    from procgrip.__main__ import main as cli_main

    report = procgrip.inspect_asset(_franka_urdf(), root="panda_hand")
    joints = {j["name"]: j for j in report["joints"]}
    assert set(joints) == {"panda_finger_joint1", "panda_finger_joint2"}  # none of the arm's seven
    assert joints["panda_finger_joint1"]["type"] == "slide" and joints["panda_finger_joint1"]["range"] == [0.0, 0.04]
    assert joints["panda_finger_joint1"]["follows"] is None
    assert joints["panda_finger_joint2"]["follows"] == ["panda_finger_joint1", 1.0, 0.0]  # the URDF mimic
    bodies = {b["name"]: b["collision_geoms"] for b in report["bodies"]}
    assert bodies["panda_leftfinger"] == ["panda_leftfinger_collision"] and "panda_link7" not in bodies
    lo, hi = joints["panda_finger_joint1"]["range"]
    config = CONFIGS["franka_panda"].replace(open={"panda_finger_joint1": hi}, closed={"panda_finger_joint1": lo})
    assert procgrip.import_urdf(_franka_urdf(), config).stroke > 0.07
    whole = procgrip.inspect_asset(_franka_urdf())  # the whole arm, from its root link
    assert whole["root"] == "panda_link0" and len(whole["joints"]) == 9
    assert cli_main(["--inspect", str(_franka_urdf()), "--root", "panda_hand"]) == 0
    assert "follows panda_finger_joint1" in capsys.readouterr().out
    assert cli_main(["--inspect", str(_franka_urdf()), "--root", "no_such_link"]) == 2
    assert "no link named 'no_such_link'" in capsys.readouterr().err


@needs_robosuite
def test_inspect_asset_reads_an_mjcf_in_the_angle_it_is_told():
    """robosuite's gripper files have no <compiler> and mean radians; read as MuJoCo's default
    degrees, every hinge range shrinks by pi/180, and the report says which it used."""
    path = importers.package_file(*CONFIGS["robotiq_2f85"].asset)
    as_meant = procgrip.inspect_asset(path, angle="radian")
    as_default = procgrip.inspect_asset(path)
    finger = {r["angle"]: next(j for j in r["joints"] if j["name"] == "finger_joint") for r in (as_meant, as_default)}
    assert finger["radian"]["type"] == "hinge" and finger["radian"]["range"] == pytest.approx([0.0, 0.8])
    assert finger["degree"]["range"] == pytest.approx([0.0, np.deg2rad(0.8)])
    assert as_meant["root"] == "robotiq_85_adapter_link" and len(as_meant["joints"]) == 6


@needs_pybullet
def test_a_urdf_with_cylinder_links_imports():
    """pybullet's PR2 gripper (its pole a cylinder, two uncoupled finger joints) imports with a
    config written from `inspect_asset` alone, and closes."""
    path = importers.package_file("pybullet_data", "pr2_gripper.urdf")
    joints = [j["name"] for j in procgrip.inspect_asset(path)["joints"]]
    assert joints == ["left_gripper_joint", "right_gripper_joint"]
    left, right = joints
    config = procgrip.RealGripperConfig(
        name="pr2_gripper", family="revolute_2f", open={left: 0.548, right: 0.548}, closed={left: 0.0, right: 0.0},
        couplings=((right, left, 1.0),), quat=(0.5, 0.5, -0.5, 0.5),  # asset +X (the pole) -> base +Z
        pad_bodies=("left_tip", "right_tip"))
    hand = procgrip.import_urdf(path, config)
    assert 0.08 < hand.stroke < 0.1 and hand.depth > 0.3
    assert procgrip.check_closing(hand).min() > 0.9
