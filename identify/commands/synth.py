"""``identify synth``: a synthetic steady-state ADS record with white measurement noise."""

from __future__ import annotations

import sys

from identify.commands import _args


def register(subparsers) -> None:
    p = _args.command(
        subparsers,
        "synth",
        help="synthetic steady-state record (simulation + ADS model + noise)",
        description="Simulate on the periodic steady state of the stepping, pass the attitude "
        "through the ADS sensor model when --sensor raw-ads, add white noise, write a record.",
    )
    _args.add_simulation_arguments(
        p,
        "kvaerno5",
        "integrator (default kvaerno5, diffrax's Kvaerno5: records are made by another "
        "implementation of the same method than the fit's kvaerno5chord, so that a fit does "
        "not share the errors of the solver that made its record)",
        out_default=None,
    )
    p.add_argument(
        "--noise-urad",
        type=_args.noise_urad,
        default=0.02,
        metavar="X",
        help="white noise RMS [microrad], 0 to 1e6 (default 0.02)",
    )
    p.add_argument(
        "--sensor",
        choices=("corrected", "raw-ads"),
        default="corrected",
        help="corrected (ADS inverse applied, as the paper's flight data) or raw-ads",
    )
    p.add_argument(
        "--seed", type=_args.count, default=0, metavar="N", help="noise seed (default 0)"
    )
    p.set_defaults(func=run)


def run(args) -> int:
    from identify.synthesis import synthesize

    settings = _args.simulation_settings(args)
    print(
        f"synthesizing {args.duration:g} s at theta = {args.theta:g} deg ({args.params}, "
        f"{args.sensor}, noise {args.noise_urad:g} microrad, seed {args.seed}, {args.solver}) ...",
        file=sys.stderr,
    )
    sc = _args.model_from_args(args, args.theta)
    rec, wall = synthesize(
        sc, args.theta, noise_urad=args.noise_urad, sensor=args.sensor, seed=args.seed, **settings
    )
    path, *plots = _args.write_record_and_plot(args, rec)
    print(
        f"wrote {path} ({rec.n_samples} samples at {rec.fs_hz:g} Hz, {wall:.1f} s)", file=sys.stderr
    )
    for f in plots:
        print(f"wrote {f}", file=sys.stderr)
    return 0
