"""The profile check of the standard errors: does the objective rise as fast as the
linearisation says?

The standard errors of :mod:`identify.fit._uncertainty` are those of the objective's
quadratic approximation at the optimum. Where the record leaves a direction to the prior
and the valley along it is curved, the objective rises far more slowly than that
approximation once a parameter moves a few standard errors: at 45 deg, ``f_T1_hz`` and
``h_T1.x`` slide along a valley with ``alpha_T1.z`` (docs/fit.md), and a truth several
linearised standard errors away costs less than one unit of chi-square.

So for each free parameter ``i`` that passes the 10 % test, the check holds ``u_i`` at
``u_i* +- z SE_i`` (``z`` = 2), fits every other parameter, and compares the rise of the
objective ``D`` with the rise of its quadratic approximation, ``D_q = z^2 SE_i^2 / (2
P_ii)`` (``P`` the posterior covariance ``H^-1``, so that the sandwich's own ratio to
``P`` is kept). The standard error is scaled by ``sqrt(D_q / D)``, ``D`` the rise on the
flatter side: the curvature the secant to that point implies, larger where the valley
flattens, smaller where the objective is steeper than its quadratic on both sides. The
check is repeated once at ``+- z`` times the new error, nearer the end of the profile
interval, and that round's factor is kept (within ``1 / MAX_FACTOR`` and
``MAX_FACTOR`` of the linearised error).

The refits use the frozen linear model's line spectrum (microseconds a model, as the
global stage), first re-centred at its own optimum from the fit's end point: its
landscape has the full model's curvature to 1e-4 where its minimum may lie a little
apart.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import jax.numpy as jnp
import numpy as np

from ..models import FrozenModel, ResponseModel
from ._global import HeldResiduals, _run_lm, chunk_rows
from ._problem import FitProblem, with_model

PROFILE_Z = 2.0
"""Where the profile is read: this many standard errors either side."""
ROUNDS = 2
"""Profile rounds (each at the standard errors of the round before)."""
ITERATIONS = 40
"""Levenberg-Marquardt steps of each profile refit."""
MAX_FACTOR = 10.0
"""The largest factor a standard error may be scaled by, up (a profile that falls instead
of rising: another minimum within reach) or down."""


@dataclasses.dataclass(frozen=True)
class ProfileRound:
    """One round of the profile check of a parameter."""

    offset_u: float
    """The offset the parameter was held at, either side of the optimum [u units]."""
    rise: tuple[float | None, float | None]
    """The rise of the objective at ``-offset_u`` and ``+offset_u`` [-] (``None`` where
    the refit gave no valid model)."""
    rise_quadratic: float
    """The rise of the quadratic approximation there [-]."""

    def to_json(self) -> dict[str, Any]:
        return {
            "offset_u": self.offset_u,
            "rise": list(self.rise),
            "rise_quadratic": self.rise_quadratic,
        }


@dataclasses.dataclass(frozen=True)
class ProfileCheck:
    """The profile check of one parameter: the factor its standard error was scaled by
    and its rounds, or why it could not be read (``error``, factor 1)."""

    factor: float
    rounds: tuple[ProfileRound, ...] = ()
    error: str | None = None

    def to_json(self) -> dict[str, Any]:
        if self.error is not None:
            return {"factor": self.factor, "error": self.error}
        return {"factor": self.factor, "rounds": [r.to_json() for r in self.rounds]}


@dataclasses.dataclass(frozen=True)
class ProfileReport:
    """The profile check of the parameters tested (``fit.json``'s ``profile_check``): one
    :class:`ProfileCheck` per parameter, or why the check failed as a whole (``error``)."""

    parameters: Mapping[str, ProfileCheck] = dataclasses.field(default_factory=dict)
    error: str | None = None

    def to_json(self) -> dict[str, Any]:
        if self.error is not None:
            return {"error": self.error}
        return {nm: c.to_json() for nm, c in self.parameters.items()}


def profile_factors(
    problem: FitProblem,
    u,
    se_u: dict[str, float],
    posterior_var_u: dict[str, float],
    *,
    max_step: float = 1.0,
    surrogate: ResponseModel | None = None,
    batch: int = 1,
) -> ProfileReport:
    """Per parameter of ``se_u`` (its standard error in ``u`` units): the factor its
    standard error is scaled by, and for each round the rise of the objective at ``-z
    SE`` and ``+z SE`` against its quadratic approximation (module docstring).

    - `posterior_var_u`: the diagonal of ``H^-1`` for the same parameters.
    - `surrogate`: the response model of the refits on the fit's own loss (e.g.
      :class:`identify.models.LinearModel`, for checking the surrogate; seconds a refit);
      ``None`` (default): the frozen model on the record's line loss.
    - `batch`: the global stage's fits (grid points times starts): the refits run in
      chunks of its chunk size ([`identify.fit._global.chunk_rows`][]), whose compiled
      step they reuse, one chunk for the refits of a round."""
    if not se_u:
        return ProfileReport()
    obj = problem.objective
    space = problem.space
    n = space.n_free
    free = list(space.free)
    if surrogate is None:
        refit = with_model(obj, FrozenModel(), loss=obj.line_loss)
    else:
        refit = with_model(obj, surrogate)
    base = HeldResiduals(refit, jnp.zeros(n), jnp.ones(n, dtype=bool))
    names = list(se_u)
    # Chunks of the global stage's shape, so that its compiled step serves here too;
    # without a global stage, one chunk for a round's refits.
    chunk = chunk_rows(batch, n) if batch > 1 else 2 * len(names)

    def run(U0, masks):
        uu, cc, ok, _ = _run_lm(base, U0, U0, masks, ITERATIONS, max_step, chunk)
        return np.asarray(uu), np.where(np.asarray(ok), np.asarray(cc), np.inf)

    # The surrogate's own optimum near the fit's.
    uc, cc = run(np.asarray(u, dtype=float)[None, :], np.ones((1, n), dtype=bool))
    uc, c0 = uc[0], float(cc[0])
    if not math.isfinite(c0):
        bad = ProfileCheck(factor=1.0, error="the surrogate model is invalid here")
        return ProfileReport({nm: bad for nm in se_u})
    idx = [free.index(nm) for nm in names]
    se = np.array([se_u[nm] for nm in names])
    pv = np.array([posterior_var_u[nm] for nm in names])
    factor = np.ones(len(names))
    rounds: list[list[ProfileRound]] = [[] for _ in names]
    for _ in range(ROUNDS):
        d = PROFILE_Z * se * factor  # u units
        U0 = np.repeat(uc[None, :], 2 * len(names), axis=0)
        masks = np.ones((2 * len(names), n), dtype=bool)
        for k, i in enumerate(idx):
            U0[2 * k, i] -= d[k]
            U0[2 * k + 1, i] += d[k]
            masks[2 * k : 2 * k + 2, i] = False
        cost = run(U0, masks)[1] - c0
        for k in range(len(names)):
            dq = 0.5 * d[k] ** 2 / pv[k]
            rise = cost[2 * k : 2 * k + 2]
            flat = float(np.min(rise))
            f = math.sqrt(dq / min(max(flat, dq / MAX_FACTOR**2), dq * MAX_FACTOR**2))
            lo, hi = (float(x) if math.isfinite(x) else None for x in rise)
            rounds[k].append(
                ProfileRound(offset_u=float(d[k]), rise=(lo, hi), rise_quadratic=float(dq))
            )
            factor[k] = f
    return ProfileReport(
        {
            nm: ProfileCheck(factor=float(factor[k]), rounds=tuple(rounds[k]))
            for k, nm in enumerate(names)
        }
    )
