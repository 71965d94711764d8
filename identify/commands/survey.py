"""``identify survey``: fit many records, each at its own array angle, and jointly."""

from __future__ import annotations

import dataclasses
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

from identify._errors import UserError
from identify.commands import _args
from identify.commands.fit import add_fit_options, check_fit_memory, options_from_args


def register(subparsers) -> None:
    p = _args.command(
        subparsers,
        "survey",
        theta=False,
        help="fit many records, each at the array angle in its header, in parallel (Dask); "
        "optionally jointly across the angles",
        description="Fits every RECORD as `identify fit` would (same options), at the "
        "angle in its header, on Dask workers: a local cluster of one process per core, or "
        "the cluster at --scheduler. Writes survey.csv and survey.json (a row per record), "
        "each record's fit in OUT/records/<name>/, and a figure per coefficient against the "
        "angle with Tadikonda's Table 5 marked. --joint then fits all records in one "
        "objective with the parameters of --joint-shared shared and those of "
        "--joint-fourier expanded in the angle.",
    )
    p.add_argument("records", nargs="+", metavar="RECORD", help="records (.csv/.npz)")
    p.add_argument("--out", metavar="DIR", help="output folder (default runs/survey_<time>)")
    add_fit_options(p)
    p.add_argument(
        "--workers",
        type=_args.positive_count,
        metavar="N",
        help="local worker processes (default: one per core, at most one per record)",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="an existing Dask scheduler (e.g. tcp://host:8786, or one started by "
        "dask-jobqueue); its workers must see the records and --out at the same paths",
    )
    p.add_argument(
        "--joint", action="store_true", help="after the per-record fits, fit all records jointly"
    )
    p.add_argument(
        "--joint-shared",
        default="f_T1_hz",
        metavar="LIST",
        help="parameters with one value for all records (default f_T1_hz; 'none' for none)",
    )
    p.add_argument(
        "--joint-fourier",
        default="none",
        metavar="LIST",
        help="parameters expanded in a Fourier series of the array angle, e.g. h_IP1,alpha_IP1.z "
        "(default none)",
    )
    p.add_argument(
        "--fourier-order",
        type=_args.count,
        default=1,
        metavar="K",
        help="order of the series (2K+1 coefficients each; default 1)",
    )
    p.add_argument(
        "--joint-max-iter",
        type=_args.count,
        default=100,
        metavar="N",
        help="iteration limit of the joint fit (default 100)",
    )
    p.add_argument(
        "--resume", action="store_true", help="keep the finished records of the survey in --out"
    )
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=run, theta=None)


def _names(text: str, field: str, pset=None) -> tuple[str, ...]:
    from identify.parameters import expand_names

    return () if text.strip().lower() == "none" else expand_names(text, field=field, pset=pset)


def run(args) -> int:
    from identify.records import read_record
    from identify.spacecraft import parameter_set_for
    from identify.survey import JointSpec

    t0 = time.perf_counter()
    pset = parameter_set_for(args.params)
    opts = options_from_args(args, pset=pset)
    spec = None
    if args.joint:
        spec = JointSpec(
            shared=_names(args.joint_shared, "shared", pset),
            fourier=_names(args.joint_fourier, "fourier", pset),
            order=args.fourier_order,
            max_iter=args.joint_max_iter,
        )
        outside = [n for n in (*spec.shared, *spec.fourier) if n not in opts.free]
        if outside:
            raise UserError(
                f"--joint-shared/--joint-fourier: {', '.join(outside)} not among --free",
                source="--joint-shared",
            )
    import os

    paths = [Path(r) for r in args.records]
    cores = os.cpu_count() or 1
    n_local = min(args.workers or cores, cores, len(paths))
    if args.workers and args.workers > n_local and not args.scheduler:
        # More processes than cores or records only compete for them.
        print(
            f"note: --workers {args.workers} lowered to {n_local} (one per core, at most one "
            f"per record: {cores} cores, {len(paths)} records)",
            file=sys.stderr,
        )
        args.workers = n_local
    seen: dict[str, Path] = {}
    for p in paths:
        # Every record is read and its fit's memory estimated before any work: a bad
        # record, or one too large for a worker's share of the memory, is named now.
        raw = read_record(p)
        check_fit_memory(raw, args, opts, share=1 if args.scheduler else n_local, label=str(p))
        key = str(p.resolve())
        if key in seen:
            raise UserError(f"{p}: given twice", source=str(p))
        seen[key] = p
    out = (
        Path(args.out)
        if args.out
        else Path("runs") / ("survey_" + datetime.now(UTC).strftime("%Y%m%dT%H%M%S"))
    )
    from identify.fit import prepare_output_dir

    prepare_output_dir(out)
    from identify._io import OutputLock

    # One survey per folder: a second one into it is refused while this one runs.
    with OutputLock(out, "identify survey"):
        return _survey(args, opts, spec, paths, n_local, out, t0)


def _survey(args, opts, spec, paths, n_local, out: Path, t0: float) -> int:
    """The survey of `paths` into `out`, once the folder is this run's (:func:`run`)."""
    from identify.fit import RecordSource
    from identify.survey import RecordTask, SurveyInterrupted, run_survey

    names = _folder_names(paths)
    tasks = [
        RecordTask(
            # Absolute paths: a cluster's workers need not share this process's folder.
            source=RecordSource(
                record=str(p.resolve()),
                window=args.window,
                fs_model_hz=args.fs_model,
                params=_absolute_model(args.params),
                start=str(Path(args.start).resolve()) if args.start else None,
            ),
            out_dir=str((out / "records" / name).resolve()),
            options=opts,
            plots=not args.no_plots,
        )
        for p, name in zip(paths, names)
    ]
    meta = {
        "command": "identify survey " + " ".join(sys.argv[2:])
        if sys.argv[1:2] == ["survey"]
        else None,
        "started_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "options": {
            "free": list(opts.free),
            "method": opts.method,
            "model": opts.model,
            "loss": opts.loss,
            "global_search": opts.global_search.enabled,
            "warm_start": opts.uses_warm_start,
            "window": args.window,
            "fs_model_hz": args.fs_model,
        },
    }
    where = (
        f"the Dask cluster at {args.scheduler}" if args.scheduler else f"{n_local} local worker(s)"
    )
    print(
        f"survey of {len(tasks)} records on {where}: {opts.method}, {opts.model} model; "
        f"output in {out}",
        file=sys.stderr,
    )

    bar = _args.flag_progress("records", enabled=not args.quiet)
    try:
        run_ = run_survey(
            tasks,
            out,
            workers=args.workers,
            scheduler=args.scheduler,
            resume=args.resume,
            meta=meta,
            progress=bar,
        )
    except SurveyInterrupted as e:
        ok = sum(r.get("status") == "ok" for r in e.rows)
        print(
            f"interrupted ({e.signal_name}): {ok} finished records in {out / 'survey.csv'}; "
            f"the running fits keep their checkpoints: continue with --resume --out {out} "
            "and the same records",
            file=sys.stderr,
        )
        return 143 if e.signal_name == "SIGTERM" else 130
    if run_.skipped:
        print(f"--resume: kept {len(run_.skipped)} finished records", file=sys.stderr)
    rows = run_.rows
    joint = None
    if spec is not None:
        joint = _joint(rows, tasks, opts, spec, out, quiet=args.quiet)
    if not args.no_plots:
        from identify.survey import plot_survey

        for f in plot_survey(rows, out, joint, params=tasks[0].source.params if tasks else None):
            print(f"wrote {f}", file=sys.stderr)
    _summary(rows, out, time.perf_counter() - t0, run_.workers, joint)
    return 0 if all(r.get("status") == "ok" for r in rows) else 1


def _absolute_model(params: str) -> str:
    return params if params in ("nominal", "table5") else str(Path(params).resolve())


def _joint(rows, tasks, opts, spec, out: Path, *, quiet: bool):
    from identify._io import write_json_atomic
    from identify.fit import problem_for
    from identify.survey import joint_fit

    by_record = {r["record"]: r for r in rows}
    used, problems, fitted = [], [], []
    for t in tasks:
        r = by_record.get(t.record)
        if r is None or r.get("status") != "ok":
            continue
        problem, _ = problem_for(t.source, opts)
        problems.append(problem)
        fitted.append(r)
        used.append(t.record)
    left = len(rows) - len(used)
    print(
        f"joint fit of {len(used)} records"
        + (f" ({left} failed records left out)" if left else ""),
        file=sys.stderr,
    )

    progress = _args.flag_progress("iter", enabled=not quiet)
    joint = joint_fit(problems, fitted, spec, progress=progress)
    joint = dataclasses.replace(joint, record_paths=tuple(used))
    write_json_atomic(out / "joint.json", joint.to_json())
    _write_joint_csv(joint, out / "joint.csv")
    print(f"wrote {out / 'joint.json'}, {out / 'joint.csv'}", file=sys.stderr)
    return joint


def _write_joint_csv(joint, path: Path) -> None:
    from identify._io import write_csv_atomic
    from identify.parameters import NAMES

    rows = [r.to_json() for r in joint.per_record]
    # The parameter set's names, in its order, as the joint fit wrote them.
    names = list(joint.per_record[0].values) if rows else list(NAMES)
    cols = ["record", "theta_deg", *(c for n in names for c in (n, f"{n}_se"))]
    write_csv_atomic(path, cols, rows)


def _folder_names(paths: list[Path]) -> list[str]:
    """A folder name per record: its file name without suffix, numbered where two agree."""
    stems = [p.stem for p in paths]
    return [s if stems.count(s) == 1 else f"{s}_{i}" for i, s in enumerate(stems)]


def _summary(rows, out: Path, wall_s: float, workers: int, joint) -> None:
    ok = [r for r in rows if r.get("status") == "ok"]
    failed = [r for r in rows if r.get("status") != "ok"]
    print(
        f"survey: {len(ok)} of {len(rows)} records fitted in {wall_s:.1f} s on {workers} "
        f"worker(s); {sum(1 for r in ok if r.get('adequate') is False)} not adequate",
        file=sys.stderr,
    )
    for r in failed:
        print(f"  failed: {r['record']}: {_args.flag_text(str(r.get('error')))}", file=sys.stderr)
    ok.sort(key=lambda r: r["theta_deg"])
    if ok:
        # The parameter set's names, in its order, as the rows hold them.
        names = [k for k in ok[0] if f"{k}_identifiable" in ok[0]]
        w = max(12, *(len(n) + 1 for n in names))
        head = f"{'parameter':<{w}}" + "".join(f"{r['theta_deg']:>12g}" for r in ok[:8])
        print(
            head
            + (
                "  (first 8 records by angle; * not identifiable)"
                if len(ok) > 8
                else "  (* not identifiable)"
            ),
            file=sys.stderr,
        )
        for n in names:
            cells = "".join(
                f"{r[n]:11.4f}{' ' if r.get(f'{n}_identifiable') else '*'}" for r in ok[:8]
            )
            print(f"{n:<{w}}{cells}", file=sys.stderr)
    if joint is not None:
        lr = joint.likelihood_ratio
        p = lr.tail_probability
        print(
            f"joint fit: objective {joint.objective:.6g} in {joint.iterations} iterations "
            f"({joint.stop_reason}); likelihood ratio {lr.statistic:.3g} on {lr.dof} "
            f"degrees of freedom" + (f", tail probability {p:.3g}" if p is not None else ""),
            file=sys.stderr,
        )
        for c in joint.coefficients:
            if c.shared is not None:
                e = c.shared
                print(f"  {c.name} ({c.kind}): {e.value:.6g} +- {e.se:.3g}", file=sys.stderr)
            else:
                parts = ", ".join(f"{k} {e.value:.5g} +- {e.se:.2g}" for k, e in c.series)
                print(f"  {c.name} ({c.kind}): {parts}", file=sys.stderr)
    print(f"results: {out / 'survey.csv'}, {out / 'survey.json'}", file=sys.stderr)
