"""Procedural grippers: every family over 20 seeds, descriptor checks, determinism, I/O, errors."""

from __future__ import annotations

import filecmp
import json

import mujoco
import numpy as np
import pytest
from scipy.spatial import ConvexHull

import procgrip
from procgrip.__main__ import main as cli_main
from procgrip._src import build, geometry
from procgrip._src.sim import simulate_closing

SEEDS = range(20)
FAMILIES = procgrip.family_names()


@pytest.fixture(scope="module")
def grippers():
    return {(f, s): procgrip.generate(f, s) for f in FAMILIES for s in SEEDS}


def _posture(gripper, s):
    model = gripper.model()
    return model, geometry.forward(model, gripper.joint_qpos_indices(model), gripper.q(s))


def test_registry_lists_the_three_paper_families():
    assert set(FAMILIES) == {"parallel_2f", "revolute_2f", "revolute_3f"}


@pytest.mark.parametrize("family", FAMILIES)
def test_family_compiles_in_mujoco_and_mjx(family, grippers):
    from mujoco import mjx

    for seed in SEEDS:
        gripper = grippers[family, seed]
        model = gripper.model()
        assert model.nu == len(gripper.actuators) > 0
        mjx_model = mjx.put_model(model)
        assert mjx_model.ngeom == model.ngeom


@pytest.mark.parametrize("family", FAMILIES)
def test_no_self_penetration_when_open(family, grippers):
    for seed in SEEDS:
        model, data = _posture(grippers[family, seed], 0.0)
        assert geometry.self_penetrations(model, data) == [], (family, seed)


@pytest.mark.parametrize("family", FAMILIES)
def test_closing_in_simulation_brings_fingertips_together_monotonically(family, grippers):
    for seed in SEEDS:
        gripper = grippers[family, seed]
        run = simulate_closing(gripper, duration=1.5, ramp=0.5)
        gap = run["gap"]
        assert np.all(np.isfinite(gap))
        assert np.all(np.diff(gap) <= 1e-4), (family, seed, np.diff(gap).max())
        assert gap[-1] < gap[0] - 0.5 * gripper.stroke, (family, seed)
        # the hand reaches the closed configuration in free space
        assert np.max(np.abs(run["q"][-1] - gripper.q(1.0))) < 0.02, (family, seed)


@pytest.mark.parametrize("family", FAMILIES)
def test_fingers_stop_on_an_object_between_them(family, grippers):
    for seed in range(0, 20, 4):
        g = grippers[family, seed]
        ext, ctr = g.open_box
        half = np.array([0.25 * ext[0], 0.5 * ext[1], 0.5 * ext[2]])
        free = simulate_closing(g, duration=1.5, ramp=0.5)
        run = simulate_closing(g, duration=1.5, ramp=0.5, box=(half, ctr))
        assert np.all(np.isfinite(run["gap"]))
        # stopped by the box: short of the closed configuration (free space gets there), at rest
        progress = lambda q: (q[0] - g.open[0]) / (g.closed[0] - g.open[0])  # noqa: E731
        assert progress(free["q"][-1]) > 0.98 and progress(run["q"][-1]) < 0.95, (family, seed)
        assert abs(run["gap"][-1] - run["gap"][-5]) < 1e-4, (family, seed)
        assert run["penetration"] < 1.5e-3, (family, seed)


def test_the_families_cover_both_revolute_closing_modes_and_both_3f_sizes(grippers):
    modes = {grippers["revolute_2f", s].params["mode"] for s in SEEDS}
    dofs = {len(grippers["revolute_3f", s].joints) for s in SEEDS}
    pads = {(grippers["parallel_2f", s].params["pad"] or {}).get("shape") for s in SEEDS}
    assert modes == {"parallel", "pinch"}
    assert dofs == {6, 9}
    assert pads == {None, "square", "round", "triangle"}


def test_parallel_half_open_box_is_half_as_wide(grippers):
    for seed in SEEDS:
        g = grippers["parallel_2f", seed]
        (ext_o, ctr_o), (ext_h, ctr_h) = g.open_box, g.half_box
        assert ext_h[0] == pytest.approx(0.5 * ext_o[0], abs=2e-6)
        np.testing.assert_allclose(ext_h[1:], ext_o[1:], atol=1e-6)
        np.testing.assert_allclose(ctr_h, ctr_o, atol=1e-6)
        assert g.stroke == pytest.approx(g.params["stroke"], abs=1e-6)


def test_revolute_half_open_box_moves_along_z(grippers):
    for family in ("revolute_2f", "revolute_3f"):
        for seed in SEEDS:
            g = grippers[family, seed]
            (ext_o, ctr_o), (ext_h, ctr_h) = g.open_box, g.half_box
            assert abs(ctr_h[2] - ctr_o[2]) > 1e-3, (family, seed)
            assert 0.3 * ext_o[0] < ext_h[0] < 0.9 * ext_o[0], (family, seed)


def _inside_any(points, hulls):
    inside = np.zeros(len(points), bool)
    for eq in hulls:
        inside |= np.all(points @ eq[:, :3].T + eq[:, 3] < -1e-6, axis=1)
    return inside


@pytest.mark.parametrize("family", FAMILIES)
def test_points_in_the_open_box_are_free_and_between_the_fingers(family, grippers):
    rng = np.random.default_rng(0)
    for seed in SEEDS:
        g = grippers[family, seed]
        model, data = _posture(g, 0.0)
        finger_geoms = [model.geom(name).id for name in g.finger_geoms]
        assert set(finger_geoms) == {
            gid for gid in geometry.collision_geoms(model) if model.body(model.geom_bodyid[gid]).name in g.finger_bodies
        }
        assert set(g.pad_geoms) <= set(g.finger_geoms)
        hulls = [ConvexHull(geometry.geom_points(model, data, gid)).equations for gid in finger_geoms]
        ext, ctr = g.open_box
        assert np.all(ext > 0)
        points = ctr + (rng.uniform(size=(500, 3)) - 0.5) * ext * 0.999
        assert not np.any(_inside_any(points, hulls)), (family, seed)
        pad_ids = [model.geom(n).id for n in g.pad_geoms]
        pad_box = geometry.geoms_aabb(model, data, pad_ids)
        assert np.all(points[:, 1:] >= pad_box[0, 1:] - 1e-6) and np.all(points[:, 1:] <= pad_box[1, 1:] + 1e-6)
        sides = np.asarray(g.pad_sides)
        inner_left = geometry.geoms_aabb(model, data, np.array(pad_ids)[sides < 0])[1, 0]
        inner_right = geometry.geoms_aabb(model, data, np.array(pad_ids)[sides > 0])[0, 0]
        assert np.all((points[:, 0] > inner_left) & (points[:, 0] < inner_right))


def test_two_finger_open_box_spans_the_gap_between_the_fingers(grippers):
    """Rays along X over each side face of the box meet no finger inside the box, and meet the
    finger right at the face somewhere (on the face or at its rim: a proximal link's corner may
    touch the box along an edge): the box is as wide as the free space between the fingers."""
    for family in ("parallel_2f", "revolute_2f"):
        for seed in SEEDS:
            g = grippers[family, seed]
            model, data = _posture(g, 0.0)
            finger_geoms = np.array([model.geom(name).id for name in g.finger_geoms])
            ext, ctr = g.open_box
            for side in (-1, 1):
                ids = finger_geoms[np.sign(data.geom_xpos[finger_geoms, 0] - ctr[0]) == side]
                gaps = {}
                for name, grow in (("face", -1e-6), ("rim", 5e-4)):  # rays just inside / past the rim
                    ys = np.linspace(ctr[1] - ext[1] / 2 - grow, ctr[1] + ext[1] / 2 + grow, 17)
                    zs = np.linspace(ctr[2] - ext[2] / 2 - grow, ctr[2] + ext[2] / 2 + grow, 33)
                    surface = geometry._inner_surface(model, data, ids, side, ctr[0], ys, zs)
                    gaps[name] = side * (surface - ctr[0]) - ext[0] / 2
                assert np.nanmin(gaps["face"]) > -1e-5, (family, seed, side)
                assert np.nanmin(gaps["rim"]) < 1e-3, (family, seed, side)


def test_scalar_fields_are_consistent(grippers):
    for (family, seed), g in grippers.items():
        assert g.family == family and g.seed == seed and g.name == f"{family}_{seed:04d}"
        assert g.stroke == g.swept_volume[0]
        assert 0.02 < g.stroke < 0.25 and 0.04 < g.depth < 0.35
        lo, hi = np.asarray(g.bbox)
        assert np.all(hi > lo) and lo[2] == pytest.approx(0.0, abs=1e-6)
        assert hi[2] == pytest.approx(g.depth, abs=1e-6)
        assert g.symmetric == (family != "revolute_3f")
        np.testing.assert_allclose(g.q(0.0), g.open)
        np.testing.assert_allclose(g.q(1.0), g.closed)
        np.testing.assert_allclose(g.q(np.array([0.5]))[0], 0.5 * (np.array(g.open) + g.closed))


@pytest.mark.parametrize("family", FAMILIES)
def test_generation_is_deterministic_to_the_byte(family, tmp_path):
    for seed in (0, 7):
        a = procgrip.generate(family, seed).save(tmp_path / "a" / str(seed))
        b = procgrip.generate(family, seed).save(tmp_path / "b" / str(seed))
        match, mismatch, errors = filecmp.cmpfiles(a, b, ["gripper.xml", "gripper.json"], shallow=False)
        assert mismatch == [] and errors == []
    assert procgrip.generate(family, 0).xml != procgrip.generate(family, 1).xml


@pytest.mark.parametrize("family", FAMILIES)
def test_save_load_round_trip(family, tmp_path, grippers):
    g = grippers[family, 3]
    folder = g.save(tmp_path / g.name)
    meta = json.loads((folder / "gripper.json").read_text())
    for key in ("name", "family", "swept_volume", "stroke", "depth", "open", "closed"):
        assert key in meta
    assert len(meta["swept_volume"]) == 12 and set(meta["open"]) == set(g.joints)
    loaded = procgrip.load(folder)
    assert loaded == g
    assert loaded.params == g.params and loaded.swept_volume == g.swept_volume
    # the folder is a plain MJCF that MuJoCo loads from disk on its own
    assert mujoco.MjModel.from_xml_path(str(folder / "gripper.xml")).nu == len(g.actuators)


def test_load_rejects_a_folder_that_is_not_a_gripper(tmp_path):
    with pytest.raises(procgrip.GripperError, match="not a gripper folder"):
        procgrip.load(tmp_path)
    (tmp_path / "gripper.xml").write_text("<mujoco/>")
    (tmp_path / "gripper.json").write_text("{not json")
    with pytest.raises(procgrip.GripperError, match="not valid JSON"):
        procgrip.load(tmp_path)


def test_generate_rejects_unknown_family_and_bad_seed():
    with pytest.raises(procgrip.GripperError, match="unknown gripper family"):
        procgrip.generate("suction", 0)
    with pytest.raises(procgrip.GripperError, match="non-negative integer"):
        procgrip.generate("parallel_2f", -1)


def _toy_spec(scale=1.0):
    spec = build.new_spec("toy")
    base = spec.worldbody.add_body(name="base")
    build.add_box_geom(base, "palm", [0.03 * scale, 0.01 * scale, 0.01 * scale], False, (1, 1, 1, 1), pos=[0, 0, 0.01 * scale])
    for side, label in ((-1, "l"), (1, "r")):
        body = base.add_body(name=label, pos=[side * 0.02 * scale, 0, 0.04 * scale])
        body.add_joint(name=f"{label}_j", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[side, 0, 0], range=[-0.03 * scale, 0.03 * scale])
        build.add_box_geom(body, f"{label}_pad", [0.005 * scale, 0.01 * scale, 0.02 * scale], True, (1, 1, 1, 1))
    build.add_closing_actuator(spec, "close", "l_j", 0.0, -0.01 * scale, 100.0, 10.0)
    return spec


def _finalize_toy(spec, **overrides):
    kwargs = dict(
        spec=spec, name="toy", family="parallel_2f", joints=["l_j", "r_j"], open=[0.0, 0.0],
        closed=[-0.01, -0.01], pad_geoms=["l_pad", "r_pad"],
    )
    kwargs.update(overrides)
    return build.finalize(**kwargs)


def test_finalize_accepts_a_hand_built_gripper():
    g = _finalize_toy(_toy_spec())
    np.testing.assert_allclose(g.open_box[0], [0.03, 0.02, 0.04], atol=1e-6)
    np.testing.assert_allclose(g.half_box[0], [0.02, 0.02, 0.04], atol=1e-6)


def test_finalize_errors_name_the_problem():
    with pytest.raises(procgrip.GripperError, match=r"no joint named \['nope'\]"):
        _finalize_toy(_toy_spec(), joints=["l_j", "nope"])
    with pytest.raises(procgrip.GripperError, match="open and closed joint values are equal"):
        _finalize_toy(_toy_spec(), closed=[0.0, 0.0])
    with pytest.raises(procgrip.GripperError, match="do not move when closing"):
        _finalize_toy(_toy_spec(), pad_geoms=["palm", "palm"], pad_sides=[-1, 1])
    with pytest.raises(procgrip.GripperError, match="millimetres"):
        _finalize_toy(_toy_spec(scale=1000.0), open=[0.0, 0.0], closed=[-10.0, -10.0])
    with pytest.raises(procgrip.GripperError, match="both sides"):
        _finalize_toy(_toy_spec(), pad_sides=[1, 1])
    with pytest.raises(procgrip.GripperError, match="does not compile"):
        build.finalize(xml="<mujoco><worldbody><geom type='box'/></worldbody>", **{
            k: v for k, v in dict(name="toy", family="other", joints=["a"], open=[0], closed=[1], pad_geoms=["g"]).items()
        })


def test_cli_writes_gripper_folders(tmp_path, capsys):
    assert cli_main(["--family", "revolute_3f", "--seeds", "2:4", "--out", str(tmp_path)]) == 0
    for seed in (2, 3):
        loaded = procgrip.load(tmp_path / f"revolute_3f_{seed:04d}")
        assert loaded == procgrip.generate("revolute_3f", seed)
    assert '"written": 2' in capsys.readouterr().out


def test_cli_lists_families_and_real_grippers(capsys):
    assert cli_main(["--list"]) == 0
    out = capsys.readouterr().out
    for name in procgrip.family_names() + procgrip.real_gripper_names():
        assert name in out


def test_cli_reports_bad_arguments(tmp_path, capsys):
    with pytest.raises(SystemExit):
        cli_main(["--family", "parallel_2f"])  # no --out
    assert cli_main(["--real", "no_such_hand", "--out", str(tmp_path)]) == 2
    assert "no_such_hand" in capsys.readouterr().err


@pytest.mark.parametrize("family", FAMILIES)
def test_a_hand_that_cannot_close_is_refused_with_its_joints_named(family, grippers, tmp_path, capsys,
                                                                    with_force_limit):
    good = grippers[family, 0]
    assert procgrip.check_closing(good).min() > 0.9
    weak = with_force_limit(good, 0.001)  # a valid model that cannot close
    with pytest.raises(procgrip.GripperError, match=rf"{good.name!r} does not close.*{good.joints[0]} -?\d+%"):
        procgrip.check_closing(weak)
    good.save(tmp_path / "good")
    weak.save(tmp_path / "weak")
    assert cli_main(["--check", str(tmp_path / "good")]) == 0
    assert json.loads(capsys.readouterr().out)["closing_progress_min"] > 0.9
    assert cli_main(["--check", str(tmp_path / "good"), str(tmp_path / "weak")]) == 2
    assert "does not close" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli_main(["--check", str(tmp_path / "good"), "--out", str(tmp_path)])


def test_seed_lists_for_the_command_lines():
    from procgrip._src.registry import parse_seeds

    assert parse_seeds("3") == [3]
    assert parse_seeds("0:3") == [0, 1, 2]
    assert parse_seeds("1,4, 7") == [1, 4, 7]
    with pytest.raises(procgrip.GripperError, match="bad seed list"):
        parse_seeds("a:b")


def test_cylinder_and_capsule_geoms_have_their_extents():
    """URDFs model links as cylinders often (the PR2 gripper's pole); both round shapes must give
    point sets whose box is the geom's, and a shape a hand cannot have is named in the error."""
    model = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><geom name='cylinder' type='cylinder' size='0.01 0.03'/>"
        "<geom name='capsule' type='capsule' size='0.01 0.03'/><geom name='floor' type='plane' size='1 1 1'/>"
        "</worldbody></mujoco>")
    for name, half_length in (("cylinder", 0.03), ("capsule", 0.04)):
        pts = geometry.geom_local_points(model, model.geom(name).id)
        np.testing.assert_allclose(pts.max(0), [0.01, 0.01, half_length], atol=1e-9)
        np.testing.assert_allclose(pts.min(0), [-0.01, -0.01, -half_length], atol=1e-9)
    with pytest.raises(procgrip.GripperError, match="'floor' has unsupported type mjtGeom.mjGEOM_PLANE"):
        geometry.geom_local_points(model, model.geom("floor").id)
