"""The covariance algebra of identify.fit's standard errors, against Monte Carlo on a
linear Gaussian model, and the prior's scale."""

import numpy as np
import pytest

from identify.fit._uncertainty import sandwich
from identify.parameters import F_SCALE, NAMES, prior_scale


def test_sandwich_and_its_prior_part_match_monte_carlo():
    """For y = J u + noise with u drawn from the prior N(u0, W), the estimate that
    minimises |y - J u|^2 / (2 s^2) + |u - u0|^2_W / 2 has the error covariance the
    sandwich gives, and the part of it that the prior's draws alone cause (no noise) is
    its prior part. Parameter 0 is determined, 1 is not seen by the data at all, 2 only
    together with 1."""
    rng = np.random.default_rng(0)
    m, s = 40, 0.1
    J = np.zeros((m, 3))
    J[:, 0] = rng.standard_normal(m) * 3.0
    J[:, 2] = rng.standard_normal(m)
    J[: m // 2, 2] *= 0.02
    J[:, 1] = 0.0
    J[:, 2] += 0.5 * J[:, 0]
    w2 = np.array([1.0, 4.0, 0.25])
    H = J.T @ J / s**2 + np.diag(1.0 / w2)
    Hinv = np.linalg.inv(H)
    cov, cov_prior = sandwich(Hinv, J.T @ J / s**2, w2)
    np.testing.assert_allclose(cov, Hinv, rtol=1e-12)  # white noise, truth from the prior

    n = 40_000
    du = rng.standard_normal((n, 3)) * np.sqrt(w2)  # truth - prior centre
    noise = rng.standard_normal((n, m)) * s
    est = ((J @ du.T).T + noise) @ J @ Hinv.T / s**2  # estimate - prior centre
    err = est - du
    np.testing.assert_allclose(np.cov(err.T), cov, rtol=0.03, atol=1e-4)
    est0 = (J @ du.T).T @ J @ Hinv.T / s**2
    np.testing.assert_allclose(np.cov((est0 - du).T), cov_prior, rtol=0.03, atol=1e-4)
    share = np.diag(cov_prior) / np.diag(cov)
    assert share[0] < 0.01 and share[1] > 0.999


def test_prior_scale_is_at_least_the_mode_vector_norm():
    values = {n: 0.0 for n in NAMES}
    values.update({"alpha_T1.x": 3.0, "alpha_T1.y": -4.0, "h_IP1.x": 10.0, "f_T1_hz": 1.8})
    sc = dict(zip(NAMES, prior_scale(values)))
    assert sc["alpha_T1.x"] == sc["alpha_T1.y"] == sc["alpha_T1.z"] == 5.0
    assert sc["h_IP1.x"] == sc["h_IP1.z"] == 10.0
    assert sc["f_T1_hz"] == F_SCALE


@pytest.mark.slow
def test_profile_check_agrees_with_the_quadratic_where_the_record_determines_a_parameter(
    tmp_path,
):
    """On a 0-deg record whose truth is the finite-element model, the objective along the
    parameters the record determines by itself (prior share below 20 %: the IP1 pair, the
    T1 pitch coupling) rises at +-2 standard errors as its quadratic approximation says
    (to 40 %), and the check leaves those errors within 25 % of the sandwich's. Where it
    does change an error, the error still covers the truth."""
    import math

    import jax.numpy as jnp

    import flexjax as fj
    from identify.fit import FitOptions, GlobalSearch, build_problem, fit_in_folder, silent
    from identify.parameters import read_values
    from identify.records import Record
    from identify.spacecraft import load_model

    nom = load_model("nominal", 0.0)
    att = np.asarray(
        fj.linear_steady_response(
            nom, jnp.array([0.0]), duration_s=80.0, fs_hz=100.0, phase_s=0.3
        ).attitude_urad
    )
    att = att + np.random.default_rng(4).normal(0.0, 0.02, att.shape)
    rec = Record(np.arange(att.shape[0]) / 100.0, att, 100.0, 0.0, "corrected", {})
    opts = FitOptions(theta_deg=0.0, model="linear", global_search=GlobalSearch(enabled=False))
    problem = build_problem(rec, nom, opts)
    res = fit_in_folder(problem, opts, tmp_path, progress=silent)
    prof = res.uncertainty.profile
    for name in ("h_T1.y", "h_IP1.y", "h_IP1.x", "alpha_IP1.z"):
        assert res.uncertainty.prior_share[name] < 0.2, name
        first = prof.parameters[name].rounds[0]
        for rise in first.rise:
            assert 0.6 < rise / first.rise_quadratic < 1.6, (name, first)
        assert 0.8 < prof.parameters[name].factor < 1.25, (name, prof.parameters[name])
    truth = read_values(nom)
    for name in prof.parameters:
        se = res.uncertainty.standard_errors[name]
        assert math.isfinite(se) and abs(res.parameters[name] - truth[name]) < 3 * se, name

    # Another end point as good 1000 standard errors away: the error covers it.
    from identify.fit import uncertainty

    se = res.uncertainty.standard_errors["h_T1.y"]
    u_hat = problem.space.u_of(res.parameters)
    wide = uncertainty(problem, u_hat, equivalent_spread={"h_T1.y": 1000 * se})
    assert abs(wide.standard_errors["h_T1.y"] / (500 * se) - 1) < 1e-12
    assert "h_T1.y" not in wide.identifiable


def test_equivalent_end_points_set_a_floor_under_the_standard_errors():
    """The global stage's end points within two units of chi-square of the best are
    reported with their largest distance from it, per parameter."""
    import jax.numpy as jnp

    from identify.fit._global import EQUIVALENT_DELTA, _equivalent
    from identify.parameters import parameter_space
    from identify.spacecraft import load_model

    space = parameter_space(load_model("nominal", 0.0), ("h_IP1.y", "h_T1.y"))
    u = np.array([[0.0, 0.0], [0.5, 0.01], [-3.0, 0.2], [2.0, -0.4]])
    cost = np.array([10.0, 10.0 + 0.9 * EQUIVALENT_DELTA, 10.0 + 1.1 * EQUIVALENT_DELTA, np.inf])
    eq = _equivalent(space, u, cost, {"objective": 10.0, "index": 0})
    assert eq.fits == 2
    x0 = space.free_values(jnp.zeros(2))
    x1 = space.free_values(jnp.asarray(u[1]))
    np.testing.assert_allclose(
        [eq.spread["h_IP1.y"], eq.spread["h_T1.y"]], np.abs(x1 - x0), rtol=1e-12
    )
