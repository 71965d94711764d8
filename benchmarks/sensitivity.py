# ruff: noqa: E501
"""Benchmark: what a derivative of the nonlinear simulation costs, and how accurate it is.

On the 80-s, 100-Hz stepping response at theta = 0
(start steady, the nominal finite-element model, the 13 parameters of Table 5 in the fit's
scaled units ``u``, :mod:`identify.parameters`), all in one process:

* one simulation with the default solver (``kvaerno5chord``), compiled, best of
  ``--repeats``;
* the forward-mode Jacobian of the attitude (24000 outputs) with 1, 3 and 13 tangents
  (``jax.jacfwd`` through ``diffeqsolve``, ``diffrax.ForwardMode``: the default), as a
  multiple of that simulation;
* the gradient of a scalar (``0.5 |rpy - rpy_ref|^2`` against a record made from other
  parameters) in forward mode through the default solver, and in reverse mode through
  diffrax's ``Kvaerno5`` (``RecursiveCheckpointAdjoint``), each as a multiple of its own
  solver's simulation;
* the 13-column Jacobian with ``flexjax.StageSensitivities`` (the default adjoint);
* the same gradient in reverse mode through the default solver, ``flexjax.ReplayAdjoint``
  (the backward pass replays the recorded steps), for the 13 parameters and for every float
  of the spacecraft model at once;
* accuracy: that gradient against the reverse-mode one, and both Jacobians against the
  exact one: forward mode through an independent explicit solver at a tight tolerance
  (``dopri8``, rtol 1e-11), itself checked against central differences of the same
  solver, where the step-size control does not swamp the difference quotient.

Compilation time is reported beside each run time (first call minus the best later one).

    python benchmarks/sensitivity.py [--duration 80] [--repeats 2] [--json OUT.json]
    python benchmarks/sensitivity.py --skip-reverse --skip-fd     # costs only (minutes)
"""

from __future__ import annotations

import argparse
import json
import time

from _common import default_result, machine, setup_jax, timed, write_result
from _common import load_average as load

setup_jax()

import diffrax  # noqa: E402
import equinox as eqx  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import flexjax as fj  # noqa: E402
from identify.parameters import NAMES, parameter_space  # noqa: E402
from identify.spacecraft import load_model  # noqa: E402

FS_HZ = 100.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=80.0, help="simulated seconds (default 80)")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--skip-reverse", action="store_true", help="no diffrax Kvaerno5 reverse mode")
    ap.add_argument("--skip-fd", action="store_true", help="no central differences")
    ap.add_argument(
        "--skip-forwardmode",
        action="store_true",
        help="no diffrax.ForwardMode Jacobians (1, 3, 13 tangents)",
    )
    ap.add_argument(
        "--rounds",
        type=int,
        default=3,
        help="rounds of (simulation, derivative, simulation) for the cost ratios (default 3)",
    )
    ap.add_argument(
        "--fd-step", type=float, default=1e-3, help="central-difference step in u (default 1e-3)"
    )
    ap.add_argument("--json", metavar="OUT.json", default=default_result(__file__))
    args = ap.parse_args(argv)

    info = {"machine": machine(), "load_before": load(), "duration_s": args.duration}
    print(json.dumps(info["machine"]), flush=True)
    print(info["load_before"], flush=True)

    sc = load_model("nominal", 0.0)
    space = parameter_space(sc, NAMES)
    u0 = jnp.zeros(13)
    # A record from other parameters, for the scalar whose gradient is taken.
    u_ref = jnp.asarray(np.random.default_rng(0).normal(0.0, 0.1, 13))

    def attitude(u, config=None, adjoint=None):
        sim = fj.simulate(
            space.spacecraft(u),
            0.0,
            duration_s=args.duration,
            fs_hz=FS_HZ,
            config=config,
            adjoint=adjoint,
            throw=False,
        )
        return sim.attitude_urad

    rec = np.asarray(jax.jit(attitude)(u_ref))
    if not np.all(np.isfinite(rec)):
        raise SystemExit("the record's parameters u_ref give no valid simulation; choose others")

    def scalar(u, config=None, adjoint=None):
        return 0.5 * jnp.sum((attitude(u, config, adjoint) - rec) ** 2)

    out = {}

    def report(name, first, best, base=None):
        row = {"compile_s": first - best, "run_s": best}
        if base is not None:
            row["simulations"] = best / base
        out[name] = row
        extra = f" = {row['simulations']:.2f} simulations" if base is not None else ""
        print(
            f"  {name}: run {best:.3f} s{extra}, compile {first - best:.1f} s  [{load()}]",
            flush=True,
        )
        return row

    # The default solver.
    f_sim = jax.jit(attitude)
    first, sim_s, _ = timed(f_sim, u0, repeats=args.repeats)
    report("simulation (kvaerno5chord)", first, sim_s)

    def ratio(name, fn):
        """Median over rounds of the derivative's time over the mean of the simulations
        timed just before and after it (robust to a machine whose speed drifts)."""
        rs = []
        for _ in range(args.rounds):
            a = timed(f_sim, u0, repeats=1)[1]
            b = timed(fn, u0, repeats=1)[1]
            c = timed(f_sim, u0, repeats=1)[1]
            rs.append(2 * b / (a + c))
        out[name]["simulations_adjacent"] = rs
        out[name]["simulations_median"] = float(np.median(rs))
        print(f"    adjacent ratios {np.round(rs, 2)}: median {np.median(rs):.2f}", flush=True)

    jac = {}
    for p in () if args.skip_forwardmode else (1, 3, 13):

        def jac_p(u, p=p):
            return jax.jacfwd(lambda x: attitude(u.at[:p].set(x)))(u[:p])

        first, best, J = timed(jax.jit(jac_p), u0, repeats=args.repeats)
        report(f"jacfwd, {p} tangents (kvaerno5chord, ForwardMode)", first, best, sim_s)
        jac[p] = np.asarray(J)
    J13 = None if args.skip_forwardmode else jac[13].reshape(-1, 13)
    f_jac = jax.jit(jax.jacfwd(lambda u: attitude(u, adjoint=fj.StageSensitivities())))
    first, best, J_stage = timed(f_jac, u0, repeats=args.repeats)
    report("jacfwd, 13 tangents (kvaerno5chord, StageSensitivities)", first, best, sim_s)
    ratio("jacfwd, 13 tangents (kvaerno5chord, StageSensitivities)", f_jac)
    J_stage = np.asarray(J_stage).reshape(-1, 13)
    if J13 is None:
        J13 = J_stage
    f_gfwd = jax.jit(jax.jacfwd(scalar))
    first, best, g_fwd = timed(f_gfwd, u0, repeats=args.repeats)
    report("gradient, forward mode (kvaerno5chord)", first, best, sim_s)
    ratio("gradient, forward mode (kvaerno5chord)", f_gfwd)
    g_fwd = np.asarray(g_fwd)
    replay = fj.ReplayAdjoint()
    f_grev = jax.jit(jax.grad(lambda u: scalar(u, adjoint=replay)))
    first, best, g_rep = timed(f_grev, u0, repeats=args.repeats)
    name_rep = "gradient, reverse mode (kvaerno5chord, ReplayAdjoint)"
    report(name_rep, first, best, sim_s)
    ratio(name_rep, f_grev)
    g_rep = np.asarray(g_rep)
    out["gradient_replay"] = g_rep.tolist()
    out["gradient_replay_vs_forward_rel"] = float(np.abs(g_rep - g_fwd).max() / np.abs(g_fwd).max())
    print(
        f"  gradient: reverse (ReplayAdjoint) vs forward (StageSensitivities): max rel "
        f"{out['gradient_replay_vs_forward_rel']:.2e}",
        flush=True,
    )

    # Every float of the spacecraft model at once: one backward pass, as for 13.
    sc_u0 = space.spacecraft(u0)
    n_floats = sum(
        x.size for x in jax.tree_util.tree_leaves(eqx.filter(sc_u0, eqx.is_inexact_array))
    )

    def scalar_sc(s):
        sim = fj.simulate(
            s, 0.0, duration_s=args.duration, fs_hz=FS_HZ, adjoint=replay, throw=False
        )
        return 0.5 * jnp.sum((sim.attitude_urad - rec) ** 2)

    f_gall = jax.jit(jax.grad(scalar_sc))
    t0 = time.perf_counter()
    jax.block_until_ready(f_gall(sc_u0))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    g_all = jax.block_until_ready(f_gall(sc_u0))
    best = time.perf_counter() - t0
    name_all = f"gradient of all {n_floats} spacecraft floats, reverse mode (ReplayAdjoint)"
    report(name_all, first, best, sim_s)
    out["spacecraft_floats"] = n_floats
    out["gradient_all_finite"] = bool(
        all(np.all(np.isfinite(x)) for x in jax.tree_util.tree_leaves(g_all))
    )
    print(
        f"  gradient forward finite: {bool(np.all(np.isfinite(g_fwd)))}; Jacobian finite: {bool(np.all(np.isfinite(J13)))}",
        flush=True,
    )
    out["gradient_forward"] = g_fwd.tolist()
    out["gradient_vs_J^T_r"] = float(
        np.abs(g_fwd - J13.T @ (np.asarray(f_sim(u0)) - rec).ravel()).max() / np.abs(g_fwd).max()
    )

    if not args.skip_reverse:
        k5 = fj.SolverConfig(solver="kvaerno5")
        first, k5_s, _ = timed(jax.jit(lambda u: attitude(u, k5)), u0, repeats=1)
        report("simulation (diffrax Kvaerno5)", first, k5_s, sim_s)
        first, best, g_rev = timed(jax.jit(jax.grad(lambda u: scalar(u, k5))), u0, repeats=1)
        row = report(
            "gradient, reverse mode (diffrax Kvaerno5, RecursiveCheckpointAdjoint)",
            first,
            best,
            sim_s,
        )
        row["own_simulations"] = best / k5_s
        g_rev = np.asarray(g_rev)
        out["gradient_reverse_kvaerno5"] = g_rev.tolist()
        print(f"  gradient forward: {np.array2string(g_fwd, precision=6)}", flush=True)
        print(f"  gradient reverse: {np.array2string(g_rev, precision=6)}", flush=True)
        rel = np.abs(g_fwd - g_rev) / np.abs(g_rev).max()
        out["gradient_forward_vs_reverse_rel"] = float(rel.max())
        print(
            f"  gradient: forward (kvaerno5chord) vs reverse (Kvaerno5): max rel {rel.max():.2e} (of max |g|)",
            flush=True,
        )
        rel = np.abs(g_rep - g_rev) / np.abs(g_rev).max()
        out["gradient_replay_vs_reverse_kvaerno5_rel"] = float(rel.max())
        print(
            f"  gradient: reverse (ReplayAdjoint) vs reverse (Kvaerno5): max rel {rel.max():.2e} (of max |g|)",
            flush=True,
        )

    tight = fj.SolverConfig(solver="dopri8", rtol=1e-11, atol=1e-17)
    # The exact Jacobian: forward mode through an explicit solver at a tight tolerance
    # (no implicit stages); checked against central differences below.
    J_exact = np.asarray(
        jax.jit(jax.jacfwd(lambda u: attitude(u, tight, diffrax.ForwardMode())))(u0)
    ).reshape(-1, 13)
    for name, J in (("ForwardMode", J13), ("StageSensitivities", J_stage)):
        cols = np.abs(J - J_exact).max(0) / np.abs(J_exact).max(0)
        out[f"jacobian_{name}_vs_exact_col_rel"] = cols.tolist()
        out[f"jacobian_{name}_vs_exact_rel"] = float(
            np.abs(J - J_exact).max() / np.abs(J_exact).max()
        )
        print(
            f"  Jacobian ({name}) vs dopri8 rtol 1e-11 forward mode: max rel "
            f"{out[f'jacobian_{name}_vs_exact_rel']:.2e}; per column max {cols.max():.2e}, median {np.median(cols):.2e}",
            flush=True,
        )
    if not args.skip_fd:
        # The gradient against central differences of the scalar through the same tight,
        # independent solve.
        s_tight = jax.jit(lambda u: scalar(u, tight))
        h = args.fd_step
        for step in (h, h / 2):
            g_fd = np.array(
                [(s_tight(u0 + step * e) - s_tight(u0 - step * e)) / (2 * step) for e in np.eye(13)]
            )
            for name, g in (("replay", g_rep), ("forward", g_fwd)):
                rel = float(np.abs(g - g_fd).max() / np.abs(g_fd).max())
                out[f"gradient_{name}_vs_fd_step{step:g}_rel"] = rel
                print(
                    f"  gradient ({name}) vs central differences of dopri8 rtol 1e-11, step {step:g}: max rel {rel:.2e}",
                    flush=True,
                )
        f_tight = jax.jit(lambda u: attitude(u, tight))
        t0 = time.perf_counter()
        h = args.fd_step
        cols = []
        for k in range(13):
            e = jnp.zeros(13).at[k].set(h)
            cols.append(
                (np.asarray(f_tight(u0 + e)) - np.asarray(f_tight(u0 - e))).ravel() / (2 * h)
            )
        J_fd = np.stack(cols, 1)
        out["fd_s"] = time.perf_counter() - t0
        col_rel = np.abs(J_exact - J_fd).max(0) / np.abs(J_fd).max(0)
        whole = float(np.abs(J_exact - J_fd).max() / np.abs(J_fd).max())
        out["jacobian_vs_fd_col_rel"] = col_rel.tolist()
        out["jacobian_vs_fd_rel"] = whole
        print(
            f"  exact Jacobian vs its central differences (step {h:g} in u): max rel {whole:.2e} "
            f"(of max |J|); per column (of its max) median {np.median(col_rel):.2e}, max {col_rel.max():.2e}",
            flush=True,
        )
        # The same with half the step: the truncation error falls 4x, rounding doubles.
        cols = []
        for k in range(13):
            e = jnp.zeros(13).at[k].set(h / 2)
            cols.append((np.asarray(f_tight(u0 + e)) - np.asarray(f_tight(u0 - e))).ravel() / h)
        J_fd2 = np.stack(cols, 1)
        out["fd_step_halved_change_rel"] = float(np.abs(J_fd2 - J_fd).max() / np.abs(J_fd).max())
        print(
            f"  central differences, step {h:g} vs {h / 2:g}: max rel change {out['fd_step_halved_change_rel']:.2e}",
            flush=True,
        )

    info["load_after"] = load()
    info["results"] = out
    j13 = out["jacfwd, 13 tangents (kvaerno5chord, StageSensitivities)"]["simulations_median"]
    gf = out["gradient, forward mode (kvaerno5chord)"]["simulations_median"]
    gr = out[name_rep]["simulations_median"]
    print(f"target: Jacobian <= 3 simulations: {j13:.2f} ({'met' if j13 <= 3 else 'NOT met'})")
    g = min(gf, gr)
    print(
        f"target: gradient <= 4 simulations: forward {gf:.2f}, reverse {gr:.2f} ({'met' if g <= 4 else 'NOT met'})"
    )
    write_result(info, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
