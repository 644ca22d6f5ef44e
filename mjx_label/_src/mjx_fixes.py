"""Two corrections to MJX 3.17's constraint step that the labeller depends on (installed by
`mjx_backend` before its rollout is traced). Both were found by stepping gx-4 grasps that went NaN in
float32 (5 of parallel_2f_0000's box grasps in the MJX-vs-C agreement set; BUILD_NOTES.md).

1. The implicit integrator kicks light objects with the solver's residual. `forward.implicit`
   (MJX's implicitfast) recomputes the acceleration it integrates as
   (M - dt D)^-1 (qfrc_smooth + qfrc_constraint), not from the solver's qacc. The two agree only
   when the solver has converged, and in float32 it often stops early: a held 7 g box's pad
   contacts carry ~20 N, the solver's cost is ~8e3, float32 resolves it to ~5e-4, and the line
   search rejects every step whose improvement falls below that. The leftover residual (here
   8e-4 N m) then acts on the object's ~1e-6 kg m^2 inertia: about 1 rad/s in one step, thousands
   the next, then NaN. Here the integrated force is M qacc (what the solver's qacc implies), so an
   unconverged solve costs accuracy, not stability. At convergence M qacc = qfrc_smooth +
   qfrc_constraint, so a converged step is unchanged, and C (float64, converged) is unaffected.

2. The elliptic-cone Hessian loses positive semidefiniteness near the cone's apex.
   `solver._update_constraint` writes the tangent block of a contact in the middle zone as
   (mu n / t^3) u_T u_T' + (mu^2 - mu n / t) I, t = |u_T|, and clamps t^3 to mjMINVAL (1e-15) on
   its own. For 1e-15 < t < 1e-5 (a contact near the apex: a firmly held object) that shrinks the
   rank-one term by up to 1e9 while the identity term keeps its value, so the block goes
   indefinite along u_T. The same clamp was reported and fixed in MuJoCo Warp
   (google-deepmind/mujoco_warp issue #1657, PR #1660). Here the block is evaluated in its
   scale-free form (`elliptic_cone_hessian`), exact wherever t^3 > mjMINVAL. Only the `h` field of
   the solver context is replaced, after MJX's own `_update_constraint` has run.

The patches are process-wide: any MJX simulation in a process that has imported the MJX backend
gets them (both leave converged float64 steps unchanged).

Measured on those 7 grasps (this CPU, BUILD_NOTES.md): without fixes 5 of 7 rollouts go NaN
(float64 MJX: none); fix 2 alone: 3 go NaN; fix 1 alone: none, final object positions within
1.9 mm of float64 MJX; both: none, within 0.2 mm.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

_TINY = 1e-30  # guards u_T / t where t underflows; the block is masked to 0 there anyway


def elliptic_cone_hessian(u: jax.Array, fri: jax.Array, dm: jax.Array) -> jax.Array:
    """(C, 6, 6) the Hessian of the elliptic cone cost 0.5 dm (n - mu t)^2 in the constraint
    residual (`Jaref` slice of each contact), zero outside the cone's middle zone.

    u (C, 6): residual scaled by `fri` (first entry the normal n, the rest tangential/torsional
    u_T); fri (C, 6): (mu, friction...) as MJX builds it (mu = friction[0] / sqrt(impratio), zeros
    beyond the contact's condim); dm (C,): the cone's scaled impedance."""
    mu, n = fri[:, 0], u[:, 0]
    u_t = u[:, 1:]
    t = jnp.linalg.norm(u_t, axis=-1)
    middle = (t > 0) & (n < mu * t) & (mu * n + t > 0)
    t_safe = jnp.where(middle, t, 1.0)
    unit = jnp.where(middle[:, None], u_t / jnp.maximum(t_safe, _TINY)[:, None], 0.0)
    ratio = jnp.where(middle, mu * n / t_safe, 0.0)  # in (-1, mu^2) inside the middle zone
    tangent = ratio[:, None, None] * unit[:, :, None] * unit[:, None, :]
    tangent += (mu * mu - ratio)[:, None, None] * jnp.eye(5, dtype=u.dtype)
    coupling = -mu[:, None] * unit
    top = jnp.concatenate([jnp.ones_like(mu)[:, None], coupling], axis=1)
    h = jnp.concatenate([top[:, None, :], jnp.concatenate([coupling[:, :, None], tangent], axis=2)], axis=1)
    h = h * (dm[:, None, None] * fri[:, :, None] * fri[:, None, :])
    return jnp.where(middle[:, None, None], h, 0.0)


FIXES = ("implicit-integrates-solver-qacc", "elliptic-cone-hessian-scale-free")  # recorded in run manifests
_installed = False


def install() -> None:
    """Install both fixes into MJX; idempotent. Must run before the first `mjx.step` is traced
    (jit caches the traced step)."""
    global _installed
    if _installed:
        return
    import mujoco
    from mujoco.mjx._src import forward, solver, support
    from mujoco.mjx._src.types import ConeType, SolverType

    missing = [f"{mod.__name__}.{name}" for mod, name in ((forward, "implicit"), (solver, "_update_constraint"))
               if not callable(getattr(mod, name, None))]
    if missing:
        raise ImportError(f"mjx_label's MJX fixes were written for mujoco-mjx 3.17; this mujoco-mjx "
                          f"{mujoco.__version__} lacks {', '.join(missing)}: pin mujoco-mjx==3.17.0 "
                          f"or port mjx_label/_src/mjx_fixes.py")

    original_implicit = forward.implicit

    def implicit(m, d):
        implied = support.mul_m(m, d, d.qacc) - d.qfrc_smooth
        out = original_implicit(m, d.replace(qfrc_constraint=implied))
        return out.replace(qfrc_constraint=d.qfrc_constraint)  # report the solver's forces, as MJX does

    implicit.original = original_implicit
    forward.implicit = implicit

    original_update = solver._update_constraint

    def update_constraint(m, d, ctx):
        ctx = original_update(m, d, ctx)
        if m.opt.cone != ConeType.ELLIPTIC or m.opt.solver != SolverType.NEWTON or not ctx.u.shape[0]:
            return ctx
        return ctx.replace(h=elliptic_cone_hessian(ctx.u, ctx.fri, jnp.asarray(ctx.dm)))

    update_constraint.original = original_update
    solver._update_constraint = update_constraint
    _installed = True
