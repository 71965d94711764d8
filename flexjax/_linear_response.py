"""The exact linear fast path: state space, frequency response and the exact periodic
steady-state response to the stepping, without time-stepping an ODE.

**Model.** At flight amplitudes (microradians) the response is linear about the start
angle. [`flexible_model`][] gives, from the same mass matrix as the simulation (autodiff of
the kinetic energy) and the same motor law (Eq. 14), the zero-momentum model of the
flexible coordinates ``x = (theta - theta0, eta)``:

    M_eff xddot + D xdot + K x = K_J u,        (V, omega) = rigid_from_flexible @ xdot,

with ``u`` the commanded joint angle offsets ``theta_hat - theta0`` and ``K_J`` the joint
PD stiffness columns. The bus rate ``omega = R xdot`` (``R`` = rows 3-5 of
``rigid_from_flexible``) integrates exactly to ``phi = R (x - x(0))``: under zero total
momentum the small-angle attitude is a fixed linear function of the configuration. So the
rigid-body "drift" is no integrator: each step moves the joint by ``delta`` and turns the
bus by ``R e_theta delta`` (a staircase, which looks like a ramp), and the state-space
model has no zero eigenvalue (``A`` is nonsingular: motor and modal stiffness).

**Steady state, exact discretisation (why not harmonic synthesis).** Between steps the
commanded angle is constant, so the relative state ``w = (x - u e_theta, xdot)`` obeys
``w' = A w`` exactly; a step subtracts ``delta e_theta``. On the periodic orbit ``w = z*``
just before every step ([`periodic_flexible_state`][]), hence ``w(tau) = expm(A tau) z+``
with ``z+ = z* - delta e_theta`` at ``tau`` after a step. This is exact at any sampling
rate, costs a few small matrix exponentials, and differentiates through ``expm`` and
matrix products only (no eigenvectors, whose JAX derivatives are not implemented). A
harmonic synthesis would need about ``1/sqrt(tol)`` harmonics (the staircase's
coefficients fall as ``1/k``, the attitude's as ``1/k^3``) and is exact only in the limit.

Sample ``n`` (time ``n / fs``) after the step at ``S_m = phase + m T`` has
``tau = eps_m + j / fs`` with ``eps_m = n0_m / fs - S_m`` in ``[0, 1/fs)``, ``n0_m`` the
first sample at or after ``S_m`` and ``j = n - n0_m``. So

    w(tau_n) = Ad^j expm(A eps_m) z+,    Ad = expm(A / fs):

one ``expm`` per step in the record, and the powers ``C Ad^j`` (``j <= fs T``) by
repeated doubling, then a gather. ``phase`` enters only through ``eps_m`` (smoothly) and the
integer bookkeeping ``n0_m``; across a sample landing on a step the attitude is continuous,
so the derivative with respect to the phase is that of the continuous response.

**Semantics** are those of ``simulate(sc, theta0, start="steady", phase_s=...)``: samples
at ``k / fs``, ``k = 0 .. round(duration * fs) - 1``; steps at ``phase_s + k T``; the state
just before the step at ``phase_s - T`` (or ``0`` when ``phase_s = 0``) is ``z*``; attitude
relative to ``t = 0``. The linear path differs from the nonlinear simulation by (i) the
slow change of ``M(theta)`` as the array turns (0.007 deg a step) and (ii) second-order
kinematics (rotation vector versus the integral of the rate); see ``tests/test_linear.py``
and ``benchmarks/README_linear.md`` for the measured size.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np
from jaxtyping import Array, Complex, Float

from ._linearise import flexible_model
from ._simulate import _sample_times_np
from ._spacecraft import Spacecraft
from ._steady import step_period

__all__ = ["LinearResponse", "linear_steady_response", "state_space", "frequency_response"]


class LinearResponse(eqx.Module):
    """What [`linear_steady_response`][] returns (the fields of a [`Simulation`][] that the
    linear path can give)."""

    t: Float[Array, " n"]
    """Sample times [s], ``k / fs`` from 0."""
    attitude: Float[Array, "n 3"]
    """Roll, pitch, yaw [rad]: small rotation angles of the bus relative to ``t = 0``
    (bus-frame components), the linear counterpart of ``Simulation.attitude``."""

    @property
    def attitude_urad(self) -> Float[Array, "n 3"]:
        return self.attitude * 1e6


def _theta(sc: Spacecraft, theta0_rad) -> Float[Array, " J"]:
    theta0 = jnp.atleast_1d(jnp.asarray(theta0_rad, dtype=float))
    if theta0.shape != (sc.n_joints,):
        raise ValueError(f"theta0 needs one angle per joint ({sc.n_joints}), got {theta0.shape}")
    return theta0


def _steps(sc: Spacecraft) -> Float[Array, " J"]:
    return jnp.stack([a.motor.step for a in sc.articulated])


def state_space(sc: Spacecraft, theta0_rad) -> tuple[Array, Array, Array, Array]:
    """Continuous-time state-space model ``z' = A z + B u``, ``y = C z + D u`` about rest at
    joint angles ``theta0_rad`` [rad], with zero total momentum.

    - state ``z = (x, xdot)``, ``x = (theta - theta0 [rad], eta [sqrt(kg) m])``: joint angle
      offsets then modal amplitudes in [`StateLayout`][] order, then their rates; size
      ``2 n``, ``n = n_joints + n_modes``;
    - input ``u`` (``n_joints``): commanded joint angle offsets ``theta_hat - theta0`` [rad]
      (the stepper motor's PD law, Eq. 14, acts on ``theta - theta_hat``);
    - output ``y`` (3): roll, pitch, yaw **angles** [rad] of the bus relative to the
      attitude it has at ``x = 0`` (small rotation angles, bus frame). Attitude relative to
      ``t = 0`` is ``C (z(t) - z(0))``. The rates are ``C A z + C B u`` (``C B = 0``).
    - ``D = 0`` (3, n_joints).

    ``A`` is [`FlexibleModel.state_matrix`][], ``B = (0; M_eff^-1 K_J)``, ``C = (R, 0)``
    with ``R`` the bus-rate rows of ``rigid_from_flexible``. All come from the mass matrix
    (autodiff of the kinetic energy) and the motor parameters; differentiable.
    """
    theta0 = _theta(sc, theta0_rad)
    fm = flexible_model(sc, theta0, locked=False)
    A = fm.state_matrix()
    n, J = fm.K.shape[0], sc.n_joints
    KJ = jnp.zeros((n, J)).at[jnp.arange(J), jnp.arange(J)].set(fm.K[:J])
    B = jnp.concatenate([jnp.zeros((n, J)), jnp.linalg.solve(fm.M_eff, KJ)], axis=0)
    C = jnp.concatenate([fm.rigid_from_flexible[3:6], jnp.zeros((3, n))], axis=1)
    return A, B, C, jnp.zeros((3, J))


def frequency_response(
    sc: Spacecraft, theta0_rad, f_hz, *, joint: int | None = None
) -> Complex[Array, "nf 3"]:
    """Transfer function ``H(i 2 pi f) = C (i 2 pi f I - A)^-1 B`` from the commanded joint
    angle to roll, pitch, yaw [rad/rad] at frequencies ``f_hz`` [Hz] ((nf,) -> (nf, 3)).

    ``joint``: which joint's command (index into ``sc.articulated``); ``None`` (default)
    drives every joint with the same commanded angle (GOES-8 has one).

    ``H(0) = R e_theta`` is finite: the bus counter-rotation per radian of array rotation.
    The motor step is a staircase ``u(t) = delta sum_k 1(t - t_k)``, steps every ``T``:
    one step's response is the inverse Laplace transform of ``H(s) delta / s``, and the
    periodic steady state is the ramp ``H(0) delta t / T`` plus harmonics at ``f_k = k/T``
    with complex amplitudes ``H(i 2 pi f_k) delta / (i 2 pi k)`` (``x(t) = sum_k c_k
    exp(i 2 pi f_k (t - t_0))`` over ``k != 0``, ``c_{-k} = conj(c_k)``), i.e. real
    amplitude ``|H(i 2 pi f_k)| delta / (pi k)``.
    """
    A, B, C, _ = state_space(sc, theta0_rad)
    b = jnp.sum(B, axis=1) if joint is None else B[:, joint]
    s = 2j * jnp.pi * jnp.atleast_1d(jnp.asarray(f_hz, dtype=float))
    eye = jnp.eye(A.shape[0], dtype=complex)
    X = jax.vmap(lambda sk: jnp.linalg.solve(sk * eye - A, b.astype(complex)))(s)
    return X @ C.T.astype(complex)


def _output_powers(C: Array, Ad: Array, count: int) -> Array:
    """``C Ad^j`` for ``j = 0 .. count - 1`` (count, 3, 2n) by repeated doubling:
    log2(count) batched products, differentiable."""
    rows = C[None]
    power = Ad  # Ad^(len(rows))
    while rows.shape[0] < count:
        rows = jnp.concatenate([rows, rows @ power], axis=0)
        power = power @ power
    return rows[:count]


def _step_grid(duration_s: float, fs_hz: float, T: float):
    """Static bookkeeping of the steps ``S_m = phase + m T``, ``m = -1 .. m_hi``.

    In sample units ``m T fs = i_m + f_m`` (integer ``i_m``, fraction ``f_m`` in [0, 1),
    snapped to 0 within 1e-9 so that fs T = 169 counts as an integer). Returns ``m``,
    ``i_m``, the distinct fractions and the index of each step's fraction among them.
    """
    t_end = (int(round(duration_s * fs_hz)) - 1) / fs_hz
    m = np.arange(-1, int(math.floor(t_end / T)) + 2)
    x = m * (T * fs_hz)
    i = np.floor(x)
    f = x - i
    up = f > 1 - 1e-9
    i, f = np.where(up, i + 1, i), np.where(up | (f < 1e-9), 0.0, f)
    fracs, which = np.unique(np.round(f, 12), return_inverse=True)
    return m, i, fracs, which


def _response_impl(sc: Spacecraft, theta0, phase, duration_s: float, fs_hz: float):
    ts_np = _sample_times_np(duration_s, fs_hz)
    n = ts_np.size
    T = step_period(sc)
    dt = 1.0 / fs_hz
    J = sc.n_joints
    A, _, C, _ = state_space(sc, theta0)
    eye = jnp.eye(A.shape[0])
    delta = jnp.zeros(A.shape[0]).at[:J].set(_steps(sc))
    # The periodic state just before a step, as periodic_flexible_state (same A).
    Phi = jsl.expm(A * T)
    z_star = -jnp.linalg.solve(eye - Phi, Phi @ delta)
    z_plus = z_star - delta  # just after a step
    drift = C @ delta  # bus turn per step [rad]
    Ad = jsl.expm(A * dt)

    # Step m at S_m = phase + m T; its first sample n0_m = ceil(S_m fs), at eps_m after it.
    # With phase fs = ceil(phase fs) - a (a in [0, 1)) and m T fs = i_m + f_m (static):
    # n0_m = ceil(phase fs) + i_m + c_m, c_m = [f_m > a], eps_m fs = a - f_m + c_m, so
    # expm(A eps_m) = expm(A a dt) Ad^c_m expm(-A f_m dt): one expm per distinct f_m
    # (none when fs T is an integer), each of a matrix with norm below |A dt|.
    m_np, i_np, fracs, which = _step_grid(duration_s, fs_hz, T)
    pf = phase * fs_hz
    cpf = jnp.ceil(pf)
    a = cpf - pf
    u = jnp.stack([z_plus if fr == 0.0 else jsl.expm(-A * (fr * dt)) @ z_plus for fr in fracs])
    u = u[which]  # (n_m, 2n)
    f_m = jnp.asarray(fracs[which])
    c = f_m > a
    u = jnp.where(c[:, None], u @ Ad.T, u)
    v = u @ jsl.expm(A * (a * dt)).T  # expm(A eps_m) z+
    n0 = cpf + jnp.asarray(i_np) + c.astype(float)

    count = int(math.ceil(T * fs_hz)) + 2
    CP = _output_powers(C, Ad, count)  # (count, 3, 2n)
    Y = jnp.einsum("jac,mc->jma", CP, v)  # periodic part by (samples since step, step)

    idx = jnp.arange(n, dtype=float)
    k = jnp.searchsorted(n0, idx, side="right") - 1  # the step each sample follows
    j = jnp.clip((idx - n0[k]).astype(jnp.int32), 0, count - 1)
    phi = Y[j, k] + jnp.asarray(m_np, dtype=float)[k][:, None] * drift[None, :]
    return LinearResponse(t=jnp.asarray(ts_np), attitude=phi - phi[0])


_response_counted = eqx.debug.assert_max_traces(_response_impl, max_traces=None)
_response = eqx.filter_jit(_response_counted)


def num_traces() -> int:
    """How many times [`linear_steady_response`][] has been traced (compiled) here."""
    return eqx.debug.get_num_traces(_response_counted)


def linear_steady_response(
    sc: Spacecraft,
    theta0_rad: float | Float[Array, " J"],
    *,
    duration_s: float,
    fs_hz: float,
    phase_s: float | Float[Array, ""] = 0.0,
) -> LinearResponse:
    """Exact steady-state attitude response of the linearised spacecraft to the stepping.

    The same samples, step times and reference attitude as ``simulate(sc, theta0_rad,
    duration_s=..., fs_hz=..., start="steady", phase_s=phase_s)``, computed without an ODE
    solver (module docstring). ``duration_s`` and ``fs_hz`` are static (they fix the array
    shapes); ``sc``, ``theta0_rad`` and ``phase_s`` may be traced: differentiable with
    respect to every spacecraft array and the phase, and no recompilation for new values.

    **Arguments:**

    - `sc`: the [`Spacecraft`][]; every motor must step with the same period.
    - `theta0_rad`: the joint angle(s) the model is linearised about [rad].
    - `duration_s`, `fs_hz`: record length [s] and sampling rate [Hz]; samples at k / fs.
    - `phase_s`: time of the first step after t = 0 [s], in [0, period).

    The array turns by ``step`` every period, which the linear model (frozen at
    `theta0_rad`) ignores: over 80 s of GOES-8 stepping that changes roll and yaw by ~1 %.
    To stand for a record during which the array turns (a nonlinear simulation or flight
    data), linearise at the mid-record angle ``theta0 + step * (duration_s / period) / 2``
    (benchmarks/README_linear.md).
    """
    theta0 = _theta(sc, theta0_rad)
    if sc.n_joints == 0:
        raise ValueError("the stepping response needs an articulated appendage with a motor")
    T = step_period(sc)
    if not isinstance(phase_s, jax.core.Tracer) and not 0.0 <= float(phase_s) < T:
        raise ValueError(f"phase_s must lie in [0, step period), got {phase_s}")
    phase = jnp.asarray(phase_s, dtype=float)
    return _response(sc, theta0, phase, float(duration_s), float(fs_hz))
