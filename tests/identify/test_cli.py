"""The ``identify`` command line in process (``identify.cli.main``): its JSON, its records
and its errors (the console script itself: tests/e2e/test_console_script.py)."""

import json

import numpy as np
import pytest
from helpers import TABLE4_PRESENT
from helpers import cli as _run

from identify.records import read_record


def test_frequencies_json_reproduces_table4():
    p = _run("frequencies", "--theta", "0", "--array-modes", "5", "--sail-modes", "5", "--json")
    out = json.loads(p.stdout)
    f = out["system_frequencies_hz"]
    assert f == sorted(f) and len(f) == 10
    np.testing.assert_allclose(f, TABLE4_PRESENT, rtol=5e-3)


def test_simulate_writes_a_valid_record(tmp_path):
    out = tmp_path / "sim.csv"
    _run(
        "simulate",
        "--theta",
        "45",
        "--params",
        "table5",
        "--duration",
        "4",
        "--fs",
        "50",
        "--out",
        str(out),
    )
    rec = read_record(out)
    assert rec.n_samples == 200 and rec.fs_hz == 50.0 and rec.theta_deg == 45.0
    assert rec.sensor == "corrected" and rec.meta["params"] == "table5"
    assert np.all(np.isfinite(rec.attitude_urad)) and np.abs(rec.attitude_urad).max() > 1.0


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["frequencies", "--theta", "0", "--params", "no_such_file.toml"], "no_such_file.toml"),
        (["frequencies", "--theta", "30", "--params", "table5"], "no row for theta = 30 deg"),
        (["frequencies", "--theta", "0", "--array-modes", "9"], "--array-modes 9"),
        (["simulate", "--theta", "0", "--solver", "euler", "--duration", "1"], "unknown solver"),
        (["fit", "--theta", "0", "--record", "no_such_record.csv"], "no_such_record.csv"),
    ],
)
def test_bad_input_is_a_clear_error(args, fragment):
    p = _run(*args, check=False)
    assert p.returncode == 2, p.stderr
    assert fragment in p.stderr
    assert "Traceback" not in p.stderr
