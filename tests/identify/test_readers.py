"""The readers of hostile input, case by case: records (``.npz`` headers and zip bombs
refused before anything is inflated, CSV read in about the memory of its array), start
values, checkpoints (damaged, edited, forged, or of the same record under another path),
the output folder's lock and the write probe (right for root too)."""

from __future__ import annotations

import io
import json
import os
import struct
import subprocess
import sys
import time
import tracemalloc
import zipfile
from pathlib import Path

import numpy as np
import pytest

from identify._errors import ResourceError, UserError
from identify._io import LOCK_FILE, OutputLock, check_writable, probe_write, read_json

# ---- records


def _npz(path: Path, n=50, **extra) -> Path:
    t = np.arange(n) / 10.0
    arrays = dict(
        t_s=t,
        roll_urad=np.sin(t),
        pitch_urad=np.cos(t),
        yaw_urad=t * 0,
        theta_deg=np.float64(0),
        fs_hz=np.float64(10),
        sensor=np.str_("corrected"),
    )
    arrays.update(extra)
    np.savez(path, **arrays)
    return path


def test_a_good_npz_record_is_read(tmp_path):
    from identify.records import read_record

    rec = read_record(_npz(tmp_path / "r.npz"))
    assert rec.attitude_urad.shape == (50, 3) and rec.fs_hz == 10.0
    assert np.allclose(rec.attitude_urad[:, 0], np.sin(np.arange(50) / 10.0))


def _npy(a: np.ndarray, shape=None) -> bytes:
    """The .npy bytes of `a`, its header claiming `shape` if given."""
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": a.dtype.str, "fortran_order": False, "shape": shape or a.shape}
    )
    return buf.getvalue() + a.tobytes()


def _zip(path: Path, entries: dict[str, bytes], deflate=False) -> Path:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED if deflate else zipfile.ZIP_STORED) as z:
        for k, v in entries.items():
            z.writestr(k + ".npy", v)
    return path


def _record_entries(n: int, **override) -> dict[str, bytes]:
    t = np.arange(n) / 10.0
    out = {
        c: _npy(t if c == "t_s" else np.zeros(n))
        for c in ("t_s", "roll_urad", "pitch_urad", "yaw_urad")
    }
    out.update(
        theta_deg=_npy(np.float64(0)), fs_hz=_npy(np.float64(10)), sensor=_npy(np.str_("corrected"))
    )
    out.update(override)
    return out


def test_an_npz_header_claiming_2_to_the_37_elements_is_refused_before_allocation(tmp_path):
    from identify.records import read_record

    n = 7600  # 61 kB of samples
    big = _npy(np.arange(n) / 10.0, shape=(2**37,))
    p = _zip(tmp_path / "r.npz", _record_entries(n, t_s=big))
    assert 60e3 < p.stat().st_size < 300e3
    tracemalloc.start()
    with pytest.raises(UserError, match=r"header claims shape \(137438953472,\)") as e:
        read_record(p)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert str(p) in str(e.value) and "'t_s'" in str(e.value)
    assert peak < 20e6, f"{peak / 1e6:.0f} MB allocated to refuse it"


def test_a_zip_bomb_is_refused_from_its_directory(tmp_path):
    """An entry whose directory declares 4 GB: zipfile inflates at most what the directory
    declares, so the declared sizes bound the work, and they are refused before any."""
    from identify.records import read_record

    p = _zip(tmp_path / "bomb.npz", _record_entries(1000), deflate=True)
    data = bytearray(p.read_bytes())
    pos = data.index(b"PK\x01\x02")
    assert data[pos + 46 : pos + 53] == b"t_s.npy"
    struct.pack_into("<I", data, pos + 24, 4_000_000_000)  # uncompressed size
    p.write_bytes(bytes(data))
    with zipfile.ZipFile(p) as z:  # a readable archive that declares 4 GB
        assert z.infolist()[0].file_size == 4_000_000_000
    tracemalloc.start()
    with pytest.raises(ResourceError, match="GiB once inflated"):
        read_record(p)
    assert tracemalloc.get_traced_memory()[1] < 20e6
    tracemalloc.stop()


def test_overlapping_zip_entries_are_refused(tmp_path):
    """Entries that share their compressed bytes (the overlapping-file bomb)."""
    from identify.records import read_record

    p = _zip(tmp_path / "r.npz", _record_entries(100))
    with zipfile.ZipFile(p) as z:
        offsets = {i.filename: i.header_offset for i in z.infolist()}
    data = bytearray(p.read_bytes())
    pos = data.index(b"PK\x01\x02")
    while data[pos + 46 : pos + 46 + 14] != b"pitch_urad.npy":
        pos = data.index(b"PK\x01\x02", pos + 4)
    struct.pack_into("<I", data, pos + 42, offsets["roll_urad.npy"])
    p.write_bytes(bytes(data))
    with pytest.raises(UserError, match="overlap"):
        read_record(p)


def test_npz_entries_of_other_compressions_are_refused(tmp_path):
    from identify.records import read_record

    p = tmp_path / "r.npz"
    with zipfile.ZipFile(p, "w", zipfile.ZIP_LZMA) as z:
        for k, v in _record_entries(50).items():
            z.writestr(k + ".npy", v)
    with pytest.raises(UserError, match="compression method 14"):
        read_record(p)


@pytest.mark.parametrize(
    ("field", "offset", "value", "says"),
    [
        ("flags", 8, 1 << 6, "strong encryption"),  # general-purpose bit 6
        ("version needed", 6, 109, "zip file version"),  # "10.9"
    ],
)
def test_npz_entries_zipfile_cannot_open_are_refused(tmp_path, field, offset, value, says):
    """An entry whose central-directory record asks for what Python's zipfile does not
    implement (strong encryption, a later zip version): one line naming the file, not a
    traceback."""
    from identify.records import read_record

    p = _npz(tmp_path / "r.npz")
    data = bytearray(p.read_bytes())
    cd = data.index(b"PK\x01\x02")  # the first entry's central-directory record
    struct.pack_into("<H", data, cd + offset, value)
    p.write_bytes(bytes(data))
    with pytest.raises(UserError, match=f"r.npz: not a readable .npz file.*{says}"):
        read_record(p)


@pytest.mark.parametrize(
    ("extra", "says"),
    [
        ({"roll_urad": np.ones(49)}, "has 49 samples but 't_s' has 50"),
        ({"roll_urad": np.ones((50, 2))}, "must be 1-D"),
        ({"roll_urad": np.array(["a"] * 50)}, "must be real numbers"),
        ({"roll_urad": np.ones(50, dtype=complex)}, "must be real numbers"),
        ({"note": np.ones(3)}, "must be a scalar"),
    ],
)
def test_npz_arrays_of_the_wrong_kind_are_refused(tmp_path, extra, says):
    from identify.records import read_record

    with pytest.raises(UserError, match=says):
        read_record(_npz(tmp_path / "r.npz", **extra))


def test_an_object_array_in_an_npz_is_refused_without_unpickling(tmp_path):
    from identify.records import read_record

    p = tmp_path / "r.npz"
    t = np.arange(20) / 10.0
    np.savez(p, t_s=t, roll_urad=t, pitch_urad=t, yaw_urad=np.array([object()] * 20), theta_deg=0.0,
             fs_hz=10.0, sensor="corrected")  # fmt: skip
    with pytest.raises(UserError, match="'yaw_urad' must be real numbers"):
        read_record(p)


def _csv(path: Path, n: int) -> Path:
    t = np.arange(n) / 100.0
    with open(path, "w") as f:
        f.write(
            "# theta_deg: 0\n# fs_hz: 100\n# sensor: corrected\nt_s,roll_urad,pitch_urad,yaw_urad\n"
        )
        np.savetxt(f, np.column_stack([t, np.sin(t), np.cos(t), t]), delimiter=",", fmt="%.12g")
    return path


def test_the_csv_reader_needs_about_the_memory_of_its_array(tmp_path):
    from identify.records._read import _read_csv

    p = _csv(tmp_path / "r.csv", 100_000)
    size = p.stat().st_size
    tracemalloc.start()
    t, att, meta, _, _ = _read_csv(p)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert att.shape == (100_000, 3) and meta["fs_hz"] == "100"
    # the array is 32 bytes a row, the text about 50: the whole text in memory as lines
    # would be several times the file
    assert peak < 1.5 * size, f"peak {peak / size:.2f} x the file's {size} bytes"


def test_csv_errors_name_the_line_and_column(tmp_path):
    from identify.records import read_record

    p = _csv(tmp_path / "r.csv", 30)
    lines = p.read_text().splitlines()
    lines[10] = lines[10].replace(",", ",x", 1)
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(UserError, match=r"line 11, column 'roll_urad': 'x.*' is not a number"):
        read_record(p)
    lines = _csv(p, 30).read_text().splitlines()
    lines[7] = "1e999,0,0,0"
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(UserError, match=r"line 8, column 't_s': non-finite value inf"):
        read_record(p)


# ---- start values


def _start(tmp_path, parameters, wrap=True) -> Path:
    p = tmp_path / "start.json"
    p.write_text(json.dumps({"parameters": parameters} if wrap else parameters))
    return p


def _good():
    return {
        "alpha_IP1": [0.0, 0.06, 7.5],
        "alpha_T1": [-0.4, 0.0, -0.3],
        "h_IP1": [30.0, 0.7, 1.4],
        "h_T1": [-1.8, 4.4, 1.7],
        "f_T1_hz": 1.83,
    }


def test_start_values_from_a_fit_json(tmp_path):
    from identify.spacecraft import read_start_values

    v = read_start_values(_start(tmp_path, _good()))
    assert v["h_T1.y"] == 4.4 and v["f_T1_hz"] == 1.83 and len(v) == 13
    assert read_start_values(_start(tmp_path, _good(), wrap=False))["alpha_IP1.z"] == 7.5


@pytest.mark.parametrize(
    ("field", "value", "says"),
    [
        ("f_T1_hz", True, "expected a number, got true"),
        ("f_T1_hz", "1.8", "expected a number, got '1.8'"),
        ("f_T1_hz", None, "expected a number, got null"),
        ("f_T1_hz", {"a": 1}, "got an object"),
        ("f_T1_hz", -1.0, "expected a number > 0, got -1.0"),
        ("h_T1", [1, "x", 2], "'parameters.h_T1': expected a list of 3 finite numbers, got 'x'"),
        ("h_T1", [1, None, 2], "got null"),
        ("h_T1", [1, 2], "length 3"),
        ("h_T1", {"x": 1}, "got an object"),
        ("h_T1", [1, 2, 1e300], "values <= 1e\\+06"),
    ],
)
def test_start_values_of_the_wrong_type_are_refused(tmp_path, field, value, says):
    from identify.spacecraft import read_start_values

    params = _good()
    params[field] = value
    p = _start(tmp_path, params)
    with pytest.raises(UserError, match=says) as e:
        read_start_values(p)
    assert str(p) in str(e.value) and e.value.field == f"parameters.{field}"


@pytest.mark.parametrize("text", ["{", '{"parameters": NaN}', "[1, 2]", "", "\xff"])
def test_start_files_that_are_not_json_objects_are_refused(tmp_path, text):
    from identify.spacecraft import read_start_values

    p = tmp_path / "start.json"
    p.write_bytes(text.encode("latin-1"))
    with pytest.raises(UserError, match=str(p)):
        read_start_values(p)


def test_read_json_refuses_non_finite_and_deep_documents(tmp_path):
    p = tmp_path / "x.json"
    for text, says in (
        ('{"a": Infinity}', "Infinity is not JSON"),
        ('{"a": 1e999}', "out of the float64 range"),
        ("[" * 100_000, "nested too deeply|not a readable"),
        ("1" * 5000, "not a readable"),
    ):
        p.write_text(text)
        with pytest.raises(UserError, match=says):
            read_json(p, "test file")


# ---- the output folder


def test_the_write_probe_is_right_for_root(tmp_path):
    """Permission bits do not stop root; a file system that takes no files does."""
    assert probe_write(tmp_path) is None
    f = tmp_path / "file"
    f.write_text("")
    for bad in (f / "sub", Path("/proc")):
        assert probe_write(bad) is not None, bad
        with pytest.raises(UserError, match="is not writable"):
            check_writable(bad, "--out x")
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".write-test")]


def test_a_second_lock_on_a_folder_is_refused_naming_the_first(tmp_path):
    with OutputLock(tmp_path, "identify fit"):
        holder = json.loads((tmp_path / LOCK_FILE).read_text())
        assert holder["pid"] == os.getpid()
        with pytest.raises(
            UserError, match=rf"in use by another run \(identify fit, PID {os.getpid()}"
        ):
            OutputLock(tmp_path, "identify survey").acquire()
    assert not (tmp_path / LOCK_FILE).exists()
    with OutputLock(tmp_path, "identify survey"):  # free again
        pass


def test_the_lock_of_another_process_is_held_until_it_ends(tmp_path):
    code = (
        "import sys, time; from identify._io import OutputLock; "
        f"l = OutputLock({str(tmp_path)!r}, 'identify fit'); l.acquire(); "
        "print('held', flush=True); time.sleep(60)"
    )
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "held"
        with pytest.raises(UserError, match=rf"PID {p.pid}"):
            OutputLock(tmp_path, "identify fit").acquire()
    finally:
        p.kill()
        p.wait()
        p.stdout.close()
    # killed: its lock file is left behind, stale, and taken over
    assert (tmp_path / LOCK_FILE).exists()
    lock = OutputLock(tmp_path, "identify fit")
    lock.acquire()
    assert json.loads((tmp_path / LOCK_FILE).read_text())["pid"] == os.getpid()
    lock.release()


def test_a_stale_lock_file_with_a_dead_pid_is_taken_over(tmp_path):
    (tmp_path / LOCK_FILE).write_text(json.dumps({"pid": 2**22 + 12345, "host": os.uname()[1]}))
    t0 = time.perf_counter()
    with OutputLock(tmp_path, "identify fit"):
        pass
    assert time.perf_counter() - t0 < 5


def test_a_damaged_lock_file_does_not_break_the_refusal(tmp_path):
    (tmp_path / LOCK_FILE).write_bytes(b"\xff[[[")
    with OutputLock(tmp_path, "a"):
        (tmp_path / LOCK_FILE).write_bytes(b"[" * 10000)  # the holder's details, damaged
        with pytest.raises(UserError, match="in use by another run"):
            OutputLock(tmp_path, "b").acquire()


# ---- checkpoints


@pytest.fixture
def honest():
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "_fuzz_support", Path(__file__).with_name("test_fuzz_readers.py")
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.HONEST, mod._identity()


def _reseal(doc):
    from identify.fit._checkpoint import content_digest

    doc["sha256"] = content_digest({k: v for k, v in doc.items() if k != "sha256"})
    return doc


def _read(doc, ident):
    from identify.fit import Checkpoint

    return Checkpoint.from_json(json.loads(json.dumps(doc)), ident, source="ck.json")


def test_an_honest_checkpoint_is_read_and_its_record_named_by_content(honest):
    doc, ident = honest
    ck = _read(doc, ident)
    assert ck.stage == "main" and ck.iteration == 1
    assert "record" not in ident  # the path of the record is no part of the identity


DAMAGE = [
    ("u", lambda d: d.update(u=[1e7, 0.0]), "u"),
    ("u", lambda d: d.update(u=[0.0]), "u"),
    ("u", lambda d: d.update(u="0"), "u"),
    ("iteration", lambda d: d.update(iteration=-1), "iteration"),
    ("iteration", lambda d: d.update(iteration="1"), "iteration"),
    ("iteration", lambda d: d.update(iteration=1.5), "iteration"),
    ("iteration", lambda d: d.update(iteration=7), "history"),
    ("stage", lambda d: d.update(stage="final"), "stage"),
    ("mu", lambda d: d["optimiser"].update(mu=-1.0), "optimiser.mu"),
    ("mu", lambda d: d["optimiser"].update(mu="1"), "optimiser.mu"),
    ("mu", lambda d: d["optimiser"].update(mu=1e9), "optimiser.mu"),
    ("cost", lambda d: d["optimiser"]["state"].update(cost=0.0), "optimiser.state.cost"),
    ("J", lambda d: d["optimiser"]["state"].update(J=[[0.0, 0.0]] * 6), "optimiser.state.grad_norm"),
    ("history", lambda d: d.update(history={}), "history"),
    ("history", lambda d: d["history"][3].update(mu=1e9), "optimiser.mu"),
    ("history", lambda d: d["history"][3].update(model="nonlinear"), "history[3].model"),
    ("missing", lambda d: d.pop("best_u"), "best_u"),
    ("extra", lambda d: d.update(converged=True), "converged"),
    ("best_parameters", lambda d: d["best_parameters"].update(f_T1_hz=True), "best_parameters.f_T1_hz"),
    ("warm_start", lambda d: d.update(warm_start=None), "warm_start"),
]  # fmt: skip


@pytest.mark.parametrize(
    ("what", "damage", "field"), DAMAGE, ids=[f"{d[0]}-{i}" for i, d in enumerate(DAMAGE)]
)
def test_a_damaged_checkpoint_is_refused_naming_the_field(honest, what, damage, field):
    doc, ident = honest
    doc = json.loads(json.dumps(doc))
    damage(doc)
    # as written by hand: the digest no longer matches
    with pytest.raises(UserError) as e:
        _read(doc, ident)
    assert e.value.field == "sha256"
    # and with the digest forged to match: the field itself is refused
    with pytest.raises(UserError) as e:
        _read(_reseal(doc), ident)
    assert e.value.field == field, str(e.value)
    assert "ck.json" in str(e.value)


def test_a_checkpoint_of_another_record_is_refused(honest):
    doc, ident = honest
    other = dict(ident, record_sha256="1" * 64)
    with pytest.raises(UserError, match="another fit.*record_sha256"):
        _read(doc, other)


def test_a_forged_stop_is_derived_again_from_the_saved_state(honest):
    """The stop a resumed stage obeys is the stepper's own rule on the saved state."""
    from identify.fit import Checkpoint, Stopping
    from identify.fit._driver import _stop_again
    from identify.fit._steppers import StepInfo, lm_stop_reason

    doc, ident = honest
    doc = _reseal(dict(json.loads(json.dumps(doc)), stop_reason="relative decrease 0 <= ftol"))
    ck = Checkpoint.from_json(doc, ident, source="ck.json")
    s = ck.optimiser["state"]
    r, J = np.asarray(s["r"]), np.asarray(s["J"])

    class Stepper:
        def terminate(self, info, previous, stopping):
            return lm_stop_reason(info, previous, stopping)

    info = StepInfo(
        u=np.asarray(ck.u), objective=s["cost"], data_misfit=1.0, accepted=True, valid=True,
        note="start", grad_norm=s["grad_norm"], optimiser=ck.optimiser,
        gauss_newton_decrease=0.5 * float(np.sum((J @ np.linalg.lstsq(J, -r, rcond=None)[0]) ** 2)),
    )  # fmt: skip
    # the history says the last step went from 4.0 to the cost: far more than ftol
    assert _stop_again(Stepper(), info, ck, Stopping(ftol=1e-4, gtol=0.0)) is None
    # with a tolerance that the decrease meets, the rule stops there
    assert _stop_again(Stepper(), info, ck, Stopping(ftol=0.99, gtol=0.0)).startswith("relative")


def test_the_damping_must_follow_the_lm_update_rule():
    """A damping that jumps to the limit in one step (a forged ``mu``) is refused."""
    from identify._io import Fields
    from identify.fit._checkpoint import _damping_path

    def h(it, mu, accepted):
        return {"iteration": it, "mu": mu, "accepted": accepted, "stage": "main"}

    F = Fields("ck.json", "checkpoint")
    start = {"iteration": 0, "accepted": False, "stage": "main"}
    path = [start, h(1, 1e-3, True), h(2, 2e-3, False), h(3, 8e-3, False), h(4, 4e-3, True)]
    assert _damping_path(F, path) == 2.0
    assert _damping_path(F, path[:4]) == 8.0
    for forged in (h(2, 1e9, False), h(2, 1e-5, True), h(2, 1.5e-3, False)):
        with pytest.raises(UserError, match="history\\[2\\].mu"):
            _damping_path(F, [start, h(1, 1e-3, True), forged])


# ---- survey tables


def test_survey_rows_are_read_back_with_their_types_checked(tmp_path):
    from identify.survey._table import read_rows, write_table

    row = {"record": "a.csv", "status": "ok", "theta_deg": 45.0, "h_T1.y": 4.4,
           "h_T1.y_se": None, "h_T1.y_identifiable": True, "misfit": 1.5, "key": "abc"}  # fmt: skip
    failed = {"record": "b.csv", "status": "failed", "error": "b.csv: no such file"}
    write_table(tmp_path, [row, failed], {"command": "identify survey"})
    assert read_rows(tmp_path) == [row, failed]
    csv_lines = (tmp_path / "survey.csv").read_text().splitlines()
    assert csv_lines[0].startswith("record,theta_deg,status,") and len(csv_lines) == 3
    doc = json.loads((tmp_path / "survey.json").read_text())
    for field, value, says in (
        ("theta_deg", "45", "rows\\[0\\].theta_deg"),
        ("status", "done", "rows\\[0\\].status"),
        ("h_T1.y_identifiable", 1, "rows\\[0\\].h_T1.y_identifiable"),
        ("record", None, "rows\\[0\\].record"),
    ):
        bad = json.loads(json.dumps(doc))
        bad["rows"][0][field] = value
        (tmp_path / "survey.json").write_text(json.dumps(bad))
        with pytest.raises(UserError, match=says):
            read_rows(tmp_path)
