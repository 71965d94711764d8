"""``identify fit``: identify the IP1/T1 coupling coefficients and T1 frequency from a record."""

from __future__ import annotations

import json
import sys
from datetime import UTC, datetime
from pathlib import Path

from identify._errors import UserError


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "fit",
        help="fit the Table 5 parameters (IP1/T1 momentum coefficients, T1 frequency) to a record",
        description="Gradient-based identification through the stiff simulation and the PSD "
        "loss. Without --record, fits the bundled Table 5 record of the angle given.",
    )
    p.add_argument("--theta", type=float, required=True, metavar="DEG", help="array angle [deg]")
    p.add_argument(
        "--record",
        metavar="FILE",
        help="record (.csv/.npz); default: data/records/goes8_theta<DEG>_table5.csv",
    )
    p.add_argument(
        "--out", metavar="DIR", help="output folder (default runs/fit_theta<DEG>_<time>)"
    )
    p.add_argument(
        "--free",
        default="all",
        metavar="LIST",
        help="free parameters, e.g. h_T1,f_T1_hz or h_IP1.x,h_T1 (default all 13)",
    )
    p.add_argument(
        "--start",
        metavar="FILE",
        help="start values: a fit.json or a spacecraft TOML (default: nominal Table 2)",
    )
    p.add_argument(
        "--method", choices=("lm", "lbfgs", "adam"), default="lm", help="optimiser (default lm)"
    )
    p.add_argument(
        "--model",
        choices=("nonlinear", "linear"),
        default="nonlinear",
        help="simulation used in the loss (default nonlinear; linear: the exact linear fast path)",
    )
    p.add_argument(
        "--warm-start",
        choices=("linear", "none"),
        default="linear",
        help="first fit with the exact linear fast path, then refine with --model (default linear)",
    )
    p.add_argument(
        "--max-iter", type=int, default=10, help="iteration limit of the main fit (default 10)"
    )
    p.add_argument(
        "--warm-max-iter",
        type=int,
        default=60,
        help="iteration limit of the linear warm start (default 60)",
    )
    p.add_argument(
        "--ftol",
        type=float,
        default=1e-4,
        help="stop at this relative decrease per step (default 1e-4)",
    )
    p.add_argument(
        "--gtol", type=float, default=1e-6, help="stop at this gradient size (default 1e-6)"
    )
    p.add_argument(
        "--prior-width",
        type=float,
        default=1.0,
        metavar="W",
        help="prior standard deviation, in units of each parameter's scale (the finite-element "
        "value, or a tenth of the mode's largest coefficient; 5 %% for f_T1) (default 1)",
    )
    p.add_argument(
        "--sim-duration",
        type=float,
        metavar="S",
        help="simulated length [s] (default: the record's)",
    )
    p.add_argument("--window", metavar="START:END", help="use only this part of the record [s]")
    p.add_argument(
        "--fs-model",
        type=float,
        default=100.0,
        metavar="HZ",
        help="rate the model runs at; records at other rates are resampled with an anti-alias filter (default 100)",
    )
    p.add_argument(
        "--learning-rate",
        type=float,
        default=0.05,
        help="Adam step size in scaled units (default 0.05)",
    )
    p.add_argument(
        "--starts",
        type=int,
        default=1,
        metavar="N",
        help="multi-start: N linear-path LM fits vmapped over the FE start and N-1 draws "
        "from the prior; the best seeds the fit (default 1)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the multi-start draws (default 0)")
    p.add_argument("--resume", action="store_true", help="continue from the checkpoint in --out")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=run)


def _default_record(theta: float) -> Path:
    from identify._runtime import repo_data_dir

    t = f"{theta:g}"
    p = repo_data_dir() / "records" / f"goes8_theta{t}_table5.csv"
    if not p.exists():
        raise UserError(f"no bundled record for theta = {t} deg ({p}); give one with --record")
    return p


def _start_values(path: str | None):
    if path is None:
        return None
    from identify.parameters import nested_to_values, read_values

    p = Path(path)
    if p.suffix == ".json":
        try:
            d = json.loads(p.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise UserError(f"{p}: cannot read start values ({e})") from None
        return nested_to_values(d.get("parameters", d), where=str(p))
    import flexjax as fj

    try:
        return read_values(fj.load_spacecraft(p))
    except fj.SpacecraftFileError as e:
        raise UserError(str(e)) from None


def run(args) -> int:
    import flexjax as fj
    from identify.fit import FitInterrupted, FitOptions, Progress, build_problem, run_fit
    from identify.parameters import expand_names
    from identify.records import parse_window, read_record, resample, window
    from identify.spacecraft import default_spacecraft_file

    rec_path = Path(args.record) if args.record else _default_record(args.theta)
    record = read_record(rec_path)
    if args.window:
        a, b = parse_window(args.window)
        record = window(record, a, b)
    if abs(record.fs_hz - args.fs_model) > 1e-9 * args.fs_model:
        record = resample(record, args.fs_model)
    free = expand_names(args.free)
    try:
        base = fj.load_spacecraft(default_spacecraft_file())
    except fj.SpacecraftFileError as e:
        raise UserError(str(e)) from None
    opts = FitOptions(
        theta_deg=args.theta,
        free=free,
        method=args.method,
        model=args.model,
        max_iter=args.max_iter,
        ftol=args.ftol,
        gtol=args.gtol,
        prior_width=args.prior_width,
        sim_duration_s=args.sim_duration,
        learning_rate=args.learning_rate,
        warm_start=args.warm_start,
        warm_max_iter=args.warm_max_iter,
    )
    out = (
        Path(args.out)
        if args.out
        else Path("runs")
        / (f"fit_theta{args.theta:g}_" + datetime.now(UTC).strftime("%Y%m%dT%H%M%S"))
    )
    problem = build_problem(record, base, opts, start_values=_start_values(args.start))
    print(
        f"fitting {len(free)} parameters ({', '.join(free) if len(free) < 13 else 'all 13'}) "
        f"to {rec_path} at theta = {args.theta:g} deg: {args.method}, {args.model} model, "
        f"{problem.objective.duration_s:g} s simulated; output in {out}",
        file=sys.stderr,
    )
    try:
        result = run_fit(
            problem,
            opts,
            out,
            resume=args.resume,
            progress=Progress(opts.max_iter, enabled=not args.quiet),
        )
    except FitInterrupted as e:
        print(
            f"interrupted: best parameters so far written to {out}/fit.json; continue with --resume",
            file=sys.stderr,
        )
        _summary(e.result, out)
        return 130
    if not args.no_plots:
        from identify.plot_fit import plot_fit_results

        for f in plot_fit_results(problem, result, out):
            print(f"wrote {f}", file=sys.stderr)
    _summary(result, out)
    return 0


def _summary(result: dict, out: Path) -> None:
    print(
        f"data misfit {result['initial_loss']:.4e} -> {result['final_loss']:.4e} "
        f"(/{result['loss_reduction']:.3g}) in {result['iterations']} iterations, "
        f"{result['wall_s']:.1f} s; converged: {result['converged']} ({result['stop_reason']})",
        file=sys.stderr,
    )
    rel = result["relative_standard_errors"]
    p0, p = result["initial_parameters"], result["parameters"]
    se = result["standard_errors"]
    print(
        f"{'parameter':<12} {'start':>10} {'fitted':>10} {'std err':>10}  identifiable",
        file=sys.stderr,
    )
    for g in ("alpha_IP1", "alpha_T1", "h_IP1", "h_T1"):
        for i, a in enumerate("xyz"):
            n = f"{g}.{a}"
            print(
                f"{n:<12} {p0[g][i]:10.4f} {p[g][i]:10.4f} {se[g][i]:10.3g}  "
                f"{'yes' if n in result['identifiable'] else 'no'}",
                file=sys.stderr,
            )
    print(
        f"{'f_T1_hz':<12} {p0['f_T1_hz']:10.4f} {p['f_T1_hz']:10.4f} {se['f_T1_hz']:10.3g}  "
        f"{'yes' if 'f_T1_hz' in result['identifiable'] else 'no'}",
        file=sys.stderr,
    )
    print(f"results: {out / 'fit.json'}, {out / 'fitted_spacecraft.toml'}", file=sys.stderr)
    del rel
