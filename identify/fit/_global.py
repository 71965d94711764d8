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
compiled ``lax.map`` per chunk (not ``vmap``: see ``_fit_rows``), each a ``while_loop``
that stops once its steps no longer move its point (the rest would all be rejected; the
damping they would leave is computed exactly, so a fit ends as after the full count), on
the line-spectrum residuals of :mod:`identify.lines` evaluated from the *frozen* linear model's
transfer function at the record's mean array angle (:func:`identify.lines.linear_lines`):
no time series, so one model evaluation is cheap. What that model leaves out (the array's turn over
the record, the nonlinear terms) is of order 1e-4 of the response, far below what
separates basins; the later stages fit with the full model. Where ``f_T1`` is not free
the profile has one point.

The fits run in a few equal chunks (:func:`chunk_rows`), each one interruptible compiled
call. After every chunk the fit is handed a checkpoint of stage ``global`` holding the end
points of the finished chunks (:class:`ChunkEnds`); a fit continued from it runs only the
other chunks, and since each fit is the same whatever chunk it runs in, it ends where
the uninterrupted stage ends. The stage's result is a typed [`GlobalReport`][], whose
``to_json`` is the ``global_search`` block of ``fit.json``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._errors import FitFailed
from .._signals import call_interruptibly
from ..models import FrozenModel
from ..objective import Objective, mass_matrix_ok
from ..parameters import F_SCALE, ParameterValues
from ._lm import blank_state, lm_propose, lm_step, started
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
    on_chunk: Callable[[ChunkEnds], None] | None = None,
):
    """``iterations`` LM steps from every row of ``U0``, one after another in one
    executable per ``chunk`` rows (default all; the last chunk is padded with copies of
    its first row); ``held`` and ``mask`` (the entries each fit may move) per row, (B, n),
    or ``mask`` (n,) for all. Each row's fit is the same whatever the chunk: the rows run
    one after another (``lax.map``), not batched. Returns (u, cost, ok, mu), ``mu`` each
    fit's final damping. ``on_chunk``: called with the end points of every finished chunk
    (its padding left out), in the calling thread; each chunk's compiled call is
    interruptible (:func:`identify._signals.call_interruptibly`)."""
    # Padding and chunks on the host (small arrays): eager device ops would each compile
    # a program of their own, behind any compilation in flight.
    U0 = np.asarray(U0, dtype=float)
    rows = U0.shape[0]
    held = np.broadcast_to(np.asarray(held, dtype=float), U0.shape)
    masks = np.broadcast_to(np.asarray(mask, dtype=bool), U0.shape)
    chunk = max(rows, 1) if chunk is None else chunk
    m = jax.eval_shape(lambda u: model(u)[0], jnp.asarray(U0[0])).shape[0] if rows else 0
    out = [ChunkEnds.empty(U0.shape[1])]
    for k in range(0, rows, chunk):
        c = slice(k, k + chunk)
        take = min(chunk, rows - k)
        x = [U0[c], held[c], masks[c]]
        if take < chunk:
            x = [np.concatenate([a, np.repeat(a[:1], chunk - take, axis=0)]) for a in x]
        u, cost, ok, mu = call_interruptibly(_run_chunk, model, *x, iterations, max_step, m)
        ends = ChunkEnds(u[:take], cost[:take], ok[:take], mu[:take])
        out.append(ends)
        if on_chunk is not None:
            on_chunk(ends)
    done = ChunkEnds.joined(out)
    return tuple(jnp.asarray(a) for a in (done.u, done.cost, done.ok, done.mu))


def _run_chunk(model, U0, held, masks, iterations, max_step, m):
    """One chunk of :func:`_run_lm` (rows already padded): its end points as NumPy arrays,
    from one compiled call (:func:`_fit_rows`)."""
    S = _fit_rows(
        model, jnp.asarray(U0), jnp.asarray(held), jnp.asarray(masks), iterations, max_step, m
    )
    return tuple(np.asarray(a) for a in S)


@dataclasses.dataclass(frozen=True, eq=False)
class ChunkEnds:
    """The end points of consecutive fits of the global stage: per row the point ``u``
    (n_free,), the cost, whether the model was valid there (``ok``) and the final damping
    ``mu``. A checkpoint of the global stage holds those of its finished chunks, the
    profile's rows then the release's (:meth:`to_json`, :meth:`from_json`)."""

    u: np.ndarray
    """(rows, n_free) end points [u units]."""
    cost: np.ndarray
    """(rows,) ``0.5 |r|^2`` of the frozen model's line residuals there [-]."""
    ok: np.ndarray
    """(rows,) the model was valid there."""
    mu: np.ndarray
    """(rows,) the damping the fit ended with."""

    @property
    def rows(self) -> int:
        return int(self.cost.shape[0])

    @classmethod
    def empty(cls, n: int) -> ChunkEnds:
        return cls(np.zeros((0, n)), np.zeros(0), np.zeros(0, dtype=bool), np.zeros(0))

    @classmethod
    def joined(cls, parts: Sequence[ChunkEnds]) -> ChunkEnds:
        return cls(*(np.concatenate([getattr(p, f) for p in parts]) for f in _ENDS))

    def head(self, rows: int) -> ChunkEnds:
        return ChunkEnds(*(getattr(self, f)[:rows] for f in _ENDS))

    def tail(self, rows: int) -> ChunkEnds:
        return ChunkEnds(*(getattr(self, f)[rows:] for f in _ENDS))

    def to_json(self) -> dict[str, list]:
        """Lists of plain numbers (a cost or damping that is not finite: ``null``); a
        float64 written by ``json`` reads back bit for bit."""
        return {
            "u": self.u.tolist(),
            "cost": [_finite_or_none(c) for c in self.cost],
            "ok": [bool(b) for b in self.ok],
            "mu": [_finite_or_none(c) for c in self.mu],
        }

    @classmethod
    def from_json(cls, d: Mapping, n: int) -> ChunkEnds:
        """From :meth:`to_json`'s layout, already checked
        (:func:`identify.fit._checkpoint._checked`)."""

        def numbers(v):
            return np.array([np.inf if x is None else float(x) for x in v], dtype=float)

        u = np.array(d["u"], dtype=float).reshape(-1, n)
        return cls(u, numbers(d["cost"]), np.array(d["ok"], dtype=bool), numbers(d["mu"]))


_ENDS = ("u", "cost", "ok", "mu")


def ends_disagree(plan: GlobalPlan, ends: ChunkEnds) -> tuple[str, str] | None:
    """Whether the end points ``ends`` (a checkpoint's, first rows of the stage) are the
    model's: per row the validity and, where valid, the cost of the frozen model at its
    point, to rounding, and in the profile's rows the held frequency at its grid value.
    ``None`` where they agree, else the field (``cost[3]``) and what it should be. One
    compiled evaluation of every row: a checkpoint whose points or costs were forged (its
    digest forged to match) steers the stage to no basin."""
    k_p = min(ends.rows, plan.rows)
    if plan.jf is not None:
        bad = np.flatnonzero(ends.u[:k_p, plan.jf] != plan.held[:k_p, plan.jf])
        if bad.size:
            return f"u[{bad[0]}]", "the profile's held frequency at its grid value"
    cost, ok = (np.asarray(x) for x in _costs(plan.model, jnp.asarray(ends.u)))
    for i in range(ends.rows):
        if bool(ok[i]) != bool(ends.ok[i]):
            return f"ok[{i}]", f"{bool(ok[i])}, the model's validity at the row's point"
        if ok[i] and not np.isclose(ends.cost[i], cost[i], rtol=1e-9, atol=1e-300):
            return f"cost[{i}]", f"{cost[i]:.9g}, 0.5 |r|^2 of the model at the row's point"
    return None


@eqx.filter_jit
def _costs(model, U):
    """``(0.5 |r|^2, ok)`` of ``model`` at every row of ``U``, one after another."""

    def one(u):
        r, ok = model(u)
        return 0.5 * jnp.sum(r**2), ok

    return jax.lax.map(one, U)


def _with(model, h, mask):
    return eqx.tree_at(lambda m: (m.held, m.free_mask), model, (h, mask))


# The fits run one after another inside one executable (``lax.map``), not ``vmap``ped:
# batched LAPACK calls (the solves and eigenvalues of the model, the LM step) parallelise
# over the batch on XLA's intra-op thread pool, and two of them running at once can wait
# on each other's workers for ever (seen on 2 cores: every thread idle inside
# ``jax::ParallelBatchMap`` of two triangular solves).
@eqx.filter_jit
def _fit_rows(model, U0, held, masks, iterations: int, max_step: float, m: int):
    """``(u, cost, ok, mu)`` of every row's fit: the start (one step from a blank state,
    :func:`identify.fit._lm.lm_init`), then ``iterations`` LM steps, each row a
    ``while_loop`` that stops where it has settled (:func:`_settled`).

    A settled row's remaining steps would all be rejected, leaving its point, cost and
    validity as they are and multiplying its damping by ``nu``, then ``2 nu``, ...: that
    damping is computed without the model, exactly (the factors are powers of two), so
    each row ends as after the full count."""

    def one(a):
        u0, h, mk = a
        fun = _with(model, h, mk)
        blank = blank_state(u0, m)
        steps = iterations + 1  # the start, then the fit's steps: one step compiled

        def going(c):
            k, s = c
            return (k == 0) | ((k < steps) & ~_settled(s, max_step))

        def step(c):
            k, s = c
            t = lm_step(fun, s, max_step)
            t = jax.tree.map(lambda x, y: jnp.where(k == 0, x, y), started(t, blank), t)
            return k + 1, t

        k, s = jax.lax.while_loop(going, step, (0, blank))

        def rejected(c):
            k, mu, nu = c
            return k + 1, mu * nu, 2.0 * nu

        _, mu, _ = jax.lax.while_loop(lambda c: c[0] < steps, rejected, (k, s.mu, s.nu))
        return s.u, s.cost, s.ok, mu

    return jax.lax.map(one, (U0, held, masks))


def _settled(s, max_step: float):
    """Whether LM's proposal from ``s`` changes no entry of its point (every entry of the
    step below half its spacing of floats): the step is then rejected (its cost is the
    cost), the damping grows and every later step is smaller still."""
    delta, _ = lm_propose(s, max_step)
    return jnp.all(s.u + delta == s.u)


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
        self.frozen = with_model(obj, FrozenModel(), loss=obj.line_loss)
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

    @property
    def rows(self) -> int:
        """Fits of each phase (the profile's, the release's): grid points times starts."""
        return int(self.U0.shape[0])

    @property
    def chunks(self) -> int:
        """Chunks of each phase."""
        return -(-self.rows // self.chunk)

    def chunks_done(self, rows_done: int) -> int:
        """Chunks finished when the first ``rows_done`` fits of the stage (the profile's,
        then the release's) have ended."""
        p = min(rows_done, self.rows)
        return -(-p // self.chunk) + -(-(rows_done - p) // self.chunk)

    def rows_done(self, chunks_done: int) -> int:
        """Fits ended after ``chunks_done`` whole chunks (the inverse of
        :meth:`chunks_done`)."""
        p = min(chunks_done, self.chunks)
        return min(p * self.chunk, self.rows) + min((chunks_done - p) * self.chunk, self.rows)


def profiled_frequency(space) -> str | None:
    """The frequency the global stage profiles along: the first free frequency of the
    parameter set (GOES-8: ``f_T1_hz``), else its first frequency (held), else ``None``
    (a set without frequencies: the stage runs its multi-start fits without a profile)."""
    freqs = space.pset.frequencies
    free = [n for n in freqs if n in space.free]
    return (free or list(freqs) or [None])[0]


def global_search(
    obj: Objective,
    opts: FitOptions,
    plan: GlobalPlan | None = None,
    *,
    finished: ChunkEnds | None = None,
    on_chunk: Callable[[ChunkEnds, int], None] | None = None,
) -> tuple[jnp.ndarray, GlobalReport]:
    """The global stage (module docstring). Returns the best end point and its
    [`GlobalReport`][]: the profile along ``f_T1``, the basins (objective and values), how
    many of the fits reached the best, and the objective of the runner-up basin.

    - `plan`: the [`GlobalPlan`][] of ``obj`` and ``opts`` if the caller built it earlier.
    - `finished`: the end points of the chunks a checkpoint holds (the profile's rows,
      then the release's, whole chunks); those fits are not run again.
    - `on_chunk`: called after every chunk with the end points of all finished chunks and
      their number (a checkpoint to continue from).

    **Raises:** [`identify.FitFailed`][] when no fit ended at a valid model.
    """
    g = opts.global_search
    space = obj.space
    n = space.n_free
    free = list(space.free)
    plan = GlobalPlan(obj, opts) if plan is None else plan
    model, frozen, jf, grid = plan.model, plan.frozen, plan.jf, plan.grid
    n_grid = grid.size
    U0, held, mask, chunk = plan.U0, plan.held, plan.mask, plan.chunk
    rows = U0.shape[0]
    parts = [finished if finished is not None else ChunkEnds.empty(n)]

    def done(ends: ChunkEnds) -> None:
        parts.append(ends)
        if on_chunk is not None:
            whole = ChunkEnds.joined(parts)
            on_chunk(whole, plan.chunks_done(whole.rows))

    def run(phase_U0, phase_mask, before: int):
        # The rows of this phase the checkpoint holds, then the others.
        have = ChunkEnds.joined(parts).tail(before).head(rows)
        k = have.rows
        rest = _run_lm(
            model, phase_U0[k:], held[k:], phase_mask, g.iterations, opts.lm.max_step, chunk, done
        )
        return tuple(
            np.concatenate([getattr(have, f), np.asarray(x)]) for f, x in zip(_ENDS, rest)
        )

    u1, c1, ok1, _ = run(U0, mask, 0)
    n_starts = plan.starts.shape[0]
    profile_cost = np.where(ok1, c1, np.inf).reshape(n_grid, n_starts)
    # Release: every profile end point, all parameters free.
    u2, c2, ok2, mu2 = run(u1, np.ones(n, dtype=bool), rows)
    cost = np.where(ok2, c2, np.inf)
    u2, cost, negated = canonical_signs(obj, u2, cost)
    if not np.any(np.isfinite(cost)):
        raise FitFailed(
            f"global stage: none of its {cost.size} fits ended at a valid model ({_MODEL}); "
            "check `start`/`params` and `theta_deg`, or fit without the global stage "
            "(`global_search`)"
        )
    basins = _basins(u2, cost, jf, (grid[1] - grid[0]) if n_grid > 1 else 1e-3)
    best = basins[0]
    x_best = space.free_values(jnp.asarray(u2[best["index"]]))

    fname = plan.profiled

    def f_hz(u):
        return float(space.as_dict(jnp.asarray(u))[fname]) if fname else None

    report = GlobalReport(
        theta_mean_deg=float(np.degrees(np.asarray(frozen.theta_mean)[0])),
        grid_points=int(n_grid),
        starts_per_point=int(n_starts),
        seed=int(g.seed),
        fits=int(cost.size),
        iterations=int(g.iterations),
        profiled=fname,
        profile=Profile(
            frequency_hz=tuple(f_hz(np.where(np.arange(n) == jf, x, 0.0)) for x in grid)
            if jf is not None
            else (f_hz(np.zeros(n)),),
            objective=tuple(_finite_or_none(c) for c in profile_cost.min(axis=1)),
        ),
        basins=tuple(
            Basin(float(b["objective"]), int(b["count"]), f_hz(u2[b["index"]]))
            for b in basins[:10]
        ),
        best_objective=float(best["objective"]),
        runner_up_objective=float(basins[1]["objective"]) if len(basins) > 1 else None,
        reached_best=int(best["count"]),
        best_values=ParameterValues.of(dict(zip(free, np.asarray(x_best).tolist()))),
        # The damping the best fit ended with: the main stage starts from it (times 10),
        # as after a warm stage; from the default damping it crawls along weak directions.
        best_mu=float(mu2[best["index"]]),
        equivalent=_equivalent(space, u2, cost, best),
        negated_modes=tuple(negated.items()),
    )
    return jnp.asarray(u2[best["index"]]), report


_MODEL = "frozen linear model at the mean array angle, line-spectrum residuals"


@dataclasses.dataclass(frozen=True)
class Profile:
    """The objective along the profiled frequency: its lowest value over the starts at
    every grid point."""

    frequency_hz: tuple[float | None, ...]
    """The grid [Hz] (one point, the start's value, where the frequency is not free;
    ``None`` for a set without frequencies)."""
    objective: tuple[float | None, ...]
    """The lowest objective of the profile fits at each grid point [-] (``None``: no fit
    there ended at a valid model)."""


@dataclasses.dataclass(frozen=True)
class Basin:
    """End points of the released fits grouped as one minimum (:data:`BASIN_ABS_TOL`)."""

    objective: float
    """Its lowest objective [-]."""
    fits: int
    """How many end points fell into it."""
    frequency_hz: float | None
    """The profiled frequency at its best end point [Hz] (``None``: a set without one)."""


@dataclasses.dataclass(frozen=True)
class EquivalentReport:
    """The end points within ``delta`` of the best objective (:data:`EQUIVALENT_DELTA`)."""

    delta: float
    """The objective margin [-]."""
    fits: int
    """How many end points lie within it (the best included)."""
    spread: ParameterValues
    """Per free parameter, the largest distance of their values from the best one's [its
    unit]."""

    def to_json(self) -> dict[str, object]:
        return {"delta": self.delta, "fits": self.fits, "spread": self.spread.to_json()}

    @classmethod
    def from_json(cls, d: Mapping) -> EquivalentReport:
        return cls(float(d["delta"]), int(d["fits"]), ParameterValues.of(d["spread"]))


@dataclasses.dataclass(frozen=True)
class GlobalReport:
    """What the global stage found ([`global_search`][]); :meth:`to_json` is the
    ``global_search`` block of ``fit.json`` and of a checkpoint."""

    theta_mean_deg: float
    """The array angle the frozen model was linearised at [deg]."""
    grid_points: int
    """Points of the profile grid."""
    starts_per_point: int
    """Start points fitted at each grid point."""
    seed: int
    """Seed of the start points' draws."""
    fits: int
    """Released fits (grid points times starts)."""
    iterations: int
    """Levenberg-Marquardt steps of every fit."""
    profiled: str | None
    """The profiled frequency's name (``f_T1_hz``; ``None``: a set without frequencies)."""
    profile: Profile
    basins: tuple[Basin, ...]
    """The best ten basins, best first."""
    best_objective: float
    """The objective of the best basin [-]."""
    runner_up_objective: float | None
    """That of the second best (``None``: one basin)."""
    reached_best: int
    """Released fits that ended in the best basin."""
    best_values: ParameterValues
    """The free parameters at the best end point [their units]."""
    best_mu: float
    """The damping the best fit ended with."""
    equivalent: EquivalentReport
    negated_modes: tuple[tuple[str, int], ...]
    """Per mode whose shape's sign is free, how many end points were negated to the sign
    nearer the prior (:func:`canonical_signs`)."""
    model: ClassVar[str] = _MODEL

    def to_json(self) -> dict[str, object]:
        key = self.profiled or "frequency"
        return {
            "model": self.model,
            "theta_mean_deg": self.theta_mean_deg,
            "grid_points": self.grid_points,
            "starts_per_point": self.starts_per_point,
            "seed": self.seed,
            "fits": self.fits,
            "iterations": self.iterations,
            "profile": {
                key: list(self.profile.frequency_hz),
                "objective": list(self.profile.objective),
            },
            "basins": [
                {"objective": b.objective, "fits": b.fits, key: b.frequency_hz}
                for b in self.basins
            ],
            "best_objective": self.best_objective,
            "runner_up_objective": self.runner_up_objective,
            "reached_best": self.reached_best,
            "best_values": self.best_values.to_json(),
            "best_mu": self.best_mu,
            "equivalent": self.equivalent.to_json(),
            "negated_modes": dict(self.negated_modes),
        }

    @classmethod
    def from_json(cls, d: Mapping) -> GlobalReport:
        """From :meth:`to_json`'s layout, already checked (a checkpoint's:
        :func:`identify.fit._checkpoint._checked`)."""
        key = next(k for k in d["profile"] if k != "objective")
        return cls(
            theta_mean_deg=float(d["theta_mean_deg"]),
            grid_points=int(d["grid_points"]),
            starts_per_point=int(d["starts_per_point"]),
            seed=int(d["seed"]),
            fits=int(d["fits"]),
            iterations=int(d["iterations"]),
            profiled=None if key == "frequency" else key,
            profile=Profile(
                tuple(_float_or_none(x) for x in d["profile"][key]),
                tuple(_float_or_none(x) for x in d["profile"]["objective"]),
            ),
            basins=tuple(
                Basin(float(b["objective"]), int(b["fits"]), _float_or_none(b[key]))
                for b in d["basins"]
            ),
            best_objective=float(d["best_objective"]),
            runner_up_objective=_float_or_none(d["runner_up_objective"]),
            reached_best=int(d["reached_best"]),
            best_values=ParameterValues.of(d["best_values"]),
            best_mu=float(d["best_mu"]),
            equivalent=EquivalentReport.from_json(d["equivalent"]),
            negated_modes=tuple((str(k), int(v)) for k, v in d["negated_modes"].items()),
        )


def _float_or_none(x) -> float | None:
    return None if x is None else float(x)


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


def _equivalent(space, u: np.ndarray, cost: np.ndarray, best: dict) -> EquivalentReport:
    """The end points within :data:`EQUIVALENT_DELTA` of the best objective: how many, and
    per free parameter the largest distance of their values from the best one's [its
    unit]."""
    near = np.flatnonzero(np.isfinite(cost) & (cost <= best["objective"] + EQUIVALENT_DELTA))
    U = np.array(u[near], dtype=float)
    u0 = np.asarray(u[best["index"]], dtype=float)
    x0 = space.free_of_u(u0)
    # Each end point as the sign twin of its modes whose largest coefficient has the best
    # one's sign: the twins explain the record alike, and :func:`canonical_signs` picks a
    # row's sign by its distance from the prior, which the weakly determined coefficients
    # can decide (a distance in u units too: an undetermined coefficient of a small scale
    # outweighs the rest).
    for mode, j in space.sign_modes().items():
        k = j[np.argmax(np.abs(x0[j]))]
        flip = np.sign(space.free_of_u(U)[:, k]) != np.sign(x0[k])
        U = np.where(flip[:, None], space.negate_mode(U, mode), U)
    x = space.free_of_u(U)
    spread = np.max(np.abs(x - x0[None, :]), axis=0)
    return EquivalentReport(
        delta=EQUIVALENT_DELTA,
        fits=int(near.size),
        spread=ParameterValues.of(dict(zip(space.free, np.asarray(spread).tolist()))),
    )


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
