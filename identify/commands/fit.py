"""``identify fit``: identify the IP1/T1 coupling coefficients and T1 frequency from a record."""

from __future__ import annotations

import sys
from datetime import UTC, datetime
from pathlib import Path

from identify._errors import UserError
from identify.commands import _args
from identify.fit import FitOptions, GlobalSearch, OptaxSettings, Stopping, WarmStart

_STOP, _WARM, _OPTAX, _GLOBAL = Stopping(), WarmStart(), OptaxSettings(), GlobalSearch()


def register(subparsers) -> None:
    p = _args.command(
        subparsers,
        "fit",
        theta="optional",
        help="fit the Table 5 parameters (IP1/T1 momentum coefficients, T1 frequency) to a record",
        description="Gradient-based identification: a global stage finds the basin of the "
        "global minimum, then Levenberg-Marquardt fits the linear fast path and the stiff "
        "simulation to the record's lines at the step harmonics (or its Welch spectra, "
        "--loss welch). Without --record, fits the bundled Table 5 record of the angle given.",
    )
    p.add_argument(
        "--record",
        metavar="FILE",
        help="record (.csv/.npz); default: the bundled record of --theta "
        "(identify/data/records/goes8_theta<DEG>_table5.csv)",
    )
    p.add_argument(
        "--out", metavar="DIR", help="output folder (default runs/fit_theta<DEG>_<time>)"
    )
    add_fit_options(p)
    p.add_argument("--resume", action="store_true", help="continue from the checkpoint in --out")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=run)


def add_fit_options(p) -> None:
    """The options that say what a fit does (``identify fit`` and ``identify survey``)."""
    p.add_argument(
        "--params",
        default="nominal",
        metavar="nominal|table5|FILE",
        help="the finite-element model, the prior's centre and the fit's start: 'nominal' "
        "(Tables 1-3 of Tadikonda 1997), 'table5' (Table 5 at the record's angle) or a "
        "spacecraft TOML file (default nominal)",
    )
    p.add_argument(
        "--free",
        default="all",
        metavar="LIST",
        help="free parameters of the model's parameter set (its file's [identify] table; "
        "GOES-8: the 13 of Table 5), e.g. h_T1,f_T1_hz or h_IP1.x,h_T1 (default all)",
    )
    p.add_argument(
        "--start",
        metavar="FILE",
        help="start values: a fit.json or a spacecraft TOML (default: nominal Table 2)",
    )
    p.add_argument(
        "--method",
        choices=("lm", "lbfgs", "adam"),
        default="lm",
        help="optimiser of the main stage (default lm: Levenberg-Marquardt; lbfgs and adam: optax)",
    )
    p.add_argument(
        "--model",
        choices=("nonlinear", "linear", "frozen"),
        default="nonlinear",
        help="model used in the loss (default nonlinear; linear: the exact linear fast path; "
        "frozen: the linear model held at the record's mean array angle, its lines from the "
        "transfer function, for quick looks)",
    )
    p.add_argument(
        "--loss",
        choices=("lines", "welch"),
        default=FitOptions.__dataclass_fields__["loss"].default,
        help="data loss (default lines: auto and cross powers at the step harmonics, from a "
        "tapered harmonic regression; welch: every bin of the 0.3-3 Hz Welch spectra)",
    )
    p.add_argument(
        "--global",
        dest="global_search",
        choices=("profile", "none"),
        default="profile",
        help="global stage before the local fit (default profile: f_T1 profile x --starts "
        "start points, every fit released, the best basin kept; none: start at the "
        "finite-element values)",
    )
    p.add_argument(
        "--warm-start",
        choices=("auto", "linear", "none"),
        default="auto",
        help="first fit with the exact linear fast path, then refine with --model (default "
        "auto: linear with --global none, none after the global stage, whose released fits "
        "already end at the linear model's minimum)",
    )
    numbers = (
        ("--max-iter", _args.count, _STOP.max_iter, "iteration limit of the main fit"),
        (
            "--warm-max-iter",
            _args.count,
            _WARM.max_iter,
            "iteration limit of the linear warm start",
        ),
        ("--ftol", _args.non_negative, _STOP.ftol, "stop at this relative decrease per step"),
        ("--gtol", _args.non_negative, _STOP.gtol, "stop at this gradient size"),
        (
            "--prior-width",
            _args.positive,
            FitOptions.__dataclass_fields__["prior_width"].default,
            "prior standard deviation, in units of each coefficient's finite-element value or "
            "the norm of its mode vector (alpha or h), whichever is larger; 5 %% for f_T1",
        ),
    )
    for flag, kind, default, text in numbers:
        p.add_argument(flag, type=kind, default=default, help=f"{text} (default {default:g})")
    p.add_argument(
        "--sim-duration",
        type=_args.positive,
        metavar="S",
        help="simulated length [s] (default: the record's)",
    )
    p.add_argument("--window", metavar="START:END", help="use only this part of the record [s]")
    p.add_argument(
        "--nonlinear-window",
        type=_args.non_negative,
        default=FitOptions.__dataclass_fields__["nonlinear_window_s"].default,
        metavar="S",
        help="a record longer than S seconds has the nonlinear model integrated over its "
        "first S seconds only and extended over the rest by the linear angle-tracking "
        "response with the nonlinear correction fitted in the window, so that its cost does "
        "not grow with the record (its error against the full integration: "
        "benchmarks/long_record.py); 0 "
        "integrates the whole record (default %(default)g)",
    )
    p.add_argument(
        "--fs-model",
        type=_args.positive,
        default=100.0,
        metavar="HZ",
        help="rate the model runs at; records at other rates are resampled with an anti-alias filter (default 100)",
    )
    for flag, kind, default, text in (
        ("--learning-rate", _args.positive, _OPTAX.learning_rate, "Adam step size in scaled units"),
        ("--seed", _args.count, _GLOBAL.seed, "seed of the global stage's prior draws"),
    ):
        p.add_argument(flag, type=kind, default=default, help=f"{text} (default {default:g})")
    p.add_argument(
        "--starts",
        type=_args.positive_count,
        default=_GLOBAL.starts,
        metavar="N",
        help="start points of the global stage per f_T1 value: the finite-element values "
        f"and N-1 draws from the prior (default {_GLOBAL.starts})",
    )
    _args.add_memory_argument(p)


def check_fit_memory(raw, args, opts: FitOptions, *, share: int = 1, label: str = "") -> None:
    """Refuse, before any work, a fit of the record `raw` whose memory estimate exceeds
    the limit (``--max-memory-gb``, else 80 % of the memory available, divided among
    `share` fits running at once); `label` starts the message (e.g. the record's name).

    **Raises:** [`identify.ResourceError`][] with the estimate and what to change.
    """
    from identify.resources import (
        available_memory_bytes,
        check_memory,
        fit_bytes,
        global_search_bytes,
    )
    from identify.spacecraft import load_model
    from identify.synthesis import state_size

    if args.window:
        from identify.records import parse_window

        a, b = parse_window(args.window)
        span = min(b, raw.t_s[-1]) - max(a, raw.t_s[0])
    else:
        span = raw.duration_s
    limit = args.max_memory_gb
    if limit is None and share > 1:
        limit = 0.8 * available_memory_bytes() / share / 1e9
    duration = args.sim_duration or span
    if opts.model == "nonlinear" and opts.nonlinear_window_s:
        duration = min(duration, opts.nonlinear_window_s)  # the part integrated
    n_samples = int(duration * args.fs_model) + 1
    where = f"{label}: " if label else ""
    check_memory(
        fit_bytes(n_samples, state_size(load_model(args.params, raw.theta_deg)), len(opts.free)),
        f"{where}fitting {duration:g} s at {args.fs_model:g} Hz with {len(opts.free)} free "
        "parameters" + (f" ({share} fits at once)" if share > 1 else ""),
        limit_gb=limit,
        hint="fit a part of the record (--window START:END or --sim-duration S) or run the "
        "model at a lower rate (--fs-model)" + (" or use fewer --workers" if share > 1 else ""),
    )
    g = opts.global_search
    if g.enabled:
        fits = g.starts * (g.grid if any(n.endswith("_hz") for n in opts.free or ("_hz",)) else 1)
        check_memory(
            global_search_bytes(fits, len(opts.free)),
            f"the global stage's {fits} fits ({g.grid} f_T1 values x --starts {g.starts})",
            limit_gb=limit,
            hint="use fewer --starts",
        )


def default_record(theta: float | None) -> Path:
    """The bundled Table 5 record of the angle ``theta`` [deg]."""
    from identify._runtime import data_dir

    if theta is None:
        raise UserError(
            "give the record (--record FILE) or the array angle of a bundled one (--theta DEG)",
            field="--theta",
        )
    t = f"{theta:g}"
    p = data_dir() / "records" / f"goes8_theta{t}_table5.csv"
    if not p.exists():
        raise UserError(
            f"no bundled record for theta = {t} deg (bundled: -90, 0, 45, 90); give one "
            "with --record",
            field="--theta",
        )
    return p


WELCH_SEGMENT_S = 20.48
"""The Welch segment of the loss [s] (2048 samples at 100 Hz, identify.fit._problem): the
shortest simulation a fit runs."""


def announce_overrides(args) -> None:
    """Say on stderr which options the fit will not use as given."""
    if args.sim_duration is not None and args.sim_duration < WELCH_SEGMENT_S:
        print(
            f"note: --sim-duration {args.sim_duration:g} is raised to {WELCH_SEGMENT_S:g} s, "
            "one Welch segment of the loss",
            file=sys.stderr,
        )
    if args.global_search == "none" and args.starts != _GLOBAL.starts:
        print(
            f"note: --starts {args.starts} is not used: it sets the global stage, and "
            "--global none skips it",
            file=sys.stderr,
        )


def options_from_args(args, theta_deg: float | None = None, pset=None) -> FitOptions:
    """The :class:`FitOptions` of the parsed options (at ``theta_deg``, default ``--theta``;
    ``None``: the record's header), ``--free`` read against the parameter set `pset`
    (default GOES-8's, :data:`identify.parameters.GOES8`)."""
    from identify.parameters import expand_names

    announce_overrides(args)
    return FitOptions(
        theta_deg=args.theta if theta_deg is None else theta_deg,
        free=expand_names(args.free, field="free", pset=pset),
        method=args.method,
        model=args.model,
        prior_width=args.prior_width,
        sim_duration_s=args.sim_duration,
        nonlinear_window_s=args.nonlinear_window or None,
        stopping=Stopping(max_iter=args.max_iter, ftol=args.ftol, gtol=args.gtol),
        warm_start=WarmStart(
            enabled={"auto": None, "linear": True, "none": False}[args.warm_start],
            max_iter=args.warm_max_iter,
        ),
        loss=args.loss,
        global_search=GlobalSearch(
            enabled=args.global_search == "profile", starts=args.starts, seed=args.seed
        ),
        optax=OptaxSettings(learning_rate=args.learning_rate),
    )


def source_from_args(args, record: Path):
    """The :class:`identify.fit.RecordSource` of `record` and the parsed options."""
    from identify.fit import RecordSource

    return RecordSource(
        record=str(record),
        window=args.window,
        fs_model_hz=args.fs_model,
        params=args.params,
        start=args.start,
    )


def run(args) -> int:
    from identify.fit import FitInterrupted, fit_angle, fit_record
    from identify.records import read_record

    rec_path = Path(args.record) if args.record else default_record(args.theta)
    raw = read_record(rec_path)
    theta = fit_angle(raw.theta_deg, args.theta, str(rec_path))
    from identify.parameters import parameter_set_of
    from identify.spacecraft import load_model

    pset = parameter_set_of(load_model(args.params, theta))
    opts = options_from_args(args, theta_deg=theta, pset=pset)
    check_fit_memory(raw, args, opts)
    out = (
        Path(args.out)
        if args.out
        else Path("runs") / (f"fit_theta{theta:g}_" + datetime.now(UTC).strftime("%Y%m%dT%H%M%S"))
    )
    if args.resume and not (out / "checkpoint.json").exists():
        print(f"--resume: no checkpoint in {out}; starting afresh", file=sys.stderr)
    free = opts.free
    print(
        f"fitting {len(free)} parameters "
        f"({', '.join(free) if len(free) < pset.size else f'all {pset.size}'}) "
        f"to {_args.display_path(rec_path)} at theta = {theta:g} deg ({args.params} model "
        f"as prior): {args.method}, {args.model} model; output in {out}",
        file=sys.stderr,
    )
    try:
        problem, result, files = fit_record(
            source_from_args(args, rec_path),
            opts,
            out,
            resume=args.resume,
            progress=_args.flag_progress("iter", enabled=not args.quiet),
            plots=not args.no_plots,
        )
    except FitInterrupted as e:
        resumable = e.result.interrupted is None or e.result.interrupted.resumable
        print(
            f"interrupted ({e.signal_name}): best parameters so far written to {out / 'fit.json'}; "
            + (
                f"the checkpoint holds the last completed iteration: continue with --resume --out {out}"
                if resumable
                else "no checkpoint yet (the first is written when the local stages begin): "
                "run the fit again"
            ),
            file=sys.stderr,
        )
        summary(e.result, out)
        return 143 if e.signal_name == "SIGTERM" else 130
    for f in files[2:]:
        print(f"wrote {f}", file=sys.stderr)
    summary(
        result,
        out,
        reference=reference_values(raw, theta, args.params, pset),
        system_hz=fitted_system_frequencies(problem, result),
    )
    return 0


REFERENCE_TEXT = {
    "truth": "the values in the record's header (truth_*)",
    "table5": "Tadikonda (1997) Table 5 at this angle",
}


def unit_of(name: str) -> str:
    """The unit of a parameter: alpha [sqrt(kg)], h [sqrt(kg) m], frequencies [Hz]."""
    if name.endswith("_hz"):
        return "Hz"
    return "sqrt(kg)" if name.rsplit(".", 2)[-2].startswith("alpha") else "sqrt(kg) m"


def reference_values(raw, theta_deg: float, params: str, pset=None):
    """``(name, values)`` to show beside a fit: the truth in the record's header
    (``truth_<group>`` lines, as the bundled synthetic records have), else Tadikonda's
    Table 5 at a Table 5 angle when the fit's prior is the nominal model; ``None``
    otherwise. `pset`: the parameter set (default GOES-8's)."""
    from identify.parameters import GOES8, NAMES, read_values

    pset = pset or GOES8
    meta = getattr(raw, "meta", None) or {}
    try:
        vals = {}
        for g in pset.coefficient_groups:
            for a, v in zip("xyz", str(meta[f"truth_{g}"]).split(","), strict=True):
                vals[f"{g}.{a}"] = float(v)
        for g in pset.frequencies:
            vals[g] = float(meta[f"truth_{g}"])
        return "truth", vals
    except (KeyError, ValueError):
        pass
    if params != "nominal":
        return None
    from identify.spacecraft import load_model

    try:
        table5 = read_values(load_model("table5", theta_deg))
    except UserError:
        return None  # not an angle of Table 5
    nominal = read_values(load_model("nominal", theta_deg))
    if all(table5[n] == nominal[n] for n in NAMES):
        return None
    return "table5", table5


def fitted_system_frequencies(problem, result) -> list[float]:
    """The system frequencies [Hz] of the fitted model at the fit's angle, joint locked."""
    import math

    import numpy as np

    import flexjax as fj

    pset = problem.space.pset
    sc = pset.with_values(problem.space.base, [result.parameters[n] for n in pset.names])
    theta = np.full(sc.n_joints, math.radians(result.theta_deg))
    return [float(f) for f in np.asarray(fj.system_modes(sc, theta, locked=True).frequencies_hz)]


def summary(result, out: Path, *, reference=None, system_hz=None) -> None:
    """The end of a fit on stderr: the misfit, why it stopped, a table of the parameters
    (with `reference`, ``(name, values)``, beside them) and the fitted model's system
    frequencies `system_hz` [Hz]."""
    names = result.parameter_set.names
    w = max(12, *(len(n) for n in names))
    print(
        f"data misfit {result.initial_misfit:.4e} -> {result.final_misfit:.4e} "
        f"(/{result.loss_reduction:.3g}) in {result.iterations} iterations, "
        f"{result.wall_s:.1f} s; converged: {result.converged} "
        f"({_args.flag_text(result.stop_reason)})",
        file=sys.stderr,
    )
    g = result.global_search
    if g:
        runner = g.runner_up_objective
        print(
            f"global stage: best basin reached by {g.reached_best} of {g.fits} fits "
            f"({g.grid_points} f_T1 values x {g.starts_per_point} starts)"
            + (
                f"; the runner-up basin's objective is {runner / g.best_objective:.3g}x the best"
                if runner
                else "; no other basin found"
            ),
            file=sys.stderr,
        )
    if result.step_rate_hz is not None:
        print(
            f"step rate from the record's lines: {result.step_rate_hz:.6f} Hz (model stepped at "
            f"{result.model_step_rate_hz:.6f} Hz); loss: {result.loss}",
            file=sys.stderr,
        )
    unc = result.uncertainty
    if unc.error:
        print(_args.flag_text(unc.error), file=sys.stderr)
    ref_name, ref = reference or (None, {})
    ref_head = f" {ref_name:>10}" if ref_name else ""
    print(
        f"{'parameter':<{w}} {'unit':<10} {'start':>10} {'fitted':>10} {'std err':>10}"
        f"{ref_head} {'prior':>6}  identifiable",
        file=sys.stderr,
    )
    for n in names:
        se = unc.standard_errors[n]
        status = "fixed" if n in unc.fixed else ("yes" if n in unc.identifiable else "no")
        se_text = f"{se:10.3g}" if se is not None else f"{'-':>10}"
        share = unc.prior_share.get(n)
        share_text = f"{100 * share:5.0f}%" if share is not None else f"{'-':>6}"
        ref_text = f" {ref[n]:10.4f}" if ref_name else ""
        print(
            f"{n:<{w}} {unit_of(n):<10} {result.initial_parameters[n]:10.4f} "
            f"{result.parameters[n]:10.4f} {se_text}{ref_text} {share_text}  {status}",
            file=sys.stderr,
        )
    print(
        "(std err: after the profile check; prior: the part of the variance that comes from "
        "the finite-element prior; identifiable: std err below 10 % of the value"
        + (f"; {ref_name}: {REFERENCE_TEXT[ref_name]}" if ref_name else "")
        + ")",
        file=sys.stderr,
    )
    if system_hz is not None:
        print(
            "system frequencies of the fitted model, joint locked [Hz]: "
            + ", ".join(f"{f:.4f}" for f in system_hz),
            file=sys.stderr,
        )
    print(f"results: {out / 'fit.json'}, {out / 'fitted_spacecraft.toml'}", file=sys.stderr)
    from identify.fit._uncertainty import tail_probability_text

    q = unc.fit_quality
    if q is not None and unc.adequate is False:
        print(
            f"warning: the fit does not explain the record: its misfit is {q.ratio:.3g} times "
            f"what noise alone gives at the fitted model (tail probability "
            f"{tail_probability_text(q)}). Likely causes: another basin (try --starts 16 or a wider --seed search), "
            "content the model does not have (disturbances, lines not at the step harmonics, "
            "other modes: see the PSD figure), too few free parameters (--free), or a wrong "
            "setting (--theta, the record's sensor, --fs-model). The standard errors assume a "
            "model that explains the record.",
            file=sys.stderr,
        )
