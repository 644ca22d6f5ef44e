"""The registry of procedural gripper families and `generate(family, seed)`."""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from procgrip._src import geometry
from procgrip._src.errors import GripperError
from procgrip._src.families import parallel, revolute2f, revolute3f
from procgrip._src.gripper import Gripper

MAX_DRAWS = 50


@dataclasses.dataclass(frozen=True)
class Family:
    name: str
    sample_params: Callable[[np.random.Generator], dict]
    build: Callable[[str, dict, int | None], Gripper]
    doc: str
    accept: Callable[[Gripper], bool] = lambda gripper: True


FAMILIES: dict[str, Family] = {
    module.NAME: Family(
        module.NAME,
        module.sample_params,
        module.build_gripper,
        (module.__doc__ or "").strip(),
        getattr(module, "accept", lambda gripper: True),
    )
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
    name = f"{family}_{int(seed):04d}"
    for _ in range(MAX_DRAWS):
        # Rejection keeps the ranges simple: a draw whose links interpenetrate when open, or that the
        # family rejects, is redrawn from the same stream, so the result stays a function of the seed.
        gripper = entry.build(name, _plain(entry.sample_params(rng)), int(seed))
        if not entry.accept(gripper):
            continue
        model = gripper.model()
        open_pose = geometry.forward(model, gripper.joint_qpos_indices(model), gripper.q(0.0))
        if not geometry.self_penetrations(model, open_pose):
            return gripper
    raise GripperError(f"{name}: no acceptable draw in {MAX_DRAWS} tries")
