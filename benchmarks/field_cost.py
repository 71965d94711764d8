"""Benchmark: what the vector field and its tangents cost, and what that does to a
simulation and to its 13-column Jacobian, in this tree and in a baseline commit.

Each tree is measured in its own process (``--tree``), alternating, ``--rounds`` times:

* the field of Eq. (13) alone, per evaluation (a ``fori_loop`` of 20000 evaluations on a
  perturbed rest state): the value; the value with 13 parameter tangents (the 13 Table 5
  parameters of ``identify.parameters``, as ``jax.jacfwd`` of a simulation propagates
  them); the 29-column state Jacobian (what the solver evaluates when it refreshes its
  iteration matrix);
* one simulation of ``--duration`` s at 100 Hz (``flexjax.simulate``, default solver and
  adjoint), compiled;
* the 13-column Jacobian of its attitude (``jax.jacfwd``, default adjoint), three times,
  each timed between two simulations and divided by their mean (the median of the three
  is ``jacobian_simulations``, robust to a machine whose speed drifts), and the compile
  times (first call minus the best later one).

    python benchmarks/field_cost.py [--baseline COMMIT] [--duration 80] [--rounds 2] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import ROOT, default_result, write_result

N_EVAL = 20000


def measure(duration: float, repeats: int = 3) -> dict:
    """The measurements above, in the tree first on ``sys.path``."""
    os.environ.setdefault("EQX_ON_ERROR", "nan")
    from flexjax.xla import apply_xla_workarounds

    apply_xla_workarounds()
    import equinox as eqx
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    import flexjax as fj
    from flexjax._eom import Dynamics, make_schedule, rest_state
    from identify.parameters import NAMES, parameter_space
    from identify.spacecraft import load_model

    sc = load_model("nominal", 0.0)
    space = parameter_space(sc, NAMES)
    u0 = jnp.zeros(space.n_free)

    def dynamics(u):
        s = space.spacecraft(u)
        return Dynamics(s, jnp.zeros(s.n_joints), make_schedule(s, 0.0, 20.0))

    dyn = dynamics(u0)
    d_dyn = jax.vmap(lambda e: eqx.filter_jvp(dynamics, (u0,), (e,))[1])(jnp.eye(space.n_free))
    y = rest_state(sc) + 1e-6 * jax.random.normal(jax.random.PRNGKey(0), rest_state(sc).shape)
    y = y.at[3].set(1.0)

    def value(dyn, y):
        def body(i, acc):
            return acc + 1e-9 * dyn(0.5, y + 1e-12 * acc)

        return jax.lax.fori_loop(0, N_EVAL, body, jnp.zeros_like(y))

    def tangents(dyn, d_dyn, y):
        def one(d, yy):
            return eqx.filter_jvp(lambda f: f(0.5, yy), (dyn,), (d,))[1]

        def body(i, acc):
            out = eqx.filter_vmap(one, in_axes=(eqx.if_array(0), None))(d_dyn, y + 1e-12 * acc)
            return acc + 1e-9 * out.sum(0)

        return jax.lax.fori_loop(0, N_EVAL, body, jnp.zeros_like(y))

    def jacobian(dyn, y):
        def body(i, acc):
            J = jax.jacfwd(lambda yy: dyn(0.5, yy))(y + 1e-12 * acc)
            return acc + 1e-9 * J.sum(0)

        return jax.lax.fori_loop(0, N_EVAL, body, jnp.zeros_like(y))

    def per_call(fn, *args, repeats=3):
        jax.block_until_ready(fn(*args))
        best = float("inf")
        for _ in range(repeats):
            t0 = time.perf_counter()
            jax.block_until_ready(fn(*args))
            best = min(best, time.perf_counter() - t0)
        return best

    out = {
        "field_us": 1e6 * per_call(eqx.filter_jit(value), dyn, y) / N_EVAL,
        "field_13_tangents_us": 1e6 * per_call(eqx.filter_jit(tangents), dyn, d_dyn, y) / N_EVAL,
        "field_state_jacobian_us": 1e6 * per_call(eqx.filter_jit(jacobian), dyn, y) / N_EVAL,
    }

    def attitude(u):
        return fj.simulate(
            space.spacecraft(u), 0.0, duration_s=duration, fs_hz=100.0, throw=False
        ).attitude_urad

    def seconds(fn):
        t0 = time.perf_counter()
        result = jax.block_until_ready(fn(u0))
        return time.perf_counter() - t0, result

    sim = jax.jit(attitude)
    sim_first, _ = seconds(sim)
    jac = jax.jit(jax.jacfwd(attitude))
    jac_first, J = seconds(jac)
    # A shared machine's speed can drift within minutes: each Jacobian is timed between
    # two simulations and compared with their mean.
    sims, jacs, ratios = [], [], []
    t_sim, _ = seconds(sim)
    for _ in range(repeats):
        t_jac, J = seconds(jac)
        t_next, _ = seconds(sim)
        sims.append(t_sim)
        jacs.append(t_jac)
        ratios.append(t_jac / (0.5 * (t_sim + t_next)))
        t_sim = t_next
    out["simulation_s"] = min(sims + [t_sim])
    out["simulation_compile_s"] = sim_first - out["simulation_s"]
    out["jacobian_s"] = min(jacs)
    out["jacobian_simulations"] = sorted(ratios)[len(ratios) // 2]
    out["jacobian_simulations_each"] = ratios
    out["jacobian_compile_s"] = jac_first - out["jacobian_s"]
    out["jacobian_max_abs"] = float(jnp.abs(J).max())
    out["flexjax"] = fj.__file__
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", help="also measure the tree at this commit (a git worktree)")
    ap.add_argument("--duration", type=float, default=80.0, help="simulated seconds (default 80)")
    ap.add_argument("--rounds", type=int, default=2, help="alternations of the trees (default 2)")
    ap.add_argument("--json", metavar="OUT.json", default=default_result(__file__))
    ap.add_argument("--tree", help=argparse.SUPPRESS)  # internal: measure this tree, print JSON
    args = ap.parse_args()
    if args.tree:
        sys.path.insert(0, args.tree)
        print(json.dumps(measure(args.duration)))
        return

    trees = {"this tree": str(ROOT)}
    with tempfile.TemporaryDirectory() as tmp:
        if args.baseline:
            wt = Path(tmp) / "baseline"
            subprocess.run(
                [
                    "git",
                    "-C",
                    str(ROOT),
                    "worktree",
                    "add",
                    "-q",
                    "--detach",
                    str(wt),
                    args.baseline,
                ],
                check=True,
            )
            trees[args.baseline] = str(wt)
        results = {name: [] for name in trees}
        try:
            for r in range(args.rounds):
                for name, path in trees.items():
                    print(f"round {r + 1}: {name} ...", file=sys.stderr, flush=True)
                    proc = subprocess.run(
                        [
                            sys.executable,
                            __file__,
                            "--tree",
                            path,
                            "--duration",
                            str(args.duration),
                        ],
                        check=True,
                        capture_output=True,
                        text=True,
                        cwd=path,
                    )
                    results[name].append(json.loads(proc.stdout.strip().splitlines()[-1]))
        finally:
            if args.baseline:
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(wt)])
    best = {
        name: {
            k: min(r[k] for r in runs)
            for k in runs[0]
            if k not in ("jacobian_max_abs", "flexjax", "jacobian_simulations_each")
        }
        for name, runs in results.items()
    }
    for name, runs in results.items():
        ratios = sorted(x for r in runs for x in r["jacobian_simulations_each"])
        best[name]["jacobian_simulations"] = ratios[len(ratios) // 2]  # median of all
    for name, b in best.items():
        print(f"{name}: " + ", ".join(f"{k} {v:.4g}" for k, v in b.items()))
    doc = {
        "date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()),
        "duration_s": args.duration,
        "best": best,
        "runs": results,
    }
    write_result(doc, args.json)


if __name__ == "__main__":
    main()
