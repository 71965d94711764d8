"""Linearised dynamics about rest at fixed joint angles: system modes (Tadikonda Table 4)
and the flexible state-space model used for the periodic steady state.

At rest the nonlinear terms ``G(q, v)`` are quadratic in the speeds, so the linear model
is ``M(theta) vdot + D qdot + K q = U`` with the same mass matrix as the simulation. With
zero total momentum the 6 rigid-body speeds follow the flexible ones,
``(V, omega) = -M_rr^-1 M_rf v_f``, and the flexible coordinates
``x_f = (joint angles, modal amplitudes)`` obey ``M_eff xddot + D_f xdot + K_f x = 0``
with ``M_eff = M_ff - M_fr M_rr^-1 M_rf``.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._eom import modal_stiffness_damping
from ._mass_matrix import mass_matrix
from ._spacecraft import Spacecraft


def _joint_stiffness_damping(sc: Spacecraft):
    if sc.n_joints == 0:
        z = jnp.zeros(0)
        return z, z
    om = jnp.stack([a.motor.omega for a in sc.articulated])
    ze = jnp.stack([a.motor.zeta for a in sc.articulated])
    inertia = jnp.stack([a.motor.inertia for a in sc.articulated])
    return om**2 * inertia, 2 * ze * om * inertia


class FlexibleModel(eqx.Module):
    """Second-order model of the flexible coordinates with zero total momentum.

    ``M_eff xddot + D xdot + K x = B_u u`` where ``u`` are the commanded joint angles
    (motor PD law) and ``x = (theta - theta0, eta)``.
    """

    M_eff: Float[Array, "n n"]
    """Effective mass matrix of the flexible coordinates [kg m^2, sqrt(kg) m, ...]."""
    K: Float[Array, " n"]
    """Diagonal stiffness: joint PD stiffness then modal stiffness."""
    D: Float[Array, " n"]
    """Diagonal damping: joint PD damping then modal damping."""
    rigid_from_flexible: Float[Array, "6 n"]
    """``(V, omega) = rigid_from_flexible @ xdot`` under zero total momentum."""
    n_joints: int = eqx.field(static=True)

    def state_matrix(self) -> Float[Array, "2n 2n"]:
        """``A`` of ``zdot = A z`` with ``z = (x, xdot)``, input held at zero."""
        n = self.K.shape[0]
        MinvK = jnp.linalg.solve(self.M_eff, jnp.diag(self.K))
        MinvD = jnp.linalg.solve(self.M_eff, jnp.diag(self.D))
        return jnp.block([[jnp.zeros((n, n)), jnp.eye(n)], [-MinvK, -MinvD]])


def flexible_model(
    sc: Spacecraft, theta: Float[Array, " J"], *, locked: bool = False
) -> FlexibleModel:
    """Linear flexible model at joint angles ``theta`` [rad].

    With ``locked=True`` the joints are clamped (not degrees of freedom): Table 4's case.
    """
    M = mass_matrix(sc, theta)
    J = sc.n_joints
    Km, Dm = modal_stiffness_damping(sc)
    Kj, Dj = _joint_stiffness_damping(sc)
    if locked:
        idx = jnp.concatenate([jnp.arange(6), jnp.arange(6 + J, sc.n_v)])
        M = M[jnp.ix_(idx, idx)]
        K, D, nj = Km, Dm, 0
    else:
        K, D, nj = jnp.concatenate([Kj, Km]), jnp.concatenate([Dj, Dm]), J
    Mrr, Mrf, Mff = M[:6, :6], M[:6, 6:], M[6:, 6:]
    X = jnp.linalg.solve(Mrr, Mrf)
    M_eff = Mff - Mrf.T @ X
    return FlexibleModel(
        M_eff=0.5 * (M_eff + M_eff.T), K=K, D=D, rigid_from_flexible=-X, n_joints=nj
    )


class SystemModes(eqx.Module):
    """Undamped system modes of the linearised spacecraft."""

    frequencies_hz: Float[Array, " n"]
    """Nonzero natural frequencies [Hz], ascending."""
    shapes: Float[Array, "n_v n"]
    """Mode shapes in the generalised coordinates (rigid part from zero momentum), each
    normalised to unit modal mass."""
    labels: tuple[str, ...] = eqx.field(static=True)
    """Generalised coordinates of the rows of ``shapes``."""
    dominant: tuple[str, ...] = eqx.field(static=True)
    """For each mode, the flexible coordinate with the largest share of its kinetic energy."""


def system_modes(sc: Spacecraft, theta, *, locked: bool = True) -> SystemModes:
    """Natural frequencies and mode shapes, joints locked (Table 4) or on their motors.

    The six rigid-body modes (zero frequency) are removed by the zero-momentum reduction.
    """
    import numpy as np

    theta = jnp.atleast_1d(jnp.asarray(theta, dtype=float))
    fm = flexible_model(sc, theta, locked=locked)
    L = jnp.linalg.cholesky(fm.M_eff)
    Linv = jnp.linalg.inv(L)
    S = Linv @ jnp.diag(fm.K) @ Linv.T
    lam, Y = jnp.linalg.eigh(0.5 * (S + S.T))
    Phi = Linv.T @ Y  # M_eff-normalised
    freqs = jnp.sqrt(jnp.clip(lam, 0.0)) / (2 * jnp.pi)
    shapes = jnp.concatenate([fm.rigid_from_flexible @ Phi, Phi], axis=0)
    flex_labels = (
        () if locked else tuple(f"{n}.theta" for n in sc.joint_labels())
    ) + sc.mode_labels()
    labels = ("V.x", "V.y", "V.z", "omega.x", "omega.y", "omega.z") + flex_labels
    share = np.asarray(Phi * (fm.M_eff @ Phi))
    dominant = tuple(flex_labels[int(np.argmax(share[:, k]))] for k in range(share.shape[1]))
    return SystemModes(frequencies_hz=freqs, shapes=shapes, labels=labels, dominant=dominant)
