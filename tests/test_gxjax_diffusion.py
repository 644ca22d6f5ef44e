"""Tests of gxjax's two-schedule DDPM: closed forms, forward/reverse statistics, a toy that learns."""

import functools

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax

from gxjax._src import diffusion as dm

CFG = dm.DiffusionConfig()
SCHED = dm.schedules(CFG)
T = CFG.num_steps


def cosine_alpha_bar(u, s=0.008):
    return np.cos((u + s) / (1 + s) * np.pi / 2) ** 2


def test_schedule_closed_forms():
    assert SCHED.betas.shape == (T, 6)
    # Translation, scaled_linear: the endpoints are beta_start and beta_end, sqrt-linear between.
    np.testing.assert_allclose(SCHED.betas[0, :3], 1e-4, rtol=1e-6)
    np.testing.assert_allclose(SCHED.betas[-1, :3], 0.02, rtol=1e-6)
    np.testing.assert_allclose(
        np.diff(np.sqrt(SCHED.betas[:, 0])), (0.02**0.5 - 1e-4**0.5) / (T - 1), rtol=1e-4
    )
    # The documented quirk: translation never reaches pure noise (alpha_bar_T 0.863 at T=20, 0.927 at T=10).
    np.testing.assert_allclose(SCHED.alphas_cumprod[-1, 0], 0.863, atol=1e-3)
    np.testing.assert_allclose(
        dm.schedules(dm.DiffusionConfig(num_steps=10)).alphas_cumprod[-1, 0], 0.927, atol=1e-3
    )
    # Rotation, cosine: alpha_bar_t = f((t+1)/T) / f(0) until the last beta, which is capped.
    for t in (0, 3, 10, 18):
        np.testing.assert_allclose(
            SCHED.alphas_cumprod[t, 3:], cosine_alpha_bar((t + 1) / T) / cosine_alpha_bar(0.0), rtol=1e-5
        )
    np.testing.assert_allclose(SCHED.betas[-1, 3:], 0.999, rtol=1e-6)
    assert SCHED.alphas_cumprod[-1, 3] < 1e-5
    # One schedule per block of dims, and the t = 0 posterior is "return x0".
    np.testing.assert_array_equal(SCHED.betas[:, :3], np.repeat(SCHED.betas[:, :1], 3, axis=1))
    np.testing.assert_array_equal(SCHED.betas[:, 3:], np.repeat(SCHED.betas[:, 3:4], 3, axis=1))
    np.testing.assert_allclose(SCHED.posterior_mean_coef1[0], 1.0, rtol=1e-6)
    np.testing.assert_allclose(SCHED.posterior_mean_coef2[0], 0.0, atol=1e-7)
    np.testing.assert_array_equal(SCHED.posterior_variance[0], 0.0)


def test_cosine_translation_schedule_reaches_pure_noise():
    sched = dm.schedules(dm.DiffusionConfig(translation_schedule="cosine"))
    # translation now follows the rotation's schedule, so x_T is N(0, I) on all six dims, as sampling assumes
    np.testing.assert_array_equal(sched.betas[:, :3], SCHED.betas[:, 3:])
    assert sched.alphas_cumprod[-1, 0] < 1e-5
    np.testing.assert_allclose(sched.posterior_mean_coef1[0], 1.0, rtol=1e-6)
    with np.testing.assert_raises_regex(ValueError, "translation_schedule"):
        dm.DiffusionConfig(translation_schedule="linear")


def test_q_sample_statistics():
    n, t = 100_000, 7
    x0 = jnp.array([0.5, -0.3, 0.1, 0.8, -0.6, 0.2])
    noise = jax.random.normal(jax.random.key(0), (n, 6))
    x_t = dm.q_sample(SCHED, jnp.broadcast_to(x0, (n, 6)), jnp.full((n,), t), noise)
    abar = np.asarray(SCHED.alphas_cumprod[t])
    assert abar[0] > 0.9 and abar[3] < 0.8  # the two schedules really differ at this t
    np.testing.assert_allclose(x_t.mean(0), np.sqrt(abar) * x0, atol=1e-2)
    np.testing.assert_allclose(x_t.var(0), 1 - abar, rtol=3e-2)


def test_reverse_step_with_true_noise_matches_forward_marginal():
    # If eps is exact, x0 is recovered exactly and x_{t-1} must follow q(x_{t-1} | x0): this pins the
    # posterior mean coefficients and the fixed-small variance together.
    n, t = 100_000, 10
    x0 = jnp.broadcast_to(jnp.array([0.5, -0.3, 0.1, 0.8, -0.6, 0.2]), (n, 6))
    k_eps, k_step = jax.random.split(jax.random.key(1))
    eps = jax.random.normal(k_eps, (n, 6))
    tt = jnp.full((n,), t)
    x_prev = dm.posterior_step(
        SCHED, dm.q_sample(SCHED, x0, tt, eps), tt, eps, jax.random.normal(k_step, (n, 6))
    )
    abar_prev = np.asarray(SCHED.alphas_cumprod[t - 1])
    np.testing.assert_allclose(x_prev.mean(0), np.sqrt(abar_prev) * x0[0], atol=1e-2)
    np.testing.assert_allclose(x_prev.var(0), 1 - abar_prev, rtol=3e-2)


def test_posterior_step_clamps_x0_with_consistent_epsilon():
    key = jax.random.key(2)
    x_t = 3.0 * jax.random.normal(key, (64, 6))
    eps = jax.random.normal(jax.random.fold_in(key, 1), (64, 6))
    noise = jax.random.normal(jax.random.fold_in(key, 2), (64, 6))
    # t = 0: no noise, the result is the clamped x0 prediction.
    t0 = jnp.zeros((64,), jnp.int32)
    x0_pred = dm.predict_x0(SCHED, x_t, t0, eps)
    assert np.abs(x0_pred).max() > 1.5  # the clamp is active
    np.testing.assert_allclose(
        dm.posterior_step(SCHED, x_t, t0, eps, noise), jnp.clip(x0_pred, -1, 1), atol=1e-6
    )
    # t > 0: the mean is the epsilon-form DDPM mean with eps recomputed from the clamped x0.
    t = jnp.full((64,), 12)
    a, abar = SCHED.alphas[t], SCHED.alphas_cumprod[t]
    x0_c = jnp.clip(dm.predict_x0(SCHED, x_t, t, eps), -1, 1)
    eps_c = (x_t - jnp.sqrt(abar) * x0_c) / jnp.sqrt(1 - abar)
    mean = (x_t - (1 - a) / jnp.sqrt(1 - abar) * eps_c) / jnp.sqrt(a)
    np.testing.assert_allclose(dm.posterior_step(SCHED, x_t, t, eps, jnp.zeros_like(noise)), mean, atol=1e-4)


def test_loss_parts():
    eps = jnp.zeros((2, 6))
    eps_pred = jnp.array([[3.0, 4.0, 0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 1.0, 2.0, 0.0, 0.0]])
    total, parts = dm.loss(eps_pred, eps)
    np.testing.assert_allclose(parts["translation"], (5.0 + 1.0) / 2)
    np.testing.assert_allclose(parts["rotation"], (1.0 + 2.0) / 2)
    np.testing.assert_allclose(total, 4.5)
    assert np.isfinite(jax.grad(lambda e: dm.loss(e, eps)[0])(eps)).all()


def test_sample_with_oracle_denoiser_returns_the_point():
    # For a point-mass data distribution the exact eps is known in closed form; the chain must end
    # on the point whatever the noise draws.
    x_star = jnp.array([0.3, -0.7, 0.05, 0.9, -0.2, 0.0])

    def oracle(x_t, t):
        return (x_t - SCHED.sqrt_alphas_cumprod[t] * x_star) / SCHED.sqrt_one_minus_alphas_cumprod[t]

    x = jax.jit(lambda k: dm.sample(oracle, SCHED, k, (32, 6)))(jax.random.key(3))
    np.testing.assert_allclose(x, jnp.broadcast_to(x_star, (32, 6)), atol=1e-5)


def test_sampler_compiles_once():
    traces = []
    w = jnp.full((6,), 0.1)

    @jax.jit
    def run(w, key):
        traces.append(None)
        return dm.sample(lambda x, t: x * w + t[:, None] / T, SCHED, key, (8, 6))

    a = run(w, jax.random.key(4))
    b = run(w, jax.random.key(5))
    assert len(traces) == 1
    assert not np.allclose(a, b)
    assert np.abs(a).max() <= CFG.clip_x0


MODES = jnp.array([[0.4, 0.4, 0.4, 0.3, 0.3, 0.3], [-0.4, -0.4, -0.4, -0.3, -0.3, -0.3]])


class ToyDenoiser(nn.Module):
    num_steps: int

    @nn.compact
    def __call__(self, x, t):
        f = jnp.arange(1, 5) * jnp.pi * (t[..., None] / self.num_steps)
        h = jnp.concatenate([x, jnp.sin(f), jnp.cos(f)], axis=-1)
        for width in (128, 128):
            h = nn.gelu(nn.Dense(width)(h))
        return nn.Dense(6)(h)


def test_learns_two_mode_distribution():
    """Train a tiny denoiser on two modes (spread 0.03 per dim); samples must land on both."""
    net = ToyDenoiser(T)
    params = net.init(jax.random.key(0), jnp.zeros((1, 6)), jnp.zeros((1,), jnp.int32))
    opt = optax.adam(3e-3)
    batch = 256

    def batch_loss(p, key):
        k_mode, k_spread, k_t, k_eps = jax.random.split(key, 4)
        mode = jax.random.bernoulli(k_mode, 0.5, (batch,)).astype(jnp.int32)
        x0 = MODES[mode] + 0.03 * jax.random.normal(k_spread, (batch, 6))
        t = jax.random.randint(k_t, (batch,), 0, T)
        eps = jax.random.normal(k_eps, (batch, 6))
        return dm.loss(net.apply(p, dm.q_sample(SCHED, x0, t, eps), t), eps)[0]

    @jax.jit
    def train(params, key):
        def step(carry, k):
            p, s = carry
            value, g = jax.value_and_grad(batch_loss)(p, k)
            updates, s = opt.update(g, s, p)
            return (optax.apply_updates(p, updates), s), value

        (p, _), losses = jax.lax.scan(step, (params, opt.init(params)), jax.random.split(key, 600))
        return p, losses

    params, losses = train(params, jax.random.key(1))
    assert losses[-50:].mean() < 0.5 * losses[:10].mean()

    x = jax.jit(lambda p, k: dm.sample(functools.partial(net.apply, p), SCHED, k, (1000, 6)))(
        params, jax.random.key(2)
    )
    d = jnp.linalg.norm(x[:, None] - MODES[None], axis=-1)  # (1000, 2)
    near, which = d.min(axis=1) < 0.2, d.argmin(axis=1)
    assert near.mean() > 0.8
    assert (near & (which == 0)).mean() > 0.2 and (near & (which == 1)).mean() > 0.2
