"""``identify frequencies``: system natural frequencies (Tadikonda Table 4)."""

from __future__ import annotations

import json
import math

import numpy as np

from identify._errors import UserError
from identify.spacecraft import add_model_arguments, check_physical, load_model


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "frequencies",
        help="system natural frequencies with the array locked (Table 4) or on its motor",
        description="Linearise Eq. (13) at rest at the given array angle and solve the "
        "eigenproblem; the six rigid-body modes are removed (zero total momentum).",
    )
    p.add_argument("--theta", type=float, required=True, metavar="DEG", help="array angle [deg]")
    add_model_arguments(p)
    p.add_argument(
        "--joint",
        choices=("locked", "motor"),
        default="locked",
        help="array joint locked (Table 4, default) or held by the stepper motor's PD stiffness",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument(
        "--bode",
        metavar="FILE.png",
        help="also write a Bode plot of the transfer functions from the commanded array angle "
        "to roll, pitch and yaw (linearised, 0.05-10 Hz), step harmonics and system modes "
        "(joint on its motor) marked",
    )
    p.set_defaults(func=run)


def compute(args):
    import flexjax as fj

    sc = load_model(args, args.theta)
    theta = [math.radians(args.theta)] * sc.n_joints
    check_physical(sc, theta)
    modes = fj.system_modes(sc, np.asarray(theta, dtype=float), locked=args.joint == "locked")
    comp = {
        f"{a.name}.{m}": float(a.frequency_hz[j])
        for a in sc.appendages
        for j, m in enumerate(a.mode_names)
    }
    return sc, modes, comp


def write_bode(sc, theta_deg: float, out_png, params: str = ""):
    """The Bode plot of ``--bode``: ``flexjax.frequency_response`` on a log grid with the
    system modes (joint on its motor) and the step harmonics inserted."""
    import flexjax as fj
    from flexjax._linear_response import frequency_response
    from identify.plot_bode import bode_frequencies, plot_bode

    theta = np.asarray([math.radians(theta_deg)] * sc.n_joints, dtype=float)
    modes = fj.system_modes(sc, theta, locked=False)
    fm = [float(x) for x in np.asarray(modes.frequencies_hz)]
    period = float(sc.articulated[0].motor.period)
    step_hz = 1.0 / period
    f = bode_frequencies((0.05, 10.0), extra=fm + [k * step_hz for k in range(1, 17)])
    H = np.asarray(frequency_response(sc, theta, f))
    title = f"{sc.name}: theta = {theta_deg:g} deg{', ' + params if params else ''}"
    return plot_bode(
        f,
        H,
        out_png,
        step_hz=step_hz,
        modes=list(zip(fm, modes.dominant, strict=True)),
        title=title,
        f_range=(0.05, 10.0),
    )


def run(args) -> int:
    sc, modes, comp = compute(args)
    f = np.asarray(modes.frequencies_hz)
    bode = None
    if args.bode:
        if sc.n_joints == 0:
            raise UserError("--bode needs an articulated appendage (a motor to step)")
        bode = str(write_bode(sc, args.theta, args.bode, args.params))
    if args.json:
        out = {
            "theta_deg": args.theta,
            "params": args.params,
            "joint": args.joint,
            "modes": {a.name: a.n_modes for a in sc.appendages},
            "system_frequencies_hz": [float(x) for x in f],
            "dominant_component_mode": list(modes.dominant),
            "component_frequencies_hz": comp,
        }
        if bode is not None:
            out["bode"] = bode
        print(json.dumps(out, indent=2))
        return 0
    print(f"# system frequencies at theta = {args.theta:g} deg, joint {args.joint}, {args.params}")
    print(f"{'mode':>4}  {'system Hz':>10}  {'dominant component mode':<24}  {'component Hz':>12}")
    for k, (fk, d) in enumerate(zip(f, modes.dominant, strict=True), 1):
        print(f"{k:>4}  {fk:10.5f}  {d:<24}  {comp.get(d, float('nan')):12.5f}")
    if bode is not None:
        print(f"# Bode plot written to {bode}")
    return 0
