"""``identify psd FILE...``: power spectral densities of attitude records."""

from __future__ import annotations

import json
import sys

import numpy as np

from identify._errors import UserError
from identify.commands._args import in_range, positive, positive_count

HELP = "PSDs of attitude records (per axis, with the peaks at the step harmonics)"


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "psd",
        help=HELP,
        description="Power spectral densities [microrad^2/Hz] of roll, pitch and yaw, after "
        "drift removal, by Welch's method with a Hann window; reports the peak PSD near the "
        "step rate and its harmonics.",
    )
    p.add_argument("files", nargs="+", metavar="FILE", help="records (.csv or .npz)")
    p.add_argument("--plot", metavar="FILE.png", help="also write a PSD figure")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--window", metavar="START:END", help="use only START <= t < END [s]")
    p.add_argument(
        "--nperseg",
        type=positive_count,
        metavar="N",
        help="Welch segment length [samples] (default: 20.48 s of samples)",
    )
    p.add_argument(
        "--band", default="0.3:3.0", metavar="LO:HI", help="band reported [Hz] (default 0.3:3.0)"
    )
    p.add_argument(
        "--step-hz",
        type=positive,
        default=None,
        metavar="F",
        help="step rate [Hz] (default: the model's, one step every 1.69 s: 0.5917 Hz)",
    )
    p.add_argument(
        "--harmonics",
        type=in_range(1, 1000, kind=int),
        default=3,
        metavar="K",
        help="harmonics reported (default 3)",
    )
    p.set_defaults(func=run)


def _parse_band(text: str) -> tuple[float, float]:
    msg = f"--band {text!r}: expected LO:HI in Hz with 0 <= LO < HI, e.g. 0.3:3.0"
    parts = text.split(":")
    if len(parts) != 2:
        raise UserError(msg)
    try:
        lo, hi = float(parts[0]), float(parts[1])
    except ValueError:
        raise UserError(msg) from None
    if not 0 <= lo < hi < float("inf"):
        raise UserError(msg)
    return lo, hi


def load_records(files, window_text, min_samples=2):
    """Read records, apply an optional ``START:END`` window and refuse records too short
    to resolve the step harmonics: ``[(label, Record)]``."""
    from identify.records import (
        parse_window,
        read_record,
        require_physical,
        require_step_resolution,
        window,
    )

    win = parse_window(window_text) if window_text else None
    out = []
    for path in files:
        rec = read_record(path, min_samples=min_samples)
        if win is not None:
            rec = window(rec, *win)
        out.append((rec.label, require_physical(require_step_resolution(rec), nyquist=False)))
    return out


def psd_summary(rec, *, nperseg, band, step_hz, n_harmonics):
    """JSON-ready dict: band frequencies, PSDs per axis and the peaks at the step harmonics."""
    from identify.loss import attitude_psd
    from identify.plots import AXES

    f, psd = attitude_psd(rec.attitude_urad, rec.fs_hz, nperseg=nperseg)
    df = f[1] - f[0]
    sel = (f >= band[0] - 1e-12) & (f <= band[1] + 1e-12)
    axes = {}
    for i, name in enumerate(AXES):
        peaks = []
        for k in range(1, n_harmonics + 1):
            fk = k * step_hz
            if fk > f[-1]:
                break
            near = np.flatnonzero(np.abs(f - fk) <= 1.5 * df)
            j = near[np.argmax(psd[near, i])]
            peaks.append(
                {"harmonic": k, "f_hz": fk, "f_peak_hz": float(f[j]), "psd": float(psd[j, i])}
            )
        axes[name] = {"psd_urad2_per_hz": psd[sel, i].tolist(), "harmonics": peaks}
    return {
        "path": str(rec.path) if rec.path is not None else None,
        "theta_deg": rec.theta_deg,
        "sensor": rec.sensor,
        "fs_hz": rec.fs_hz,
        "n_samples": rec.n_samples,
        "t_start_s": float(rec.t_s[0]),
        "nperseg": int(nperseg),
        "resolution_hz": float(df),
        "band_hz": list(band),
        "f_hz": f[sel].tolist(),
        "axes": axes,
    }


def model_step_hz() -> float:
    """The step rate [Hz] of the default spacecraft's motor (1/1.69 s for GOES-8)."""
    from identify.lines import step_rate_of
    from identify.spacecraft import load_default_spacecraft

    return float(step_rate_of(load_default_spacecraft()))


def run(args) -> int:
    from identify.plots import default_nperseg, plot_psd

    band = _parse_band(args.band)
    step_hz = model_step_hz() if args.step_hz is None else float(args.step_hz)
    if not step_hz > 0:
        raise UserError(f"--step-hz must be > 0, got {args.step_hz}")
    if args.nperseg is not None and args.nperseg < 8:
        raise UserError(f"--nperseg must be at least 8 samples, got {args.nperseg}")
    if args.plot:
        from identify.plots import check_image_path

        check_image_path(args.plot)
    records = load_records(args.files, args.window, min_samples=args.nperseg or 8)
    results = []
    for label, rec in records:
        nps = args.nperseg or default_nperseg(rec.fs_hz, rec.longest_run)
        if nps > rec.n_samples:
            raise UserError(f"{label}: --nperseg {nps} exceeds the {rec.n_samples} samples")
        results.append(
            psd_summary(rec, nperseg=nps, band=band, step_hz=step_hz, n_harmonics=args.harmonics)
        )
    plot_path = None
    if args.plot:
        plot_path = str(plot_psd(records, args.plot, step_hz=step_hz, nperseg=args.nperseg))
    if args.json:
        out = {"command": "psd", "step_hz": step_hz, "plot": plot_path, "files": results}
        json.dump(out, sys.stdout, allow_nan=False)
        sys.stdout.write("\n")
        return 0
    for r in results:
        print(
            f"{r['path']}: {r['n_samples']} samples at {r['fs_hz']:g} Hz, sensor {r['sensor']}, "
            f"theta {r['theta_deg']:g} deg, resolution {r['resolution_hz']:.4f} Hz"
        )
        for name, ax in r["axes"].items():
            peaks = ", ".join(f"{p['f_hz']:.4f} Hz: {p['psd']:.3g}" for p in ax["harmonics"])
            print(f"  {name:5s} peak PSD [urad^2/Hz] at step harmonics: {peaks}")
    if plot_path:
        print(f"wrote {plot_path}")
    return 0
