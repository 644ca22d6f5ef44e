"""Training from real labeller shards: the ci loop end to end, resume after a kill, one trace,
training sharded over two processes of two fake devices each, and the CLI."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys

import jax
import numpy as np
import pytest

from gxjax._src import train as train_mod
from gxjax._src.train import TrainConfig, average_precision, load_state, train


@pytest.fixture(scope="module")
def shards(tmp_path_factory):
    """A real labelled folder (C backend): 2 grippers x 10 procedural objects x 24 candidates."""
    import mjx_label
    from experiments.label import make_grippers

    out = tmp_path_factory.mktemp("labels")
    grippers = make_grippers(2)[:1] + [make_grippers(5)[2]]  # a parallel and a revolute gripper
    objects = [mjx_label.load_object("procedural", i) for i in range(10)]
    mjx_label.label_run(out, grippers, objects, 24, seed=0, backend="c", objects_per_shard=5, progress=False)
    return out


def _cfg(steps=6, **kw) -> TrainConfig:
    return dataclasses.replace(TrainConfig.ci(), steps=steps, **kw)


def _checkpoint_steps(workdir) -> list[int]:
    return sorted(int(p.name) for p in (workdir / "checkpoints").iterdir() if p.name.isdigit())


def _assert_same_parameters(a_dir, b_dir) -> None:
    """The ci runs in two workdirs end with the same parameters and parameter average."""
    a, b = load_state(a_dir, _cfg()), load_state(b_dir, _cfg())
    for x, y in zip(jax.tree_util.tree_leaves((a.params, a.ema_params)),
                    jax.tree_util.tree_leaves((b.params, b.ema_params)), strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-6, atol=1e-7)


@pytest.fixture(scope="module")
def ci_run(shards, tmp_path_factory):
    """An uninterrupted 6-step ci run: (workdir, summary, traces it took)."""
    workdir = tmp_path_factory.mktemp("ci") / "run"
    before = train_mod.trace_count()
    summary = train(_cfg(), shards, workdir, progress=False)
    return workdir, summary, train_mod.trace_count() - before


def test_ci_run_writes_checkpoints_metrics_and_evaluates(ci_run):
    workdir, summary, traces = ci_run
    # the step is traced at most once, whatever the batch (0 when an earlier test of this process
    # compiled the same step: `_step_config` shares the jit cache between runs)
    assert traces <= 1
    assert summary["steps_done"] == 6 and summary["final_step"] == 6 and summary["compile_seconds"] > 0
    assert np.isfinite(summary["kappa"]) and summary["kappa"] > 0
    lines = [json.loads(x) for x in (workdir / "metrics.jsonl").read_text().splitlines()]
    steps = [x for x in lines if "loss_generator" in x]
    assert [x["step"] for x in steps] == [2, 4, 6]
    assert all(np.isfinite(x["loss_generator"]) and np.isfinite(x["loss_discriminator"]) for x in steps)
    evals = [x for x in lines if "eval_disc_ap" in x]
    if summary["test_pairs"]:
        assert evals and 0.0 <= evals[-1]["eval_disc_ap"] <= 1.0 and evals[-1]["eval_translation_error"] >= 0
    record = json.loads((workdir / "config.json").read_text())
    assert record["kappa_gen"] == pytest.approx(summary["kappa"])
    assert _checkpoint_steps(workdir) == [3, 6]
    # the restored state carries the trained parameters
    state = load_state(workdir, _cfg())
    assert int(state.step) == 6
    fresh = train_mod.init_state(_cfg(), summary["kappa"], summary["kappa"])
    diff = jax.tree_util.tree_map(lambda a, b: float(np.abs(np.asarray(a) - np.asarray(b)).max()),
                                  state.params, fresh.params)
    assert max(jax.tree_util.tree_leaves(diff)) > 0


def test_killed_run_resumes_to_the_same_parameters(shards, ci_run, tmp_path):
    workdir, whole, _ = ci_run
    part = train(_cfg(), shards, tmp_path / "split", stop_at=3, progress=False)
    assert part["final_step"] == 3
    rest = train(_cfg(), shards, tmp_path / "split", progress=False)
    assert rest["start_step"] == 3 and rest["steps_done"] == 3
    assert load_state(workdir, _cfg()).ema_params is not None  # the ci preset keeps an average: it resumes too
    _assert_same_parameters(workdir, tmp_path / "split")
    assert whole["last_metrics"]["loss_generator"] == pytest.approx(rest["last_metrics"]["loss_generator"], rel=1e-5)
    # the split run logs each step once (3: where it stopped)
    logged = [json.loads(x)["step"] for x in (tmp_path / "split" / "metrics.jsonl").read_text().splitlines()
              if "loss_generator" in x]
    assert logged == [2, 3, 4, 6]


def test_interrupted_run_checkpoints_its_last_step_and_resumes_to_the_same_parameters(
        shards, ci_run, tmp_path, monkeypatch):
    """Ctrl-C after 4 of 6 steps (ci checkpoints every 3): step 4 is saved on the way out, and the
    rerun ends where the uninterrupted run did."""
    real_batches = train_mod.prefetched_batches

    def interrupted_after_four(*args, **kwargs):
        for i, batch in enumerate(real_batches(*args, **kwargs)):
            if i == 4:
                raise KeyboardInterrupt
            yield batch

    monkeypatch.setattr(train_mod, "prefetched_batches", interrupted_after_four)
    with pytest.raises(KeyboardInterrupt):
        train(_cfg(), shards, tmp_path / "stopped", progress=False)
    assert _checkpoint_steps(tmp_path / "stopped") == [3, 4]
    monkeypatch.setattr(train_mod, "prefetched_batches", real_batches)
    rest = train(_cfg(), shards, tmp_path / "stopped", progress=False)
    assert rest["start_step"] == 4 and rest["final_step"] == 6
    _assert_same_parameters(ci_run[0], tmp_path / "stopped")


def test_sigterm_stops_after_the_step_checkpoints_it_and_the_rerun_resumes(shards, ci_run, tmp_path, monkeypatch):
    """SIGTERM (`timeout`, a scheduler) while step 5 of 6 is on its way: that step finishes, is saved,
    `Stopped` names it, the handler before the run is back, and the rerun ends where the uninterrupted
    run did."""
    import signal

    real_batches = train_mod.prefetched_batches

    def terminated_during_five(*args, **kwargs):
        for i, batch in enumerate(real_batches(*args, **kwargs)):
            if i == 4:
                os.kill(os.getpid(), signal.SIGTERM)
            yield batch

    before = signal.getsignal(signal.SIGTERM)
    monkeypatch.setattr(train_mod, "prefetched_batches", terminated_during_five)
    with pytest.raises(train_mod.Stopped, match="SIGTERM after step 5") as stopped:
        train(_cfg(), shards, tmp_path / "stopped", progress=False)
    assert stopped.value.step == 5 and stopped.value.signum == signal.SIGTERM
    assert signal.getsignal(signal.SIGTERM) is before
    assert _checkpoint_steps(tmp_path / "stopped") == [3, 5]
    monkeypatch.setattr(train_mod, "prefetched_batches", real_batches)
    rest = train(_cfg(), shards, tmp_path / "stopped", progress=False)
    assert rest["start_step"] == 5 and rest["final_step"] == 6
    _assert_same_parameters(ci_run[0], tmp_path / "stopped")


def test_another_config_in_the_same_workdir_is_refused(shards, ci_run):
    with pytest.raises(ValueError, match="another config"):
        train(_cfg(learning_rate=5e-4), shards, ci_run[0], progress=False)


def test_parameter_average_is_what_a_workdir_samples_with(shards, tmp_path):
    """After one step the average is 0.1 start + 0.9 trained (its warm-up weight at step 0), and
    `gxjax.load` of the workdir uses it, not the raw parameters."""
    import gxjax

    cfg = _cfg(steps=1)
    summary = train(cfg, shards, tmp_path / "one", progress=False)
    start = train_mod.init_state(cfg, summary["kappa"], summary["kappa"]).params
    state = load_state(tmp_path / "one", cfg)
    for s0, p1, e1 in zip(*map(_leaves, (start, state.params, state.ema_params)), strict=True):
        np.testing.assert_allclose(e1, 0.1 * s0 + 0.9 * p1, rtol=1e-5, atol=1e-7)
    assert max(float(np.abs(p - e).max()) for p, e in zip(_leaves(state.params), _leaves(state.ema_params))) > 0
    loaded = gxjax.load(tmp_path / "one").params
    for a, b in zip(_leaves(loaded["generator"]), _leaves(state.ema_params["generator"]), strict=True):
        np.testing.assert_array_equal(a, b)


def test_a_workdir_from_before_the_average_loads_resumes_and_refuses_the_average(shards, ci_run, tmp_path):
    """The layout older workdirs have on disk (no ema_decay, networks or local-view fields in
    config.json, no ema_params entry in the checkpoint) loads with its raw parameters and is
    restored by a resume with --ema-decay 0; resuming it with the average on is refused, naming the
    setting."""
    import orbax.checkpoint as ocp

    import gxjax

    source, _, _ = ci_run
    state = load_state(source, _cfg())
    old = tmp_path / "old"
    old.mkdir()
    record = json.loads((source / "config.json").read_text())
    for later in ("ema_decay", "networks"):  # fields added since such runs were recorded
        del record["train"][later]
    for later in ("disc_local_bins", "disc_local_extent", "disc_local_dim"):
        del record["train"]["model"][later]
    (old / "config.json").write_text(json.dumps(record))
    manager = ocp.CheckpointManager(old / "checkpoints", options=ocp.CheckpointManagerOptions(create=True))
    fields = {f.name: getattr(state, f.name) for f in dataclasses.fields(state) if f.name != "ema_params"}
    manager.save(6, args=ocp.args.StandardSave(fields))
    manager.wait_until_finished()
    manager.close()
    loaded = gxjax.load(old)
    assert loaded.step == 6
    for a, b in zip(_leaves(loaded.params["generator"]), _leaves(state.params["generator"]), strict=True):
        np.testing.assert_array_equal(a, b)  # the raw parameters: there is no average
    # resumed up to the step it holds: the restore of the old layout, without the ~20 s compile of a
    # train step without the average (that step differs only by skipping the average's update)
    plain = _cfg(steps=7, ema_decay=None)
    resumed = train(plain, shards, old, stop_at=6, progress=False)
    assert resumed["start_step"] == 6 and resumed["final_step"] == 6 and resumed["steps_done"] == 0
    after = load_state(old, plain)
    assert after.ema_params is None
    for a, b in zip(_leaves(gxjax.load(old).params["generator"]), _leaves(after.params["generator"]), strict=True):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="ema_decay"):
        train(_cfg(steps=8), shards, old, progress=False)


def test_decaying_learning_rate_restores_and_holds_its_horizon(shards, tmp_path):
    """--learning-rate-end: cosine from the rate to the end value at the last step; a checkpoint of
    such a run restores with its optimiser's update count (what the schedule reads); the horizon is
    the step count, so a resume with other steps is refused while a constant-rate run may extend.
    (Without a train step: its compile would cost ~20 s; the update itself is optax's.)"""
    import orbax.checkpoint as ocp

    cfg = _cfg(steps=3, learning_rate_end=1e-4)
    rate = train_mod.learning_rate(cfg)
    assert float(rate(0)) == pytest.approx(1e-3) and float(rate(3)) == pytest.approx(1e-4)
    assert float(rate(0)) > float(rate(1)) > float(rate(2)) > float(rate(3))
    assert train_mod.learning_rate(_cfg()) == _cfg().learning_rate
    with pytest.raises(ValueError, match="learning_rate_end"):
        _cfg(learning_rate_end=2e-3)  # above the starting rate

    # a workdir as a scheduled run leaves it: its config record and a checkpoint after 3 updates
    # (zeros of init_state's shapes: computing an initialisation costs ~20 s of compile)
    abstract = jax.eval_shape(lambda: train_mod.init_state(cfg, 1.0, 1.0))
    state = jax.tree_util.tree_map(lambda a: np.zeros(a.shape, a.dtype), abstract)

    @jax.jit
    def three_updates(state):
        opt_state = state.opt_state
        for _ in range(3):
            _, opt_state = train_mod.optimizer(cfg).update(state.params, opt_state, state.params)
        return opt_state

    state = dataclasses.replace(state, step=jax.numpy.int32(3), opt_state=three_updates(state))
    workdir = tmp_path / "decay"
    (workdir / "checkpoints").mkdir(parents=True)
    (workdir / "config.json").write_text(json.dumps(train_mod._config_record(cfg, [shards], 1.0, 1.0)))
    manager = ocp.CheckpointManager(workdir / "checkpoints")
    manager.save(3, args=ocp.args.StandardSave(state))
    manager.wait_until_finished()
    manager.close()
    restored, step = train_mod.restore(workdir)
    assert step == 3
    assert 3 in [int(x) for x in jax.tree_util.tree_leaves(restored.opt_state) if np.ndim(x) == 0]
    # (what train compares before it resumes; train itself would first build a state, ~20 s)
    scheduled = json.loads((workdir / "config.json").read_text())
    other_steps = train_mod._config_record(_cfg(steps=5, learning_rate_end=1e-4), [shards], 1.0, 1.0)
    assert train_mod._run_differences(scheduled, other_steps) == ["steps"]
    record = train_mod._config_record(_cfg(), [shards], 1.0, 1.0)
    longer = train_mod._config_record(_cfg(steps=60), [shards], 1.0, 1.0)
    assert train_mod._run_differences(record, longer) == []


def test_average_precision():
    assert average_precision(np.array([0.9, 0.8, 0.1]), np.array([1, 1, 0])) == 1.0
    assert average_precision(np.array([0.1, 0.8, 0.9]), np.array([1, 0, 0])) == pytest.approx(1 / 3)
    assert np.isnan(average_precision(np.array([0.5]), np.array([0])))


def test_cli_trains_and_resumes(shards, tmp_path):
    from experiments.train import main

    args = ["--data", str(shards), "--workdir", str(tmp_path / "cli"), "--preset", "ci", "--steps", "2", "--no-progress"]
    first = main(args)
    assert first["final_step"] == 2
    again = main(args)
    assert again["steps_done"] == 0 and again["start_step"] == 2
    assert json.loads((tmp_path / "cli" / "summary.json").read_text())["preset"] == "ci"


# ---- fine-tuning, gripper filter, encoding (issue 6) ---------------------------------------------
PARALLEL, REVOLUTE = "parallel_2f_0000", "revolute_2f_0000"  # the grippers of `shards`


def _only(cfg: TrainConfig, *names) -> TrainConfig:
    return dataclasses.replace(cfg, data=dataclasses.replace(cfg.data, grippers=names))


def _leaves(tree):
    return [np.asarray(x) for x in jax.tree_util.tree_leaves(tree)]


def test_init_from_starts_at_the_source_parameters(shards, ci_run, tmp_path):
    source, summary, _ = ci_run
    cfg = _only(_cfg(), REVOLUTE)
    state, rec = train_mod.init_state_from(cfg, source)
    assert int(state.step) == 0 and rec["step"] == 6 and rec["workdir"] == str(source.resolve())
    used = load_state(source, _cfg()).model_params()  # the source's average: the model it samples with
    used = {k: used[k] for k in ("generator", "discriminator")}
    for a, b in zip(_leaves(state.params), _leaves(used), strict=True):
        np.testing.assert_array_equal(a, b)  # exactly the source's parameters
    assert float(state.kappa_gen) == pytest.approx(summary["kappa"])
    # the source's momenta are not carried over: a fresh AdamW state
    assert all(float(np.abs(x).max()) == 0 for x in _leaves(state.opt_state) if x.ndim)
    # an exported model (what `gxjax.load()` ships) is a source too, with the same parameters
    from experiments import ship

    ship.main(["--workdir", str(source), "--out", str(tmp_path / "exported")])
    exported, rec = train_mod.init_state_from(cfg, tmp_path / "exported")
    assert rec["step"] == 6 and rec["kappa_gen"] == pytest.approx(summary["kappa"])
    for a, b in zip(_leaves(exported.params), _leaves(state.params), strict=True):
        np.testing.assert_array_equal(a, b)
    # a source whose generator learnt another noise schedule, or reads the gripper in another frame,
    # is refused with the flag to pass (the shapes match, so it would load and sample wrongly)
    model = cfg.model
    cosine = dataclasses.replace(model, diffusion=dataclasses.replace(model.diffusion, translation_schedule="cosine"))
    with pytest.raises(ValueError, match="translation_schedule 'scaled_linear'.*--translation-schedule scaled_linear"):
        train_mod.init_state_from(dataclasses.replace(cfg, model=cosine), tmp_path / "exported")
    flipped = dataclasses.replace(model, recentre_gripper=not model.recentre_gripper)
    with pytest.raises(ValueError, match=f"--recentre-gripper {model.recentre_gripper}"):
        train_mod.init_state_from(dataclasses.replace(cfg, model=flipped), source)

    # one fine-tune step moves each parameter by at most AdamW's first step, lr * (1 + wd * |p|),
    # from the source's: it started there (a random start is ~0.1 away)
    run = train(dataclasses.replace(cfg, steps=1), shards, tmp_path / "ft", init_from=source, progress=False)
    assert run["init_from"]["workdir"] == str(source.resolve()) and run["kappa"] == pytest.approx(summary["kappa"])
    after = load_state(tmp_path / "ft", cfg)
    lr, wd = cfg.learning_rate, cfg.weight_decay
    moved = [float(np.max(np.abs(a - b) - lr * (1 + wd * np.abs(b)))) for a, b in
             zip(_leaves(after.params), _leaves(state.params), strict=True)]
    assert max(moved) <= 1e-6
    assert max(float(np.abs(a - b).max()) for a, b in zip(_leaves(after.params), _leaves(state.params))) > 0
    record = json.loads((tmp_path / "ft" / "config.json").read_text())
    assert record["init_from"]["workdir"] == str(source.resolve()) and record["train"]["data"]["grippers"] == [REVOLUTE]

    # a rerun with another source, or from scratch into a fine-tune workdir, is refused
    with pytest.raises(ValueError, match="was started from"):
        train(dataclasses.replace(cfg, steps=1), shards, tmp_path / "ft", init_from=tmp_path, progress=False)


def test_a_run_records_its_deepest_box_and_a_fine_tune_keeps_the_deeper_of_its_sources(shards, ci_run, tmp_path):
    """The deepest box-centre depth of the training hands is the model's `max_box_depth`:
    config.json, `load` and an export carry it; a fine-tune keeps its source's when that is deeper
    than its own hands'; a source from before it leaves the fine-tune without one; a config that
    sets it is refused."""
    import gxjax
    from experiments import ship
    from experiments.label import make_grippers

    workdir, summary, _ = ci_run
    depths = sorted(float(g.descriptor[5]) for g in make_grippers(2)[:1] + [make_grippers(5)[2]])
    assert depths[0] < depths[1]
    record = json.loads((workdir / "config.json").read_text())
    assert record["max_box_depth"] == pytest.approx(depths[1]) and summary["max_box_depth"] == pytest.approx(depths[1])
    assert gxjax.load(workdir).config.max_box_depth == pytest.approx(depths[1])
    ship.main(["--workdir", str(workdir), "--out", str(tmp_path / "exported")])
    assert gxjax.load(tmp_path / "exported").config.max_box_depth == pytest.approx(depths[1])
    assert "deepest training box" in (tmp_path / "exported" / "MANIFEST.md").read_text()

    # a source that trained on deeper hands than the fine-tune's keeps its depth; a shallower one
    # gives way to the fine-tune's own hands
    model_json = tmp_path / "exported" / "model.json"
    exported = json.loads(model_json.read_text())
    for source_depth, want in ((depths[1] + 0.05, depths[1] + 0.05), (depths[0], depths[1])):
        exported["model"]["max_box_depth"] = source_depth
        model_json.write_text(json.dumps(exported))
        ft = tmp_path / f"ft_{source_depth:.3f}"
        run = train(_cfg(steps=1), shards, ft, init_from=tmp_path / "exported", progress=False)
        assert run["init_from"]["max_box_depth"] == pytest.approx(source_depth)
        assert run["max_box_depth"] == pytest.approx(want) and gxjax.load(ft).config.max_box_depth == pytest.approx(want)
    exported["model"]["max_box_depth"] = None  # an export from before it
    model_json.write_text(json.dumps(exported))
    run = train(_cfg(steps=1), shards, tmp_path / "ft_old", init_from=tmp_path / "exported", progress=False)
    assert run["max_box_depth"] is None and gxjax.load(tmp_path / "ft_old").config.max_box_depth is None
    with pytest.raises(ValueError, match="max_box_depth must be None"):
        cfg = _cfg()
        train(dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, max_box_depth=1.0)), shards,
              tmp_path / "set", progress=False)


def test_init_from_with_other_shapes_names_both_workdirs(shards, ci_run, tmp_path):
    source = ci_run[0]
    cfg = _cfg()
    cfg = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, gripper_encoding="open_box"))
    with pytest.raises(ValueError, match="other parameter shapes") as err:
        train(cfg, shards, tmp_path / "box", init_from=source, progress=False)
    assert str(source.resolve()) in str(err.value) and str((tmp_path / "box").resolve()) in str(err.value)
    with pytest.raises(FileNotFoundError):
        train_mod.init_state_from(_cfg(), tmp_path)  # not a workdir


def test_discriminator_only_run_keeps_the_generator_and_trains_a_new_discriminator(shards, ci_run, tmp_path):
    """The paper's second stage: a run that trains only a fresh discriminator (here one with the
    grasp-frame occupancy branch) next to the source's generator, which it leaves bit for bit."""
    source = ci_run[0]
    model = dataclasses.replace(TrainConfig.ci().model, disc_local_bins=4)
    cfg = _cfg(steps=3, networks=("discriminator",), model=model)
    # (stopped before the last step: the held-out evaluation would compile the sampler for this
    # config too; the shipped model, which has the view, samples in test_gxjax_sample)
    run = train(cfg, shards, tmp_path / "disc", init_from=source, init_fresh=("discriminator",), stop_at=2,
                progress=False)
    assert run["init_from"]["fresh"] == ["discriminator"] and run["final_step"] == 2
    kept = load_state(source, _cfg()).model_params()["generator"]
    after = load_state(tmp_path / "disc", cfg)
    for a, b in zip(_leaves(after.params["generator"]), _leaves(kept), strict=True):
        np.testing.assert_array_equal(a, b)
    assert "local_hidden" in after.params["discriminator"]["params"]
    lines = [json.loads(x) for x in (tmp_path / "disc" / "metrics.jsonl").read_text().splitlines()]
    logged = [x for x in lines if "loss_discriminator" in x]
    assert logged and not any("loss_generator" in x for x in logged)
    # without a source for the kept generator, with a fresh network it does not train, or with the
    # new discriminator taken from a source that has none, the run is refused
    with pytest.raises(ValueError, match="must come from init_from"):
        train(cfg, shards, tmp_path / "nosource", progress=False)
    with pytest.raises(ValueError, match="does not train"):
        train(cfg, shards, tmp_path / "x", init_from=source, init_fresh=("generator",), progress=False)
    with pytest.raises(ValueError, match="other parameter shapes"):
        train(cfg, shards, tmp_path / "y", init_from=source, progress=False)
    with pytest.raises(ValueError, match="networks"):
        _cfg(networks=("critic",))


def test_grippers_filter_keeps_only_the_named_grippers(shards):
    from gxjax._src.data import DataConfig, GraspDataset

    whole = GraspDataset(shards, "train", config=DataConfig.ci())
    for split in ("train", "test"):
        only = GraspDataset(shards, split, config=dataclasses.replace(DataConfig.ci(), grippers=(REVOLUTE,)))
        assert only.gripper_names == (REVOLUTE,) and only.num_grippers == 1
        assert {p.gripper for p in only._pairs} == {REVOLUTE} and only.num_pairs > 0
        assert only.available_grippers == (PARALLEL, REVOLUTE)
        batch = only.generator_batch(0)
        assert {only._pairs[i].gripper for i in batch["pair"]} == {REVOLUTE}
    assert 0 < GraspDataset(shards, "train", config=dataclasses.replace(DataConfig.ci(), grippers=(REVOLUTE,))).num_pairs < whole.num_pairs
    with pytest.raises(ValueError, match=r"\['nope'\] not in .*the data has \['parallel_2f_0000', 'revolute_2f_0000'\]"):
        GraspDataset(shards, "train", config=dataclasses.replace(DataConfig.ci(), grippers=("nope",)))
    with pytest.raises(ValueError, match="empty"):
        DataConfig(grippers=())


def test_cli_encoding_grippers_and_init_from(shards, ci_run, tmp_path):
    import tyro

    from experiments.train import Args, config_of, main

    base = ["--data", str(shards), "--preset", "ci", "--stop-at", "0", "--no-progress"]
    # (the config alone for another encoding: its networks would cost a compile of their own)
    box = config_of(tyro.cli(Args, args=[*base, "--workdir", "x", "--encoding", "open_box", "--grippers", REVOLUTE]))
    assert box.model.gripper_encoding == "open_box" and box.data.grippers == (REVOLUTE,)
    assert dataclasses.replace(box.model, gripper_encoding="swept_volume") == TrainConfig.ci().model
    cosine = config_of(tyro.cli(Args, args=[*base, "--workdir", "x", "--translation-schedule", "cosine"]))
    assert cosine.model.diffusion.translation_schedule == "cosine"
    assert cosine.model.diffusion.num_steps == TrainConfig.ci().model.diffusion.num_steps
    slow = config_of(tyro.cli(Args, args=[*base, "--workdir", "x", "--learning-rate", "1e-5"]))
    assert slow.learning_rate == 1e-5 and dataclasses.replace(slow, learning_rate=TrainConfig.ci().learning_rate) \
        == TrainConfig.ci()
    decay = config_of(tyro.cli(Args, args=[*base, "--workdir", "x", "--learning-rate-end", "1e-5"]))
    assert decay.learning_rate_end == 1e-5 and decay.learning_rate == TrainConfig.ci().learning_rate
    only = main([*base, "--workdir", str(tmp_path / "only"), "--grippers", REVOLUTE])
    record = json.loads((tmp_path / "only" / "config.json").read_text())
    assert record["train"]["data"]["grippers"] == [REVOLUTE] and only["init_from"] is None
    ft = main([*base, "--workdir", str(tmp_path / "ft"), "--init-from", str(ci_run[0])])
    assert ft["init_from"]["workdir"] == str(ci_run[0].resolve())
    assert json.loads((tmp_path / "ft" / "config.json").read_text())["init_from"]["step"] == 6
    with pytest.raises(SystemExit):
        main([*base, "--workdir", str(tmp_path / "bad"), "--encoding", "nope"])


def test_two_processes_train_one_run_that_resumes_on_one(shards, ci_run, tmp_path, free_port):
    """A real two-process jax.distributed run on this host (gloo collectives on CPU), each process
    with two fake devices (so it splits its own batch too), started from another run (each process
    restores the source on its own device, which once failed on values spanning both processes):
    one workdir, all four devices in the mesh, a checkpoint that a single process on one device
    resumes. (One run for both kinds of sharding: each costs a train-step compile of its own, ~20 s
    of XLA CPU; starting from a source also skips the processes' network init compile.)"""
    workdir = tmp_path / "two_procs"
    cmd = [sys.executable, "-m", "experiments.train", "--preset", "ci", "--data", str(shards), "--workdir",
           str(workdir), "--steps", "3", "--stop-at", "2", "--no-progress", "--distributed", "--coordinator", f"localhost:{free_port}",
           "--num-processes", "2", "--init-from", str(ci_run[0])]
    env = dict(os.environ, JAX_PLATFORMS="cpu", XLA_FLAGS=os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2")
    procs = [subprocess.Popen(cmd + ["--process-id", str(i)], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for i in range(2)]
    results = [p.communicate(timeout=600) for p in procs]
    for p, (_, err) in zip(procs, results):
        assert p.returncode == 0, err[-3000:]
    summary = json.loads((workdir / "summary.json").read_text())
    assert summary["devices"] == 4 and summary["final_step"] == 2
    assert summary["init_from"]["workdir"] == str(ci_run[0].resolve()) and summary["init_from"]["step"] == 6
    assert np.isfinite(summary["last_metrics"]["loss_generator"])
    resumed = train(_cfg(steps=3), shards, workdir, progress=False)
    assert resumed["start_step"] == 2 and resumed["final_step"] == 3 and resumed["devices"] == 1


def test_cli_distributed_flags_are_checked(shards, tmp_path):
    from experiments.train import main

    base = ["--data", str(shards), "--workdir", str(tmp_path / "w"), "--preset", "ci", "--no-progress"]
    with pytest.raises(SystemExit, match="need --distributed"):
        main(base + ["--coordinator", "localhost:1234"])
    with pytest.raises(SystemExit, match="go together"):
        main(base + ["--distributed", "--coordinator", "localhost:1234"])
    assert not (tmp_path / "w").exists()


def test_importing_the_packages_leaves_jax_uninitialised():
    """jax.distributed.initialize() must come before the XLA backend starts; a module-level jnp
    constant once started it at import and broke `experiments.train --distributed`."""
    code = ("import experiments.train, experiments.label, gxjax, mjx_label, procgrip\n"
            "import gxjax._src.train, gxjax._src.sample, mjx_label._src.run, mjx_label._src.mjx_backend\n"
            "from jax._src import xla_bridge\n"
            "assert not xla_bridge.backends_are_initialized()\n")
    out = subprocess.run([sys.executable, "-c", code], env=dict(os.environ, JAX_PLATFORMS="cpu"),
                         capture_output=True, text=True, timeout=300, check=False)
    assert out.returncode == 0, out.stderr[-3000:]


def test_cli_flags_reach_the_config():
    import tyro

    from experiments.train import Args, config_of

    def parsed(*flags):
        return config_of(tyro.cli(Args, args=["--data", "d", "--workdir", "w", "--preset", "small", *flags]))

    assert parsed().ema_decay == TrainConfig.small().ema_decay == 0.999
    off = parsed("--ema-decay", "0", "--keep", "7", "--checkpoint-every", "500")
    assert off.ema_decay is None and off.max_to_keep == 7 and off.checkpoint_every == 500
    assert parsed("--ema-decay", "0.99").ema_decay == 0.99
    with pytest.raises(ValueError, match="ema_decay"):
        parsed("--ema-decay", "1.5")
