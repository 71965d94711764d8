"""flexjax.sensors: the ADS high-pass model, forward and regularised inverse."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.signal as ss

from flexjax.sensors import (
    ADSModel,
    add_white_noise,
    ads_forward,
    ads_inverse,
    ads_inverse_transfer,
    ads_transfer,
)

F0 = 1.0 / 1.69  # step rate [Hz]
FS = 100.0
N = 169 * 40  # 40 step periods at 100 Hz: the step harmonics fall on FFT bins


def _multisine(t):
    return (
        1.0 * np.sin(2 * np.pi * F0 * t + 0.1)
        + 0.5 * np.sin(2 * np.pi * 2 * F0 * t + 1.0)
        + 0.2 * np.sin(2 * np.pi * 3 * F0 * t - 0.7)
    )


@pytest.mark.parametrize("order", [1, 2, 3, 4])
def test_transfer_is_butterworth_minus_3db_at_cutoff(order):
    h = ads_transfer(2.0, 2.0, order)
    np.testing.assert_allclose(20 * np.log10(np.abs(h)), -10 * np.log10(2.0), atol=1e-12)
    # independent reference: SciPy's analogue Butterworth high-pass
    b, a = ss.butter(order, 2 * np.pi * 2.0, btype="highpass", analog=True)
    f = np.array([0.01, 0.1, 0.5917, 1.0, 2.0, 5.0, 50.0])
    _, hr = ss.freqs(b, a, worN=2 * np.pi * f)
    np.testing.assert_allclose(ads_transfer(f, 2.0, order), hr, rtol=1e-10)
    # magnitude formula, DC and high-frequency limits
    mag2 = (f / 2.0) ** (2 * order) / (1 + (f / 2.0) ** (2 * order))
    np.testing.assert_allclose(np.abs(ads_transfer(f, 2.0, order)) ** 2, mag2, rtol=1e-10)
    assert ads_transfer(0.0, 2.0, order) == 0


def test_forward_matches_steady_state_of_butterworth():
    # the response of H to a sinusoid in steady state: gain |H| and phase arg H
    t = np.arange(N) / FS
    x = np.sin(2 * np.pi * F0 * t)
    y = ads_forward(x[:, None] * np.array([1.0, -2.0, 0.5]), FS)
    h = complex(ads_transfer(F0))
    expect = np.abs(h) * np.sin(2 * np.pi * F0 * t + np.angle(h))
    np.testing.assert_allclose(y[:, 0], expect, atol=1e-12)
    np.testing.assert_allclose(y[:, 1], -2 * expect, atol=1e-12)


def test_forward_then_inverse_recovers_multisine_above_floor():
    t = np.arange(N) / FS
    x = np.stack([_multisine(t), -0.5 * _multisine(t + 0.3), 2 * _multisine(t - 1.0)], axis=1)
    m = ADSModel()
    y = m.forward(x, FS)
    assert np.max(np.abs(y)) < 0.5 * np.max(np.abs(x))  # the sensor attenuates these tones
    np.testing.assert_allclose(m.inverse(y, FS), x, atol=1e-8 * np.max(np.abs(x)))


def test_forward_then_inverse_odd_length_bins_just_above_floor():
    n = 6761  # odd: no Nyquist bin; bin 7 is at 0.1035 Hz, just above the 0.1 Hz floor
    k = np.array([7, 11, 400])
    x = np.stack([np.cos(2 * np.pi * kk * np.arange(n) / n + 0.2) for kk in k], axis=1)
    y = ads_forward(x, FS)
    np.testing.assert_allclose(ads_inverse(y, FS), x, atol=1e-8)


def test_inverse_is_stable_below_floor():
    m = ADSModel(floor_hz=0.1)
    f = np.linspace(0.0, 0.1, 101)
    g = np.asarray(m.inverse_transfer(f))
    assert np.all(np.isfinite(g)) and g[0] == 0
    bound = 1.0 / abs(complex(m.transfer(0.1)))
    assert np.max(np.abs(g)) <= bound * (1 + 1e-12)
    np.testing.assert_allclose(abs(complex(m.inverse_transfer(0.1))), bound, rtol=1e-12)
    # continuous at the floor, exactly 1/H above it
    np.testing.assert_allclose(ads_inverse_transfer(0.5), 1 / ads_transfer(0.5), rtol=1e-14)
    # white noise plus a large offset and ramp: the corrected output stays finite and bounded
    rng = np.random.default_rng(0)
    x = rng.standard_normal((4096, 3)) + 100.0 + np.linspace(0, 50, 4096)[:, None]
    out = ads_inverse(x, FS, m)
    assert np.all(np.isfinite(out))
    assert np.sqrt(np.mean(np.asarray(out) ** 2)) < bound * np.sqrt(np.mean(x**2))


def test_gradients_finite_and_match_finite_differences():
    t = np.arange(2048) / FS
    x = jnp.asarray(_multisine(t))

    def f(cutoff, x):
        m = ADSModel(cutoff_hz=cutoff)
        return jnp.sum(m.inverse(m.forward(x, FS) * 1.1, FS) ** 2) + jnp.sum(m.forward(x, FS) ** 2)

    gc, gx = jax.grad(f, argnums=(0, 1))(2.0, x)
    assert np.isfinite(gc) and np.all(np.isfinite(gx))
    h = 1e-5
    fd = (f(2.0 + h, x) - f(2.0 - h, x)) / (2 * h)
    np.testing.assert_allclose(gc, fd, rtol=1e-6)


def test_model_checks_and_white_noise():
    with pytest.raises(ValueError, match="order"):
        ADSModel(order=0)
    with pytest.raises(ValueError, match="cutoff_hz"):
        ADSModel(cutoff_hz=-1.0)
    x = jnp.zeros((20000, 3))
    y = add_white_noise(jax.random.PRNGKey(0), x, 0.5)
    assert y.shape == x.shape
    np.testing.assert_allclose(np.std(np.asarray(y)), 0.5, rtol=0.02)
    y2 = add_white_noise(np.random.default_rng(1), x, 0.5)
    np.testing.assert_allclose(np.std(np.asarray(y2)), 0.5, rtol=0.02)
    np.testing.assert_array_equal(add_white_noise(3, x, 0.5), add_white_noise(3, x, 0.5))
    g = jax.grad(lambda s: jnp.sum(add_white_noise(jax.random.PRNGKey(2), x, s) ** 2))(0.5)
    assert np.isfinite(g) and g > 0
