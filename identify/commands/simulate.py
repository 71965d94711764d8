"""``identify simulate``: the attitude response to solar-array stepping, as a record."""

from __future__ import annotations

import math
import sys
import time

import numpy as np

from identify._errors import UserError
from identify.spacecraft import add_model_arguments, check_physical, load_model


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "simulate",
        help="simulate the attitude response to array stepping and write a record",
        description="Integrate Eq. (13) of Tadikonda (1997) with the stepper motor of Eq. (14) "
        "and write roll, pitch, yaw [microrad] in the project's record format.",
    )
    p.add_argument("--theta", type=float, required=True, metavar="DEG", help="array angle [deg]")
    p.add_argument(
        "--duration", type=float, default=80.0, metavar="S", help="record length [s] (default 80)"
    )
    p.add_argument(
        "--fs", type=float, default=100.0, metavar="HZ", help="sample rate [Hz] (default 100)"
    )
    p.add_argument(
        "--start",
        choices=("steady", "rest"),
        default="steady",
        help="initial state: the periodic steady state of the stepping (default) or rest",
    )
    p.add_argument(
        "--phase",
        type=float,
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
    p.add_argument("--rtol", type=float, default=1e-7, help="relative tolerance (default 1e-7)")
    p.add_argument("--atol", type=float, default=1e-13, help="absolute tolerance (default 1e-13)")
    p.add_argument(
        "--out", default="simulation.csv", metavar="FILE.csv", help="record to write (.csv or .npz)"
    )
    p.add_argument("--plot", metavar="FILE.png", help="also plot the time histories")
    p.set_defaults(func=run)


def simulate_record(args, sc, theta_deg: float):
    import flexjax as fj
    from identify.records import Record

    try:
        config = fj.SolverConfig(solver=args.solver, rtol=args.rtol, atol=args.atol)
    except ValueError as e:
        raise UserError(f"--solver: {e}") from None
    t0 = time.perf_counter()
    try:
        sim = fj.simulate(
            sc,
            [math.radians(theta_deg)] * sc.n_joints,  # every joint starts at --theta
            duration_s=args.duration,
            fs_hz=args.fs,
            start=args.start,
            phase_s=args.phase,
            config=config,
        )
    except (ValueError, fj.SimulationError) as e:
        raise UserError(str(e)) from None
    att = np.asarray(sim.attitude_urad)
    wall = time.perf_counter() - t0
    meta = {
        "source": "identify simulate",
        "params": args.params,
        "start": args.start,
        "phase_s": repr(float(args.phase)),
        "solver": config.solver,
        "rtol": repr(config.rtol),
        "atol": repr(config.atol),
        "modes": ",".join(f"{a.name}={a.n_modes}" for a in sc.appendages),
        "num_steps": str(int(sim.num_steps)),
    }
    rec = Record(
        t_s=np.asarray(sim.t),
        attitude_urad=att,
        fs_hz=args.fs,
        theta_deg=theta_deg,
        sensor="corrected",
        meta=meta,
    )
    return rec, sim, wall


def run(args) -> int:
    from identify.records import write_record

    if not args.duration > 0 or not args.fs > 0:
        raise UserError("--duration and --fs must be positive")
    sc = load_model(args, args.theta)
    check_physical(sc, [math.radians(args.theta)] * sc.n_joints)
    print(
        f"simulating {args.duration:g} s at theta = {args.theta:g} deg ({args.params}, "
        f"{', '.join(f'{a.name} {a.n_modes} modes' for a in sc.appendages)}, {args.solver}, "
        f"start {args.start}) ...",
        file=sys.stderr,
    )
    rec, sim, wall = simulate_record(args, sc, args.theta)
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
