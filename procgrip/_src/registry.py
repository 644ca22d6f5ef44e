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
# Fingers may touch when fully closed (that is where they stop in free space), not pass through.
CLOSED_SLACK = 1e-3  # m


@dataclasses.dataclass(frozen=True)
class Family:
    name: str
    sample_params: Callable[[np.random.Generator, np.random.Generator], dict]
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
    tag = sum(map(ord, family))
    rng = np.random.default_rng([int(seed), tag])
    name = f"{family}_{int(seed):04d}"
    for _ in range(MAX_DRAWS):
        # Rejection keeps the ranges simple: a draw whose links interpenetrate open, half open or
        # closed, or that the family rejects, is redrawn from the same stream, so the result stays
        # a function of the seed.
        # Structural choices (pads or not, closing mode, joints per finger) come from a stream that
        # restarts on every redraw: rejection then cannot skew the mix of kinds across seeds.
        structure = np.random.default_rng([int(seed), tag, 1])
        gripper = entry.build(name, _plain(entry.sample_params(rng, structure)), int(seed))
        if not entry.accept(gripper):
            continue
        model = gripper.model()
        qpos_index = gripper.joint_qpos_indices(model)
        if not any(
            geometry.self_penetrations(model, geometry.forward(model, qpos_index, gripper.q(s)), CLOSED_SLACK if s == 1 else 1e-4)
            for s in (0.0, 0.5, 1.0)
        ):
            return gripper
    raise GripperError(f"{name}: no acceptable draw in {MAX_DRAWS} tries")


def parse_seeds(text: str) -> list[int]:
    """`3` -> [3]; `0:3` -> [0, 1, 2] (end excluded, like range); `1,4,7` -> [1, 4, 7]."""
    seeds: list[int] = []
    try:
        for part in text.split(","):
            part = part.strip()
            if ":" in part:
                a, b = part.split(":")
                seeds.extend(range(int(a), int(b)))
            elif part:
                seeds.append(int(part))
    except ValueError as err:
        raise GripperError(f"bad seed list {text!r}: use N, A:B (B excluded) or N,M,...") from err
    return seeds
