"""Multi-start: many linear-path Levenberg-Marquardt fits at once (one ``vmap``)."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .._errors import UserError
from ..objective import Objective, mass_matrix_ok
from ._lm import lm_init, lm_step
from ._options import FitOptions
from ._problem import with_model


def multistart(obj: Objective, opts: FitOptions) -> tuple[jnp.ndarray, dict[str, Any]]:
    """``opts.multistart.starts`` LM fits of the linear fast path, vmapped over start
    points: the finite-element start and ``starts - 1`` draws from the prior, each run for
    ``opts.warm_start.max_iter`` iterations. Returns the best valid end point (lowest
    objective) and a report (objective and validity of every start, the start points).

    Draws are at half the prior width, keeping only physically valid ones (a positive
    definite mass matrix): at the full width most draws of the large IP1 coefficients are
    invalid.
    """
    starts, seed = opts.multistart.starts, opts.multistart.seed
    lin = with_model(obj, "linear") if obj.model != "linear" else obj
    n = obj.space.n_free
    key = jax.random.PRNGKey(seed)
    cand = obj.u_prior + 0.5 * obj.prior_width * jax.random.normal(key, (50 * starts, n))
    valid = jax.vmap(lambda u: mass_matrix_ok(obj.space.spacecraft(u), obj.theta0))(cand)
    draws = cand[np.flatnonzero(np.asarray(valid))[: starts - 1]]
    if draws.shape[0] < starts - 1:
        raise UserError(
            f"--starts {starts}: found only {draws.shape[0] + 1} valid start points",
            field="starts",
        )
    U0 = jnp.concatenate([jnp.zeros((1, n)), draws])
    S = jax.vmap(lambda u: lm_init(lin.stacked, u))(U0)
    step = jax.jit(jax.vmap(lambda st: lm_step(lin.stacked, st, opts.lm.max_step)))
    for _ in range(opts.warm_start.max_iter):
        S = step(S)
    cost = np.where(np.asarray(S.ok), np.asarray(S.cost), np.inf)
    best = int(np.argmin(cost))
    report = {
        "starts": starts,
        "seed": seed,
        "model": "linear",
        "iterations": opts.warm_start.max_iter,
        "objective": [float(c) for c in cost],
        "valid": [bool(v) for v in np.asarray(S.ok)],
        "start_points_u": np.asarray(U0).tolist(),
        "best": best,
        "reached_best": int(np.sum(cost <= cost[best] * (1 + 1e-3) + 1e-12)),
    }
    return S.u[best], report
