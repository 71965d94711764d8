"""The global stage's fits, each a compiled loop that stops once its steps no longer move
its point (identify.fit._global._fit_rows), end where the same fits end when every one is
run its full count of Levenberg-Marquardt steps, one step at a time
(identify.fit._lm.lm_init, lm_step): point, cost, validity and final damping."""

import numpy as np
import pytest
from helpers import ROOT

from identify.fit import FitOptions, GlobalSearch, RecordSource, Stopping, WarmStart, problem_for
from identify.fit._global import GlobalPlan, _run_lm, _with
from identify.fit._lm import lm_init, lm_step

RECORD = ROOT / "identify" / "data" / "records" / "goes8_theta45_table5.csv"
ITERATIONS = 40
OPTS = FitOptions(
    free=("f_T1_hz", "h_T1.y", "h_IP1.x"),
    model="frozen",
    global_search=GlobalSearch(grid=3, starts=2, iterations=ITERATIONS),
    warm_start=WarmStart(enabled=False),
    stopping=Stopping(max_iter=3),
)


@pytest.fixture(scope="module")
def plan():
    prob, opts = problem_for(RecordSource(record=str(RECORD)), OPTS)
    return GlobalPlan(prob.objective, opts), opts


def _one_at_a_time(model, U0, held, mask, max_step):
    """Every row's fit as the full count of single steps; and per row how many of its last
    steps left its point where it was."""
    ends, still = [], []
    for u0, h in zip(np.asarray(U0), np.asarray(held)):
        fun = _with(model, h, np.asarray(mask))
        s = lm_init(fun, u0, max_step=max_step)
        tail = 0
        for _ in range(ITERATIONS):
            u_before = np.asarray(s.u)
            s = lm_step(fun, s, max_step)
            tail = tail + 1 if np.array_equal(np.asarray(s.u), u_before) else 0
        ends.append(tuple(np.asarray(x) for x in (s.u, s.cost, s.ok, s.mu)))
        still.append(tail)
    u, cost, ok, mu = (np.array(x) for x in zip(*ends))
    return (u, cost, ok, mu), np.array(still)


def _agree(a, b):
    """Equal to rounding. The two are separately compiled programs, whose last-bit
    differences 40 steps amplify along the poorly determined directions: there the points
    agree to 1e-7 (u units: a part in ten million of a prior width), the costs to a part
    in ten million."""
    u, cost, ok, mu = (np.asarray(x) for x in a)
    u_r, cost_r, ok_r, mu_r = b
    np.testing.assert_array_equal(ok, ok_r)
    np.testing.assert_allclose(u, u_r, rtol=0, atol=1e-7)
    np.testing.assert_allclose(cost[ok], cost_r[ok], rtol=1e-7)
    # The damping follows the ratio of each step's decrease to its prediction, which near
    # convergence is a ratio of rounding errors: the same growth past float range, not
    # the same value (benchmarks/global_stage.py compares it with the full count run as
    # one compiled map a step, bit for bit).
    np.testing.assert_array_equal(np.isfinite(mu), np.isfinite(mu_r))
    assert np.all(mu > 0)


def test_the_stopped_fits_end_where_the_full_count_ends(plan):
    p, opts = plan
    max_step = opts.lm.max_step
    got = _run_lm(p.model, p.U0, p.held, p.mask, ITERATIONS, max_step, p.chunk)
    ref, still = _one_at_a_time(p.model, p.U0, p.held, p.mask, max_step)
    _agree(got, ref)

    # The release from the profile's end points, every parameter free.
    u1 = np.asarray(got[0])
    free = np.ones_like(p.mask)
    got2 = _run_lm(p.model, u1, p.held, free, ITERATIONS, max_step, p.chunk)
    ref2, still2 = _one_at_a_time(p.model, u1, p.held, free, max_step)
    _agree(got2, ref2)
    # Some fits settled before the count: the case the early stop changes.
    assert np.max(np.concatenate([still, still2])) >= 5
