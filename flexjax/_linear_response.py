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

**Tracking the array angle** (``track_angle=True``, the default). The array turns by one
step (0.007 deg) every period, 0.33 deg over an 80-s record, and ``M(theta)`` with it: a model
frozen at the start angle is off by ~1 % in roll and yaw at the end of such a record.
So after step ``m`` the model is linearised at that step's commanded angle
``theta_m = theta0 + k_m step`` (``A_m``, ``C_m``), and the state relative to the
commanded angle is propagated exactly from step to step: ``w+_m = w-_m - delta``,
``w-_(m+1) = expm(A_m T) w+_m``, from ``w- = z*`` (the periodic state at ``theta0``, the
same start as the nonlinear simulation). The attitude is continuous: the bus rate
``R_m xdot`` integrates to ``R_m`` times the change of ``x`` within each interval. What is
left out is second order in the motion about the commanded angle (the joint lags it by at
most one step, 1.2e-4 rad, just after each step): of order 1e-5 to 1e-4 of the attitude
against the nonlinear simulation over an 80-s record (the tests of the linear path bound
it). The cost is one
``expm`` and one set of powers per step in the record instead of one in all.

**Semantics** are those of ``simulate(sc, theta0, start="steady", phase_s=...)``: samples
at ``k / fs``, ``k = 0 .. round(duration * fs) - 1``; steps at ``phase_s + k T``; the state
just before the step at ``phase_s - T`` (or ``0`` when ``phase_s = 0``) is ``z*``; attitude
relative to ``t = 0``. The linear path differs from the nonlinear simulation by terms of
second order in the motion (including the kinematics: rotation vector versus the integral
of the rate) and, with ``track_angle=False``, by the slow change of ``M(theta)`` as the
array turns; the tests of the linear path and ``benchmarks/linear.py`` give its size.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np
from jaxtyping import Array, Complex, Float

from ._linearise import flexible_model
from ._simulate import _sample_times_np
from ._spacecraft import Spacecraft
from ._steady import periodic_flexible_state, step_period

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
    # One solve per frequency (few): a vmapped, batched LAPACK solve parallelises over the
    # batch on XLA's intra-op pool, which can deadlock under an outer vmap or lax.map.
    X = jnp.stack([jnp.linalg.solve(s[k] * eye - A, b.astype(complex)) for k in range(s.shape[0])])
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


def _carry_across_steps(first, m_np, Es, Cs, z_star, delta):
    """States just after each step (relative to the commanded angle) and the attitude
    there: ``w+_m = w-_m - delta``, ``w-_(m+1) = E_m w+_m`` from ``w-_first = z*``, and
    ``phi_(m+1) = phi_m + C_m (w-_(m+1) - w+_m)`` (the bus rate ``R_m xdot`` integrates
    exactly to ``R_m`` times the change of ``x``, which is continuous at steps)."""

    def body(w_minus, inp):
        m, E = inp
        w_minus = jnp.where(m == first, z_star, w_minus)
        w_plus = w_minus - delta
        return E @ w_plus, (w_plus, E @ w_plus)

    _, (w_plus, w_next) = jax.lax.scan(body, z_star, (jnp.asarray(m_np), Es))
    turn = jnp.einsum("mac,mc->ma", Cs, w_next - w_plus)
    phi_steps = jnp.concatenate([jnp.zeros((1, 3)), jnp.cumsum(turn, axis=0)[:-1]], axis=0)
    return w_plus, phi_steps


class _TrackingGrid(NamedTuple):
    ts_np: np.ndarray
    n: int
    T: float
    dt: float
    J: int
    steps: jax.Array
    m_np: np.ndarray
    i_np: np.ndarray
    fracs: np.ndarray
    which: np.ndarray
    count: int
    """Samples of one period's output powers (``ceil(T fs) + 2``)."""
    first: jax.Array
    """The first step: -1 (at phase - T) when phase > 0, else 0."""
    k_m: jax.Array
    """Steps taken after step m, counting it (float): the commanded angle is then
    ``theta0 + k_m * step``."""


def _tracking_grid(sc: Spacecraft, phase, duration_s: float, fs_hz: float) -> _TrackingGrid:
    """The bookkeeping both tracking versions share. The steady start holds just before
    the step at ``phase - T`` (phase > 0) or at 0: that step is the first."""
    ts_np = _sample_times_np(duration_s, fs_hz)
    T = step_period(sc)
    m_np, i_np, fracs, which = _step_grid(duration_s, fs_hz, T)
    first = jnp.where(phase > 0, -1, 0)
    return _TrackingGrid(
        ts_np=ts_np,
        n=ts_np.size,
        T=T,
        dt=1.0 / fs_hz,
        J=sc.n_joints,
        steps=_steps(sc),
        m_np=m_np,
        i_np=i_np,
        fracs=fracs,
        which=which,
        count=int(math.ceil(T * fs_hz)) + 2,
        first=first,
        k_m=(jnp.asarray(m_np) - first + 1).astype(float),
    )


def _tracking_impl(sc: Spacecraft, theta0, phase, duration_s: float, fs_hz: float):
    """The linear response with the model re-linearised at every step's commanded angle
    (module docstring, "Tracking the array angle"), every angle-dependent matrix
    interpolated to second order about the mid-record angle: ``F(theta_c + s step) = F0 +
    s F1 + s^2 F2 / 2`` (``s`` in steps, at most half the record's step count ``S``),
    through the exact values at ``s = -S, 0, S``. The error is third order in ``S step``
    (0.17 deg on an 80-s record); tests/flexjax/test_linear.py checks it against an
    independent SciPy evaluation at every step's angle. Three sets of ``expm`` and output
    powers instead of one per step."""
    g = _tracking_grid(sc, phase, duration_s, fs_hz)
    ts_np, n, T, dt, J, steps = g.ts_np, g.n, g.T, g.dt, g.J, g.steps
    m_np, i_np, fracs, which, first, k_m = g.m_np, g.i_np, g.fracs, g.which, g.first, g.k_m
    count = g.count
    k_c = 0.5 * (k_m[0] + k_m[-1])
    s_m = k_m - k_c
    theta_c = theta0 + k_c * steps

    pf = phase * fs_hz
    cpf = jnp.ceil(pf)
    a = cpf - pf
    nonzero = [fr for fr in fracs if fr != 0.0]

    q_T = int(math.floor(T * fs_hz + 1e-9))  # whole samples in a period
    r_T = T * fs_hz - q_T

    def mats(theta):
        A, _, C, _ = state_space(sc, theta)
        Ad = jsl.expm(A * dt)
        # expm(A T) = Ad^q expm(A r dt): repeated squaring of Ad (products only, cheaper
        # to differentiate than the scaling-and-squaring expm of the large A T).
        E = jnp.linalg.matrix_power(Ad, q_T)
        if r_T > 1e-9:
            E = E @ jsl.expm(A * (r_T * dt))
        out = dict(
            C=C,
            E=E,
            Ad=Ad,
            G=jsl.expm(A * (a * dt)),
            F=jnp.stack([jsl.expm(-A * (fr * dt)) for fr in nonzero]) if nonzero else None,
            P=_output_powers(C, Ad, count),
        )
        return out

    # Quadratic interpolation through s = -S, 0, S (S = half the record's steps): the
    # same order as a second-order Taylor expansion, 2.6x smaller error bound, and three
    # evaluations instead of the seven that nested forward-mode derivatives cost.
    S = max(0.5 * float(m_np[-1] - m_np[0]), 1.0)
    nodes = theta_c[None, :] + jnp.array([-S, 0.0, S])[:, None] * steps[None, :]
    Fn = jax.vmap(mats)(nodes)
    F0 = jax.tree.map(lambda x: x[1], Fn)
    F1 = jax.tree.map(lambda x: (x[2] - x[0]) / (2 * S), Fn)
    F2 = jax.tree.map(lambda x: (x[2] - 2 * x[1] + x[0]) / S**2, Fn)

    def at(key):  # per step m: (n_m, ...) from the expansion
        f0, f1, f2 = F0[key], F1[key], F2[key]
        return (
            f0[None]
            + s_m.reshape((-1,) + (1,) * f0.ndim) * f1[None]
            + (0.5 * s_m**2).reshape((-1,) + (1,) * f0.ndim) * f2[None]
        )

    A0, _, _, _ = state_space(sc, theta0)
    delta = jnp.zeros(A0.shape[0]).at[:J].set(steps)
    z_star = periodic_flexible_state(sc, theta0)
    Es, Cs = at("E"), at("C")
    w_plus, phi_steps = _carry_across_steps(first, m_np, Es, Cs, z_star, delta)

    # w at the first sample after step m: expm(A_m eps_m) w+_m with
    # expm(A eps_m) = expm(A a dt) Ad^c_m expm(-A f_m dt) (as in _response_impl).
    f_m = jnp.asarray(fracs[which])
    c = f_m > a
    u = w_plus
    if nonzero:
        Fm = at("F")  # (n_m, n_fractions, 2n, 2n)
        pick = np.array([nonzero.index(fr) if fr != 0.0 else 0 for fr in fracs])[which]
        Fsel = Fm[jnp.arange(m_np.size), jnp.asarray(pick)]
        has = jnp.asarray(fracs[which] != 0.0)
        u = jnp.where(has[:, None], jnp.einsum("mab,mb->ma", Fsel, u), u)
    u = jnp.where(c[:, None], jnp.einsum("mab,mb->ma", at("Ad"), u), u)
    v = jnp.einsum("mab,mb->ma", at("G"), u)
    n0 = cpf + jnp.asarray(i_np) + c.astype(float)

    # Outputs C_m Ad_m^j v_m = (P0 + s P1 + s^2 P2 / 2)[j] v_m, without per-step powers.
    P = jnp.concatenate([F0["P"], F1["P"], F2["P"]], axis=2)  # (count, 3, 3 * 2n)
    V = jnp.concatenate([v, v * s_m[:, None], v * (0.5 * s_m**2)[:, None]], axis=1)
    Y = jnp.einsum("jac,mc->jma", P, V)
    base = phi_steps - jnp.einsum("mac,mc->ma", Cs, w_plus)

    idx = jnp.arange(n, dtype=float)
    k = jnp.searchsorted(n0, idx, side="right") - 1
    j = jnp.clip((idx - n0[k]).astype(jnp.int32), 0, count - 1)
    phi = Y[j, k] + base[k]
    return LinearResponse(t=jnp.asarray(ts_np), attitude=phi - phi[0])


def _dispatch(sc, theta0, phase, duration_s: float, fs_hz: float, track_angle):
    impl = _tracking_impl if track_angle else _response_impl
    return impl(sc, theta0, phase, duration_s, fs_hz)


_response_counted = eqx.debug.assert_max_traces(_dispatch, max_traces=None)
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
    track_angle: bool = True,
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
    - `track_angle`: re-linearise at every step's commanded angle (default), so that the
      response follows the array as it turns (0.007 deg a step: 0.33 deg over an 80-s record, which
      changes roll and yaw by ~1 %); False freezes the model at `theta0_rad` (the
      periodic response of a non-turning array: exactly periodic, and cheaper).

    **Returns:**

    A [`LinearResponse`][]: the sample times and the attitude.
    """
    theta0 = _theta(sc, theta0_rad)
    if sc.n_joints == 0:
        raise ValueError("the stepping response needs an articulated appendage with a motor")
    T = step_period(sc)
    if not isinstance(phase_s, jax.core.Tracer) and not 0.0 <= float(phase_s) < T:
        raise ValueError(f"phase_s must lie in [0, step period), got {phase_s}")
    phase = jnp.asarray(phase_s, dtype=float)
    return _response(sc, theta0, phase, float(duration_s), float(fs_hz), bool(track_angle))
