"""Cost and accuracy against record length: the extended nonlinear response
(flexjax.extended_response) against the full integration.

Parts (``--parts``, default all):

``accuracy``
    For each model (nominal Table 2, Table 5 at that angle) and angle (``--thetas``), the
    full nonlinear integration over ``--duration`` seconds against: the linear
    angle-tracking response alone; that response with the second-order attitude
    composition; and the extended response (composition + the nonlinear correction fitted
    in a ``--window``-second integration). Errors per axis (roll, pitch, yaw), each
    relative to that axis's largest oscillation: after removing a quadratic trend (the
    ADS preparation of :func:`identify.loss.prepare_model_output`), and after a 0.1-Hz
    high-pass (FFT, whole record; no loss reads lower). Also the default line loss's
    model quantity: the step-harmonic amplitudes (:func:`identify.lines.precompute_lines`
    on each response), as max |difference| / max |amplitude| per axis.

``fit``
    ``identify fit`` as whole processes (cold compilation cache each), defaults otherwise:
    the first 80 s of ``--record`` (``--window 0:80``, the record-length the bundled records
    have) and the whole record. The ratio of wall times is the acceptance number (at most
    2 for a 10-minute record). Also the parameters and standard errors of both, and the
    truth from the record's header.

``simulate``
    ``identify simulate --duration D`` as whole processes (cold cache) for D in
    ``--sim-durations``, with the full integration (up to ``--full-max``) and with
    ``--nonlinear-window``.

Run from the repository root: ``python benchmarks/long_record.py --record FILE``; the
ten-minute record is made by ``tests/reference/make_independent_record.py --duration 600
--fs 100 --seed 11``. The results go to ``benchmarks/results/long_record.json``
(``--json FILE`` elsewhere).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import ROOT, default_result, machine, setup_jax, write_result
from _common import load_average as load

setup_jax()

import numpy as np  # noqa: E402

import flexjax as fj  # noqa: E402


def _detrended(x):
    t = np.linspace(-1.0, 1.0, x.shape[0])
    A = np.vstack([np.ones_like(t), t, t * t]).T
    return x - A @ np.linalg.lstsq(A, x, rcond=None)[0]


def _highpass(x, fs, fc=0.1):
    X = np.fft.rfft(_detrended(x), axis=0)
    X[np.fft.rfftfreq(x.shape[0], 1.0 / fs) < fc] = 0.0
    return np.fft.irfft(X, n=x.shape[0], axis=0)


def _errors(model, full, fs):
    out = {}
    for name, f in (("quadratic", _detrended), ("highpass_0.1Hz", lambda x: _highpass(x, fs))):
        d, r = f(model - full), f(full)
        out[name] = (np.abs(d).max(axis=0) / np.abs(r).max(axis=0)).tolist()
    return out


def _lines_error(model_urad, full_urad, fs, sc, theta_deg):
    from identify.lines import LineSettings, precompute_lines, step_rate_of

    rate = step_rate_of(sc)

    def amps(x):
        return np.asarray(precompute_lines(x, fs, rate, LineSettings()).amplitudes)

    a, b = amps(model_urad), amps(full_urad)
    return (np.abs(a - b).max(axis=0) / np.abs(b).max(axis=0)).tolist()


def _fmt(v) -> str:
    return "[" + ", ".join(f"{e:.1e}" for e in v) + "]"


def part_accuracy(args) -> list[dict]:
    from identify.spacecraft import load_model

    rows = []
    fs = 100.0
    for theta in args.thetas:
        for params in ("nominal", "table5"):
            sc = load_model(params, theta)
            th = math.radians(theta)
            t0 = time.perf_counter()
            full = np.asarray(fj.simulate(sc, th, duration_s=args.duration, fs_hz=fs).attitude)
            t_full = time.perf_counter() - t0
            lin = np.asarray(
                fj.linear_steady_response(sc, th, duration_s=args.duration, fs_hz=fs).attitude
            )
            comp = np.asarray(fj.compose_small_rotations(lin))
            t0 = time.perf_counter()
            ext = np.asarray(
                fj.extended_response(
                    sc, th, duration_s=args.duration, fs_hz=fs, window_s=args.window
                ).attitude
            )
            t_ext = time.perf_counter() - t0
            row = {
                "theta_deg": theta,
                "params": params,
                "duration_s": args.duration,
                "window_s": args.window,
                "full_s_with_compile": t_full,
                "extended_s_with_compile": t_ext,
            }
            for name, m in (("linear", lin), ("composed", comp), ("extended", ext)):
                row[name] = _errors(m, full, fs)
                row[name]["lines"] = _lines_error(m * 1e6, full * 1e6, fs, sc, theta)
            rows.append(row)
            ext_e, lin_e, comp_e = row["extended"], row["linear"], row["composed"]
            print(
                f"theta {theta:g} {params}: extended quadratic {_fmt(ext_e['quadratic'])}, "
                f"high-pass {_fmt(ext_e['highpass_0.1Hz'])}, lines {_fmt(ext_e['lines'])}; "
                f"linear quadratic {_fmt(lin_e['quadratic'])}, composed "
                f"{_fmt(comp_e['quadratic'])}  ({load()})",
                flush=True,
            )
    return rows


def _run(cmd, env, timeout):
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout, cwd=ROOT)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({p.returncode}):\n{p.stderr[-3000:]}")
    return wall, p


def _identify() -> list[str]:
    return [sys.executable, "-m", "identify.cli"]


def part_fit(args) -> list[dict]:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for label, extra in (("80 s (--window 0:80)", ["--window", "0:80"]), ("whole", [])):
            out = Path(tmp) / f"fit_{len(rows)}"
            env = dict(os.environ, FLEXJAX_CACHE_DIR=str(Path(tmp) / f"cache_{len(rows)}"))
            cmd = [*_identify(), "fit", "--theta", "0", "--record", str(args.record)]
            cmd += ["--out", str(out), "--no-plots", "--quiet", *extra]
            print(f"\n[fit {label}] {' '.join(cmd[2:])}  ({load()})", flush=True)
            wall, _ = _run(cmd, env, args.timeout)
            fit = json.loads((out / "fit.json").read_text())
            row = {
                "label": label,
                "process_s": wall,
                "sim_duration_s": fit["sim_duration_s"],
                "nonlinear_window_s": fit.get("nonlinear_window_s"),
                "final_loss": fit.get("final_loss"),
                "converged": fit.get("converged"),
                "adequate": fit.get("adequate"),
                "parameters": fit.get("parameters"),
                "standard_errors": fit.get("standard_errors"),
            }
            rows.append(row)
            print(
                f"  {wall:.1f} s, simulated {row['sim_duration_s']:g} s (window "
                f"{row['nonlinear_window_s']}), converged {row['converged']}, adequate "
                f"{row['adequate']}",
                flush=True,
            )
    rows.append({"ratio_whole_over_80s": rows[1]["process_s"] / rows[0]["process_s"]})
    print(f"ratio whole / 80 s: {rows[-1]['ratio_whole_over_80s']:.2f} (target <= 2)")
    return rows


def part_simulate(args) -> list[dict]:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for d in args.sim_durations:
            for window in (0.0, args.window):
                if (window and d <= window) or (not window and d > args.full_max):
                    continue
                env = dict(os.environ, FLEXJAX_CACHE_DIR=str(Path(tmp) / f"c{len(rows)}"))
                cmd = [*_identify(), "simulate", "--theta", "0", "--duration", f"{d:g}"]
                cmd += ["--out", str(Path(tmp) / f"s{len(rows)}.npz")]
                cmd += ["--nonlinear-window", f"{window:g}"]
                wall, _ = _run(cmd, env, args.timeout)
                rows.append({"duration_s": d, "nonlinear_window_s": window, "process_s": wall})
                print(f"simulate {d:g} s, window {window:g}: {wall:.1f} s ({load()})", flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--parts", default="accuracy,fit,simulate")
    ap.add_argument("--record", type=Path, help="the long record of the fit part")
    ap.add_argument("--duration", type=float, default=600.0, help="accuracy: length [s]")
    ap.add_argument("--window", type=float, default=90.0, help="the nonlinear window [s]")
    ap.add_argument("--thetas", type=lambda s: [float(x) for x in s.split(",")], default=[0.0])
    ap.add_argument(
        "--sim-durations",
        type=lambda s: [float(x) for x in s.split(",")],
        default=[80.0, 600.0, 3600.0],
    )
    ap.add_argument(
        "--full-max",
        type=float,
        default=math.inf,
        help="simulate: longest duration also integrated whole [s] (default all)",
    )
    ap.add_argument("--timeout", type=float, default=7200.0, help="per process [s]")
    ap.add_argument("--json", type=Path, default=default_result(__file__))
    args = ap.parse_args(argv)
    parts = args.parts.split(",")
    res = {"machine": machine(), "started": time.strftime("%Y-%m-%d %H:%M:%S %Z")}
    print(res["machine"], load(), flush=True)
    if "accuracy" in parts:
        res["accuracy"] = part_accuracy(args)
    if "simulate" in parts:
        res["simulate"] = part_simulate(args)
    if "fit" in parts:
        if args.record is None:
            ap.error("the fit part needs --record")
        res["fit"] = part_fit(args)
    write_result(res, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
