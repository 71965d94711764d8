"""identify.loss on synthetic attitude: periodic step harmonics plus noise plus drift."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from flexjax.sensors import ads_forward
from identify._errors import UserError
from identify.loss import (
    LossSettings,
    RecordSpectra,
    attitude_psd,
    loss,
    precompute,
    precompute_record,
    prepare_model_output,
    residuals,
)
from identify.records import Record

F0 = 1.0 / 1.69  # step rate [Hz]; harmonics 0.5917, 1.1834, 1.7751 Hz
FS = 100.0
N = 8000  # 80 s at 100 Hz
AMPS = np.array([[1.0, 0.5, 0.2], [0.3, 0.8, 0.1], [0.5, 0.2, 0.05]])  # [axis, harmonic]
PHASES = np.array([[0.0, 1.0, 2.0], [0.5, 1.5, 2.5], [1.0, 2.0, 3.0]])


def attitude(shift_s=0.0, amps=AMPS, signs=(1, 1, 1), noise=0.0, seed=0, n=N):
    """(n, 3) [microrad]: step harmonics, a slow quadratic drift, white noise."""
    t = np.arange(n) / FS + shift_s
    k = np.arange(1, 4)
    x = np.einsum("ah,nah->na", amps, np.sin(2 * np.pi * F0 * k * t[:, None, None] + PHASES))
    x = x * np.asarray(signs, float)
    x = x + np.outer(0.02 * t + 1e-4 * t**2, [1.0, -2.0, 0.5])
    return x + noise * np.random.default_rng(seed).standard_normal(x.shape)


@pytest.fixture(scope="module")
def rec():
    return attitude()


@pytest.fixture(scope="module")
def jloss():
    """Jitted loss against a precomputed record (one compile for the module)."""
    s = LossSettings()
    rs = precompute(attitude(), FS, s)
    return eqx.filter_jit(lambda x: loss(x, rs, FS, s))


def test_zero_for_identical_inputs(rec):
    r = residuals(rec, rec, FS)
    nb = r.size // 9
    assert r.shape == (9 * nb,) and nb == 55  # 0.3-3 Hz at 100/2048 Hz resolution
    assert float(loss(rec, rec, FS)) == 0.0


def test_time_shift_small_amplitude_change_large(jloss):
    # Tolerance: a shifted copy of the periodic signal (any phase of the step cycle and a
    # 5-s offset) stays below 1e-4; a 1.5x change of one harmonic (pitch 2nd) gives about 3e-2,
    # and a 1.2x change of the weakest one (yaw 3rd, 0.05 urad) about 3e-3.
    shifted = [float(jloss(attitude(d))) for d in (0.37, 0.9, 1.3, 5.0)]
    assert max(shifted) < 1e-4
    a2 = AMPS.copy()
    a2[1, 1] *= 1.5
    assert float(jloss(attitude(amps=a2))) > 1e-2
    a3 = AMPS.copy()
    a3[2, 2] *= 1.2
    assert float(jloss(attitude(amps=a3))) > 30 * max(shifted)


def test_noise_level(jloss):
    # independent noise realisations on both sides: the loss stays far below the
    # sensitivity to a changed harmonic
    s = LossSettings()
    rs = precompute(attitude(noise=0.01, seed=1), FS, s)
    assert float(loss(attitude(0.9, noise=0.01, seed=2), rs, FS, s)) < 1e-3


def test_sign_flip_changes_cross_terms_not_auto(rec):
    flipped = attitude(signs=(1, -1, 1))
    r = np.asarray(residuals(flipped, rec, FS))
    nb = r.size // 9
    np.testing.assert_allclose(r[: 3 * nb], 0.0, atol=1e-12)  # auto terms: unchanged
    # (re/im, pair, bin), pairs (r,p), (r,y), (p,y); times sqrt(nb): the coherency change
    cross = r[3 * nb :].reshape(2, 3, nb) * np.sqrt(nb)
    # at the peaks |gamma| is near 1, so flipping its sign changes it by up to 2
    assert np.max(np.abs(cross[:, 0])) > 1.0 and np.max(np.abs(cross[:, 2])) > 1.0
    np.testing.assert_allclose(cross[:, 1], 0.0, atol=1e-12)  # roll-yaw: both unflipped
    assert float(loss(flipped, rec, FS)) > 0.1
    off = LossSettings(cross_terms=False)
    assert residuals(flipped, rec, FS, off).size == 3 * nb
    assert float(loss(flipped, rec, FS, off)) < 1e-20


def test_precompute_reuse_and_record(rec):
    s = LossSettings()
    rs = precompute(rec, FS, s)
    assert isinstance(rs, RecordSpectra) and rs.psd.shape == (3, 55)
    x = attitude(0.5, n=7000)  # the simulation may be shorter than the record
    np.testing.assert_allclose(residuals(x, rs, FS, s), residuals(x, rec, FS, s), atol=1e-14)
    r = Record(np.arange(N) / FS, rec, FS, 0.0, "corrected")
    np.testing.assert_allclose(precompute_record(r, s).psd, rs.psd)
    with pytest.raises(UserError, match="fewer than one Welch segment"):
        residuals(rec[:1000], rs, FS, s)
    with pytest.raises(UserError, match="computed at 100 Hz"):
        residuals(rec, rs, 50.0, s)


def test_raw_ads_record_compares_raw_to_raw(rec):
    raw = np.asarray(ads_forward(rec - np.mean(rec, axis=0), FS))
    s = LossSettings()
    rs = precompute(raw, FS, s, sensor="raw-ads")
    # true attitude in, ADS applied by the loss: a shifted copy matches
    assert float(loss(attitude(0.9), rs, FS, s)) < 1e-3
    # comparing the true attitude to the raw record directly would not
    assert float(loss(attitude(0.9), raw, FS, s)) > 1.0
    y = np.asarray(prepare_model_output(jnp.asarray(rec), "raw-ads", FS))
    assert y.shape == rec.shape
    # the trend is removed before the ADS (degree 2): another drift, the same output
    t = np.arange(rec.shape[0]) / FS
    drift = np.outer(3.0 - 0.5 * t + 2e-3 * t**2, [1.0, 1.0, -1.0])
    y2 = np.asarray(prepare_model_output(jnp.asarray(rec + drift), "raw-ads", FS))
    np.testing.assert_allclose(y2, y, rtol=0, atol=1e-9 * np.abs(y).max())
    # a corrected record: the model output is compared as it is
    np.testing.assert_array_equal(np.asarray(prepare_model_output(rec, "corrected", FS)), rec)
    with pytest.raises(UserError, match="unknown sensor"):
        prepare_model_output(rec, "ads", FS)


def test_attitude_psd_peaks_at_harmonics(rec):
    f, p = attitude_psd(rec, FS, nperseg=2048)
    for axis, k in ((0, 1), (1, 2)):  # roll strongest at F0, pitch at 2 F0
        band = (f > 0.3) & (f < 3.0)
        assert abs(f[band][np.argmax(p[band, axis])] - k * F0) < 0.03


def test_gradient_matches_finite_differences(rec):
    s = LossSettings()
    rs = precompute(rec, FS, s)
    x0 = jnp.asarray(attitude(0.4, amps=AMPS * 1.1, noise=0.01))
    f = eqx.filter_jit(lambda x: loss(x, rs, FS, s))
    g = jax.grad(f)(x0)
    assert np.all(np.isfinite(g))
    v = jnp.asarray(np.random.default_rng(5).standard_normal(x0.shape))
    h = 1e-5
    fd = (f(x0 + h * v) - f(x0 - h * v)) / (2 * h)
    np.testing.assert_allclose(jnp.vdot(g, v), fd, rtol=1e-6)
    # with respect to one harmonic's amplitude (how a fit sees the modal coupling)
    t = jnp.arange(N) / FS

    def of_amp(a):
        return f(x0 + a * jnp.sin(2 * jnp.pi * 2 * F0 * t)[:, None] * jnp.array([0, 1.0, 0]))

    ga = jax.grad(of_amp)(0.1)
    fda = (of_amp(0.1 + 1e-6) - of_amp(0.1 - 1e-6)) / 2e-6
    np.testing.assert_allclose(ga, fda, rtol=1e-6)
