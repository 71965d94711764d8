"""``identify frequencies``: system natural frequencies (Tadikonda Table 4)."""

from __future__ import annotations

import json
import math

import numpy as np

from identify._errors import UserError
from identify.commands import _args
from identify.commands._args import add_model_arguments, model_from_args


def register(subparsers) -> None:
    p = _args.command(
        subparsers,
        "frequencies",
        help="system natural frequencies with the array locked (Table 4) or on its motor",
        description="Linearise Eq. (13) at rest at the given array angle and solve the "
        "eigenproblem; the six rigid-body modes are removed (zero total momentum).",
    )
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


def run(args) -> int:
    import flexjax as fj
    from identify.spacecraft import component_frequencies

    sc = model_from_args(args, args.theta)
    theta = np.asarray([math.radians(args.theta)] * sc.n_joints, dtype=float)
    modes = fj.system_modes(sc, theta, locked=args.joint == "locked")
    comp = component_frequencies(sc)
    f = np.asarray(modes.frequencies_hz)
    bode = None
    if args.bode:
        if sc.n_joints == 0:
            raise UserError("--bode needs an articulated appendage (a motor to step)")
        from identify.plot_bode import write_bode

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
        print(f"wrote {bode}")
    return 0
