"""The exact linear fast path (issue 6): state space from the nonlinear vector field,
an independent brute-force evaluation, the transfer function against the time response,
the nonlinear implicit simulation, gradients, and compilation.

The comparisons with the nonlinear simulation separate two things:

* the linear regime (the motor step scaled by 1e-2): the linear path must reproduce the
  nonlinear steady-state response to 1e-4 (what is left is the integrator's tolerance);
* flight amplitudes (the real 0.007 deg step): the array turns 0.007 deg a step, so the
  nonlinear response drifts away from the response linearised at the start angle, mostly
  in yaw (the array's roll coupling, its IP1 h_x ~ 30 sqrt(kg) m, turns into yaw by the
  angle turned). That difference grows ~linearly with time; it is bounded here and
  quantified in ``benchmarks/README_linear.md``.
"""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg as sla
from helpers import few_parameters, goes8

import flexjax as fj
from flexjax import _linear_response as lr
from flexjax._eom import generalised_forces
from flexjax._linear_response import frequency_response, linear_steady_response, state_space
from flexjax.spectra import remove_polynomial

T_STEP = 1.69
DELTA = math.radians(0.007)


def _rel(a, b, degree=1):
    """max |a - b| / max |b| after removing a degree-``degree`` trend from both."""
    a = np.asarray(remove_polynomial(jnp.asarray(a), degree))
    b = np.asarray(remove_polynomial(jnp.asarray(b), degree))
    return float(np.abs(a - b).max() / np.abs(b).max())


def _scaled_step(sc, factor):
    k = [i for i, a in enumerate(sc.appendages) if a.articulated][0]
    return eqx.tree_at(
        lambda s: s.appendages[k].motor.step, sc, sc.appendages[k].motor.step * factor
    )


# ---------------------------------------------------------------------------------------
# The model
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("theta_deg", [0.0, 45.0])
def test_state_space_is_the_linearised_vector_field(theta_deg):
    """A, B, C against jacfwd of the nonlinear Eq. (13) vector field at rest (Dynamics),
    on zero-momentum states."""
    sc = goes8(variant="table5", theta_deg=theta_deg)
    th = jnp.array([math.radians(theta_deg)])
    A, B, C, D = state_space(sc, th)
    fm = fj.flexible_model(sc, th, locked=False)
    J, n = sc.n_joints, fm.K.shape[0]
    lay = fj.StateLayout.of(sc)
    far = fj.periodic_schedule(sc, 1e6, 1)  # no step before t = 1e6
    dyn = fj.Dynamics(sc, th, far)

    def y_of(z):
        x, xd = z[:n], z[n:]
        v = jnp.concatenate([fm.rigid_from_flexible @ xd, xd])
        return lay.pack(jnp.zeros(3), jnp.array([1.0, 0, 0, 0]), x[:J], x[J:], v)

    def rates(z):
        yd = dyn(0.0, y_of(z))
        _, qd, _, _, _ = lay.unpack(yd)
        vd = yd[lay.n_q :]
        return jnp.concatenate([yd[7 : 7 + n], vd[6:]]), 2 * qd[1:4], vd[:6]

    z0 = jnp.zeros(2 * n)
    Jz, Jatt, Jrig = jax.jit(jax.jacfwd(rates))(z0)
    np.testing.assert_allclose(Jz, A, rtol=1e-10, atol=1e-10 * np.abs(A).max())
    np.testing.assert_allclose(Jatt, C @ A, atol=1e-12)  # d(attitude)/dt = omega = C z'
    np.testing.assert_allclose(Jrig, fm.rigid_from_flexible @ A[n:], atol=1e-9)  # momentum stays 0

    # B: the commanded angle enters through the motor error theta - theta_hat (Eq. 14).
    def flex_acc(u):
        f = generalised_forces(
            sc, th, jnp.zeros(sc.n_v), jnp.zeros(sc.n_modes), -u, motor=True, damping=True
        )
        return jnp.linalg.solve(fj.mass_matrix(sc, th), f)[6:]

    np.testing.assert_allclose(jax.jit(jax.jacfwd(flex_acc))(jnp.zeros(J)), B[n:], rtol=1e-10)
    np.testing.assert_array_equal(B[:n], 0.0)
    assert D.shape == (3, J) and not np.any(np.asarray(D))
    assert np.min(np.abs(np.linalg.eigvals(np.asarray(A)))) > 1.0  # nonsingular


def test_matches_brute_force_expm_per_sample():
    """Independent evaluation: SciPy expm(A tau) z+ at every sample, steps counted by hand,
    at a rate with a non-integer number of samples per period and a phase."""
    sc = goes8(variant="table5", theta_deg=0.0)
    th = jnp.zeros(1)
    for fs, phase, dur in ((37.0, 1.1, 9.0),):
        A, _, C, _ = (np.asarray(m) for m in state_space(sc, th))
        n2 = A.shape[0]
        e = np.zeros(n2)
        e[0] = DELTA
        zp = np.asarray(fj._steady.periodic_flexible_state(sc, th)) - e
        t = np.arange(int(round(dur * fs))) / fs
        steps = phase + T_STEP * np.arange(-1, int(dur / T_STEP) + 2)
        out = []
        for tn in t:
            k = np.searchsorted(steps, tn, side="right") - 1
            w = sla.expm(A * (tn - steps[k])) @ zp
            out.append(C @ (w + k * e))
        ref = np.array(out)
        ref -= ref[0]
        got = linear_steady_response(
            sc, 0.0, duration_s=dur, fs_hz=fs, phase_s=phase, track_angle=False
        )
        np.testing.assert_allclose(got.t, t, atol=1e-12)
        err = np.abs(np.asarray(got.attitude) - ref).max() / np.abs(ref).max()
        assert err < 1e-10, (fs, phase, err)


def test_tracking_matches_independent_piecewise_evaluation():
    """Independent evaluation of the angle-tracking response: SciPy state space at every
    step's commanded angle, the state carried across steps sample by sample, the bus
    attitude as the integral of its rate (trapezoid-free: exact, R_m times the change of
    x over each interval). Non-integer samples per period, phase > 0 and phase = 0."""
    sc = goes8(variant="table5", theta_deg=45.0)
    th0 = math.radians(45.0)
    for fs, phase, dur in ((37.0, 1.1, 9.0), (50.0, 0.0, 6.0)):
        t = np.arange(int(round(dur * fs))) / fs
        first = -1 if phase > 0 else 0
        steps = phase + T_STEP * np.arange(first, int(dur / T_STEP) + 2)
        A0, _, _, _ = (np.asarray(m) for m in state_space(sc, th0))
        e = np.zeros(A0.shape[0])
        e[0] = DELTA
        w = np.asarray(fj._steady.periodic_flexible_state(sc, jnp.atleast_1d(th0)))  # before 1st
        phi, out = np.zeros(3), []
        mats = []
        for k in range(steps.size):
            A, _, C, _ = (np.asarray(m) for m in state_space(sc, th0 + (k + 1) * DELTA))
            mats.append((A, C))
        # state just after each step, and the attitude there
        w_plus, phi_at = [], []
        for k in range(steps.size):
            wp = w - e
            w_plus.append(wp)
            phi_at.append(phi.copy())
            A, C = mats[k]
            w = sla.expm(A * T_STEP) @ wp
            phi = phi + C @ (w - wp)
        for tn in t:
            k = int(np.searchsorted(steps, tn, side="right") - 1)
            A, C = mats[k]
            wk = sla.expm(A * (tn - steps[k])) @ w_plus[k]
            out.append(phi_at[k] + C @ (wk - w_plus[k]))
        ref = np.array(out)
        ref -= ref[0]
        got = linear_steady_response(sc, th0, duration_s=dur, fs_hz=fs, phase_s=phase)
        err = np.abs(np.asarray(got.attitude) - ref).max() / np.abs(ref).max()
        # The round-off of a matrix exponential per step, carried over the steps: about
        # 1e-10 of the response, varying with the BLAS's summation order.
        assert err < 1e-9, (fs, phase, err)


def test_harmonics_are_the_transfer_function():
    """The periodic part of the time response (exact discretisation) against the harmonic
    synthesis of frequency_response: c_k = H(i 2 pi k / T) delta / (i 2 pi k) e^{-i w phase}.
    1000 Hz (1690 samples a period) over 10 periods: aliasing is below 1e-9."""
    sc = goes8(variant="table5", theta_deg=45.0)
    th = math.radians(45.0)
    fs, phase, periods = 1000.0, 0.3, 10
    r = linear_steady_response(
        sc, th, duration_s=periods * T_STEP, fs_hz=fs, phase_s=phase, track_angle=False
    )
    H0 = np.asarray(frequency_response(sc, th, [0.0]))[0]
    np.testing.assert_allclose(H0.imag, 0.0, atol=1e-15)
    att = np.asarray(r.attitude)
    t = np.asarray(r.t)
    p = att - np.outer(t, H0.real * DELTA / T_STEP)  # minus the ramp H(0) delta t / T
    c = np.fft.fft(p, axis=0) / t.size
    k = np.arange(1, 6)
    fk = k / T_STEP
    H = np.asarray(frequency_response(sc, th, fk))
    pred = H * (DELTA / (2j * np.pi * k) * np.exp(-2j * np.pi * fk * phase))[:, None]
    got = c[periods * k]
    assert np.abs(got - pred).max() < 1e-7 * np.abs(pred).max()
    # DC gain: the bus counter-rotation per radian of array turn, = the drift per step / delta.
    drift = (att[int(round(T_STEP * fs)) * 5] - att[0]) / (5 * DELTA)
    np.testing.assert_allclose(drift, H0.real, rtol=1e-9, atol=1e-12)


def test_frequency_response_shape_and_joint_option():
    sc = goes8()
    f = np.array([0.1, 0.5917, 1.0])
    H = frequency_response(sc, 0.0, f)
    assert H.shape == (3, 3) and jnp.iscomplexobj(H)
    np.testing.assert_allclose(frequency_response(sc, 0.0, f, joint=0), H)


# ---------------------------------------------------------------------------------------
# Against the nonlinear implicit simulation
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(("theta_deg", "phase"), [(0.0, 0.7), (90.0, 0.0)])
def test_linear_regime_matches_nonlinear_simulation(theta_deg, phase):
    """Step scaled by 1e-2 (amplitudes and the array's turn 100x smaller): same samples,
    same step times, same reference attitude, within 1e-4 (no detrending needed)."""
    sc = _scaled_step(goes8(variant="table5", theta_deg=theta_deg), 1e-2)
    th = math.radians(theta_deg)
    kw = dict(duration_s=2 * T_STEP, fs_hz=100.0, phase_s=phase)
    nl = fj.simulate(sc, th, **kw)
    lin = linear_steady_response(sc, th, **kw)
    np.testing.assert_array_equal(lin.t, nl.t)
    a, b = np.asarray(lin.attitude), np.asarray(nl.attitude)
    assert np.abs(a - b).max() / np.abs(b).max() < 1e-4
    assert _rel(a, b) < 1e-4


@pytest.mark.slow
def test_flight_amplitude_tracking_matches_nonlinear_simulation():
    """The real step, 12 s (7 steps, the array turns 0.05 deg): the angle-tracking linear
    path is within 1e-4 of the nonlinear simulation after drift removal; the model frozen
    at the start angle is not, and the difference grows with the angle turned."""
    sc = goes8(variant="table5", theta_deg=0.0)
    kw = dict(duration_s=12.0, fs_hz=100.0, phase_s=0.2)
    b = np.asarray(fj.simulate(sc, 0.0, **kw).attitude)
    a = np.asarray(linear_steady_response(sc, 0.0, **kw).attitude)
    frozen = np.asarray(linear_steady_response(sc, 0.0, track_angle=False, **kw).attitude)
    e_track, e_frozen = _rel(a, b), _rel(frozen, b)
    assert e_track < 1e-4
    assert e_frozen > 5 * e_track
    n1 = int(T_STEP * 100)
    assert _rel(frozen[:n1], b[:n1]) < e_frozen


def _score(att):
    a = remove_polynomial(att * 1e6, 1)
    w = jnp.array([4.0, 1.0, 9.0])  # roll, yaw weigh like pitch
    return jnp.mean(a**2 * w)


@pytest.mark.slow
def test_gradients_match_nonlinear_path():
    """d(score)/d(parameters) of a 2-period steady-state record (phase 0.4 s): linear path
    against reverse mode through the nonlinear implicit simulation (rtol 1e-10)."""
    sc = goes8(theta_deg=0.0)
    get, put = few_parameters(sc)
    kw = dict(duration_s=2 * T_STEP, fs_hz=50.0, phase_s=0.4)
    cfg = fj.SolverConfig(rtol=1e-10, atol=1e-16)

    def lin(p):
        return _score(linear_steady_response(put(sc, p), 0.0, **kw).attitude)

    def nonlin(p):
        return _score(fj.simulate(put(sc, p), 0.0, config=cfg, throw=False, **kw).attitude)

    p0 = get(sc)
    g_lin = np.asarray(jax.jit(jax.grad(lin))(p0))
    g_nl = np.asarray(jax.jit(jax.jacfwd(nonlin))(p0))  # the default solver: forward mode
    scale = np.abs(g_nl * np.asarray(p0))  # sensitivity to a relative change
    err = np.abs(g_lin - g_nl) * np.abs(np.asarray(p0))
    assert np.all(err <= 1e-3 * np.maximum(scale, 1e-2 * scale.max())), (g_lin, g_nl)


# ---------------------------------------------------------------------------------------
# Compilation, dtypes, semantics
# ---------------------------------------------------------------------------------------


def test_no_recompilation_and_dtypes():
    sc = goes8()
    kw = dict(duration_s=20.0, fs_hz=100.0)
    linear_steady_response(sc, 0.0, **kw)
    before = lr.num_traces()
    for k in range(3):
        sc2 = _scaled_step(sc, 1.0 + 0.1 * k)
        out = linear_steady_response(sc2, 0.1 * k, phase_s=0.3 * k, **kw)
        assert out.attitude.dtype == jnp.float64 and out.attitude.shape == (2000, 3)
        assert np.all(np.isfinite(np.asarray(out.attitude)))
    assert lr.num_traces() == before
    assert np.asarray(out.attitude_urad)[5, 1] == pytest.approx(1e6 * float(out.attitude[5, 1]))


def test_phase_is_continuous_across_sample_boundaries():
    """A step landing on a sample, just before it or just after it: the same response."""
    sc = goes8()
    kw = dict(duration_s=6.0, fs_hz=100.0)
    at = [
        np.asarray(linear_steady_response(sc, 0.0, phase_s=0.5 + d, **kw).attitude)
        for d in (-1e-9, 0.0, 1e-9)
    ]
    scale = np.abs(at[1]).max()
    assert np.abs(at[0] - at[1]).max() < 1e-6 * scale
    assert np.abs(at[2] - at[1]).max() < 1e-6 * scale


def test_rejects_bad_arguments():
    sc = goes8()
    with pytest.raises(ValueError, match="phase_s"):
        linear_steady_response(sc, 0.0, duration_s=2.0, fs_hz=50.0, phase_s=1.69)
    with pytest.raises(ValueError, match="one angle per joint"):
        state_space(sc, jnp.zeros(2))
