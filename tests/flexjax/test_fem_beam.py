"""Beam elements against analytic cantilever frequencies, with and without axial load."""

import numpy as np
import pytest
from scipy.optimize import brentq

from flexjax import fem

EI, RHO, LEN = 2.0e3, 0.5, 6.0
BETA_L = np.array([1.875104068711961, 4.694091132974175, 7.854757438237613, 10.99554073487547])


def _freqs(n, P=0.0, tip=0.0):
    s, C = fem.cantilever_beam(EI, RHO, LEN, n, axial_load=P, tip_mass=tip)
    return np.asarray(fem.component_modes(s, C).frequency_hz)


def _exact(k):
    return BETA_L[:k] ** 2 * np.sqrt(EI / (RHO * LEN**4)) / (2 * np.pi)


def test_cantilever_within_0p1_percent_on_10_elements():
    err = np.abs(_freqs(10)[:4] / _exact(4) - 1)
    assert np.all(err < 1e-3), err


def test_cantilever_converges_at_order_four():
    ns = [8, 16, 32]
    errs = np.array([abs(_freqs(n)[2] / _exact(3)[2] - 1) for n in ns])
    rates = np.log2(errs[:-1] / errs[1:])
    assert np.all(rates > 3.8) and np.all(rates < 4.2), rates


def _axial_char(omega, P):
    # EI w'''' - P w'' = rho omega^2 w; clamped at 0, free at L: w'' = 0, EI w''' - P w' = 0.
    t = P / (2 * EI)
    r = np.sqrt(t**2 + RHO * omega**2 / EI)
    a, b = np.sqrt(t + r), np.sqrt(r - t)
    L = LEN
    # w = A (cosh a y - cos b y) + B (sinh a y - (a/b) sin b y)
    d2 = [
        a**2 * np.cosh(a * L) + b**2 * np.cos(b * L),
        a**2 * np.sinh(a * L) + a * b * np.sin(b * L),
    ]
    d1 = [a * np.sinh(a * L) + b * np.sin(b * L), a * np.cosh(a * L) - a * np.cos(b * L)]
    d3 = [
        a**3 * np.sinh(a * L) - b**3 * np.sin(b * L),
        a**3 * np.cosh(a * L) + a * b**2 * np.cos(b * L),
    ]
    s = [d3[i] - (P / EI) * d1[i] for i in range(2)]
    return (d2[0] * s[1] - d2[1] * s[0]) / np.cosh(a * L) ** 2


def _axial_exact(P, k):
    grid = np.linspace(0.05, 2 * np.pi * 40.0, 4000)
    vals = _axial_char(grid, P)
    roots = [
        brentq(_axial_char, grid[i], grid[i + 1], args=(P,))
        for i in range(len(grid) - 1)
        if vals[i] * vals[i + 1] < 0
    ]
    return np.array(roots[:k]) / (2 * np.pi)


@pytest.mark.parametrize(
    "P", [300.0, -100.0]
)  # tension, compression (P_cr = pi^2 EI / 4L^2 = 137 N)
def test_beam_under_axial_load_matches_frequency_equation(P):
    ref = _axial_exact(P, 4)
    np.testing.assert_allclose(_axial_exact(0.0, 4), _exact(4), rtol=1e-9)
    fe = _freqs(20, P=P)[:4]
    np.testing.assert_allclose(fe, ref, rtol=2e-4)
    if P < 0:
        assert fe[0] < _exact(1)[0]
    else:
        assert fe[0] > _exact(1)[0]


def test_compression_lowers_first_frequency_towards_buckling():
    pcr = np.pi**2 * EI / (4 * LEN**2)
    f = [_freqs(20, P=-x * pcr)[0] for x in (0.0, 0.5, 0.99)]
    assert f[0] > f[1] > f[2] > 0
    assert f[2] < 0.15 * f[0]
