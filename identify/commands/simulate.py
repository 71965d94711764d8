"""``identify simulate``: the attitude response to solar-array stepping, as a record."""

from __future__ import annotations

import sys

from identify._errors import UserError
from identify.commands._args import (
    add_model_arguments,
    finite,
    memory_gb,
    model_from_args,
    non_negative,
    positive,
)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "simulate",
        help="simulate the attitude response to array stepping and write a record",
        description="Integrate Eq. (13) of Tadikonda (1997) with the stepper motor of Eq. (14) "
        "and write roll, pitch, yaw [microrad] in the project's record format.",
    )
    p.add_argument("--theta", type=finite, required=True, metavar="DEG", help="array angle [deg]")
    p.add_argument(
        "--duration",
        type=positive,
        default=80.0,
        metavar="S",
        help="record length [s] (default 80)",
    )
    p.add_argument(
        "--fs", type=positive, default=100.0, metavar="HZ", help="sample rate [Hz] (default 100)"
    )
    p.add_argument(
        "--start",
        choices=("steady", "rest"),
        default="steady",
        help="initial state: the periodic steady state of the stepping (default) or rest",
    )
    p.add_argument(
        "--phase",
        type=non_negative,
        default=0.0,
        metavar="S",
        help="time of the first step after t = 0 [s]",
    )
    add_model_arguments(p)
    p.add_argument(
        "--solver",
        default="kvaerno5chord",
        help="kvaerno5chord (default, implicit: Kvaerno's 5(4) ESDIRK keeping its Jacobian "
        "between steps, differentiated in forward mode), kvaerno5 (diffrax.Kvaerno5, the same "
        "tableau with a Jacobian and LU every step, 7-10x slower), kvaerno3/4, tsit5, dopri5, "
        "dopri8",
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
    p.add_argument(
        "--out", default="simulation.csv", metavar="FILE.csv", help="record to write (.csv or .npz)"
    )
    p.add_argument("--plot", metavar="FILE.png", help="also plot the time histories")
    p.set_defaults(func=run)


def solver_config(args):
    """The ``--solver``/``--rtol``/``--atol`` of a command as a ``flexjax.SolverConfig``."""
    import flexjax as fj

    try:
        return fj.SolverConfig(solver=args.solver, rtol=args.rtol, atol=args.atol)
    except ValueError as e:
        raise UserError(f"--solver: {e}") from None


def run(args) -> int:
    from identify.records import check_writable, write_record
    from identify.synthesis import simulate_record

    check_writable(args.out)
    config = solver_config(args)
    sc = model_from_args(args, args.theta)
    print(
        f"simulating {args.duration:g} s at theta = {args.theta:g} deg ({args.params}, "
        f"{', '.join(f'{a.name} {a.n_modes} modes' for a in sc.appendages)}, {args.solver}, "
        f"start {args.start}) ...",
        file=sys.stderr,
    )
    rec, sim, wall = simulate_record(
        sc,
        args.theta,
        duration_s=args.duration,
        fs_hz=args.fs,
        start=args.start,
        phase_s=args.phase,
        config=config,
        params_label=args.params,
        max_memory_gb=args.max_memory_gb,
    )
    path = write_record(args.out, rec)
    att = rec.attitude_urad
    pp = att.max(axis=0) - att.min(axis=0)
    print(
        f"wrote {path} ({rec.n_samples} samples at {args.fs:g} Hz, {int(sim.num_steps)} solver "
        f"steps, {wall:.2f} s); peak-to-peak roll/pitch/yaw {pp[0]:.3f} / {pp[1]:.3f} / "
        f"{pp[2]:.3f} microrad",
        file=sys.stderr,
    )
    if args.plot:
        from identify.plots import plot_time

        plot_time([(path.name, rec)], args.plot)
        print(f"wrote {args.plot}", file=sys.stderr)
    return 0
