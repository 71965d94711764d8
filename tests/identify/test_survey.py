"""``identify survey``: refusals before any work (in process), and the joint fit's algebra
against what it must reduce to. The Dask LocalCluster survey itself:
tests/e2e/test_survey_dask.py."""

import dataclasses
import math

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import ROOT
from helpers import cli as _run

from identify import UserError
from identify.parameters import NAMES
from identify.survey import JointSpec, fourier_basis
from identify.survey._joint import _layout

RECORDS = ROOT / "identify" / "data" / "records"
QUICK = (
    "--window", "0:25", "--model", "frozen", "--global", "none", "--warm-start", "none",
    "--max-iter", "2", "--workers", "2", "--no-plots",
)  # fmt: skip


def test_a_bad_record_is_named_before_any_work(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("# theta_deg: 0\nt_s,roll_urad,pitch_urad,yaw_urad\n0,1,2\n")
    p = _run("survey", str(RECORDS / "goes8_theta0_table5.csv"), str(bad), *QUICK,
             "--out", str(tmp_path / "o"), check=False)  # fmt: skip
    assert p.returncode == 2 and str(bad) in p.stderr, p.stderr
    assert not (tmp_path / "o" / "survey.json").exists()


def test_a_record_too_large_for_a_workers_memory_is_refused_before_any_work(tmp_path):
    rec = RECORDS / "goes8_theta0_table5.csv"
    p = _run("survey", str(rec), "--max-memory-gb", "0.01", "--out", str(tmp_path / "o"),
             check=False)  # fmt: skip
    assert p.returncode == 2 and str(rec) in p.stderr and "--max-memory-gb" in p.stderr
    assert not (tmp_path / "o" / "survey.json").exists()


def test_joint_options_are_checked():
    with pytest.raises(UserError, match="either shared or expanded"):
        JointSpec(shared=("f_T1_hz",), fourier=("f_T1_hz",))
    with pytest.raises(UserError, match="unknown parameter"):
        JointSpec(shared=("f_T2",))


def test_the_fourier_basis_is_the_series_of_the_angle():
    th = np.array([0.0, 30.0, 90.0, 180.0])
    B = fourier_basis(th, 2)
    t = np.radians(th)
    expect = np.stack([np.ones(4), np.cos(t), np.sin(t), np.cos(2 * t), np.sin(2 * t)], -1)
    np.testing.assert_allclose(B, expect, atol=1e-15)


def test_the_joint_layout_maps_each_kind():
    """u_i = A_i g: a per-record parameter picks its own entry, a shared one the common
    entry, an expanded one the series at the record's angle."""
    free = ("h_T1.x", "h_IP1.z", "f_T1_hz")
    th = np.array([0.0, 90.0, 200.0])
    lay = _layout(free, JointSpec(shared=("f_T1_hz",), fourier=("h_IP1.z",), order=1), th)
    assert lay.n_g == 3 + 3 + 1
    g = np.arange(1.0, 8.0)
    for i, t in enumerate(np.radians(th)):
        u = lay.A[i] @ g
        assert u[0] == g[i]
        assert math.isclose(u[1], g[3] + g[4] * math.cos(t) + g[5] * math.sin(t), abs_tol=1e-12)
        assert u[2] == g[6]
    assert [n for n, _ in lay.labels].count("h_T1.x") == 3
    assert set(NAMES) >= set(free)


# The joint fit on a model whose residuals are linear in the parameters: the joint
# optimum and covariance are then a generalised least-squares problem, solved here
# directly (its design matrix built from the series' definition, not from the code's
# layout).


class _TestModel(eqx.Module):
    name = "linear-test"


class _LinearObjective(eqx.Module):
    M: jnp.ndarray
    y: jnp.ndarray
    u_prior: jnp.ndarray
    prior_width: jnp.ndarray
    noise_scale: jnp.ndarray
    model: _TestModel = eqx.field(static=True, default=_TestModel())

    def data_residuals(self, u, *, forward_mode=False):
        return self.M @ u - self.y, jnp.array(True)


@dataclasses.dataclass
class _Record:
    name: str
    theta_deg: float


@dataclasses.dataclass
class _Problem:
    objective: _LinearObjective
    space: object
    record: _Record


FREE = ("h_IP1.z", "h_T1.x", "f_T1_hz")
THETA = np.arange(0.0, 360.0, 45.0)


def _linear_problems(rng, truth_g):
    """Eight records; per record a random 20 x 3 design; the truth: h_IP1.z a first-order
    series, h_T1.x per record, f_T1 shared (all in u units)."""
    from identify.parameters import parameter_space
    from identify.spacecraft import load_default_spacecraft

    space = parameter_space(load_default_spacecraft(), FREE)
    probs, design = [], []
    for i, th in enumerate(THETA):
        t = math.radians(th)
        A = np.zeros((3, 12))
        A[0, :3] = [1.0, math.cos(t), math.sin(t)]
        A[1, 3 + i] = 1.0
        A[2, 11] = 1.0
        M = rng.normal(size=(20, 3)) * np.array([0.5, 2.0, 1.0])
        y = M @ (A @ truth_g) + rng.normal(size=20)
        obj = _LinearObjective(jnp.asarray(M), jnp.asarray(y), jnp.zeros(3), jnp.full(3, 30.0),
                               jnp.asarray(1.0))  # fmt: skip
        probs.append(_Problem(obj, space, _Record(f"r{i}", float(th))))
        design.append((M, y, A))
    return probs, design, space


def _separate_rows(probs, design, space):
    rows = []
    for M, y, _ in design:
        X = np.vstack([M, np.eye(3) / 30.0])
        u = np.linalg.lstsq(X, np.concatenate([y, np.zeros(3)]), rcond=None)[0]
        se_u = np.sqrt(np.diag(np.linalg.inv(X.T @ X)))
        x = space.free_of_u(u)
        se = se_u * np.abs(space.dx_du(x))
        row = {n: float(v) for n, v in zip(NAMES, np.asarray(space.values(jnp.asarray(u))))}
        row.update({f"{n}_se": float(s) for n, s in zip(FREE, se)})
        rows.append(row)
    return rows


def _gls(design):
    X = np.vstack([M @ A for M, _, A in design] + [np.eye(12) / 30.0])
    Y = np.concatenate([y for _, y, _ in design] + [np.zeros(12)])
    g = np.linalg.lstsq(X, Y, rcond=None)[0]
    return g, np.linalg.inv(X.T @ X), X, Y


def test_the_joint_fit_is_the_least_squares_solution_of_a_linear_model():
    from identify.survey import joint_fit

    rng = np.random.default_rng(3)
    truth = rng.normal(size=12)
    probs, design, space = _linear_problems(rng, truth)
    spec = JointSpec(shared=("f_T1_hz",), fourier=("h_IP1.z",), order=1)
    result = joint_fit(probs, _separate_rows(probs, design, space), spec)
    doc = result.to_json()  # joint.json's layout
    g, C, X, Y = _gls(design)
    infl = max(1.0, math.sqrt(float(np.sum((X @ g - Y)[:-12] ** 2)) / (X.shape[0] - 12 - 12)))
    c = doc["coefficients"]["h_IP1.z"]
    scale = float(np.asarray(space.scale)[NAMES.index("h_IP1.z")])
    x0 = float(np.asarray(space.start)[NAMES.index("h_IP1.z")])
    for k, key in enumerate(("c0", "cos1", "sin1")):
        expect = (x0 if k == 0 else 0.0) + scale * g[k]
        se = scale * infl * math.sqrt(C[k, k])
        assert abs(c[key]["value"] - expect) < 1e-3 * se  # stopped at ftol, not exactly there
        assert math.isclose(c[key]["se"], se, rel_tol=1e-4)
    for i, r in enumerate(doc["per_record"]):
        sx = float(np.asarray(space.scale)[NAMES.index("h_T1.x")])
        assert math.isclose(r["h_T1.x_se"], sx * infl * math.sqrt(C[3 + i, 3 + i]), rel_tol=1e-4)
    assert doc["converged"] and result.converged
    assert [r.standard_errors["h_T1.x"] for r in result.per_record] == [
        r["h_T1.x_se"] for r in doc["per_record"]
    ]
    # The likelihood ratio against the per-record fits: 2 x the objective's rise.
    sep = sum(
        float(np.sum((np.vstack([M, np.eye(3) / 30.0]) @ u - np.concatenate([y, np.zeros(3)])) ** 2))
        for (M, y, _), u in zip(design, (np.linalg.lstsq(np.vstack([M, np.eye(3) / 30.0]),
                                 np.concatenate([y, np.zeros(3)]), rcond=None)[0]
                                 for M, y, _ in design))
    )  # fmt: skip
    joint = float(np.sum((X @ g - Y) ** 2))
    assert math.isclose(doc["likelihood_ratio"]["statistic"], joint - sep, rel_tol=1e-4)
    assert doc["likelihood_ratio"]["dof"] == result.likelihood_ratio.dof == 8 * 3 - 12


def test_the_joint_standard_errors_cover_the_truth_as_often_as_they_should():
    """Over 100 noise draws and truths, the joint series' and shared value's truths fall
    within 1 and 2 standard errors about 68 % and 95 % of the time (binomial bounds)."""
    from scipy.stats import binom

    from identify.survey import joint_fit

    spec = JointSpec(shared=("f_T1_hz",), fourier=("h_IP1.z",), order=1)
    z = []
    for seed in range(100):
        rng = np.random.default_rng(1000 + seed)
        truth = rng.normal(size=12)
        probs, design, space = _linear_problems(rng, truth)
        doc = joint_fit(probs, _separate_rows(probs, design, space), spec).to_json()
        c = doc["coefficients"]["h_IP1.z"]
        scale = float(np.asarray(space.scale)[NAMES.index("h_IP1.z")])
        x0 = float(np.asarray(space.start)[NAMES.index("h_IP1.z")])
        for k, key in enumerate(("c0", "cos1", "sin1")):
            tv = (x0 if k == 0 else 0.0) + scale * truth[k]
            z.append((c[key]["value"] - tv) / c[key]["se"])
        f = doc["coefficients"]["f_T1_hz"]
        z.append((f["value"] - space.free_of_u(np.array([0, 0, truth[11]]))[2]) / f["se"])
    z = np.abs(np.array(z))
    n = z.size
    for k, p in ((1.0, 0.6827), (2.0, 0.9545)):
        # The draws of one seed share a fit: bounds for n / 4 independent draws, 99.9 %.
        m = n // 4
        lo, hi = binom.ppf(0.0005, m, p) / m, binom.ppf(0.9995, m, p) / m
        frac = float(np.mean(z < k))
        # The inflation (>= 1) can only widen the errors: allow coverage above nominal.
        assert lo <= frac <= max(hi, p + 0.04), (k, frac, lo, hi)
