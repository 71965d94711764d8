"""Numbers checked against their meaning, and work estimated before it starts
(``identify.cli.main``, in process): every numeric flag has a range, overflow included;
spacecraft files are held to physics; records beyond the physical scale or below the T1
mode's Nyquist rate are refused; records stamped in Unix epoch seconds are read; runaway
simulations and sweeps are refused with their estimate and the flag that raises the
limit; overridden options are announced. The signals: tests/e2e/test_signals.py."""

import argparse
import math

import numpy as np
import pytest
from helpers import GOES8, ROOT, cli

import flexjax as fj
from identify.records import Record, read_record, record_for_fit, require_physical, write_record

TABLE5_THETA0 = ROOT / "identify" / "data" / "records" / "goes8_theta0_table5.csv"


def _last_line(stderr: str) -> str:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert lines, "nothing on stderr"
    return lines[-1]


def _refused(p, *fragments):
    assert p.returncode == 2, f"exit {p.returncode}:\n{p.stderr}"
    assert "Traceback" not in p.stderr, p.stderr
    last = _last_line(p.stderr)
    for f in fragments:
        assert f in last, f"{f!r} not in {last!r}"


# ---- flags: ranges, overflow included


@pytest.mark.parametrize(
    ("args", "flag"),
    [
        (["simulate", "--theta", "0", "--duration", "1e308"], "--duration"),
        (["simulate", "--theta", "0", "--fs", "1e308"], "--fs"),
        (["simulate", "--theta", "1e300"], "--theta"),
        (["simulate", "--theta", "400"], "--theta"),
        (["simulate", "--theta", "0", "--rtol", "0.5"], "--rtol"),
        (["synth", "--theta", "0", "--noise-urad", "1e308", "--out", "x.csv"], "--noise-urad"),
        (["synth", "--theta", "0", "--noise-urad", "2e6", "--out", "x.csv"], "--noise-urad"),
        (
            ["synth", "--theta", "0", "--seed", "99999999999999999999999", "--out", "x.csv"],
            "--seed",
        ),
        (["fit", "--theta", "0", "--seed", "99999999999999999999999"], "--seed"),
        (["fit", "--theta", "0", "--sim-duration", "1e308"], "--sim-duration"),
        (["fit", "--theta", "0", "--fs-model", "1e308"], "--fs-model"),
        (["fit", "--theta", "0", "--max-iter", "1e30"], "--max-iter"),
        (
            ["sweep", "--theta", "0", "--param", "f_T1_hz", "--values", "1:2:3", "--chunk", "1e9"],
            "--chunk",
        ),
    ],
)
def test_a_number_beyond_its_range_is_refused_by_the_parser(tmp_path, monkeypatch, args, flag):
    monkeypatch.chdir(tmp_path)
    p = cli(*args, check=False)
    _refused(p, flag)
    assert "expected" in _last_line(p.stderr)
    assert list(tmp_path.iterdir()) == []


def test_the_parser_types_hold_their_bounds():
    from identify.commands import _args

    assert _args.angle_deg("-360") == -360.0
    assert _args.duration_s("1e6") == 1e6
    for t, text in [
        (_args.angle_deg, "360.000001"),
        (_args.duration_s, "0"),
        (_args.noise_urad, "-1e-9"),
        (_args.positive, "1e10"),
        (_args.count, str(2**32)),
        (_args.finite, "1e400"),
    ]:
        with pytest.raises(argparse.ArgumentTypeError):
            t(text)


def test_a_window_of_overflowing_bounds_is_the_whole_record():
    from identify.records import parse_window, window

    rec = read_record(TABLE5_THETA0)
    w = window(rec, *parse_window("-1e308:1e308"))
    assert w.n_samples == rec.n_samples
    assert window(rec, *parse_window("10:1e308")).n_samples == rec.n_samples - 1000


# ---- spacecraft files held to physics


def _toml_with(tmp_path, old: str, new: str):
    src = GOES8.read_text()
    assert old in src, old
    out = tmp_path / "sc.toml"
    out.write_text(src.replace(old, new, 1))
    return out


@pytest.mark.parametrize(
    ("old", "new", "field"),
    [
        ("period_s = 1.69", "period_s = 1e-6", "appendages[0].motor.period_s"),
        ("omega_rad_s = 80.0", "omega_rad_s = 1e9", "appendages[0].motor.omega_rad_s"),
        ("step_deg = 0.007", "step_deg = 1e6", "appendages[0].motor.step_deg"),
        ("frequency_hz = 2.507761", "frequency_hz = 1e9", "appendages[0].modes[4].frequency_hz"),
        ("damping_ratio = 0.005", "damping_ratio = 5", "appendages[0].damping_ratio"),
    ],
)
def test_a_spacecraft_file_beyond_physics_is_refused_naming_the_field(tmp_path, old, new, field):
    path = _toml_with(tmp_path, old, new)
    with pytest.raises(fj.SpacecraftFileError) as e:
        fj.load_spacecraft(path)
    assert e.value.field == field
    p = cli("simulate", "--theta", "0", "--duration", "6", "--params", path, "--out",
            tmp_path / "s.csv", check=False)  # fmt: skip
    _refused(p, "sc.toml", field)
    assert not (tmp_path / "s.csv").exists()


def test_an_inertia_that_breaks_the_triangle_inequality_is_refused(tmp_path):
    # Principal moments 1000, 1000, 3000 kg m^2: positive definite, but 3000 > 1000 + 1000
    # (no mass distribution has them).
    bus = (
        "inertia_kg_m2 = [\n    [1028.8716, -10.9150, -23.6426],\n"
        "    [-10.9150, 1026.2444, -17.8563],\n    [-23.6426, -17.8563, 1117.2465],\n]"
    )
    path = _toml_with(
        tmp_path, bus, "inertia_kg_m2 = [[1000.0, 0, 0], [0, 1000.0, 0], [0, 0, 3000.0]]"
    )
    with pytest.raises(fj.SpacecraftFileError) as e:
        fj.load_spacecraft(path)
    assert e.value.field == "bus.inertia_kg_m2"
    assert "triangle inequality" in str(e.value)
    # The bundled file holds it (its array is a thin plate: 1104.6 <= 28.8 + 1076.3).
    fj.load_spacecraft(GOES8)


# ---- records: physical scale, Nyquist, epoch time stamps


def _scaled(tmp_path, factor: float, name: str):
    rec = read_record(TABLE5_THETA0)
    out = tmp_path / name
    write_record(
        out,
        Record(
            t_s=rec.t_s,
            attitude_urad=rec.attitude_urad * factor,
            fs_hz=rec.fs_hz,
            theta_deg=rec.theta_deg,
            sensor=rec.sensor,
        ),
    )
    return out


@pytest.mark.parametrize(("factor", "what"), [(1e290, "beyond the physical"), (1e-300, "below")])
def test_a_record_beyond_the_physical_scale_is_refused(tmp_path, factor, what):
    path = _scaled(tmp_path, factor, "scaled.csv")
    with pytest.raises(ValueError, match=what):
        record_for_fit(read_record(path))
    p = cli("psd", path, check=False)
    _refused(p, "scaled.csv", what)
    p = cli("fit", "--record", path, "--out", tmp_path / "fit", "--no-plots", check=False)
    _refused(p, "scaled.csv", what)


def test_a_record_below_the_t1_nyquist_rate_is_refused(tmp_path):
    t = np.arange(200) / 2.0
    rec = Record(
        t_s=t,
        attitude_urad=np.sin(np.outer(t, [1.0, 2.0, 3.0])),
        fs_hz=2.0,
        theta_deg=0.0,
        sensor="corrected",
    )
    with pytest.raises(ValueError, match="Nyquist frequency 1 Hz lies below the T1 mode"):
        require_physical(rec)
    require_physical(rec, nyquist=False)


def test_a_record_stamped_in_epoch_seconds_is_read_like_its_twin(tmp_path):
    twin = read_record(TABLE5_THETA0)
    t0 = 1.0e9  # 2001-09-09, Unix epoch seconds: float64 spacing 1.2e-7 s
    path = tmp_path / "epoch.csv"
    lines = TABLE5_THETA0.read_text().splitlines()
    first = next(i for i, ln in enumerate(lines) if ln.startswith("t_s"))
    body = []
    for ln in lines[first + 1 :]:
        t, rest = ln.split(",", 1)
        body.append(f"{t0 + float(t):.6f},{rest}")
    path.write_text("\n".join(lines[: first + 1] + body) + "\n")
    rec = read_record(path)
    assert rec.n_samples == twin.n_samples and rec.fs_hz == twin.fs_hz
    np.testing.assert_array_equal(rec.attitude_urad, twin.attitude_urad)
    np.testing.assert_allclose(rec.t_s - rec.t_s[0], twin.t_s, atol=5e-7)
    a, b = (
        record_for_fit(rec, window_text=f"{t0 + 10}:{t0 + 70}"),
        record_for_fit(twin, window_text="10:70"),
    )
    np.testing.assert_array_equal(a.attitude_urad, b.attitude_urad)
    # A step that really differs is still refused.
    body[500] = f"{t0 + 5.0031:.6f}," + body[500].split(",", 1)[1]
    path.write_text("\n".join(lines[: first + 1] + body) + "\n")
    with pytest.raises(ValueError, match="uniformly spaced|whole number"):
        read_record(path)


# ---- work estimated before it starts


def test_the_step_estimate_follows_the_solver_within_a_factor_of_three():
    """The estimate against the solver's own count (kvaerno5chord, 6 s at rtol 1e-7) for
    the GOES-8 model and for it with its fastest array mode at 50 Hz, where the mode sets
    the step size."""
    from identify.resources import solver_steps

    for sc in (fj.load_spacecraft(GOES8), None):
        if sc is None:
            sc = fj.load_spacecraft(GOES8)
            f = np.asarray(sc.appendages[0].frequency_hz).copy()
            f[-1] = 50.0
            import equinox as eqx

            sc = eqx.tree_at(lambda s: s.appendages[0].frequency_hz, sc, f)
        sim = fj.simulate(sc, [0.0], duration_s=6.0, fs_hz=20.0)
        est = solver_steps(sc, 6.0, 1e-7)
        assert 1 / 3 < est / int(sim.num_steps) < 3, (est, int(sim.num_steps))


def test_a_runaway_simulation_is_refused_with_its_estimate_and_flag(tmp_path):
    # A mode at 10 kHz (the schema's limit): 900 s would take about 2e8 steps.
    path = _toml_with(tmp_path, "frequency_hz = 2.507761", "frequency_hz = 1e4")
    p = cli("simulate", "--theta", "0", "--duration", "900", "--params", path, "--out",
            tmp_path / "s.csv", check=False)  # fmt: skip
    _refused(p, "solver steps", "--max-steps", "--duration")
    assert not (tmp_path / "s.csv").exists()
    from identify.resources import solver_steps

    sc = fj.load_spacecraft(path)
    assert solver_steps(sc, 900.0) > 1e8
    # The default 900-s simulation is within the limit.
    assert solver_steps(fj.load_spacecraft(GOES8), 900.0) < 5e5


def test_a_runaway_nonlinear_fit_is_refused_before_it_starts(tmp_path):
    # The same 10-kHz mode: every simulation of the 80-s record would take about 1e7 steps.
    path = _toml_with(tmp_path, "frequency_hz = 2.507761", "frequency_hz = 1e4")
    record = ROOT / "identify" / "data" / "records" / "goes8_theta0_table5.csv"
    p = cli("fit", "--record", record, "--params", path, "--out", tmp_path / "fit",
            check=False)  # fmt: skip
    _refused(p, "solver steps", "--model")
    assert not (tmp_path / "fit" / "fit.json").exists()


def test_a_sweep_of_1e8_points_is_refused_naming_max_points():
    p = cli("sweep", "--theta", "0", "--param", "f_T1_hz", "--values", "1.7:1.9:100000000",
            "--max-memory-gb", "1000", check=False)  # fmt: skip
    _refused(p, "100000000 points", "--max-points")


# ---- options the fit overrides are announced; tail probabilities below resolution


def test_overridden_fit_options_are_announced(capsys):
    from identify.cli import build_parser
    from identify.commands.fit import options_from_args

    args = build_parser().parse_args(["fit", "--theta", "0", "--sim-duration", "10"])
    options_from_args(args)
    assert "--sim-duration 10 is raised to 20.48 s" in capsys.readouterr().err
    args = build_parser().parse_args(["fit", "--theta", "0", "--global", "none", "--starts", "5"])
    options_from_args(args)
    assert "--starts 5 is not used" in capsys.readouterr().err
    args = build_parser().parse_args(["fit", "--theta", "0"])
    options_from_args(args)
    assert capsys.readouterr().err == ""


def test_a_tail_probability_below_the_draws_resolution_prints_as_a_bound():
    from identify.fit._uncertainty import FitQuality, tail_probability_text

    def quality(p, bound):
        return FitQuality(1.0, 1.0, 1.0, p, bound, 200)

    q = quality(1 / 201, True)
    assert tail_probability_text(q) == "< 0.005"
    q = quality(7 / 201, False)
    assert tail_probability_text(q) == "0.035"
    assert math.isclose(float(tail_probability_text(q)), 7 / 201, rel_tol=0.02)
