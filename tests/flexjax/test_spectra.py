"""flexjax.spectra against SciPy (an independent implementation) and finite differences."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.signal as ss

from flexjax.spectra import (
    DriftSettings,
    cross_spectral_matrix,
    csd,
    hann,
    highpass_fft,
    remove_drift,
    remove_polynomial,
    welch,
)

FS = 100.0
SETTINGS = [(256, None), (256, 0), (255, 100), (512, 384), (1000, None), (128, 127)]


def _rel(a, b):
    return np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(b))


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(1234)
    return rng.standard_normal(3000), rng.standard_normal(3000)


def test_hann_is_scipy_periodic_hann():
    for n in (7, 8, 256):
        np.testing.assert_allclose(hann(n), ss.get_window("hann", n), rtol=0, atol=1e-15)


@pytest.mark.parametrize("nperseg,noverlap", SETTINGS)
def test_welch_and_csd_equal_scipy(data, nperseg, noverlap):
    x, y = data
    f, p = welch(x, FS, nperseg, noverlap)
    fr, pr = ss.welch(x, FS, nperseg=nperseg, noverlap=noverlap)
    np.testing.assert_array_equal(f, fr)
    assert _rel(p, pr) < 1e-10
    f, c = csd(x, y, FS, nperseg, noverlap)
    fr, cr = ss.csd(x, y, FS, nperseg=nperseg, noverlap=noverlap)
    np.testing.assert_array_equal(f, fr)
    assert _rel(c, cr) < 1e-10


@pytest.mark.parametrize("detrend", ["linear", None])
def test_other_detrend_and_batch_axis_equal_scipy(data, detrend):
    x, y = data
    xy = np.stack([x, y])  # (2, n): batch along axis 0, time along -1
    _, p = welch(xy, FS, 300, 100, detrend=detrend)
    _, pr = ss.welch(xy, FS, nperseg=300, noverlap=100, detrend=detrend if detrend else False)
    assert _rel(p, pr) < 1e-10
    _, p0 = welch(xy.T, FS, 300, 100, detrend=detrend, axis=0)
    assert _rel(p0.T, pr) < 1e-10  # time along axis 0: frequency along axis 0, as SciPy


def test_cross_spectral_matrix_entries_equal_scipy_csd(data):
    rng = np.random.default_rng(7)
    x = rng.standard_normal((2000, 3)) + 0.5 * data[0][:2000, None]
    f, s = cross_spectral_matrix(x, FS, 512, 256)
    assert s.shape == (f.size, 3, 3)
    for i in range(3):
        for j in range(3):
            _, cr = ss.csd(x[:, i], x[:, j], FS, nperseg=512, noverlap=256)
            assert _rel(s[:, i, j], cr) < 1e-10
    np.testing.assert_allclose(s, np.conj(np.swapaxes(s, 1, 2)), atol=1e-14)


def test_segment_errors():
    x = np.zeros(100)
    with pytest.raises(ValueError, match="longer than the signal"):
        welch(x, FS, 128)
    with pytest.raises(ValueError, match="noverlap"):
        welch(x, FS, 64, 64)


def test_welch_gradient_matches_finite_differences(data):
    x = jnp.asarray(data[0][:1200])
    w = jnp.asarray(np.random.default_rng(3).standard_normal(129))

    def scalar(x):
        _, p = welch(x, FS, 256, 128)
        _, c = csd(x, jnp.sin(x), FS, 256, 128)
        return jnp.sum(w * jnp.log(p)) + jnp.sum(w * jnp.real(c) ** 2)

    g = jax.grad(scalar)(x)
    assert np.all(np.isfinite(g))
    v = jnp.asarray(np.random.default_rng(4).standard_normal(x.shape))
    h = 1e-6
    fd = (scalar(x + h * v) - scalar(x - h * v)) / (2 * h)
    np.testing.assert_allclose(jnp.dot(g, v), fd, rtol=1e-6)


def test_remove_polynomial_is_exact_on_polynomials():
    t = np.linspace(0.0, 80.0, 8000)
    quad = 3.0 - 0.2 * t + 0.01 * t**2
    sine = np.sin(2 * np.pi * 0.5917 * t)
    x = np.stack([quad, quad + sine, -quad], axis=1)
    y = remove_polynomial(x, 2, axis=0)
    np.testing.assert_allclose(y[:, 0], 0.0, atol=1e-10)
    # independent reference: NumPy's least-squares polynomial fit
    ref = (quad + sine) - np.polyval(np.polyfit(t, quad + sine, 2), t)
    np.testing.assert_allclose(y[:, 1], ref, atol=1e-10)


def test_highpass_fft_zero_phase_and_band_limited():
    fs, n = 100.0, 8000
    t = np.arange(n) / fs
    slow = np.sin(2 * np.pi * 0.0125 * t)  # bin 1: removed
    fast = np.sin(2 * np.pi * 0.5 * t + 0.3)  # far above the cutoff: untouched, no shift
    y = highpass_fft(slow + fast, fs, 0.05)
    np.testing.assert_allclose(y, fast, atol=1e-10)
    # the default drift removal removes a large quadratic drift and keeps the in-band sine
    drift = 50.0 + 2.0 * t - 0.03 * t**2
    y2 = remove_drift(drift + fast, fs, DriftSettings())
    _, p_in = ss.welch(fast, fs, nperseg=2048)
    _, p_out = ss.welch(np.asarray(y2), fs, nperseg=2048)
    f = np.fft.rfftfreq(2048, 1 / fs)
    band = (f >= 0.3) & (f <= 3.0)
    assert _rel(p_out[band], p_in[band]) < 1e-3
