# ruff: noqa: E501
"""Which Levenberg-Marquardt: identify's own (:mod:`identify.fit._lm`) or optimistix's
Gauss-Newton family, each driven one step at a time through its ``init``/``step``/
``terminate`` (so that a loop between steps could report progress and write checkpoints).

The problems: the stacked residual of a fit's objective (``problem.objective.stacked``,
data over its noise plus the prior) with the frozen linear model and the line loss, from
the finite-element start (``u = 0``), on the bundled records
``identify/data/records/goes8_theta{0,45,90,-90}_table5.csv``, on the bundled records of
the independent NumPy/SciPy model (``tests/reference/``) in
``identify/data/records/survey/`` (``--survey`` angles; 40 s, other truths at every
angle), and on ``--truths`` records of that model made here from truths drawn as in
``benchmarks/recovery.py`` (each takes minutes to simulate, hence none by default).

The solvers:

- ``identify``: :func:`identify.fit.lm_init` and :func:`identify.fit.lm_step` with the
  default :class:`identify.fit.LMSettings` (Levenberg damping relative to the largest
  diagonal entry of ``J^T J``, Nielsen's update, the step capped at ``max_step = 1`` in
  the max-norm), the Jacobian after an accepted step only (as a fit's linear and frozen
  stages run it);
- ``identify_uncapped``: the same with ``max_step = 1e6`` (no cap in effect);
- ``optx_lm``: ``optimistix.LevenbergMarquardt`` (``DampedNewtonDescent``, absolute
  damping ``1 / step size``, ``ClassicalTrustRegion`` on the step size);
- ``optx_lm_capped``: the same search and descent, with the descent's step scaled down to
  max-norm ``max_step = 1`` (:class:`CappedDescent`, a subclass of
  ``optimistix.AbstractDescent``, under ``optimistix.AbstractGaussNewton``): the trust
  region's predicted reduction is that of the capped step.

A proposal at an invalid model (``ok`` False) has an infinite residual for optimistix, so
that its trust region rejects it, as identify's step does. Every solver runs to a tight
stop (relative decrease of the cost or the damping limit, for optimistix its Cauchy test
at ``--rtol``, or ``--max-steps``). Per problem and solver: the final objective ``0.5 |r|^2``, steps,
accepted steps, residual evaluations and Jacobians (identify: a residual per step and a
Jacobian per accepted step; optimistix: one ``jax.linearize`` per step, accepted or not,
and the Jacobian materialised from it for the QR solve), the steps to reach the best final
objective of all solvers to 1e-6 relative, the largest max-norm step taken, whether the end
point is identify's (``u`` within 1e-3, objective within 1e-6 relative) and the warm wall
time per step; per solver the first call (its step's compilation; the solvers after the
first find the objective's own jitted parts compiled, ``--solvers`` sets the order); and
for each capped solver how often its uncapped twin ends higher or lower.

    python benchmarks/optimiser_choice.py [--max-steps 1500] [--truths 0] [--solvers ...]
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

from _common import ROOT, default_result, load_average, machine, setup_jax, write_result

if str(ROOT / "tests" / "reference") not in sys.path:
    sys.path.insert(0, str(ROOT / "tests" / "reference"))
setup_jax()

import equinox as eqx  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import optimistix as optx  # noqa: E402

from identify.fit import FitOptions, GlobalSearch, LMSettings, build_problem, lm_init, lm_step  # noqa: E402
from identify.records import read_record  # noqa: E402
from identify.spacecraft import load_model  # noqa: E402

ANGLES = (0.0, 45.0, 90.0, -90.0)
U_TOL, F_TOL = 1e-3, 1e-6
"""Same minimum: ``u`` within ``U_TOL`` (max-norm, scaled units) and the objective
within ``F_TOL`` relative."""
MODEL = "frozen"
SOLVERS = ("identify", "identify_uncapped", "optx_lm", "optx_lm_capped")


# --------------------------------------------------------------------------------------
# optimistix with a capped step
# --------------------------------------------------------------------------------------


class CappedDescent(optx.AbstractDescent):
    """``inner``'s step scaled down to max-norm ``max_step`` (scaled units)."""

    inner: optx.AbstractDescent
    max_step: float

    def init(self, y, f_info_struct):
        return self.inner.init(y, f_info_struct)

    def query(self, y, f_info, state):
        return self.inner.query(y, f_info, state)

    def step(self, step_size, state):
        d, result = self.inner.step(step_size, state)
        size = jnp.max(jnp.abs(d))
        return d * jnp.minimum(1.0, self.max_step / jnp.maximum(size, 1e-300)), result


class CappedLevenbergMarquardt(optx.AbstractGaussNewton):
    """``optimistix.LevenbergMarquardt`` with its damped Newton step capped."""

    rtol: float
    atol: float
    norm: object
    descent: CappedDescent
    search: optx.ClassicalTrustRegion
    verbose: object

    def __init__(self, rtol: float, atol: float, max_step: float = 1.0):
        self.rtol, self.atol, self.norm = rtol, atol, optx.max_norm
        self.descent = CappedDescent(optx.DampedNewtonDescent(linear_solver=lx_qr()), max_step)
        self.search = optx.ClassicalTrustRegion()
        self.verbose = _quiet


def _quiet(**kwargs) -> None:
    del kwargs


def lx_qr():
    import lineax as lx

    return lx.QR()


# --------------------------------------------------------------------------------------
# The drivers, one step per call
# --------------------------------------------------------------------------------------


def run_identify(fun, n: int, max_step: float, max_steps: int, ftol: float) -> dict:
    f64 = jnp.float64
    lm = LMSettings()
    mu0, nu0 = jnp.asarray(lm.mu0, dtype=f64), jnp.asarray(2.0, dtype=f64)
    t0 = time.perf_counter()
    s = jax.block_until_ready(lm_init(fun, jnp.zeros(n, dtype=f64), mu0, nu0, max_step, None, False))
    t_init = time.perf_counter() - t0
    costs, times, steps_taken = [float(s.cost)], [], []
    n_acc, n_inv, stop = 0, 0, "max steps"
    for _ in range(max_steps):
        u_old, cost_old = s.u, float(s.cost)
        t0 = time.perf_counter()
        # The arguments as lm_init passes them (and LMStepper.step), so that the step
        # reuses lm_init's compilation.
        s = jax.block_until_ready(lm_step(fun, s, max_step, False))
        times.append(time.perf_counter() - t0)
        acc = bool(s.accepted)
        n_acc += acc
        n_inv += bool(s.invalid_proposal)
        costs.append(float(s.cost))
        if acc:
            steps_taken.append(float(jnp.max(jnp.abs(s.u - u_old))))
            if cost_old - float(s.cost) <= ftol * cost_old:
                stop = "relative decrease"
                break
        if float(s.mu) > 1e8:
            stop = "damping limit"
            break
    n_steps = len(times)
    return {
        "u": np.asarray(s.u),
        "costs": costs,
        "steps": n_steps,
        "accepted": n_acc,
        "invalid_proposals": n_inv,
        # lm_init is one step from a blank state: a residual and a Jacobian.
        "residual_evaluations": 1 + n_steps,
        "jacobians": 1 + n_acc,
        "max_step_taken": max(steps_taken, default=0.0),
        "stop": stop,
        "first_call_s": t_init + times[0],
        "step_times_s": times[1:],
    }


def _fn(y, obj):
    """The stacked residual for optimistix: infinite at an invalid model (rejected by the
    trust region), with ``ok`` as aux."""
    r, ok = obj.stacked(y)
    return jnp.where(ok, r, jnp.inf), ok


@eqx.filter_jit
def _optx_init(solver, obj, y):
    f_struct, aux_struct = jax.eval_shape(lambda x: _fn(x, obj), y)
    return solver.init(_fn, y, obj, {}, f_struct, aux_struct, frozenset())


@eqx.filter_jit
def _optx_step(solver, obj, y, state):
    y, state, aux = solver.step(_fn, y, obj, {}, state, frozenset())
    done, result = solver.terminate(_fn, y, obj, {}, state, frozenset())
    return y, state, done


@eqx.filter_jit
def _ok(obj, y):
    return obj.stacked(y)[1]


def run_optx(obj, n: int, solver, max_steps: int) -> dict:
    y = jnp.zeros(n, dtype=jnp.float64)
    t0 = time.perf_counter()
    state = jax.block_until_ready(_optx_init(solver, obj, y))
    t_init = time.perf_counter() - t0
    costs, times, steps_taken = [], [], []
    n_acc, n_inv, stop = 0, 0, "max steps"
    for i in range(max_steps):
        y_old = y
        # Whether the proposal this step evaluates is a valid model (outside the timing).
        invalid = i > 0 and not bool(_ok(obj, state.y_eval))
        t0 = time.perf_counter()
        y, state, done = jax.block_until_ready(_optx_step(solver, obj, y, state))
        times.append(time.perf_counter() - t0)
        costs.append(0.5 * float(jnp.sum(state.f_info.residual**2)))
        # The step evaluates the last proposal (the start itself at the first step, which
        # is always accepted) and moves there if it accepts it.
        moved = i == 0 or bool(jnp.any(y != y_old))
        n_acc += moved
        n_inv += invalid
        if i > 0 and moved:
            steps_taken.append(float(jnp.max(jnp.abs(y - y_old))))
        if bool(done):
            stop = "optimistix terminate"
            break
    n_steps = len(costs)
    return {
        "u": np.asarray(y),
        "costs": costs,
        "steps": n_steps,
        "accepted": n_acc,
        "invalid_proposals": int(n_inv),
        # Each step linearises at its proposal (residual and Jacobian), accepted or not.
        "residual_evaluations": n_steps,
        "jacobians": n_steps,
        "max_step_taken": max(steps_taken, default=0.0),
        "stop": stop,
        "first_call_s": t_init + times[0],
        "step_times_s": times[1:],
    }


# --------------------------------------------------------------------------------------
# Problems
# --------------------------------------------------------------------------------------


def _problem(record, theta_deg: float, nominal=None):
    rec = read_record(record) if isinstance(record, Path) else record
    opts = FitOptions(model=MODEL, theta_deg=theta_deg, global_search=GlobalSearch(enabled=False))
    return build_problem(rec, nominal or load_model("nominal", theta_deg), opts)


def problems(survey_angles, n_truths: int, seed: int):
    """``(name, problem)``: the bundled Table 5 records, the bundled independent survey
    records at ``survey_angles``, then ``n_truths`` records of drawn truths from the
    independent model (``benchmarks/recovery.py``)."""
    records = ROOT / "identify" / "data" / "records"
    out = [
        (f"goes8_theta{th:g}_table5", _problem(records / f"goes8_theta{th:g}_table5.csv", th))
        for th in ANGLES
    ]
    for th in survey_angles:
        out.append((f"survey/fourier_theta{th:g}", _problem(records / "survey" / f"fourier_theta{th:g}.csv", th)))
    if n_truths:
        import recovery

        for k in range(n_truths):
            th = ANGLES[k % len(ANGLES)]
            nom, truths = recovery.draw_truths(th, 1 + k // len(ANGLES), seed + k)
            rec = recovery.reference_record(truths[-1], th, seed + k)
            out.append((f"reference_theta{th:g}_{k}", _problem(rec, th, nom)))
    return out


def summary_of(rows: list[dict], compile_s: dict, solvers) -> dict:
    out = {}
    for name in solvers:
        rs = [r[name] for r in rows]
        step_t = [t for r in rs for t in r["step_times_s"]]
        out[name] = {
            "problems": len(rs),
            "same_minimum_as_identify": sum(r["same_as_identify"] for r in rs),
            "reached_best": sum(r["reached_best"] for r in rs),
            "higher_basin": sum(r["higher_than_best"] for r in rs),
            "median_steps": statistics.median(r["steps"] for r in rs),
            "median_steps_to_best": statistics.median(
                r["steps_to_best"] if r["steps_to_best"] is not None else math.inf for r in rs
            ),
            "total_residual_evaluations": sum(r["residual_evaluations"] for r in rs),
            "total_jacobians": sum(r["jacobians"] for r in rs),
            "invalid_proposals": sum(r["invalid_proposals"] for r in rs),
            "median_max_step": statistics.median(r["max_step_taken"] for r in rs),
            "warm_step_median_s": statistics.median(step_t) if step_t else None,
            "compile_s": compile_s[name],
        }
    # Does the cap matter: per problem, the capped solver's end against the uncapped one's.
    for capped, uncapped in (("identify", "identify_uncapped"), ("optx_lm_capped", "optx_lm")):
        if capped not in out or uncapped not in out:
            continue
        c = [r[capped]["final_objective"] for r in rows]
        u = [r[uncapped]["final_objective"] for r in rows]
        out[uncapped]["cap_comparison"] = {
            "against": capped,
            "uncapped_higher": sum(b > a * (1 + F_TOL) for a, b in zip(c, u)),
            "capped_higher": sum(a > b * (1 + F_TOL) for a, b in zip(c, u)),
            "same_objective": sum(abs(a - b) <= F_TOL * a for a, b in zip(c, u)),
            "uncapped_higher_problems": [
                r["problem"] for r, a, b in zip(rows, c, u) if b > a * (1 + F_TOL)
            ],
            "capped_higher_problems": [
                r["problem"] for r, a, b in zip(rows, c, u) if a > b * (1 + F_TOL)
            ],
        }
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--survey", type=float, nargs="*", default=[30.0, 120.0, 180.0, 210.0, 300.0],
        help="angles of the bundled independent survey records [deg]",
    )
    ap.add_argument(
        "--truths", type=int, default=0,
        help="records of drawn truths from the independent model, made here (minutes each)",
    )
    ap.add_argument("--seed", type=int, default=300)
    ap.add_argument(
        "--solvers", nargs="+", choices=SOLVERS, default=list(SOLVERS),
        help="in this order (the first compiles the objective's shared parts)",
    )
    ap.add_argument("--max-steps", type=int, default=1500)
    ap.add_argument("--ftol", type=float, default=1e-12, help="identify: relative decrease to stop")
    ap.add_argument("--rtol", type=float, default=1e-10, help="optimistix: rtol = atol of its test")
    ap.add_argument("--json", default=str(default_result(__file__)))
    args = ap.parse_args(argv)
    print(f"load average {load_average()}", file=sys.stderr)
    load0 = load_average()
    t_all = time.perf_counter()
    probs = problems(args.survey, args.truths, args.seed)
    rows, compile_s = [], {}
    optx_lm = optx.LevenbergMarquardt(args.rtol, args.rtol)
    optx_capped = CappedLevenbergMarquardt(args.rtol, args.rtol, LMSettings().max_step)
    for pname, prob in probs:
        fun, n = prob.objective.stacked, prob.space.n_free
        runs = {
            "identify": lambda: run_identify(fun, n, 1.0, args.max_steps, args.ftol),
            "identify_uncapped": lambda: run_identify(fun, n, 1e6, args.max_steps, args.ftol),
            "optx_lm": lambda: run_optx(prob.objective, n, optx_lm, args.max_steps),
            "optx_lm_capped": lambda: run_optx(prob.objective, n, optx_capped, args.max_steps),
        }
        res = {k: runs[k]() for k in args.solvers}
        for k, r in res.items():
            compile_s.setdefault(k, r["first_call_s"])
        best = min(r["costs"][-1] for r in res.values())
        ref = res["identify" if "identify" in res else args.solvers[0]]
        row = {"problem": pname, "n": n, "m": int(jax.eval_shape(lambda x: fun(x)[0], jnp.zeros(n)).shape[0])}
        for k, r in res.items():
            final = r["costs"][-1]
            to_best = next((i for i, c in enumerate(r["costs"]) if c <= best * (1 + F_TOL)), None)
            row[k] = {
                "final_objective": final,
                "start_objective": r["costs"][0],
                "steps": r["steps"],
                "accepted": r["accepted"],
                "invalid_proposals": r["invalid_proposals"],
                "residual_evaluations": r["residual_evaluations"],
                "jacobians": r["jacobians"],
                "steps_to_best": to_best,
                "max_step_taken": r["max_step_taken"],
                "stop": r["stop"],
                "reached_best": final <= best * (1 + F_TOL),
                "higher_than_best": final > best * (1 + F_TOL),
                "same_as_identify": bool(
                    np.max(np.abs(r["u"] - ref["u"])) <= U_TOL
                    and abs(final - ref["costs"][-1]) <= F_TOL * abs(ref["costs"][-1])
                ),
                "u_distance_to_identify": float(np.max(np.abs(r["u"] - ref["u"]))),
                "warm_step_median_s": statistics.median(r["step_times_s"] or [math.nan]),
                "first_call_s": r["first_call_s"],
                "step_times_s": r["step_times_s"],
                "u": r["u"].tolist(),
            }
        rows.append(row)
        print(
            f"{pname}: "
            + "; ".join(
                f"{k} {row[k]['final_objective']:.6g} ({row[k]['steps']} steps)" for k in args.solvers
            ),
            file=sys.stderr,
        )
    summary = summary_of(rows, compile_s, args.solvers)
    for r in rows:
        for k in args.solvers:
            del r[k]["step_times_s"]
    doc = {
        "machine": machine(),
        "load_average_start": load0,
        "load_average_end": load_average(),
        "settings": {
            "model": MODEL,
            "loss": FitOptions().loss,
            "survey_angles": args.survey,
            "solvers": args.solvers,
            "truths": args.truths,
            "seed": args.seed,
            "max_steps": args.max_steps,
            "identify_ftol": args.ftol,
            "optx_rtol_atol": args.rtol,
            "max_step": LMSettings().max_step,
            "mu0": LMSettings().mu0,
            "same_minimum": {"u_max_norm": U_TOL, "objective_relative": F_TOL},
            "niced": True,
        },
        "wall_s": time.perf_counter() - t_all,
        "summary": summary,
        "problems": rows,
    }
    write_result(doc, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
