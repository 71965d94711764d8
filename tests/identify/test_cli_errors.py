"""Hostile input through the ``identify`` command line (``identify.cli.main``, in
process): every case is refused before any work starts (or, where noted, does a tiny
run), with a one-line message on stderr that names the flag, file or field, no
traceback, and exit code 2. The installed console script's refusal:
tests/e2e/test_console_script.py."""

import json
import os
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import GOES8, ROOT, cli

from identify.records import Record, write_record

TABLE5_THETA0 = ROOT / "identify" / "data" / "records" / "goes8_theta0_table5.csv"


def _run(*args):
    t0 = time.perf_counter()
    p = cli(*args, check=False)
    p.wall_s = time.perf_counter() - t0
    return p


def _last_line(stderr: str) -> str:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert lines, "nothing on stderr"
    return lines[-1]


def _assert_refused(p, fragment, code=2):
    assert p.returncode == code, f"exit {p.returncode}, expected {code}:\n{p.stderr}"
    assert "Traceback" not in p.stderr, p.stderr
    last = _last_line(p.stderr)
    assert fragment in last, f"{fragment!r} not in the last line of stderr: {last!r}\n{p.stderr}"
    assert last.startswith("identify "), last


def _expand(args, T: Path):
    return [str(a).replace("{T}", str(T)) for a in args]


# ---- the files the cases read


def _toml_with(T: Path, name: str, old: str, new: str) -> Path:
    src = GOES8.read_text()
    assert old in src, old
    out = T / name
    out.write_text(src.replace(old, new, 1))
    return out


@pytest.fixture
def T(tmp_path):
    """A scratch folder holding every file the cases name."""
    (tmp_path / "folder").mkdir()
    (tmp_path / "regular_file").write_text("not a folder\n")
    # (a) a misspelt mode key, (b) a misspelt bus key, (c) a misspelt section.
    _toml_with(tmp_path, "mode_typo.toml", "frequency_hz = 0.692549", "freqency_hz = 0.692549")
    _toml_with(tmp_path, "bus_typo.toml", "mass_kg = 1035.6025", "mas_kg = 1035.6025")
    _toml_with(tmp_path, "section_typo.toml", "\n[bus]\n", "\n[buss]\n")
    # A 20-sample record: far shorter than the three step periods a PSD needs.
    t = np.arange(20) / 100.0
    write_record(
        tmp_path / "short.csv",
        Record(
            t_s=t,
            attitude_urad=np.zeros((20, 3)),
            fs_hz=100.0,
            theta_deg=0.0,
            sensor="corrected",
        ),
    )
    (tmp_path / "bom.csv").write_bytes(b"\xef\xbb\xbf" + TABLE5_THETA0.read_bytes())
    (tmp_path / "x.npz").write_text("theta_deg,0\nthis is text, not a zip archive\n")
    return tmp_path


# ---- refused before any work: exit 2, one line naming the flag, file or field

REFUSED = [
    # 1-2: memory estimates
    pytest.param(
        ["fit", "--theta", "0", "--fs-model", "1e7", "--out", "{T}/f"], "GB", id="fit-fs-model-1e7"
    ),
    pytest.param(
        ["fit", "--theta", "0", "--starts", "10000000", "--out", "{T}/f"],
        "--starts",
        id="fit-starts-1e7",
    ),
    pytest.param(
        ["sweep", "--theta", "0", "--param", "f_T1_hz", "--values", "1:2:1000000000"],
        "GB",
        id="sweep-grid-1e9",
    ),
    # 3: non-finite angles
    pytest.param(["fit", "--theta", "nan", "--out", "{T}/f"], "--theta", id="fit-theta-nan"),
    pytest.param(["frequencies", "--theta", "nan"], "--theta", id="frequencies-theta-nan"),
    pytest.param(["frequencies", "--theta", "inf"], "--theta", id="frequencies-theta-inf"),
    # 4-5: folders and files in each other's place
    pytest.param(
        ["simulate", "--theta", "0", "--params", "{T}/folder"], "is a folder", id="params-folder"
    ),
    pytest.param(
        ["fit", "--theta", "0", "--out", "{T}/regular_file"], "not a folder", id="fit-out-file"
    ),
    # 8: typos in a spacecraft TOML: the file, the field and the right name
    pytest.param(
        ["frequencies", "--theta", "0", "--params", "{T}/mode_typo.toml"],
        "mode_typo.toml: field 'appendages[0].modes[1].freqency_hz': unknown key; "
        "did you mean 'frequency_hz'?",
        id="toml-freqency_hz",
    ),
    pytest.param(
        ["frequencies", "--theta", "0", "--params", "{T}/bus_typo.toml"],
        "bus_typo.toml: field 'bus.mas_kg': unknown key; did you mean 'mass_kg'?",
        id="toml-mas_kg",
    ),
    pytest.param(
        ["frequencies", "--theta", "0", "--params", "{T}/section_typo.toml"],
        "section_typo.toml: field 'buss': unknown key; did you mean 'bus'?",
        id="toml-buss-section",
    ),
    # 9: bad numbers
    pytest.param(["fit", "--theta", "0", "--sim-duration", "0"], "--sim-duration", id="sim-dur-0"),
    pytest.param(
        ["fit", "--theta", "0", "--sim-duration", "-5"], "--sim-duration", id="sim-dur-neg"
    ),
    pytest.param(["fit", "--theta", "0", "--prior-width", "0"], "--prior-width", id="prior-w-0"),
    pytest.param(["fit", "--theta", "0", "--prior-width", "-1"], "--prior-width", id="prior-w-neg"),
    pytest.param(["fit", "--theta", "0", "--max-iter", "-1"], "--max-iter", id="max-iter-neg"),
    pytest.param(["fit", "--theta", "0", "--ftol", "nan"], "--ftol", id="ftol-nan"),
    pytest.param(
        ["synth", "--theta", "0", "--noise-urad", "nan", "--out", "{T}/s.csv"],
        "--noise-urad",
        id="synth-noise-nan",
    ),
    pytest.param(
        ["sweep", "--theta", "0", "--param", "h_T1.x", "--values=nan:1:3", "--out", "{T}/sw"],
        "--values 'nan:1:3'",
        id="sweep-values-nan",
    ),
    pytest.param(
        ["sweep", "--theta", "0", "--param", "h_T1.x", "--values", "1:1:3", "--out", "{T}/sw"],
        "--values '1:1:3'",
        id="sweep-values-empty-range",
    ),
    pytest.param(
        ["sweep", "--theta", "0", "--param", "h_T1.x", "--values", "0:1:1", "--out", "{T}/sw"],
        "--values '0:1:1'",
        id="sweep-values-one-point",
    ),
    pytest.param(
        ["sweep", "--theta", "0", "--param", "h_T1.x", "--values", "1,,2", "--out", "{T}/sw"],
        "--values '1,,2'",
        id="sweep-values-empty-item",
    ),
    # 11: records too short for a PSD
    pytest.param(["psd", "{T}/short.csv"], "short.csv", id="psd-short-record"),
    pytest.param(
        ["plot", "{T}/short.csv", "--plot", "{T}/p.png"], "short.csv", id="plot-short-record"
    ),
    # 12: messages that used to be unclear
    pytest.param(["psd", "{T}/x.npz"], "x.npz: not a .npz file", id="npz-not-a-zip"),
    pytest.param(
        ["plot", str(TABLE5_THETA0), "--plot", "{T}/folder"],
        "folder: is a folder",
        id="plot-to-folder",
    ),
    pytest.param(
        ["synth", "--theta", "0", "--damping", "-0.5", "--out", "{T}/s.csv"],
        "--damping",
        id="synth-damping-neg",
    ),
]


@pytest.mark.parametrize(("args", "fragment"), REFUSED)
def test_refused_with_a_one_line_message(T, args, fragment):
    p = _run(*_expand(args, T))
    _assert_refused(p, fragment)
    if fragment == "short.csv":
        assert "too short" in _last_line(p.stderr)
    if args[0] == "synth":
        assert "goes8.toml" not in _last_line(p.stderr)
    for left in ("f", "s.csv", "sw", "p.png"):
        assert not (T / left).exists(), f"a refused run left {T / left}"


def test_simulate_memory_refusal_is_quick(T):
    # 80 s at 10 MHz: refused from the estimate, before anything is allocated.
    p = _run("simulate", "--theta", "0", "--fs", "1e7", "--out", T / "x.csv")
    _assert_refused(p, "GB")
    assert "--fs" in _last_line(p.stderr)
    assert p.wall_s < 30, f"the refusal took {p.wall_s:.1f} s"
    assert not (T / "x.csv").exists()


def test_empty_free_list_creates_no_output_folder(T):
    p = _run("fit", "--theta", "0", "--free", "", "--out", T / "never")
    _assert_refused(p, "--free")
    assert not (T / "never").exists()


@pytest.fixture
def read_only_folder(tmp_path):
    """An empty folder in which no file can be created: mode 555 for a user; for root,
    whom permission bits do not stop (as in CI), an empty folder of a file system that
    takes no files (sysfs, procfs)."""
    if os.geteuid() == 0:
        yield _untouchable_folder()
        return
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        yield ro
    finally:
        ro.chmod(0o755)


def _untouchable_folder() -> Path:
    for parent in (Path("/sys/kernel"), Path("/sys/fs"), Path("/proc/self/net").resolve()):
        for d in sorted(parent.iterdir()) if parent.is_dir() else ():
            try:
                if not d.is_dir() or any(d.iterdir()):
                    continue
                (d / "probe").open("w").close()
            except OSError:
                return d  # empty, and a file cannot be created in it, even by root
            (d / "probe").unlink()
    pytest.fail("no empty folder of a read-only file system found for root")


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        pytest.param(["fit", "--theta", "0", "--out", "{RO}/sub"], "cannot write", id="fit"),
        pytest.param(
            ["simulate", "--theta", "0", "--duration", "4", "--out", "{RO}/x.csv"],
            "not writable",
            id="simulate",
        ),
    ],
)
def test_read_only_output_is_refused(read_only_folder, args, fragment):
    p = _run(*[a.replace("{RO}", str(read_only_folder)) for a in args])
    _assert_refused(p, fragment)
    assert str(read_only_folder) in _last_line(p.stderr)
    assert not any(read_only_folder.iterdir())


# ---- accepted: short real runs


def test_bom_csv_record_is_accepted(T):
    p = _run("psd", T / "bom.csv")
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr


@pytest.mark.slow
def test_sweep_accepts_a_negative_range(T):
    out = T / "sw"
    p = _run("sweep", "--theta", "0", "--param", "h_T1.x", "--values", "-3:0:5", "--out", out)
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr
    lines = (out / "sweep.csv").read_text().splitlines()
    rows = [ln for ln in lines if ln.strip() and not ln.startswith("#")]
    assert rows[0].startswith("h_T1.x,data_misfit,")
    values = [float(r.split(",")[0]) for r in rows[1:]]
    assert values == [-3.0, -2.25, -1.5, -0.75, 0.0]


def _strict_json(path: Path):
    def refuse(constant):
        raise ValueError(f"{path}: non-standard JSON constant {constant}")

    return json.loads(path.read_text(), parse_constant=refuse)


def _component(tree: dict, name: str):
    """``tree["h_T1"][1]`` for ``"h_T1.y"``; ``tree["f_T1_hz"]`` for ``"f_T1_hz"``."""
    base, _, axis = name.partition(".")
    return tree[base]["xyz".index(axis)] if axis else tree[base]


@pytest.mark.slow
def test_resume_without_checkpoint_starts_afresh(T):
    out = T / "empty"
    p = _run(
        "fit", "--theta", "0", "--resume", "--out", out, "--max-iter", "0",
        "--warm-start", "none", "--model", "linear", "--free", "f_T1_hz",
        "--no-plots", "--quiet",
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr
    assert "no checkpoint" in p.stderr and "starting afresh" in p.stderr
    fit = _strict_json(out / "fit.json")
    # checkpoint.json is written after every iteration: --max-iter 0 makes none, so
    # there may be none; where there is one it must be strict JSON too.
    if (out / "checkpoint.json").exists():
        _strict_json(out / "checkpoint.json")
    assert fit["free"] == ["f_T1_hz"]
    assert len(fit["fixed"]) == 12 and "f_T1_hz" not in fit["fixed"]
    assert len(set(fit["fixed"])) == 12
    for name in fit["fixed"]:
        assert _component(fit["standard_errors"], name) is None, name
        assert fit["relative_standard_errors"][name] is None, name
    se = fit["standard_errors"]["f_T1_hz"]
    assert se is not None and np.isfinite(se) and se > 0
