"""Settings of a fit, one Module per concern; :class:`FitOptions` composes them.

Every field is checked when the Module is built (``__check_init__``): a non-finite or
out-of-range setting raises :class:`identify.UserError` naming the field.
"""

from __future__ import annotations

import math

import equinox as eqx

import flexjax as fj

from .._errors import UserError
from ..objective import MODELS

METHODS = ("lm", "lbfgs", "adam")
"""``lm``: Levenberg-Marquardt (default); ``lbfgs``: optax L-BFGS; ``adam``: optax Adam."""


def _check(cond: bool, field: str, expected: str, value) -> None:
    if not cond:
        raise UserError(f"`{field}`: expected {expected}, got {value!r}", field=field)


def _finite(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def _whole(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


class Stopping(eqx.Module):
    """When an optimisation stage stops."""

    max_iter: int = 10
    """Iteration limit of the main stage."""
    ftol: float = 1e-4
    """Stop when an accepted step lowers the objective by less than this fraction."""
    gtol: float = 1e-6
    """Stop when the largest gradient component (scaled units ``u``) is below this."""

    def __check_init__(self):
        _check(
            _whole(self.max_iter) and self.max_iter >= 0,
            "max_iter",
            "an integer >= 0",
            self.max_iter,
        )
        _check(_finite(self.ftol) and self.ftol >= 0, "ftol", "a finite number >= 0", self.ftol)
        _check(_finite(self.gtol) and self.gtol >= 0, "gtol", "a finite number >= 0", self.gtol)


class WarmStart(eqx.Module):
    """A first Levenberg-Marquardt stage on the exact linear fast path (milliseconds a
    loss), whose end point starts the main stage.

    ``enabled=None`` (the default) runs it only where the global stage does not: the
    global stage's released fits already end at the minimum of the frozen linear model
    (on 12 records of the independent implementation the fits without the warm stage
    ended within 0.15 standard errors of those with it), and on a cold compilation cache
    the warm stage's step (the linear angle-tracking model with 13 tangents) costs more to
    compile than the main stage's steps it saves (docs/fit.md, ``benchmarks/compile.py``)."""

    enabled: bool | None = None
    max_iter: int = 60
    """Iteration limit of the warm stage (and of each multi-start fit)."""

    def __check_init__(self):
        _check(
            _whole(self.max_iter) and self.max_iter >= 0,
            "warm_max_iter",
            "an integer >= 0",
            self.max_iter,
        )


class GlobalSearch(eqx.Module):
    """The global stage (:mod:`identify.fit._global`): a profile along ``f_T1`` from
    ``starts`` points per grid value, every profile fit then released, the best basin
    kept. Disabled, the fit starts from the finite-element values."""

    enabled: bool = True
    starts: int = 4
    """Start points per ``f_T1`` grid value: the finite-element values and ``starts - 1``
    draws from the prior."""
    seed: int = 0
    """Seed of the prior draws."""
    grid: int = 41
    """``f_T1`` grid values."""
    span: float = 0.15
    """Half-width of the ``f_T1`` grid, relative to the prior's ``f_T1`` [-]."""
    iterations: int = 60
    """LM iterations of each profile fit, and again of each released fit. Truths with
    ``f_T1`` just below the third step harmonic lie at the end of a long curved valley:
    from the prior's draws 30 iterations stopped short of it in 10 of 100 recovery fits
    at 0 and -90 deg, 60 reached it in all of them (``benchmarks/recovery.py``)."""

    def __check_init__(self):
        _check(_whole(self.starts) and self.starts >= 1, "starts", "an integer >= 1", self.starts)
        _check(_whole(self.seed) and self.seed >= 0, "seed", "an integer >= 0", self.seed)
        _check(_whole(self.grid) and self.grid >= 1, "grid", "an integer >= 1", self.grid)
        _check(_finite(self.span) and 0 < self.span < 1, "span", "a number in (0, 1)", self.span)
        _check(
            _whole(self.iterations) and self.iterations >= 1,
            "iterations",
            "an integer >= 1",
            self.iterations,
        )


class LMSettings(eqx.Module):
    """Levenberg-Marquardt (:mod:`identify.fit._lm`)."""

    max_step: float = 1.0
    """Step cap (max-norm, scaled units ``u``)."""
    mu0: float = 1e-3
    """Initial damping (relative to the largest diagonal entry of ``J^T J``)."""

    def __check_init__(self):
        _check(
            _finite(self.max_step) and self.max_step > 0,
            "max_step",
            "a positive number",
            self.max_step,
        )
        _check(_finite(self.mu0) and self.mu0 > 0, "mu0", "a positive number", self.mu0)


LOSSES = ("lines", "welch")
"""The data losses: the line spectrum at the step harmonics, or the Welch spectra."""


class OptaxSettings(eqx.Module):
    """The optax methods (``lbfgs``, ``adam``)."""

    learning_rate: float = 0.05
    """Adam step size (scaled units ``u``)."""

    def __check_init__(self):
        _check(
            _finite(self.learning_rate) and self.learning_rate > 0,
            "learning_rate",
            "a positive number",
            self.learning_rate,
        )


class FitOptions(eqx.Module):
    """What to fit and how.

    **Arguments:**

    - `theta_deg`: array angle of the record [deg]; ``None`` takes the record's header
      (:func:`identify.fit.problem_for`).
    - `free`: the free parameters (names of the model's parameter set,
      :func:`identify.parameters.parameter_set_of`; GOES-8's are
      :data:`identify.parameters.NAMES`); ``None``: every parameter of the set.
    - `method`: one of :data:`METHODS`.
    - `model`: ``nonlinear`` (the stiff simulation) or ``linear`` (the exact linear fast path).
    - `loss`: ``lines`` (the step harmonics, :mod:`identify.lines`) or ``welch`` (every
      bin of the band, :mod:`identify.loss`).
    - `prior_width`: prior standard deviation, in units of
      :func:`identify.parameters.prior_scale` (for a coefficient the larger of its
      finite-element value and the norm of its mode vector; 5 % for ``f_T1_hz``). The
      default 3 holds Tadikonda's flight values (Table 5) within 1.2 widths of the
      finite-element ones (Table 2) at every angle (docs/fit.md).
    - `sim_duration_s`: simulated length [s] (default: the record's).
    - `nonlinear_window_s`: a nonlinear model longer than this [s] is integrated over this
      window only and extended over the rest (:func:`flexjax.extended_response`: the
      linear angle-tracking response, the second-order attitude kinematics and the
      window's nonlinear correction; its error against the full integration:
      ``benchmarks/long_record.py``); ``None`` integrates the whole length.
    - `stopping`, `warm_start`, `global_search`, `lm`, `optax`: see those Modules.
    - `solver`: the integrator of the nonlinear model.
    """

    theta_deg: float | None = None
    free: tuple[str, ...] | None = None
    method: str = "lm"
    model: str = "nonlinear"
    loss: str = "lines"
    prior_width: float = 3.0
    sim_duration_s: float | None = None
    nonlinear_window_s: float | None = 20.0
    stopping: Stopping = eqx.field(default_factory=Stopping)
    warm_start: WarmStart = eqx.field(default_factory=WarmStart)
    global_search: GlobalSearch = eqx.field(default_factory=GlobalSearch)
    lm: LMSettings = eqx.field(default_factory=LMSettings)
    optax: OptaxSettings = eqx.field(default_factory=OptaxSettings)
    solver: fj.SolverConfig = eqx.field(default_factory=fj.SolverConfig)

    def __check_init__(self):
        _check(
            self.theta_deg is None or _finite(self.theta_deg),
            "theta_deg",
            "a finite angle [deg] or None",
            self.theta_deg,
        )
        _check(
            self.free is None
            or (len(self.free) > 0 and all(isinstance(n, str) for n in self.free)),
            "free",
            "None or at least one parameter name",
            self.free,
        )
        _check(self.method in METHODS, "method", f"one of {METHODS}", self.method)
        _check(self.model in MODELS, "model", f"one of {MODELS}", self.model)
        _check(self.loss in LOSSES, "loss", f"one of {LOSSES}", self.loss)
        _check(
            _finite(self.prior_width) and self.prior_width > 0,
            "prior_width",
            "a positive number",
            self.prior_width,
        )
        _check(
            self.sim_duration_s is None
            or (_finite(self.sim_duration_s) and self.sim_duration_s > 0),
            "sim_duration_s",
            "a positive duration [s] or None",
            self.sim_duration_s,
        )
        _check(
            self.nonlinear_window_s is None
            or (_finite(self.nonlinear_window_s) and self.nonlinear_window_s >= 15.0),
            "nonlinear_window_s",
            "a window of at least 15 s (8 step periods) or None",
            self.nonlinear_window_s,
        )

    @property
    def uses_warm_start(self) -> bool:
        """The warm stage runs: enabled (by default: where the global stage does not run),
        and the main model is the nonlinear one."""
        enabled = self.warm_start.enabled
        if enabled is None:
            enabled = not self.global_search.enabled
        return bool(enabled) and self.model == "nonlinear"
