"""``identify synth``: a synthetic steady-state ADS record with white measurement noise."""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from identify._errors import UserError
from identify.spacecraft import add_model_arguments, check_physical, load_model


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "synth",
        help="synthetic steady-state record (simulation + ADS model + noise)",
        description="Simulate on the periodic steady state of the stepping, pass the attitude "
        "through the ADS sensor model when --sensor raw-ads, add white noise, write a record.",
    )
    p.add_argument("--theta", type=float, required=True, metavar="DEG", help="array angle [deg]")
    add_model_arguments(p)
    p.add_argument(
        "--duration", type=float, default=80.0, metavar="S", help="length [s] (default 80)"
    )
    p.add_argument(
        "--fs", type=float, default=100.0, metavar="HZ", help="sample rate [Hz] (default 100)"
    )
    p.add_argument(
        "--noise-urad",
        type=float,
        default=0.02,
        metavar="X",
        help="white noise RMS [microrad] (default 0.02)",
    )
    p.add_argument(
        "--sensor",
        choices=("corrected", "raw-ads"),
        default="corrected",
        help="corrected (ADS inverse applied, as the paper's flight data) or raw-ads",
    )
    p.add_argument("--seed", type=int, default=0, metavar="N", help="noise seed (default 0)")
    p.add_argument(
        "--phase",
        type=float,
        default=0.0,
        metavar="S",
        help="time of the first motor step after the record start [s] (default 0)",
    )
    p.add_argument(
        "--out", required=True, metavar="FILE.csv", help="record to write (.csv or .npz)"
    )
    p.add_argument("--plot", metavar="FILE.png", help="also plot the time histories")
    p.set_defaults(func=run, solver="kvaerno5", rtol=1e-7, atol=1e-13, start="steady")


def synthesize(args: argparse.Namespace):
    """The record for the parsed arguments (used by the CLI and the bundled-data script)."""
    from flexjax.sensors import ADSModel, add_white_noise
    from identify.commands.simulate import simulate_record
    from identify.loss import prepare_model_output
    from identify.records import Record

    if args.noise_urad < 0:
        raise UserError(f"--noise-urad {args.noise_urad}: expected a non-negative RMS [microrad]")
    sc = load_model(args, args.theta)
    check_physical(sc, [math.radians(args.theta)] * sc.n_joints)
    rec, sim, wall = simulate_record(args, sc, args.theta)
    att = np.asarray(prepare_model_output(rec.attitude_urad, args.sensor, args.fs, ADSModel()))
    if args.noise_urad > 0:
        att = np.asarray(add_white_noise(np.random.default_rng(args.seed), att, args.noise_urad))
    meta = dict(rec.meta)
    meta.update(
        source="identify synth", noise_urad=repr(float(args.noise_urad)), seed=str(args.seed)
    )
    if args.sensor == "raw-ads":
        meta["ads"] = "2nd-order Butterworth high-pass, 2 Hz (flexjax.sensors.ADSModel)"
    return Record(
        t_s=rec.t_s,
        attitude_urad=att,
        fs_hz=rec.fs_hz,
        theta_deg=args.theta,
        sensor=args.sensor,
        meta=meta,
    ), wall


def run(args) -> int:
    from identify.records import write_record

    print(
        f"synthesizing {args.duration:g} s at theta = {args.theta:g} deg ({args.params}, "
        f"{args.sensor}, noise {args.noise_urad:g} microrad, seed {args.seed}) ...",
        file=sys.stderr,
    )
    rec, wall = synthesize(args)
    path = write_record(args.out, rec)
    print(
        f"wrote {path} ({rec.n_samples} samples at {rec.fs_hz:g} Hz, {wall:.1f} s)", file=sys.stderr
    )
    if args.plot:
        from identify.plots import plot_time

        plot_time([(path.name, rec)], args.plot)
    return 0
