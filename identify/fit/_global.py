"""The global stage: find the basin of the global minimum before any local refinement.

The landscape of a fit is multimodal mostly along ``f_T1``, whose resonance sits next to
the third step harmonic (1.775 Hz): a T1 frequency on the wrong side of it, or a coupling
term of the wrong sign, is a local minimum that Levenberg-Marquardt from the
finite-element start does not leave. So the stage

1. **profiles** the objective along ``f_T1``: on a grid of ``grid`` values over
   ``+-span`` (15 %) of the prior's value, the other free parameters are fitted with ``f_T1`` held, from
   ``starts`` points each (the fit's start, the finite-element values where the start is
   elsewhere, and physically valid draws from the prior at half its width);
2. **releases** every profile fit: all parameters free, from its end point;
3. groups the end points into **basins** (objectives within one unit of chi-square,
   ``f_T1`` within a grid spacing) and returns the best.

Every fit is ``iterations`` Levenberg-Marquardt steps, the fits one after another in one
compiled ``lax.map`` (not ``vmap``: see ``_step``), on the line-
spectrum residuals of :mod:`identify.lines` evaluated from the *frozen* linear model's
transfer function at the record's mean array angle (:func:`identify.lines.linear_lines`):
no time series, so one model evaluation is cheap. What that model leaves out (the array's turn over
the record, the nonlinear terms) is of order 1e-4 of the response, far below what
separates basins; the later stages fit with the full model. Where ``f_T1`` is not free
the profile has one point.
"""

from __future__ import annotations

import math
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..objective import Objective, mass_matrix_ok
from ..parameters import F_SCALE
from ._lm import blank_state, lm_step, started
from ._options import FitOptions
from ._problem import with_model

EQUIVALENT_DELTA = 2.0
"""End points whose objective is within this of the best one (two units of chi-square:
not excluded at two standard deviations) are as good an explanation of the record; how far
their parameters lie from the best one's is reported as ``equivalent.spread``, and the
standard errors are widened to cover it (:func:`identify.fit.uncertainty`)."""
BASIN_ABS_TOL = 0.5
"""End points whose objectives agree within this (the objective is half a chi-square: 0.5
is one unit of chi-square, a difference noise makes) or 0.1 % and whose f_T1 lie within
one grid spacing of each other are one basin."""


class HeldResiduals(eqx.Module):
    """The stacked residual of ``obj`` as a function of the free vector ``u``, with the
    entries where ``free_mask`` is False taken from ``held`` instead."""

    obj: Objective
    held: jnp.ndarray
    """(n_free,) values of ``u`` for the held entries (ignored for the others)."""
    free_mask: jnp.ndarray
    """(n_free,) True where ``u`` is the optimiser's."""

    def __call__(self, u, *, forward_mode: bool = False):
        return self.obj.stacked(jnp.where(self.free_mask, u, self.held), forward_mode=forward_mode)


def start_points(obj: Objective, count: int, seed: int, spread=None) -> jnp.ndarray:
    """(count, n_free): the fit's start (``u = 0``), the prior centre where the start is
    elsewhere, then physically valid draws around the prior centre of standard deviation
    ``spread`` (u units; default half the prior's width: at the full width most draws of
    the large IP1 coefficients make the mass matrix indefinite)."""
    n = obj.space.n_free
    fixed = [jnp.zeros(n)]
    if float(jnp.max(jnp.abs(obj.u_prior))) > 1e-12:
        fixed.append(obj.u_prior)
    fixed = jnp.stack(fixed)[:count]
    k = count - fixed.shape[0]
    if k <= 0:
        return fixed
    key = jax.random.PRNGKey(seed)
    spread = 0.5 * obj.prior_width if spread is None else jnp.asarray(spread)
    cand = obj.u_prior + spread * jax.random.normal(key, (50 * k, n))
    valid = jax.lax.map(lambda u: mass_matrix_ok(obj.space.spacecraft(u), obj.theta0), cand)
    draws = cand[np.flatnonzero(np.asarray(valid))[:k]]
    return jnp.concatenate([fixed, draws])


def chunk_rows(rows: int, n_free: int) -> int:
    """Rows of every batch of fits that the global stage of ``rows`` fits (grid points
    times starts) and the profile check after it run (:func:`_run_lm`): a few equal
    chunks of the global stage, each at least ``2 n_free`` rows, so that the profile
    check's refits (two per parameter) are one chunk of the same compiled step. 28 for
    the default 164 fits and 13 free parameters (6 chunks, 4 rows of padding)."""
    m = 2 * n_free
    if rows <= m:
        return rows
    return math.ceil(rows / (rows // m))


def _run_lm(
    model: HeldResiduals,
    U0,
    held,
    mask,
    iterations: int,
    max_step: float,
    chunk: int | None = None,
):
    """``iterations`` LM steps from every row of ``U0``, one after another in one
    executable per ``chunk`` rows (default all; the last chunk is padded with copies of
    the first row); ``held`` and ``mask`` (the entries each fit may move) per row, (B, n),
    or ``mask`` (n,) for all. Each row's fit is the same whatever the chunk: the rows run
    one after another (``lax.map``), not batched. Returns (u, cost, ok, mu), ``mu`` each
    fit's final damping."""
    # Padding and chunks on the host (small arrays): eager device ops would each compile
    # a program of their own, behind any compilation in flight.
    U0 = np.asarray(U0, dtype=float)
    rows = U0.shape[0]
    held = np.broadcast_to(np.asarray(held, dtype=float), U0.shape)
    masks = np.broadcast_to(np.asarray(mask, dtype=bool), U0.shape)
    chunk = rows if chunk is None else chunk
    pad = -rows % chunk
    if pad:
        U0, held, masks = (
            np.concatenate([x, np.repeat(x[:1], pad, axis=0)]) for x in (U0, held, masks)
        )
    # The start is one step from a blank state (:func:`identify.fit._lm.lm_init`): one
    # compiled function for the whole stage.
    m = jax.eval_shape(lambda u: model(u)[0], jnp.asarray(U0[0])).shape[0]
    out = []
    for k in range(0, rows + pad, chunk):
        c = slice(k, k + chunk)
        h, mk = jnp.asarray(held[c]), jnp.asarray(masks[c])
        blank = blank_state(jnp.asarray(U0[c]), m)
        S = started(_step(model, blank, h, mk, max_step), blank)
        for _ in range(iterations):
            S = _step(model, S, h, mk, max_step)
        out.append([np.asarray(x) for x in (S.u, S.cost, S.ok, S.mu)])
    u, cost, ok, mu = (jnp.asarray(np.concatenate(x)[:rows]) for x in zip(*out))
    return u, cost, ok, mu


def _with(model, h, mask):
    return eqx.tree_at(lambda m: (m.held, m.free_mask), model, (h, mask))


# The fits run one after another inside one executable (``lax.map``), not ``vmap``ped:
# batched LAPACK calls (the solves and eigenvalues of the model, the LM step) parallelise
# over the batch on XLA's intra-op thread pool, and two of them running at once can wait
# on each other's workers for ever (seen on 2 cores: every thread idle inside
# ``jax::ParallelBatchMap`` of two triangular solves). One fit is microseconds.
@eqx.filter_jit
def _step(model, S, held, masks, max_step):
    return jax.lax.map(
        lambda a: lm_step(_with(model, a[1], a[2]), a[0], max_step), (S, held, masks)
    )


class GlobalPlan:
    """What the global stage fits, built before it runs: the frozen linear model, the
    profile grid along ``f_T1`` and the start rows of every fit.

    Built first thing in a fit, before the main stage's step starts compiling in a
    background thread (:class:`identify.fit._lm.StepAhead`): the start points' draws and
    validity checks are small eager programs, and a program compiled while a large
    compilation is in flight waits behind it (``benchmarks/compile.py`` lists every
    compilation of a cold fit and how long it took).

    **Attributes:** ``model`` (:class:`HeldResiduals` of the frozen model with the line
    residuals), ``jf`` (the index of ``f_T1_hz`` in the free vector, or None), ``grid``
    (its profile values, u units), ``starts`` (the start points), ``U0``, ``held`` and
    ``mask`` (the profile fits' rows, (B, n), held values and free entries), ``chunk``
    (:func:`chunk_rows`).
    """

    def __init__(self, obj: Objective, opts: FitOptions):
        g = opts.global_search
        space = obj.space
        n = space.n_free
        free = list(space.free)
        self.frozen = with_model(obj, "frozen", loss="lines")
        self.model = HeldResiduals(self.frozen, jnp.zeros(n), jnp.ones(n, dtype=bool))
        # Draws at half the prior's unit whatever its width: a wide prior leaves the weak
        # directions free, and starts far out in them land in other basins.
        starts = start_points(obj, g.starts, g.seed, 0.5 * obj.prior_width / opts.prior_width)
        self.starts = np.asarray(starts)
        self.profiled = profiled_frequency(space)
        if self.profiled in free:
            jf = free.index(self.profiled)
            half = math.log1p(g.span) / F_SCALE  # u units: f = start * exp(F_SCALE u)
            grid = float(obj.u_prior[jf]) + np.linspace(-half, half, g.grid)
        else:
            jf, grid = None, np.zeros(1)
        self.jf, self.grid = jf, grid
        n_grid, n_starts = grid.size, self.starts.shape[0]
        U0 = np.tile(self.starts, (n_grid, 1))
        held = np.zeros((n_grid * n_starts, n))
        mask = np.ones(n, dtype=bool)
        if jf is not None:
            fcol = np.repeat(grid, n_starts)
            U0[:, jf] = fcol
            held[:, jf] = fcol
            mask[jf] = False
        self.U0, self.held, self.mask = U0, held, mask
        self.chunk = chunk_rows(n_grid * n_starts, n)


def profiled_frequency(space) -> str | None:
    """The frequency the global stage profiles along: the first free frequency of the
    parameter set (GOES-8: ``f_T1_hz``), else its first frequency (held), else ``None``
    (a set without frequencies: the stage runs its multi-start fits without a profile)."""
    freqs = space.pset.frequencies
    free = [n for n in freqs if n in space.free]
    return (free or list(freqs) or [None])[0]


def global_search(
    obj: Objective, opts: FitOptions, plan: GlobalPlan | None = None
) -> tuple[jnp.ndarray, dict[str, Any]]:
    """The global stage (module docstring). Returns the best end point and a report: the
    profile along ``f_T1``, the basins (objective and values), how many of the fits
    reached the best, and the objective of the runner-up basin. ``plan``: the
    [`GlobalPlan`][] of ``obj`` and ``opts`` if the caller built it earlier."""
    g = opts.global_search
    space = obj.space
    n = space.n_free
    free = list(space.free)
    plan = GlobalPlan(obj, opts) if plan is None else plan
    model, frozen, jf, grid = plan.model, plan.frozen, plan.jf, plan.grid
    n_grid = grid.size
    U0, held, mask, chunk = plan.U0, plan.held, plan.mask, plan.chunk
    u1, c1, ok1, _ = _run_lm(model, U0, held, mask, g.iterations, opts.lm.max_step, chunk)
    n_starts = plan.starts.shape[0]
    profile_cost = np.where(np.asarray(ok1), np.asarray(c1), np.inf).reshape(n_grid, n_starts)
    # Release: every profile end point, all parameters free.
    mask_all = jnp.ones(n, dtype=bool)
    u2, c2, ok2, mu2 = _run_lm(model, u1, held, mask_all, g.iterations, opts.lm.max_step, chunk)
    cost = np.where(np.asarray(ok2), np.asarray(c2), np.inf)
    u2, cost, negated = canonical_signs(obj, np.asarray(u2), cost)
    if not np.any(np.isfinite(cost)):
        return jnp.zeros(n), {"error": "no start point gave a valid model", "model": _MODEL}
    basins = _basins(u2, cost, jf, (grid[1] - grid[0]) if n_grid > 1 else 1e-3)
    best = basins[0]
    x_best = space.free_values(jnp.asarray(u2[best["index"]]))

    fname = plan.profiled

    def f_hz(u):
        return float(space.as_dict(jnp.asarray(u))[fname]) if fname else None

    report = {
        "model": _MODEL,
        "theta_mean_deg": float(np.degrees(np.asarray(frozen.theta_mean)[0])),
        "grid_points": int(n_grid),
        "starts_per_point": int(n_starts),
        "seed": int(g.seed),
        "fits": int(cost.size),
        "iterations": int(g.iterations),
        "profile": {
            fname or "frequency": [f_hz(np.where(np.arange(n) == jf, x, 0.0)) for x in grid]
            if jf is not None
            else [f_hz(np.zeros(n))],
            "objective": [_finite_or_none(c) for c in profile_cost.min(axis=1)],
        },
        "basins": [
            {
                "objective": float(b["objective"]),
                "fits": int(b["count"]),
                fname or "frequency": f_hz(u2[b["index"]]),
            }
            for b in basins[:10]
        ],
        "best_objective": float(best["objective"]),
        "runner_up_objective": float(basins[1]["objective"]) if len(basins) > 1 else None,
        "reached_best": int(best["count"]),
        "best_values": {nm: float(x) for nm, x in zip(free, x_best)},
        # The damping the best fit ended with: the main stage starts from it (times 10),
        # as after a warm stage; from the default damping it crawls along weak directions.
        "best_mu": float(np.asarray(mu2)[best["index"]]),
        "equivalent": _equivalent(space, u2, cost, best),
        "negated_modes": negated,
    }
    return jnp.asarray(u2[best["index"]]), report


_MODEL = "frozen linear model at the mean array angle, line-spectrum residuals"


def canonical_signs(obj: Objective, U: np.ndarray, cost: np.ndarray):
    """``(U, cost, negated)``: every row of ``U`` (B, n_free) with each mode whose six
    coefficients are free given the sign of its shape that lies nearer the prior
    (:meth:`identify.parameters.ParameterSpace.sign_modes`: the other sign explains the
    record exactly as well), its objective ``cost`` (B,) changed by the prior term alone,
    and per mode how many rows were negated.

    Without it one record has two global minima for each such mode, equally good and
    far apart: the stage would report the twin of the basin it found as another basin,
    count the starts that reached the best in halves, and widen the standard errors to the
    distance between the twins (:data:`EQUIVALENT_DELTA`)."""
    U, cost = np.array(U, dtype=float), np.array(cost, dtype=float)
    up = np.asarray(obj.u_prior, dtype=float)
    w = np.broadcast_to(np.asarray(obj.prior_width, dtype=float), up.shape)
    negated = {}
    for mode, j in obj.space.sign_modes().items():
        V = obj.space.negate_mode(U, mode)
        d0 = 0.5 * np.sum(((U[:, j] - up[j]) / w[j]) ** 2, axis=1)
        d1 = 0.5 * np.sum(((V[:, j] - up[j]) / w[j]) ** 2, axis=1)
        flip = d1 < d0
        U[flip] = V[flip]
        cost[flip] += (d1 - d0)[flip]
        negated[mode] = int(np.count_nonzero(flip & np.isfinite(cost)))
    return U, cost, negated


def _equivalent(space, u: np.ndarray, cost: np.ndarray, best: dict) -> dict[str, Any]:
    """The end points within :data:`EQUIVALENT_DELTA` of the best objective: how many, and
    per free parameter the largest distance of their values from the best one's [its
    unit]."""
    near = np.flatnonzero(np.isfinite(cost) & (cost <= best["objective"] + EQUIVALENT_DELTA))
    x = space.free_of_u(u[near])
    x0 = space.free_of_u(u[best["index"]])
    spread = np.max(np.abs(x - x0[None, :]), axis=0)
    return {
        "delta": EQUIVALENT_DELTA,
        "fits": int(near.size),
        "spread": {nm: float(v) for nm, v in zip(space.free, spread)},
    }


def _finite_or_none(x) -> float | None:
    return float(x) if math.isfinite(float(x)) else None


def _basins(u: np.ndarray, cost: np.ndarray, jf: int | None, f_tol: float) -> list[dict]:
    """End points grouped into basins, best first: each basin's lowest objective, the
    index of its best end point and how many end points fell into it."""
    order = np.argsort(cost)
    basins: list[dict] = []
    for i in order:
        if not math.isfinite(cost[i]):
            break
        for b in basins:
            tol = max(BASIN_ABS_TOL, 1e-3 * b["objective"])
            same_cost = abs(cost[i] - b["objective"]) <= tol
            same_f = jf is None or abs(u[i, jf] - u[b["index"], jf]) <= f_tol
            if same_cost and same_f:
                b["count"] += 1
                break
        else:
            basins.append({"objective": float(cost[i]), "index": int(i), "count": 1})
    return basins
