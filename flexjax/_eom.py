"""Equations of motion, Tadikonda Eq. (13), in Boltzmann-Hamel form.

``V`` and ``omega`` are body-frame quasi-velocities, so with ``p = M(theta) v``:

    dp_V/dt + omega x p_V                = 0
    dp_w/dt + omega x p_w + V x p_V      = 0
    dp_theta/dt - dT/dtheta              = U            (the motors, Eq. 14)
    dp_eta/dt + D etadot + K eta         = 0

so ``M vdot = U - D etadot - K eta - G(q, v)`` with ``G = (dM/dtheta thetadot) v +
(omega x p_V, omega x p_w + V x p_V, -dT/dtheta, 0)``; all of ``M``, ``dM/dtheta
thetadot v`` and ``dT/dtheta`` come from [`kinetic_energy`][] by autodiff.

State vector (flat, float64) ``y = (R, q, theta - theta0, eta, V, omega, thetadot, etadot)``:
``R`` [m] inertial position of the bus origin; ``q`` unit quaternion (scalar first) of
the bus attitude; joint angles as offsets from their start ``theta0`` [rad] (kept small
so that relative tolerances act on the microradian motion); modal amplitudes
[sqrt(kg) m]; then the speeds ``v``.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._dense import spd_inverse
from ._kinematics import quat_rate, quat_to_matrix
from ._mass_matrix import MassMatrixSeries, kinetic_energy, mass_matrix, mass_matrix_series
from ._spacecraft import Spacecraft


class StateLayout(eqx.Module):
    """Index ranges of the flat state vector for a given spacecraft."""

    n_joints: int = eqx.field(static=True)
    n_modes: int = eqx.field(static=True)

    @classmethod
    def of(cls, sc: Spacecraft) -> StateLayout:
        return cls(n_joints=sc.n_joints, n_modes=sc.n_modes)

    @property
    def n_q(self) -> int:
        return 7 + self.n_joints + self.n_modes

    @property
    def n_v(self) -> int:
        return 6 + self.n_joints + self.n_modes

    @property
    def size(self) -> int:
        return self.n_q + self.n_v

    def unpack(self, y):
        J, N = self.n_joints, self.n_modes
        R, q = y[0:3], y[3:7]
        dtheta = y[7 : 7 + J]
        eta = y[7 + J : 7 + J + N]
        v = y[self.n_q :]
        return R, q, dtheta, eta, v

    def pack(self, R, q, dtheta, eta, v):
        return jnp.concatenate([R, q, dtheta, eta, v])


def rest_state(sc: Spacecraft, dtype=float) -> Float[Array, " n"]:
    """Everything at rest, attitude at identity, joints at their start angle."""
    lay = StateLayout.of(sc)
    y = jnp.zeros(lay.size, dtype=dtype)
    return y.at[3].set(1.0)


def modal_stiffness_damping(sc: Spacecraft):
    """(K diag, D diag) of all modal coordinates, concatenated in appendage order."""
    if sc.n_modes == 0:
        z = jnp.zeros(0)
        return z, z
    K = jnp.concatenate([a.stiffness for a in sc.appendages])
    D = jnp.concatenate([a.damping for a in sc.appendages])
    return K, D


def motor_torques(sc: Spacecraft, dtheta_rel, thetadot):
    """Eq. (14) for every joint: ``-[Omega^2 e + 2 zeta Omega thetadot] I`` [N m], where
    ``e = theta - theta_hat`` [rad]."""
    if sc.n_joints == 0:
        return jnp.zeros(0)
    om = jnp.stack([a.motor.omega for a in sc.articulated])
    ze = jnp.stack([a.motor.zeta for a in sc.articulated])
    inertia = jnp.stack([a.motor.inertia for a in sc.articulated])
    return -(om**2 * dtheta_rel + 2 * ze * om * thetadot) * inertia


def generalised_forces(
    sc: Spacecraft, theta, v, eta, motor_dtheta_rel, *, motor: bool, damping: bool
):
    """Right-hand side ``M vdot = f``: ``f = U - D etadot - K eta - G(q, v)``."""
    J = sc.n_joints
    V, w = v[0:3], v[3:6]
    thetadot = v[6 : 6 + J]
    etadot = v[6 + J :]
    grad_v = jax.grad(kinetic_energy, argnums=2)
    p = grad_v(sc, theta, v)
    # (dM/dtheta thetadot) v = d/dtheta (M v) . thetadot
    if J:
        _, Mdot_v = jax.jvp(lambda th: grad_v(sc, th, v), (theta,), (thetadot,))
        dT_dtheta = jax.grad(kinetic_energy, argnums=1)(sc, theta, v)
    else:
        Mdot_v = jnp.zeros_like(v)
        dT_dtheta = jnp.zeros(0, v.dtype)
    pV, pw = p[0:3], p[3:6]
    G = Mdot_v + jnp.concatenate(
        [jnp.cross(w, pV), jnp.cross(w, pw) + jnp.cross(V, pV), -dT_dtheta, jnp.zeros_like(etadot)]
    )
    K, D = modal_stiffness_damping(sc)
    f_modes = -K * eta - (D * etadot if damping else 0.0)
    U = motor_torques(sc, motor_dtheta_rel, thetadot) if (motor and J) else jnp.zeros(J, v.dtype)
    return jnp.concatenate([jnp.zeros(6, v.dtype), U, f_modes]) - G


class StepSchedule(eqx.Module):
    """Times at which each motor's commanded angle steps (``theta_hat`` += step) [s].

    ``times[k]`` are joint ``k``'s step times, sorted; the same floats are handed to the
    integrator as jump times, so that the count of steps taken at or before ``t``
    (``count``) is exact on either side of every jump.
    """

    times: tuple[Float[Array, " S"], ...]

    def count(self, t) -> Float[Array, " J"]:
        if not self.times:
            return jnp.zeros(0)
        # The number of steps at or before t, as a masked sum: searchsorted (side="right")
        # gives the same count but costs about half as much as the whole vector field.
        return jnp.stack([jnp.sum(ts <= t) for ts in self.times]).astype(jnp.result_type(float))

    def all_times(self):
        return jnp.sort(jnp.concatenate(self.times)) if self.times else None


def periodic_schedule(sc: Spacecraft, first_step, n_steps: int) -> StepSchedule:
    """Steps of every motor at ``first_step + k * period``, ``k = 0 .. n_steps - 1`` [s].

    ``first_step`` may be traced (a stepping phase to sweep or fit); ``n_steps`` is static.
    """
    first_step = jnp.asarray(first_step, dtype=float)
    k = jnp.arange(max(int(n_steps), 1), dtype=float)
    return StepSchedule(times=tuple(first_step + k * float(a.motor.period) for a in sc.articulated))


def make_schedule(sc: Spacecraft, t0: float, t1: float, first_step: float = 0.0) -> StepSchedule:
    """Steps of every motor at ``first_step + k * period`` covering [t0, t1] (floats)."""
    periods = [float(a.motor.period) for a in sc.articulated] or [1.0]
    n = int((t1 - first_step) // min(periods)) + 2
    return periodic_schedule(sc, first_step, n)


def _schur_inverse(M: Float[Array, "n n"], n_rigid: int):
    """``(S^{-1}, B)`` of ``M = [[A, B], [B^T, I]]``: ``S = A - B B^T`` inverted by
    unrolled Gauss-Jordan ([`spd_inverse`][])."""
    A, B = M[:n_rigid, :n_rigid], M[:n_rigid, n_rigid:]
    return spd_inverse(A - B @ B.T), B


def _apply_schur(S_inv, B, f):
    """``M^{-1} f`` from [`_schur_inverse`][] for ``f`` of shape ``(n,)`` or ``(k, n)``."""
    n_rigid = S_inv.shape[0]
    f_r, f_f = f[..., :n_rigid], f[..., n_rigid:]
    x_r = (f_r - f_f @ B.T) @ S_inv.T
    return jnp.concatenate([x_r, f_f - x_r @ B], axis=-1)


@functools.partial(jax.custom_jvp, nondiff_argnums=(2,))
def solve_mass_matrix(M: Float[Array, "n n"], f: Float[Array, " n"], n_rigid: int):
    """``M^{-1} f`` using the structure of the mass matrix: its modal block is the identity
    (mass-normalised component modes, the ``etadot @ etadot / 2`` of
    [`kinetic_energy`][]), so with ``M = [[A, B], [B^T, I]]`` (``A`` for the ``n_rigid``
    bus and joint speeds)

        x_r = S^{-1} (f_r - B f_f),   x_f = f_f - B^T x_r,   S = A - B B^T,

    and only the ``n_rigid x n_rigid`` positive definite Schur complement ``S`` (7 x 7 for
    GOES-8) is inverted, by unrolled Gauss-Jordan ([`spd_inverse`][]): fused XLA loops
    instead of LAPACK calls, whose fixed cost (and allocations) is large for such small
    systems (with a 14 x 14 LU in the field, OpenBLAS takes a large share of a
    simulation's run time under ``perf``). Equal to ``jnp.linalg.solve(M, f)`` to
    rounding (``tests/flexjax/test_mass_matrix.py``).

    Differentiated by ``d(M^{-1} f) = M^{-1} (df - dM M^{-1} f)`` with the same ``S^{-1}``:
    under ``vmap`` (the 13 parameter tangents of a Jacobian) the tangents are one matrix
    product with it, not 13 eliminations.
    """
    S_inv, B = _schur_inverse(M, n_rigid)
    return _apply_schur(S_inv, B, f)


@solve_mass_matrix.defjvp
def _solve_mass_matrix_jvp(n_rigid, primals, tangents):
    M, f = primals
    dM, df = tangents
    S_inv, B = _schur_inverse(M, n_rigid)
    x = _apply_schur(S_inv, B, f)
    return x, _apply_schur(S_inv, B, df - dM @ x)


class Dynamics(eqx.Module):
    """The vector field ``dy/dt = f(t, y)`` of Eq. (13) with the stepper motors of Eq. (14).

    A Module, so that the spacecraft parameters are visible to diffrax's adjoints. The
    mass matrix is evaluated through its exact Fourier series ([`MassMatrixSeries`][],
    derived from the kinetic energy); [`generalised_forces`][] is the definition it is
    tested against.
    """

    spacecraft: Spacecraft
    theta0: Float[Array, " J"]
    """Joint angles at the start [rad] (the state holds offsets from these)."""
    schedule: StepSchedule
    series: MassMatrixSeries
    K: Float[Array, " N"]
    D: Float[Array, " N"]
    motor: bool = eqx.field(static=True, default=True)
    """Motor torque on (PD joint). Off: the joints are free (conservation checks)."""
    damping: bool = eqx.field(static=True, default=True)
    """Modal damping on."""

    def __init__(self, spacecraft, theta0, schedule, *, motor=True, damping=True):
        self.spacecraft = spacecraft
        self.theta0 = jnp.asarray(theta0, dtype=float)
        self.schedule = schedule
        self.series = mass_matrix_series(spacecraft)
        self.K, self.D = modal_stiffness_damping(spacecraft)
        self.motor = motor
        self.damping = damping

    def __call__(self, t, y, args=None):
        # One trace of the field for all its uses in a program (the solver's stages, its
        # Jacobian, the steady state): a nested jit is traced once per argument shapes and
        # its jaxpr reused, and the lowering emits one function for all its calls.
        return _vector_field(self, jnp.asarray(t, dtype=y.dtype), y)

    def field(self, t, y):
        """The vector field itself (what ``__call__`` evaluates, not wrapped in a jit)."""
        sc = self.spacecraft
        lay = StateLayout.of(sc)
        R, q, dtheta, eta, v = lay.unpack(y)
        J = sc.n_joints
        theta = self.theta0 + dtheta
        V, w = v[0:3], v[3:6]
        thetadot, etadot = v[6 : 6 + J], v[6 + J :]
        M = self.series(theta)
        p = M @ v
        pV, pw = p[0:3], p[3:6]
        if J:
            dM = self.series.derivative(theta)  # (J, n, n)
            dMv = dM @ v
            Mdot_v = thetadot @ dMv
            dT_dtheta = 0.5 * (dMv @ v)
        else:
            Mdot_v = jnp.zeros_like(v)
            dT_dtheta = jnp.zeros(0, v.dtype)
        G = Mdot_v + jnp.concatenate(
            [
                jnp.cross(w, pV),
                jnp.cross(w, pw) + jnp.cross(V, pV),
                -dT_dtheta,
                jnp.zeros_like(etadot),
            ]
        )
        f_modes = -self.K * eta - (self.D * etadot if self.damping else 0.0)
        if J and self.motor:
            steps = jnp.stack([a.motor.step for a in sc.articulated])
            e = dtheta - steps * self.schedule.count(t)
            U = motor_torques(sc, e, thetadot)
        else:
            U = jnp.zeros(J, v.dtype)
        f = jnp.concatenate([jnp.zeros(6, v.dtype), U, f_modes]) - G
        vdot = solve_mass_matrix(M, f, 6 + J)
        Rdot = quat_to_matrix(q) @ V
        qdot = quat_rate(q, w)
        return jnp.concatenate([Rdot, qdot, v[6:], vdot])

    def reference(self, t, y):
        """The same vector field with every term by autodiff of the kinetic energy (slow)."""
        sc = self.spacecraft
        lay = StateLayout.of(sc)
        R, q, dtheta, eta, v = lay.unpack(y)
        theta = self.theta0 + dtheta
        J = sc.n_joints
        if J:
            steps = jnp.stack([a.motor.step for a in sc.articulated])
            e = dtheta - steps * self.schedule.count(t)
        else:
            e = dtheta
        f = generalised_forces(sc, theta, v, eta, e, motor=self.motor, damping=self.damping)
        vdot = jnp.linalg.solve(mass_matrix(sc, theta), f)
        return jnp.concatenate([quat_to_matrix(q) @ v[0:3], quat_rate(q, v[3:6]), v[6:], vdot])


@eqx.filter_jit
def _vector_field(dyn: Dynamics, t, y):
    return dyn.field(t, y)


def invariants(sc: Spacecraft, theta0, y, K_on: bool = True):
    """Inertial linear momentum [N s], inertial angular momentum about the inertial origin
    [N m s] and energy T + eta^T K eta / 2 [J] of a state (motor spring energy excluded)."""
    lay = StateLayout.of(sc)
    R, q, dtheta, eta, v = lay.unpack(y)
    theta = theta0 + dtheta
    M = mass_matrix(sc, theta)
    p = M @ v
    C = quat_to_matrix(q)
    R_b = C.T @ R
    P = C @ p[0:3]
    H = C @ (p[3:6] + jnp.cross(R_b, p[0:3]))
    K, _ = modal_stiffness_damping(sc)
    E = 0.5 * v @ p + (0.5 * eta @ (K * eta) if K_on else 0.0)
    return P, H, E
