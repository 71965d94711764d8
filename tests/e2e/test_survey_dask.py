"""``identify survey`` through the installed command: a 2-worker Dask LocalCluster survey
end to end (rows, failures, resumption)."""

import csv
import json
import math

import pytest
from helpers import ROOT
from helpers import run_identify as _run

from identify.records import read_record, window, write_record

RECORDS = ROOT / "identify" / "data" / "records"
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
        assert math.isclose(
            float(row["h_T1.y_se"]), fit["standard_errors"]["h_T1"][1], rel_tol=1e-12
        )
        assert float(row["misfit"]) <= fit["initial_loss"]
    doc = json.loads((out / "survey.json").read_text())
    assert doc["records"] == 3 and doc["failed"] == 1 and doc["units"]["f_T1_hz"] == "Hz"
    assert f"failed: {recs[2]}" in p.stderr
    # Each record's folder logs every start and end of its fit: one each here.
    for rec in recs[:2]:
        log = (out / "records" / rec.stem / "attempts.log").read_text().splitlines()
        assert [a.split()[0] for a in log] == ["start", "done"], log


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


def test_resumed_with_other_settings_the_records_are_fitted_afresh(survey):
    """A finished row of other settings is not kept, and the record's checkpoint of the
    other fit is set aside (not resumed, not fatal)."""
    recs, out, _ = survey
    p = _run("survey", str(recs[0]), *QUICK, "--prior-width", "2.5", "--out", str(out), "--resume",
             check=False)  # fmt: skip
    assert p.returncode == 0, p.stderr
    assert "kept" not in p.stderr
    folder = out / "records" / recs[0].stem
    log = [a.split()[0] for a in (folder / "attempts.log").read_text().splitlines()]
    assert log[-2:] == ["start", "done"] and log.count("start") == 2, log
    assert (folder / "checkpoint.json.other").exists()
    fit = json.loads((folder / "fit.json").read_text())
    assert fit["prior_width"] == 2.5
