"""Quick self-checks of the independent NumPy reference model (tests/reference/goes8_numpy.py).

These do not use JAX or flexjax.
"""

from pathlib import Path

import numpy as np
import pytest

from tests.reference import goes8_numpy as ref

TOML = Path(__file__).resolve().parents[2] / "identify" / "data" / "goes8.toml"

# docs/model.md: locked array at theta = 0, N1 = N2 = 5.
NOTES_FREQS_HZ = np.array(
    [0.19942, 0.25785, 0.32958, 0.97920, 1.11831, 1.13837, 1.81367, 1.82259, 1.85408, 2.59418]
)


def test_locked_frequencies_match_model_notes():
    p = ref.load_params(TOML, n_array=5, n_sail=5)
    f = ref.locked_frequencies_hz(p, 0.0)
    assert f.shape == (10,)
    np.testing.assert_allclose(f, NOTES_FREQS_HZ, rtol=1e-4)


@pytest.mark.parametrize("theta_deg", [-90.0, 0.0, 45.0, 90.0])
def test_mass_matrix_symmetric_positive_definite(theta_deg):
    for variant in (None, "table5"):
        p = ref.load_params(TOML, 5, 2, variant=variant, theta_deg=theta_deg)
        M = ref.mass_matrix(p, np.radians(theta_deg))
        assert M.shape == (14, 14)
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 1e-3


@pytest.mark.parametrize("theta", [-1.3, 0.0, 0.4, np.pi / 2])
def test_dmass_dtheta_matches_central_difference(theta):
    p = ref.load_params(TOML, 5, 5)
    h = 1e-5
    fd = (ref.mass_matrix(p, theta + h) - ref.mass_matrix(p, theta - h)) / (2 * h)
    dM = ref.dmass_dtheta(p, theta)
    scale = np.abs(dM).max()
    assert np.abs(fd - dM).max() < 1e-8 * scale
    np.testing.assert_array_equal(dM, dM.T)


def test_conservation_without_motor_and_damping():
    p = ref.load_params(TOML, 5, 2, damping_ratio=0.0)
    lay = ref.state_layout(p)
    y0 = ref.rest_state(p)
    y0[lay["R"]] = [0.3, -0.2, 0.1]
    y0[7] = 0.01
    y0[lay["eta"]] = 1e-3 * np.arange(1, 8)
    y0[lay["v"]] = np.r_[0.01, -0.02, 0.005, 1e-3, -2e-3, 1.5e-3, 0.02, 1e-3 * np.arange(1, 8)]
    theta0_deg = 30.0
    _, rpy, Y = ref.simulate(
        p,
        theta0_deg,
        5.0,
        4.0,
        y0=y0,
        method="DOP853",
        rtol=1e-13,
        atol=1e-16,
        motor=False,
        damping=False,
    )
    assert np.all(np.isfinite(rpy))
    assert np.abs(rpy).max() > 1e3  # it really moved (microrad)
    th0 = np.radians(theta0_deg)
    inv0 = ref.invariants(p, th0, Y[0])
    for y in Y[1:]:
        inv = ref.invariants(p, th0, y)
        for key in ("linear_momentum_inertial", "angular_momentum_inertial", "energy"):
            err = np.linalg.norm(np.atleast_1d(inv[key] - inv0[key]))
            assert err <= 1e-9 * np.linalg.norm(np.atleast_1d(inv0[key])), key


def test_rhs_public_matches_step_schedule():
    p = ref.load_params(TOML, 5, 2)
    y = ref.rest_state(p)
    th0 = 0.2
    # At rest, theta_hat = theta0 + delta on [0, T): only the motor torque acts.
    yd = ref.rhs(0.5, y, p, th0, th0 + p["step_rad"])
    assert np.abs(yd[: ref.state_layout(p)["n_pos"]]).max() == 0.0
    assert np.abs(yd).max() > 0.0
    assert ref.theta_hat_offset(p, -0.1) == 0.0
    assert ref.theta_hat_offset(p, 0.0) == p["step_rad"]
    assert ref.theta_hat_offset(p, p["step_period_s"] * 2.5) == 3 * p["step_rad"]
