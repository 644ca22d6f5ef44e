"""Real grippers imported from pybullet_data and robosuite: import, folder round trip, MJX, closing
in simulation, descriptor plausibility, the Franka acceptance check, and the importers' errors."""

from __future__ import annotations

import importlib.util

import mujoco
import numpy as np
import pytest

import procgrip
from procgrip._src import build, geometry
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
    assert set(NAMES) >= shipped | {"robotiq_2f85"}


@pytest.mark.parametrize("name", PARAMS)
def test_imports_with_conventions(name):
    g = _gripper(name)
    assert g.name == name and g.family == CONFIGS[name].family and g.symmetric
    assert g.family in ("parallel_2f", "revolute_2f")  # the shipped set: slide jaws and linkages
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
    assert abs(ctr_open[0]) < 2e-3  # symmetric hands: the box is centred on the closing axis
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
def test_bad_pad_geom():
    config = CONFIGS["franka_panda"].replace(pad_geoms=("panda_hand_visual_part0",), pad_from_visual={})
    with pytest.raises(procgrip.GripperError, match="are not collision geoms"):
        procgrip.import_urdf(_franka_urdf(), config)


@needs_robosuite
def test_robotiq_duplicate_mesh_needs_fix():
    """Without dropping the duplicate mesh entry the robosuite robotiq-85 file does not load."""
    with pytest.raises(procgrip.GripperError, match="robotiq_arg2f_base_link_vis.stl"):
        procgrip.real_gripper("robotiq_2f85", drop_duplicate_meshes=False)
