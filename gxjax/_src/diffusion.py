"""The generator's DDPM: two noise schedules sharing one timestep, epsilon prediction, x0 clamp.

Follows the official code (diffusers' `DDPMScheduler` in GraspGen's "compositional" mode, see
shared/REFERENCE.md "Generator"): dims 0:3 of the pose vector (translation * kappa) use the
"scaled_linear" schedule, dims 3:6 (so(3) log / pi) the cosine schedule; one noise draw and one
timestep per sample drive both. Sampling visits every training step, T-1 ... 0 (diffusers'
"leading" spacing with as many inference steps as training steps).

The official schedule has a quirk: with T = 20 the translation schedule ends at alpha_bar = 0.863,
so training never shows the network translation noise above 0.37 (in kappa units), yet sampling
starts from N(0, I) on all six dims. `DiffusionConfig.translation_schedule="cosine"` gives
translation the rotation's cosine schedule instead, which ends at alpha_bar = 6e-6 (pure noise at
T, as sampling assumes). The dataclass default stays the official one, so a model saved before the
field existed loads with the schedule it was trained with; the training presets choose.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

# Dims [0, _SPLIT) are translation, [_SPLIT, 6) rotation.
_SPLIT = 3
_DIM = 6
TRANSLATION_SCHEDULES = ("scaled_linear", "cosine")


@dataclasses.dataclass(frozen=True)
class DiffusionConfig:
    """DDPM hyperparameters (defaults: the released GraspGen-X generator; GraspGen used 10 steps).

    Attributes:
      num_steps: T, diffusion steps for training and sampling.
      beta_start, beta_end: endpoints of the translation "scaled_linear" schedule.
      cosine_s: offset s of the rotation cosine schedule (Nichol & Dhariwal).
      max_beta: cap on the cosine schedule's betas (its last beta would otherwise be 1).
      clip_x0: predicted x0 is clamped to [-clip_x0, clip_x0] in every dim while sampling.
      translation_schedule: "scaled_linear" (official: beta_start..beta_end) or "cosine" (the
        rotation's schedule on translation too: reaches pure noise at T).
    """

    num_steps: int = 20
    beta_start: float = 1e-4
    beta_end: float = 0.02
    cosine_s: float = 0.008
    max_beta: float = 0.999
    clip_x0: float = 1.0
    translation_schedule: str = "scaled_linear"

    def __post_init__(self):
        if self.translation_schedule not in TRANSLATION_SCHEDULES:
            raise ValueError(f"unknown translation_schedule {self.translation_schedule!r}; "
                             f"choose from {TRANSLATION_SCHEDULES}")
        if self.num_steps < 2:
            raise ValueError(f"num_steps must be >= 2, got {self.num_steps}")


@struct.dataclass
class Schedule:
    """Per-step DDPM arrays, each (T, 6): columns 0:3 the translation schedule, 3:6 the rotation one.

    Index with an integer timestep array t of shape (...) to get (..., 6) factors that multiply
    (..., 6) pose vectors elementwise. `*_prev` at t = 0 is the value for "before step 0"
    (alpha_bar = 1), as diffusers uses it.
    """

    betas: jax.Array
    alphas: jax.Array
    alphas_cumprod: jax.Array
    alphas_cumprod_prev: jax.Array
    sqrt_alphas_cumprod: jax.Array
    sqrt_one_minus_alphas_cumprod: jax.Array
    posterior_variance: jax.Array  # fixed-small: beta_t (1 - abar_{t-1}) / (1 - abar_t); 0 at t = 0
    posterior_mean_coef1: jax.Array  # multiplies x0
    posterior_mean_coef2: jax.Array  # multiplies x_t
    clip_x0: float = struct.field(pytree_node=False, default=1.0)

    @property
    def num_steps(self) -> int:
        return self.betas.shape[0]


def _scaled_linear_betas(cfg: DiffusionConfig) -> np.ndarray:
    return np.linspace(math.sqrt(cfg.beta_start), math.sqrt(cfg.beta_end), cfg.num_steps) ** 2


def _cosine_betas(cfg: DiffusionConfig) -> np.ndarray:
    def alpha_bar(u):
        return np.cos((u + cfg.cosine_s) / (1.0 + cfg.cosine_s) * math.pi / 2) ** 2

    u = np.arange(cfg.num_steps + 1) / cfg.num_steps
    return np.minimum(1.0 - alpha_bar(u[1:]) / alpha_bar(u[:-1]), cfg.max_beta)


def schedules(cfg: DiffusionConfig) -> Schedule:
    """Build both schedules; float64 in numpy, stored as float32 arrays of shape (T, 6).

    float64 matters: in float32, 1 - (1 - 1e-4) carries a 6e-4 relative error, which would make
    the t = 0 posterior coefficient on x0 visibly differ from 1.
    """
    rotation = _cosine_betas(cfg)
    translation = rotation if cfg.translation_schedule == "cosine" else _scaled_linear_betas(cfg)
    betas = np.stack([translation, rotation], axis=-1)  # (T, 2)
    alphas = 1.0 - betas
    abar = np.cumprod(alphas, axis=0)
    abar_prev = np.concatenate([np.ones((1, 2)), abar[:-1]], axis=0)
    one_minus_abar = 1.0 - abar
    arrays = {
        "betas": betas,
        "alphas": alphas,
        "alphas_cumprod": abar,
        "alphas_cumprod_prev": abar_prev,
        "sqrt_alphas_cumprod": np.sqrt(abar),
        "sqrt_one_minus_alphas_cumprod": np.sqrt(one_minus_abar),
        "posterior_variance": betas * (1.0 - abar_prev) / one_minus_abar,
        "posterior_mean_coef1": np.sqrt(abar_prev) * betas / one_minus_abar,
        "posterior_mean_coef2": np.sqrt(alphas) * (1.0 - abar_prev) / one_minus_abar,
    }
    cols = np.array([0] * _SPLIT + [1] * (_DIM - _SPLIT))
    return Schedule(
        **{k: jnp.asarray(v[:, cols], jnp.float32) for k, v in arrays.items()}, clip_x0=cfg.clip_x0
    )


def q_sample(schedule: Schedule, x0: jax.Array, t: jax.Array, noise: jax.Array) -> jax.Array:
    """Forward process: x_t = sqrt(abar_t) x0 + sqrt(1 - abar_t) noise, per dim's schedule.

    Args:
      schedule: from `schedules`.
      x0: (..., 6) clean pose vectors.
      t: (...) integer timesteps in [0, T).
      noise: (..., 6) standard normal draws (one draw feeds both schedules).

    Returns:
      (..., 6) noisy vectors x_t.
    """
    return schedule.sqrt_alphas_cumprod[t] * x0 + schedule.sqrt_one_minus_alphas_cumprod[t] * noise


def predict_x0(schedule: Schedule, x_t: jax.Array, t: jax.Array, eps: jax.Array) -> jax.Array:
    """x0 implied by x_t and a noise estimate: (x_t - sqrt(1 - abar_t) eps) / sqrt(abar_t).

    Args:
      x_t: (..., 6) noisy vectors; t: (...) integer timesteps; eps: (..., 6) noise estimate.

    Returns:
      (..., 6) x0 estimate, not clamped (`posterior_step` clamps).
    """
    return (x_t - schedule.sqrt_one_minus_alphas_cumprod[t] * eps) / schedule.sqrt_alphas_cumprod[t]


def posterior_step(
    schedule: Schedule, x_t: jax.Array, t: jax.Array, eps_pred: jax.Array, noise: jax.Array
) -> jax.Array:
    """One reverse step x_t -> x_{t-1}, as diffusers' `DDPMScheduler.step` (epsilon, clip, fixed-small).

    x0 is predicted from `eps_pred`, clamped to [-clip_x0, clip_x0], and the step mean is the
    q-posterior mean given that clamped x0: coef1 x0 + coef2 x_t. This equals the epsilon form
    (x_t - beta_t / sqrt(1 - abar_t) eps') / sqrt(alpha_t) with eps' recomputed from the clamped x0,
    eps' = (x_t - sqrt(abar_t) x0) / sqrt(1 - abar_t); the clamp thus changes the noise estimate
    consistently instead of mixing a clamped x0 with the raw eps. The variance is fixed-small, and
    no noise is added at t = 0, where the step returns the clamped x0 itself.

    Args:
      x_t: (..., 6) current samples; t: (...) integer timesteps; eps_pred: (..., 6) predicted noise;
      noise: (..., 6) standard normal draws for this step (ignored where t = 0).

    Returns:
      (..., 6) samples x_{t-1}.
    """
    x0 = jnp.clip(predict_x0(schedule, x_t, t, eps_pred), -schedule.clip_x0, schedule.clip_x0)
    mean = schedule.posterior_mean_coef1[t] * x0 + schedule.posterior_mean_coef2[t] * x_t
    # posterior_variance[0] is 0 already; the mask also keeps t = 0 exact if that ever changes.
    std = jnp.where((t > 0)[..., None], jnp.sqrt(schedule.posterior_variance[t]), 0.0)
    return mean + std * noise


def _norm(x: jax.Array) -> jax.Array:
    # sqrt's gradient is infinite at 0 (a perfect prediction); substitute there.
    sq = jnp.sum(x**2, axis=-1)
    return jnp.where(sq > 0, jnp.sqrt(jnp.where(sq > 0, sq, 1.0)), 0.0)


def loss(eps_pred: jax.Array, eps: jax.Array) -> tuple[jax.Array, dict[str, jax.Array]]:
    """The official generator loss: mean L2 norm (not squared) of the noise error, per part.

    Args:
      eps_pred, eps: (..., 6) predicted and true noise.

    Returns:
      (total, {"translation": mean ||e[..., 0:3]||, "rotation": mean ||e[..., 3:6]||}), scalars;
      total = translation + rotation (equal weights).
    """
    err = eps_pred - eps
    parts = {
        "translation": jnp.mean(_norm(err[..., :_SPLIT])),
        "rotation": jnp.mean(_norm(err[..., _SPLIT:])),
    }
    return parts["translation"] + parts["rotation"], parts


def sample(
    denoise_fn: Callable[[jax.Array, jax.Array], jax.Array],
    schedule: Schedule,
    key: jax.Array,
    shape: tuple[int, ...],
) -> jax.Array:
    """Run the whole reverse chain, x_T ~ N(0, I) down to x_0, as one `lax.scan` (jit-friendly).

    Args:
      denoise_fn: `(x_t (*shape), t (*shape[:-1]) int32) -> eps (*shape)`; close over parameters
        and conditioning.
      schedule: from `schedules`.
      key: PRNG key; split into the start draw and a per-step key (`fold_in` of the timestep).
      shape: static sample shape (..., 6).

    Returns:
      (*shape) samples x_0, each dim within [-clip_x0, clip_x0].
    """
    key_init, key_steps = jax.random.split(key)
    x_T = jax.random.normal(key_init, shape)

    def step(x, t):
        tt = jnp.full(shape[:-1], t, jnp.int32)
        noise = jax.random.normal(jax.random.fold_in(key_steps, t), shape)
        return posterior_step(schedule, x, tt, denoise_fn(x, tt), noise), None

    x0, _ = jax.lax.scan(step, x_T, jnp.arange(schedule.num_steps - 1, -1, -1, dtype=jnp.int32))
    return x0
