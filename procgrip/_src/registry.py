"""The registry of procedural gripper families and `generate(family, seed)`."""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from procgrip._src.errors import GripperError
from procgrip._src.families import parallel, revolute2f, revolute3f
from procgrip._src.gripper import Gripper


@dataclasses.dataclass(frozen=True)
class Family:
    name: str
    sample_params: Callable[[np.random.Generator], dict]
    build: Callable[[str, dict, int | None], Gripper]
    doc: str


FAMILIES: dict[str, Family] = {
    module.NAME: Family(module.NAME, module.sample_params, module.build_gripper, (module.__doc__ or "").strip())
    for module in (parallel, revolute2f, revolute3f)
}


def _plain(value):
    """Parameters as JSON-ready Python values, floats rounded so the saved params are the used ones."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(round(float(value), 7))
    if isinstance(value, (np.integer,)):
        return int(value)
    return value


def family_names() -> tuple[str, ...]:
    return tuple(FAMILIES)


def generate(family: str, seed: int) -> Gripper:
    """The procedural gripper `(family, seed)`: deterministic, named `{family}_{seed:04d}`."""
    if family not in FAMILIES:
        raise GripperError(f"unknown gripper family {family!r}; choose from {sorted(FAMILIES)}")
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise GripperError(f"seed must be a non-negative integer, got {seed!r}")
    entry = FAMILIES[family]
    rng = np.random.default_rng([int(seed), sum(map(ord, family))])
    params = _plain(entry.sample_params(rng))
    return entry.build(f"{family}_{int(seed):04d}", params, int(seed))
