"""experiments.nongraspable: cube clouds, score statistics, the rule, and the command end to end.

With the barely trained ci model of conftest the verdict can go either way: the end-to-end test
checks that it follows the rule from the reported numbers, not that the model has learned.
"""

import json
import math

import numpy as np
import pytest

import procgrip
from experiments import nongraspable as ng


def test_cubes_are_sized_from_the_open_box():
    g = procgrip.generate("revolute_3f", 25)
    ext = np.asarray(g.open_box[0])
    assert ng.max_opening(g) == pytest.approx(max(ext[0], ext[1]))
    cloud = ng.cube_cloud(0.05, 500, seed=3)
    assert cloud.shape == (500, 3)
    np.testing.assert_allclose(np.abs(cloud).max(1), 0.025)  # every point on a face
    np.testing.assert_allclose(np.ptp(cloud, 0), 0.05, atol=2e-3)
    np.testing.assert_array_equal(cloud, ng.cube_cloud(0.05, 500, seed=3))
    with pytest.raises(ValueError):
        ng.cube_cloud(0.0, 10, 0)


def test_stats_and_rule():
    s = ng.score_stats([0.2, 0.6, 0.9, 0.1])
    assert s == {"n": 4, "mean": pytest.approx(0.45), "max": 0.9, "share_above_0.5": 0.5}
    assert math.isnan(ng.score_stats([])["mean"])
    fit, low, high = ng.score_stats([0.8, 0.7]), ng.score_stats([0.1, 0.3]), ng.score_stats([0.6, 0.9])
    assert ng.verdict(fit, low) and not ng.verdict(fit, high) and not ng.verdict(low, low)
    assert not ng.verdict(ng.score_stats([0.3]), ng.score_stats([0.4]))  # lower than fit, but not below 0.5
    assert ng.verdict(fit, ng.score_stats([])) and not ng.verdict(ng.score_stats([]), low)


def test_bad_arguments_are_refused(tmp_path):
    for bad in (
        ["--families", "nope"],
        ["--wide-factor", "0.9"],
        ["--fit-fraction", "1.2"],
        ["--families", ""],
        ["--real", "no_such_hand"],
        ["--simulate", "--density", "0"],
        ["--density", "10"],  # only with --simulate
        ["--repeats", "0"],
    ):
        with pytest.raises(SystemExit):
            ng.parse_args(["--model", "m", "--out", str(tmp_path), *bad])


def test_command_reports_in_range_and_follows_the_rule(ci_model_dir, tmp_path):
    record = ng.main(
        [
            "--model",
            str(ci_model_dir),
            "--out",
            str(tmp_path),
            "--families",
            "parallel_2f",
            "--seed-offset",
            "28",
            "--grasps",
            "8",
            "--points",
            "512",
            "--simulate",
            "--threads",
            "1",
            "--repeats",
            "2",
        ]
    )
    saved = json.loads((tmp_path / "nongraspable.json").read_text())
    assert saved["pass"] == record["pass"]
    assert list(saved["grippers"]) == ["parallel_2f_0028"]
    r = saved["grippers"]["parallel_2f_0028"]
    g = procgrip.generate("parallel_2f", 28)
    assert r["wide_side"] > ng.max_opening(g) > r["fit_side"] > 0
    for which in ("fit", "wide"):
        s = r[which]
        assert 1 <= s["n"] <= 16 and len(s["draw_means"]) == 2 and sum(s["draw_n"]) == s["n"]
        assert 0.0 <= s["mean"] <= s["max"] <= 1.0 and 0.0 <= s["share_above_0.5"] <= 1.0
        drawn = [(n, m) for n, m in zip(s["draw_n"], s["draw_means"]) if n]
        assert s["mean"] == pytest.approx(sum(n * m for n, m in drawn) / s["n"])  # the draws' scores pooled
    expected = r["wide"]["mean"] < r["fit"]["mean"] and r["wide"]["mean"] < 0.5
    assert r["pass"] == expected and saved["pass"] == expected
    for which in ("fit", "wide"):
        m = r["sim"][which]
        assert m["mass"] == pytest.approx(150.0 * r[which + "_side"] ** 3, rel=1e-3)  # default density, solid
        assert 0.0 <= m["success_rate"] <= 1.0
        p = m["precision_above_0.5"]
        assert p is None if r[which]["share_above_0.5"] == 0 else 0.0 <= p <= 1.0
    md = (tmp_path / "nongraspable.md").read_text()
    assert "parallel_2f_0028" in md and md.count("| wide |") == 1 and md.count("| fit |") == 1
    assert "simulated success" in md


def test_first_draw_is_the_single_draw(ci_model_dir, tmp_path):
    """--repeats adds draws after the one a single-draw run makes, so earlier records stay reproducible."""
    # (the gripper and sizes of the end-to-end test above: its compiled sampler is reused)
    common = ["--model", str(ci_model_dir), "--families", "parallel_2f", "--seed-offset", "28", "--grasps", "8",
              "--points", "512"]
    one = ng.main([*common, "--out", str(tmp_path / "one"), "--repeats", "1"])
    two = ng.main([*common, "--out", str(tmp_path / "two"), "--repeats", "2"])
    for which in ("fit", "wide"):
        a, b = one["grippers"]["parallel_2f_0028"][which], two["grippers"]["parallel_2f_0028"][which]
        assert a["draw_n"] == b["draw_n"][:1] and a["n"] == a["draw_n"][0]
        np.testing.assert_equal(a["draw_means"], b["draw_means"][:1])
        assert len(b["draw_means"]) == 2


def test_simulation_holds_the_fitting_cube_not_the_wide_one():
    """The premise on a parallel gripper: grasps the labeller holds on the fitting cube fail on the
    wide cube (no parallel jaw spans a cube wider than its stroke, in any direction)."""
    import mjx_label

    g = procgrip.generate("parallel_2f", 28)
    fit_side, wide_side = 0.5 * float(np.asarray(g.open_box[0])[0]), 1.5 * ng.max_opening(g)
    cands = mjx_label.sample_candidates(g, ng.cube_object(fit_side, "fit"), 24, 0)
    scores = np.linspace(0.0, 1.0, len(cands.poses))
    fit = ng.simulated_stats(g, fit_side, cands.poses, scores, threads=1)
    assert fit["success_rate"] > 0.2
    wide = ng.simulated_stats(g, wide_side, cands.poses, scores, threads=1)
    assert wide["success_rate"] == 0.0 and wide["precision_above_0.5"] == 0.0
    assert wide["mass"] == pytest.approx(150.0 * wide_side**3, rel=1e-3)
    light = ng.simulated_stats(g, wide_side, np.zeros((0, 4, 4)), [], threads=1, density=10.0)
    assert light["mass"] == pytest.approx(10.0 * wide_side**3, rel=1e-3)
    assert math.isnan(ng.simulated_stats(g, fit_side, np.zeros((0, 4, 4)), [], threads=1)["success_rate"])
