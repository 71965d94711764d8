"""The global stage of a fit (``identify.fit.global_search``), warm, against the fixed-count
implementation it replaced, in one process.

On the bundled record ``goes8_theta0_table5.csv`` with the default options (41 grid points x
4 starts, 60 Levenberg-Marquardt steps a fit and phase), the stage is timed twice per
implementation (the first call compiles, the second is warm), and the end points of all its
fits (point, cost, validity, final damping) are compared:

* **rows**: every row's fit a ``while_loop`` that stops once its steps no longer move its
  point, one compiled call per chunk (``identify.fit._global._fit_rows``, the library's);
* **fixed**: every row run the full count, one compiled ``lax.map`` of one step over the
  chunk per iteration (kept here for the comparison only).

    python benchmarks/global_stage.py                 # writes benchmarks/results/global_stage.json
    python benchmarks/global_stage.py --json OUT.json
"""

from __future__ import annotations

import argparse
import time

from _common import ROOT, default_result, load_average, setup_jax, write_result

setup_jax()

import equinox as eqx  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from identify.fit import FitOptions, RecordSource, problem_for  # noqa: E402
from identify.fit import _global as G  # noqa: E402
from identify.fit._lm import blank_state, lm_step, started  # noqa: E402

RECORD = ROOT / "identify" / "data" / "records" / "goes8_theta0_table5.csv"


@eqx.filter_jit
def _fixed_step(model, S, held, masks, max_step):
    return jax.lax.map(
        lambda a: lm_step(G._with(model, a[1], a[2]), a[0], max_step), (S, held, masks)
    )


def fixed_chunk(model, U0, held, masks, iterations, max_step, m):
    """The fixed-count chunk: ``iterations`` steps of every row, one compiled map a step."""
    h, mk = jnp.asarray(held), jnp.asarray(masks)
    blank = blank_state(jnp.asarray(U0), m)
    S = started(_fixed_step(model, blank, h, mk, max_step), blank)
    for _ in range(iterations):
        S = _fixed_step(model, S, h, mk, max_step)
    return tuple(np.asarray(a) for a in (S.u, S.cost, S.ok, S.mu))


def run(obj, opts, plan, chunk_fn):
    """``(first, warm, ends, best_u, report)`` of two calls of the stage with ``chunk_fn``."""
    real = G._run_chunk
    G._run_chunk = chunk_fn
    try:
        times, ends = [], []
        for _ in range(2):
            seen = []
            t0 = time.perf_counter()
            u, rep = G.global_search(obj, opts, plan, on_chunk=lambda e, k: seen.append(e))
            times.append(time.perf_counter() - t0)
            ends = seen[-1]
        return times[0], times[1], ends, np.asarray(u), rep
    finally:
        G._run_chunk = real


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=str(default_result(__file__)))
    args = ap.parse_args(argv)
    print(f"load average before: {load_average()}", flush=True)
    prob, opts = problem_for(RecordSource(record=str(RECORD)), FitOptions())
    obj = prob.objective
    plan = G.GlobalPlan(obj, opts)
    out = {}
    res = {}
    for name, fn in (("fixed", fixed_chunk), ("rows", G._run_chunk)):
        first, warm, ends, u, rep = run(obj, opts, plan, fn)
        res[name] = (ends, u, rep)
        out[name] = {
            "first_call_s": first,
            "warm_s": warm,
            "best_objective": rep.best_objective,
            "reached_best": rep.reached_best,
            "basins": len(rep.basins),
        }
        print(f"{name}: first {first:.2f} s, warm {warm:.2f} s, best {rep.best_objective:.9g}"
              f" reached by {rep.reached_best}", flush=True)
    a, b = res["fixed"][0], res["rows"][0]
    both = a.ok & b.ok
    du = float(np.max(np.abs(a.u - b.u)))
    scale = np.maximum(np.abs(a.cost[both]), 1e-300)
    dc = float(np.max(np.abs(a.cost[both] - b.cost[both]) / scale))
    mu_same = bool(np.all((a.mu == b.mu) | np.isclose(a.mu, b.mu, rtol=1e-9)))
    out["agreement"] = {
        "fits": int(a.rows),
        "ok_equal": bool(np.array_equal(a.ok, b.ok)),
        "max_abs_u_difference": du,
        "max_rel_cost_difference": dc,
        "mu_equal_to_rounding": mu_same,
        "best_u_max_abs_difference": float(np.max(np.abs(res["fixed"][1] - res["rows"][1]))),
        "reports_equal": res["fixed"][2].to_json() == res["rows"][2].to_json(),
    }
    out["speedup_warm"] = out["fixed"]["warm_s"] / out["rows"]["warm_s"]
    out["load_average_after"] = load_average()
    out["record"] = RECORD.name
    out["fits_per_phase"] = plan.rows
    out["chunk_rows"] = plan.chunk
    out["iterations"] = opts.global_search.iterations
    print(out["agreement"], f"speedup {out['speedup_warm']:.2f}", flush=True)
    write_result(out, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
