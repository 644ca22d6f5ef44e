"""Fixtures shared by several test modules (the protocol tests of both labelling backends; a ci model)."""

from __future__ import annotations

import os
import shutil
import tempfile

# One persistent XLA cache for the whole run, set before anything imports jax: the two pytest-xdist
# workers, the subprocesses they start and the many `train()` calls that build fresh jitted closures
# compile the same ci-sized programs over and over (the ci networks' init alone takes 7 s of XLA CPU
# compile). The workers inherit the directory from the controller's environment; a fresh one per run,
# so a test never sees programs compiled by older code.
if "GXJAX_TEST_XLA_CACHE" not in os.environ:
    os.environ["GXJAX_TEST_XLA_CACHE"] = tempfile.mkdtemp(prefix="gxjax-tests-xla-")
    os.environ["GXJAX_TEST_XLA_CACHE_OWNER"] = str(os.getpid())
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", os.environ["GXJAX_TEST_XLA_CACHE"])
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")
# XLA CPU without LLVM's optimisation passes: almost every jitted program here runs a few times on
# tiny shapes, so compiling is most of its cost, and this cuts the suite's compile-bound tests by a
# quarter to a half (BUILD_NOTES, twenty-second session). Subprocesses that set XLA_FLAGS append to
# it; the MJX scenarios (test_mjx_backend.py) replace it, since their rollouts are run-bound and take
# 1.7x as long unoptimised.
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=0").strip()

import numpy as np
import pytest

import mjx_label


def pytest_unconfigure(config):
    if os.environ.get("GXJAX_TEST_XLA_CACHE_OWNER") == str(os.getpid()):
        shutil.rmtree(os.environ["GXJAX_TEST_XLA_CACHE"], ignore_errors=True)


@pytest.fixture(scope="module")
def box_factory(tmp_path_factory):
    """make(extents (3,) m, density kg/m^3, name) -> an `mjx_label.Object` box from an STL file."""
    import trimesh

    folder = tmp_path_factory.mktemp("boxes")

    def make(extents, density=150.0, name="box"):
        path = folder / f"{name}.stl"
        trimesh.creation.box(extents=extents).export(path)
        return mjx_label.Object.from_mesh(path, density=density, name=name)

    return make


@pytest.fixture(scope="module")
def centred(gripper) -> np.ndarray:
    """(1, 4, 4) T_obj_grasp putting a box's centre (its frame origin) at the module's gripper's open
    box centre, faces on the pads."""
    pose = np.eye(4)
    pose[:3, 3] = -np.asarray(gripper.open_box[1])
    return pose[None]


@pytest.fixture(scope="session")
def ci_model_dir(tmp_path_factory):
    """A ci-preset training workdir (1 of 2 steps) on a real labelled folder: one gripper
    (`experiments.label.make_grippers(1)`, parallel_2f_0000) x 6 procedural objects x 16 grasps,
    C backend. Tests only read it (copy it to change it). Made once per run, not once per
    pytest-xdist worker: the first worker to need it trains it under a file lock in the run's
    shared temp folder, the other waits and reuses it (the build is 15-25 s of XLA CPU)."""
    import dataclasses
    import fcntl

    import gxjax
    from experiments.label import make_grippers
    from gxjax._src.train import TrainConfig

    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent  # the folder all of this run's workers' temp folders sit in
    data, workdir, ready = root / "ci_labels", root / "ci_model" / "run", root / "ci_model_ready"
    with open(root / "ci_model.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not ready.exists():
            shutil.rmtree(data, ignore_errors=True)  # a worker that died half way
            shutil.rmtree(workdir.parent, ignore_errors=True)
            objects = [mjx_label.load_object("procedural", i) for i in range(6)]
            mjx_label.label_run(
                data, make_grippers(1), objects, 16, seed=0, backend="c", objects_per_shard=6, progress=False
            )
            gxjax.train(dataclasses.replace(TrainConfig.ci(), steps=2), data, workdir, stop_at=1, progress=False)
            ready.touch()
    return workdir


@pytest.fixture
def free_port() -> int:
    """A localhost TCP port nothing listens on, for a jax.distributed coordinator."""
    import socket

    with socket.socket() as sock:
        sock.bind(("localhost", 0))
        return sock.getsockname()[1]


@pytest.fixture
def with_force_limit():
    """f(gripper, newtons) -> `gripper` with every actuator's force clipped to +-newtons: 30 N still
    closes a procedural hand (another hand under the same name), 1 mN cannot close one."""
    import dataclasses
    import re

    def clipped(gripper, newtons: float):
        xml = re.sub(r'forcerange="[^"]*"', f'forcerange="-{newtons} {newtons}"', gripper.xml)
        return dataclasses.replace(gripper, xml=xml)

    return clipped
