"""The installed ``identify`` console script, as a process: each command answers ``-h``,
and the quick commands run, write their output and refuse bad input with exit code 2 and
one line on stderr (in process, the same cases: tests/identify/test_cli.py and
test_cli_errors.py; ``fit`` and ``synth``: test_cli_fit.py; ``survey``:
test_survey_dask.py)."""

import json
import subprocess
import sys
import tomllib

import numpy as np
import pytest
from helpers import ROOT, TABLE4_PRESENT
from helpers import run_identify as _run

from identify.commands import ALL
from identify.records import read_record

TABLE5_THETA0 = ROOT / "identify" / "data" / "records" / "goes8_theta0_table5.csv"
CTS_INPUT = ROOT / "identify" / "data" / "cts_like_array.toml"
COMMANDS = ["fit", "survey", "sweep", "simulate", "synth", "frequencies", "psd", "plot", "fem"]


def test_every_command_answers_help():
    assert sorted(m.__name__.rsplit(".", 1)[-1] for m in ALL) == sorted(COMMANDS)
    for command in COMMANDS:
        p = _run(command, "-h")
        assert p.stdout.startswith(f"usage: identify {command}"), (command, p.stdout)
        assert p.stderr == "", (command, p.stderr)


def test_frequencies_json_reproduces_table4():
    p = _run("frequencies", "--theta", "0", "--array-modes", "5", "--sail-modes", "5", "--json")
    f = json.loads(p.stdout)["system_frequencies_hz"]
    assert f == sorted(f) and len(f) == 10
    np.testing.assert_allclose(f, TABLE4_PRESENT, rtol=5e-3)


def test_simulate_writes_a_valid_record(tmp_path):
    out = tmp_path / "sim.csv"
    _run("simulate", "--theta", "45", "--params", "table5", "--duration", "4", "--fs", "50",
         "--out", out)  # fmt: skip
    rec = read_record(out)
    assert rec.n_samples == 200 and rec.fs_hz == 50.0 and rec.theta_deg == 45.0
    assert np.all(np.isfinite(rec.attitude_urad)) and np.abs(rec.attitude_urad).max() > 1.0


def test_sweep_writes_its_grid(tmp_path):
    out = tmp_path / "sw"
    _run("sweep", "--theta", "0", "--param", "h_T1.x", "--values", "-3:0:3", "--out", out)
    rows = [
        ln
        for ln in (out / "sweep.csv").read_text().splitlines()
        if ln.strip() and not ln.startswith("#")
    ]
    assert rows[0].startswith("h_T1.x,data_misfit,")
    assert [float(r.split(",")[0]) for r in rows[1:]] == [-3.0, -1.5, 0.0]


def test_psd_and_plot_of_the_bundled_record(tmp_path):
    p = _run("psd", TABLE5_THETA0, "--json", "--plot", tmp_path / "psd.png")
    doc = json.loads(p.stdout)
    assert [f["path"] for f in doc["files"]] == [str(TABLE5_THETA0)]
    _run("plot", TABLE5_THETA0, "--plot", tmp_path / "t.png", "--window", "0:20")
    for png in ("psd.png", "t.png"):
        assert (tmp_path / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_fem_writes_a_spacecraft_file(tmp_path):
    src = tmp_path / "in.toml"
    text = CTS_INPUT.read_text()
    src.write_text(
        text.replace("n_along = 20", "n_along = 8").replace("n_across = 4", "n_across = 2")
    )
    _run("fem", src, "--modes", "4", "--out", tmp_path / "cts.toml")
    craft = tomllib.loads((tmp_path / "cts.toml").read_text())
    assert [len(a["modes"]) for a in craft["appendages"]] == [4, 4]


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["frequencies", "--theta", "0", "--params", "no_such_file.toml"], "no_such_file.toml"),
        (["simulate", "--theta", "0", "--solver", "euler", "--duration", "1"], "unknown solver"),
        (["fit", "--theta", "0", "--record", "no_such_record.csv"], "no_such_record.csv"),
        (["frequencies", "--theta", "nan"], "--theta"),
    ],
)
def test_bad_input_is_one_line_and_exit_code_2(args, fragment):
    p = _run(*args, check=False)
    assert p.returncode == 2, p.stderr
    last = [ln for ln in p.stderr.splitlines() if ln.strip()][-1]
    assert fragment in last and last.startswith("identify "), p.stderr
    assert "Traceback" not in p.stderr


_EXIT_WHILE_COMPILING = """
import sys, time
import identify.cli as cli
from identify._runtime import setup_jax
setup_jax()
import jax.numpy as jnp
from identify.fit._lm import StepAhead

def slow(u, *, forward_mode=False):
    x = u
    for _ in range(400):  # a graph that takes seconds to compile
        x = jnp.sin(x) * 1.0001 + jnp.cos(x[::-1])
    return jnp.stack([x[0], x[1]]), jnp.asarray(True)

def interrupted(argv):
    StepAhead(slow, 2)
    time.sleep(3.0)  # the compilation is in flight, and ends during the shutdown
    print("written", flush=True)
    return 130

cli._run = interrupted
sys.exit(cli.main())
"""


def test_exit_while_a_step_compiles_ahead_is_the_commands_exit_code(tmp_path):
    """A fit interrupted while its next stage's step still compiles in the background
    (identify.fit._lm.StepAhead) exits with its own code and output; ended by the
    interpreter's shutdown instead, the thread aborts the process (SIGABRT, code 134)."""
    script = tmp_path / "exit_while_compiling.py"
    script.write_text(_EXIT_WHILE_COMPILING)
    p = subprocess.run(
        [sys.executable, str(script)], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert p.returncode == 130, p.stderr
    assert p.stdout == "written\n"
    assert "terminate called" not in p.stderr, p.stderr
