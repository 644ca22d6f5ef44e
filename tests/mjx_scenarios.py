"""Every MJX rollout the test suite checks, run in one process on two fake CPU devices.

`python tests/mjx_scenarios.py OUT` writes OUT/results.pkl (and OUT/run/, a label run). The MJX
rollout costs about a minute of XLA CPU compile per device count, so the suite compiles it once,
here, on two devices: every check (sanity cases, agreement with C, one compile across objects and
runs, slots of several objects, the matmul precision) then runs on the sharded path, of which one
device is the degenerate case. test_mjx_backend.py asserts on the results.
"""

from __future__ import annotations

import pickle
import sys
from pathlib import Path

import jax
import numpy as np

import mjx_label
import procgrip
from mjx_label import Protocol, label_batch
from mjx_label._src import mjx_backend

BOX = (0.05, 0.04, 0.04)
# a short protocol (1.4 s): same phases, fewer steps, so XLA CPU runs it in seconds
SHORT = Protocol(close_time=0.6, close_ramp=0.3, tug_duration=0.1, shake_duration=0.3)
BATCH = 16  # grasps per call: 2 slots of 8 (one object each), one per device
MJX = {"backend": "mjx", "protocol": SHORT, "batch_size": BATCH, "max_pieces": 1}
AGREEMENT_OBJECTS = (0, 3)  # procedural box, capsule
RUN_OBJECTS = (0, 2)


def gripper():
    return procgrip.generate("parallel_2f", 1)


def box(folder: Path, extents, density=150.0, name="box"):
    import trimesh

    path = folder / f"{name}.stl"
    trimesh.creation.box(extents=extents).export(path)
    return mjx_label.Object.from_mesh(path, density=density, name=name)


def centred(g) -> np.ndarray:
    """(1, 4, 4) T_obj_grasp putting a box's centre at the gripper's open box centre."""
    pose = np.eye(4)
    pose[:3, 3] = -np.asarray(g.open_box[1])
    return pose[None]


def agreement_candidates(g, index: int):
    obj = mjx_label.load_object("procedural", index)
    return obj, mjx_label.sample_candidates(g, obj, 24, 1)


def main(out: Path) -> None:
    assert jax.local_device_count() == 2, jax.devices()
    out.mkdir(parents=True, exist_ok=True)
    g = gripper()
    res: dict = {"devices": jax.local_device_count()}
    here = centred(g)

    # the first call (it compiles): the centred box, and the same box out of reach
    far = np.eye(4)
    far[:3, 3] = (0.0, 0.0, 0.5)
    plain = box(out, BOX)
    res["centred"], res["air"] = label_batch(g, [plain, plain], [here, far[None]], **MJX)
    res["compiles_after_first"] = mjx_backend.compile_count()
    lab = mjx_backend.labeller(g, SHORT, BATCH, 1)
    res["dots"] = [line for line in lab._compiled.as_text().splitlines() if " dot(" in line]
    small = mjx_backend.Labeller(g, SHORT, 8, max_pieces=1)  # (built, not compiled)
    res["small_batch"] = small.batch_size, small.slots, small.group_size

    # sanity cases: other shapes, sizes and masses, packed into shared calls (2 slots a call: the
    # one-slot cases share calls with each other or with the sphere), so a row sent back to the
    # wrong object would break their verdicts
    sphere = mjx_label.load_object("procedural", 2)
    cases = {"wide": (box(out, (g.stroke + 0.02, 0.04, 0.04), name="wide"), here),
             "heavy": (box(out, BOX, density=150.0 * 2000, name="heavy"), here),
             "sphere": (sphere, mjx_label.sample_candidates(g, sphere, 12, 0))}
    labels = label_batch(g, [o for o, _ in cases.values()], [p for _, p in cases.values()], **MJX)
    res.update(zip(cases, labels))

    # two objects in one batch, checked against C one object at a time
    objs, cands = zip(*(agreement_candidates(g, i) for i in AGREEMENT_OBJECTS))
    res["agreement_poses"] = [c.poses for c in cands]
    res["agreement"] = label_batch(g, list(objs), list(cands), **MJX)

    res["run"] = mjx_label.label_run(
        out / "run", [g], [mjx_label.load_object("procedural", i) for i in RUN_OBJECTS], 8, seed=0, backend="mjx",
        objects_per_shard=2, protocol=SHORT, progress=False, batch_size=BATCH, max_pieces=1,
    )
    res["compiles_at_end"] = mjx_backend.compile_count()
    (out / "results.pkl").write_bytes(pickle.dumps(res))


if __name__ == "__main__":
    main(Path(sys.argv[1]))
