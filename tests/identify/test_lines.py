"""The line-spectrum loss (identify.lines) against analytic signals, noise statistics, the
transfer function and the independent NumPy/SciPy implementation's record."""

import math

import jax.numpy as jnp
import numpy as np
import pytest
from helpers import header_truth

import flexjax as fj
from identify.lines import (
    LineSettings,
    align_shift,
    estimate_step_rate,
    harmonic_regression,
    harmonics_in_band,
    line_residuals,
    linear_lines,
    precompute_lines,
    step_rate_of,
)
from identify.parameters import NAMES, with_values
from identify.records import read_record, record_for_fit
from identify.spacecraft import load_default_spacecraft

RATE = 1.0 / 1.69
HARM = harmonics_in_band(RATE, (0.3, 3.0))


def _signal(n, fs, rate, amps, phases, *, drift=(0.0, 0.0, 0.0), extra=None, noise=0.0, seed=0):
    """(n, 3) sum of harmonics (amps, phases: (K, 3)) plus a quadratic drift, an optional
    off-harmonic line (f, amp, axis) and white noise."""
    t = np.arange(n) / fs
    x = np.zeros((n, 3))
    for i, k in enumerate(HARM):
        x += amps[i] * np.cos(2 * math.pi * k * rate * t[:, None] + phases[i])
    x += drift[0] + drift[1] * t[:, None] + drift[2] * t[:, None] ** 2
    if extra is not None:
        f, a, ax = extra
        x[:, ax] += a * np.sin(2 * math.pi * f * t + 0.3)
    if noise:
        x += np.random.default_rng(seed).normal(0.0, noise, x.shape)
    return x


def _truth_lines(rng):
    amps = rng.uniform(0.05, 3.0, (len(HARM), 3))
    phases = rng.uniform(-math.pi, math.pi, (len(HARM), 3))
    return amps, phases, amps * np.exp(1j * phases)


def test_harmonics_in_band():
    assert HARM == (1, 2, 3, 4, 5)
    assert harmonics_in_band(RATE, (1.0, 2.0)) == (2, 3)


def test_regression_recovers_lines_under_drift_and_an_unmodelled_line():
    """Amplitudes and phases of c_k = A e^{i phi} (for A cos(w t + phi)) to 1e-9 on a
    noise-free signal with a large quadratic drift; an off-harmonic line of 0.5 microrad
    at 0.83 Hz moves no estimate by more than 2 % of the noise of a 0.3-microrad record."""
    rng = np.random.default_rng(1)
    amps, phases, c_true = _truth_lines(rng)
    n, fs = 8000, 100.0
    x = _signal(n, fs, RATE, amps, phases, drift=(5.0, 0.3, -0.004))
    c, v, resid = harmonic_regression(x, fs, RATE, HARM, 2, xp=np)
    assert np.max(np.abs(c - c_true)) < 1e-9
    assert np.max(np.abs(resid)) < 1e-9
    y = _signal(n, fs, RATE, amps, phases, drift=(5.0, 0.3, -0.004), extra=(0.83, 0.5, 0))
    c_line, _, _ = harmonic_regression(y, fs, RATE, HARM, 2, xp=np)
    sigma = 0.3 * np.sqrt(v)  # per real part, for 0.3 microrad white noise
    assert np.max(np.abs(c_line - c) / sigma[:, None]) < 0.02


def test_untapered_regression_would_leak_the_unmodelled_line():
    """The reason for the taper: without it, the 0.83 Hz line moves the estimates by a
    large part of their noise (0.7 sigma here), more than 10x what it does with the taper
    (so the test above is not vacuous)."""
    rng = np.random.default_rng(1)
    amps, phases, _ = _truth_lines(rng)
    n, fs = 8000, 100.0
    t = np.arange(n) / fs
    x = _signal(n, fs, RATE, amps, phases)
    y = _signal(n, fs, RATE, amps, phases, extra=(0.83, 0.5, 0))
    cols = [np.ones(n)]
    for k in HARM:
        cols += [np.cos(2 * math.pi * k * RATE * t), np.sin(2 * math.pi * k * RATE * t)]
    X = np.stack(cols, axis=1)
    bx = np.linalg.lstsq(X, x, rcond=None)[0]
    by = np.linalg.lstsq(X, y, rcond=None)[0]
    sigma_untapered = 0.3 * math.sqrt(2.0 / n)
    assert np.max(np.abs(by - bx)) / sigma_untapered > 0.2


def test_noise_level_is_calibrated_over_seeds():
    """The noise sigma that precompute_lines reads beside each harmonic matches the spread
    of the estimates over 300 noise seeds (within 12 %, the sampling error of a standard
    deviation from 300 draws being 4 %), with an off-harmonic line present."""
    rng = np.random.default_rng(2)
    amps, phases, _ = _truth_lines(rng)
    n, fs, noise = 8000, 100.0, 0.3
    est, sig = [], []
    for seed in range(300):
        x = _signal(n, fs, RATE, amps, phases, extra=(0.83, 0.5, 1), noise=noise, seed=seed)
        lines = precompute_lines(x, fs, RATE, LineSettings(step_rate_hz=RATE))
        est.append(np.asarray(lines.amplitudes))
        sig.append(np.asarray(lines.sigma))
    est, sig = np.array(est), np.array(sig)
    spread = np.sqrt(0.5 * (np.var(est.real, axis=0) + np.var(est.imag, axis=0)))
    ratio = np.mean(sig, axis=0) / spread
    assert np.all(np.abs(ratio - 1) < 0.12), ratio
    # and against the white-noise formula: v_k * noise^2
    _, v, _ = harmonic_regression(x, fs, RATE, HARM, 2, xp=np)
    assert np.allclose(np.mean(sig, axis=0), noise * np.sqrt(v)[:, None], rtol=0.06)


@pytest.mark.parametrize("rel", [0.0, 3e-3, -7e-3])
def test_step_rate_is_estimated(rel):
    rng = np.random.default_rng(3)
    amps, phases, _ = _truth_lines(rng)
    rate = RATE * (1 + rel)
    x = _signal(8000, 100.0, rate, amps, phases, drift=(1.0, 0.05, 0.0), noise=0.05)
    est = estimate_step_rate(x, 100.0, RATE)
    assert abs(est / rate - 1) < 1e-5


def test_transfer_function_lines_match_the_linear_time_series():
    """linear_lines (transfer function) against the harmonic regression of the exact
    discretised periodic response (flexjax.linear_steady_response, frozen angle), both
    sensors: two independent computations of the same lines, to 1e-4 of the largest."""
    sc = load_default_spacecraft()
    th = jnp.array([math.radians(30.0)])
    att = np.asarray(
        fj.linear_steady_response(
            sc, th, duration_s=80.0, fs_hz=100.0, phase_s=0.7, track_angle=False
        ).attitude_urad
    )
    from identify.loss import prepare_model_output

    for sensor in ("corrected", "raw-ads"):
        x = np.asarray(prepare_model_output(jnp.asarray(att), sensor, 100.0))
        lines = precompute_lines(x, 100.0, step_rate_of(sc), sensor=sensor)
        m = np.asarray(linear_lines(sc, th, lines, LineSettings()))
        d = np.asarray(lines.amplitudes)
        # Same magnitudes; same relative phases within each harmonic.
        assert np.max(np.abs(np.abs(m) - np.abs(d))) < 1e-4 * np.abs(d).max()
        rel_m = m * np.conj(m[:, :1]) / np.abs(m[:, :1])
        rel_d = d * np.conj(d[:, :1]) / np.abs(d[:, :1])
        assert np.max(np.abs(rel_m - rel_d)) < 1e-4 * np.abs(d).max()


@pytest.mark.parametrize("mode", ["shift", "harmonic"])
def test_residuals_are_blind_to_the_stepping_phase(mode):
    """A record that starts at another point of the step cycle has the same line misfit
    (its time shift, or each harmonic's phase, is removed)."""
    sc = load_default_spacecraft()
    th = jnp.array([0.0])

    def rec(phase):
        return np.asarray(
            fj.linear_steady_response(
                sc, th, duration_s=80.0, fs_hz=100.0, phase_s=phase, track_angle=False
            ).attitude_urad
        )

    x = rec(0.0) + np.random.default_rng(0).normal(0, 0.02, (8000, 3))
    settings = LineSettings(step_rate_hz=RATE, phase=mode)
    lines = precompute_lines(x, 100.0, step_rate_of(sc), settings)
    for phase in (0.0, 0.4, 1.3):
        r = line_residuals(jnp.asarray(rec(phase)), lines, RATE, settings)
        misfit = 0.5 * float(r @ r)
        assert misfit < 40.0, (phase, misfit)  # about 14.5 expected: 29 numbers of noise


def test_independent_record_is_explained_by_its_truth():
    """The lines of the record made by the independent NumPy/SciPy implementation against
    flexjax's transfer-function lines at its truth values (at the record's mean array
    angle): a misfit of the order of what the noise alone gives (0.5 * 29 = 14.5),
    against several thousand for the finite-element values."""
    rec = read_record("identify/data/records/independent_theta0_80hz.csv")
    rec = record_for_fit(rec, fs_model_hz=rec.fs_hz)
    base = load_default_spacecraft()
    truth = header_truth(rec.meta)
    sc_true = with_values(base, jnp.asarray([truth[n] for n in NAMES]))
    lines = precompute_lines(rec.attitude_urad, rec.fs_hz, step_rate_of(base))
    assert abs(float(lines.step_rate_hz) / RATE - 1) < 2e-6
    step = float(base.articulated[0].motor.step)
    th_mid = jnp.array([0.5 * rec.duration_s * RATE * step])

    def misfit(sc):
        from identify.lines import lines_residuals_from_amplitudes

        r = lines_residuals_from_amplitudes(linear_lines(sc, th_mid, lines, LineSettings()), lines)
        return 0.5 * float(r @ r)

    assert misfit(sc_true) < 40.0
    assert misfit(base) > 1000.0


def test_one_time_shift_is_found_and_differentiated_as_the_implicit_function_theorem_says():
    """A record delayed by tau (c_k -> c_k e^{-2 pi i k f tau}, tau anywhere in the step
    period) is matched exactly by the model turned by the shift align_shift finds; with
    noise, the derivative of the aligned model with respect to the model's amplitudes
    matches central differences of the whole procedure (grid, Newton, profiled shift)."""
    import jax

    rng = np.random.default_rng(3)
    _, _, m = _truth_lines(rng)
    sigma = np.full(m.shape, 0.05)
    k = np.asarray(HARM, dtype=float)
    for tau in (0.0, 0.4, 1.2, 1.65):
        d = m * np.exp(-2j * math.pi * k * RATE * tau)[:, None]
        out = np.asarray(align_shift(jnp.asarray(d), jnp.asarray(m), jnp.asarray(sigma), HARM))
        np.testing.assert_allclose(out, d, atol=1e-10)
    d = m * np.exp(-2j * math.pi * k * RATE * 0.7)[:, None]
    d = d + 0.05 * (rng.standard_normal(m.shape) + 1j * rng.standard_normal(m.shape))

    def f(x):
        mm = x[: m.size].reshape(m.shape) + 1j * x[m.size :].reshape(m.shape)
        a = align_shift(jnp.asarray(d), mm, jnp.asarray(sigma), HARM)
        return jnp.concatenate([jnp.real(a).ravel(), jnp.imag(a).ravel()])

    x0 = jnp.concatenate([jnp.real(jnp.asarray(m)).ravel(), jnp.imag(jnp.asarray(m)).ravel()])
    J = np.asarray(jax.jacfwd(f)(x0))
    h = 1e-6
    for i in rng.choice(x0.size, 6, replace=False):
        e = jnp.zeros(x0.size).at[i].set(h)
        fd = (np.asarray(f(x0 + e)) - np.asarray(f(x0 - e))) / (2 * h)
        np.testing.assert_allclose(J[:, i], fd, atol=1e-6)
