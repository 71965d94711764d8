"""``identify fit`` end to end through the installed command: its defaults on a record it
did not make, Ctrl-C, multi-start options, and ``synth``'s solver."""

import json
import math
import os
import signal
import subprocess
import time

import pytest
from helpers import EXE, ROOT
from helpers import run_identify as _run

from identify.parameters import NAMES
from identify.records import read_record


def _strict(text: str):
    """JSON as other tools read it: NaN and Infinity are refused."""

    def refuse(c):
        raise ValueError(f"non-standard JSON constant {c}")

    return json.loads(text, parse_constant=refuse)


def _flat(nested: dict) -> dict:
    out = {
        f"{g}.{a}": nested[g][i]
        for g in ("alpha_IP1", "alpha_T1", "h_IP1", "h_T1")
        for i, a in enumerate("xyz")
    }
    out["f_T1_hz"] = nested["f_T1_hz"]
    return out


def _fit(out, *args):
    """``identify fit ARGS --out OUT --no-plots --quiet``: the process and its fit.json."""
    p = _run("fit", *args, "--out", str(out), "--no-plots", "--quiet")
    return p, _strict((out / "fit.json").read_text())


def test_default_fit_on_the_independent_record(tmp_path):
    """The README's main job, with every default, on the record made by the independent
    NumPy/SciPy implementation (80 Hz, its own truth): the misfit falls by more than
    1,000 and every parameter reported identifiable lies within 3 standard errors of the
    truth in the record's header."""
    rec_path = ROOT / "identify" / "data" / "records" / "independent_theta0_80hz.csv"
    out = tmp_path / "fit"
    _, fit = _fit(out, "--theta", "0", "--record", str(rec_path))
    meta = read_record(rec_path).meta
    truth = {}
    for g in ("alpha_IP1", "alpha_T1", "h_IP1", "h_T1"):
        for a, v in zip("xyz", meta[f"truth_{g}"].split(",")):
            truth[f"{g}.{a}"] = float(v)
    truth["f_T1_hz"] = float(meta["truth_f_T1_hz"])
    assert fit["converged"], fit["stop_reason"]
    assert fit["loss_reduction"] > 1e3
    p, se = _flat(fit["parameters"]), _flat(fit["standard_errors"])
    assert len(fit["identifiable"]) >= 5
    for n in fit["identifiable"]:
        assert abs(p[n] - truth[n]) <= 3 * se[n], (n, p[n], truth[n], se[n])
    assert p["f_T1_hz"] == pytest.approx(truth["f_T1_hz"], rel=1e-3)


def _interrupt_after(cmd, iteration: int, stage: str = "main", sig=signal.SIGINT):
    """Run ``cmd``; send ``sig`` once the progress line of ``iteration`` in ``stage``
    appears. Returns the exit code and stderr."""
    with subprocess.Popen(
        cmd,
        cwd=ROOT,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    ) as p:
        lines = []
        for line in p.stderr:
            lines.append(line)
            if f" iter {iteration:3d}/" in line and f"  {stage} (" in line:
                p.send_signal(sig)
                break
        rest = p.stderr.read()
        return p.wait(timeout=300), "".join(lines) + rest


@pytest.mark.parametrize(
    "sig, code",
    [(signal.SIGINT, 130), pytest.param(signal.SIGTERM, 143, marks=pytest.mark.slow)],
    ids=["SIGINT", "SIGTERM"],
)
def test_ctrl_c_keeps_the_best_parameters(tmp_path, sig, code):
    """``identify fit --theta 0`` (the README's main job, without its global stage, whose
    interruption is checked below) interrupted by SIGINT (Ctrl-C) or SIGTERM after the
    first iteration of its main stage: exit 130 or 143, no traceback, the checkpoint at
    the last completed iteration, and fit.json with the best parameters found so far
    (not the start), in strict JSON. (The same compiled functions as the default fit
    above, from the persistent compilation cache.)"""
    out = tmp_path / "fit"
    cmd = [EXE, "fit", "--theta", "0", "--out", str(out), "--no-plots", "--global", "none"]
    rc, err = _interrupt_after(cmd, 1, stage="main", sig=sig)
    assert rc == code, err
    assert "Traceback" not in err, err
    ck = _strict((out / "checkpoint.json").read_text())
    fit = _strict((out / "fit.json").read_text())
    assert ck["stage"] == "main" and ck["iteration"] >= 1
    assert fit["interrupted"]["signal"] == signal.Signals(sig).name
    assert _flat(fit["parameters"]) == pytest.approx(_flat(ck["best_parameters"]), rel=1e-12)
    assert any(abs(v) > 0 for v in ck["best_u"])
    assert fit["parameters"]["f_T1_hz"] != fit["initial_parameters"]["f_T1_hz"]
    assert fit["final_loss"] < 0.5 * fit["initial_loss"]
    assert fit["standard_errors"]["f_T1_hz"] is None
    assert "interrupted" in fit["identifiability"]["error"]
    assert "--resume" in err


def test_synth_takes_a_solver_and_records_it(tmp_path):
    out = tmp_path / "s.csv"
    p = _run(
        "synth",
        "--theta",
        "0",
        "--duration",
        "6",
        "--fs",
        "50",
        "--solver",
        "kvaerno5chord",
        "--out",
        str(out),
    )
    rec = read_record(out)
    assert rec.meta["solver"] == "kvaerno5chord"
    assert math.isclose(float(rec.meta["noise_urad"]), 0.02)
    assert "kvaerno5chord" in p.stderr
    help_text = " ".join(_run("synth", "-h").stdout.split())
    assert "kvaerno5" in help_text and "does not share" in help_text


@pytest.mark.slow
@pytest.mark.parametrize("stage", ["warm", "main"])
def test_sigint_then_resume_matches_the_uninterrupted_cli_fit(tmp_path, stage):
    """The acceptance of the interruption issue, through the installed command and a real
    SIGINT after the third iteration of the warm (linear) or the main (nonlinear) stage:
    the resumed fit ends at the uninterrupted fit's parameters to 1e-8."""
    # The issue's own case for the main stage (from the nominal values, without the global
    # stage, the nonlinear stage takes many iterations); the linear warm start for the warm
    # stage.
    args = ["fit", "--theta", "0", "--free", "f_T1_hz,h_T1", "--max-iter", "6"]
    args += ["--sim-duration", "30", "--no-plots", "--global", "none"]
    args += ["--warm-start", "none" if stage == "main" else "linear"]
    _run(*args, "--out", str(tmp_path / "full"))
    full = _strict((tmp_path / "full" / "fit.json").read_text())
    rc, err = _interrupt_after([EXE, *args, "--out", str(tmp_path / "cut")], 3, stage)
    assert rc == 130, err
    cut = _strict((tmp_path / "cut" / "fit.json").read_text())
    assert cut["interrupted"]["stage"] == stage
    _run(*args, "--out", str(tmp_path / "cut"), "--resume")
    resumed = _strict((tmp_path / "cut" / "fit.json").read_text())
    assert resumed["resumed"]
    a, b = _flat(full["parameters"]), _flat(resumed["parameters"])
    for n in a:
        assert b[n] == pytest.approx(a[n], rel=1e-8, abs=0), n
    assert [h["iteration"] for h in resumed["history"]] == [h["iteration"] for h in full["history"]]


def _global_rows_done(path) -> int:
    """Fits of the global stage that ``path`` (a checkpoint.json) holds the end points of;
    0 while there is none, or one of another stage."""
    try:
        ck = json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return 0
    if ck.get("stage") != "global" or not ck.get("global_chunks"):
        return 0
    return len(ck["global_chunks"]["cost"])


def test_sigint_in_the_global_stage_then_resume_matches_the_uninterrupted_cli_fit(tmp_path):
    """A real SIGINT once the global stage has checkpointed its first chunk, through the
    installed command: exit 130, the checkpoint keeps the finished chunks (stage
    ``global``), and ``--resume`` takes them from it, runs only the others and ends at the
    uninterrupted fit's parameters to 1e-8."""
    args = ["fit", "--theta", "0", "--free", "f_T1_hz,h_T1", "--max-iter", "3"]
    args += ["--sim-duration", "30", "--no-plots"]
    _run(*args, "--out", str(tmp_path / "full"))
    full = _strict((tmp_path / "full" / "fit.json").read_text())
    cut = tmp_path / "cut"
    ckpt = cut / "checkpoint.json"
    with subprocess.Popen(
        [EXE, *args, "--out", str(cut)],
        cwd=ROOT,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    ) as p:
        while p.poll() is None and _global_rows_done(ckpt) == 0:
            time.sleep(0.01)
        assert p.poll() is None, "the fit ended before its global stage was checkpointed"
        p.send_signal(signal.SIGINT)
        err = p.stderr.read()
        rc = p.wait(timeout=300)
    assert rc == 130, err
    assert "Traceback" not in err, err
    done = _global_rows_done(ckpt)
    # The stage's fits: the profile's, then their releases.
    assert 0 < done < 2 * full["global_search"]["fits"], err
    assert "--resume" in err
    p = _run(*args, "--out", str(cut), "--resume")
    assert f"global stage: {done} of " in p.stderr, p.stderr
    resumed = _strict((cut / "fit.json").read_text())
    assert resumed["resumed"]
    a, b = _flat(full["parameters"]), _flat(resumed["parameters"])
    for n in a:
        assert b[n] == pytest.approx(a[n], rel=1e-8, abs=0), n
    assert resumed["global_search"] == full["global_search"]


def test_fit_says_when_it_does_not_explain_the_record(tmp_path):
    """The bundled Table 5 record fitted with every parameter but f_T1 held at its nominal
    value cannot be explained: ``adequate: false`` and a warning naming the likely causes
    (the linear fast path for speed: it agrees with the nonlinear model to 1e-4, far below
    the misfit the held parameters leave; a fit that explains its record is checked in
    tests/test_fit.py). The same run checks that ``--starts N --seed S`` reach the fit:
    fit.json's global-stage report has N starts per f_T1 value, drawn with seed S."""
    p, fit = _fit(
        tmp_path / "fit",
        "--theta",
        "0",
        "--model",
        "linear",
        "--free",
        "f_T1_hz",
        "--starts",
        "3",
        "--seed",
        "5",
        "--warm-max-iter",
        "6",
    )
    q = fit["fit_quality"]
    assert fit["adequate"] is False
    assert q["ratio"] > 10 and q["tail_probability"] < 0.01
    assert "warning: the fit does not explain the record" in p.stderr
    assert "another basin" in p.stderr
    g = fit["global_search"]
    assert g["starts_per_point"] == 3 and g["seed"] == 5 and g["fits"] == 41 * 3
    assert g["basins"][0]["objective"] == g["best_objective"]
    assert set(fit["fixed"]) == set(NAMES) - {"f_T1_hz"}
