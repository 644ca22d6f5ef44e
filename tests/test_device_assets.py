"""tools/device_assets.py: the real grippers' files copied into a package tree build the same
grippers as the installed asset packages (what lets the GPU host, which has neither pybullet nor
robosuite, import them)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import procgrip
from procgrip._src.real import importers

ROOT = Path(__file__).resolve().parents[1]
# one gripper from each asset package, both quick to build with a cold cache
NAMES = ("franka_panda", "robosuite_panda")


def _installed(package: str) -> bool:
    try:
        importers.package_dir(package)
    except importers.GripperError:
        return False
    return True


pytestmark = pytest.mark.skipif(not (_installed("pybullet_data") and _installed("robosuite")),
                                reason="needs the grippers extra (pybullet, robosuite)")


def _run(args, env_extra=None):
    env = dict(os.environ, JAX_PLATFORMS="cpu", **(env_extra or {}))
    return subprocess.run([sys.executable, *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300,
                          check=False)


def test_copied_assets_build_the_same_grippers(tmp_path):
    site = tmp_path / "site"
    site.mkdir()
    made = _run(["tools/device_assets.py", str(site), "--grippers", *NAMES])
    assert made.returncode == 0, made.stderr[-2000:]
    copied = {p.relative_to(site).as_posix() for p in site.rglob("*") if p.is_file()}
    assert "pybullet_data/franka_panda/panda.urdf" in copied  # read by lxml, not seen by the hook
    assert "robosuite/models/assets/grippers/panda_gripper.xml" in copied
    # exactly what the two grippers need: none of pybullet_data's objects, no other gripper's meshes
    assert not any("random_urdfs" in f or "robotiq" in f or "rethink" in f for f in copied), sorted(copied)
    assert len(copied) < 60, len(copied)

    out = tmp_path / "built"
    script = ("import sys, procgrip\n"
              "from procgrip._src.real import importers\n"
              "for package in ('pybullet_data', 'robosuite'):\n"
              "    assert str(importers.package_dir(package)).startswith(sys.argv[1]), package\n"
              "for name in sys.argv[3:]:\n"
              "    procgrip.real_gripper(name).save(sys.argv[2] + '/' + name)\n")
    # the copy first on the path, as on the device, and a cold cache: every file must come from it
    built = _run(["-c", script, str(site), str(out), *NAMES],
                 {"PYTHONPATH": str(site) + os.pathsep + str(ROOT), "PROCGRIP_CACHE": str(tmp_path / "cache")})
    assert built.returncode == 0, built.stderr[-2000:]
    for name in NAMES:
        assert procgrip.load(out / name) == procgrip.real_gripper(name), name


def test_refuses_a_tree_with_a_real_package(tmp_path):
    (tmp_path / "robosuite").mkdir()
    (tmp_path / "robosuite" / "__init__.py").write_text("from robosuite.environments import *\n")
    made = _run(["tools/device_assets.py", str(tmp_path), "--grippers", "robosuite_panda"])
    assert made.returncode != 0 and "holds an installed robosuite" in made.stderr
    assert (tmp_path / "robosuite" / "__init__.py").read_text().startswith("from robosuite")
