"""identify.records (format, validation, resampling, windows) and the psd/plot commands."""

import argparse
import json
import math

import numpy as np
import pytest

from identify._errors import UserError
from identify.records import (
    Record,
    parse_window,
    read_record,
    resample,
    window,
    write_record,
)

F0 = 1.0 / 1.69


def _record(n=400, fs=100.0, t0=0.0, sensor="corrected", meta=None):
    t = t0 + np.arange(n) / fs
    att = np.stack(
        [
            3.0 * np.sin(2 * np.pi * F0 * t),
            -1.5 * np.sin(2 * np.pi * 2 * F0 * t + 0.3) + 0.01 * t,
            0.7 * np.cos(2 * np.pi * 3 * F0 * t),
        ],
        axis=1,
    )
    return Record(
        t_s=t,
        attitude_urad=att,
        fs_hz=fs,
        theta_deg=45.0,
        sensor=sensor,
        meta={"seed": 3, "source": "synthetic test"} if meta is None else meta,
    )


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_round_trip(tmp_path, suffix):
    rec = _record(t0=12.5)
    path = write_record(tmp_path / f"r{suffix}", rec)
    back = read_record(path)
    assert back.path == path and back.sensor == "corrected"
    assert back.fs_hz == 100.0 and back.theta_deg == 45.0
    assert back.meta == {"seed": "3", "source": "synthetic test"}
    np.testing.assert_allclose(back.t_s, rec.t_s, rtol=0, atol=1e-9)
    np.testing.assert_allclose(back.attitude_urad, rec.attitude_urad, rtol=1e-9, atol=1e-12)
    if suffix == ".npz":
        np.testing.assert_array_equal(back.attitude_urad, rec.attitude_urad)
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary files left
    # writing again replaces the file
    write_record(path, _record(n=300, sensor="raw-ads"))
    again = read_record(path)
    assert again.n_samples == 300 and again.sensor == "raw-ads"


def test_round_trip_800hz_time_precision(tmp_path):
    rec = _record(n=5000, fs=800.0, t0=3600.0)  # hourly set: large start time, 1.25 ms steps
    back = read_record(write_record(tmp_path / "r.csv", rec), min_samples=5000)
    assert back.n_samples == 5000 and back.fs_hz == 800.0


GOOD = """# theta_deg: 0.0
# fs_hz: 100
# sensor: corrected
# a free-form comment line
t_s,roll_urad,pitch_urad,yaw_urad
0.00,1.0,2.0,3.0
0.01,1.1,2.1,3.1
0.02,1.2,2.2,3.2
0.03,1.3,2.3,3.3
0.04,1.4,2.4,3.4
"""


def test_good_csv_with_free_comment(tmp_path):
    p = tmp_path / "good.csv"
    p.write_text(GOOD)
    rec = read_record(p)
    assert rec.n_samples == 5 and rec.meta == {}
    np.testing.assert_array_equal(rec.attitude_urad[1], [1.1, 2.1, 3.1])


# (name, edit of GOOD, substrings the message must hold besides the file name)
MALFORMED = [
    ("missing column", lambda s: s.replace(",yaw_urad", ""), ["line 5", "missing", "yaw_urad"]),
    (
        "misnamed column",
        lambda s: s.replace("pitch_urad", "pitch"),
        ["line 5", "'pitch_urad'", "unexpected", "'pitch'"],
    ),
    (
        "no header",
        lambda s: s.replace("t_s,roll_urad,pitch_urad,yaw_urad\n", ""),
        ["line 5", "header", "data row"],
    ),
    ("non-numeric", lambda s: s.replace("2.2", "abc"), ["line 8", "pitch_urad", "'abc'"]),
    ("short row", lambda s: s.replace("1.3,2.3,3.3", "1.3,2.3"), ["line 9", "4", "got 3"]),
    ("nan time", lambda s: s.replace("0.01,", "nan,"), ["line 7", "t_s", "non-finite value nan"]),
    ("inf", lambda s: s.replace("1.4", "inf"), ["line 10", "roll_urad", "non-finite"]),
    ("time not increasing", lambda s: s.replace("0.03,", "0.02,"), ["line 9", "increasing"]),
    ("not uniform", lambda s: s.replace("0.03,", "0.031,"), ["line 9", "uniformly", "1e-6"]),
    ("fs disagrees", lambda s: s.replace("fs_hz: 100", "fs_hz: 50"), ["line 2", "fs_hz", "100"]),
    ("fs not a number", lambda s: s.replace("fs_hz: 100", "fs_hz: fast"), ["line 2", "fs_hz"]),
    ("unknown sensor", lambda s: s.replace("corrected", "ads"), ["line 3", "'ads'", "raw-ads"]),
    ("missing theta", lambda s: s.replace("# theta_deg: 0.0\n", ""), ["theta_deg", "# theta_deg"]),
    ("missing fs", lambda s: s.replace("# fs_hz: 100\n", ""), ["fs_hz"]),
    ("missing sensor", lambda s: s.replace("# sensor: corrected\n", ""), ["sensor"]),
    ("bad theta", lambda s: s.replace("theta_deg: 0.0", "theta_deg: inf"), ["line 1", "theta"]),
    ("duplicate key", lambda s: "# sensor: raw-ads\n" + s, ["line 4", "twice", "line 1"]),
]


@pytest.mark.parametrize("name,edit,expected", MALFORMED, ids=[m[0] for m in MALFORMED])
def test_malformed_csv_messages(tmp_path, name, edit, expected):
    p = tmp_path / "bad_record.csv"
    p.write_text(edit(GOOD))
    with pytest.raises(UserError) as e:
        read_record(p)
    msg = str(e.value)
    assert "bad_record.csv" in msg
    for s in expected:
        assert s in msg, (name, msg)


def test_too_few_samples_and_missing_file(tmp_path):
    p = tmp_path / "short.csv"
    p.write_text(GOOD)
    with pytest.raises(UserError, match=r"short\.csv: 5 sample\(s\), at least 2048 needed"):
        read_record(p, min_samples=2048)
    with pytest.raises(UserError, match="nothere.csv: no such file"):
        read_record(tmp_path / "nothere.csv")
    with pytest.raises(UserError, match=r"\.txt.*expected \.csv or \.npz"):
        (tmp_path / "r.txt").write_text(GOOD)
        read_record(tmp_path / "r.txt")


def _npz(path, **over):
    rec = _record(n=50)
    d = {
        "t_s": rec.t_s,
        "roll_urad": rec.attitude_urad[:, 0],
        "pitch_urad": rec.attitude_urad[:, 1],
        "yaw_urad": rec.attitude_urad[:, 2],
        "theta_deg": np.array(0.0),
        "fs_hz": np.array(100.0),
        "sensor": np.array("raw-ads"),
    }
    for k, v in over.items():
        if v is None:
            d.pop(k)
        else:
            d[k] = v
    np.savez(path, **d)
    return path


def test_malformed_npz_messages(tmp_path):
    p = tmp_path / "bad.npz"
    assert read_record(_npz(p)).sensor == "raw-ads"
    cases = [
        ({"pitch_urad": None}, ["missing array 'pitch_urad'"]),
        ({"yaw_urad": np.zeros(49)}, ["'yaw_urad'", "49", "same length"]),
        ({"roll_urad": np.zeros((50, 1))}, ["'roll_urad'", "1-D"]),
        ({"t_s": np.r_[np.arange(10), np.nan, np.arange(11, 50)] / 100}, ["t_s[10]", "finite"]),
        ({"t_s": np.r_[np.arange(20), 19, np.arange(21, 50)] / 100}, ["t_s[20]", "increasing"]),
        ({"sensor": None}, ["missing metadata 'sensor'", "entry 'sensor'"]),
        ({"sensor": np.array("ADS")}, ["entry 'sensor'", "'ADS'"]),
        ({"fs_hz": np.array(80.0)}, ["entry 'fs_hz'", "disagrees"]),
        ({"theta_deg": None}, ["theta_deg"]),
    ]
    for over, expected in cases:
        _npz(p, **over)
        with pytest.raises(UserError) as e:
            read_record(p)
        msg = str(e.value)
        assert "bad.npz" in msg
        for s in expected:
            assert s in msg, msg
    p.write_bytes(b"not a zip")
    with pytest.raises(UserError, match="bad.npz: not a .npz file"):
        read_record(p)


def test_record_invariants():
    with pytest.raises(ValueError, match="sensor"):
        _record(sensor="ADS")
    with pytest.raises(ValueError, match="reserved"):
        _record(meta={"fs_hz": 3})
    with pytest.raises(ValueError, match=r"\(10, 3\)"):
        Record(np.arange(10.0), np.zeros((10, 2)), 1.0, 0.0, "corrected")


def test_parse_window_and_window():
    assert parse_window("10:90") == (10.0, 90.0)
    assert parse_window("10:") == (10.0, math.inf)
    assert parse_window(":2.5") == (-math.inf, 2.5)
    for bad in ("10", "a:b", "9:3", "1:2:3"):
        with pytest.raises(UserError, match="START:END"):
            parse_window(bad)
    rec = _record(n=3000, t0=0.0)
    w = window(rec, 10.0, 20.0)
    assert w.n_samples == 1000
    np.testing.assert_allclose(w.t_s[[0, -1]], [10.0, 19.99])
    np.testing.assert_array_equal(w.attitude_urad, rec.attitude_urad[1000:2000])
    assert window(rec, 25.0, math.inf).n_samples == 500
    with pytest.raises(UserError, match="holds 0 sample"):
        window(rec, 40.0, 50.0)


def test_resample_800_to_100_hz_antialiased():
    fs, n = 800.0, 8000
    t = np.arange(n) / fs
    tone = np.sin(2 * np.pi * F0 * t) + 0.5 * np.sin(2 * np.pi * 3 * F0 * t + 1.0)
    alias = np.sin(2 * np.pi * 120.0 * t)  # would fold to 20 Hz at 100 Hz without a filter
    rec = Record(t, np.stack([tone, tone + alias, 0.01 * t], axis=1), fs, 0.0, "corrected")
    r = resample(rec, 100.0)
    assert r.fs_hz == 100.0 and r.n_samples == 1000 and r.meta["resampled_from_hz"] == "800.0"
    np.testing.assert_allclose(np.diff(r.t_s), 0.01, atol=1e-12)
    ref = np.sin(2 * np.pi * F0 * r.t_s) + 0.5 * np.sin(2 * np.pi * 3 * F0 * r.t_s + 1.0)
    inner = slice(50, -50)
    np.testing.assert_allclose(r.attitude_urad[inner, 0], ref[inner], atol=1e-3)
    np.testing.assert_allclose(r.attitude_urad[inner, 1], ref[inner], atol=2e-3)  # alias gone
    np.testing.assert_allclose(r.attitude_urad[:, 2], 0.01 * r.t_s, atol=1e-6)  # drift, edges too
    assert resample(rec, 800.0) is rec
    with pytest.raises(UserError, match="simple fraction"):
        resample(rec, 800.0 / math.pi)


# ---------------------------------------------------------------------------------------
# identify psd / identify plot (built into a parser here; identify/cli.py registers them)
# ---------------------------------------------------------------------------------------


def _parser():
    from identify.commands import plot, psd

    parser = argparse.ArgumentParser(prog="identify")
    sub = parser.add_subparsers(dest="command", required=True)
    psd.register(sub)
    plot.register(sub)
    return parser


@pytest.fixture(scope="module")
def record_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("recs")
    rng = np.random.default_rng(0)
    rec = _record(n=6000)
    noisy = Record(
        rec.t_s, rec.attitude_urad + 0.01 * rng.standard_normal((6000, 3)), 100.0, 0.0, "raw-ads"
    )
    return write_record(d / "a.csv", rec), write_record(d / "b.npz", noisy)


def test_psd_command_json(record_files, capsys, tmp_path):
    a, b = record_files
    png = tmp_path / "psd.png"
    args = _parser().parse_args(
        ["psd", str(a), str(b), "--json", "--plot", str(png), "--window", "0:50"]
    )
    assert args.func(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["plot"] == str(png) and png.stat().st_size > 1000
    assert [f["path"] for f in out["files"]] == [str(a), str(b)]
    fa = out["files"][0]
    assert fa["n_samples"] == 5000 and fa["nperseg"] == 2048
    f = np.array(fa["f_hz"])
    assert f[0] >= 0.3 and f[-1] <= 3.0
    roll = fa["axes"]["roll"]
    assert len(roll["psd_urad2_per_hz"]) == f.size
    h = roll["harmonics"]
    assert [p["harmonic"] for p in h] == [1, 2, 3]
    assert abs(h[0]["f_peak_hz"] - F0) < 0.03
    # roll holds only the step rate; pitch the 2nd harmonic; yaw the 3rd
    assert h[0]["psd"] > 1e3 * h[1]["psd"]
    pitch = fa["axes"]["pitch"]["harmonics"]
    assert pitch[1]["psd"] > 1e3 * pitch[0]["psd"]
    # 3 urad amplitude: peak PSD ~ A^2/2 / (ENBW * df), Hann ENBW 1.5 bins
    df = fa["resolution_hz"]
    assert 0.3 < h[0]["psd"] / (4.5 / (1.5 * df)) < 1.1


def test_psd_command_text_and_errors(record_files, capsys):
    a, _ = record_files
    args = _parser().parse_args(["psd", str(a), "--nperseg", "1024"])
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert "a.csv" in out and "roll" in out and "yaw" in out
    args = _parser().parse_args(["psd", str(a), "--nperseg", "99999"])
    with pytest.raises(UserError, match="at least 99999 needed"):
        args.func(args)
    args = _parser().parse_args(["psd", str(a), "--window", "nonsense"])
    with pytest.raises(UserError, match="START:END"):
        args.func(args)


def test_plot_command(record_files, tmp_path, capsys):
    a, b = record_files
    png = tmp_path / "t.png"
    args = _parser().parse_args(["plot", str(a), str(b), "--plot", str(png), "--window", "5:15"])
    assert args.func(args) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in tmp_path.iterdir()] == ["t.png"]
    with pytest.raises(UserError, match="does not exist"):
        args = _parser().parse_args(["plot", str(a), "--plot", str(tmp_path / "no" / "x.png")])
        args.func(args)
