"""``identify synth``: a synthetic steady-state ADS record with white measurement noise."""

from __future__ import annotations

import sys

from identify.commands._args import (
    add_model_arguments,
    count,
    finite,
    memory_gb,
    model_from_args,
    non_negative,
    positive,
)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "synth",
        help="synthetic steady-state record (simulation + ADS model + noise)",
        description="Simulate on the periodic steady state of the stepping, pass the attitude "
        "through the ADS sensor model when --sensor raw-ads, add white noise, write a record.",
    )
    p.add_argument("--theta", type=finite, required=True, metavar="DEG", help="array angle [deg]")
    add_model_arguments(p)
    p.add_argument(
        "--duration", type=positive, default=80.0, metavar="S", help="length [s] (default 80)"
    )
    p.add_argument(
        "--fs", type=positive, default=100.0, metavar="HZ", help="sample rate [Hz] (default 100)"
    )
    p.add_argument(
        "--noise-urad",
        type=non_negative,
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
    p.add_argument("--seed", type=count, default=0, metavar="N", help="noise seed (default 0)")
    p.add_argument(
        "--phase",
        type=non_negative,
        default=0.0,
        metavar="S",
        help="time of the first motor step after the record start [s] (default 0)",
    )
    p.add_argument(
        "--out", required=True, metavar="FILE.csv", help="record to write (.csv or .npz)"
    )
    p.add_argument("--plot", metavar="FILE.png", help="also plot the time histories")
    p.add_argument(
        "--solver",
        default="kvaerno5",
        help="integrator (default kvaerno5, diffrax's Kvaerno5: records are made by another "
        "implementation of the same method than the fit's kvaerno5chord, so that a fit does "
        "not share the errors of the solver that made its record)",
    )
    p.add_argument("--rtol", type=positive, default=1e-7, help="relative tolerance (default 1e-7)")
    p.add_argument(
        "--atol", type=positive, default=1e-13, help="absolute tolerance (default 1e-13)"
    )
    p.add_argument(
        "--max-memory-gb",
        type=memory_gb,
        metavar="GB",
        help="memory the run may use (default: 80 %% of the memory available)",
    )
    p.set_defaults(func=run)


def run(args) -> int:
    from identify.commands.simulate import solver_config
    from identify.records import check_writable, write_record
    from identify.synthesis import synthesize

    check_writable(args.out)
    config = solver_config(args)
    print(
        f"synthesizing {args.duration:g} s at theta = {args.theta:g} deg ({args.params}, "
        f"{args.sensor}, noise {args.noise_urad:g} microrad, seed {args.seed}, {config.solver}) ...",
        file=sys.stderr,
    )
    sc = model_from_args(args, args.theta)
    rec, wall = synthesize(
        sc,
        args.theta,
        duration_s=args.duration,
        fs_hz=args.fs,
        noise_urad=args.noise_urad,
        sensor=args.sensor,
        seed=args.seed,
        phase_s=args.phase,
        config=config,
        params_label=args.params,
        max_memory_gb=args.max_memory_gb,
    )
    path = write_record(args.out, rec)
    print(
        f"wrote {path} ({rec.n_samples} samples at {rec.fs_hz:g} Hz, {wall:.1f} s)", file=sys.stderr
    )
    if args.plot:
        from identify.plots import plot_time

        plot_time([(path.name, rec)], args.plot)
    return 0
