"""Training the generator and the discriminator from labeller shards, resumable, data-parallel.

One run = one workdir:
  config.json        the resolved `TrainConfig`, the data folders and both kappas (written once;
                     a rerun with another config in the same workdir is refused)
  checkpoints/       orbax `CheckpointManager` (the `TrainState`: step, parameters, optimiser state)
  metrics.jsonl      one JSON object per logged step (losses, discriminator metrics, steps/s) and per
                     evaluation (held-out AP, errors of generated grasps to the nearest positive)
  tb/                the same scalars for TensorBoard (tensorboardX)

Both networks train together, one step each per iteration, on their own batches (the generator on
positives, the discriminator on the dataset mix of `DataConfig.discriminator_mix`): one AdamW over
the two parameter trees is the same as two, because AdamW acts per parameter and each loss reaches
only its own network. kappa (the translation scale) comes from the train split of the data
(`GraspDataset.kappa`) and is stored in the state, so a checkpoint is a complete model.

Resume: the batch of step k is a pure function of (data, config, seed, k) (`GraspDataset`), and the
step's PRNG key is `fold_in(key(seed), k)`, so a run killed after its checkpoint at step k and
restarted with the same command continues exactly as an uninterrupted run (tested: equal
parameters). Metrics lines after the restored step, left by the killed run, are dropped.

Data parallelism: a 1-d mesh over all devices with axis "data"; parameters and optimiser state are
replicated, each batch is sharded along its objects axis (B must divide by the local device count).
Every process reads its own slice of the pairs (`process_index`), and its local batch becomes its
part of the global batch (`jax.make_array_from_process_local_data`); several hosts need
`jax.distributed.initialize()` first (`experiments.train --distributed`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path

import flax
import jax
import jax.numpy as jnp
import numpy as np
import optax

from gxjax._src import models
from gxjax._src.data import DataConfig, GraspDataset
from gxjax._src.metrics import nearest_errors

# keys of the loader's batches that the losses read (the rest are for mapping back and logging)
_GEN_KEYS = ("points", "grasps", "descriptor", "family")
_DISC_KEYS = _GEN_KEYS + ("labels",)


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """A training run. Presets: `ci` (seconds on a CPU), `small` (minutes on one GPU), `full` (paper).

    Attributes:
      model, data: the networks and the batches (`ModelConfig`, `DataConfig`).
      steps: total training steps (one generator and one discriminator update each).
      learning_rate, weight_decay: AdamW (GraspGen-X's defaults: 5e-5, 0.05; no schedule).
      grad_clip: global-norm clip of the gradients (None: off; the official recipe has none).
      seed: parameters, data order and noise.
      log_every, checkpoint_every, eval_every: in steps (eval_every 0: only at the end).
      eval_objects: held-out (test split) pairs per evaluation; eval_grasps: generated per pair.
      max_to_keep: checkpoints kept.
    """

    model: models.ModelConfig = dataclasses.field(default_factory=models.ModelConfig.full)
    data: DataConfig = dataclasses.field(default_factory=DataConfig.full)
    steps: int = 780_000
    learning_rate: float = 5e-5
    weight_decay: float = 0.05
    grad_clip: float | None = None
    seed: int = 0
    log_every: int = 100
    checkpoint_every: int = 5000
    eval_every: int = 20_000
    eval_objects: int = 16
    eval_grasps: int = 200
    max_to_keep: int = 3

    def __post_init__(self):
        for name in ("steps", "log_every", "checkpoint_every", "eval_objects", "eval_grasps", "max_to_keep"):
            if getattr(self, name) < 1:
                raise ValueError(f"TrainConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.eval_every < 0 or not self.learning_rate > 0:
            raise ValueError("TrainConfig.eval_every must be >= 0 and learning_rate > 0")

    @classmethod
    def ci(cls) -> TrainConfig:
        """Tiny networks and batches, 6 steps: a CPU test of the whole loop."""
        return cls(model=models.ModelConfig.ci(), data=DataConfig.ci(), steps=6, learning_rate=1e-3,
                   log_every=2, checkpoint_every=3, eval_every=0, eval_objects=2, eval_grasps=8)

    @classmethod
    def small(cls) -> TrainConfig:
        """Half-width networks, `DataConfig.small` batches, 20k steps: a useful model on one GPU."""
        return cls(model=models.ModelConfig.small(), data=DataConfig.small(), steps=20_000, learning_rate=2e-4,
                   log_every=50, checkpoint_every=2000, eval_every=5000, eval_objects=16, eval_grasps=100)

    @classmethod
    def full(cls) -> TrainConfig:
        """The paper's networks and per-GPU batch (780k generator steps)."""
        return cls()

    @classmethod
    def preset(cls, name: str) -> TrainConfig:
        if name not in ("ci", "small", "full"):
            raise ValueError(f"unknown preset {name!r}; use ci, small or full")
        return getattr(cls, name)()


@flax.struct.dataclass
class TrainState:
    """step () int32; params {"generator", "discriminator"}; opt_state; kappa_gen, kappa_disc () float32."""

    step: jax.Array
    params: dict
    opt_state: optax.OptState
    kappa_gen: jax.Array
    kappa_disc: jax.Array

    def model_params(self) -> dict:
        """The parameters in `models`' layout (with both kappas), for `generate` and `score`."""
        return {**self.params, "kappa_gen": self.kappa_gen, "kappa_disc": self.kappa_disc}


def _decayed(params):
    """Weight decay on kernels only, not on biases or norm scales (as the official trainer does)."""
    return jax.tree_util.tree_map(lambda x: jnp.ndim(x) > 1, params)


def optimizer(cfg: TrainConfig) -> optax.GradientTransformation:
    adamw = optax.adamw(cfg.learning_rate, weight_decay=cfg.weight_decay, mask=_decayed)
    return optax.chain(optax.clip_by_global_norm(cfg.grad_clip), adamw) if cfg.grad_clip else adamw


def init_state(cfg: TrainConfig, kappa_gen: float, kappa_disc: float) -> TrainState:
    full = models.init_params(cfg.model, jax.random.key(cfg.seed), kappa_gen, kappa_disc)
    params = {"generator": full["generator"], "discriminator": full["discriminator"]}
    return TrainState(
        step=jnp.int32(0),
        params=params,
        opt_state=optimizer(cfg).init(params),
        kappa_gen=full["kappa_gen"],
        kappa_disc=full["kappa_disc"],
    )


_traces = 0


def trace_count() -> int:
    """How often `train_step` was traced in this process (tests: no retrace after the first step)."""
    return _traces


def train_step(cfg: TrainConfig, state: TrainState, gen_batch: dict, disc_batch: dict):
    """One update of both networks. Returns (new state, metrics dict of scalars). Jit with cfg static."""
    global _traces
    _traces += 1
    key = jax.random.fold_in(jax.random.key(cfg.seed), state.step)

    def loss_fn(params):
        full = {**params, "kappa_gen": state.kappa_gen, "kappa_disc": state.kappa_disc}
        gen, gen_parts = models.generator_loss(full, cfg.model, gen_batch, key)
        disc, disc_metrics = models.discriminator_loss(full, cfg.model, disc_batch)
        metrics = {"loss_generator": gen, "loss_translation": gen_parts["translation"],
                   "loss_rotation": gen_parts["rotation"], "loss_discriminator": disc,
                   **{f"disc_{k}": v for k, v in disc_metrics.items()}}
        return gen + disc, metrics

    grads, metrics = jax.grad(loss_fn, has_aux=True)(state.params)
    updates, opt_state = optimizer(cfg).update(grads, state.opt_state, state.params)
    params = optax.apply_updates(state.params, updates)
    metrics["grad_norm"] = optax.tree.norm(grads)
    return state.replace(step=state.step + 1, params=params, opt_state=opt_state), metrics


# ---- evaluation ----------------------------------------------------------------------------------
def average_precision(scores: np.ndarray, labels: np.ndarray) -> float:
    """Average precision of ranking by `scores` (labels 0/1): the mean precision at each positive."""
    order = np.argsort(-np.asarray(scores, np.float64), kind="stable")
    hits = np.asarray(labels, bool)[order]
    if not hits.any():
        return float("nan")
    precision = np.cumsum(hits) / np.arange(1, len(hits) + 1)
    return float(precision[hits].mean())


def evaluate(cfg: TrainConfig, state: TrainState, test: GraspDataset, step: int, generate_fn, score_fn) -> dict:
    """Held-out metrics: discriminator AP on a test discriminator batch, and the errors of generated
    grasps to the nearest positive on test pairs (batch frame: both come from the same batch)."""
    params = state.model_params()
    disc = test.discriminator_batch(step)
    logits = np.asarray(score_fn(params, disc["points"], disc["descriptor"], disc["family"], disc["grasps"]))
    out = {"eval_disc_ap": average_precision(logits.ravel(), disc["labels"].ravel())}
    trans, rot = [], []
    gen = test.generator_batch(step)
    key = jax.random.fold_in(jax.random.key(cfg.seed + 1), step)
    grasps = np.asarray(generate_fn(params, gen["points"], gen["descriptor"], gen["family"], key))
    for b in range(len(grasps)):
        t, r = nearest_errors(grasps[b], gen["grasps"][b], symmetric=int(gen["family"][b]) < 2)
        trans.append(t)
        rot.append(r)
    out["eval_translation_error"] = float(np.median(np.concatenate(trans)))
    out["eval_rotation_error"] = float(np.median(np.concatenate(rot)))
    return out


# ---- the run -------------------------------------------------------------------------------------
def _config_record(cfg: TrainConfig, data_dirs, kappa_gen: float, kappa_disc: float) -> dict:
    return {
        "train": json.loads(json.dumps(dataclasses.asdict(cfg), default=str)),
        "data_dirs": [str(Path(d).resolve()) for d in data_dirs],
        "kappa_gen": kappa_gen,
        "kappa_disc": kappa_disc,
        "versions": {"jax": jax.__version__, "flax": flax.__version__, "optax": optax.__version__},
    }


def _same_run(saved: dict, now: dict) -> bool:
    keys = ("train", "data_dirs")
    strip = {**now["train"], "steps": None}
    return {**saved["train"], "steps": None} == strip and all(saved[k] == now[k] for k in keys[1:])


def _device_batch(batch: dict, keys, sharding) -> dict:
    return {k: jax.make_array_from_process_local_data(sharding, np.asarray(batch[k])) for k in keys}


def train(
    cfg: TrainConfig,
    data_dirs,
    workdir,
    *,
    onpolicy_dirs=(),
    stop_at: int | None = None,
    progress: bool = True,
) -> dict:
    """Train (or resume) in `workdir` until `cfg.steps` (or `stop_at`, e.g. a job's time slice).

    Returns a summary: steps done in this call, final step, compile and run seconds, steps/s, the
    last metrics. Raises ValueError when the data has no positives or the workdir holds another run.
    """
    import orbax.checkpoint as ocp
    from tqdm import tqdm

    data_dirs = [data_dirs] if isinstance(data_dirs, (str, Path)) else list(data_dirs)
    workdir = Path(workdir).resolve()
    workdir.mkdir(parents=True, exist_ok=True)
    pid, nproc = jax.process_index(), jax.process_count()
    train_data = GraspDataset(data_dirs, "train", pid, nproc, config=cfg.data, seed=cfg.seed,
                              onpolicy_dirs=onpolicy_dirs)
    if not math.isfinite(train_data.kappa) or train_data.num_positives == 0:
        raise ValueError(f"the train split of {data_dirs} has no pair with two distinct positive grasps: "
                         "label more grasps or objects")
    kappa = float(train_data.kappa)
    test_config = dataclasses.replace(cfg.data, objects_per_batch=cfg.eval_objects, partial_fraction=0.0,
                                      grasps_per_object=cfg.eval_grasps, rotation_augmentation=False)
    test_data = GraspDataset(data_dirs, "test", pid, nproc, config=test_config, seed=cfg.seed)
    has_test = test_data.num_positives > 0 and len(test_data.pairs) > 0

    record = _config_record(cfg, data_dirs, kappa, kappa)
    config_path = workdir / "config.json"
    if config_path.exists():
        saved = json.loads(config_path.read_text())
        if not _same_run(saved, record):
            raise ValueError(f"{workdir} holds a run with another config or data; use a new --workdir")
    elif pid == 0:
        config_path.write_text(json.dumps(record, indent=1) + "\n")

    # a plain (auto-sharded) mesh: XLA propagates the batch sharding through the networks
    mesh = jax.sharding.Mesh(np.asarray(jax.devices()), ("data",))
    replicated = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())
    sharded = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("data"))
    if cfg.data.objects_per_batch % jax.local_device_count():
        raise ValueError(f"objects_per_batch {cfg.data.objects_per_batch} must divide by the "
                         f"{jax.local_device_count()} local devices")

    state = jax.device_put(init_state(cfg, kappa, kappa), replicated)
    manager = ocp.CheckpointManager(
        workdir / "checkpoints",
        options=ocp.CheckpointManagerOptions(max_to_keep=cfg.max_to_keep, create=True),
    )
    start_step = 0
    latest = manager.latest_step()
    if latest is not None:
        abstract = jax.tree_util.tree_map(ocp.utils.to_shape_dtype_struct, state)
        state = manager.restore(latest, args=ocp.args.StandardRestore(abstract))
        start_step = int(state.step)
    end = min(cfg.steps, stop_at) if stop_at is not None else cfg.steps

    metrics_path = workdir / "metrics.jsonl"
    if pid == 0 and metrics_path.exists():  # drop what a killed run logged after its last checkpoint
        keep = [ln for ln in metrics_path.read_text().splitlines() if ln and json.loads(ln)["step"] <= start_step]
        metrics_path.write_text("".join(k + "\n" for k in keep))
    writer = None
    if pid == 0:
        try:
            from tensorboardX import SummaryWriter

            writer = SummaryWriter(str(workdir / "tb"))
        except ImportError:  # TensorBoard files are a convenience; metrics.jsonl is the record
            writer = None

    step_fn = None
    generate_fn = jax.jit(lambda p, pts, d, f, k: models.generate(p, cfg.model, pts, d, f, k, cfg.eval_grasps))
    score_fn = jax.jit(lambda p, pts, d, f, g: models.score(p, cfg.model, pts, d, f, g))

    def log(entry: dict) -> None:
        if pid != 0:
            return
        with metrics_path.open("a") as f:
            f.write(json.dumps(entry) + "\n")
        if writer is not None:
            for k, v in entry.items():
                if k != "step" and isinstance(v, (int, float)) and math.isfinite(v):
                    writer.add_scalar(k, v, entry["step"])

    compile_seconds = eval_seconds = 0.0
    last: dict = {}
    run_start = time.perf_counter()
    window_start, window_steps = time.perf_counter(), 0
    with tqdm(total=max(0, end - start_step), disable=not progress or pid != 0, unit="step", desc="training",
              dynamic_ncols=True) as bar:
        for step in range(start_step, end):
            gen = _device_batch(train_data.generator_batch(step), _GEN_KEYS, sharded)
            disc = _device_batch(train_data.discriminator_batch(step), _DISC_KEYS, sharded)
            if step_fn is None:  # compiled ahead of time, so its cost is reported apart
                t0 = time.perf_counter()
                step_fn = jax.jit(train_step, static_argnums=0, donate_argnums=1).lower(cfg, state, gen, disc).compile()
                compile_seconds = time.perf_counter() - t0
                window_start = time.perf_counter()
            state, metrics = step_fn(state, gen, disc)
            window_steps += 1
            done = step + 1
            if done % cfg.log_every == 0 or done == end:
                metrics = {k: float(v) for k, v in jax.device_get(metrics).items()}
                if not all(math.isfinite(v) for v in metrics.values()):
                    raise FloatingPointError(f"non-finite metrics at step {done}: {metrics}")
                elapsed = time.perf_counter() - window_start
                last = {"step": done, **metrics, "steps_per_second": window_steps / max(elapsed, 1e-9)}
                log(last)
                bar.set_postfix(loss_g=f"{metrics['loss_generator']:.3f}", loss_d=f"{metrics['loss_discriminator']:.3f}")
                window_start, window_steps = time.perf_counter(), 0
            if has_test and ((cfg.eval_every and done % cfg.eval_every == 0) or done == cfg.steps):
                t0 = time.perf_counter()
                log({"step": done, **evaluate(cfg, state, test_data, done, generate_fn, score_fn)})
                eval_seconds += time.perf_counter() - t0
            if done % cfg.checkpoint_every == 0 or done == end:
                manager.save(done, args=ocp.args.StandardSave(state), force=done == end)
            bar.update(1)
    manager.wait_until_finished()
    manager.close()
    if writer is not None:
        writer.close()
    run_seconds = time.perf_counter() - run_start - compile_seconds - eval_seconds
    steps_done = max(0, end - start_step)
    return {
        "start_step": start_step,
        "final_step": max(end, start_step),
        "steps_done": steps_done,
        "compile_seconds": compile_seconds,
        "run_seconds": run_seconds,
        "eval_seconds": eval_seconds,
        "steps_per_second": steps_done / run_seconds if steps_done and run_seconds > 0 else 0.0,
        "kappa": kappa,
        "train_pairs": train_data.num_pairs,
        "test_pairs": test_data.num_pairs,
        "devices": jax.device_count(),
        "device": str(jax.devices()[0].device_kind),
        "last_metrics": last,
    }


def load_state(workdir, cfg: TrainConfig, step: int | None = None) -> TrainState:
    """The `TrainState` of a workdir's latest (or given) checkpoint; `cfg` is the run's `TrainConfig`
    (config.json records it; the network shapes must match)."""
    import orbax.checkpoint as ocp

    workdir = Path(workdir).resolve()
    record = json.loads((workdir / "config.json").read_text())
    state = init_state(cfg, record["kappa_gen"], record["kappa_disc"])
    manager = ocp.CheckpointManager(workdir / "checkpoints")
    step = manager.latest_step() if step is None else step
    if step is None:
        raise ValueError(f"{workdir} has no checkpoint")
    abstract = jax.tree_util.tree_map(ocp.utils.to_shape_dtype_struct, state)
    state = manager.restore(step, args=ocp.args.StandardRestore(abstract))
    manager.close()
    return state
