"""Training the generator and the discriminator from labeller shards, resumable, data-parallel.

One run = one workdir:
  config.json        the resolved `TrainConfig`, the label and on-generator data folders, both
                     kappas and `init_from` (written once; a rerun with another config or other
                     data in the same workdir is refused)
  checkpoints/       orbax `CheckpointManager` (the `TrainState`: step, parameters, optimiser state)
  metrics.jsonl      one JSON object per logged step (losses, discriminator metrics, steps/s) and per
                     evaluation (`evaluate`: held-out AP, errors of generated grasps to the nearest
                     positive, recall at 1 cm; at step 0 too when eval_every > 0)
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

Fine-tuning (`train(..., init_from=SOURCE)`): step 0 starts from the generator and discriminator
parameters of SOURCE's latest checkpoint (or `init_from_step`'s: the one validation chose; another
training workdir) instead of random ones, with a
fresh optimiser state. The run keeps SOURCE's kappas, not those of its own data: the networks learnt
their weights on points and translations scaled by SOURCE's kappa, and another scale would shift
every input they see (a fine-tune on a smaller gripper's data would otherwise start far from where
the source model works). Parameter shapes must match (same widths and gripper encoding); settings
that do not change shapes (diffusion steps, hard mining) may differ. config.json records the source
workdir and step; once the fine-tune run has a checkpoint, a rerun resumes from it and never reads
the source again (a rerun before its first checkpoint re-initialises from the recorded source step).
`DataConfig.grippers` restricts both splits to some grippers (fine-tuning on one, ablations).

Deepest box (`models.ModelConfig.max_box_depth`): config.json also records the largest open-box
centre depth (z) of the run's training hands, or its `init_from` source's when that is larger,
and the run's model (`load`, `experiments.ship`) carries it, so a deeper hand is presented to the
networks as one at that depth. Training never moves a hand (no training hand lies deeper, by
construction), so `train_step` compiles without it; `TrainConfig.model.max_box_depth` must stay
None. Runs recorded before it have none and behave as trained.

Training one network (`TrainConfig.networks`): the paper trains the generator and the
discriminator as two runs (780k and 300k steps). A run with `networks=("discriminator",)` keeps the
generator of its `init_from` source untouched (its optimiser leaves it at zero update, no
generator batch is built, its loss is not computed) and trains only the discriminator; with
`init_fresh=("discriminator",)` that discriminator starts from fresh parameters, so it can have
another architecture than the source's (e.g. `ModelConfig.disc_local_bins`). A network a run does
not train must come from a source, with the source's shapes.

Parameter averaging (`TrainConfig.ema_decay`): the state also carries an exponential moving
average of both networks' parameters, updated after every step; the held-out evaluation, `load`,
`experiments.ship` and every command that samples a workdir use the average (`model_params`).
Why: the same run two thousand steps apart scored 0.103 and 0.092 zero-shot mAUC on CPU (ninth
session), a checkpoint-to-checkpoint spread as large as the margins being measured; an average over
the last ~1/(1 - decay) steps is the usual cure for diffusion models (the raw parameters go on
training, the average is what is used). The official recipe has none; `full` keeps the official
defaults apart from this and the box frame (`models.ModelConfig.recentre_gripper`). The average
warms up as min(decay, (1 + step) / (10 + step)), so a short run's average is not dominated by
its initialisation.

Data parallelism: a 1-d mesh over all devices with axis "data"; parameters and optimiser state are
replicated, each batch is sharded along its objects axis (B must divide by the local device count).
Every process reads its own slice of the pairs (`process_index`), and its local batch becomes its
part of the global batch (`jax.make_array_from_process_local_data`); several hosts need
`jax.distributed.initialize()` first (`experiments.train --distributed`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import signal
import sys
import threading
import time
from pathlib import Path

import flax
import jax
import jax.numpy as jnp
import numpy as np
import optax

from gxjax._src import models
from gxjax._src.data import DataConfig, GraspDataset, _as_dirs, prefetched_batches
from gxjax._src.metrics import nearest_errors, recall

# keys of the loader's batches that the losses read (the rest are for mapping back and logging)
NETWORKS = ("generator", "discriminator")
_GEN_KEYS = ("points", "grasps", "descriptor", "family")
_DISC_KEYS = _GEN_KEYS + ("labels",)


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """A training run. Presets: `ci` (seconds on a CPU), `small` (minutes on one GPU), `full` (paper).

    Attributes:
      model, data: the networks and the batches (`ModelConfig`, `DataConfig`).
      steps: total training steps (one generator and one discriminator update each).
      learning_rate, weight_decay: AdamW (GraspGen-X's defaults: 5e-5, 0.05; no schedule).
      learning_rate_end: None (GraspGen-X's constant rate) or the rate a cosine decay from
        `learning_rate` reaches at `steps` (counted by the optimiser from the run's own step 0, so a
        fine-tune from another run decays over its own steps), so the run ends with small updates.
        Measured once (BUILD_NOTES.md, nineteenth session): a 3,000-step generator fine-tune from
        1e-4 to 1e-6 scored as the constant-rate one did on validation (0.172 against 0.170, three
        draws each). The horizon is `steps`, so such a run resumes only with the same `steps`.
      grad_clip: global-norm clip of the gradients (None: off; the official recipe has none).
      seed: parameters, data order and noise.
      log_every, checkpoint_every, eval_every: in steps (eval_every 0: only at the end; > 0: also at
        step 0 of a fresh run, the start of the curve).
      eval_objects: held-out (test split) pairs per evaluation; eval_grasps: generated per pair.
      max_to_keep: checkpoints kept.
      ema_decay: decay of the parameter average (module docstring); None: no average (runs before
        the tenth session, and configs that want the raw parameters).
      networks: the networks this run trains (module docstring, "Training one network"); the
        others keep the parameters `init_from` gave them.
    """

    model: models.ModelConfig = dataclasses.field(default_factory=models.ModelConfig.full)
    data: DataConfig = dataclasses.field(default_factory=DataConfig.full)
    steps: int = 780_000
    learning_rate: float = 5e-5
    learning_rate_end: float | None = None
    weight_decay: float = 0.05
    grad_clip: float | None = None
    seed: int = 0
    log_every: int = 100
    checkpoint_every: int = 5000
    eval_every: int = 20_000
    eval_objects: int = 16
    eval_grasps: int = 200
    max_to_keep: int = 3
    ema_decay: float | None = None
    networks: tuple[str, ...] = NETWORKS

    def __post_init__(self):
        for name in ("steps", "log_every", "checkpoint_every", "eval_objects", "eval_grasps", "max_to_keep"):
            if getattr(self, name) < 1:
                raise ValueError(f"TrainConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.eval_every < 0 or not self.learning_rate > 0:
            raise ValueError("TrainConfig.eval_every must be >= 0 and learning_rate > 0")
        if self.learning_rate_end is not None and not 0.0 <= self.learning_rate_end <= self.learning_rate:
            raise ValueError(f"TrainConfig.learning_rate_end must be in [0, learning_rate {self.learning_rate}] "
                             f"or None, got {self.learning_rate_end}")
        if self.ema_decay is not None and not 0.0 < self.ema_decay < 1.0:
            raise ValueError(f"TrainConfig.ema_decay must be in (0, 1) or None, got {self.ema_decay}")
        if not self.networks or any(n not in NETWORKS for n in self.networks) or len(set(self.networks)) < len(
                self.networks):
            raise ValueError(f"TrainConfig.networks must be distinct names out of {NETWORKS}, got {self.networks}")

    @classmethod
    def ci(cls) -> TrainConfig:
        """Tiny networks and batches, 6 steps: a CPU test of the whole loop."""
        return cls(model=models.ModelConfig.ci(), data=DataConfig.ci(), steps=6, learning_rate=1e-3,
                   log_every=2, checkpoint_every=3, eval_every=0, eval_objects=2, eval_grasps=8, ema_decay=0.99)

    @classmethod
    def small(cls) -> TrainConfig:
        """Half-width networks, `DataConfig.small` batches, 20k steps: a useful model on one GPU."""
        return cls(model=models.ModelConfig.small(), data=DataConfig.small(), steps=20_000, learning_rate=2e-4,
                   log_every=50, checkpoint_every=2000, eval_every=5000, eval_objects=16, eval_grasps=100,
                   ema_decay=0.999)

    @classmethod
    def full(cls) -> TrainConfig:
        """The paper's networks and per-GPU batch (780k generator steps), with a parameter average."""
        return cls(ema_decay=0.9999)

    @classmethod
    def preset(cls, name: str) -> TrainConfig:
        if name not in ("ci", "small", "full"):
            raise ValueError(f"unknown preset {name!r}; use ci, small or full")
        return getattr(cls, name)()


@flax.struct.dataclass
class TrainState:
    """step () int32; params {"generator", "discriminator"}; opt_state; kappa_gen, kappa_disc () float32;
    ema_params: the average of `params` (same tree), or None when the run keeps none."""

    step: jax.Array
    params: dict
    opt_state: optax.OptState
    kappa_gen: jax.Array
    kappa_disc: jax.Array
    ema_params: dict | None = None

    def model_params(self, average: bool = True) -> dict:
        """The parameters in `models`' layout (with both kappas), for `generate` and `score`: the
        average when the run keeps one (unless `average` is False), else the trained ones."""
        params = self.ema_params if average and self.ema_params is not None else self.params
        return {**params, "kappa_gen": self.kappa_gen, "kappa_disc": self.kappa_disc}


def _shapes(tree) -> dict:
    return {jax.tree_util.keystr(path): tuple(np.shape(x)) for path, x in jax.tree_util.tree_leaves_with_path(tree)}


def init_state_from(cfg: TrainConfig, source, step: int | None = None,
                    fresh: tuple[str, ...] = ()) -> tuple[TrainState, dict]:
    """A step-0 `TrainState` holding the generator and discriminator parameters of `source`'s latest
    (or given) checkpoint (its parameter average when it keeps one: the model it samples with),
    SOURCE's kappas and a fresh optimiser state for `cfg` (module docstring). The networks named in
    `fresh` get `init_state`'s fresh parameters instead (their shapes may differ from the source's).

    Returns (state, record): record {"workdir": resolved source, "step": its checkpoint step,
    "kappa_gen", "kappa_disc"} (and "fresh" when not empty). `source` may be an exported model
    folder (`gxjax.load` reads both). Raises FileNotFoundError when `source` is neither a workdir
    with a checkpoint nor an exported model, ValueError (naming both networks' differing parameters) when
    the shapes of a network taken from it differ from `cfg.model`'s.
    """
    from gxjax._src.sample import load  # rebuilds the source's own ModelConfig from its config.json

    source = Path(source).resolve()
    model = load(source, step)
    _check_same_frames_and_schedule(source, model.config, cfg.model)
    kappa_gen, kappa_disc = float(model.params["kappa_gen"]), float(model.params["kappa_disc"])
    new = init_state(cfg, kappa_gen, kappa_disc).params if fresh else None
    params = {n: new[n] if n in fresh else model.params[n] for n in NETWORKS}
    # the run's parameter shapes: the fresh parameters already have them
    want = new if fresh else jax.eval_shape(lambda: init_state(cfg, kappa_gen, kappa_disc)).params
    have, need = _shapes(params), _shapes(want)
    if have != need:
        diff = sorted(k for k in have.keys() | need.keys() if have.get(k) != need.get(k))
        shown = "; ".join(f"{k}: source {have.get(k)} vs run {need.get(k)}" for k in diff[:6])
        raise ValueError(f"init_from {source} (encoding {model.config.gripper_encoding!r}) has other parameter "
                         f"shapes than this run's model (encoding {cfg.model.gripper_encoding!r}): {shown}"
                         f"{' ...' if len(diff) > 6 else ''}. Use the source's --preset and --encoding")
    # host arrays: `train` puts the state on the mesh, and under jax.distributed a copy from the
    # device the source was restored on to the whole mesh counts as a cross-host transfer
    params = jax.tree_util.tree_map(lambda x: np.asarray(x, np.float32), params)
    state = TrainState(step=jnp.int32(0), params=params, opt_state=optimizer(cfg).init(params),
                       kappa_gen=jnp.float32(kappa_gen), kappa_disc=jnp.float32(kappa_disc),
                       ema_params=_fresh_average(cfg, params))
    record = {"workdir": str(source), "step": model.step, "kappa_gen": kappa_gen, "kappa_disc": kappa_disc}
    if model.config.max_box_depth is not None:
        record["max_box_depth"] = model.config.max_box_depth
    return state, {**record, "fresh": list(fresh)} if fresh else record


def _check_same_frames_and_schedule(source: Path, have: models.ModelConfig, want: models.ModelConfig) -> None:
    """ValueError naming the flag when `source`'s noise schedule or gripper frame differs from the
    run's: the parameters would load (same shapes), and a generator kept from the source would then
    sample with a schedule it never learnt (the shipped model's cosine one under the preset's
    scaled_linear gave 0.05 validation mAUC instead of 0.185, seventeenth session)."""
    # shape-free settings the source's parameters were trained under: (name, flag, source's, run's)
    settings = (("translation_schedule", "--translation-schedule", have.diffusion.translation_schedule,
                 want.diffusion.translation_schedule),
                ("recentre_gripper", "--recentre-gripper", have.recentre_gripper, want.recentre_gripper))
    differ = [f"{name} {a!r} (this run: {b!r}; pass {flag} {a})" for name, flag, a, b in settings if a != b]
    if differ:
        raise ValueError(f"init_from {source} was trained with " + " and ".join(differ))
    if have.diffusion != want.diffusion:  # the other schedule settings have no flag: another preset's
        raise ValueError(f"init_from {source} was trained with diffusion {have.diffusion}, this run has "
                         f"{want.diffusion}: use the source's preset")


def _fresh_average(cfg: TrainConfig, params):
    # a copy, not the same buffers: train_step donates the state, and aliased leaves cannot be donated
    return jax.tree_util.tree_map(jnp.copy, params) if cfg.ema_decay is not None else None


def _decayed(params):
    """Weight decay on kernels only, not on biases or norm scales (as the official trainer does)."""
    return jax.tree_util.tree_map(lambda x: jnp.ndim(x) > 1, params)


def learning_rate(cfg: TrainConfig):
    """AdamW's rate: the float `cfg.learning_rate`, or with `cfg.learning_rate_end` an optax schedule
    of the optimiser's update count (cosine from learning_rate to learning_rate_end at cfg.steps)."""
    if cfg.learning_rate_end is None:
        return cfg.learning_rate
    return optax.cosine_decay_schedule(cfg.learning_rate, cfg.steps, alpha=cfg.learning_rate_end / cfg.learning_rate)


def optimizer(cfg: TrainConfig) -> optax.GradientTransformation:
    adamw = optax.adamw(learning_rate(cfg), weight_decay=cfg.weight_decay, mask=_decayed)
    chain = optax.chain(optax.clip_by_global_norm(cfg.grad_clip), adamw) if cfg.grad_clip else adamw
    if set(cfg.networks) == set(NETWORKS):  # the optimiser state of every run before `networks`
        return chain
    # a network not trained gets zero updates: AdamW's weight decay would shrink it otherwise
    return optax.multi_transform({"train": chain, "frozen": optax.set_to_zero()},
                                 {n: "train" if n in cfg.networks else "frozen" for n in NETWORKS})


def init_state(cfg: TrainConfig, kappa_gen: float, kappa_disc: float) -> TrainState:
    full = models.init_params(cfg.model, jax.random.key(cfg.seed), kappa_gen, kappa_disc)
    params = {"generator": full["generator"], "discriminator": full["discriminator"]}
    return TrainState(
        step=jnp.int32(0),
        params=params,
        opt_state=optimizer(cfg).init(params),
        kappa_gen=full["kappa_gen"],
        kappa_disc=full["kappa_disc"],
        ema_params=_fresh_average(cfg, params),
    )


_traces = 0


def trace_count() -> int:
    """How often `train_step` was traced in this process (tests: no retrace after the first step)."""
    return _traces


def train_step(cfg: TrainConfig, state: TrainState, gen_batch: dict, disc_batch: dict):
    """One update of the networks `cfg.networks` names (the other's batch may be None). Returns
    (new state, metrics dict of scalars). Jit with cfg static."""
    global _traces
    _traces += 1
    key = jax.random.fold_in(jax.random.key(cfg.seed), state.step)

    def loss_fn(params):
        full = {**params, "kappa_gen": state.kappa_gen, "kappa_disc": state.kappa_disc}
        total, metrics = 0.0, {}
        if "generator" in cfg.networks:
            gen, gen_parts = models.generator_loss(full, cfg.model, gen_batch, key)
            total += gen
            metrics |= {"loss_generator": gen, "loss_translation": gen_parts["translation"],
                        "loss_rotation": gen_parts["rotation"]}
        if "discriminator" in cfg.networks:
            disc, disc_metrics = models.discriminator_loss(full, cfg.model, disc_batch)
            total += disc
            metrics |= {"loss_discriminator": disc, **{f"disc_{k}": v for k, v in disc_metrics.items()}}
        return total, metrics

    grads, metrics = jax.grad(loss_fn, has_aux=True)(state.params)
    updates, opt_state = optimizer(cfg).update(grads, state.opt_state, state.params)
    params = optax.apply_updates(state.params, updates)
    metrics["grad_norm"] = optax.tree.norm(grads)
    ema = state.ema_params
    if cfg.ema_decay is not None:
        step = state.step.astype(jnp.float32)
        decay = jnp.minimum(cfg.ema_decay, (1.0 + step) / (10.0 + step))
        ema = jax.tree_util.tree_map(lambda e, p: decay * e + (1.0 - decay) * p, ema, params)
    return state.replace(step=state.step + 1, params=params, opt_state=opt_state, ema_params=ema), metrics


# ---- evaluation ----------------------------------------------------------------------------------
def average_precision(scores: np.ndarray, labels: np.ndarray) -> float:
    """Average precision of ranking by `scores` (labels 0/1): the mean precision at each positive."""
    order = np.argsort(-np.asarray(scores, np.float64), kind="stable")
    hits = np.asarray(labels, bool)[order]
    if not hits.any():
        return float("nan")
    precision = np.cumsum(hits) / np.arange(1, len(hits) + 1)
    return float(precision[hits].mean())


RECALL_RADIUS = 0.01  # m, REFERENCE.md's recall tolerance


def evaluate(cfg: TrainConfig, state: TrainState, test: GraspDataset, step: int, generate_fn, score_fn) -> dict:
    """Held-out metrics of `state` on the test split, in the batch frame.

    The pairs and clouds are those of the test split's batch 0 at every evaluation, so the values of
    one run (and of runs with the same data and seed) are comparable step to step; the generation
    noise is folded with `step`. Returns:
      eval_disc_ap: discriminator average precision on a test discriminator batch.
      eval_translation_error (m), eval_rotation_error (rad): medians over the `cfg.eval_grasps`
        generated grasps of each of the `cfg.eval_objects` pairs of the errors to the nearest of
        the pair's labelled positives (`metrics.nearest_errors`; modulo the half turn about Z for
        two-finger families).
      eval_recall_1cm: mean over those pairs of the share of their positives with a generated grasp
        within 1 cm (`metrics.recall`).
    """
    params = state.model_params()
    disc = test.discriminator_batch(0)
    logits = np.asarray(score_fn(params, disc["points"], disc["descriptor"], disc["family"], disc["grasps"]))
    out = {"eval_disc_ap": average_precision(logits.ravel(), disc["labels"].ravel())}
    trans, rot, recalls = [], [], []
    gen = test.generator_batch(0)
    key = jax.random.fold_in(jax.random.key(cfg.seed + 1), step)
    grasps = np.asarray(generate_fn(params, gen["points"], gen["descriptor"], gen["family"], key))
    for b in range(len(grasps)):
        positives, symmetric = test.positives_of(gen, b), int(gen["family"][b]) < 2
        t, r = nearest_errors(grasps[b], positives, symmetric=symmetric)
        trans.append(t)
        rot.append(r)
        recalls.append(recall(grasps[b], positives, radius=RECALL_RADIUS, symmetric=symmetric))
    out["eval_translation_error"] = float(np.median(np.concatenate(trans)))
    out["eval_rotation_error"] = float(np.median(np.concatenate(rot)))
    out["eval_recall_1cm"] = float(np.mean(recalls))
    return out


# ---- the run -------------------------------------------------------------------------------------
# module-level jits with the model config static: runs of one process with the same networks (the
# arms of a fine-tuning comparison, the variants of an ablation) compile the evaluation once
_generate = jax.jit(models.generate, static_argnames=("cfg", "num_grasps"))
_score = jax.jit(models.score, static_argnames=("cfg",))


def max_box_depth(descriptors, also: float | None = None) -> float:
    """Metres: the deepest open-box centre (entry 5) of `descriptors` (K, 12), or `also` (e.g. a
    fine-tune source's own) when that is deeper."""
    depth = np.asarray(descriptors, np.float64).reshape(-1, 12)[:, 5]
    if not depth.size or not np.isfinite(depth).all():
        raise ValueError(f"max_box_depth needs finite descriptors, got {depth.size} with depths {depth[:4]}")
    return max(float(depth.max()), -math.inf if also is None else float(also))


def _config_record(cfg: TrainConfig, data_dirs, kappa_gen: float, kappa_disc: float,
                   init_from: dict | None = None, onpolicy_dirs=(), depth: float | None = None) -> dict:
    return {
        "train": json.loads(json.dumps(dataclasses.asdict(cfg), default=str)),
        "data_dirs": [str(Path(d).resolve()) for d in data_dirs],
        "onpolicy_dirs": [str(Path(d).resolve()) for d in onpolicy_dirs],
        "kappa_gen": kappa_gen,
        "kappa_disc": kappa_disc,
        "init_from": init_from,
        "max_box_depth": depth,
        "versions": {"jax": jax.__version__, "flax": flax.__version__, "optax": optax.__version__},
    }


def _with_later_fields(train_record: dict) -> dict:
    """A config.json "train" record with the fields added since it was written, at the values that
    reproduce how such runs trained: no parameter average, networks in the base frame, both networks
    trained, the paper's discriminator (no local view)."""
    model = {"recentre_gripper": False, "disc_local_bins": 0, "disc_local_extent": 2.0, "disc_local_dim": 128,
             **train_record["model"]}
    return {"ema_decay": None, "networks": list(NETWORKS), "learning_rate_end": None, **train_record, "model": model}


def _run_differences(saved: dict, now: dict) -> list[str]:
    """What differs between a workdir's recorded run (`saved`, its config.json) and this call's
    (`now`, `_config_record`): train config fields (model fields as "model.<name>"; the step count
    may differ, unless the learning rate decays over it), "data_dirs" and "onpolicy_dirs". Empty for
    the same run."""
    was, new = _with_later_fields(saved["train"]), now["train"]
    free = ("model",) if new.get("learning_rate_end") is not None else ("steps", "model")
    differ = sorted(k for k in was.keys() | new.keys() if k not in free and was.get(k) != new.get(k))
    differ += [f"model.{k}" for k in sorted(was["model"].keys() | new["model"].keys())
               if was["model"].get(k) != new["model"].get(k)]
    # (runs recorded before on-generator folders were recorded are taken at their word)
    differ += [k for k in ("data_dirs", "onpolicy_dirs") if saved.get(k, now[k]) != now[k]]
    return differ


def _step_config(cfg: TrainConfig) -> TrainConfig:
    """`cfg` with every field `train_step` does not read set to the ci preset's: runs that differ only
    in length, logging, data selection or evaluation (fine-tuning arms, gripper-subset ablations, a
    resumed run) then share one jit cache entry, i.e. one compile per process."""
    scheduled = cfg.learning_rate_end is not None  # the schedule's horizon is in the step function
    return dataclasses.replace(TrainConfig.ci(), model=cfg.model, learning_rate=cfg.learning_rate,
                               learning_rate_end=cfg.learning_rate_end,
                               steps=cfg.steps if scheduled else TrainConfig.ci().steps,
                               weight_decay=cfg.weight_decay, grad_clip=cfg.grad_clip, seed=cfg.seed,
                               ema_decay=cfg.ema_decay, networks=cfg.networks)


def _device_batch(batch: dict | None, keys, sharding) -> dict | None:
    if batch is None:
        return None
    return {k: jax.make_array_from_process_local_data(sharding, np.asarray(batch[k])) for k in keys}


def train(
    cfg: TrainConfig,
    data_dirs,
    workdir,
    *,
    onpolicy_dirs=(),
    stop_at: int | None = None,
    progress: bool = True,
    init_from=None,
    init_from_step: int | None = None,
    init_fresh: tuple[str, ...] = (),
    data_workers: int = 0,
) -> dict:
    """Train (or resume) in `workdir` until `cfg.steps` (or `stop_at`, e.g. a job's time slice).

    `data_workers`: processes that build the training batches ahead of the device (the same
    batches as without them, `data.prefetched_batches`); 0 builds them in this process between
    steps, which bounds a GPU run at the host's batch rate (BUILD_NOTES.md).

    `init_from`: another training workdir whose latest checkpoint (or `init_from_step`'s) starts this
    run, or an exported model folder (`gxjax.load`'s; the shipped default model too) (module
    docstring, "Fine-tuning"); recorded in config.json, so a rerun may pass it again or
    leave it out. `init_fresh`: networks that start from fresh parameters instead of the source's
    (module docstring, "Training one network"); they must be among `cfg.networks`.
    With `cfg.eval_every` > 0 a fresh run also evaluates at step 0 (the starting point of a curve).

    Ctrl-C (KeyboardInterrupt, re-raised) or SIGTERM (raises `Stopped`) between two steps first
    checkpoints the last finished step, in a one-process run; the same call then resumes there.

    Returns a summary: steps done in this call, final step, compile and run seconds, steps/s, the
    last metrics, the kappa in use and `init_from`. Raises ValueError when the data has no positives,
    the workdir holds another run (or was started from another source), or `init_from`'s parameter
    shapes differ from `cfg.model`'s.
    """
    from tqdm import tqdm

    init_fresh = tuple(init_fresh)
    if cfg.model.max_box_depth is not None:
        raise ValueError(f"TrainConfig.model.max_box_depth must be None, got {cfg.model.max_box_depth}: a run "
                         "takes it from its training hands (and its init_from source's), module docstring")
    if init_fresh and init_from is None:
        raise ValueError(f"init_fresh {init_fresh} needs init_from (the source of the other network)")
    if any(n not in cfg.networks for n in init_fresh):
        raise ValueError(f"init_fresh {init_fresh}: a network this run does not train (networks "
                         f"{cfg.networks}) cannot start from fresh parameters")
    if set(cfg.networks) != set(NETWORKS) and init_from is None and not (Path(workdir) / "config.json").exists():
        kept = [n for n in NETWORKS if n not in cfg.networks]
        raise ValueError(f"networks {cfg.networks}: the {kept[0]} this run keeps must come from init_from")
    data_dirs, onpolicy_dirs = _as_dirs(data_dirs), _as_dirs(onpolicy_dirs)
    workdir = Path(workdir).resolve()
    workdir.mkdir(parents=True, exist_ok=True)
    pid, nproc = jax.process_index(), jax.process_count()
    train_data = GraspDataset(data_dirs, "train", pid, nproc, config=cfg.data, seed=cfg.seed,
                              onpolicy_dirs=onpolicy_dirs)
    if not math.isfinite(train_data.kappa) or train_data.num_positives == 0:
        only = f" (grippers {list(cfg.data.grippers)})" if cfg.data.grippers is not None else ""
        raise ValueError(f"the train split of {[str(d) for d in data_dirs]}{only} has no pair with two distinct positive grasps: "
                         "label more grasps or objects")
    kappa = float(train_data.kappa)
    test_config = dataclasses.replace(cfg.data, objects_per_batch=cfg.eval_objects, partial_fraction=0.0,
                                      grasps_per_object=cfg.eval_grasps, rotation_augmentation=False)
    test_data = GraspDataset(data_dirs, "test", pid, nproc, config=test_config, seed=cfg.seed)
    has_test = test_data.num_positives > 0 and len(test_data.pairs) > 0

    import orbax.checkpoint as ocp

    config_path = workdir / "config.json"
    saved = json.loads(config_path.read_text()) if config_path.exists() else None
    saved_source = (saved or {}).get("init_from")
    if init_from is None and init_from_step is not None:
        raise ValueError(f"init_from_step {init_from_step} needs init_from (the workdir it is a step of)")
    if init_from is not None and saved is not None and (
            Path(init_from).resolve() != Path((saved_source or {}).get("workdir", ""))
            or init_from_step not in (None, (saved_source or {}).get("step"))
            or list(init_fresh) != (saved_source or {}).get("fresh", [])):
        was = (f"{saved_source['workdir']} step {saved_source['step']} (fresh {saved_source.get('fresh', [])})"
               if saved_source else "scratch")
        asked = (f"{Path(init_from).resolve()}" + ("" if init_from_step is None else f" step {init_from_step}")
                 + f" (fresh {list(init_fresh)})")
        raise ValueError(f"{workdir} was started from {was}, not from init_from {asked}; use a new --workdir")
    manager = ocp.CheckpointManager(
        workdir / "checkpoints",
        options=ocp.CheckpointManagerOptions(max_to_keep=cfg.max_to_keep, create=True),
    )
    latest = manager.latest_step()
    source = None
    if latest is not None:  # resuming: the checkpoint holds the parameters, the source is not read
        source = saved_source
        kappa_gen, kappa_disc = (saved["kappa_gen"], saved["kappa_disc"]) if saved else (kappa, kappa)
        state = init_state(cfg, kappa_gen, kappa_disc)
    elif init_from is not None or saved_source is not None:
        # before the first checkpoint a rerun starts again from the source step it recorded
        where, at, fresh = ((init_from, init_from_step, init_fresh) if saved_source is None
                            else (saved_source["workdir"], saved_source["step"], tuple(saved_source.get("fresh", ()))))
        try:
            state, source = init_state_from(cfg, where, at, fresh)
        except ValueError as e:
            raise ValueError(f"cannot start {workdir} from {Path(where).resolve()}: {e}") from None
    else:
        state = init_state(cfg, kappa, kappa)
    kappa_gen, kappa_disc = float(state.kappa_gen), float(state.kappa_disc)
    if saved is not None:
        depth = saved.get("max_box_depth")
    elif source is not None and source.get("max_box_depth") is None:
        depth = None  # a source from before it: the hands it trained on are not recorded
    else:
        depth = max_box_depth(train_data.gripper_descriptors, (source or {}).get("max_box_depth"))

    record = _config_record(cfg, data_dirs, kappa_gen, kappa_disc, source, onpolicy_dirs, depth)
    if saved is not None:
        differ = _run_differences(saved, record)
        if differ:
            raise ValueError(f"{workdir} holds a run with another config or data (differs in {', '.join(differ)}); "
                             "use a new --workdir")
    elif pid == 0:
        config_path.write_text(json.dumps(record, indent=1) + "\n")

    # a plain (auto-sharded) mesh: XLA propagates the batch sharding through the networks
    mesh = jax.sharding.Mesh(np.asarray(jax.devices()), ("data",))
    replicated = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())
    sharded = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("data"))
    if cfg.data.objects_per_batch % jax.local_device_count():
        raise ValueError(f"objects_per_batch {cfg.data.objects_per_batch} must divide by the "
                         f"{jax.local_device_count()} local devices")

    state = jax.device_put(state, replicated)
    start_step = 0
    if latest is not None:
        abstract = jax.tree_util.tree_map(ocp.utils.to_shape_dtype_struct, state)
        state = _restore_into(manager, latest, abstract)
        start_step = int(state.step)
    end = min(cfg.steps, stop_at) if stop_at is not None else cfg.steps

    metrics_path = workdir / "metrics.jsonl"
    if pid == 0 and metrics_path.exists():  # drop what a killed run logged after its last checkpoint
        # (a fresh start drops everything, its step-0 evaluation included: it is redone)
        keep = [ln for ln in metrics_path.read_text().splitlines()
                if ln and start_step and json.loads(ln)["step"] <= start_step]
        metrics_path.write_text("".join(k + "\n" for k in keep))
    writer = None
    if pid == 0:
        try:
            from tensorboardX import SummaryWriter

            writer = SummaryWriter(str(workdir / "tb"))
        except ImportError:  # TensorBoard files are a convenience; metrics.jsonl is the record
            writer = None

    step_fn = None
    def generate_fn(p, pts, d, f, k):
        return _generate(p, cfg.model, pts, d, f, k, cfg.eval_grasps)

    def score_fn(p, pts, d, f, g):
        return _score(p, cfg.model, pts, d, f, g)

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
    if has_test and cfg.eval_every and start_step == 0 and end > 0:
        t0 = time.perf_counter()
        log({"step": 0, **evaluate(cfg, state, test_data, 0, generate_fn, score_fn)})
        eval_seconds += time.perf_counter() - t0
    with tqdm(total=max(0, end - start_step), disable=not progress or pid != 0, unit="step", desc="training",
              dynamic_ncols=True) as bar, _stop_requests(jax.process_count() == 1) as stop:
        batches = prefetched_batches(train_data, start_step, end, data_workers, networks=cfg.networks)
        try:
            for step, (gen, disc) in zip(range(start_step, end), batches):
                gen = _device_batch(gen, _GEN_KEYS, sharded)
                disc = _device_batch(disc, _DISC_KEYS, sharded)
                if step_fn is None:  # compiled ahead of time, so its cost is reported apart
                    t0 = time.perf_counter()
                    step_fn = jax.jit(train_step, static_argnums=0, donate_argnums=1).lower(
                        _step_config(cfg), state, gen, disc).compile()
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
                    if cfg.learning_rate_end is not None:  # the rate this step's update used
                        last["learning_rate"] = float(learning_rate(cfg)(step))
                    log(last)
                    bar.set_postfix({name: f"{metrics[key]:.3f}" for name, key in (
                        ("loss_g", "loss_generator"), ("loss_d", "loss_discriminator")) if key in metrics})
                    window_start, window_steps = time.perf_counter(), 0
                if has_test and ((cfg.eval_every and done % cfg.eval_every == 0) or done == cfg.steps):
                    t0 = time.perf_counter()
                    log({"step": done, **evaluate(cfg, state, test_data, done, generate_fn, score_fn)})
                    eval_seconds += time.perf_counter() - t0
                if done % cfg.checkpoint_every == 0 or done == end:
                    manager.save(done, args=ocp.args.StandardSave(state), force=done == end)
                bar.update(1)
                if stop and done < end:
                    raise Stopped(stop[0], done)
        except (KeyboardInterrupt, Stopped):
            # Ctrl-C or SIGTERM between two steps keeps the steps done so far, so
            # a CPU run that checkpoints every 2,000 steps does not lose them; a multi-process save
            # is collective and the other processes are not stopping, so only a lone process saves
            if jax.process_count() == 1:
                _save_on_interrupt(manager, state)
            if writer is not None:
                writer.close()
            raise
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
        "kappa": kappa_gen,
        "data_kappa": kappa,
        "init_from": source,
        "max_box_depth": depth,
        "train_pairs": train_data.num_pairs,
        "test_pairs": test_data.num_pairs,
        "devices": jax.device_count(),
        "device": str(jax.devices()[0].device_kind),
        "last_metrics": last,
    }


class Stopped(Exception):
    """`train` stopped on a signal (SIGTERM: `timeout`, a batch scheduler's preemption) after
    checkpointing its last finished step; rerunning the same call resumes there."""

    def __init__(self, signum: int, step: int):
        super().__init__(f"training stopped by {signal.Signals(signum).name} after step {step}")
        self.signum, self.step = signum, step


@contextlib.contextmanager
def _stop_requests(enabled: bool):
    """A list that SIGTERM appends its number to while the block runs, for the loop to read between
    steps: a handler that raised instead could land inside a library that swallows the exception
    (the fifteenth session's CLI kept training after its SIGTERM became a KeyboardInterrupt). A
    second SIGTERM terminates at once. Off for multi-process runs (their checkpoint is collective)
    and outside the main thread (Python delivers signals there only)."""
    requested: list[int] = []
    if not enabled or threading.current_thread() is not threading.main_thread():
        yield requested
        return

    def request(signum, frame):
        if requested:  # asked twice: stop now, as without the handler
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
        requested.append(signum)

    previous = signal.signal(signal.SIGTERM, request)
    try:
        yield requested
    finally:
        signal.signal(signal.SIGTERM, previous)


def _save_on_interrupt(manager, state: TrainState) -> None:
    """Checkpoint `state` at its own step unless that step is already saved. An interrupt that lands
    while the step function holds the donated state leaves nothing to save; then the last periodic
    checkpoint stands."""
    import orbax.checkpoint as ocp

    try:
        try:
            step = int(jax.device_get(state.step))
        except RuntimeError:  # the donated buffers of a step that was interrupted mid-call
            print("training interrupted mid-step: resuming from the last checkpoint", file=sys.stderr)
            return
        if step > 0 and step not in manager.all_steps():
            manager.save(step, args=ocp.args.StandardSave(state), force=True)
        print(f"training interrupted: checkpoint at step {step} in {manager.directory}", file=sys.stderr)
    finally:  # an open manager's writer thread would keep the interpreter from exiting
        manager.wait_until_finished()
        manager.close()


def _restore_into(manager, step: int, abstract: TrainState) -> TrainState:
    """Checkpoint `step` restored into `abstract`'s structure. Checkpoints written before the state
    had an `ema_params` field lack its (empty) entry, which orbax counts as another tree: those are
    restored field by field into a state without an average."""
    import orbax.checkpoint as ocp

    try:
        return manager.restore(step, args=ocp.args.StandardRestore(abstract))
    except ValueError:
        if abstract.ema_params is not None:
            raise
    fields = {f.name: getattr(abstract, f.name) for f in dataclasses.fields(abstract) if f.name != "ema_params"}
    return TrainState(**manager.restore(step, args=ocp.args.StandardRestore(fields)))


def checkpoint_config(record: dict, model: models.ModelConfig | None = None) -> TrainConfig:
    """A `TrainConfig` whose `init_state` has the structure of the checkpoints of the run recorded in
    `record` (a workdir's config.json): its networks (or `model`), its optimiser chain (`grad_clip`)
    and whether it keeps a parameter average or a learning-rate schedule. The other fields are the
    ci preset's."""
    from gxjax._src.sample import _model_config

    train_record = record["train"]
    return dataclasses.replace(
        TrainConfig.ci(), model=model if model is not None else _model_config(train_record["model"]),
        grad_clip=train_record.get("grad_clip"), ema_decay=train_record.get("ema_decay"),
        networks=tuple(train_record.get("networks", NETWORKS)),
        # a scheduled rate adds the optimiser's update count to the state
        learning_rate=train_record.get("learning_rate", TrainConfig.ci().learning_rate),
        learning_rate_end=train_record.get("learning_rate_end"))


def restore(workdir, step: int | None = None, model: models.ModelConfig | None = None) -> tuple[TrainState, int]:
    """(state, step) of a workdir's latest (or given) checkpoint, restored into the structure
    `checkpoint_config` gives (no initialisation is computed). Raises FileNotFoundError when
    `workdir` holds no run or no checkpoint."""
    import orbax.checkpoint as ocp

    workdir = Path(workdir).resolve()
    if not (workdir / "config.json").is_file():
        raise FileNotFoundError(f"{workdir} is not a training workdir (no config.json)")
    record = json.loads((workdir / "config.json").read_text())
    cfg = checkpoint_config(record, model)
    abstract = jax.eval_shape(lambda: init_state(cfg, record["kappa_gen"], record["kappa_disc"]))
    # on this process's first device: under jax.distributed a restore without a sharding spans every
    # process's devices, and reading a value (`--init-from`'s kappas) then fails on each process
    local = jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
    abstract = jax.tree_util.tree_map(lambda a: jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=local), abstract)
    manager = ocp.CheckpointManager(workdir / "checkpoints")
    try:
        step = manager.latest_step() if step is None else step
        if step is None:
            raise FileNotFoundError(f"{workdir} has no checkpoint")
        state = _restore_into(manager, step, abstract)
    finally:
        manager.close()
    return state, int(step)


def load_state(workdir, cfg: TrainConfig, step: int | None = None) -> TrainState:
    """The `TrainState` of a workdir's latest (or given) checkpoint; `cfg` is the run's `TrainConfig`
    (config.json records it; the network shapes must match)."""
    return restore(workdir, step, cfg.model)[0]
