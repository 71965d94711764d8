"""The one pipeline of a record fit (identify.fit.problem_for, fit_record) and the fit as
computation: run_fit reads and writes nothing, checkpoints reach a callback."""

import json
import os

import pytest
from helpers import ROOT

from identify import UserError
from identify.fit import (
    Checkpoint,
    FitOptions,
    GlobalSearch,
    RecordSource,
    Stopping,
    WarmStart,
    fit_angle,
    fit_record,
    problem_for,
    run_fit,
    silent,
)
from identify.parameters import nested_to_values

RECORD = ROOT / "identify" / "data" / "records" / "goes8_theta45_table5.csv"
QUICK = FitOptions(
    free=("f_T1_hz", "h_T1.y"),
    model="frozen",
    global_search=GlobalSearch(enabled=False),
    warm_start=WarmStart(enabled=False),
    stopping=Stopping(max_iter=3),
)


def test_the_angle_comes_from_the_header_and_a_different_one_is_refused():
    assert fit_angle(45.0, None, "r.csv") == 45.0
    assert fit_angle(45.0, 45.0, "r.csv") == 45.0
    with pytest.raises(UserError) as e:
        fit_angle(45.0, 0.0, "r.csv")
    assert e.value.field == "theta_deg" and "r.csv" in str(e.value)


def test_problem_for_reads_the_angle_and_the_model_named():
    problem, opts = problem_for(RecordSource(record=str(RECORD)), QUICK)
    assert opts.theta_deg == 45.0 and problem.record.theta_deg == 45.0
    nominal = problem.prior_values
    problem5, _ = problem_for(RecordSource(record=str(RECORD), params="table5"), QUICK)
    # Table 5 at 45 deg: T1 at 1.79 Hz against the finite-element 1.832541 Hz (Table 2).
    assert nominal["f_T1_hz"] == pytest.approx(1.832541)
    assert problem5.prior_values["f_T1_hz"] == pytest.approx(1.79)
    with pytest.raises(UserError, match="the fit asks for `theta_deg` 0"):
        problem_for(RecordSource(record=str(RECORD)), FitOptions(theta_deg=0.0))


def test_run_fit_writes_nothing_and_hands_checkpoints_to_the_caller(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    problem, opts = problem_for(RecordSource(record=str(RECORD)), QUICK)
    seen: list[Checkpoint] = []
    result = run_fit(problem, opts, progress=silent, on_checkpoint=seen.append)
    assert os.listdir(tmp_path) == []
    assert seen and seen[-1].iteration == result.iterations_by_stage["main"]
    assert seen[-1].stage == "main"
    # The last checkpoint's best point is the result.
    best = nested_to_values(seen[-1].best_parameters)
    assert result.parameters == pytest.approx(best, rel=1e-12)


def test_fit_record_writes_the_results_and_continues_from_its_checkpoint(tmp_path):
    out = tmp_path / "fit"
    _, first, files = fit_record(RecordSource(record=str(RECORD)), QUICK, out, plots=False)
    assert [f.name for f in files] == ["fit.json", "fitted_spacecraft.toml"]
    doc = json.loads((out / "fit.json").read_text())
    assert doc["parameters"]["f_T1_hz"] == pytest.approx(first.parameters["f_T1_hz"], rel=1e-12)
    assert (out / "checkpoint.json").exists()
    # The same fit resumed from its finished checkpoint: nothing redone, the same answer.
    _, again, _ = fit_record(RecordSource(record=str(RECORD)), QUICK, out, resume=True, plots=False)
    assert again.resumed
    assert again.parameters == pytest.approx(first.parameters, rel=1e-12)
