"""``identify sweep``: the loss landscape over one or two parameters."""

from __future__ import annotations

import csv
import io
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

from identify._errors import ResourceError, UserError
from identify.commands import _args
from identify.commands._args import positive_count

MAX_POINTS = 100_000
"""The largest grid ``identify sweep`` evaluates without ``--max-points``: each point is a
simulation and its gradient."""


def register(subparsers) -> None:
    p = _args.command(
        subparsers,
        "sweep",
        theta="optional",
        help="data misfit and its gradient over a 1-D or 2-D grid of parameters",
        description="Evaluate the PSD-matching data misfit and its gradient on a grid of one or "
        "two of the fit parameters (others at their start values), write CSV and a plot.",
    )
    p.add_argument(
        "--param",
        action="append",
        required=True,
        metavar="NAME",
        help="parameter, e.g. h_T1.x or f_T1_hz (give one or two)",
    )
    p.add_argument(
        "--values",
        action="append",
        required=True,
        metavar="A:B:N",
        help="values of the matching --param: A:B:N or v1,v2,... (negative values are fine: "
        "--values -3:0:50)",
    )
    p.add_argument(
        "--record",
        metavar="FILE",
        help="record (default: the bundled Table 5 record of --theta)",
    )
    p.add_argument(
        "--params",
        default="nominal",
        metavar="nominal|table5|FILE",
        help="the model whose other values stay fixed: 'nominal' (Tables 1-3), 'table5' "
        "(Table 5 at the record's angle) or a spacecraft TOML file (default nominal)",
    )
    p.add_argument(
        "--start",
        metavar="FILE",
        help="values of the other parameters: fit.json or spacecraft TOML",
    )
    p.add_argument(
        "--model",
        choices=("linear", "nonlinear"),
        default="linear",
        help="model (default linear: the exact linear fast path)",
    )
    p.add_argument(
        "--sim-duration",
        type=_args.duration_s,
        metavar="S",
        help="simulated length [s] (default: the record's)",
    )
    p.add_argument("--out", metavar="DIR", help="output folder (default runs/sweep_<time>)")
    p.add_argument(
        "--chunk",
        type=_args.in_range(1, 65536, kind=int),
        default=256,
        help="grid points per compiled chunk, 1 to 65536 (default 256)",
    )
    p.add_argument(
        "--max-points",
        type=positive_count,
        default=MAX_POINTS,
        metavar="N",
        help=f"refuse a grid of more points than this (default {MAX_POINTS})",
    )
    _args.add_memory_argument(p)
    p.set_defaults(func=run)


def _write_csv(path: Path, names, mesh, misfit, grad, ok, computed, header: str) -> None:
    import numpy as np

    from identify._io import write_text_atomic

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(names + ["data_misfit"] + [f"dmisfit_d_{n}" for n in names] + ["valid", "computed"])
    for idx in np.ndindex(misfit.shape):
        w.writerow(
            [repr(float(m[idx])) for m in mesh]
            + [repr(float(misfit[idx]))]
            + [repr(float(grad[idx][k])) for k in range(len(names))]
            + [int(ok[idx]), int(computed[idx])]
        )
    write_text_atomic(path, header + buf.getvalue())


def run(args) -> int:
    import numpy as np

    from identify.commands.fit import default_record
    from identify.fit import FitOptions, RecordSource, prepare_output_dir, problem_for
    from identify.parameters import expand_names, read_values
    from identify.sweep import (
        SweepInterrupted,
        grid_size,
        landscape,
        parse_values,
        plot_landscape,
    )

    if len(args.param) != len(args.values) or len(args.param) not in (1, 2):
        raise UserError("give one or two --param, each followed by its --values")
    from identify.spacecraft import parameter_set_for

    pset = parameter_set_for(args.params)
    names = []
    for n in args.param:
        e = expand_names(n, field="param", pset=pset)
        if len(e) != 1:
            raise UserError(f"--param {n!r}: give a single component, e.g. {e[0]}")
        names.append(e[0])
    if len(set(names)) != len(names):
        raise UserError("the two --param must differ")
    from identify.resources import check_memory

    # Sized before the grids are made: a grid too large for memory is refused, not built.
    npts = int(np.prod([grid_size(v) for v in args.values], dtype=float))
    check_memory(
        npts * 8 * (6 * len(names) + 8),
        f"a grid of {npts} points",
        limit_gb=args.max_memory_gb,
        hint="use fewer points in --values",
    )
    if npts > args.max_points:
        raise ResourceError(
            f"a grid of {npts} points ({' x '.join(args.values)}) exceeds the limit of "
            f"{args.max_points} points; use fewer points in --values, or raise the limit "
            "with --max-points",
            field="--values",
        )
    grids = [parse_values(v) for v in args.values]
    rec_path = Path(args.record) if args.record else default_record(args.theta)
    opts = FitOptions(
        theta_deg=args.theta, free=tuple(names), model=args.model, sim_duration_s=args.sim_duration
    )
    source = RecordSource(
        record=str(rec_path), fs_model_hz=None, params=args.params, start=args.start
    )
    problem, opts = problem_for(source, opts)
    out = (
        Path(args.out)
        if args.out
        else Path("runs") / ("sweep_" + datetime.now(UTC).strftime("%Y%m%dT%H%M%S"))
    )
    prepare_output_dir(out)
    print(
        f"sweeping {' x '.join(f'{n} ({len(g)})' for n, g in zip(names, grids))} = {npts} points, "
        f"{args.model} model, record {rec_path}",
        file=sys.stderr,
    )
    header = f"# theta_deg: {opts.theta_deg!r}\n# record: {rec_path}\n# model: {args.model}\n"

    from identify import TextProgress

    progress = TextProgress("points")
    t0 = time.perf_counter()
    try:
        mesh, misfit, grad, ok = landscape(
            problem.objective, grids, chunk=args.chunk, progress=progress
        )
    except SweepInterrupted as e:
        mesh, misfit, grad, ok = e.partial
        _write_csv(out / "sweep.csv", names, mesh, misfit, grad, ok, e.computed, header)
        print(
            f"interrupted: {int(e.computed.sum())} of {npts} points written to {out / 'sweep.csv'} "
            "(column 'computed')",
            file=sys.stderr,
        )
        return 130
    wall = time.perf_counter() - t0
    _write_csv(out / "sweep.csv", names, mesh, misfit, grad, ok, np.ones_like(ok), header)
    start = read_values(problem.space.base)
    marks = {"start": [start[n] for n in names]}
    if np.isfinite(misfit).any():
        k = np.unravel_index(np.nanargmin(misfit), misfit.shape)
        marks["grid minimum"] = [float(m[k]) for m in mesh]
    png = plot_landscape(names, grids, misfit, out / "sweep.png", marks=marks)
    print(
        f"{npts} points in {wall:.1f} s (compilation included); wrote {out / 'sweep.csv'}, {png}",
        file=sys.stderr,
    )
    if "grid minimum" in marks:
        at = ", ".join(
            f"{n} = {_rounded(v, g)}" for n, v, g in zip(names, marks["grid minimum"], grids)
        )
        print(f"grid minimum: {at}, misfit {np.nanmin(misfit):.4e}", file=sys.stderr)
    return 0


def _rounded(value: float, grid) -> str:
    """``value`` to one decimal below the leading digit of the spacing of ``grid``,
    trailing zeros dropped, so that a grid point made by ``linspace`` prints as given
    (-0.8, not -0.7999999999999998)."""
    import math

    import numpy as np

    g = np.unique(np.asarray(grid, dtype=float))
    step = float(np.min(np.diff(g))) if g.size > 1 else abs(value) or 1.0
    decimals = max(0, 1 - math.floor(math.log10(step)))
    text = f"{round(value, decimals):.{decimals}f}"
    if "." in text:
        text = text.rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text
