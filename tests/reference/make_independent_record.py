"""Make steady-state attitude records WITHOUT flexjax or identify.

The records test that ``identify fit`` recovers the parameters of a record the project did
not make itself: they are produced here by the independent NumPy/SciPy model
``tests/reference/goes8_numpy.py`` (written from Tadikonda 1997 and the conventions of
docs/model.md only), with its own periodic-steady-state search (shooting, below). With no
arguments the script writes ``identify/data/records/independent_theta0_80hz.csv``: 80 Hz
(not the project's 100 Hz), IP1/T1 values that are neither Table 2 nor Table 5. The options
make "flight-like" records (``identify/data/records/make_flight_like.sh``): other truths,
angles, rates, noise, unmodelled lines and the raw ADS sensor.

Steps
-----
1. Parameters: GOES-8 nominal (``identify/data/goes8.toml``, N1 = 5, N2 = 2); the array's IP1 and T1
   alpha [sqrt(kg)] and h [sqrt(kg) m] columns and the T1 frequency [Hz] replaced by the
   truth preset (``--truth``, see ``TRUTHS`` and ``far_truth``; K and D rebuilt from the
   frequencies; M(theta) checked positive definite at theta0 and over a full turn).
2. Periodic steady state by shooting at theta0: unknowns ``z = (theta - theta0, eta(7),
   thetadot, etadot(7))`` just before the step at t = 0 (theta_hat = theta0); V, w from
   zero total linear and angular momentum (p_V = p_w = 0); R = 0, q = identity. The
   one-period map integrates [0, T] with theta_hat = theta0 + delta (DOP853, rtol 1e-11);
   the fixed point is ``z(T) - delta e_theta = z(0)``. Newton with a forward-difference
   Jacobian (the map is linear to ~1e-6, so the Jacobian is computed once and reused).
3. ``--duration`` seconds from that state at theta0 (steps at t = 0, T, 2T, ...; DOP853
   rtol 1e-10), sampled at ``--fs`` (round(duration * fs) samples at k / fs s, the
   project's convention); attitude = rotation vector of the bus quaternion relative to the
   start [microrad] (roll, pitch, yaw = bus x, y, z components).
4. Unmodelled lines (``--line F_HZ,AMP_URAD,AXIS``, repeatable): ``AMP sin(2 pi F t +
   0.3 rad)`` [microrad] added to that axis (a real attitude motion the model lacks).
5. Sensor (``--sensor``): ``corrected`` (default) leaves the attitude as it is (the ADS
   inverse applied, as the paper's flight data); ``raw-ads`` puts it through the ADS, a
   2nd-order Butterworth high-pass at 2 Hz (``scipy.signal.butter(2, 2 pi 2, 'highpass',
   analog=True)``), applied as H(i 2 pi f) on the rFFT of the record after removing the
   least-squares quadratic trend per axis (the record is one period of a periodic signal;
   the trend would make the periodic extension jump, and a 2nd-order high-pass passes no
   quadratic anyway), the Nyquist bin getting the real part of H.
6. White noise ``--noise-urad`` RMS per axis (``numpy.random.default_rng(--seed)``).
7. Written atomically to ``--out`` in the project's record format, with the truth values in
   ``# truth_*`` header lines.

Run from the repository root: ``python tests/reference/make_independent_record.py``
(about a minute on one core); ``--help`` lists the options.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np
from scipy import signal
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).resolve().parent))
import goes8_numpy as ref  # noqa: E402  (independent model; no flexjax / identify)

ROOT = Path(__file__).resolve().parents[2]
TOML = ROOT / "identify" / "data" / "goes8.toml"
OUT = ROOT / "identify" / "data" / "records" / "independent_theta0_80hz.csv"

THETA0_DEG = 0.0
FS_HZ = 80.0
DURATION_S = 60.0
NOISE_URAD = 0.02
SEED = 7
SHOOT_RTOL = 1e-11
SIM_RTOL = 1e-10
ATOL = 1e-14
LINE_PHASE_RAD = 0.3
AXES = ("roll", "pitch", "yaw")
ADS_CUTOFF_HZ = 2.0
ADS_ORDER = 2

# Truth presets (array frame; alpha [sqrt(kg)], h [sqrt(kg) m], f [Hz]).
TRUTHS = {
    # Neither Table 2 nor Table 5.
    "independent": {
        "alpha_IP1": (-0.0004, 0.0611, 7.0),
        "alpha_T1": (-0.30, -0.0079, -0.25),
        "h_IP1": (31.5, 0.55, 0.9),
        "h_T1": (-1.40, 4.60, 1.20),
        "f_T1_hz": 1.81,
    },
    # Flight-like: between Table 2 and Table 5, neither.
    "flight_a": {
        "alpha_IP1": (-0.0004, 0.0611, 7.0),
        "alpha_T1": (-0.30, -0.0079, -0.25),
        "h_IP1": (31.0, 0.55, 0.9),
        "h_T1": (-1.6, 4.5, 1.4),
        "f_T1_hz": 1.815,
    },
}
# Angle-dependent truths for the survey's full-turn set (identify/data/records/make_survey_set.sh):
# each alpha and h component is ``mean + cos * cos(theta) + sin * sin(theta)``; the T1
# frequency does not depend on the angle. The means are the "independent" preset; the
# first harmonics are of the size of Table 5's drift with the angle.
FOURIER_TRUTH = {
    "alpha_IP1": {"mean": (-0.0004, 0.0611, 7.0), "cos": (0.0, 0.0, 0.5), "sin": (0.0, 0.0, -0.3)},
    "alpha_T1": {
        "mean": (-0.30, -0.0079, -0.25),
        "cos": (-0.06, 0.0, 0.05),
        "sin": (0.04, 0.0, 0.0),
    },
    "h_IP1": {"mean": (31.5, 0.55, 0.9), "cos": (-1.5, 0.0, 0.3), "sin": (1.0, 0.0, -0.2)},
    "h_T1": {"mean": (-1.40, 4.60, 1.20), "cos": (0.2, 0.2, -0.15), "sin": (-0.15, 0.0, 0.1)},
    "f_T1_hz": {"mean": 1.81, "cos": 0.0, "sin": 0.0},
}
TRUTH_NAMES = (*TRUTHS, "far", "fourier")
FAR_FACTORS = (1.5, 1.4, 1.3)  # tried in turn until M(theta) is positive definite
FAR_THETA_DEG = 90.0
FAR_F_T1_HZ = 1.76
TRUTH = TRUTHS["independent"]


def far_truth(factor: float) -> dict:
    """nominal + factor * (Table 5 at 90 deg - nominal), every IP1/T1 alpha and h component
    (read from ``goes8.toml``, ``[[variants]] name = "table5"``); f_T1 = 1.76 Hz. Rounded to
    1e-7 (the values are exact at that resolution) so the header states them exactly."""
    with open(TOML, "rb") as fh:
        doc = tomllib.load(fh)
    arr = next(a for a in doc["appendages"] if a["name"] == "array")
    nominal = {m["name"]: m for m in arr["modes"]}
    (var,) = [
        v
        for v in doc["variants"]
        if v["name"] == "table5"
        and v["appendage"] == "array"
        and any(abs(float(a) - FAR_THETA_DEG) < 1e-9 for a in v["angles_deg"])
    ]
    out = {}
    for mode in ("IP1", "T1"):
        for key in ("alpha", "h"):
            nom = np.asarray(nominal[mode][key], dtype=float)
            t5 = np.asarray(var["modes"][mode][key], dtype=float)
            out[f"{key}_{mode}"] = tuple(round(float(x), 7) for x in nom + factor * (t5 - nom))
    out["f_T1_hz"] = FAR_F_T1_HZ
    return out


def fourier_truth(theta_deg: float) -> dict:
    """The ``fourier`` preset at ``theta_deg`` (:data:`FOURIER_TRUTH`), rounded to 1e-9 so
    the header states it exactly."""
    c, s = math.cos(math.radians(theta_deg)), math.sin(math.radians(theta_deg))
    out = {}
    for name, t in FOURIER_TRUTH.items():
        v = np.asarray(t["mean"]) + c * np.asarray(t["cos"]) + s * np.asarray(t["sin"])
        out[name] = round(float(v), 9) if v.ndim == 0 else tuple(round(float(x), 9) for x in v)
    return out


def truth_params(truth: dict, theta0_deg: float):
    """(p, None) with the truth in place, or (None, min eigenvalue) if M is not PD."""
    p = ref.load_params(TOML, 5, 2)
    names = p["mode_names1"]
    i_ip1, i_t1 = names.index("IP1"), names.index("T1")
    p["alpha1"] = p["alpha1"].copy()
    p["h1"] = p["h1"].copy()
    p["freq1_hz"] = p["freq1_hz"].copy()
    p["alpha1"][:, i_ip1] = truth["alpha_IP1"]
    p["alpha1"][:, i_t1] = truth["alpha_T1"]
    p["h1"][:, i_ip1] = truth["h_IP1"]
    p["h1"][:, i_t1] = truth["h_T1"]
    p["freq1_hz"][i_t1] = truth["f_T1_hz"]
    om = 2.0 * np.pi * np.concatenate([p["freq1_hz"], p["freq2_hz"]])
    p["K"] = om**2
    p["D"] = 2.0 * p["zeta_modes"] * om
    # Positive definite mass matrix over a full turn of the array (and at theta0).
    lam_min = min(
        np.linalg.eigvalsh(ref.mass_matrix(p, math.radians(a))).min()
        for a in [theta0_deg, *range(-180, 181, 15)]
    )
    if not lam_min > 0:
        return None, float(lam_min)
    p["_lam_min"] = float(lam_min)
    return p, None


def choose_truth(name: str, theta0_deg: float):
    """(truth dict, p, far factor or None) for the preset `name`."""
    if name != "far":
        truth = fourier_truth(theta0_deg) if name == "fourier" else TRUTHS[name]
        p, lam = truth_params(truth, theta0_deg)
        if p is None:
            raise SystemExit(f"mass matrix not positive definite (min eigenvalue {lam:g})")
        return truth, p, None
    for factor in FAR_FACTORS:
        truth = far_truth(factor)
        p, lam = truth_params(truth, theta0_deg)
        if p is not None:
            return truth, p, factor
        print(f"far, factor {factor:g}: mass matrix not positive definite (min eig {lam:g})")
    raise SystemExit(f"far: no factor in {FAR_FACTORS} gives a positive definite mass matrix")


def full_state(p, theta0, z) -> np.ndarray:
    """State with flexible part z, R = 0, q = 1 and V, w from p_V = p_w = 0."""
    lay = ref.state_layout(p)
    nf = z.size // 2  # theta offset + eta
    y = ref.rest_state(p)
    y[7 : 7 + nf] = z[:nf]
    M = ref.mass_matrix(p, theta0 + z[0])
    vflex = z[nf:]
    y[lay["thetadot"]] = vflex[0]
    y[lay["etadot"]] = vflex[1:]
    y[lay["V"].start : lay["w"].stop] = np.linalg.solve(M[:6, :6], -M[:6, 6:] @ vflex)
    return y


def flex_part(p, y) -> np.ndarray:
    lay = ref.state_layout(p)
    return np.concatenate([y[7 : lay["n_pos"]], y[lay["thetadot"] : lay["n_state"]]])


def period_map(p, theta0, z) -> np.ndarray:
    """z(T-) with theta offset reduced by delta, from z(0-) (step at t = 0)."""
    T, delta = p["step_period_s"], p["step_rad"]
    sol = solve_ivp(
        ref.rhs,
        (0.0, T),
        full_state(p, theta0, z),
        method="DOP853",
        rtol=SHOOT_RTOL,
        atol=ATOL,
        args=(p, theta0, theta0 + delta),
    )
    if not sol.success:
        raise RuntimeError(sol.message)
    out = flex_part(p, sol.y[:, -1])
    out[0] -= delta
    return out


def steady_state(p, theta0):
    n = 2 * (1 + p["N1"] + p["N2"])
    z = np.zeros(n)
    F = period_map(p, theta0, z) - z
    J = np.empty((n, n))
    eps = 1e-6
    for j in range(n):
        dz = np.zeros(n)
        dz[j] = eps
        J[:, j] = (period_map(p, theta0, z + dz) - (z + dz) - F) / eps
    history = [float(np.max(np.abs(F)))]
    for _ in range(4):
        z = z - np.linalg.solve(J, F)
        F = period_map(p, theta0, z) - z
        history.append(float(np.max(np.abs(F))))
        if history[-1] <= 1e-13 * max(1.0, float(np.max(np.abs(z)))) or history[-1] < 1e-15:
            break
    return z, F, history


def add_lines(t, att, lines) -> np.ndarray:
    """att + AMP sin(2 pi F t + LINE_PHASE_RAD) on each line's axis [microrad]."""
    att = att.copy()
    for f_hz, amp_urad, axis in lines:
        att[:, AXES.index(axis)] += amp_urad * np.sin(2.0 * np.pi * f_hz * t + LINE_PHASE_RAD)
    return att


def ads_forward(att, fs_hz) -> np.ndarray:
    """Raw ADS output of the true attitude (n, 3): least-squares quadratic trend removed per
    axis, then the analog 2nd-order Butterworth high-pass at 2 Hz as H(i 2 pi f) on the
    rFFT (the Nyquist bin of an even-length record gets Re H)."""
    n = att.shape[0]
    u = np.linspace(-1.0, 1.0, n)  # normalised time: a well-conditioned basis
    V = np.vander(u, 3)
    coef, *_ = np.linalg.lstsq(V, att, rcond=None)
    x = att - V @ coef
    b, a = signal.butter(ADS_ORDER, 2.0 * np.pi * ADS_CUTOFF_HZ, "highpass", analog=True)
    f = np.fft.rfftfreq(n, 1.0 / fs_hz)
    _, h = signal.freqs(b, a, worN=2.0 * np.pi * f)
    if n % 2 == 0:
        h[-1] = h[-1].real
    return np.fft.irfft(np.fft.rfft(x, axis=0) * h[:, None], n=n, axis=0)


def write_record(path: Path, t, att, meta: dict, digits: int = 10) -> None:
    lines = [f"# {k}: {v}" for k, v in meta.items()]
    lines.append("t_s,roll_urad,pitch_urad,yaw_urad")
    g = f".{digits}g"
    lines += [f"{ti:.9f},{a:{g}},{b:{g}},{c:{g}}" for ti, (a, b, c) in zip(t, att, strict=True)]
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write("\n".join(lines) + "\n")
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it 0600
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def _line_arg(s: str):
    parts = [x.strip() for x in s.split(",")]
    try:
        if len(parts) != 3:
            raise ValueError
        f_hz, amp = float(parts[0]), float(parts[1])
    except ValueError:
        raise argparse.ArgumentTypeError(f"{s!r}: expected F_HZ,AMP_URAD,AXIS") from None
    if parts[2] not in AXES:
        raise argparse.ArgumentTypeError(f"{s!r}: axis must be one of {', '.join(AXES)}")
    if not (math.isfinite(f_hz) and f_hz > 0 and math.isfinite(amp)):
        raise argparse.ArgumentTypeError(f"{s!r}: need F_HZ > 0 and a finite AMP_URAD")
    return f_hz, amp, parts[2]


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        description="Steady-state GOES-8 attitude record from the independent NumPy/SciPy "
        "model (no flexjax / identify). No arguments: "
        "identify/data/records/independent_theta0_80hz.csv."
    )
    ap.add_argument("--out", type=Path, default=OUT, help="output CSV (default: %(default)s)")
    ap.add_argument("--theta", type=float, default=THETA0_DEG, help="array angle [deg]")
    ap.add_argument("--fs", type=float, default=FS_HZ, help="sample rate [Hz]")
    ap.add_argument("--duration", type=float, default=DURATION_S, help="record length [s]")
    ap.add_argument(
        "--noise-urad", type=float, default=NOISE_URAD, help="white noise RMS [microrad]"
    )
    ap.add_argument("--seed", type=int, default=SEED, help="numpy default_rng seed")
    ap.add_argument(
        "--truth",
        choices=TRUTH_NAMES,
        default="independent",
        help="IP1/T1 truth preset (far: nominal + 1.5 (Table 5 at 90 deg - nominal); fourier: "
        "first harmonics in the array angle, FOURIER_TRUTH)",
    )
    ap.add_argument(
        "--line",
        type=_line_arg,
        action="append",
        default=[],
        metavar="F_HZ,AMP_URAD,AXIS",
        help="unmodelled line AMP sin(2 pi F t + 0.3) on axis roll/pitch/yaw (repeatable)",
    )
    ap.add_argument("--sensor", choices=("corrected", "raw-ads"), default="corrected")
    ap.add_argument(
        "--digits", type=int, default=10, help="significant digits of the attitude columns"
    )
    a = ap.parse_args(argv)
    if not (math.isfinite(a.fs) and a.fs > 0 and math.isfinite(a.duration) and a.duration > 0):
        ap.error("--fs and --duration must be positive")
    if not (math.isfinite(a.noise_urad) and a.noise_urad >= 0):
        ap.error("--noise-urad must be finite and non-negative")
    if not math.isfinite(a.theta):
        ap.error("--theta must be finite")
    if not 1 <= a.digits <= 17:
        ap.error("--digits must be in 1..17")
    return a


def _deg(x: float) -> str:
    return f"{x:.1f}" if round(x, 1) == x else repr(float(x))


def main(argv=None) -> None:
    args = parse_args(argv)
    t0 = time.perf_counter()
    truth, p, far_factor = choose_truth(args.truth, args.theta)
    theta0 = math.radians(args.theta)
    print(f"truth {args.truth}: {truth}")
    print(f"mass matrix positive definite: min eigenvalue {p['_lam_min']:.4g}")

    z, F, hist = steady_state(p, theta0)
    t1 = time.perf_counter()
    print("shooting |F|_inf per iteration: " + ", ".join(f"{h:.3g}" for h in hist))
    print(
        f"fixed-point residual |F|_inf = {np.max(np.abs(F)):.3g}, |z|_inf = "
        f"{np.max(np.abs(z)):.3g} (relative {np.max(np.abs(F)) / np.max(np.abs(z)):.3g}); "
        f"{t1 - t0:.1f} s"
    )

    y0 = full_state(p, theta0, z)
    t, rpy, _ = ref.simulate(
        p, args.theta, args.duration, args.fs, y0=y0, method="DOP853", rtol=SIM_RTOL, atol=ATOL
    )
    n = int(round(args.duration * args.fs))  # project convention: k / fs, k = 0 .. n-1
    t, rpy = t[:n], rpy[:n]
    t2 = time.perf_counter()
    print(f"simulation {args.duration:g} s at {args.fs:g} Hz: {t2 - t1:.1f} s")
    if args.line:
        rpy = add_lines(t, rpy, args.line)
    if args.sensor == "raw-ads":
        rpy = ads_forward(rpy, args.fs)
    att = rpy + np.random.default_rng(args.seed).normal(0.0, args.noise_urad, size=rpy.shape)

    trip = lambda v: ",".join(f"{x:.12g}" for x in v)  # noqa: E731
    params = "goes8 nominal (Table 2) with IP1/T1 replaced by the truth_* values"
    if args.truth == "flight_a":
        params += " (preset flight_a)"
    elif args.truth == "fourier":
        params += " (preset fourier: mean + cos theta + sin theta per component, FOURIER_TRUTH)"
    elif args.truth == "far":
        reduced = (
            ""
            if far_factor == FAR_FACTORS[0]
            else ", the largest of 1.5, 1.4, 1.3 that keeps M(theta) positive definite"
        )
        params += (
            f" (preset far: nominal + {far_factor:g} (Table 5 at 90 deg - nominal){reduced}"
            f", f_T1 {FAR_F_T1_HZ:g} Hz)"
        )
    meta = {
        "theta_deg": _deg(args.theta),
        "fs_hz": _deg(args.fs),
        "sensor": args.sensor,
        "source": (
            "tests/reference/make_independent_record.py (independent NumPy/SciPy implementation)"
        ),
        "params": params,
        "truth_alpha_IP1": trip(truth["alpha_IP1"]),
        "truth_alpha_T1": trip(truth["alpha_T1"]),
        "truth_h_IP1": trip(truth["h_IP1"]),
        "truth_h_T1": trip(truth["h_T1"]),
        "truth_f_T1_hz": f"{truth['f_T1_hz']:.12g}",
        "start": "steady",
        "steady_residual": f"{np.max(np.abs(F)):.3g}",
        "solver": "scipy DOP853",
        "rtol": f"{SIM_RTOL:g}",
        "atol": f"{ATOL:g}",
        "modes": f"array={p['N1']},sail={p['N2']}",
        "damping_ratio": "0.005",
        "noise_urad": f"{args.noise_urad:g}",
        "seed": str(args.seed),
    }
    if args.line:
        meta["unmodelled_lines"] = "; ".join(
            f"f_hz={f:g} amp_urad={a:g} axis={ax} phase_rad={LINE_PHASE_RAD:g}"
            for f, a, ax in args.line
        )
    if args.sensor == "raw-ads":
        meta["ads"] = (
            f"{ADS_ORDER}nd-order Butterworth high-pass, {ADS_CUTOFF_HZ:g} Hz (scipy.signal.butter "
            "analog), on the rFFT after removing the least-squares quadratic trend"
        )
    if args.digits != 10:
        meta["digits"] = f"{args.digits} significant digits in the attitude columns"
    out = args.out if args.out.is_absolute() else Path.cwd() / args.out
    write_record(out, t, att, meta, args.digits)
    shown = out.relative_to(ROOT) if out.is_relative_to(ROOT) else out
    print(f"wrote {shown} ({n} samples); total {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
