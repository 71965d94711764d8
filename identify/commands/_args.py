"""Argument types shared by the commands: every number is checked for finiteness and
range by the parser, so that a bad value is refused with the flag named, before any work."""

from __future__ import annotations

import argparse
import math

MAX_MAGNITUDE = 1e9
"""The largest magnitude any numeric flag accepts, in its unit (seconds, hertz, degrees,
microradians, ...): no flag means anything beyond it, and products of two flags (a
duration times a rate) stay far from float64 overflow. Flags with a meaning of their own
have tighter ranges (:func:`in_range`)."""

MAX_COUNT = 2**32 - 1
"""The largest integer a count flag accepts (a seed is a 32-bit unsigned integer)."""


def _number(text: str, kind, cap: bool = True):
    try:
        x = kind(text)
    except (ValueError, OverflowError):
        raise argparse.ArgumentTypeError(
            f"expected {'an integer' if kind is int else 'a number'}, got {text!r}"
        ) from None
    if kind is float and not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    if cap and kind is float and abs(x) > MAX_MAGNITUDE:
        raise argparse.ArgumentTypeError(
            f"expected a number of magnitude at most {MAX_MAGNITUDE:g}, got {text!r}"
        )
    if kind is int and abs(x) > MAX_COUNT:
        raise argparse.ArgumentTypeError(f"expected an integer up to {MAX_COUNT}, got {text!r}")
    return x


def in_range(lo: float, hi: float, *, unit: str = "", lo_open: bool = False, kind=float):
    """An argument type: a number in ``[lo, hi]`` (``(lo, hi]`` with `lo_open`), `unit`
    named in the message."""

    def parse(text: str):
        x = _number(text, kind, cap=False)
        if not ((lo < x) if lo_open else (lo <= x)) or not x <= hi:
            u = f" {unit}" if unit else ""
            raise argparse.ArgumentTypeError(
                f"expected a number in {'(' if lo_open else '['}{lo:g}, {hi:g}]{u}, got {text!r}"
            )
        return x

    parse.__name__ = f"number in [{lo:g}, {hi:g}]"
    return parse


angle_deg = in_range(-360.0, 360.0, unit="deg")
"""An array angle [deg], one turn either way."""
duration_s = in_range(0.0, 1e6, unit="s", lo_open=True)
"""A record or simulation length [s], up to 1e6 s (11.6 days)."""
rate_hz = in_range(0.0, MAX_MAGNITUDE, unit="Hz", lo_open=True)
"""A sample rate [Hz] (what memory allows is the memory guard's to say)."""
noise_urad = in_range(0.0, 1e6, unit="microrad")
"""A white-noise RMS [microrad], up to 1 rad."""
relative_tolerance = in_range(1e-14, 1e-2)
"""An integrator's relative tolerance, between float64 resolution and 1 %."""
absolute_tolerance = in_range(1e-20, 1.0)
"""An integrator's absolute tolerance [state units]."""


def finite(text: str) -> float:
    """Any finite number."""
    return _number(text, float)


def positive(text: str) -> float:
    """A finite number > 0."""
    x = _number(text, float)
    if not x > 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return x


def non_negative(text: str) -> float:
    """A finite number >= 0."""
    x = _number(text, float)
    if not x >= 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}")
    return x


def fraction(text: str) -> float:
    """A finite number in [0, 1)."""
    x = _number(text, float)
    if not 0 <= x < 1:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1), got {text!r}")
    return x


def count(text: str) -> int:
    """An integer >= 0."""
    x = _number(text, int)
    if x < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}")
    return x


def positive_count(text: str) -> int:
    """An integer >= 1."""
    x = _number(text, int)
    if x < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return x


def memory_gb(text: str) -> float:
    """A memory limit [GB] > 0."""
    return positive(text)


FLAGS: dict[str, str] = {
    # identify.fit.FitOptions, Stopping, WarmStart, GlobalSearch, OptaxSettings
    "theta_deg": "--theta",
    "free": "--free",
    "method": "--method",
    "model": "--model",
    "loss": "--loss",
    "prior_width": "--prior-width",
    "sim_duration_s": "--sim-duration",
    "nonlinear_window_s": "--nonlinear-window",
    "max_iter": "--max-iter",
    "ftol": "--ftol",
    "gtol": "--gtol",
    "warm_max_iter": "--warm-max-iter",
    "global_search": "--global",
    "starts": "--starts",
    "seed": "--seed",
    "learning_rate": "--learning-rate",
    # identify.fit.RecordSource, fit_record, fit_in_folder
    "record": "--record",
    "window": "--window",
    "fs_model_hz": "--fs-model",
    "params": "--params",
    "start": "--start",
    "resume": "--resume",
    "out": "--out",
    "out_dir": "--out",
    # identify.synthesis, identify.spacecraft, identify.resources
    "duration_s": "--duration",
    "fs_hz": "--fs",
    "noise_urad": "--noise-urad",
    "damping_ratio": "--damping",
    "max_memory_gb": "--max-memory-gb",
    "max_steps": "--max-steps",
    # identify.sweep
    "param": "--param",
    "values": "--values",
    # identify.survey: run_survey, JointSpec
    "scheduler": "--scheduler",
    "workers": "--workers",
    "shared": "--joint-shared",
    "fourier": "--joint-fourier",
    "order": "--fourier-order",
}
"""The flag of each setting a library message names (`` `theta_deg` ``,
:func:`identify._errors.render_fields`): the command line shows its messages with these
(:func:`flag_text`)."""


def flag_text(text: str) -> str:
    """A library message or progress text with its settings named by their flags
    (:data:`FLAGS`): ``"... asks for `theta_deg` 45"`` -> ``"... asks for --theta 45"``."""
    from identify._errors import render_fields

    return render_fields(text, FLAGS)


def flag_progress(unit: str = "", *, enabled: bool = True):
    """A :class:`identify.TextProgress` whose lines name settings by their flags
    (:func:`flag_text`)."""
    from identify._progress import TextProgress

    class FlagProgress(TextProgress):
        def update(self, done: int, total: int, text: str = "") -> None:
            super().update(done, total, flag_text(text))

        def message(self, text: str) -> None:
            super().message(flag_text(text))

    return FlagProgress(unit, enabled=enabled)


# Options whose values may start with '-' (negative ranges, e.g. --values -3:0:50): argparse
# takes such a value for an option unless it is a plain negative number.
DASH_VALUES = ("--values", "--window", "--band")


def join_dash_values(argv: list[str]) -> list[str]:
    """``[..., "--values", "-3:0:50"]`` -> ``[..., "--values=-3:0:50"]`` for the options
    of :data:`DASH_VALUES`."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        a = argv[i]
        if (
            a in DASH_VALUES
            and i + 1 < len(argv)
            and argv[i + 1].startswith("-")
            and not argv[i + 1].startswith("--")
        ):
            out.append(f"{a}={argv[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def add_model_arguments(p: argparse.ArgumentParser) -> None:
    """``--params``, ``--array-modes``, ``--sail-modes``, ``--modes``, ``--damping``."""
    p.add_argument(
        "--params",
        default="nominal",
        metavar="nominal|table5|FILE",
        help="spacecraft data: 'nominal' (Tables 1-3 of Tadikonda 1997), 'table5' (the on-orbit "
        "values of Table 5 for the array angle given), or a spacecraft TOML file "
        "(schema of identify/data/goes8.toml)",
    )
    p.add_argument("--array-modes", type=int, metavar="N", help="array modes kept (1-5; default 5)")
    p.add_argument("--sail-modes", type=int, metavar="N", help="sail modes kept (0-5; default 2)")
    p.add_argument(
        "--modes",
        metavar="NAME=N,...",
        help="modes kept per appendage, by name (for spacecraft files with other appendages)",
    )
    p.add_argument(
        "--damping",
        type=fraction,
        metavar="ZETA",
        help="modal damping ratio of every mode, in [0, 1) (default 0.005)",
    )


def model_from_args(args, theta_deg: float):
    """The spacecraft of ``--params`` and the mode options (:func:`identify.spacecraft.load_model`)."""
    from identify._errors import UserError
    from identify.spacecraft import load_model

    counts: dict[str, int] = {}
    if getattr(args, "modes", None):
        for item in args.modes.split(","):
            name, _, n = item.partition("=")
            try:
                counts[name.strip()] = int(n)
            except ValueError:
                raise UserError(
                    f"--modes {args.modes!r}: expected NAME=N,... e.g. array=5,sail=2"
                ) from None
    for flag, name, lo, hi in (("array_modes", "array", 1, 5), ("sail_modes", "sail", 0, 5)):
        n = getattr(args, flag, None)
        if n is not None:
            if not lo <= n <= hi:
                raise UserError(f"--{flag.replace('_', '-')} {n}: expected {lo} to {hi}")
            counts[name] = n
    return load_model(
        args.params, theta_deg, modes=counts, damping_ratio=getattr(args, "damping", None)
    )


def display_path(path) -> str:
    """``path`` relative to the working folder when it lies below it (messages and
    outputs then carry no machine-specific prefix), else as given."""
    import os
    from pathlib import Path

    p = Path(path)
    try:
        return str(p.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return os.fspath(path)


def add_theta(p: argparse.ArgumentParser, required: bool = True) -> None:
    """``--theta DEG``: the array angle (optional where a record's header gives it)."""
    if required:
        p.add_argument(
            "--theta", type=angle_deg, required=True, metavar="DEG", help="array angle [deg]"
        )
    else:
        p.add_argument(
            "--theta",
            type=angle_deg,
            metavar="DEG",
            help="array angle [deg] (default: the record's header; a different one is refused)",
        )


def add_memory_argument(p: argparse.ArgumentParser) -> None:
    """``--max-memory-gb``: the memory guard's limit."""
    p.add_argument(
        "--max-memory-gb",
        type=memory_gb,
        metavar="GB",
        help="memory the run may use (default: 80 %% of the memory available)",
    )


def add_simulation_arguments(
    p: argparse.ArgumentParser, solver: str, solver_help: str, out_default: str | None
) -> None:
    """The model options (:func:`add_model_arguments`), ``--duration``, ``--fs``,
    ``--phase``, ``--solver``, ``--rtol``, ``--atol``, ``--max-memory-gb``, ``--out``
    (required when `out_default` is None) and ``--plot`` of the commands that simulate."""
    add_model_arguments(p)
    for flag, kind, default, metavar, text in (
        ("--duration", duration_s, 80.0, "S", "record length [s]"),
        ("--fs", rate_hz, 100.0, "HZ", "sample rate [Hz]"),
        ("--phase", non_negative, 0.0, "S", "time of the first motor step after t = 0 [s]"),
    ):
        p.add_argument(
            flag, type=kind, default=default, metavar=metavar, help=f"{text} (default {default:g})"
        )
    p.add_argument("--solver", default=solver, help=solver_help)
    for flag, kind, default, text in (
        ("--rtol", relative_tolerance, 1e-7, "relative"),
        ("--atol", absolute_tolerance, 1e-13, "absolute"),
    ):
        p.add_argument(
            flag, type=kind, default=default, help=f"{text} tolerance (default {default:g})"
        )
    p.add_argument(
        "--max-steps",
        type=positive_count,
        metavar="N",
        help="refuse a simulation whose estimated solver steps exceed N, and stop the solver "
        "there (default 500000)",
    )
    p.add_argument(
        "--nonlinear-window",
        type=non_negative,
        default=0.0,
        metavar="S",
        help="integrate the nonlinear model over the first S seconds only and extend it over "
        "--duration by the linear angle-tracking response with the nonlinear correction "
        "fitted in the window (flexjax.extended_response; its error against the full "
        "integration: benchmarks/long_record.py), at a cost that hardly grows with "
        "--duration; needs "
        "the steady start (default 0: integrate the whole record)",
    )
    add_memory_argument(p)
    p.add_argument(
        "--out",
        default=out_default,
        required=out_default is None,
        metavar="FILE.csv",
        help="record to write (.csv or .npz)",
    )
    p.add_argument("--plot", metavar="FILE.png", help="also plot the time histories")


def command(subparsers, name: str, *, help: str, description: str, theta: bool | str = True):
    """A sub-command's parser, with ``--theta`` (required; ``"optional"``: from the
    record's header when not given) unless ``theta`` is False."""
    p = subparsers.add_parser(name, help=help, description=description)
    if theta:
        add_theta(p, required=theta != "optional")
    return p


def simulation_settings(args) -> dict:
    """The keyword arguments of :func:`identify.synthesis.simulate_record` (and
    ``synthesize``) given by :func:`add_simulation_arguments`'s flags and ``--params``,
    after checking that ``--out`` and ``--plot`` can be written."""
    import flexjax as fj
    from identify._errors import UserError
    from identify.plots import check_image_path
    from identify.records import check_writable

    check_writable(args.out)
    if args.plot:
        check_image_path(args.plot)
    try:
        config = fj.SolverConfig(solver=args.solver, rtol=args.rtol, atol=args.atol)
    except ValueError as e:
        raise UserError(f"--solver: {e}") from None
    return dict(
        duration_s=args.duration,
        fs_hz=args.fs,
        phase_s=args.phase,
        config=config,
        params_label=args.params,
        max_memory_gb=args.max_memory_gb,
        nonlinear_window_s=args.nonlinear_window or None,
        max_steps=args.max_steps,
    )


def write_record_and_plot(args, rec):
    """Write ``rec`` to ``--out`` and, with ``--plot``, its time histories; returns the
    paths written."""
    from identify.plots import plot_time
    from identify.records import write_record

    path = write_record(args.out, rec)
    return [path] + ([plot_time([(path.name, rec)], args.plot)] if args.plot else [])
