"""One record file, fitted: the pipeline that ``identify fit``, the survey's workers and the
survey's joint fit share.

:func:`problem_for` reads the record, takes the array angle from its header (checked
against the one asked for), cuts the window, resamples to the model's rate, loads the
finite-element model and builds the :class:`FitProblem`. :func:`fit_record` runs
:func:`identify.fit.run_fit` on it with the files at the edge: the checkpoint after every
iteration, ``fit.json`` and ``fitted_spacecraft.toml`` at the end or on an interruption,
the figures if asked for.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable
from pathlib import Path

from .._errors import UserError
from .._io import OutputLock, probe_write
from .._progress import ProgressMeter, silent
from ._checkpoint import Checkpoint, identity
from ._driver import FitInterrupted, run_fit
from ._options import FitOptions
from ._problem import FitProblem, build_problem
from ._result import FitResult

ANGLE_TOLERANCE_DEG = 1e-6
"""How far an asked-for array angle may lie from the record's header [deg]."""


@dataclasses.dataclass(frozen=True)
class RecordSource:
    """Where a fit's record and model come from: plain values, so that it pickles to a Dask
    worker on this machine or another.

    **Arguments:**

    - `record`: the record's path (``.csv`` or ``.npz``).
    - `window`: ``START:END`` [s] part of the record, or ``None`` for all of it.
    - `fs_model_hz`: the rate the model runs at [Hz]; a record at another rate is
      resampled with an anti-alias filter (``None``: the record's rate).
    - `params`: the finite-element model, the prior's centre: ``nominal``, ``table5`` or
      the path of a spacecraft TOML file (:func:`identify.spacecraft.load_model`).
    - `start`: start values (a ``fit.json`` or a spacecraft TOML), or ``None`` for the
      prior's.
    """

    record: str
    window: str | None = None
    fs_model_hz: float | None = 100.0
    params: str = "nominal"
    start: str | None = None


def fit_angle(record_theta_deg: float, asked_deg: float | None, where: str) -> float:
    """The fit's array angle [deg]: the record's header, checked against `asked_deg` when
    one is given.

    **Raises:** [`identify.UserError`][] when the two differ (field ``theta_deg``)."""
    if asked_deg is not None and abs(record_theta_deg - asked_deg) > ANGLE_TOLERANCE_DEG:
        raise UserError(
            f"{where}: the record was taken at theta = {record_theta_deg:g} deg, the fit asks "
            f"for `theta_deg` {asked_deg:g}",
            source=where,
            field="theta_deg",
        )
    return float(record_theta_deg)


def problem_for(source: RecordSource, opts: FitOptions) -> tuple[FitProblem, FitOptions]:
    """The problem of fitting `source` with `opts`, and `opts` at the record's angle
    (`opts.theta_deg` ``None`` takes the header's; another value must match it).

    **Raises:** [`identify.UserError`][] naming the file and field of a record, model or
    start file that cannot be used."""
    from ..records import read_record, record_for_fit
    from ..spacecraft import load_model, read_start_values

    raw = read_record(source.record)
    theta = fit_angle(raw.theta_deg, opts.theta_deg, raw.name)
    opts = dataclasses.replace(opts, theta_deg=theta)
    record = record_for_fit(raw, window_text=source.window, fs_model_hz=source.fs_model_hz)
    base = load_model(source.params, theta)
    from ..parameters import parameter_set_of

    start = read_start_values(source.start, parameter_set_of(base))
    return build_problem(record, base, opts, start_values=start), opts


def prepare_output_dir(out_dir: Path) -> None:
    """Create ``out_dir`` and make sure files can be written there, before any work.

    **Raises:** [`identify.UserError`][] naming the folder (field ``out``).
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise UserError(f"{out_dir}: exists and is not a folder", source=str(out_dir), field="out")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        err = probe_write(out_dir)  # a file created: right for root too
        if err is not None:
            raise err
    except OSError as e:
        raise UserError(
            f"{out_dir}: cannot write there ({e.strerror or e})", source=str(out_dir), field="out"
        ) from None


def write_result(result: FitResult, problem: FitProblem, out_dir: Path) -> list[Path]:
    """``fit.json`` and ``fitted_spacecraft.toml`` of `result` in `out_dir`."""
    pset = problem.space.pset
    x = [result.parameters[n] for n in pset.names]
    return result.write(out_dir, pset.with_values(problem.space.base, x))


def fit_in_folder(
    problem: FitProblem,
    opts: FitOptions,
    out_dir: Path,
    *,
    resume: bool | None = False,
    progress: ProgressMeter = silent,
    on_start: Callable[[bool], None] | None = None,
) -> FitResult:
    """:func:`identify.fit.run_fit` with its files in `out_dir`: the checkpoint after
    every iteration, ``fit.json`` and ``fitted_spacecraft.toml`` at the end and on an
    interruption (then :class:`identify.fit.FitInterrupted` is raised again).

    `resume`: ``True`` continues from the checkpoint in `out_dir` (a fit without one
    starts afresh; ``FitResult.resumed`` says which; one of another fit is refused);
    ``None`` continues from a checkpoint of this very fit and sets one of other settings
    aside (``checkpoint.json.other``), as a survey's worker does. `on_start`: called
    with whether a checkpoint is continued, before the fit starts.
    """
    out_dir = Path(out_dir)
    prepare_output_dir(out_dir)
    ckpt = None
    if resume is None:
        try:
            ckpt = Checkpoint.read(out_dir, identity(problem, opts), problem.space.pset)
        except UserError:
            os.replace(out_dir / "checkpoint.json", out_dir / "checkpoint.json.other")
    elif resume:
        ckpt = Checkpoint.read(out_dir, identity(problem, opts), problem.space.pset)
    if on_start is not None:
        on_start(ckpt is not None)
    try:
        result = run_fit(
            problem,
            opts,
            checkpoint=ckpt,
            progress=progress,
            on_checkpoint=lambda c: c.write(out_dir),
        )
    except FitInterrupted as e:
        write_result(e.result, problem, out_dir)
        raise
    write_result(result, problem, out_dir)
    return result


def fit_record(
    source: RecordSource,
    opts: FitOptions,
    out_dir: Path,
    *,
    resume: bool | None = False,
    progress: ProgressMeter = silent,
    plots: bool = True,
    on_start: Callable[[bool], None] | None = None,
) -> tuple[FitProblem, FitResult, list[Path]]:
    """Fit the record of `source` with `opts`, with its files in `out_dir`
    (:func:`problem_for`, then :func:`fit_in_folder`, then the figures).

    **Arguments:**

    - `source`, `opts`: what to fit and how (:func:`problem_for`).
    - `out_dir`: the fit's folder (``checkpoint.json``, ``fit.json``,
      ``fitted_spacecraft.toml``, the figures).
    - `resume`, `progress`, `on_start`: as for :func:`fit_in_folder`.
    - `plots`: write the figures (:func:`identify.plot_fit.plot_fit_results`).

    **Returns:** the problem, the result and the files written.

    **Raises:** [`identify.fit.FitInterrupted`][] after writing the best parameters so far;
    the errors of :func:`problem_for` and :func:`identify.fit.run_fit`.
    """
    problem, opts = problem_for(source, opts)
    out_dir = Path(out_dir)
    prepare_output_dir(out_dir)
    # One fit per folder: a second one into it is refused while this one runs.
    with OutputLock(out_dir, "identify fit"):
        result = fit_in_folder(
            problem, opts, out_dir, resume=resume, progress=progress, on_start=on_start
        )
        files = [out_dir / "fit.json", out_dir / "fitted_spacecraft.toml"]
        if plots:
            from ..plot_fit import plot_fit_results

            files += plot_fit_results(problem, result, out_dir)
    return problem, result, files
