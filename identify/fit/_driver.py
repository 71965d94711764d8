"""The fit: the global stage, the linear warm stage, the main stage, the results.

:func:`run_fit` is computation only: it reads and writes no files. One loop
(:func:`_Fit._stage`) drives every optimiser through the protocol of :mod:`._steppers`
and, after every iteration, records the history and hands the progress and a
:class:`Checkpoint` to the caller's callbacks. Ctrl-C (and SIGTERM, which the CLI turns
into :class:`identify._errors.Terminated`) raises :class:`FitInterrupted` with the best
parameters found so far; a fit given the last checkpoint continues from it and ends where
the uninterrupted fit ends. Files (``fit.json``, ``checkpoint.json``) are written at the
edge, by :func:`identify.fit.fit_record` and the command line.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import jax.numpy as jnp
import numpy as np

from .._errors import FitFailed, Terminated, UserError
from .._progress import ProgressMeter, silent
from .._signals import call_interruptibly
from ..losses import step_rate_of
from ..models import LinearModel, NonlinearModel
from ..parameters import ParameterValues
from ._checkpoint import Checkpoint, check_point, identity
from ._global import GlobalPlan, ends_disagree, global_search
from ._options import FitOptions
from ._problem import FitProblem, with_model
from ._reports import Interruption, Iteration, WarmStartReport
from ._result import FitResult
from ._steppers import StepInfo, stepper_for
from ._uncertainty import Uncertainty, uncertainty


class FitInterrupted(Exception):
    """The fit was interrupted; ``result`` holds the best state so far (also written)."""

    def __init__(self, result: FitResult, signal_name: str = "SIGINT"):
        super().__init__(f"interrupted by {signal_name}")
        self.result = result
        self.signal_name = signal_name


def _best_f_text(report) -> str:
    """``f_T1 = 0.1234 Hz, `` of the global stage's best basin (its profiled frequency),
    or nothing for a set without frequencies."""
    named = [(k, v) for k, v in report.best_values.items() if k.endswith("_hz")]
    if not named:
        return ""
    k, v = named[0]
    return f"{k.removesuffix('_hz')} = {v:.4f} Hz, "


def no_checkpoints(ckpt: Checkpoint) -> None:
    """The default ``on_checkpoint``: keep none."""


def run_fit(
    problem: FitProblem,
    opts: FitOptions,
    *,
    checkpoint: Checkpoint | None = None,
    progress: ProgressMeter = silent,
    on_checkpoint: Callable[[Checkpoint], None] = no_checkpoints,
) -> FitResult:
    """Fit `problem` (computation only: nothing is read or written).

    **Arguments:**

    - `problem`: from [`identify.fit.build_problem`][].
    - `opts`: the fit's settings (the same as `problem` was built with).
    - `checkpoint`: a checkpoint of this very fit to continue from (``FitResult.resumed``
      says one was given); read it with [`identify.fit.Checkpoint.read`][], which checks
      that it belongs to ``identity(problem, opts)``.
    - `progress`: a :class:`identify.ProgressMeter`: ``update(iteration, iteration
      limit, text)`` after every iteration (the text holds the data misfit, its
      reduction from the start and what the step did), ``message(text)`` for the stages'
      announcements (default: none).
    - `on_checkpoint`: called with the :class:`Checkpoint` after every iteration (write it
      to continue an interrupted fit later).

    **Returns:** the [`identify.fit.FitResult`][].

    **Raises:** [`identify.fit.FitInterrupted`][] on Ctrl-C or SIGTERM, with the best
    state so far; [`identify.FitFailed`][] when the model is invalid at the start point.
    """
    ident = identity(problem, opts)
    fit = _Fit(problem, opts, ident, progress, checkpoint, on_checkpoint)
    return fit.run()


class _Fit:
    def __init__(self, problem, opts, ident, progress, ckpt, on_checkpoint):
        self.problem, self.opts, self.on_checkpoint = problem, opts, on_checkpoint
        self.ident, self.progress, self.ckpt = ident, progress, ckpt
        pset = problem.space.pset
        self.history: list[Iteration] = (
            [Iteration.from_json(h) for h in ckpt.history] if ckpt else []
        )
        self.warm: WarmStartReport | None = (
            WarmStartReport.from_json(ckpt.warm_start, pset) if ckpt and ckpt.warm_start else None
        )
        self.glob = ckpt.global_search if ckpt else None
        self.misfit0 = ckpt.initial_misfit if ckpt else math.nan
        self.best_u = np.asarray(ckpt.best_u) if ckpt else None
        self.best_misfit = math.nan
        self.best_objective = ckpt.best_objective if ckpt else None
        # "start" until a stage begins (the start misfit), "global" during the global
        # stage: what an interruption reports; checkpoints are written from "warm" on.
        self.stage_name = ckpt.stage if ckpt else "start"
        self._max_iter = opts.stopping.max_iter
        self.checkpointed = ckpt is not None
        self.J = None
        self.t0 = time.perf_counter()

    # ---- the whole fit

    def run(self) -> FitResult:
        obj = self.problem.objective
        if obj.extended:
            self.progress.message(
                f"nonlinear model: the first {obj.nonlinear_window_s:g} s integrated, extended "
                f"over {obj.duration_s:g} s (flexjax.extended_response; `nonlinear_window_s`)"
            )
        try:
            reason, converged = self._run_stages()
        except KeyboardInterrupt as e:
            name = "SIGTERM" if isinstance(e, Terminated) else "SIGINT"
            raise FitInterrupted(self._interrupted_result(name), name) from None
        u = jnp.asarray(self.best_u)
        self.progress.message(f"{reason}; computing the standard errors (200 noise draws)")
        try:
            final = float(self.problem.objective.data_misfit(u)[0])
            glob = self.glob
            spread = glob.equivalent.spread if glob else None
            batch = glob.grid_points * glob.starts_per_point if glob else 1
            unc = call_interruptibly(
                uncertainty, self.problem, u, self.J, equivalent_spread=spread, profile_batch=batch
            )
        except KeyboardInterrupt as e:
            name = "SIGTERM" if isinstance(e, Terminated) else "SIGINT"
            raise FitInterrupted(self._interrupted_result(name), name) from None
        return self._result(u, final, converged, reason, unc)

    def _run_stages(self) -> tuple[str, bool]:
        obj, opts, ck = self.problem.objective, self.opts, self.ckpt
        n = self.problem.space.n_free
        u = jnp.asarray(ck.u) if ck else jnp.zeros(n)
        main = stepper_for(obj, opts, opts.method)
        stages = (["warm"] if opts.uses_warm_start else []) + ["main"]
        if ck and ck.stage == "main":
            stages = ["main"]
        warm = stepper_for(with_model(obj, LinearModel()), opts, "lm") if "warm" in stages else None
        # The global stage's start points first: small programs compiled while a large
        # compilation is in flight wait behind it. Then the steps of the warm stage and
        # of the main stage compile on the second core while the start misfit and the
        # global stage run on the first.
        # A checkpoint of stage "global" continues the global stage after its last chunk.
        in_global = ck is not None and ck.stage == "global"
        fresh = ck is None or in_global
        plan = GlobalPlan(obj, opts) if fresh and opts.global_search.enabled else None
        if warm is not None:
            warm.compile_ahead()
        if hasattr(main, "compile_ahead"):
            main.compile_ahead(after=warm)
        if not ck:
            m0, ok0 = call_interruptibly(obj.data_misfit, u)
            if not bool(ok0):
                raise FitFailed(
                    f"the {obj.model.name} model is invalid at the start point (theta = "
                    f"{opts.theta_deg:g} deg): its mass matrix is not positive definite or the "
                    "simulation failed; check `start`/`params` and `theta_deg`"
                )
            self.misfit0 = float(m0)
        if fresh:
            if opts.global_search.enabled:
                g = opts.global_search
                self.progress.message(
                    f"global stage: {g.grid} f_T1 values x {g.starts} starts "
                    "(frozen linear model, line spectrum)"
                )
                self.stage_name = "global"
                finished = _global_chunks(ck, plan) if in_global else None
                if finished is not None:
                    self.progress.message(
                        f"global stage: {finished.rows} of {2 * plan.rows} fits taken from "
                        "the checkpoint"
                    )
                # (The checkpoint's point is the start: the global stage's best is none.)
                self.best_u = None
                # Every chunk's compiled call is interruptible on its own, and each
                # finished chunk is checkpointed (stage "global"), from this thread.
                u, self.glob = global_search(
                    obj, opts, plan, finished=finished, on_chunk=self._global_checkpoint
                )
                b = self.glob
                runner = b.runner_up_objective
                self._update(
                    0,
                    float(obj.data_misfit(u)[0]),
                    f"global stage: best basin {_best_f_text(b)}"
                    f"reached by {b.reached_best} of {b.fits} fits"
                    + (
                        f"; runner-up objective {runner / b.best_objective:.3g}x the best"
                        if runner
                        else ""
                    ),
                )
        if fresh:
            # The start misfit and the global stage are done: an interruption from here on
            # resumes at the first local stage (a checkpoint of stage "start").
            self._checkpoint(u, 0, {}, stage="start")
        reason = "iteration limit"
        for stage in stages:
            resume = ck if ck and ck.stage == stage else None
            if stage == "warm":
                state, info, reason = self._stage(
                    warm,
                    warm.obj,
                    "warm",
                    u,
                    opts.warm_start.max_iter,
                    {"mu": opts.lm.mu0},
                    resume,
                )
                u = state.u
                self.warm = WarmStartReport(
                    parameters=self.problem.space.named(u),
                    # From the stage's own last residual: a separate evaluation would
                    # compile the linear model's output for this one number.
                    data_misfit_linear_model=info.data_misfit,
                    iterations=sum(1 for h in self.history if h.stage == "warm") - 1,
                    stop_reason=reason,
                    final_mu=float(info.optimiser["mu"]),
                )
                # The main stage starts with the damping the warm stage ended with: it is
                # already near the optimum, and a large damping would crawl along the weak
                # directions. Checkpointed now, so that a resume never re-enters the warm stage.
                self.stage_name = "main"
                self.best_u, self.best_objective = np.asarray(u), None
                self._checkpoint(u, 0, {"mu": 10 * self.warm.final_mu})
                ck = None
            else:
                mu0 = opts.lm.mu0
                if self.warm:
                    mu0 = 10 * self.warm.final_mu
                elif isinstance(obj.model, NonlinearModel) and self.glob is not None:
                    # On the nonlinear model only (``benchmarks/recovery.py
                    # --compare-warm`` pairs the two starts). On the linear model the same
                    # start left recovery fits at the iteration limit (lower misfits, but
                    # not converged), so it keeps mu0 there.
                    mu0 = min(opts.lm.mu0, 10 * self.glob.best_mu)
                state, info, reason = self._stage(
                    main,
                    obj,
                    "main",
                    u,
                    opts.stopping.max_iter,
                    {"mu": mu0},
                    resume,
                )
                if opts.method == "lm":
                    self.J = np.asarray(state.J)
        # A non-finite misfit is never converged (a record beyond float64's range).
        converged = (
            reason.startswith(main.converging) and info.valid and math.isfinite(info.data_misfit)
        )
        # A start already at the minimum is converged when the gradient or Gauss-Newton's
        # predicted decrease says so; with no step accepted, any other reason means that
        # every proposal was invalid or raised the misfit.
        accepted = any(h.accepted for h in self.history if h.iteration > 0)
        at_minimum = reason.startswith(("gradient", "predicted relative decrease"))
        if converged and not accepted and not at_minimum:
            converged = False
            reason = "no step accepted: every proposal was an invalid model or raised the misfit"
        return reason, converged

    # ---- one stage

    def _stage(self, stepper, obj, stage, u, max_iter, optimiser, resume):
        opts = self.opts
        tag = f"{stage} ({obj.model.name} model)"
        self.stage_name = stage
        self._max_iter = max_iter
        it = 0
        if resume is not None:
            check_point(obj, resume)  # the saved state is the model's at its point
            u, it, optimiser = jnp.asarray(resume.u), resume.iteration, resume.optimiser
        state = call_interruptibly(stepper.init, u, optimiser)
        info = stepper.info(state, None)
        self._track_best(info)
        if not any(h.stage == stage for h in self.history):
            self._record(it, info, f"start {tag}", stage, obj.model.name)
            self._checkpoint(info.u, it, info.optimiser or optimiser)
            self._update(it, info.data_misfit, f"start {tag}")
        reason = "iteration limit"
        if resume is not None and resume.stop_reason:
            # Not the checkpoint's word: the stop derived again from the saved state with
            # this stage's own rule (a stage whose state says go on goes on).
            stop = _stop_again(stepper, info, resume, opts.stopping)
            if stop:
                return state, info, stop
        while it < max_iter:
            it += 1
            previous = info
            state = call_interruptibly(stepper.step, state)
            info = stepper.info(state, previous)
            self._record(it, info, info.note, stage, obj.model.name)
            self._track_best(info)
            stop = stepper.terminate(info, previous, opts.stopping)
            self._checkpoint(info.u, it, info.optimiser, stop_reason=stop)
            self._update(it, info.data_misfit, f"{tag}: {stepper.progress_note(info)}")
            if stop:
                reason = stop
                break
        return state, info, reason

    def _update(self, it: int, misfit: float, note: str) -> None:
        ratio = self.misfit0 / misfit if misfit > 0 else math.inf
        self.progress.update(
            it, self._max_iter, f"misfit {misfit:.4e}  (/{ratio:.3g} of start)  {note}"
        )

    def _record(self, it, info: StepInfo, note, stage, model):
        mu = info.optimiser.get("mu") if it > 0 else None
        self.history.append(
            Iteration(
                iteration=it,
                objective=float(info.objective),
                data_misfit=float(info.data_misfit),
                accepted=bool(info.accepted),
                note=note,
                stage=stage,
                model=model,
                mu=None if mu is None else float(mu),
            )
        )

    def _track_best(self, info: StepInfo):
        if info.valid and (self.best_objective is None or info.objective <= self.best_objective):
            self.best_u, self.best_objective = np.asarray(info.u), info.objective
            self.best_misfit = info.data_misfit

    def _global_checkpoint(self, ends, chunks_done: int) -> None:
        """The checkpoint after a chunk of the global stage: the end points of its finished
        chunks, at the fit's start."""
        n = self.problem.space.n_free
        self._checkpoint(np.zeros(n), chunks_done, {}, stage="global", global_chunks=ends)

    def _checkpoint(self, u, it, optimiser, stop_reason=None, stage=None, global_chunks=None):
        best = np.asarray(self.best_u if self.best_u is not None else u)
        self.checkpointed = True
        ckpt = Checkpoint(
            identity=self.ident,
            stage=stage or self.stage_name,
            iteration=it,
            u=np.asarray(u).tolist(),
            best_u=best.tolist(),
            best_objective=self.best_objective,
            best_parameters=self.problem.space.pset.values_to_nested(
                self.problem.space.as_dict(jnp.asarray(best))
            ),
            initial_misfit=self.misfit0,
            history=[h.to_json() for h in self.history],
            optimiser=dict(optimiser),
            warm_start=self.warm.to_json(self.problem.space.pset) if self.warm else None,
            global_search=self.glob,
            stop_reason=stop_reason,
            global_chunks=global_chunks,
        )
        self.on_checkpoint(ckpt)

    # ---- results

    def _result(self, u, final, converged, reason, unc: Uncertainty, interrupted=None):
        p, opts = self.problem, self.opts
        return FitResult(
            theta_deg=float(opts.theta_deg),
            record=str(p.record.path) if p.record.path else None,
            model=opts.model,
            method=opts.method,
            free=tuple(p.space.free),
            parameter_set=p.space.pset,
            parameters=p.space.named(u),
            initial_parameters=ParameterValues.of(p.initial_values),
            prior_parameters=ParameterValues.of(p.prior_values),
            uncertainty=unc,
            initial_misfit=self.misfit0,
            final_misfit=final,
            converged=bool(converged),
            stop_reason=reason,
            interrupted=interrupted,
            wall_s=time.perf_counter() - self.t0,
            prior_width=float(opts.prior_width),
            sim_duration_s=float(p.objective.duration_s),
            nonlinear_window_s=(
                float(p.objective.nonlinear_window_s) if p.objective.extended else None
            ),
            history=tuple(self.history),
            warm_start=self.warm,
            global_search=self.glob,
            loss=opts.loss,
            step_rate_hz=float(p.objective.lines.step_rate_hz) if p.objective.lines else None,
            model_step_rate_hz=step_rate_of(p.space.base),
            resumed=self.ckpt is not None,
        )

    def _interrupted_result(self, signal_name: str) -> FitResult:
        u = jnp.asarray(result_u(self))
        misfit = self.best_misfit if math.isfinite(self.best_misfit) else self.misfit0
        stage = self.stage_name
        model = {"warm": "linear", "global": "frozen", "start": self.opts.model}.get(
            stage, self.opts.model
        )
        return self._result(
            u,
            misfit,
            False,
            f"interrupted by {signal_name} "
            + (
                "while computing the start misfit"
                if stage == "start"
                else f"in the {stage} stage ({model} model)"
            )
            + (
                "; continue with `resume`"
                if self.checkpointed
                else "; no checkpoint yet (the first is written when the global stage's "
                "first chunk of fits ends, or before the local stages): run the fit again"
            ),
            Uncertainty.unavailable(
                self.problem.space.free,
                "interrupted: standard errors are computed when a fit ends"
                + ("; continue with `resume`" if self.checkpointed else ""),
                self.problem.space.names,
            ),
            interrupted=Interruption(
                signal=signal_name, stage=stage, model=model, resumable=self.checkpointed
            ),
        )


def _stop_again(stepper, info: StepInfo, ckpt: Checkpoint, stopping) -> str | None:
    """Why the stage stops at the checkpoint `ckpt`, by the stepper's own rule from the
    state it saved (`info`, from ``stepper.init``) and its history (the last iteration's
    ``accepted`` and ``note``, the objective before it); ``None``: the stage goes on."""
    import dataclasses

    inputs = ckpt.stop_inputs()
    if inputs is None or inputs[1] is None:
        return None
    last, previous_objective = inputs
    now = dataclasses.replace(info, accepted=bool(last["accepted"]), note=str(last["note"]))
    before = dataclasses.replace(info, objective=float(previous_objective))
    return stepper.terminate(now, before, stopping)


def _global_chunks(ckpt: Checkpoint, plan: GlobalPlan):
    """The end points a checkpoint of stage ``global`` holds, checked against the stage's
    plan: whole chunks, as many rows as its ``iteration`` chunks have.

    **Raises:** [`identify.UserError`][] naming the file and the field."""
    ends = ckpt.global_chunks
    want = plan.rows_done(ckpt.iteration)
    if ckpt.iteration > 2 * plan.chunks or ends.rows != want:
        source = getattr(ckpt, "source", "checkpoint.json")
        raise UserError(
            f"{source}: field 'global_chunks': expected the end points of "
            f"{ckpt.iteration} whole chunks of the global stage ({want} fits of "
            f"{2 * plan.rows} in chunks of {plan.chunk}), got {ends.rows}; drop `resume` to "
            "start afresh, or use another `out_dir`",
            source=source,
            field="global_chunks",
        )
    wrong = ends_disagree(plan, ends)
    if wrong is not None:
        source = getattr(ckpt, "source", "checkpoint.json")
        field, expected = wrong
        raise UserError(
            f"{source}: field 'global_chunks.{field}': expected {expected}: the checkpoint "
            "is not of its own end points; drop `resume` to start afresh, or use another "
            "`out_dir`",
            source=source,
            field=f"global_chunks.{field}",
        )
    return ends


def result_u(fit: _Fit) -> np.ndarray:
    """The best point so far (the start while no iteration has completed)."""
    if fit.best_u is not None:
        return fit.best_u
    return np.zeros(fit.problem.space.n_free)
