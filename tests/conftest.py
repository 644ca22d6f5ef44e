"""Fixtures shared by the protocol tests of both labelling backends."""

from __future__ import annotations

import numpy as np
import pytest

import mjx_label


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
