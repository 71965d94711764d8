"""The periodic steady state of the stepping (docs/model.md, "Steady state").

Flight records are taken long after transients: the OP1 system mode decays with a time
constant near 160 s. With zero total momentum, the flexible state
``z = (theta - theta_hat, eta, thetadot, etadot)`` just before a step repeats every step
period (up to the slow change of theta itself). Over one period the commanded angle is
constant, so with ``Phi = expm(A T)`` of the linear flexible model,

    z(T-) = Phi (z(0-) - delta e_theta)   =>   z* = -(I - Phi)^-1 Phi delta e_theta.

This is exact for the linearised dynamics about the start angle; the nonlinear terms are
of relative size (attitude rate / modal frequency) ~ 1e-6. [`periodic_state`][] returns
the full state just before the step at ``t = 0``.
"""

from __future__ import annotations

import jax.numpy as jnp
import jax.scipy.linalg as jsl

from ._eom import StateLayout
from ._linearise import flexible_model
from ._spacecraft import Spacecraft


def step_period(sc: Spacecraft) -> float:
    """The common step period of all motors [s] (the steady state needs one)."""
    periods = {float(a.motor.period) for a in sc.articulated}
    if len(periods) != 1:
        raise ValueError(
            "a periodic steady state needs every motor to step with the same period; "
            f"got periods {sorted(periods)} s"
        )
    return periods.pop()


def periodic_flexible_state(sc: Spacecraft, theta0) -> jnp.ndarray:
    """``z* = (x, xdot)`` of the flexible coordinates just before a step."""
    T = step_period(sc)
    fm = flexible_model(sc, theta0, locked=False)
    A = fm.state_matrix()
    n = fm.K.shape[0]
    Phi = jsl.expm(A * T)
    delta = (
        jnp.zeros(2 * n).at[: sc.n_joints].set(jnp.stack([a.motor.step for a in sc.articulated]))
    )
    return -jnp.linalg.solve(jnp.eye(2 * n) - Phi, Phi @ delta)


def periodic_state(sc: Spacecraft, theta0) -> jnp.ndarray:
    """The full state (``StateLayout``) just before the step at ``t = 0`` on the periodic
    orbit, with zero total momentum, the bus at the origin and attitude at identity."""
    theta0 = jnp.atleast_1d(jnp.asarray(theta0, dtype=float))
    fm = flexible_model(sc, theta0, locked=False)
    z = periodic_flexible_state(sc, theta0)
    n = fm.K.shape[0]
    x, xdot = z[:n], z[n:]
    J = sc.n_joints
    rigid = fm.rigid_from_flexible @ xdot
    lay = StateLayout.of(sc)
    q = jnp.array([1.0, 0.0, 0.0, 0.0])
    return lay.pack(jnp.zeros(3), q, x[:J], x[J:], jnp.concatenate([rigid, xdot]))
