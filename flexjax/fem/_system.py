"""System level (Nguyen & Hughes Section 2): bus plus appendages from component modes.

Hybrid coordinates x = (V, omega, q_1, ..., q_k): bus-origin velocity and angular
velocity (bus frame) and the constrained modal amplitudes of each appendage. The
appendage with interface point r_i (bus frame) and rotation C_i (appendage to bus)
contributes (the kinetic energy to second order, as GOES-8 Eq. 3; see docs/model.md,
"Finite-element component modes"):

    M_rr += T_i^T M6_i T_i,   L_i = [alpha_i, h_i] T_i,   T_i = [[C^T, -C^T r_i^x], [0, C^T]]

so its w-q block is r_i^x C alpha + C h. K = diag(0_6, omega_j^2). Then:

- unconstrained (free-free) system modes: the eigenproblem of (K, M) (Section 2.4);
  the constrained frequencies omega_j are lower, interlacing (Appendix C);
- inertance (Eq. 67-68, 83): s^2 M_e(s) x_r = f with M_e(s) = M_rr - sum_j s^2 l_j l_j^T /
  (s^2 + omega_j^2), l_j the coupling rows;
- modal gains (Section 2.6.1, Eq. 69): [s^2 M_e(s)]^-1 = M_rr^-1 / s^2 +
  sum_i K_i / (s^2 + Omega_i^2), K_i = psi_i,r psi_i,r^T from the mass-normalised
  unconstrained modes psi_i (rigid block psi_i,r);
- stored angular momentum h_s (Section 2.5, Appendix G): the gyroscopic term
  -h_s^x omega in the rotational equation, M x'' + G x' + K x = 0.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp

from ._eigen import frequencies_hz, generalized_eigh
from ._elements import rigid_body_mass, skew

__all__ = [
    "ComponentAppendage",
    "HybridSystem",
    "hybrid_system",
    "unconstrained_modes",
    "inertance",
    "modal_gains",
    "gyroscopic_frequencies",
]


class ComponentAppendage(eqx.Module):
    """An appendage as the system sees it (component data in its own frame).

    mass [kg]; r_c (3,) centre of mass from the interface [m]; inertia (3, 3) about the
    interface [kg m^2]; interface (3,) interface point from the bus origin, bus frame
    [m]; rotation (3, 3) appendage-to-bus components; alpha (N, 3) [sqrt(kg)];
    h (N, 3) [sqrt(kg) m]; omega2 (N,) constrained eigenvalues [rad^2/s^2].
    """

    mass: jnp.ndarray
    r_c: jnp.ndarray
    inertia: jnp.ndarray
    interface: jnp.ndarray
    rotation: jnp.ndarray
    alpha: jnp.ndarray
    h: jnp.ndarray
    omega2: jnp.ndarray


class HybridSystem(eqx.Module):
    """M (6+N, 6+N), K (6+N, 6+N) in (V, omega, q); M_rr = M[:6, :6] is the rigid mass."""

    M: jnp.ndarray
    K: jnp.ndarray


def _to_bus(app: ComponentAppendage):
    C = jnp.asarray(app.rotation)
    Z = jnp.zeros((3, 3))
    T = jnp.block([[C.T, -C.T @ skew(app.interface)], [Z, C.T]])
    I_c = app.inertia + app.mass * skew(app.r_c) @ skew(app.r_c)  # about the centre of mass
    M6 = rigid_body_mass(app.mass, app.r_c, I_c)
    L = jnp.concatenate([app.alpha, app.h], axis=1) @ T
    return T.T @ M6 @ T, L


def hybrid_system(bus_mass, bus_r_c, bus_inertia, appendages) -> HybridSystem:
    """Assemble the hybrid-coordinate M, K of bus + appendages (all held at angle 0).

    bus_mass [kg]; bus_r_c (3,) [m] from the bus origin; bus_inertia (3, 3) about the
    bus origin [kg m^2]; appendages: a sequence of `ComponentAppendage`.
    """
    I_c = jnp.asarray(bus_inertia) + bus_mass * skew(bus_r_c) @ skew(bus_r_c)
    Mrr = rigid_body_mass(bus_mass, bus_r_c, I_c)
    Ls, w2 = [], []
    for app in appendages:
        M6, L = _to_bus(app)
        Mrr = Mrr + M6
        Ls.append(L)
        w2.append(app.omega2)
    L = jnp.concatenate(Ls, axis=0)
    n = L.shape[0]
    M = jnp.block([[Mrr, L.T], [L, jnp.eye(n)]])
    K = jnp.zeros((6 + n, 6 + n)).at[6:, 6:].set(jnp.diag(jnp.concatenate(w2)))
    return HybridSystem(M=M, K=K)


def unconstrained_modes(system: HybridSystem):
    """Free-free system modes: (frequency_hz (6+N,), psi (6+N, 6+N)), psi^T M psi = 1.

    The first six are the rigid-body modes (frequency ~ 0).
    """
    lam, psi = generalized_eigh(system.K, system.M)
    return frequencies_hz(lam), psi


def inertance(system: HybridSystem, s):
    """M_e(s) (6, 6) from the constrained modes: M_rr - sum_j s^2 l_j l_j^T / (s^2 + w_j^2)."""
    Mrr = system.M[:6, :6]
    L = system.M[6:, :6]
    w2 = jnp.diag(system.K)[6:]
    g = s**2 / (s**2 + w2)
    return Mrr - (L.T * g) @ L


def modal_gains(system: HybridSystem):
    """Unconstrained frequencies [Hz] and modal gain matrices K_i (6, 6) of the flexible modes.

    Returns (frequency_hz (N,), gains (N, 6, 6)); see the module docstring for the
    expansion they satisfy (Eq. 64-70 of the report, with translations included).
    """
    f, psi = unconstrained_modes(system)
    r = psi[:6, 6:]
    return f[6:], jnp.einsum("ik,jk->kij", r, r)


def gyroscopic_frequencies(system: HybridSystem, h_s):
    """Natural frequencies [Hz] with stored angular momentum h_s (3,) [N m s], bus frame.

    Solves M x'' + G x' + K x = 0 with G = -h_s^x on the bus rotation block (Eq. 32) as
    a first-order eigenproblem; returns the non-negative frequencies, ascending
    (2 (6+N) eigenvalues give 6+N frequencies; zero ones are the remaining rigid modes).
    """
    n = system.M.shape[0]
    G = jnp.zeros((n, n)).at[3:6, 3:6].set(-skew(jnp.asarray(h_s)))
    Minv = jnp.linalg.inv(system.M)
    A = jnp.block([[jnp.zeros((n, n)), jnp.eye(n)], [-Minv @ system.K, -Minv @ G]])
    ev = jnp.linalg.eigvals(A)
    f = jnp.sort(jnp.abs(ev.imag)) / (2 * jnp.pi)
    return f[::2]
