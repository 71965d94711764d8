"""``identify survey``: a 2-worker Dask LocalCluster survey end to end (rows, failures,
resumption), and the joint fit's algebra against what it must reduce to."""

import csv
import json
import math

import numpy as np
import pytest
from helpers import ROOT
from test_cli import _run

from identify import UserError
from identify.parameters import NAMES
from identify.records import read_record, window, write_record
from identify.survey import JointSpec, fourier_basis
from identify.survey._joint import _layout

RECORDS = ROOT / "data" / "records"
QUICK = (
    "--window", "0:25", "--model", "frozen", "--global", "none", "--warm-start", "none",
    "--max-iter", "2", "--workers", "2", "--no-plots",
)  # fmt: skip


def _rows(out):
    with open(out / "survey.csv", newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def survey(tmp_path_factory):
    """Two short records and one too short to fit, surveyed on a 2-worker LocalCluster."""
    tmp = tmp_path_factory.mktemp("survey")
    short = tmp / "short_theta90.csv"
    write_record(short, window(read_record(RECORDS / "goes8_theta90_table5.csv"), 0.0, 12.0))
    recs = [RECORDS / "goes8_theta0_table5.csv", RECORDS / "goes8_theta45_table5.csv", short]
    out = tmp / "out"
    p = _run("survey", *map(str, recs), *QUICK, "--out", str(out), check=False)
    return recs, out, p


def test_a_survey_fits_each_record_at_its_angle_and_a_failure_stops_nothing(survey):
    recs, out, p = survey
    assert p.returncode == 1, p.stderr  # one record failed
    rows = {r["record"]: r for r in _rows(out)}
    assert set(rows) == {str(r) for r in recs}
    failed = rows[str(recs[2])]
    assert failed["status"] == "failed" and "Welch segment" in failed["error"], failed
    for rec, theta in ((recs[0], 0.0), (recs[1], 45.0)):
        row = rows[str(rec)]
        assert row["status"] == "ok", row
        assert float(row["theta_deg"]) == theta
        # The row is the record's own fit, as `identify fit` writes it in its folder.
        fit = json.loads((out / "records" / rec.stem / "fit.json").read_text())
        assert fit["theta_deg"] == theta and fit["model"] == "frozen"
        assert math.isclose(float(row["misfit"]), fit["final_loss"], rel_tol=1e-12)
        assert math.isclose(float(row["h_T1.y"]), fit["parameters"]["h_T1"][1], rel_tol=1e-12)
        assert math.isclose(float(row["h_T1.y_se"]), fit["standard_errors"]["h_T1"][1], rel_tol=1e-12)
        assert float(row["misfit"]) <= fit["initial_loss"]
    doc = json.loads((out / "survey.json").read_text())
    assert doc["records"] == 3 and doc["failed"] == 1 and doc["units"]["f_T1_hz"] == "Hz"
    assert f"failed: {recs[2]}" in p.stderr
    # Each record's folder logs every start of its fit: one each here.
    for rec in recs[:2]:
        log = (out / "records" / rec.stem / "attempts.log").read_text().splitlines()
        assert len(log) == 1 and log[0].startswith("start "), log


def test_resume_keeps_the_finished_records_and_refits_only_the_rest(survey):
    recs, out, _ = survey
    before = {r["record"]: r for r in _rows(out)}
    p = _run("survey", *map(str, recs), *QUICK, "--out", str(out), "--resume", check=False)
    assert p.returncode == 1, p.stderr
    assert "kept 2 finished records" in p.stderr
    after = {r["record"]: r for r in _rows(out)}
    for rec in recs[:2]:
        assert after[str(rec)] == before[str(rec)]  # the same row, not a new fit
    assert after[str(recs[2])]["status"] == "failed"  # tried again


def test_without_resume_an_existing_survey_is_not_overwritten(survey):
    recs, out, _ = survey
    p = _run("survey", str(recs[0]), *QUICK, "--out", str(out), check=False)
    assert p.returncode == 2
    assert "holds a survey already" in p.stderr and "--resume" in p.stderr


def test_a_bad_record_is_named_before_any_work(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("# theta_deg: 0\nt_s,roll_urad,pitch_urad,yaw_urad\n0,1,2\n")
    p = _run("survey", str(RECORDS / "goes8_theta0_table5.csv"), str(bad), *QUICK,
             "--out", str(tmp_path / "o"), check=False)  # fmt: skip
    assert p.returncode == 2 and str(bad) in p.stderr, p.stderr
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
