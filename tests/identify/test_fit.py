"""The identification loop: recovery from a perturbed start, checkpoints, invalid models."""

import json
import math

import jax.numpy as jnp
import numpy as np
import pytest
from helpers import goes8, header_truth
from helpers import linear_record as _linear_record

import flexjax as fj
from identify import ProgressMeter
from identify.fit import (
    FitOptions,
    GlobalSearch,
    Stopping,
    WarmStart,
    build_problem,
    fit_in_folder,
    silent,
)
from identify.loss import LossSettings
from identify.objective import mass_matrix_ok
from identify.parameters import parameter_space, read_values, with_values
from identify.records import Record

FS = 50.0
DURATION = 12.0
SETTINGS = LossSettings(nperseg=512)  # 10.24 s at 50 Hz
FREE = ("h_IP1.x", "h_T1.y", "f_T1_hz")


@pytest.fixture(scope="module")
def truth_record():
    """A short noise-free steady-state record of the Table 5 model at theta = 0."""
    sc = goes8(variant="table5", theta_deg=0.0)
    sim = fj.simulate(sc, 0.0, duration_s=DURATION, fs_hz=FS)
    rec = Record(
        t_s=np.asarray(sim.t),
        attitude_urad=np.asarray(sim.attitude_urad),
        fs_hz=FS,
        theta_deg=0.0,
        sensor="corrected",
        meta={"source": "test"},
    )
    return sc, rec


def _problem(truth_record, perturb=(0.9, 1.1, 0.98)):
    truth_sc, rec = truth_record
    truth = read_values(truth_sc)
    start = dict(truth)
    for n, f in zip(FREE, perturb):
        start[n] = truth[n] * f
    base = with_values(truth_sc, jnp.asarray([start[n] for n in read_values(truth_sc)]))
    # Near the truth already: the nonlinear LM alone (no global stage, no linear warm
    # start) is the test, on the Welch loss (12 s is too short to read the noise between
    # the step harmonics that the line loss needs).
    opts = FitOptions(
        theta_deg=0.0,
        free=FREE,
        loss="welch",
        stopping=Stopping(max_iter=8, ftol=1e-6),
        warm_start=WarmStart(enabled=False),
        global_search=GlobalSearch(enabled=False),
    )
    return build_problem(rec, base, opts, settings=SETTINGS), opts, truth


@pytest.mark.slow
def test_recovers_parameters_from_perturbed_start(truth_record, tmp_path):
    problem, opts, truth = _problem(truth_record)
    result = fit_in_folder(problem, opts, tmp_path, progress=silent)
    p = result.to_json()["parameters"]
    assert result.final_misfit < 1e-4 * result.initial_misfit
    assert p["h_IP1"][0] == pytest.approx(truth["h_IP1.x"], rel=2e-3)
    assert p["h_T1"][1] == pytest.approx(truth["h_T1.y"], rel=2e-3)
    assert p["f_T1_hz"] == pytest.approx(truth["f_T1_hz"], rel=2e-4)
    # the frozen ones did not move
    assert p["h_T1"][0] == pytest.approx(truth["h_T1.x"], rel=0, abs=0)
    # results on disk: fit.json with the documented keys; a spacecraft file that loads
    d = json.loads((tmp_path / "fit.json").read_text())
    for key in (
        "theta_deg",
        "parameters",
        "initial_parameters",
        "standard_errors",
        "initial_loss",
        "final_loss",
        "iterations",
        "wall_s",
        "converged",
    ):
        assert key in d
    assert d["standard_errors"]["f_T1_hz"] > 0
    sc = fj.load_spacecraft(tmp_path / "fitted_spacecraft.toml")
    assert float(sc.appendage("array").frequency_hz[3]) == pytest.approx(p["f_T1_hz"])


def test_invalid_mass_matrix_is_detected():
    sc = goes8()
    space = parameter_space(sc)
    assert bool(mass_matrix_ok(space.spacecraft(jnp.zeros(13)), jnp.zeros(1)))
    # h_IP1.x ten times larger than the array inertia allows
    u = jnp.zeros(13).at[6].set(9.0)
    assert not bool(mass_matrix_ok(space.spacecraft(u), jnp.zeros(1)))


def test_the_warm_stage_runs_by_default_only_without_the_global_stage():
    off = GlobalSearch(enabled=False)
    assert not FitOptions(theta_deg=0.0).uses_warm_start
    assert FitOptions(theta_deg=0.0, global_search=off).uses_warm_start
    assert FitOptions(theta_deg=0.0, warm_start=WarmStart(enabled=True)).uses_warm_start
    no = WarmStart(enabled=False)
    assert not FitOptions(theta_deg=0.0, global_search=off, warm_start=no).uses_warm_start
    # the warm stage is the linear model's: a fit with another main model has none
    assert not FitOptions(theta_deg=0.0, model="linear", global_search=off).uses_warm_start


def test_parameter_space_round_trip():
    sc = goes8()
    space = parameter_space(sc)
    vals = read_values(goes8(variant="table5", theta_deg=90.0))
    u = space.u_of(vals)
    back = space.as_dict(u)
    for k, v in vals.items():
        assert back[k] == pytest.approx(v, rel=1e-12, abs=1e-12)
    assert math.isfinite(float(jnp.sum(u)))


@pytest.mark.slow
def test_global_stage_finds_the_basin_the_local_fit_misses(tmp_path):
    """The record made by the independent NumPy/SciPy implementation with a truth far from
    the finite-element values (theta = 90 deg, every IP1/T1 coefficient 1.5 times as far
    from nominal as Table 5, f_T1 = 1.76 Hz, just below the third step harmonic; its
    header has the truth). From the finite-element values with f_T1 at 1.86 Hz, above the
    third step harmonic (1.775 Hz) where the truth lies below it, the local fit alone ends
    in another basin and says so (``adequate`` false); with the global stage (the default)
    from the same start f_T1 lands within 0.1 % of the truth, the fit is adequate, and
    every parameter it reports identifiable lies within 3 standard errors of the truth. The
    frozen model keeps the test quick."""
    import dataclasses

    from identify.records import read_record, record_for_fit
    from identify.spacecraft import load_default_spacecraft

    raw = read_record("identify/data/records/far_theta90_100hz.csv")
    rec = record_for_fit(raw, fs_model_hz=100.0)
    truth = header_truth(raw.meta)
    opts = FitOptions(theta_deg=90.0, model="frozen", stopping=Stopping(max_iter=60))
    base = load_default_spacecraft()
    start = {**read_values(base), "f_T1_hz": 1.86}
    with_global = fit_in_folder(
        build_problem(rec, base, opts, start_values=start), opts, tmp_path / "g", progress=silent
    )
    local = dataclasses.replace(opts, global_search=GlobalSearch(enabled=False))
    without = fit_in_folder(
        build_problem(rec, base, local, start_values=start), local, tmp_path / "l", progress=silent
    )
    g = with_global.global_search
    assert g.fits == 41 * 4 and g.reached_best >= 1
    assert with_global.parameters["f_T1_hz"] == pytest.approx(truth["f_T1_hz"], rel=1e-3)
    assert with_global.uncertainty.adequate
    unc = with_global.uncertainty
    assert len(unc.identifiable) >= 5
    for n in unc.identifiable:
        err = abs(with_global.parameters[n] - truth[n])
        assert err <= 3 * unc.standard_errors[n], (n, err, unc.standard_errors[n])
    assert without.uncertainty.adequate is False
    assert without.final_misfit > 100 * with_global.final_misfit
    assert without.parameters["f_T1_hz"] != pytest.approx(truth["f_T1_hz"], rel=2e-3)


def test_white_noise_level_from_the_record():
    """The record's noise level, with the model's own high-band spectrum (the stepping's)
    subtracted: within 12 % of the truth (40 s); without the subtraction it reads 2-4x high."""
    from identify.losses import white_noise_rms

    sc = goes8(variant="table5", theta_deg=0.0)
    clean, rec = _linear_record(sc, 0.0, 40.0, 100.0, 0.03, seed=7)
    est = white_noise_rms(rec.attitude_urad, 100.0, clean)
    np.testing.assert_allclose(est, 0.03, rtol=0.12)
    assert np.all(white_noise_rms(rec.attitude_urad, 100.0) > 1.5 * 0.03)


@pytest.mark.slow
@pytest.mark.parametrize("loss", ["lines", "welch"])
def test_standard_errors_match_the_spread_over_noise_seeds(tmp_path, loss):
    """Fits of 12 records that differ only in their noise (linear path, 3 free
    parameters, the others and the prior centre at the truth, so that only noise moves the
    estimates): the spread of the estimates against the reported standard errors, for
    both losses."""
    sc = goes8(variant="table5", theta_deg=0.0)
    base = sc
    free = ("h_IP1.x", "h_T1.y", "f_T1_hz")
    opts = FitOptions(
        theta_deg=0.0,
        free=free,
        model="linear",
        loss=loss,
        warm_start=WarmStart(enabled=False),
        global_search=GlobalSearch(enabled=False),
        stopping=Stopping(max_iter=30),
    )
    settings = LossSettings(nperseg=1024)
    est, se, se_f, adequate = [], [], [], []
    for seed in range(12):
        _, rec = _linear_record(sc, 0.0, 40.0, 50.0, 0.02, seed)
        prob = build_problem(rec, base, opts, settings=settings)
        res = fit_in_folder(prob, opts, tmp_path / str(seed), progress=silent).to_json()
        adequate.append(res["adequate"])
        p, s, sf = res["parameters"], res["standard_errors"], res["standard_errors_fisher"]
        est.append([p["h_IP1"][0], p["h_T1"][1], p["f_T1_hz"]])
        se.append([s["h_IP1"][0], s["h_T1"][1], s["f_T1_hz"]])
        se_f.append([sf["h_IP1"][0], sf["h_T1"][1], sf["f_T1_hz"]])
    spread = np.std(np.array(est), axis=0, ddof=1)
    ratio = spread / np.mean(se, axis=0)
    assert np.all((ratio > 0.55) & (ratio < 1.6)), (ratio, spread / np.mean(se_f, axis=0))
    # records the model explains: adequate at a 1 % tail, so at most about 1 in 12 is not
    assert sum(adequate) >= 10, adequate


# --------------------------------------------------------------------------------------
# Interruption and resume: a resumed fit ends where the uninterrupted one does and redoes
# no finished iteration, in the warm (linear) stage and in the main (nonlinear) stage.


def _two_stage(truth_record):
    import dataclasses

    problem, opts, truth = _problem(truth_record)
    opts = dataclasses.replace(
        opts,
        warm_start=WarmStart(enabled=True, max_iter=6),
        stopping=Stopping(max_iter=4, ftol=1e-12),
    )
    return problem, opts


class _Interrupt(ProgressMeter):
    """A progress callback that raises KeyboardInterrupt at iteration ``at`` of ``stage``
    and records every (stage, iteration) it is shown."""

    def __init__(self, stage=None, at=None):
        self.stage, self.at, self.seen = stage, at, []

    def update(self, it, total, text=""):
        note = text.split("of start)", 1)[1].strip()
        stage = note.split()[1] if note.startswith("start ") else note.split()[0]
        self.seen.append((stage, it, note.startswith("start ")))
        if stage == self.stage and it == self.at:
            raise KeyboardInterrupt


@pytest.fixture(scope="module")
def uninterrupted(truth_record, tmp_path_factory):
    problem, opts = _two_stage(truth_record)
    rec = _Interrupt()
    folder = tmp_path_factory.mktemp("full")
    result = fit_in_folder(problem, opts, folder, progress=rec)
    assert result.iterations_by_stage == {"main": 4, "warm": 6}
    return result, rec.seen, folder


@pytest.mark.slow
@pytest.mark.parametrize("stage", ["warm", "main"])
def test_interrupted_fit_resumes_to_the_uninterrupted_answer(
    truth_record, uninterrupted, tmp_path, stage
):
    from identify.fit import FitInterrupted

    full, _, _ = uninterrupted
    problem, opts = _two_stage(truth_record)
    with pytest.raises(FitInterrupted) as e:
        fit_in_folder(problem, opts, tmp_path, progress=_Interrupt(stage, 3))
    # fit.json holds the best point so far (not the start), strict JSON
    fit = json.loads(
        (tmp_path / "fit.json").read_text(), parse_constant=lambda c: pytest.fail(f"bare {c}")
    )
    ck = json.loads((tmp_path / "checkpoint.json").read_text())
    assert fit["interrupted"]["stage"] == stage and ck["stage"] == stage
    assert ck["iteration"] == 3
    best = problem.space.as_dict(jnp.asarray(ck["best_u"]))
    assert e.value.result.parameters == pytest.approx(best, rel=1e-12)
    assert fit["parameters"]["f_T1_hz"] == pytest.approx(best["f_T1_hz"], rel=1e-12)
    assert fit["parameters"]["f_T1_hz"] != pytest.approx(
        fit["initial_parameters"]["f_T1_hz"], rel=1e-9
    )
    # resume: no finished iteration redone, the same answer as without the interruption
    rec = _Interrupt()
    resumed = fit_in_folder(problem, opts, tmp_path, resume=True, progress=rec)
    assert resumed.resumed
    redone = [(s, it) for s, it, start in rec.seen if not start and s == stage and it <= 3]
    assert not redone, redone
    if stage == "main":
        assert not [s for s, it, start in rec.seen if s == "warm"]
    for name in FREE:
        assert resumed.parameters[name] == pytest.approx(full.parameters[name], rel=1e-8)
    assert resumed.iterations_by_stage == full.iterations_by_stage
    assert [h.iteration for h in resumed.history] == [h.iteration for h in full.history]


@pytest.mark.slow
def test_converged_is_false_when_no_step_succeeds(truth_record, tmp_path):
    """A fit whose every proposal is rejected does not report convergence."""
    import dataclasses

    from identify.fit import LMSettings, with_model
    from identify.models import LinearModel

    problem, opts, truth = _problem(truth_record)
    problem.objective = with_model(problem.objective, LinearModel())
    # a vanishing step cap: every proposal is too small to lower the misfit measurably...
    opts = dataclasses.replace(
        opts, model="linear", lm=LMSettings(max_step=1e-300), stopping=Stopping(max_iter=40)
    )
    result = fit_in_folder(problem, opts, tmp_path, progress=silent)
    # ... (1e-300 added to O(1) values leaves them unchanged), so all are rejected
    assert not [h for h in result.history if h.iteration > 0 and h.accepted]
    assert not result.converged
    assert "no step accepted" in result.stop_reason


@pytest.mark.slow
def test_a_start_at_the_minimum_is_converged(truth_record, tmp_path):
    """A fit started where another ended, on a noisy record (so the minimum's misfit is not
    zero) and with a prior too wide to move the minimum: no step lowers the objective, and
    the fit reports convergence (the gradient or Gauss-Newton's predicted decrease says it
    is at the minimum), not a failure."""
    import dataclasses

    truth_sc, rec = truth_record
    noise = np.random.default_rng(3).normal(0.0, 0.05, rec.attitude_urad.shape)
    noisy = dataclasses.replace(rec, attitude_urad=rec.attitude_urad + noise)
    _, opts, _ = _problem((truth_sc, noisy))
    opts = dataclasses.replace(opts, prior_width=1e6)

    def fit_from(values, out):
        base = with_values(truth_sc, jnp.asarray([values[n] for n in read_values(truth_sc)]))
        problem = build_problem(noisy, base, opts, settings=SETTINGS)
        return fit_in_folder(problem, opts, tmp_path / out, progress=silent)

    start = dict(read_values(truth_sc))
    start["h_T1.y"] *= 1.05
    first = fit_from(start, "first")
    assert first.converged, first.stop_reason
    again = fit_from(first.parameters, "again")
    assert again.converged, again.stop_reason
    assert again.final_misfit <= first.final_misfit * (1 + 1e-9)


def test_invalid_start_is_refused(truth_record, tmp_path):
    """A start whose mass matrix is not positive definite fails before any iteration."""
    from identify import FitFailed

    problem, opts, truth = _problem(truth_record)
    bad = dict(truth)
    bad["h_IP1.x"] = 10 * truth["h_IP1.x"]
    prob = build_problem(
        truth_record[1], problem.space.base, opts, start_values=bad, settings=SETTINGS
    )
    with pytest.raises(FitFailed, match="invalid at the start point"):
        fit_in_folder(prob, opts, tmp_path, progress=silent)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["lbfgs", "adam"])
def test_optax_methods_recover_parameters(truth_record, tmp_path, method):
    """L-BFGS and Adam on the linear fast path, from a perturbed start, on a record made by
    the linear path (so the model can reach it exactly)."""
    from identify.fit import OptaxSettings

    sc = goes8(variant="table5", theta_deg=0.0)
    _, rec = _linear_record(sc, 0.0, DURATION, FS, 0.0, seed=0)
    truth = read_values(sc)
    start = dict(truth)
    for n, f in zip(FREE, (0.97, 1.03, 0.995)):
        start[n] = truth[n] * f
    base = with_values(sc, jnp.asarray([start[n] for n in read_values(sc)]))
    opts = FitOptions(
        theta_deg=0.0,
        free=FREE,
        model="linear",
        method=method,
        loss="welch",
        warm_start=WarmStart(enabled=False),
        global_search=GlobalSearch(enabled=False),
        stopping=Stopping(max_iter=150 if method == "adam" else 60, ftol=1e-10, gtol=1e-9),
        optax=OptaxSettings(learning_rate=0.02),
    )
    problem = build_problem(rec, base, opts, settings=SETTINGS)
    result = fit_in_folder(problem, opts, tmp_path, progress=silent)
    assert result.final_misfit < 1e-3 * result.initial_misfit
    tol = {"lbfgs": 2e-3, "adam": 1e-2}[method]
    for n in FREE:
        assert result.parameters[n] == pytest.approx(
            truth[n], rel=tol * (0.1 if n == "f_T1_hz" else 1)
        )


def test_checkpoint_of_another_fit_is_refused(truth_record, uninterrupted):
    """The checkpoint names its fit: resuming it with another free set, or another
    simulated length, is refused before any work."""
    import dataclasses

    _, _, folder = uninterrupted
    problem, opts = _two_stage(truth_record)
    ck = json.loads((folder / "checkpoint.json").read_text())
    assert ck["stage"] == "main" and ck["iteration"] == 4 and ck["stop_reason"] is None
    for other, differs in (
        (dataclasses.replace(opts, free=("h_T1.y",)), "free"),
        (dataclasses.replace(opts, sim_duration_s=DURATION + 5.0), "sim_duration_s"),
    ):
        prob = build_problem(truth_record[1], problem.space.base, other, settings=SETTINGS)
        with pytest.raises(Exception, match=f"checkpoint is of another fit.*{differs}"):
            fit_in_folder(prob, other, folder, resume=True, progress=silent)


@pytest.mark.parametrize(
    "stage, says",
    [
        ("start", "while computing the start misfit"),
        ("global", "in the global stage (frozen model)"),
        ("warm", "in the warm stage (linear model)"),
    ],
)
def test_an_interruption_names_the_stage_it_came_in(truth_record, tmp_path, stage, says):
    from identify.fit._checkpoint import identity
    from identify.fit._driver import _Fit

    problem, opts = _two_stage(truth_record)
    fit = _Fit(problem, opts, identity(problem, opts), silent, None, lambda c: None)
    assert fit.stage_name == "start"
    fit.stage_name = stage
    result = fit._interrupted_result("SIGINT")
    assert says in result.stop_reason and result.interrupted.stage == stage
    assert not result.converged
