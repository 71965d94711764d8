"""The optimisers of a fit behind one protocol, so that one loop drives them all.

A stepper has ``init(u, optimiser) -> state``, ``step(state) -> state``,
``info(state, previous) -> StepInfo`` and ``terminate(info, previous, stopping)``, in the
manner of optimistix's ``init``/``step``/``terminate``; the loop in :mod:`._driver`
does the history, progress, checkpoints and interruption once for all of them.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..models import NonlinearModel
from ..objective import Objective, value_and_grad
from ._lm import LMState, StepAhead, lm_init, lm_step
from ._options import FitOptions, Stopping

INVALID = "step rejected: invalid model (mass matrix not positive definite or solver failure)"


@dataclasses.dataclass
class StepInfo:
    """What the loop records of one iteration."""

    u: np.ndarray
    """The optimiser's point after the iteration (scaled units)."""
    objective: float
    """Objective (data over noise scale plus prior) at ``u``."""
    data_misfit: float
    """``0.5 |r_data|^2`` at ``u`` [-]."""
    accepted: bool
    valid: bool
    """``u`` is a physically valid model that the simulation solved."""
    note: str
    grad_norm: float
    optimiser: dict[str, Any] = dataclasses.field(default_factory=dict)
    """What the checkpoint needs to continue exactly (LM: ``mu``, ``nu`` and, after a
    step, the whole state: residual, Jacobian, cost)."""
    gauss_newton_decrease: float | None = None
    """LM: the decrease of the objective that the undamped Gauss-Newton step from ``u``
    predicts (:func:`gauss_newton_decrease`), for the stopping test; not checkpointed."""


def data_misfit_of(obj: Objective, r) -> float:
    """``0.5 |r_data|^2`` from the stacked residual ``r`` (data part times its noise scale)."""
    rd = np.asarray(r)[: -obj.space.n_free] * float(obj.noise_scale)
    return 0.5 * float(rd @ rd)


class LMStepper:
    """Levenberg-Marquardt (:mod:`._lm`)."""

    converging = ("relative", "gradient", "no further", "predicted")

    def __init__(self, obj: Objective, opts: FitOptions):
        self.obj, self.max_step = obj, opts.lm.max_step
        # The nonlinear model's stage starts near the optimum (after the global or the warm
        # stage), so its proposals are rarely rejected, and its simulation is the dear part
        # of a step: residual and Jacobian in one pass.
        self.jacobian_with_proposal = isinstance(obj.model, NonlinearModel)
        self._ahead: StepAhead | None = None

    def compile_ahead(self, after: LMStepper | None = None) -> None:
        """Start compiling this stage's step in a background thread (:class:`StepAhead`),
        for a stage that runs after other work; with `after`, once that stepper's
        compilation has ended."""
        self._ahead = StepAhead(
            self.obj.stacked,
            self.obj.space.n_free,
            self.max_step,
            self.jacobian_with_proposal,
            after=None if after is None else after._ahead,
        )

    def init(self, u, optimiser: dict[str, Any]) -> LMState:
        saved = optimiser.get("state")
        if saved is not None:
            # The state as the last completed step left it, not recomputed: a Jacobian
            # evaluated by another compiled function can differ in its last bits, and the
            # weak directions of this problem would carry that into the result.
            f64 = jnp.float64
            return LMState(
                u=jnp.asarray(u, dtype=f64),
                r=jnp.asarray(saved["r"], dtype=f64),
                cost=jnp.asarray(saved["cost"], dtype=f64),
                J=jnp.asarray(saved["J"], dtype=f64),
                mu=jnp.asarray(optimiser["mu"], dtype=f64),
                nu=jnp.asarray(optimiser["nu"], dtype=f64),
                ok=jnp.asarray(saved["ok"]),
                accepted=jnp.asarray(True),
                invalid_proposal=jnp.asarray(False),
                grad_norm=jnp.asarray(saved["grad_norm"], dtype=f64),
            )
        # mu and nu as float64 arrays: Python floats would be static under filter_jit and
        # recompile for every value.
        mu0 = jnp.asarray(optimiser["mu"], dtype=jnp.float64)
        nu0 = jnp.asarray(optimiser.get("nu", 2.0), dtype=jnp.float64)
        return lm_init(
            self.obj.stacked,
            jnp.asarray(u),
            mu0,
            nu0,
            self.max_step,
            self._ahead,
            self.jacobian_with_proposal,
        )

    def step(self, s: LMState) -> LMState:
        if self._ahead is not None:
            return self._ahead(s)
        return lm_step(self.obj.stacked, s, self.max_step, self.jacobian_with_proposal)

    def info(self, s: LMState, previous: StepInfo | None) -> StepInfo:
        acc = bool(s.accepted)
        note = lm_note(acc, bool(s.invalid_proposal), previous is None)
        misfit = data_misfit_of(self.obj, s.r) if acc or previous is None else previous.data_misfit
        J, r = np.asarray(s.J), np.asarray(s.r)
        return StepInfo(
            u=np.asarray(s.u),
            objective=float(s.cost),
            data_misfit=misfit,
            accepted=acc,
            valid=bool(s.ok),
            note=note,
            grad_norm=float(s.grad_norm),
            gauss_newton_decrease=gauss_newton_decrease(J, r) if bool(s.ok) else None,
            optimiser={
                "mu": float(s.mu),
                "nu": float(s.nu),
                **(
                    {}
                    if previous is None
                    else {
                        "state": {
                            "r": r.tolist(),
                            "J": J.tolist(),
                            "cost": float(s.cost),
                            "ok": bool(s.ok),
                            "grad_norm": float(s.grad_norm),
                        }
                    }
                ),
            },
        )

    def progress_note(self, info: StepInfo) -> str:
        return f"mu {info.optimiser['mu']:.1e}; {info.note}"

    def terminate(self, info: StepInfo, previous: StepInfo, stopping: Stopping) -> str | None:
        return lm_stop_reason(info, previous, stopping)


def lm_stop_reason(info: StepInfo, previous: StepInfo, stopping: Stopping) -> str | None:
    """Why a Levenberg-Marquardt run stops after the iteration `info` (``None``: go on).
    The one rule of every LM loop (a fit's stages, the survey's joint fit)."""
    prev = previous.objective
    if info.accepted and (prev - info.objective) <= stopping.ftol * prev:
        return f"relative decrease {(prev - info.objective) / prev:.2e} <= ftol {stopping.ftol:g}"
    if info.grad_norm <= stopping.gtol:
        return f"gradient {info.grad_norm:.2e} <= gtol {stopping.gtol:g}"
    if info.optimiser["mu"] > 1e8:
        return "no further decrease possible (damping limit)"
    # MINPACK's test, on the undamped step: a rejected step at a point from which
    # Gauss-Newton itself predicts less than ftol is at the minimum to that tolerance
    # (what is left is the rounding of the model, and growing the damping from a small
    # value would take many iterations to say so).
    gn = info.gauss_newton_decrease
    rejected = not info.accepted and info.note != INVALID
    if rejected and info.valid and gn is not None and gn <= stopping.ftol * prev:
        return (
            f"predicted relative decrease {gn / prev:.2e} <= ftol {stopping.ftol:g} "
            "(Gauss-Newton; step rejected)"
        )
    return None


def lm_note(accepted: bool, invalid_proposal: bool, first: bool) -> str:
    """The history's note on an LM iteration."""
    if first:
        return "start"
    if accepted:
        return "step accepted"
    return INVALID if invalid_proposal else "step rejected: no decrease"


def gauss_newton_decrease(J: np.ndarray, r: np.ndarray) -> float:
    """The decrease of ``0.5 |r|^2`` that the undamped Gauss-Newton step from (J, r)
    predicts: ``0.5 |J d|^2`` with ``d`` the least-squares solution of ``J d = -r``."""
    d = np.linalg.lstsq(J, -r, rcond=None)[0]
    return float(0.5 * np.sum((J @ d) ** 2))


@dataclasses.dataclass
class OptaxState:
    u: Any
    opt_state: Any
    value: float
    grad: Any
    accepted: bool
    note: str


class OptaxStepper:
    """optax L-BFGS (zoom line search) or Adam (clipped) on ``0.5 |r|^2``; gradients in
    reverse mode where the model allows it, else forward mode."""

    converging = ("relative", "gradient")

    def __init__(self, obj: Objective, opts: FitOptions):
        import optax

        self.obj, self.method = obj, opts.method

        def make_value(forward_mode):
            def value(x):
                r, ok = obj.stacked(x, forward_mode=forward_mode)
                return jnp.where(ok, 0.5 * jnp.sum(r**2), jnp.inf)

            return value

        value = make_value(False)
        if opts.method == "adam":
            self.opt = optax.chain(
                optax.clip_by_global_norm(10.0), optax.adam(opts.optax.learning_rate)
            )
        else:
            self.opt = optax.lbfgs()
        self.vg = jax.jit(value_and_grad(obj, make_value))
        opt, vg, method = self.opt, self.vg, self.method

        # One update from the value and gradient at ``x`` (carried from the last step),
        # then both at the new point: one value and gradient per iteration (plus the line
        # search's values).
        @jax.jit
        def _step(x, st, v, g):
            if method == "adam":
                upd, st = opt.update(g, st, x)
            else:
                upd, st = opt.update(g, st, x, value=v, grad=g, value_fn=value)
            x_new = optax.apply_updates(x, upd)
            v_new, g_new = vg(x_new)
            return x_new, st, v_new, g_new

        self._step = _step

    def init(self, u, optimiser: dict[str, float]) -> OptaxState:
        u = jnp.asarray(u)
        v, g = self.vg(u)
        return OptaxState(u, self.opt.init(u), float(v), g, True, "start")

    def step(self, s: OptaxState) -> OptaxState:
        x_new, st_new, v, g = self._step(s.u, s.opt_state, jnp.asarray(s.value), s.grad)
        v_new = float(v)
        if not math.isfinite(v_new):
            return OptaxState(s.u, self.opt.init(s.u), s.value, s.grad, False, INVALID)
        return OptaxState(x_new, st_new, v_new, g, True, "step")

    def info(self, s: OptaxState, previous: StepInfo | None) -> StepInfo:
        valid = math.isfinite(s.value)
        if s.accepted and valid:
            misfit = float(self.obj.data_misfit(s.u)[0])
        else:
            misfit = previous.data_misfit if previous else math.nan
        return StepInfo(
            u=np.asarray(s.u),
            objective=s.value,
            data_misfit=misfit,
            accepted=s.accepted,
            valid=valid,
            note=s.note,
            grad_norm=float(jnp.max(jnp.abs(s.grad))),
        )

    def progress_note(self, info: StepInfo) -> str:
        return info.note

    def terminate(self, info: StepInfo, previous: StepInfo, stopping: Stopping) -> str | None:
        prev = previous.objective
        if (
            self.method == "lbfgs"
            and info.accepted
            and abs(prev - info.objective) <= stopping.ftol * abs(prev)
        ):
            return f"relative change <= ftol {stopping.ftol:g}"
        if info.grad_norm <= stopping.gtol:
            return f"gradient {info.grad_norm:.2e} <= gtol {stopping.gtol:g}"
        return None


def stepper_for(obj: Objective, opts: FitOptions, method: str):
    """The stepper of ``method`` on ``obj``."""
    return LMStepper(obj, opts) if method == "lm" else OptaxStepper(obj, opts)
