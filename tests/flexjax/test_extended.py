"""The long-record response (flexjax/_extended.py): the second-order attitude composition
against scipy's rotations, and the extended response against the full integration."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import array_parameters
from scipy.integrate import cumulative_simpson
from scipy.spatial.transform import Rotation

import flexjax as fj

DURATION = 100.0
WINDOW = 20.0
FS = 100.0


def _detrended(x):
    """(n, 3) minus each column's least-squares quadratic in time (the loss's detrend)."""
    t = np.linspace(-1.0, 1.0, x.shape[0])
    A = np.vstack([np.ones_like(t), t, t * t]).T
    return x - A @ np.linalg.lstsq(A, x, rcond=None)[0]


def _relative_error(model, reference):
    """Per axis: the largest detrended difference over the largest detrended oscillation."""
    d, r = _detrended(model - reference), _detrended(reference)
    return np.abs(d).max(axis=0) / np.abs(r).max(axis=0)


def test_small_rotation_composition_against_scipy():
    """A bus drifting in pitch while it oscillates in roll and yaw, as on GOES-8 (a
    milliradian of drift, microradians of oscillation, 10 minutes): the rotation vector
    from scipy's exact composition of the rotations, against the integral of the body rate
    with and without the second-order term."""
    fs, n = 100.0, 60_000
    t = np.arange(n) / fs
    drift = 2e-6 * t  # [rad] pitch
    osc = np.stack(
        [2e-6 * np.sin(2 * np.pi * 1.18 * t), 0 * t, 0.8e-6 * np.sin(2 * np.pi * 1.77 * t)], 1
    )
    drift_rot = Rotation.from_rotvec(np.stack([0 * t, drift, 0 * t], 1))
    rot = drift_rot * Rotation.from_rotvec(osc)  # drift, then the oscillation in the bus
    phi = rot.as_rotvec()
    # Body rate from the exact rotations (central differences of R^T dR on a 1e-4-s grid).
    h = 1e-4
    osc_p = np.stack(
        [
            2e-6 * np.sin(2 * np.pi * 1.18 * (t + h)),
            0 * t,
            0.8e-6 * np.sin(2 * np.pi * 1.77 * (t + h)),
        ],
        1,
    )
    osc_m = np.stack(
        [
            2e-6 * np.sin(2 * np.pi * 1.18 * (t - h)),
            0 * t,
            0.8e-6 * np.sin(2 * np.pi * 1.77 * (t - h)),
        ],
        1,
    )
    rp = Rotation.from_rotvec(np.stack([0 * t, 2e-6 * (t + h), 0 * t], 1)) * Rotation.from_rotvec(
        osc_p
    )
    rm = Rotation.from_rotvec(np.stack([0 * t, 2e-6 * (t - h), 0 * t], 1)) * Rotation.from_rotvec(
        osc_m
    )
    omega = (rm.inv() * rp).as_rotvec() / (2 * h)
    a = cumulative_simpson(omega, dx=1 / fs, axis=0, initial=0.0)
    composed = np.asarray(fj.compose_small_rotations(jnp.asarray(a)))
    scale = np.abs(_detrended(phi)).max(axis=0)[[0, 2]]
    err_first = np.abs(_detrended(a - phi)).max(axis=0)[[0, 2]] / scale
    err_second = np.abs(_detrended(composed - phi)).max(axis=0)[[0, 2]] / scale
    assert np.all(err_first > 1e-4)  # the first-order integral misses the mixing
    assert np.all(err_second < 1e-5), (err_first, err_second)


@pytest.fixture(scope="module")
def responses():
    sc = fj.load_spacecraft("identify/data/goes8.toml")
    full = fj.simulate(sc, 0.0, duration_s=DURATION, fs_hz=FS)
    ext = fj.extended_response(sc, 0.0, duration_s=DURATION, fs_hz=FS, window_s=WINDOW)
    lin = fj.linear_steady_response(sc, 0.0, duration_s=DURATION, fs_hz=FS)
    return sc, np.asarray(full.attitude), np.asarray(ext.attitude), np.asarray(lin.attitude), ext


@pytest.mark.slow
def test_extended_response_against_full_integration(responses):
    """100 s from a 20-s window: within 1e-4 per axis of the full nonlinear integration
    (detrended, relative to the axis's oscillation), where the linear response alone is not."""
    _, full, ext, lin, sim = responses
    assert ext.shape == full.shape
    assert bool(sim.ok)
    err = _relative_error(ext, full)
    err_lin = _relative_error(lin, full)
    print(f"extended {err}, linear {err_lin}")
    assert np.all(err < 1e-4), err
    assert err_lin.max() > 3e-4, err_lin  # the check can tell the two apart
    # The raw attitude too, relative to its largest value (the drift).
    assert np.abs(ext - full).max() / np.abs(full).max() < 1e-4


@pytest.mark.slow
def test_extended_response_short_record_is_the_simulation(responses):
    sc = responses[0]  # the window's length: compiled already
    a = fj.extended_response(sc, 0.0, duration_s=WINDOW, fs_hz=FS, window_s=WINDOW).attitude
    b = fj.simulate(sc, 0.0, duration_s=WINDOW, fs_hz=FS).attitude
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_extended_response_refuses_a_short_window():
    sc = fj.load_spacecraft("identify/data/goes8.toml")
    with pytest.raises(ValueError, match="8 step periods"):
        fj.extended_response(sc, 0.0, duration_s=60.0, fs_hz=FS, window_s=5.0)


@pytest.mark.slow
def test_extended_response_derivative_against_central_differences(responses):
    """The jvp of the extended response in one parameter (the T1 frequency, through the
    window's forward mode and the linear path) against central differences."""
    spacecraft = array_parameters(responses[0], ("f_T1_hz",))

    def f(u):
        return fj.extended_response(
            spacecraft(u), 0.0, duration_s=40.0, fs_hz=FS, window_s=WINDOW
        ).attitude_urad

    f = jax.jit(f)
    u0 = jnp.zeros(1)
    _, tangent = jax.jvp(f, (u0,), (jnp.ones(1),))
    eps = 1e-4
    fd = (f(u0 + eps) - f(u0 - eps)) / (2 * eps)
    tangent, fd = np.asarray(tangent), np.asarray(fd)
    rel = np.abs(tangent - fd).max() / np.abs(fd).max()
    print(f"jvp against central differences: {rel:.2e}")
    assert rel < 1e-3, rel
