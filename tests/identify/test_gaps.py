"""Records with gaps: reading, resampling and refusing them; the line regression on the
samples present against a direct least-squares computation; its variance factor and noise
level against Monte Carlo; the Welch loss on the segments between the gaps; fits whose
standard errors grow with the samples lost (default tier: a few seeds), and the 30-seed
statistical study of benchmarks/gaps.py (slow tier)."""

import argparse
import importlib.util
import json
import math

import numpy as np
import pytest
from helpers import ROOT
from scipy.stats import chi2

from identify._errors import UserError
from identify.lines import (
    LineSettings,
    harmonic_regression,
    harmonics_in_band,
    nuisance_harmonics,
    precompute_lines,
)
from identify.loss import LossSettings, attitude_psd, precompute, welch_runs
from identify.losses import record_noise_scale
from identify.records import Record, read_record, require_step_resolution, resample, write_record

F0 = 1.0 / 1.69


def _periodic(t):
    """A step-like periodic response: in-band harmonics and a sharp out-of-band part."""
    x = np.stack(
        [
            3.0 * np.cos(2 * np.pi * F0 * t) + 0.8 * np.sin(2 * np.pi * 2 * F0 * t),
            -1.5 * np.sin(2 * np.pi * 2 * F0 * t + 0.3) + 0.4 * np.cos(2 * np.pi * 4 * F0 * t),
            0.7 * np.cos(2 * np.pi * 3 * F0 * t),
        ],
        axis=1,
    )
    # a square-ish wave: every odd harmonic, far past the band
    sq = sum(np.sin(2 * np.pi * k * F0 * t) / k for k in range(1, 40, 2))
    return x + 0.5 * sq[:, None] + 0.01 * t[:, None]


def _dropouts(n, share, rng, max_gap=50):
    valid = np.ones(n, dtype=bool)
    while np.count_nonzero(~valid) < share * n:
        k = int(rng.integers(1, max_gap + 1))
        a = int(rng.integers(0, n - k + 1))
        valid[a : a + k] = False
    return valid


def _rec(att, fs, t0=0.0):
    t = t0 + np.arange(att.shape[0]) / fs
    return Record(t_s=t, attitude_urad=att, fs_hz=fs, theta_deg=0.0, sensor="corrected")


# --------------------------------------------------------------------------------------
# Reading and the record


def _csv(rows, fs=50.0):
    body = "\n".join(",".join(str(v) for v in r) for r in rows)
    return f"# theta_deg: 0\n# fs_hz: {fs}\n# sensor: corrected\nt_s,roll_urad,pitch_urad,yaw_urad\n{body}\n"


def test_missing_time_stamps_and_nan_rows_become_masked_samples(tmp_path):
    fs = 50.0
    rows = []
    for i in range(100):
        if 20 <= i < 30:
            continue  # time stamps missing
        v = ("nan", "nan", "nan") if 50 <= i < 55 else (i, -i, 2 * i)
        rows.append((f"{i / fs:.9f}", *v))
    rows[60] = (rows[60][0], "1.0", "nan", "2.0")  # one NaN in a row: the row is missing
    p = tmp_path / "gappy.csv"
    p.write_text(_csv(rows))
    rec = read_record(p)
    assert rec.n_samples == 100 and rec.n_valid == 84
    np.testing.assert_allclose(rec.t_s, np.arange(100) / fs, atol=1e-12)
    expect = np.ones(100, dtype=bool)
    expect[20:30] = expect[50:55] = expect[70] = False
    np.testing.assert_array_equal(rec.valid, expect)
    assert np.isnan(rec.attitude_urad[~expect]).all()
    np.testing.assert_array_equal(rec.attitude_urad[31], [31, -31, 62])
    np.testing.assert_allclose(rec.gaps, [(0.4, 0.6), (1.0, 1.1), (1.4, 1.42)])
    assert "3 gap(s)" in rec.describe_gaps() and "0.4-0.6 s" in rec.describe_gaps()
    # written and read back: the missing samples stay missing, on the same grid
    for suffix in (".csv", ".npz"):
        back = read_record(write_record(tmp_path / f"back{suffix}", rec))
        np.testing.assert_array_equal(back.valid, rec.valid)
        np.testing.assert_allclose(back.attitude_urad[rec.valid], rec.attitude_urad[rec.valid])


def test_time_stamps_off_the_grid_and_empty_records_are_refused(tmp_path):
    fs = 50.0
    t = [0.0, 0.02, 0.04, 0.09, 0.11]  # 0.04 -> 0.09 is 2.5 steps
    p = tmp_path / "off.csv"
    p.write_text(_csv([(f"{x:.9f}", 1, 2, 3) for x in t]))
    with pytest.raises(UserError, match=r"off\.csv line 8.*not a whole number of median steps"):
        read_record(p)
    p.write_text(_csv([(f"{i / fs:.9f}", "nan", "nan", "nan") for i in range(5)]))
    with pytest.raises(UserError, match="every sample is missing"):
        read_record(p)
    p.write_text(_csv([(f"{i / fs:.9f}", "inf" if i == 2 else 1, 2, 3) for i in range(5)]))
    with pytest.raises(UserError, match="non-finite value inf"):
        read_record(p)


def test_a_record_whose_samples_cover_too_little_is_refused_naming_its_gaps():
    fs = 50.0
    att = _periodic(np.arange(500) / fs)  # 10 s: six step periods
    att[100:400] = np.nan  # 6 s missing: 4 s left, fewer than 3 step periods (5.07 s)
    with pytest.raises(UserError) as e:
        require_step_resolution(_rec(att, fs, t0=100.0))
    msg = str(e.value)
    assert "cover 4 s" in msg and "1 gap(s)" in msg and "102-108 s" in msg
    att = _periodic(np.arange(500) / fs)
    att[100:200] = np.nan  # 8 s left: accepted
    assert require_step_resolution(_rec(att, fs)).n_valid == 400


def test_resampling_does_not_reach_across_a_gap():
    fs = 400.0
    t = np.arange(8000) / fs
    clean = np.stack([np.sin(2 * np.pi * 1.3 * t)] * 3, axis=1)
    att = clean.copy()
    att[3000:3300] = np.nan  # 7.5 - 8.25 s
    out = resample(_rec(att, fs), 100.0)
    full = resample(_rec(clean, fs), 100.0)
    assert out.n_samples == full.n_samples == 2000
    # the gap stays a gap, to within the first new sample on the grid at each side
    v = out.valid
    assert not v[750:825].any() and v[:750].all() and v[826:].all()
    # away from the gap's edges (the filter's reach, 10 taps of the new rate) the samples
    # are those of the record without the gap; at its edges, the line-extrapolated edge of
    # a run (the sine, to within the edge transient of a record's ends)
    far = v.copy()
    far[740:836] = False
    far[:10] = far[-10:] = False  # a run's line padding depends on its length
    np.testing.assert_allclose(out.attitude_urad[far], full.attitude_urad[far], atol=1e-9)
    np.testing.assert_allclose(
        out.attitude_urad[v], np.sin(2 * np.pi * 1.3 * out.t_s[v])[:, None] * np.ones(3), atol=1e-2
    )


# --------------------------------------------------------------------------------------
# The line regression on the samples present


def _direct_lines(x, valid, fs, rate, harmonics, degree=2):
    """The in-band amplitudes of the least-squares fit of drift and every harmonic up to
    98 % of Nyquist to the samples present, weighted by the Hann taper: numpy's lstsq on
    the rows present scaled by the square root of the weight."""
    n = x.shape[0]
    t = np.arange(n) / fs
    s = 2 * np.arange(n) / (n - 1) - 1
    ks = list(harmonics) + [k for k in range(1, int(0.49 * fs / rate) + 1) if k not in harmonics]
    cols = [np.polynomial.legendre.legvander(s, degree)]
    for k in ks:
        cols.append(
            np.stack([np.cos(2 * np.pi * k * rate * t), np.sin(2 * np.pi * k * rate * t)], 1)
        )
    X = np.concatenate(cols, axis=1)
    w = 1 - np.cos(2 * np.pi * (np.arange(n) + 0.5) / n)
    r = np.sqrt(w[valid])[:, None]
    b = np.linalg.lstsq(X[valid] * r, x[valid] * r, rcond=None)[0]
    p = degree + 1
    K = len(harmonics)
    return b[p : p + 2 * K : 2] - 1j * b[p + 1 : p + 2 * K : 2]


def test_the_lines_of_a_record_with_gaps_are_the_least_squares_fit_to_its_samples():
    fs = 50.0
    t = np.arange(2000) / fs
    x = _periodic(t)
    valid = _dropouts(t.size, 0.2, np.random.default_rng(3))
    xm = np.where(valid[:, None], x, np.nan)
    lines = precompute_lines(xm, fs, F0 * 1.002)
    assert abs(float(lines.step_rate_hz) / F0 - 1) < 1e-7  # the rate, from the samples present
    H = harmonics_in_band(F0, (0.3, 3.0))
    assert lines.harmonics == H and lines.nuisance == nuisance_harmonics(F0, fs, H)
    rate = float(lines.step_rate_hz)
    np.testing.assert_allclose(
        np.asarray(lines.amplitudes), _direct_lines(x, valid, fs, rate, H), rtol=0, atol=1e-10
    )
    # noise-free and periodic, at the true rate: the amplitudes themselves, whichever
    # samples are present
    at_rate = precompute_lines(xm, fs, F0, LineSettings(step_rate_hz=F0))
    true = np.zeros((len(H), 3), complex)
    true[0, 0], true[1, 0] = 3.0, -0.8j
    true[1, 1], true[3, 1] = 1.5j * np.exp(0.3j), 0.4
    true[2, 2] = 0.7
    for k in H:
        if k % 2:
            true[k - 1] += -0.5j / k
    np.testing.assert_allclose(np.asarray(at_rate.amplitudes), true, atol=1e-9)


def test_the_variance_factor_and_noise_level_are_those_of_the_samples_present():
    """White noise on a periodic record, a fifth of the samples missing in dropouts: over
    400 noise draws, the spread of each amplitude is the regression's variance factor
    times the noise variance (chi-square bounds), the factor is 1 / (1 - missing) of the
    factor without gaps, and the noise level read beside the harmonics is the noise's."""
    fs, n, sd = 50.0, 2000, 0.1
    t = np.arange(n) / fs
    x = _periodic(t)
    valid = _dropouts(n, 0.2, np.random.default_rng(5))
    q = 1 - valid.mean()
    H = harmonics_in_band(F0, (0.3, 3.0))
    nu = nuisance_harmonics(F0, fs, H)
    rng = np.random.default_rng(7)
    draws = 400
    c = []
    for _ in range(draws):
        xn = x + sd * rng.standard_normal(x.shape)
        ci, v, _ = harmonic_regression(
            np.where(valid[:, None], xn, np.nan), fs, F0, H, xp=np, nuisance=nu
        )
        c.append(ci)
    c = np.array(c)  # (draws, K, 3)
    _, v_full, _ = harmonic_regression(x, fs, F0, H, xp=np, nuisance=nu)
    np.testing.assert_allclose(v / v_full, 1 / (1 - q), rtol=0.04)
    emp = np.var(np.concatenate([c.real, c.imag], axis=2), axis=0, ddof=1)  # (K, 6)
    ratio = emp / (v[:, None] * sd**2)
    m = ratio.size
    lo = chi2.ppf(0.025 / m, draws - 1) / (draws - 1)
    hi = chi2.isf(0.025 / m, draws - 1) / (draws - 1)
    assert np.all((ratio > lo) & (ratio < hi)), ratio
    # the noise level read beside the harmonics: the white level 2 sd^2 / fs, pooled over
    # harmonics and axes (15 medians of about 10 bins each)
    psd = []
    for seed in range(4):
        xn = x + sd * np.random.default_rng(100 + seed).standard_normal(x.shape)
        psd.append(
            np.asarray(precompute_lines(np.where(valid[:, None], xn, np.nan), fs, F0).noise_psd)
        )
    level = np.exp(np.mean(np.log(psd))) / (2 * sd**2 / fs)
    assert 0.85 < level < 1.15, level


# --------------------------------------------------------------------------------------
# The Welch loss


def test_the_welch_spectra_come_from_the_segments_between_the_gaps():
    from scipy.signal import welch

    from flexjax.spectra import remove_drift

    fs = 50.0
    t = np.arange(4000) / fs
    rng = np.random.default_rng(1)
    x = _periodic(t) + 0.05 * rng.standard_normal((t.size, 3))
    xm = x.copy()
    xm[1000:1100] = np.nan
    xm[3000:3010] = np.nan
    s = LossSettings(nperseg=512)
    rs = precompute(xm, fs, s)
    assert rs.runs == ((0, 1000), (1100, 3000), (3010, 4000))
    # the reference: scipy's Welch of each run after its own drift removal, averaged with
    # the runs' numbers of segments as weights
    acc, total = 0.0, 0
    for a, b in rs.runs:
        y = np.asarray(remove_drift(x[a:b], fs, s.drift, axis=0))
        f, p = welch(y, fs, nperseg=512, axis=0)
        k = (b - a - 256) // 256
        acc, total = acc + k * p, total + k
    band = (f >= 0.3 - 1e-9) & (f <= 3.0 + 1e-9)
    np.testing.assert_allclose(np.asarray(rs.psd).T, (acc / total)[band], rtol=1e-9)
    f2, p2 = attitude_psd(xm, fs, nperseg=512)
    np.testing.assert_allclose(p2, acc / total, rtol=1e-9)
    # the noise scale from the two halves of the segments: finite and near the record's
    s_gaps = record_noise_scale(xm, fs, s, "corrected")
    s_full = record_noise_scale(x, fs, s, "corrected")
    assert 0.3 < s_gaps / s_full < 3.0
    # no run holds a segment: refused, with the gaps named
    xm[::400] = np.nan
    assert welch_runs(~np.isnan(xm[:, 0]), 512) == ()
    with pytest.raises(
        UserError, match=r"no gap-free stretch holds a Welch segment of 512.*\d+ gap\(s\)"
    ):
        precompute(xm, fs, s)


def test_psd_command_reads_a_record_with_gaps(tmp_path, capsys):
    from identify.commands import psd

    fs = 100.0
    t = np.arange(8000) / fs
    att = _periodic(t)
    att[3000:3150] = np.nan
    path = write_record(tmp_path / "gappy.csv", _rec(att, fs))
    parser = argparse.ArgumentParser(prog="identify")
    psd.register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["psd", str(path), "--json", "--nperseg", "1024"])
    assert args.func(args) == 0
    out = json.loads(capsys.readouterr().out)
    roll = out["files"][0]["axes"]["roll"]
    assert np.all(np.isfinite(roll["psd_urad2_per_hz"]))
    assert abs(roll["harmonics"][0]["f_peak_hz"] - F0) < 0.1


# --------------------------------------------------------------------------------------
# Fits


def _load_study():
    spec = importlib.util.spec_from_file_location("gaps_study", ROOT / "benchmarks" / "gaps.py")
    import sys

    sys.path.insert(0, str(ROOT / "benchmarks"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow
def test_standard_errors_grow_with_the_samples_lost():
    """Three seeds of benchmarks/gaps.py (frozen model, line loss, 20 % of the samples
    missing in dropouts): every fit converges near the truth, and the standard errors with
    gaps are larger than without, by about sqrt(1 / 0.8) (geometric mean over the seeds
    within 0.95-1.45 of it: each seed's noise level is read from about ten bins)."""
    study = _load_study()
    doc = study.study(3, log=lambda s: None)
    assert doc["unconverged_fits"] == 0
    summ = doc["summary"]
    g = summ["se_growth_expected"]
    for name, e in summ["parameters"].items():
        assert 0.95 * g < e["se_growth"] < 1.45 * g, (name, e["se_growth"], g)
        for key in ("full", "gaps"):
            errs = np.abs(
                np.array(doc["per_seed"][key]["est"])[:, study.FREE.index(name)]
                - doc["settings"]["truth"][study.FREE.index(name)]
            )
            se = np.array(doc["per_seed"][key]["se"])[:, study.FREE.index(name)]
            assert np.all(errs < 4 * se), (name, key, errs / se)


@pytest.mark.study
def test_gap_study_30_seeds():
    """benchmarks/gaps.py over 30 seeds: with 20 % of the samples missing in random
    dropouts, coverage at 2 SE within binomial bounds of 95.4 % for every parameter
    (Bonferroni over the three), with and without gaps; SD over SE within chi-square
    bounds with gaps (or, where it is outside them without gaps too, within F bounds of
    the one without); the SE growth within 15 % of sqrt(1 / 0.8) (benchmarks.gaps.verdict)."""
    study = _load_study()
    doc = study.study(30, log=lambda s: None)
    assert study.verdict(doc["summary"]) == [], doc["summary"]
    assert math.isclose(doc["summary"]["mean_missing_share"], 0.2, abs_tol=0.02)


@pytest.mark.slow
def test_a_welch_fit_uses_the_segments_between_the_gaps():
    """The Welch loss on a record with one 6-s gap (frozen model, 60 s at 50 Hz, 10.24-s
    segments: 7 segments between the gaps against 10 without): the fit converges near
    the truth and its standard errors, from noise draws on the same segments (and the
    white-noise level read from the same runs of record and model), are larger than those
    of the same record without the gap (sqrt(10 / 7) = 1.2 expected; each SE is a 200-draw
    estimate)."""
    import dataclasses

    study = _load_study()
    from helpers import goes8

    from identify.fit import build_problem, run_fit, silent
    from identify.parameters import read_values

    sc = goes8(variant="table5", theta_deg=0.0)
    rec = study._truth_record(sc, "frozen", 60.0, 50.0, 0.02, seed=4)
    att = rec.attitude_urad.copy()
    att[1000:1300] = np.nan
    gapped = dataclasses.replace(rec, attitude_urad=att)
    values = read_values(sc)
    start = {n: values[n] * f for n, f in zip(study.FREE, study.START)}
    from identify.fit import FitOptions, GlobalSearch, Stopping, WarmStart

    opts = FitOptions(
        theta_deg=0.0,
        free=study.FREE,
        model="frozen",
        loss="welch",
        warm_start=WarmStart(enabled=False),
        global_search=GlobalSearch(enabled=False),
        stopping=Stopping(max_iter=40),
    )
    s = LossSettings(nperseg=512)
    out = {}
    for key, r in (("full", rec), ("gaps", gapped)):
        prob = build_problem(r, sc, opts, start_values=start, settings=s)
        assert prob.objective.loss.spectra.runs == (None if key == "full" else ((0, 1000), (1300, 3000)))
        res = run_fit(prob, opts, progress=silent).to_json()
        p, e = res["parameters"], res["standard_errors"]
        out[key] = (
            np.array([p["h_IP1"][0], p["h_T1"][1], p["f_T1_hz"]]),
            np.array([e["h_IP1"][0], e["h_T1"][1], e["f_T1_hz"]]),
        )
    truth = np.array([values[n] for n in study.FREE])
    for key, (est, se) in out.items():
        assert np.all(np.isfinite(se)) and np.all(np.abs(est - truth) < 4 * se), (key, est, se)
    growth = out["gaps"][1] / out["full"][1]
    assert np.all(growth > 1.0) and np.all(growth < 1.6), growth
