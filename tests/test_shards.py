"""Shards (round trip, corruption, truncation) and the resumable labelling job + its CLI."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

import mjx_label
import procgrip
from mjx_label import ShardError, label_run, read_shard, write_shard
from mjx_label._src import run as run_mod
from mjx_label._src import shards as shards_mod


def _payload(n=5, m=2, rng=None):
    rng = rng or np.random.default_rng(0)
    return {
        "poses": rng.normal(size=(n, 4, 4)).astype(np.float32),
        "success": rng.random(n) > 0.5,
        "initial_collision": np.zeros(n, bool),
        "simulated": np.ones(n, bool),
        "contacts_per_side": rng.integers(0, 4, size=(n, 2)).astype(np.int16),
        "sides": np.array([-1, 1], np.int8),
        "slip_translation": rng.random(n).astype(np.float32),
        "slip_rotation": rng.random(n).astype(np.float32),
        "time_held": rng.random(n).astype(np.float32),
        "final_relative_pose": rng.normal(size=(n, 4, 4)).astype(np.float32),
        "object_index": rng.integers(0, m, size=n).astype(np.int32),
        "gripper_descriptor": rng.random(12).astype(np.float32),
        "object_names": np.array([f"obj{i}" for i in range(m)]),
        "object_hashes": np.array([f"{i:064x}" for i in range(m)]),
        "surface_points": rng.normal(size=(m, 2048, 3)).astype(np.float32),
        "surface_normals": rng.normal(size=(m, 2048, 3)).astype(np.float32),
        "meta": {"seed": 3, "protocol_version": "gx-1"},
    }


def test_round_trip(tmp_path):
    payload = _payload()
    path = tmp_path / "a.npz"
    digest = write_shard(path, payload)
    shard = read_shard(path)
    assert shard["sha256"] == digest
    assert shard["meta"] == payload["meta"]
    for k, v in payload.items():
        if k != "meta":
            np.testing.assert_array_equal(shard[k], v)
            assert shard[k].dtype == v.dtype
    assert [p.name for p in tmp_path.iterdir()] == ["a.npz"]  # no temp file left behind


def test_missing_member_is_refused(tmp_path):
    payload = _payload()
    del payload["success"]
    with pytest.raises(ShardError, match="success"):
        write_shard(tmp_path / "a.npz", payload)


@pytest.mark.parametrize("where", [0.3, 0.5, 0.9])
def test_corrupted_shard_is_detected(tmp_path, where):
    path = tmp_path / "a.npz"
    write_shard(path, _payload())
    data = bytearray(path.read_bytes())
    i = int(len(data) * where)
    data[i : i + 4] = bytes(b ^ 0xFF for b in data[i : i + 4])
    path.write_bytes(bytes(data))
    with pytest.raises(ShardError, match="a.npz"):
        read_shard(path)


@pytest.mark.parametrize("keep", [0.0, 0.5, 0.99])
def test_truncated_shard_is_detected(tmp_path, keep):
    path = tmp_path / "a.npz"
    write_shard(path, _payload())
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])
    with pytest.raises(ShardError, match="a.npz"):
        read_shard(path)


def test_missing_shard(tmp_path):
    with pytest.raises(ShardError, match="nope.npz"):
        read_shard(tmp_path / "nope.npz")


# ---- the job --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def grippers():
    return [procgrip.generate("parallel_2f", 1), procgrip.generate("revolute_3f", 0)]


@pytest.fixture(scope="module")
def objects():
    return [mjx_label.load_object("procedural", i) for i in range(2)]


def _run(out, grippers, objects, **kw):
    kw = {"grasps_per_pair": 8, "seed": 0, "objects_per_shard": 1, "progress": False, **kw}
    return label_run(out, grippers, objects, **kw)


def _count_calls(monkeypatch):
    calls = []
    real = run_mod.label_batch

    def counting(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(run_mod, "label_batch", counting)
    return calls


@pytest.fixture(scope="module")
def first_run(tmp_path_factory, grippers, objects):
    out = tmp_path_factory.mktemp("run")
    summary = _run(out, grippers, objects)
    return out, summary


def test_run_writes_shards_manifest_summary(first_run, grippers, objects):
    out, summary = first_run
    shards = sorted(out.glob("*.npz"))
    assert len(shards) == 4
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["complete"] and manifest["protocol_version"] == mjx_label.PROTOCOL_VERSION
    assert sorted(s["file"] for s in manifest["shards"]) == [p.name for p in shards]
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["labelled_grasps"] == summary["labelled_grasps"] == manifest["counts"]["grasps"]
    assert summary["labelled_grasps"] > 0 and summary["grasps_per_second"] > 0 and summary["backend"] == "c"
    assert set(summary["per_family"]) == {"parallel_2f", "revolute_3f"}
    for p in shards:
        s = read_shard(p)
        n = len(s["success"])
        assert s["poses"].shape == (n, 4, 4) and s["object_index"].shape == (n,)
        assert s["surface_points"].shape == (1, mjx_label.NUM_SURFACE_POINTS, 3)
        assert s["meta"]["backend"] == "c" and s["meta"]["protocol_version"] == mjx_label.PROTOCOL_VERSION
        g = grippers[s["meta"]["gripper_index"]]
        np.testing.assert_array_equal(s["gripper_descriptor"], g.descriptor)
        assert s["object_hashes"][0] == objects[s["object_ids"][0]].hash
    assert not list(out.glob(".*.tmp"))


def test_rerun_skips_everything(first_run, grippers, objects, monkeypatch):
    out, _ = first_run
    calls = _count_calls(monkeypatch)
    summary = _run(out, grippers, objects)
    assert calls == []
    assert summary["shards"]["skipped"] == 4 and summary["labelled_grasps"] == 0
    # the folder's labelling figures are the first run's, not the verifying rerun's zeros
    first = first_run[1]["labelling"]
    assert first["labelled_grasps"] == first_run[1]["labelled_grasps"] > 0 and len(first["runs"]) == 1
    assert summary["labelling"] == first
    assert json.loads((out / "manifest.json").read_text())["counts"]["shards_done"] == 4


def test_deleted_and_corrupted_shards_are_redone(tmp_path, first_run, grippers, objects, monkeypatch):
    src, first = first_run
    out = tmp_path / "copy"
    out.mkdir()
    for p in [*src.glob("*.npz"), src / "summary.json"]:
        (out / p.name).write_bytes(p.read_bytes())
    shards = sorted(out.glob("*.npz"))
    shards[0].unlink()
    data = bytearray(shards[1].read_bytes())
    data[len(data) // 2] ^= 0xFF
    shards[1].write_bytes(bytes(data))
    calls = _count_calls(monkeypatch)
    with pytest.warns(UserWarning, match="corrupted"):
        summary = _run(out, grippers, objects)
    assert len(calls) == 2  # one object per shard: one label_batch call per redone shard
    assert summary["shards"] == {"items": 4, "skipped": 2, "corrupted": 1, "stale": 0, "labelled": 2}
    history = summary["labelling"]  # the first run and this one, each with what it labelled
    assert [r["labelled_grasps"] for r in history["runs"]] == [first["labelled_grasps"], summary["labelled_grasps"]]
    assert history["labelled_grasps"] == first["labelled_grasps"] + summary["labelled_grasps"]
    for p in sorted(src.glob("*.npz")):  # redone shards equal the originals (determinism)
        assert read_shard(out / p.name)["sha256"] == read_shard(p)["sha256"]


def test_same_seed_same_labels_other_seed_differs(tmp_path, first_run, grippers, objects):
    src, _ = first_run
    _run(tmp_path / "again", grippers, objects)
    for p in sorted(src.glob("*.npz")):
        a, b = read_shard(p), read_shard(tmp_path / "again" / p.name)
        for k in ("poses", "success", "slip_translation", "final_relative_pose"):
            np.testing.assert_array_equal(a[k], b[k])
    _run(tmp_path / "other", grippers, objects, seed=1)
    differ = [
        not np.array_equal(read_shard(p)["poses"], read_shard(tmp_path / "other" / p.name)["poses"])
        for p in sorted(src.glob("*.npz"))
    ]
    assert any(differ)


def test_changed_config_is_redone(tmp_path, grippers, objects):
    out = tmp_path / "r"
    _run(out, grippers[:1], objects[:1])
    with pytest.warns(UserWarning, match="different config"):
        summary = _run(out, grippers[:1], objects[:1], seed=5)
    assert summary["shards"]["stale"] == 1 and summary["shards"]["labelled"] == 1
    assert read_shard(next(out.glob("*.npz")))["meta"]["seed"] == 5


def test_a_hand_that_cannot_close_is_refused_before_any_labelling(tmp_path, grippers, objects, monkeypatch,
                                                                   with_force_limit):
    """Labels of a hand that closes on nothing would all be failures, and train as negatives."""
    weak = with_force_limit(grippers[0], 0.001)
    calls = _count_calls(monkeypatch)
    with pytest.raises(procgrip.GripperError, match="does not close"):
        _run(tmp_path, [grippers[1], weak], objects)
    assert calls == [] and not list(tmp_path.glob("*.npz"))
    pose = np.eye(4)[None]
    with pytest.raises(procgrip.GripperError, match="does not close"):
        mjx_label.label_grasps(weak, objects[0], pose, backend="c")


def test_work_list_reaches_every_gripper_first(grippers):
    """A job cut off after len(grippers) items has labelled every gripper (on the first objects)."""
    items = run_mod.work_list(grippers, 5, 2)
    assert len(items) == 3 * len(grippers) and len({i.file for i in items}) == len(items)
    assert {i.gripper_index for i in items[: len(grippers)]} == set(range(len(grippers)))
    assert all(i.object_start == 0 for i in items[: len(grippers)])


def test_first_object_grows_a_dataset_with_the_same_shards(tmp_path, grippers, objects):
    """Labelling object 1 alone (first_object=1) writes the shard a run over objects 0-1 writes for it:
    same file, keys, ids and labels, so a dataset grown over new objects matches one labelled at once."""
    _run(tmp_path / "all", grippers[:1], objects)
    summary = _run(tmp_path / "grown", grippers[:1], objects[1:], first_object=1)
    assert summary["config"]["first_object"] == 1
    (grown,) = sorted((tmp_path / "grown").glob("*.npz"))
    whole = read_shard(tmp_path / "all" / grown.name)
    part = read_shard(grown)
    assert list(part["object_ids"]) == [1] and part["object_hashes"][0] == objects[1].hash
    for key in ("pair_keys", "poses", "success", "object_hashes"):
        np.testing.assert_array_equal(part[key], whole[key])
    assert _run(tmp_path / "grown", grippers[:1], objects[1:], first_object=1)["shards"]["skipped"] == 1
    with pytest.raises(ValueError, match="first_object"):
        run_mod.work_list(grippers, 2, 1, first_object=-1)


def test_work_list_split_by_process(monkeypatch, tmp_path, grippers, objects):
    import jax

    monkeypatch.setattr(jax, "process_count", lambda: 2)
    monkeypatch.setattr(jax, "process_index", lambda: 1)
    summary = _run(tmp_path, grippers, objects, grasps_per_pair=2)
    assert summary["shards"]["items"] == 2
    assert (tmp_path / "manifest-001-of-002.json").exists() and (tmp_path / "summary-001-of-002.json").exists()
    items = run_mod.work_list(grippers, len(objects), 1)
    assert sorted(p.name for p in tmp_path.glob("*.npz")) == sorted(i.file for i in items[1::2])


def test_merge_manifests_needs_every_process(monkeypatch, tmp_path, grippers, objects):
    import jax

    monkeypatch.setattr(jax, "process_count", lambda: 2)
    monkeypatch.setattr(jax, "process_index", lambda: 1)
    _run(tmp_path, grippers, objects, grasps_per_pair=2)
    with pytest.raises(ValueError, match=r"missing \[0\]"):
        mjx_label.merge_manifests(tmp_path)
    monkeypatch.setattr(jax, "process_index", lambda: 0)
    _run(tmp_path, grippers, objects, grasps_per_pair=2)
    merged = mjx_label.merge_manifests(tmp_path)
    items = run_mod.work_list(grippers, len(objects), 1)
    assert merged["complete"] and merged["process_count"] == 2
    assert [r["file"] for r in merged["shards"]] == sorted(i.file for i in items)
    assert {r["process_index"] for r in merged["shards"]} == {0, 1}
    assert merged["counts"]["grasps"] == sum(f["grasps"] for f in merged["per_family"].values()) == 2 * len(grippers) * len(objects)
    assert json.loads((tmp_path / "merged_manifest.json").read_text())["counts"] == merged["counts"]
    # a manifest of another run in the same folder is refused, not summed
    other = json.loads((tmp_path / "manifest-000-of-002.json").read_text()) | {"seed": 7}
    (tmp_path / "manifest-000-of-002.json").write_text(json.dumps(other))
    with pytest.raises(ValueError, match="manifests of different runs"):
        mjx_label.merge_manifests(tmp_path)
    with pytest.raises(FileNotFoundError, match="no manifest"):
        mjx_label.merge_manifests(tmp_path / "nothing_here")
    from experiments import label

    with pytest.raises(SystemExit, match="error: --merge: .*manifests of different runs"):
        label.main(["--out", str(tmp_path), "--merge"])


def test_two_processes_label_one_folder(tmp_path, free_port):
    """A real two-process jax.distributed run on this host through the CLI: each process labels
    its half of the work list into the same folder, --merge joins the manifests, and the training
    loader reads the folder as one dataset."""
    import os
    import subprocess
    import sys

    from gxjax._src.data import GraspDataset

    out = tmp_path / "labels"
    base = [sys.executable, "-m", "experiments.label", "--grippers", "2", "--objects", "2", "--grasps", "4",
            "--objects-per-shard", "1", "--backend", "c", "--threads", "1", "--out", str(out), "--no-progress",
            "--distributed", "--coordinator", f"localhost:{free_port}", "--num-processes", "2"]
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    procs = [subprocess.Popen(base + ["--process-id", str(i)], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for i in range(2)]
    results = [p.communicate(timeout=300) for p in procs]
    for p, (_, err) in zip(procs, results):
        assert p.returncode == 0, err[-3000:]
    halves = [json.loads((out / f"manifest-{i:03d}-of-002.json").read_text()) for i in range(2)]
    files = [{r["file"] for r in h["shards"]} for h in halves]
    assert len(files[0]) == len(files[1]) == 2 and not files[0] & files[1]
    from experiments import label

    merged = label.main(["--out", str(out), "--merge"])
    assert merged["complete"] and {r["file"] for r in merged["shards"]} == files[0] | files[1]
    assert sorted(p.name for p in out.glob("*.npz")) == sorted(files[0] | files[1])
    train, test = GraspDataset(out, "train"), GraspDataset(out, "test")
    assert train.num_pairs + test.num_pairs == 4


def _processes_with(marker: str) -> list[int]:
    """Pids of the live processes whose environment holds `marker` (Linux /proc)."""
    import os

    pids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/environ", "rb") as f:
                    environ = f.read()
                with open(f"/proc/{entry}/stat") as f:
                    zombie = f.read().rsplit(")", 1)[1].split()[0] == "Z"
            except OSError:  # gone, or not ours to read
                continue
            if marker.encode() in environ and not zombie:
                pids.append(int(entry))
    return pids


@pytest.mark.skipif(not Path("/proc/self/environ").exists(), reason="reads /proc")
def test_sigterm_ends_the_sampling_workers_and_keeps_the_shards(tmp_path):
    """`timeout` stopping a labeller with sampling workers (a GPU job's step limit): the workers end
    with it instead of keeping the host's cores busy for the next step, the labeller ends by that
    signal, and a rerun keeps the finished shards."""
    import os
    import signal
    import subprocess
    import sys
    import time
    import uuid

    marker = f"GX_SIGTERM_TEST={uuid.uuid4().hex}"
    env = dict(os.environ, JAX_PLATFORMS="cpu", GX_SIGTERM_TEST=marker.split("=")[1])
    out = tmp_path / "labels"
    argv = [sys.executable, "-m", "experiments.label", "--grippers", "1", "--objects", "12", "--grasps", "16",
            "--objects-per-shard", "2", "--backend", "c", "--threads", "1", "--out", str(out), "--no-progress"]
    proc = subprocess.Popen(argv + ["--sample-workers", "2"], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 240
        while not list(out.glob("*.npz")) and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        assert proc.poll() is None, "the run ended before it could be stopped: " + proc.stderr.read()[-2000:]
        assert len(_processes_with(marker)) >= 3  # the labeller and its two workers
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGTERM
    time.sleep(1.0)  # a terminated worker's exit is asynchronous
    survivors = _processes_with(marker)
    for pid in survivors:  # not to leave them to the rest of the suite
        os.kill(pid, signal.SIGKILL)
    assert survivors == []
    done = {p.name for p in out.glob("*.npz")}
    assert 1 <= len(done) < 6
    rerun = subprocess.run(argv, check=False, env=env, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["shards"]["skipped"] == len(done) and summary["shards"]["labelled"] == 6 - len(done)


_SIGTERM_MID_SUBMIT = """
import os, signal, time
from mjx_label._src.run import _sampling_pool

with _sampling_pool(2) as pool:
    pool.submit(time.sleep, 0).result()  # the workers are up
    # where pool.submit holds it: a SIGTERM landing there used to hang the handler on this lock
    with pool._shutdown_lock:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(60)
"""


@pytest.mark.skipif(not Path("/proc/self/environ").exists(), reason="reads /proc")
def test_sigterm_while_the_main_thread_is_inside_submit_still_ends_the_workers():
    """The race behind an intermittent failure of the test above: SIGTERM handled while the main
    thread is inside `ProcessPoolExecutor.submit` (which the labeller calls right after writing a
    shard, when a `timeout` is likely to land) must still end the workers and the process."""
    import concurrent.futures
    import os
    import signal
    import subprocess
    import sys
    import time
    import uuid

    if not hasattr(concurrent.futures.ProcessPoolExecutor(1), "_shutdown_lock"):
        pytest.skip("this Python's ProcessPoolExecutor has no _shutdown_lock to hold")
    marker = uuid.uuid4().hex
    env = dict(os.environ, JAX_PLATFORMS="cpu", GX_SIGTERM_TEST=marker)
    try:
        # the hang this guards against never ends: the timeout fails the test
        proc = subprocess.run([sys.executable, "-c", _SIGTERM_MID_SUBMIT], env=env, capture_output=True,
                              text=True, timeout=90, check=False)
        time.sleep(1.0)  # a terminated worker's exit is asynchronous
    finally:
        survivors = _processes_with(f"GX_SIGTERM_TEST={marker}")
        for pid in survivors:  # not to leave them to the rest of the suite
            os.kill(pid, signal.SIGKILL)
    assert proc.returncode == -signal.SIGTERM, proc.stderr[-2000:]
    assert survivors == []


def test_distributed_flags_are_checked():
    from experiments import distributed, label

    with pytest.raises(SystemExit):
        label.parse_args(["--coordinator", "localhost:1234", "--num-processes", "2", "--process-id", "0"])
    assert "go together" in distributed.check("localhost:1234", None, None)
    assert "must be in [0, 2)" in distributed.check("localhost:1234", 2, 2)
    assert "HOST:PORT" in distributed.check("localhost", 2, 0)
    assert distributed.check(None, None, None) is None and distributed.check("10.0.0.1:8476", 4, 3) is None


# ---- CLI ------------------------------------------------------------------------------------
def test_cli_tiny_run(tmp_path, capsys):
    from experiments import label

    out = tmp_path / "labels"
    argv = ["--grippers", "2", "--objects", "1", "--grasps", "4", "--out", str(out), "--backend", "auto",
            "--no-progress"]
    summary = label.main(argv)
    assert summary["backend"] == "c"
    assert len(list(out.glob("*.npz"))) == 2
    assert json.loads((out / "summary.json").read_text())["config"]["cli"]["grasps"] == 4
    assert "grasps_per_second" in capsys.readouterr().out
    assert label.main(argv)["shards"]["skipped"] == 2


@pytest.mark.skipif(importlib.util.find_spec("pybullet_data") is None, reason="pybullet_data not installed")
def test_cli_real_grippers(tmp_path):
    from experiments import label

    out = tmp_path / "labels"
    summary = label.main(["--grippers", "0", "--real", "wsg_50", "--objects", "1", "--grasps", "4", "--out",
                          str(out), "--backend", "c", "--no-progress"])
    assert summary["config"]["grippers"] == ["wsg_50"] and len(list(out.glob("*wsg_50*.npz"))) == 1
    for bad in (["--grippers", "0"], ["--real", "no_such_hand"]):
        with pytest.raises(SystemExit):
            label.main(["--objects", "1", "--out", str(tmp_path / "bad"), *bad])


def test_cli_named_procedural_grippers(tmp_path, capsys):
    from experiments import label

    out = tmp_path / "labels"
    summary = label.main(["--grippers", "1", "--named", "revolute_3f_0040", "--objects", "1", "--grasps", "4",
                          "--out", str(out), "--backend", "c", "--no-progress"])
    assert summary["config"]["grippers"] == ["parallel_2f_0000", "revolute_3f_0040"]
    assert len(list(out.glob("*revolute_3f_0040*.npz"))) == 1
    for bad, why in ((["--named", "revolute_3f_40"], "not procedural gripper names"),
                     (["--named", "parallel_2f_0000"], "labelled twice"),  # in the 1-gripper mix already
                     (["--named", "revolute_3f_0041", "revolute_3f_0041"], "labelled twice")):
        with pytest.raises(SystemExit):
            label.parse_args(["--grippers", "1", *bad])
        assert why in capsys.readouterr().err


def test_cli_first_object_records_source_indices(tmp_path, capsys):
    """--first-object K labels objects K.. of the source, and the shards say which (what
    experiments.onpolicy rebuilds them from)."""
    from experiments import label
    from experiments.onpolicy import find_inputs, rebuild_object

    out = tmp_path / "labels"
    label.main(["--grippers", "1", "--objects", "1", "--first-object", "3", "--grasps", "4", "--out", str(out),
                "--backend", "c", "--no-progress"])
    (path,) = out.glob("*.npz")
    assert path.name.endswith("_o00003-00004.npz")
    assert rebuild_object(find_inputs([out])[0], 0).hash == mjx_label.load_object("procedural", 3).hash
    with pytest.raises(SystemExit):
        label.parse_args(["--first-object", "-1"])
    assert "--first-object must be >= 0" in capsys.readouterr().err


def test_cli_mix_and_backend_choice(tmp_path):
    from experiments import label
    from experiments.gripper_coverage import family_counts

    assert family_counts(25) == {"parallel_2f": 10, "revolute_2f": 10, "revolute_3f": 5}
    assert [g.family for g in label.make_grippers(5)] == ["parallel_2f"] * 2 + ["revolute_2f"] * 2 + ["revolute_3f"]
    # growing a 2-gripper dataset to 5 labels exactly the 5-mix's other grippers, in its order
    grown = [g.name for g in label.procedural_grippers(5, grow_from=2)]
    assert grown == ["parallel_2f_0001", "revolute_2f_0001", "revolute_3f_0000"]
    assert label.resolve_backend("auto") == "c"  # no accelerator in the tests
    with pytest.raises(SystemExit):
        label.main(["--grippers", "1", "--objects", "1", "--out", str(tmp_path), "--backend", "isaac"])
    with pytest.raises(SystemExit):
        label.parse_args(["--grippers", "5", "--grow-from", "5"])


def test_bench_label_reports_every_backend(tmp_path, capsys):
    """The benchmark runs end to end on a tiny work list (C backend; MJX compiles for minutes on CPU)."""
    from experiments.bench_label import main as bench_main

    args = ["--out", str(tmp_path), "--grippers", "1", "--objects", "1", "--grasps", "4", "--backends", "c"]
    assert bench_main(args) == 0
    result = json.loads((tmp_path / "bench_label.json").read_text())
    rows = {row["backend"]: row for row in result["results"]}
    assert set(rows) == {"c"}
    assert rows["c"]["available"] and rows["c"]["labelled_grasps"] > 0 and rows["c"]["grasps_per_second"] > 0
    assert rows["c"]["compiles"] == 0
    assert "| c |" in capsys.readouterr().out


def test_diverged_rollouts_are_counted_and_warned_about(tmp_path, grippers, objects, monkeypatch):
    """A rollout that ends non-finite stays a failure in the shard, and the run says so."""
    real = run_mod.label_batch

    def diverging(*a, **k):
        out = real(*a, **k)
        for labels in out:
            first = np.flatnonzero(labels.simulated)[:1]
            labels.slip_translation[first] = np.nan
            labels.success[first] = False
        return out

    monkeypatch.setattr(run_mod, "label_batch", diverging)
    with pytest.warns(UserWarning, match="rollouts ended non-finite"):
        summary = _run(tmp_path / "run", grippers[:1], objects[:3])
    shards = [read_shard(p) for p in sorted((tmp_path / "run").glob("*.npz"))]
    flagged = sum(int(mjx_label.diverged(~s["initial_collision"], s["slip_translation"], s["slip_rotation"]).sum())
                  for s in shards)
    expected = sum(bool(s["simulated"].any()) for s in shards)  # one per shard that simulated any
    assert summary["diverged_rollouts"] == flagged == expected >= 1
    assert sum(f["diverged"] for f in summary["per_family"].values()) == expected
    manifest = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert sum(s["diverged"] for s in manifest["shards"]) == expected


def test_cli_labels_a_gripper_folder_and_relabels_it_when_the_hand_changes(tmp_path, with_force_limit):
    """Your own hand: a gripper folder labels like a named one; editing the folder under the same
    name must not resume on the old hand's labels; a folder whose hand cannot close, or whose name
    is taken, is refused before any shard."""
    from experiments import label

    hand = procgrip.generate("parallel_2f", 3)
    hand.save(tmp_path / "mine")

    def cli(out, *folders):
        return ["--grippers", "0", "--folders", *map(str, folders), "--objects", "1", "--grasps", "4",
                "--out", str(out), "--backend", "c", "--no-progress"]

    argv = cli(tmp_path / "labels", tmp_path / "mine")
    summary = label.main(argv)
    assert summary["config"]["grippers"] == ["parallel_2f_0003"] and summary["shards"]["labelled"] == 1
    assert label.main(argv)["shards"]["skipped"] == 1
    with_force_limit(hand, 30.0).save(tmp_path / "mine")  # a weaker squeeze: another hand, same name
    with pytest.warns(UserWarning, match="another hand named 'parallel_2f_0003'"):
        assert label.main(argv)["shards"]["stale"] == 1
    assert label.main(argv)["shards"]["skipped"] == 1

    with_force_limit(hand, 0.001).save(tmp_path / "weak")
    for folders, why in (([tmp_path / "weak"], "does not close"),
                         ([tmp_path / "mine", tmp_path / "mine"], "given more than once")):
        bad_out = tmp_path / f"bad_{len(folders)}"
        with pytest.raises(SystemExit, match=why):
            label.main(cli(bad_out, *folders))
        assert not list(bad_out.glob("*.npz"))
    with pytest.raises(SystemExit):
        label.parse_args(["--grippers", "0", "--folders", str(tmp_path)])  # no gripper.json there


def test_shards_from_before_the_hand_digest_resume_by_their_descriptor(tmp_path, objects):
    """Shards labelled before `gripper_sha256` existed (every dataset of the first thirty-five
    sessions) still resume, and still redo when the hand's geometry changed under its name."""
    hand = procgrip.generate("parallel_2f", 3)
    _run(tmp_path, [hand], objects[:1])
    (path,) = tmp_path.glob("*.npz")
    shard = read_shard(path)
    assert shard["meta"].pop("gripper_sha256") == shards_mod.gripper_digest(hand)
    write_shard(path, {k: v for k, v in shard.items() if k != "sha256"})
    assert _run(tmp_path, [hand], objects[:1])["shards"]["skipped"] == 1
    other = dataclasses.replace(procgrip.generate("parallel_2f", 4), name=hand.name)
    with pytest.warns(UserWarning, match="another hand"):
        assert _run(tmp_path, [other], objects[:1])["shards"]["stale"] == 1
