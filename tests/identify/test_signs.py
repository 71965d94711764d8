"""The sign of a mode shape: a symmetry of every record, fixed by the prior in the fit."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
from helpers import goes8
from reference import goes8_numpy as ref
from reference import make_independent_record as mir

from identify.fit._global import canonical_signs
from identify.parameters import NAMES, parameter_space, read_values


def _truth_dict(values, negate=()):
    out = {}
    for g in ("alpha_IP1", "alpha_T1", "h_IP1", "h_T1"):
        v = tuple(values[f"{g}.{a}"] for a in "xyz")
        out[g] = tuple(-x for x in v) if g.split("_")[1] in negate else v
    out["f_T1_hz"] = values["f_T1_hz"]
    return out


@pytest.mark.parametrize("mode", ["IP1", "T1"])
def test_negating_a_mode_leaves_the_record_unchanged(mode):
    """The independent NumPy/SciPy implementation of Eq. (13), 4 s from rest at 30 deg
    (two motor steps: the array's turn, the motor and the nonlinear terms all in):
    negating the mode's alpha and h together gives the same attitude, to the
    integrator's tolerance."""
    values = read_values(goes8(variant="table5", theta_deg=0.0))
    runs = []
    for negate in ((), (mode,)):
        p, lam = mir.truth_params(_truth_dict(values, negate), 30.0)
        assert p is not None, lam
        _, rpy, _ = ref.simulate(p, 30.0, 4.0, 50.0, method="DOP853", rtol=1e-11, atol=1e-15)
        runs.append(rpy)
    scale = np.abs(runs[0]).max()
    assert scale > 1.0  # microrad: the steps do move the bus
    assert np.abs(runs[0] - runs[1]).max() < 1e-8 * scale
    # Negating one coefficient alone is no symmetry.
    one = _truth_dict(values)
    key = f"h_{mode}"
    one[key] = (-one[key][0],) + one[key][1:]
    p, lam = mir.truth_params(one, 30.0)
    assert p is not None, lam  # still a physical spacecraft (positive-definite mass matrix)
    # (a difference of 1e-3 needs no tight tolerance)
    _, rpy, _ = ref.simulate(p, 30.0, 4.0, 50.0, method="DOP853", rtol=1e-8, atol=1e-12)
    assert np.abs(runs[0] - rpy).max() > 1e-3 * scale


def _space(free=NAMES):
    return parameter_space(goes8(variant="table5", theta_deg=0.0), free)


def test_negate_mode_negates_the_six_coefficients():
    space = _space()
    rng = np.random.default_rng(0)
    u = rng.normal(size=space.n_free)
    for mode in ("IP1", "T1"):
        v = space.negate_mode(u, mode)
        a, b = space.as_dict(u), space.as_dict(v)
        for n in NAMES:
            if n.endswith(tuple(f"{mode}.{ax}" for ax in "xyz")):
                assert b[n] == pytest.approx(-a[n], rel=1e-12, abs=1e-12), n
            else:
                assert b[n] == pytest.approx(a[n], rel=1e-15), n
        np.testing.assert_allclose(space.negate_mode(v, mode), u, atol=1e-12)


def test_only_modes_with_all_six_coefficients_free_are_symmetric():
    assert set(_space().sign_modes()) == {"IP1", "T1"}
    some = [n for n in NAMES if n != "h_IP1.z"]
    assert set(_space(some).sign_modes()) == {"T1"}
    assert _space(["f_T1_hz", "h_T1.y"]).sign_modes() == {}


def test_canonical_signs_keep_the_twin_nearer_the_prior():
    """Rows and their twins come back as the same point, the one nearer the prior, with
    the objective changed by the prior term alone."""
    space = _space()
    n = space.n_free
    rng = np.random.default_rng(1)
    up = 0.3 * rng.normal(size=n)
    width = np.full(n, 3.0)
    obj = SimpleNamespace(space=space, u_prior=up, prior_width=width)

    def prior(U):
        return 0.5 * np.sum(((U - up) / width) ** 2, axis=1)

    base = up + 0.5 * rng.normal(size=(4, n))
    twins = np.stack(
        [
            base[0],
            space.negate_mode(base[1], "IP1"),
            space.negate_mode(base[2], "T1"),
            space.negate_mode(space.negate_mode(base[3], "T1"), "IP1"),
        ]
    )
    data = np.array([1.0, 2.0, 3.0, 4.0])
    U, cost, negated = canonical_signs(obj, twins, data + prior(twins))
    np.testing.assert_allclose(U, base, atol=1e-12)
    np.testing.assert_allclose(cost, data + prior(base), rtol=1e-12)
    assert negated == {"IP1": 2, "T1": 2}
    assert math.isinf(canonical_signs(obj, base[:1], np.array([np.inf]))[1][0])


def test_free_of_u_is_free_values_for_a_batch():
    space = _space()
    U = np.random.default_rng(2).normal(size=(3, space.n_free))
    X = space.free_of_u(U)
    for u, x in zip(U, X):
        np.testing.assert_allclose(x, space.free_values(u), rtol=1e-14)
    np.testing.assert_allclose(space.u_of_free(X), U, atol=1e-12)
