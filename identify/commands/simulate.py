"""``identify simulate``: the attitude response to solar-array stepping, as a record."""

from __future__ import annotations

import sys

from identify.commands import _args


def register(subparsers) -> None:
    p = _args.command(
        subparsers,
        "simulate",
        help="simulate the attitude response to array stepping and write a record",
        description="Integrate Eq. (13) of Tadikonda (1997) with the stepper motor of Eq. (14) "
        "and write roll, pitch, yaw [microrad] in the project's record format.",
    )
    p.add_argument(
        "--start",
        choices=("steady", "rest"),
        default="steady",
        help="initial state: the periodic steady state of the stepping (default) or rest",
    )
    _args.add_simulation_arguments(
        p,
        "kvaerno5chord",
        "kvaerno5chord (default, implicit: Kvaerno's 5(4) ESDIRK keeping its Jacobian "
        "between steps, differentiated in forward mode), kvaerno5 (diffrax.Kvaerno5, the same "
        "tableau with a Jacobian and LU every step, several times slower), kvaerno3/4, tsit5, "
        "dopri5, dopri8",
        out_default="simulation.csv",
    )
    p.set_defaults(func=run)


def run(args) -> int:
    from identify.resources import solver_steps
    from identify.synthesis import simulate_record

    settings = _args.simulation_settings(args)
    sc = _args.model_from_args(args, args.theta)
    integrated = min(args.duration, args.nonlinear_window or args.duration)
    print(
        f"simulating {args.duration:g} s at theta = {args.theta:g} deg ({args.params}, "
        f"{', '.join(f'{a.name} {a.n_modes} modes' for a in sc.appendages)}, {args.solver}, "
        f"start {args.start}; about {solver_steps(sc, integrated, args.rtol):.2g} solver "
        "steps) ...",
        file=sys.stderr,
    )
    rec, sim, wall = simulate_record(sc, args.theta, start=args.start, **settings)
    path, *plots = _args.write_record_and_plot(args, rec)
    att = rec.attitude_urad
    pp = att.max(axis=0) - att.min(axis=0)
    print(
        f"wrote {path} ({rec.n_samples} samples at {args.fs:g} Hz, {int(sim.num_steps)} solver "
        f"steps, {wall:.2f} s); peak-to-peak roll/pitch/yaw {pp[0]:.3f} / {pp[1]:.3f} / "
        f"{pp[2]:.3f} microrad",
        file=sys.stderr,
    )
    for f in plots:
        print(f"wrote {f}", file=sys.stderr)
    return 0
