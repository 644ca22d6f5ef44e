"""The two corrections `mjx_label` makes to MJX's constraint step (mjx_label/_src/mjx_fixes.py):
the implicit integrator integrates the solver's acceleration (not the force residual of an
unconverged float32 solve), and the elliptic-cone Hessian is the exact one, positive semidefinite
down to the cone's apex."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from mjx_label._src import mjx_backend, mjx_fixes  # importing the backend installs the fixes


def _cone_cost(j, fri, dm):
    """MuJoCo's elliptic cone cost of one contact in its middle zone, in the residual j (6,)."""
    u = j * fri
    return 0.5 * dm * (u[0] - fri[0] * jnp.linalg.norm(u[1:])) ** 2


def _middle_zone_residual(rng, fri, t):
    """A residual (6,) whose scaled tangential part has norm t and whose normal part lies strictly
    inside the middle zone, -t/mu < n < mu t."""
    mu = fri[0]
    direction = rng.normal(size=5) * (fri[1:] > 0)
    direction /= np.linalg.norm(direction)
    n = rng.uniform(-0.9 / mu, 0.9 * mu) * t
    u = np.concatenate([[n], t * direction])
    return np.divide(u, fri, out=np.zeros(6), where=fri > 0)


@pytest.mark.parametrize("condim", [3, 4, 6])
def test_cone_hessian_is_the_exact_hessian_and_psd_near_the_apex(condim):
    rng = np.random.default_rng(condim)
    friction = np.array([1.0, 1.0, 0.02, 1e-4, 1e-4][: condim - 1] + [0.0] * (6 - condim))
    fri = np.concatenate([[friction[0] / np.sqrt(10.0)], friction])  # impratio 10, as the scenes use
    fri[condim:] = 0.0
    with jax.enable_x64(True):
        for t in (1e-1, 1e-3, 1e-7, 1e-12):  # the last two are where MJX's t^3 clamp bites
            j = _middle_zone_residual(rng, fri, t)
            dm = 3.7
            exact = jax.hessian(_cone_cost)(jnp.asarray(j), jnp.asarray(fri), dm)
            ours = mjx_fixes.elliptic_cone_hessian(jnp.asarray(j * fri)[None], jnp.asarray(fri)[None],
                                                   jnp.asarray([dm]))[0]
            np.testing.assert_allclose(ours, exact, rtol=1e-9, atol=1e-12 * np.abs(exact).max())
            assert np.linalg.eigvalsh(np.asarray(ours)).min() >= -1e-12 * np.abs(ours).max()


def test_cone_hessian_is_zero_outside_the_middle_zone():
    fri = jnp.array([[0.3, 1.0, 1.0, 0.02, 0.0, 0.0]] * 3)
    u = jnp.array([
        [-1.0, 0.01, 0.0, 0.0, 0.0, 0.0],  # bottom zone: deep inside the cone (quadratic cost)
        [1.0, 0.1, 0.0, 0.0, 0.0, 0.0],  # top zone: separating, no cost
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],  # the apex itself
    ])
    h = mjx_fixes.elliptic_cone_hessian(u, fri, jnp.ones(3))
    assert np.all(np.isfinite(h)) and not np.any(h)


_DAMPED_BOX = """
<mujoco>
  <option timestep="0.004" integrator="implicitfast" cone="elliptic"/>
  <worldbody>
    <geom type="plane" size="1 1 0.1"/>
    <body name="arm" pos="0 0 0.5"><joint type="hinge" axis="0 1 0" damping="3"/>
      <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.02" mass="0.5"/></body>
    <body name="box" pos="0.3 0 0.02"><freejoint/><geom type="box" size="0.02 0.02 0.02" mass="0.007"/></body>
  </worldbody>
</mujoco>
"""


def test_implicit_step_integrates_the_solvers_acceleration_not_its_residual():
    model = mujoco.MjModel.from_xml_string(_DAMPED_BOX)
    m = mjx.put_model(model)
    # the forward state from the C engine (the same quantities; jitting mjx.forward for it alone
    # cost ~15 s of XLA CPU compile)
    data = mujoco.MjData(model)
    data.qvel[:] = (0.4, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0)
    mujoco.mj_forward(model, data)
    d = mjx.put_data(model, data)
    from mujoco.mjx._src import forward, support

    consistent = d.replace(qfrc_constraint=support.mul_m(m, d, d.qacc) - d.qfrc_smooth)
    # an unconverged solve: the solver's forces miss M qacc by a torque on the 7 g box
    residual = jnp.zeros(m.nv).at[4].set(8e-4)
    stalled = consistent.replace(qfrc_constraint=consistent.qfrc_constraint + residual)
    step = jax.jit(forward.implicit)
    original = jax.jit(forward.implicit.original)
    np.testing.assert_allclose(step(m, consistent).qvel, original(m, consistent).qvel, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(step(m, stalled).qvel, step(m, consistent).qvel, rtol=1e-5, atol=1e-7)
    # unpatched, the residual alone spins the box up by dt * torque / inertia in one step
    kick = np.abs(np.asarray(original(m, stalled).qvel - original(m, consistent).qvel))[4]
    assert kick > 0.5
    np.testing.assert_array_equal(step(m, stalled).qfrc_constraint, stalled.qfrc_constraint)


def test_fixes_are_installed_once_before_the_backend_traces():
    from mujoco.mjx._src import forward, solver

    assert forward.implicit.original is not None and solver._update_constraint.original is not None
    mjx_fixes.install()  # idempotent: no double wrapping
    assert not hasattr(forward.implicit.original, "original")
    assert not hasattr(solver._update_constraint.original, "original")
    assert mjx_backend.mjx_fixes is mjx_fixes
