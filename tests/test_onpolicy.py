"""experiments.onpolicy end to end on real shards (C backend) and a 2-step ci run: one output shard
per input with train objects, labels consistent with the collision flags, the loader's on-generator
sources, resume without relabelling, a corrupted shard redone (bit for bit), and the clear errors."""

from __future__ import annotations

import dataclasses
import json
import shutil

import numpy as np
import pytest

from experiments import onpolicy

GRASPS = 8


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """(labels, test_only): 1 parallel_2f gripper on procedural objects 0..5 (3 per shard, both
    shards mixing train and test objects), and a folder whose only object (#0) is in the test split."""
    import mjx_label
    from experiments.label import make_grippers

    root = tmp_path_factory.mktemp("onpolicy_data")
    grippers = make_grippers(1)
    objects = [mjx_label.load_object("procedural", i) for i in range(6)]
    assert [mjx_label.split_of(o) for o in objects].count("test") == 2  # objects 0 and 3
    mjx_label.label_run(root / "labels", grippers, objects, 16, seed=0, backend="c", objects_per_shard=3,
                        progress=False)
    mjx_label.label_run(root / "test_only", grippers, objects[:1], 16, seed=0, backend="c", progress=False)
    return root / "labels", root / "test_only"


@pytest.fixture(scope="module")
def run(data, tmp_path_factory):
    """A ci run checkpointed at step 2 (steps=3, stop_at=2: the same step-2 checkpoint, without the
    end-of-run evaluation, which would add its own compiles to the test's time)."""
    from gxjax._src.train import TrainConfig, train

    workdir = tmp_path_factory.mktemp("onpolicy_run") / "run"
    train(dataclasses.replace(TrainConfig.ci(), steps=3), data[0], workdir, stop_at=2, progress=False)
    return workdir


def _argv(data_dirs, workdir, out, *extra):
    return ["--data", *map(str, data_dirs), "--workdir", str(workdir), "--preset", "ci", "--out", str(out),
            "--grasps", str(GRASPS), "--backend", "c", "--no-progress", *extra]


@pytest.fixture(scope="module")
def first(data, run, tmp_path_factory):
    """The command's first run over both folders: (out folder, summary)."""
    out = tmp_path_factory.mktemp("onpolicy_out") / "out"
    return out, onpolicy.main(_argv(data, run, out))


@pytest.fixture
def counted(monkeypatch):
    """Counts the labelling calls and generator compiles of a run."""
    calls = {"label": 0, "compile": 0}
    label, compile_ = onpolicy.label_pairs, onpolicy.make_sampler

    def label_pairs(*a, **k):
        calls["label"] += 1
        return label(*a, **k)

    def make_sampler(*a, **k):
        calls["compile"] += 1
        return compile_(*a, **k)

    monkeypatch.setattr(onpolicy, "label_pairs", label_pairs)
    monkeypatch.setattr(onpolicy, "make_sampler", make_sampler)
    return calls


def test_one_shard_per_input_with_train_objects(data, run, first):
    from mjx_label import read_shard, split_of

    labels, _ = data
    out, summary = first
    inputs = {p.name: read_shard(p) for p in sorted(labels.glob("*.npz"))}
    assert sorted(p.name for p in out.glob("*.npz")) == sorted(inputs)  # none for the test-only folder
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["complete"] and {r["file"] for r in manifest["shards"]} == set(inputs)
    pairs = 0
    for name, inp in inputs.items():
        shard = read_shard(out / name)  # verifies the sha256
        rec = next(r for r in manifest["shards"] if r["file"] == name)
        assert rec["sha256"] == shard["sha256"] and rec["status"] == "labelled"
        train = [m for m, h in enumerate(inp["object_hashes"]) if split_of(str(h)) == "train"]
        counts = np.bincount(shard["object_index"], minlength=len(inp["object_hashes"]))
        assert [int(c) for c in counts] == [GRASPS if m in train else 0 for m in range(len(counts))]
        pairs += len(train)
        for key in ("success", "initial_collision", "simulated"):
            assert shard[key].dtype == bool and shard[key].shape == (GRASPS * len(train),)
        assert not np.any(shard["success"] & shard["initial_collision"])  # colliding => negative
        np.testing.assert_array_equal(shard["simulated"], ~shard["initial_collision"])
        poses = shard["poses"]
        assert poses.dtype == np.float32 and np.all(np.isfinite(poses))
        np.testing.assert_allclose(poses[:, :3, :3] @ poses[:, :3, :3].transpose(0, 2, 1),
                                   np.broadcast_to(np.eye(3), (len(poses), 3, 3)), atol=1e-4)
        assert np.all(np.isnan(shard["contact_points"]))
        for key in ("object_hashes", "object_ids", "surface_points", "gripper_descriptor"):
            np.testing.assert_array_equal(shard[key], inp[key])
        meta = shard["meta"]
        assert meta["source"] == "on_generator" and meta["checkpoint_step"] == 2
        assert meta["workdir"] == str(run.resolve()) and meta["grasps_per_pair"] == GRASPS
        assert meta["input"]["sha256"] == inp["sha256"] and meta["gripper_name"] == inp["meta"]["gripper_name"]
        assert meta["generated_objects"] == train
    assert summary["pairs"] == pairs and summary["total_grasps"] == pairs * GRASPS
    assert summary["shards"]["labelled"] == len(inputs) and summary["shards"]["without_train_objects"] == 1
    family = summary["per_family"]["parallel_2f"]
    assert family["grasps"] == pairs * GRASPS and 0.0 <= family["positive_rate"] <= 1.0
    assert summary["generate_seconds"] > 0 and summary["label_seconds"] > 0
    assert json.loads((out / "summary.json").read_text())["pairs"] == pairs


def test_discriminator_batches_draw_on_generator_grasps(data, first):
    from gxjax import DataConfig, GraspDataset

    out, _ = first
    ds = GraspDataset(data[0], "train", config=DataConfig.ci(), onpolicy_dirs=[out])
    sources, labels = [], []
    for step in range(4):
        batch = ds.discriminator_batch(step)
        sources.append(batch["source"].ravel())
        labels.append(batch["labels"].ravel())
    sources, labels = np.concatenate(sources), np.concatenate(labels)
    assert np.isin(sources, (3, 4)).any()
    assert np.all(labels[sources == 4] == 0) and np.all(labels[sources == 3] == 1)


def test_rerun_skips_everything(data, run, first, counted):
    out, before = first
    summary = onpolicy.main(_argv(data, run, out))
    assert counted == {"label": 0, "compile": 0}  # nothing generated, nothing simulated
    assert summary["shards"]["resumed"] == before["shards"]["labelled"] and summary["shards"]["labelled"] == 0
    assert summary["total_grasps"] == before["total_grasps"] and summary["grasps_labelled"] == 0
    statuses = [r["status"] for r in json.loads((out / "manifest.json").read_text())["shards"]]
    assert statuses and set(statuses) == {"resumed"}


def test_corrupted_shard_is_redone_exactly(data, run, first, counted, tmp_path):
    from mjx_label import read_shard

    out = tmp_path / "out"
    shutil.copytree(first[0], out)
    victim = min(out.glob("*.npz"))
    digest = read_shard(victim)["sha256"]
    raw = bytearray(victim.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    victim.write_bytes(bytes(raw))
    with pytest.warns(UserWarning, match="corrupted"):
        summary = onpolicy.main(_argv(data, run, out))
    assert summary["shards"]["corrupted"] == 1 and summary["shards"]["labelled"] == 1
    assert summary["shards"]["resumed"] == first[1]["shards"]["labelled"] - 1
    assert counted["label"] == 1
    assert read_shard(victim)["sha256"] == digest  # deterministic in the seed: the same bits again


def test_object_filter_from_an_exported_model(data, run, first, tmp_path):
    """`--object-filter` from the run's export: the same raw draws as the run itself (half of the
    `first` run's 8 per pair, oversampled 2x), of which each pair keeps the first 4 whose open hand
    clears the object's surface samples, and the counts are recorded."""
    from experiments import ship
    from experiments.label import make_grippers
    from gxjax import object_collision_free
    from mjx_label import read_shard

    exported = tmp_path / "exported"
    ship.main(["--workdir", str(run), "--out", str(exported)])
    out = tmp_path / "filtered"
    summary = onpolicy.main(_argv([data[0]], exported, out, "--grasps", str(GRASPS // 2),
                                  "--object-filter", "0.001", "--oversample", "2"))
    gripper = make_grippers(1)[0]
    kept = generated = 0
    for path in sorted(out.glob("*.npz")):
        shard, raw = read_shard(path), read_shard(first[0] / path.name)
        assert shard["meta"]["object_filter"] == 0.001 and shard["meta"]["oversample"] == 2
        assert shard["meta"]["workdir"] == str(exported.resolve()) and shard["meta"]["checkpoint_step"] == 2
        assert len(shard["meta"]["export_sha256"]) == 16 and "export_sha256" not in raw["meta"]
        for m in shard["meta"]["generated_objects"]:
            draws = raw["poses"][raw["object_index"] == m]
            free = object_collision_free(draws, raw["surface_points"][m], gripper, 0.001)
            np.testing.assert_allclose(shard["poses"][shard["object_index"] == m], draws[free][:GRASPS // 2],
                                       atol=1e-5)
            kept += min(int(free.sum()), GRASPS // 2)
            generated += len(draws)
    assert summary["total_grasps"] == kept and generated == first[1]["total_grasps"]
    family = summary["per_family"]["parallel_2f"]
    assert family["generated"] == generated and family["kept_rate"] == pytest.approx(kept / generated)
    assert 0 < kept < generated  # the filter dropped some and kept some: the check above compared both
    assert summary["object_filter"] == 0.001 and summary["filter_seconds"] > 0
    with pytest.raises(SystemExit, match="--object-filter must be a margin"):
        onpolicy.main(_argv([data[0]], exported, tmp_path / "o", "--object-filter", "-1"))


def test_clear_errors(data, run, tmp_path):
    labels, test_only = data
    (tmp_path / "empty").mkdir()
    with pytest.raises(SystemExit, match="no checkpoint"):
        onpolicy.main(_argv([labels], tmp_path / "empty", tmp_path / "o1"))
    with pytest.raises(SystemExit, match="--preset small does not match.*--preset ci"):
        onpolicy.main(_argv([labels], run, tmp_path / "o2", "--preset", "small"))  # the last --preset wins
    with pytest.raises(SystemExit, match="no train-split objects"):
        onpolicy.main(_argv([test_only], run, tmp_path / "o3"))


def test_samples_with_the_runs_own_schedule(run, tmp_path):
    """A run trained with the cosine translation schedule generates with it: --preset names the
    networks (shapes), not the diffusion settings the checkpoint learnt."""
    from pathlib import Path

    cosine = tmp_path / "cosine_run"
    shutil.copytree(run, cosine)
    record = json.loads((cosine / "config.json").read_text())
    record["train"]["model"]["diffusion"]["translation_schedule"] = "cosine"
    (cosine / "config.json").write_text(json.dumps(record))
    cfg, step = onpolicy.checkpoint_step(Path(cosine), "ci")
    assert cfg.model.diffusion.translation_schedule == "cosine" and step == 2
    assert onpolicy.checkpoint_step(Path(run), "ci")[0].model.diffusion.translation_schedule == "scaled_linear"
    record["train"]["model"]["gripper_width"] *= 2  # other networks are still refused
    (cosine / "config.json").write_text(json.dumps(record))
    with pytest.raises(onpolicy.OnPolicyError, match="match no preset"):
        onpolicy.checkpoint_step(Path(cosine), "ci")


def test_training_records_the_on_generator_folders_and_ship_lists_them(data, first, tmp_path):
    """What trained a shipped model includes its on-generator data: config.json names the folders
    (a resume with other ones is refused), and the exported MANIFEST.md lists them with their counts."""
    from experiments import ship
    from gxjax._src.train import TrainConfig, train

    out, summary = first
    workdir = tmp_path / "with_onpolicy"
    cfg = dataclasses.replace(TrainConfig.ci(), steps=2)
    train(cfg, data[0], workdir, onpolicy_dirs=[out], stop_at=1, progress=False)
    assert json.loads((workdir / "config.json").read_text())["onpolicy_dirs"] == [str(out.resolve())]
    with pytest.raises(ValueError, match="another config or data"):
        train(cfg, data[0], workdir, stop_at=1, progress=False)
    info = ship.main(["--workdir", str(workdir), "--out", str(tmp_path / "shipped")])
    (entry,) = info["onpolicy"]
    assert entry["total_grasps"] == summary["total_grasps"] and entry["sampled_by"]["checkpoint_step"] == 2
    assert f"| {out.name} | run step 2 |" in (tmp_path / "shipped" / "MANIFEST.md").read_text()


def test_ship_lists_a_cut_off_folder_from_its_manifest(first, tmp_path):
    """A time-limited job can stop this command before its summary.json; training reads the
    finished shards, so the export must still say what they were: their counts and that the folder
    was cut off."""
    from experiments import ship

    out, summary = first
    cut = shutil.copytree(out, tmp_path / "onpolicy_cut")
    (cut / "summary.json").unlink()
    (entry,) = ship.onpolicy_manifest([cut])
    assert not entry["complete"] and entry["total_grasps"] == summary["total_grasps"]
    assert entry["pairs"] == summary["pairs"] and entry["sampled_by"]["checkpoint_step"] == 2
    with pytest.raises(FileNotFoundError, match="not an experiments.onpolicy folder"):
        ship.onpolicy_manifest([tmp_path])


def test_a_gripper_folders_hand_is_found_by_name_and_checked(run, tmp_path, with_force_limit):
    """Data labelled from a gripper folder (`experiments.label --folders`) has a hand that is
    neither procedural nor shipped: on-generator labelling needs the folder, and the very hand."""
    import mjx_label
    import procgrip

    hand = dataclasses.replace(procgrip.generate("parallel_2f", 0), name="my_hand")
    hand.save(tmp_path / "my_hand")
    objects = [mjx_label.load_object("procedural", i) for i in (1, 2)]  # both in the train split
    mjx_label.label_run(tmp_path / "labels", [hand], objects, 8, seed=0, backend="c", progress=False, first_object=1)
    with pytest.raises(SystemExit, match="pass its gripper folder"):
        onpolicy.main(_argv([tmp_path / "labels"], run, tmp_path / "o1"))
    summary = onpolicy.main(_argv([tmp_path / "labels"], run, tmp_path / "o2", "--folders", str(tmp_path / "my_hand")))
    assert summary["shards"]["labelled"] == 1 and summary["pairs"] == 2
    with_force_limit(hand, 30.0).save(tmp_path / "edited")
    with pytest.raises(SystemExit, match="not the hand the shard was labelled with"):
        onpolicy.main(_argv([tmp_path / "labels"], run, tmp_path / "o3", "--folders", str(tmp_path / "edited")))
