"""Hostile files and folders through the installed ``identify``: each case exits non-zero
within 30 s with one line naming the file, field or flag and no traceback, or does the
right thing. Two fits into one folder: the second is refused and the first's results are
intact. A resume from a damaged or forged checkpoint leaves ``fit.json`` as it was."""

from __future__ import annotations

import io
import json
import os
import resource
import shutil
import signal
import struct
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from helpers import EXE, ROOT
from helpers import run_identify as _run

from identify._io import LOCK_FILE

RECORD = ROOT / "identify" / "data" / "records" / "goes8_theta0_table5.csv"
SHORT = (
    "--theta", "0", "--model", "frozen", "--global", "none", "--max-iter", "2", "--no-plots",
    "--quiet", "--free", "h_T1.y,f_T1_hz", "--window", "0:40",
)  # fmt: skip


def _cmd(*args) -> list[str]:
    return ([EXE] if isinstance(EXE, str) else list(EXE)) + [str(a) for a in args]


def _refused(p, *fragments, wall_s=None):
    """One line on stderr, exit code 2, no traceback, naming each of `fragments`; with
    `wall_s`, within the time limit (:func:`_timed`)."""
    assert p.returncode == 2, (p.returncode, p.stderr[-3000:])
    assert "Traceback" not in p.stderr, p.stderr[-3000:]
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    last = lines[-1]
    assert last.startswith("identify "), lines
    for f in fragments:
        assert str(f) in last, (f, last)
    if wall_s is not None:
        wall, cpu, load = wall_s
        # 30 s on a machine of its own; on a shared one the wall clock stretches with
        # the load, the process's own CPU time does not.
        assert cpu < 30 and wall < 30 * max(1.0, load), (
            f"{wall:.1f} s ({cpu:.1f} s CPU, load {load:.1f})"
        )
    return last


def _timed(*args):
    """Run ``identify ARGS``: the process and ``(wall s, CPU s, load per core)``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = _run(*args, check=False)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return p, (wall, cpu, os.getloadavg()[0] / (os.cpu_count() or 1))


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    """A short fit (2 iterations, 2 parameters, frozen model): its folder."""
    out = tmp_path_factory.mktemp("fit") / "out"
    _run("fit", *SHORT, "--record", RECORD, "--out", out)
    assert (out / "checkpoint.json").exists() and (out / "fit.json").exists()
    assert not (out / LOCK_FILE).exists()
    return out


# ---- one output folder, one run


def test_a_second_fit_into_the_same_folder_is_refused_and_the_first_is_intact(tmp_path, fitted):
    out = tmp_path / "out"
    first = subprocess.Popen(
        _cmd("fit", *SHORT, "--record", RECORD, "--out", out),
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        t0 = time.perf_counter()
        while not (out / LOCK_FILE).exists():
            assert first.poll() is None, first.stderr.read()
            assert time.perf_counter() - t0 < 300, "the first fit never took its folder"
            time.sleep(0.2)
        # Held still while the second one tries (its lock held, as in a long fit).
        first.send_signal(signal.SIGSTOP)
        try:
            p, wall = _timed("fit", *SHORT, "--record", RECORD, "--out", out)
        finally:
            first.send_signal(signal.SIGCONT)
        last = _refused(p, f"--out {out}", "in use by another run", "identify fit",
                        f"PID {first.pid}", wall_s=wall)  # fmt: skip
    finally:
        _, err = first.communicate(timeout=900)
    assert first.returncode == 0, err[-3000:]
    assert "Traceback" not in err
    mine = json.loads((out / "fit.json").read_text())
    ref = json.loads((fitted / "fit.json").read_text())
    assert mine["parameters"]["f_T1_hz"] == pytest.approx(ref["parameters"]["f_T1_hz"], rel=1e-9)
    assert mine["parameters"]["h_T1"] == pytest.approx(ref["parameters"]["h_T1"], rel=1e-9)
    assert mine["record"] == ref["record"] and mine["iterations"] == ref["iterations"]
    assert not (out / LOCK_FILE).exists()
    assert "identify fit" in last


@pytest.fixture
def held(tmp_path):
    """A folder whose lock another process holds (as a running fit or survey would)."""
    folder = tmp_path / "held"
    folder.mkdir()
    code = (
        "import sys, time; from identify._io import OutputLock; "
        f"OutputLock({str(folder)!r}, 'identify survey').acquire(); "
        "print('held', flush=True); time.sleep(600)"
    )
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "held"
    yield folder, p.pid
    p.kill()
    p.wait()
    p.stdout.close()


def test_a_survey_into_a_folder_in_use_is_refused(held):
    folder, pid = held
    p, wall = _timed("survey", RECORD, "--out", folder, "--model", "frozen", "--global", "none")
    _refused(p, f"--out {folder}", "in use by another run", f"PID {pid}", wall_s=wall)
    assert not (folder / "survey.json").exists()


def test_a_fit_into_a_folder_in_use_is_refused(held):
    folder, pid = held
    p, wall = _timed("fit", *SHORT, "--record", RECORD, "--out", folder)
    _refused(p, "in use by another run", "identify survey", f"PID {pid}", wall_s=wall)
    assert not (folder / "fit.json").exists()


def test_a_stale_lock_of_a_killed_run_is_taken_over(tmp_path, fitted):
    out = tmp_path / "out"
    shutil.copytree(fitted, out)
    (out / LOCK_FILE).write_text(json.dumps({"pid": 2**22 + 4321, "host": os.uname()[1]}))
    p = _run("fit", *SHORT, "--record", RECORD, "--out", out, "--resume", check=False)
    assert p.returncode == 0, p.stderr[-3000:]
    assert not (out / LOCK_FILE).exists()


# ---- output folders that cannot be written (root included)


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["fit", *SHORT, "--out", "/proc/identify-test/sub"], "cannot write"),
        (["simulate", "--theta", "0", "--duration", "4", "--out", "/proc/x.csv"], "not writable"),
    ],
    ids=["fit", "simulate"],
)
def test_an_output_under_proc_is_refused_even_for_root(args, fragment):
    p, wall = _timed(*args)
    _refused(p, fragment, "/proc", wall_s=wall)


# ---- records


def _npy(a, shape=None) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": a.dtype.str, "fortran_order": False, "shape": shape or a.shape}
    )
    return buf.getvalue() + a.tobytes()


def _npz(path: Path, n: int, deflate=False, **override) -> Path:
    t = np.arange(n) / 100.0
    entries = {
        c: _npy(t if c == "t_s" else np.sin(t))
        for c in ("t_s", "roll_urad", "pitch_urad", "yaw_urad")
    }
    entries.update(
        theta_deg=_npy(np.float64(0)),
        fs_hz=_npy(np.float64(100)),
        sensor=_npy(np.str_("corrected")),
    )
    entries.update(override)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED if deflate else zipfile.ZIP_STORED) as z:
        for k, v in entries.items():
            z.writestr(k + ".npy", v)
    return path  # fmt: skip


def test_an_npz_header_claiming_2_to_the_37_elements(tmp_path):
    p = _npz(tmp_path / "r.npz", 7600, t_s=_npy(np.arange(7600) / 100.0, shape=(2**37,)))
    assert p.stat().st_size < 300e3
    r, wall = _timed("fit", "--theta", "0", "--record", p, "--out", tmp_path / "o")
    _refused(r, p, "'t_s'", "header claims shape (137438953472,)", wall_s=wall)


def test_a_zip_bomb_is_refused_before_it_is_inflated(tmp_path):
    p = _npz(tmp_path / "bomb.npz", 1000, deflate=True)
    data = bytearray(p.read_bytes())
    pos = data.index(b"PK\x01\x02")
    struct.pack_into("<I", data, pos + 24, 4_000_000_000)  # t_s declares 4 GB inflated
    p.write_bytes(bytes(data))
    r, wall = _timed("fit", "--theta", "0", "--record", p, "--out", tmp_path / "o")
    assert "refused" in _refused(r, p, "GiB once inflated", wall_s=wall)


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("t_s,roll_urad,pitch_urad,yaw_urad\n0,1,2,3\n", "missing metadata 'theta_deg'"),
        ("# theta_deg: 0\n# fs_hz: 1\n# sensor: corrected\nt_s,roll_urad\n", "header must be"),
        ("# theta_deg: 0\n# fs_hz: 1\n# sensor: corrected\nt_s,roll_urad,pitch_urad,yaw_urad\n0,1,2,3\n1,x,2,3\n",
         "line 6, column 'roll_urad': 'x' is not a number"),
    ],
)  # fmt: skip
def test_broken_csv_records(tmp_path, text, fragment):
    p = tmp_path / "r.csv"
    p.write_text(text)
    r, wall = _timed("fit", "--theta", "0", "--record", p, "--out", tmp_path / "o")
    _refused(r, p, fragment, wall_s=wall)


# ---- start values


@pytest.mark.parametrize(
    ("value", "fragment"),
    [("1.8", "got '1.8'"), (None, "got null"), ({"hz": 1.8}, "got an object"), (True, "got true")],
    ids=["string", "null", "object", "true"],
)
def test_start_values_that_are_not_numbers(tmp_path, value, fragment):
    doc = {"parameters": {"alpha_IP1": [0, 0.06, 7.5], "alpha_T1": [-0.4, 0, -0.3],
                          "h_IP1": [30, 0.7, 1.4], "h_T1": [-1.8, 4.4, 1.7], "f_T1_hz": value}}  # fmt: skip
    p = tmp_path / "start.json"
    p.write_text(json.dumps(doc))
    r, wall = _timed("fit", *SHORT, "--start", p, "--out", tmp_path / "o")
    _refused(r, p, "'parameters.f_T1_hz'", fragment, wall_s=wall)


# ---- checkpoints


def _reseal(doc):
    from identify.fit._checkpoint import content_digest

    doc["sha256"] = content_digest({k: v for k, v in doc.items() if k != "sha256"})
    return doc


def _set(path, value):
    def damage(doc):
        cur = doc
        for k in path[:-1]:
            cur = cur[k]
        cur[path[-1]] = value
        return doc

    return damage


DAMAGE = {
    "truncated": (lambda text: text[: len(text) // 2], "checkpoint"),
    "not-json": (lambda text: "checkpoint", "checkpoint"),
    "empty": (lambda text: "", "checkpoint"),
    "nan-in-u": (lambda text: text.replace('"u": [', '"u": [NaN, ', 1), "NaN is not JSON"),
    "binary": (lambda text: "\xff\xfe" + text, "checkpoint"),
    "a-list": (lambda text: "[]", "'schema'"),
    "edited-u": (_set(["u", 0], 0.5), "'sha256'"),
    "edited-stop": (_set(["stop_reason"], "relative decrease 0 <= ftol"), "'sha256'"),
    "edited-iteration": (_set(["iteration"], 0), "'sha256'"),
    "edited-mu": (_set(["optimiser", "mu"], 1e9), "'sha256'"),
    "edited-stage": (_set(["stage"], "warm"), "'sha256'"),
    "other-schema": (_set(["schema"], "identify.checkpoint/4"), "'schema'"),
    "other-record": (_set(["identity", "record_sha256"], "0" * 64), "record_sha256"),
    "resealed-u-string": (lambda d: _reseal(_set(["u"], "0")(d)), "'u'"),
    "resealed-u-nan-length": (lambda d: _reseal(_set(["u"], [0.1])(d)), "'u'"),
    "resealed-iteration": (lambda d: _reseal(_set(["iteration"], -3)(d)), "'iteration'"),
    "resealed-stage": (lambda d: _reseal(_set(["stage"], "done")(d)), "'stage'"),
    "resealed-mu": (
        lambda d: _reseal(_set(["history", -1, "mu"], 1e9)(_set(["optimiser", "mu"], 1e9)(d))),
        "mu'",
    ),
    "resealed-cost": (lambda d: _reseal(_set(["optimiser", "state", "cost"], 0.0)(d)), "cost"),
}


@pytest.mark.parametrize("case", list(DAMAGE))
def test_a_damaged_checkpoint_is_refused_and_fit_json_is_kept(tmp_path, fitted, case):
    out = tmp_path / "out"
    shutil.copytree(fitted, out)
    before = (out / "fit.json").read_bytes()
    damage, fragment = DAMAGE[case]
    ck = out / "checkpoint.json"
    text = ck.read_text()
    if case in ("truncated", "not-json", "empty", "nan-in-u", "binary", "a-list"):
        ck.write_bytes(damage(text).encode("latin-1", "replace"))
    else:
        ck.write_text(json.dumps(damage(json.loads(text))))
    p, wall = _timed("fit", *SHORT, "--record", RECORD, "--out", out, "--resume")
    _refused(p, ck, fragment, wall_s=wall)
    assert (out / "fit.json").read_bytes() == before


def test_a_forged_point_is_refused_by_the_model(tmp_path, fitted):
    """A point moved and the digest forged to match: the saved residual is not the
    model's at the new point, which one evaluation of the model shows."""
    out = tmp_path / "out"
    shutil.copytree(fitted, out)
    before = (out / "fit.json").read_bytes()
    ck = out / "checkpoint.json"
    doc = json.loads(ck.read_text())
    doc["u"][0] += 0.1
    ck.write_text(json.dumps(_reseal(doc)))
    p = _run("fit", *SHORT, "--record", RECORD, "--out", out, "--resume", check=False)
    _refused(p, ck, "'optimiser.state.r'", "not the frozen model's at 'u'")
    assert (out / "fit.json").read_bytes() == before


def test_a_forged_stop_reason_is_not_obeyed(tmp_path, fitted):
    """The fit stopped at its iteration limit; a checkpoint that says it converged (the
    digest forged to match) does not make the resumed fit converged."""
    out = tmp_path / "out"
    shutil.copytree(fitted, out)
    ck = out / "checkpoint.json"
    doc = json.loads(ck.read_text())
    assert doc["stop_reason"] is None and doc["iteration"] == 2
    doc["stop_reason"] = "relative decrease 0.00e+00 <= ftol 0.0001"
    ck.write_text(json.dumps(_reseal(doc)))
    p = _run("fit", *SHORT, "--record", RECORD, "--out", out, "--resume", check=False)
    assert p.returncode == 0, p.stderr[-3000:]
    fit = json.loads((out / "fit.json").read_text())
    assert fit["resumed"] and not fit["converged"]
    assert fit["stop_reason"] == "iteration limit"


def test_the_same_record_under_another_path_resumes(tmp_path, fitted):
    """A byte-identical copy of the record, named by an absolute path from another
    working folder: the checkpoint knows the record by its content."""
    out = tmp_path / "out"
    shutil.copytree(fitted, out)
    copy = tmp_path / "elsewhere" / "copy.csv"
    copy.parent.mkdir()
    shutil.copy(RECORD, copy)
    p = subprocess.run(
        _cmd("fit", *SHORT, "--record", copy.resolve(), "--out", out.resolve(), "--resume"),
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert p.returncode == 0, p.stderr[-3000:]
    fit = json.loads((out / "fit.json").read_text())
    assert fit["resumed"], "the checkpoint was not used"
