"""Object sources behind a registry: `{name: loader(index) -> Object}`, each deterministic.

- `procedural` (the default; no data): index = seed, see `procedural.py`.
- `pybullet_random`: the 1000 random objects of the pybullet wheel's
  `pybullet_data/random_urdfs/NNN/NNN.obj` (index 0..999) at their URDF's collision-mesh scale
  (0.015 for all 1000, giving 9-12 cm objects), rescaled uniformly only when the longest extent falls
  outside the size range. They are non-convex unions of blobs, so CoACD decomposes them (cached on
  disk by content: the first load of an object takes seconds, later loads milliseconds). Only the
  data files are read; pybullet itself is not imported.
- `procedural_large`: procedural shapes scaled past the size range (longest extent 0.22-0.40 m, the
  unscaled mass kept), the objects a hand may be too small for (see `procedural.procedural_large`).
"""

from __future__ import annotations

import functools
import importlib.util
import xml.etree.ElementTree as ET
from collections.abc import Callable
from pathlib import Path

import numpy as np

from mjx_label._src.errors import ObjectError
from mjx_label._src.objects import DEFAULT_DENSITY, Object, build_object, size_factor
from mjx_label._src.procedural import procedural, procedural_large

PYBULLET_RANDOM_COUNT = 1000


def pybullet_data_dir() -> Path:
    """The installed `pybullet_data` folder, found without importing pybullet."""
    spec = importlib.util.find_spec("pybullet_data")
    if spec is None or not spec.submodule_search_locations:
        raise ObjectError(
            "object source 'pybullet_random' needs the pybullet wheel's data files: pip install -e .[objects]"
        )
    return Path(next(iter(spec.submodule_search_locations)))


def _urdf_mesh(urdf: Path) -> tuple[str, np.ndarray]:
    """(mesh file name, scale (3,)) of a URDF's first collision mesh."""
    mesh = ET.parse(urdf).getroot().find(".//collision/geometry/mesh")
    if mesh is None:
        raise ObjectError(f"{urdf}: no collision mesh")
    scale = np.array([float(x) for x in mesh.get("scale", "1 1 1").split()], np.float64)
    return mesh.get("filename"), np.broadcast_to(scale, (3,)).copy()


def pybullet_random(index: int, density: float = DEFAULT_DENSITY) -> Object:
    """Random object `index` (0..999) of pybullet_data/random_urdfs."""
    import trimesh

    if int(index) != index or not 0 <= index < PYBULLET_RANDOM_COUNT:
        raise ObjectError(f"pybullet_random has objects 0..{PYBULLET_RANDOM_COUNT - 1}, got index {index!r}")
    folder = pybullet_data_dir() / "random_urdfs" / f"{int(index):03d}"
    urdf = folder / f"{int(index):03d}.urdf"
    if not urdf.is_file():
        raise ObjectError(f"{urdf} is missing from the installed pybullet_data: pip install -e .[objects]")
    filename, scale = _urdf_mesh(urdf)
    mesh = trimesh.load(str(folder / filename), force="mesh", process=True)
    mesh.merge_vertices(merge_tex=True, merge_norm=True)
    vertices = np.asarray(mesh.vertices, np.float64) * scale
    vertices = vertices * size_factor(np.ptp(vertices, axis=0))
    return build_object(
        vertices,
        mesh.faces,
        name=f"pybullet_random_{int(index):03d}",
        source="pybullet_random",
        density=density,
    )


SOURCES: dict[str, Callable[[int], Object]] = {
    "procedural": procedural,
    "pybullet_random": pybullet_random,
    "procedural_large": procedural_large,
}
SOURCE_SIZES: dict[str, int | None] = {"procedural": None, "pybullet_random": PYBULLET_RANDOM_COUNT,
                                       "procedural_large": None}


def object_sources() -> tuple[str, ...]:
    """The names of the registered object sources, the default ("procedural") first."""
    return tuple(SOURCES)


def source_size(source: str) -> int | None:
    """How many objects a source holds (None: unbounded, any index >= 0)."""
    _check_source(source)
    return SOURCE_SIZES[source]


def _check_source(source: str) -> None:
    if source not in SOURCES:
        raise ObjectError(f"unknown object source {source!r}; known: {', '.join(SOURCES)}")


@functools.lru_cache(maxsize=256)
def _load(source: str, index: int) -> Object:
    return SOURCES[source](index)


def load_object(source: str = "procedural", index: int = 0) -> Object:
    """Object `index` of a source (memoised: objects are immutable)."""
    _check_source(source)
    if isinstance(index, (bool, float)) or int(index) != index:
        raise ObjectError(f"object index must be an integer, got {index!r}")
    return _load(source, int(index))
