"""Kinetic energy of the spacecraft and the mass matrix M(theta) derived from it.

The generalised speeds are ``v = (V, omega, thetadot_1..J, etadot)`` (Tadikonda Eq. 1):
``V`` the bus-origin velocity and ``omega`` the bus angular velocity, both in the bus
frame; one rate per articulated joint; then every appendage's modal rates in order.

The kinetic energy is written once, body by body, to first order in the modal
amplitudes (Tadikonda's assumed-modes model). For a point ``r`` of appendage ``a``
(appendage frame, from the interface point) with elastic displacement ``u``, the
velocity in the bus frame is

    v_p = V + omega x r_a + W x C r + C udot,        W = omega + axis * thetadot,

and integrating ``|v_p|^2 / 2`` over the body with ``int dm = m``, ``int r dm = m r_c``,
``int r r^T dm`` -> inertia about the interface, ``int udot dm = alpha etadot`` (Eq. 5),
``int r x udot dm = h etadot`` (Eq. 6) and ``int |udot|^2 dm = |etadot|^2``
(mass-normalised modes) gives [`kinetic_energy`][]. ``M = d^2 T / dv^2`` is Eq. (3)
without its two misprints (docs/model.md, "Mass matrix"): the omega-eta block of a fixed
appendage is ``skew(r_a) alpha + h`` (Eq. 3 prints ``h`` alone) and the V-theta block is
``axis x (m C r_c)`` (Eq. 3 prints zero). ``I_1`` in Eq. (8)-(9) is ``C I_1 C^T``.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._spacecraft import Spacecraft


def split_speeds(sc: Spacecraft, v: Float[Array, " n_v"]):
    """``v`` -> (V, omega, joint rates (J,), per-appendage modal rates)."""
    V, w = v[0:3], v[3:6]
    j = 6 + sc.n_joints
    thetadot = v[6:j]
    etadots = []
    for a in sc.appendages:
        etadots.append(v[j : j + a.n_modes])
        j += a.n_modes
    return V, w, thetadot, etadots


def kinetic_energy(
    sc: Spacecraft, theta: Float[Array, " J"], v: Float[Array, " n_v"]
) -> Float[Array, ""]:
    """Kinetic energy T(theta, v) [J], to first order in the modal amplitudes.

    **Arguments:**

    - `sc`: the [`Spacecraft`][].
    - `theta`: joint angles of the articulated appendages [rad], in appendage order.
    - `v`: generalised speeds (module docstring) [m/s, rad/s, sqrt(kg) m/s].

    **Returns:**

    The kinetic energy [J], a scalar.
    """
    V, w, thetadot, etadots = split_speeds(sc, v)
    bus = sc.bus
    T = (
        0.5 * bus.mass * (V @ V)
        + bus.mass * (V @ jnp.cross(w, bus.r_c))
        + 0.5 * (w @ bus.inertia @ w)
    )
    k = 0
    for a, etadot in zip(sc.appendages, etadots):
        if a.articulated:
            C = a.rotation(theta[k])
            W = w + a.axis * thetadot[k]
            k += 1
        else:
            C = a.mounting
            W = w
        u = V + jnp.cross(w, a.interface)  # velocity of the interface point
        m_rc = a.mass * (C @ a.r_c)  # first moment about the interface, bus frame
        I_a = C @ a.inertia @ C.T  # inertia about the interface, bus frame
        T = T + 0.5 * a.mass * (u @ u) + u @ jnp.cross(W, m_rc) + 0.5 * (W @ I_a @ W)
        T = T + u @ (C @ (a.alpha @ etadot)) + W @ (C @ (a.h @ etadot)) + 0.5 * (etadot @ etadot)
    return T


@eqx.filter_jit
def mass_matrix(sc: Spacecraft, theta: Float[Array, " J"]) -> Float[Array, "n_v n_v"]:
    """M(theta) = d^2 T / dv^2 (Tadikonda Eq. 3, corrected; see module docstring).

    Jit-compiled: called eagerly it is one program, not the fifty-odd small ones of its
    autodiff Hessian op by op, and inside a program ([`mass_matrix_series`][] evaluates it
    at five angles per joint) it is traced once."""
    v0 = jnp.zeros(sc.n_v, dtype=jnp.result_type(float, theta))
    M = jax.jacfwd(jax.grad(kinetic_energy, argnums=2), argnums=2)(sc, theta, v0)
    return 0.5 * (M + M.T)


def momenta(sc: Spacecraft, theta, v) -> Float[Array, " n_v"]:
    """Generalised momenta ``p = dT/dv = M(theta) v``."""
    return jax.grad(kinetic_energy, argnums=2)(sc, theta, v)


class MassMatrixSeries(eqx.Module):
    """``M(theta)`` as an exact trigonometric polynomial, for fast evaluation in the ODE.

    The kinetic energy is at most quadratic in each appendage's rotation
    ``C = I + sin(theta) k + (1 - cos(theta)) k^2``, and no term couples two joints, so

        M(theta) = base + sum_j [a1_j cos(theta_j) + b1_j sin(theta_j)
                                 + a2_j cos(2 theta_j) + b2_j sin(2 theta_j)]

    exactly. The coefficients come from [`mass_matrix`][] (the Hessian of the kinetic
    energy) sampled at five angles per joint (an exact discrete Fourier transform), so
    they stay differentiable with respect to every spacecraft parameter.
    """

    base: Float[Array, "n n"]
    coef: Float[Array, "J 4 n n"]
    """Per joint: cos, sin, cos 2, sin 2 coefficient matrices."""

    def __call__(self, theta: Float[Array, " J"]) -> Float[Array, "n n"]:
        return self.base + sum(_weighted(_harmonics(theta), self.coef))

    def derivative(self, theta: Float[Array, " J"]) -> Float[Array, "J n n"]:
        """``dM/dtheta_j`` for every joint."""
        c, s = jnp.cos(theta), jnp.sin(theta)
        c2, s2 = jnp.cos(2 * theta), jnp.sin(2 * theta)
        d = jnp.stack([-s, c, -2 * s2, 2 * c2], axis=1)
        terms = _weighted(d, self.coef)
        return jnp.stack(terms) if terms else jnp.zeros((0,) + self.base.shape, self.base.dtype)


def _weighted(weights, coef):
    """``[sum_k weights[j, k] coef[j, k] for each joint j]``, as elementwise products and
    sums. XLA fuses them into one loop; the equivalent ``einsum`` becomes a ``dot_general``
    that the CPU backend runs far slower for these shapes, most of all under ``vmap`` over
    the 13 parameter tangents of ``M(theta)`` (``benchmarks/field_cost.py`` times the field
    with its tangents)."""
    return [
        sum(weights[j, k] * coef[j, k] for k in range(coef.shape[1])) for j in range(coef.shape[0])
    ]


def _harmonics(theta):
    return jnp.stack(
        [jnp.cos(theta), jnp.sin(theta), jnp.cos(2 * theta), jnp.sin(2 * theta)], axis=1
    )


def mass_matrix_series(sc: Spacecraft) -> MassMatrixSeries:
    """Fourier coefficients of ``M(theta)`` (see [`MassMatrixSeries`][])."""
    J = sc.n_joints
    zero = jnp.zeros(J)
    M0 = mass_matrix(sc, zero)
    if J == 0:
        return MassMatrixSeries(base=M0, coef=jnp.zeros((0, 4) + M0.shape))
    angles = 2 * jnp.pi * jnp.arange(5) / 5
    coefs = []
    for j in range(J):
        Ms = jnp.stack([mass_matrix(sc, zero.at[j].set(a)) for a in angles])
        h = _harmonics(angles)  # (5, 4)
        coefs.append(0.4 * jnp.einsum("kq,kab->qab", h, Ms))
    coef = jnp.stack(coefs)
    # At theta = 0 the harmonic part is sum_j (a1_j + a2_j).
    base = M0 - jnp.sum(coef[:, 0] + coef[:, 2], axis=0)
    return MassMatrixSeries(base=base, coef=coef)
