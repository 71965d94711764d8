"""``identify frequencies``: system natural frequencies (Tadikonda Table 4)."""

from __future__ import annotations

import json
import math

import numpy as np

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
    p.set_defaults(func=run)


def compute(args):
    import flexjax as fj

    sc = load_model(args, args.theta)
    theta = [math.radians(args.theta)] * sc.n_joints
    check_physical(sc, theta)
    modes = fj.system_modes(sc, np.asarray(theta, dtype=float), locked=args.joint == "locked")
    comp = {f"{a.name}.{m}": float(a.frequency_hz[j]) for a in sc.appendages for j, m in enumerate(a.mode_names)}
    return sc, modes, comp


def run(args) -> int:
    sc, modes, comp = compute(args)
    f = np.asarray(modes.frequencies_hz)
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
        print(json.dumps(out, indent=2))
        return 0
    print(f"# system frequencies at theta = {args.theta:g} deg, joint {args.joint}, {args.params}")
    print(f"{'mode':>4}  {'system Hz':>10}  {'dominant component mode':<24}  {'component Hz':>12}")
    for k, (fk, d) in enumerate(zip(f, modes.dominant), 1):
        print(f"{k:>4}  {fk:10.5f}  {d:<24}  {comp.get(d, float('nan')):12.5f}")
    return 0
