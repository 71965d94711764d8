"""Benchmark and validation of the exact linear fast path.

In one process:

* **loss + gradient**: the PSD-matching loss (``identify.loss``, default settings) of an
  80-s, 100-Hz steady-state response against a record, and its gradient with respect to
  every spacecraft array, through the linear path (``flexjax.linear_steady_response``) and
  through the nonlinear implicit simulation (``flexjax.simulate``, Kvaerno5, rtol 1e-7);
  compile time and run time separately;
* **landscape**: a 50 x 50 grid of the loss over two Table 5 parameters (array IP1 h_x and
  T1 frequency), linear path, compilation included;
* **accuracy** (``--accuracy``): linear versus nonlinear steady-state response at
  theta = -90, 0, 45, 90 deg (Table 5), attitude after removing a degree-1 trend, relative
  to the nonlinear response's largest value (angle-tracking linear path, the default); the
  same with the step scaled by 1e-2 (the linear regime) and over the first 10 s;
  and the PSD loss between linear and nonlinear relative to the loss between the nominal
  and Table 5 models; the same for the model frozen at the start angle
  (``track_angle=False``).

    python benchmarks/linear.py                  # timings (minutes)
    python benchmarks/linear.py --accuracy       # + validation (several times longer)
    python benchmarks/linear.py --skip-nonlinear # linear timings only
    python benchmarks/linear.py --json OUT.json  # default benchmarks/results/linear.json

Timed runs are repeated (``--repeats``, default 30 for the linear path, 2 for the nonlinear
one) after the first (compiling) call; the minimum and the median are reported.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from _common import ROOT, default_result, load_average, machine, setup_jax, timed_runs, write_result

setup_jax()

import equinox as eqx  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import flexjax as fj  # noqa: E402
from flexjax._linear_response import linear_steady_response  # noqa: E402
from flexjax.spectra import remove_polynomial  # noqa: E402
from identify import loss as L  # noqa: E402

GOES8 = ROOT / "identify" / "data" / "goes8.toml"
DURATION, FS = 80.0, 100.0
PHASE = 0.37
ANGLES = (-90.0, 0.0, 45.0, 90.0)
DELTA_DEG = 0.007


def timed(fn, *args, repeats):
    """``(out, stats)``: :func:`_common.timed_runs` as compile time, min and median [ms]."""
    first, runs, out = timed_runs(fn, *args, repeats=repeats)
    return out, {
        "compile_s": max(first - min(runs), 0.0),
        "min_ms": 1e3 * min(runs),
        "median_ms": 1e3 * float(np.median(runs)),
        "repeats": repeats,
    }


def load(theta_deg, variant="table5"):
    return fj.load_spacecraft(GOES8, variant=variant, theta_deg=theta_deg)


def loss_fns(rs, theta_rad, nl_config=None):
    def lin(sc, phase):
        r = linear_steady_response(sc, theta_rad, duration_s=DURATION, fs_hz=FS, phase_s=phase)
        return L.loss(r.attitude_urad, rs, FS)

    def nonlin(sc, phase):
        s = fj.simulate(
            sc,
            theta_rad,
            duration_s=DURATION,
            fs_hz=FS,
            phase_s=phase,
            config=nl_config,
            throw=False,
        )
        return L.loss(s.attitude_urad, rs, FS)

    return lin, nonlin


def bench_loss_grad(repeats, nl_repeats, skip_nonlinear):
    truth = load(0.0)
    model = load(0.0, variant=None)  # nominal: a point away from the minimum
    rec = linear_steady_response(truth, 0.0, duration_s=DURATION, fs_hz=FS).attitude_urad
    rs = L.precompute(rec, FS)
    # Reverse mode over every leaf of the spacecraft: the nonlinear side is diffrax's
    # Kvaerno5 (the default solver, kvaerno5chord, is differentiated in forward mode only).
    lin, nonlin = loss_fns(rs, 0.0, nl_config=fj.SolverConfig(solver="kvaerno5"))
    phase = jnp.asarray(PHASE)
    out = {}
    f_lin = eqx.filter_jit(eqx.filter_value_and_grad(lin))
    (v_lin, g_lin), out["linear_loss_grad"] = timed(f_lin, model, phase, repeats=repeats)
    _, out["linear_loss"] = timed(eqx.filter_jit(lin), model, phase, repeats=repeats)
    out["linear_loss_value"] = float(v_lin)
    if not skip_nonlinear:
        f_nl = eqx.filter_jit(eqx.filter_value_and_grad(nonlin))
        (v_nl, g_nl), out["nonlinear_loss_grad"] = timed(f_nl, model, phase, repeats=nl_repeats)
        out["nonlinear_loss_value"] = float(v_nl)
        a = np.concatenate(
            [
                np.ravel(x)
                for x in jax.tree_util.tree_leaves(eqx.filter(g_lin, eqx.is_inexact_array))
            ]
        )
        b = np.concatenate(
            [np.ravel(x) for x in jax.tree_util.tree_leaves(eqx.filter(g_nl, eqx.is_inexact_array))]
        )
        out["gradient_rel_diff"] = float(np.linalg.norm(a - b) / np.linalg.norm(b))
        out["speedup_loss_grad"] = (
            out["nonlinear_loss_grad"]["min_ms"] / out["linear_loss_grad"]["min_ms"]
        )
    return out


def bench_landscape(n=50):
    truth = load(0.0)
    rec = linear_steady_response(
        truth, 0.0, duration_s=DURATION, fs_hz=FS, phase_s=0.8
    ).attitude_urad
    rs = L.precompute(rec, FS)
    arr = truth.appendage("array")
    i_ip1, i_t1 = arr.mode_names.index("IP1"), arr.mode_names.index("T1")
    h0, f0 = float(arr.h[0, i_ip1]), float(arr.frequency_hz[i_t1])
    hs = h0 * np.linspace(0.8, 1.2, n)
    fs = f0 * np.linspace(0.95, 1.05, n)
    k = [j for j, a in enumerate(truth.appendages) if a.name == "array"][0]

    def one(p):
        a = truth.appendages[k]
        sc = eqx.tree_at(
            lambda s: (s.appendages[k].h, s.appendages[k].frequency_hz),
            truth,
            (a.h.at[0, i_ip1].set(p[0]), a.frequency_hz.at[i_t1].set(p[1])),
        )
        r = linear_steady_response(sc, 0.0, duration_s=DURATION, fs_hz=FS, phase_s=PHASE)
        return L.loss(r.attitude_urad, rs, FS)

    grid = jnp.asarray(np.stack(np.meshgrid(hs, fs, indexing="ij"), -1).reshape(-1, 2))

    @jax.jit
    def landscape(g):
        return jax.lax.map(one, g)  # sequential: a vmapped expm evaluates every branch

    t0 = time.perf_counter()
    vals = np.asarray(jax.block_until_ready(landscape(grid))).reshape(n, n)
    total = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(landscape(grid))
    again = time.perf_counter() - t0
    imin = np.unravel_index(np.argmin(vals), vals.shape)
    return {
        "points": n * n,
        "total_s_incl_compile": total,
        "second_call_s": again,
        "per_point_ms": 1e3 * again / (n * n),
        "argmin": {"h_IP1_x": float(hs[imin[0]]), "f_T1_hz": float(fs[imin[1]])},
        "truth": {"h_IP1_x": h0, "f_T1_hz": f0},
        "finite": bool(np.all(np.isfinite(vals))),
    }


def rel(a, b, degree=1):
    a = np.asarray(remove_polynomial(jnp.asarray(a), degree))
    b = np.asarray(remove_polynomial(jnp.asarray(b), degree))
    return float(np.abs(a - b).max() / np.abs(b).max()), (
        np.abs(a - b).max(0) / np.abs(b).max(0)
    ).tolist()


def accuracy():
    out = {}
    for th in ANGLES:
        sc = load(th)
        nom = load(th, variant=None)
        t = math.radians(th)
        row = {}
        t0 = time.perf_counter()
        nl = np.asarray(fj.simulate(sc, t, duration_s=DURATION, fs_hz=FS, phase_s=PHASE).attitude)
        row["nonlinear_s"] = time.perf_counter() - t0
        lin = np.asarray(
            linear_steady_response(sc, t, duration_s=DURATION, fs_hz=FS, phase_s=PHASE).attitude
        )
        row["rel_80s"], row["rel_80s_axes"] = rel(lin, nl)
        row["rel_80s_deg2"], _ = rel(lin, nl, 2)
        n10 = int(10 * FS)
        row["rel_first_10s"], row["rel_first_10s_axes"] = rel(lin[:n10], nl[:n10])
        frozen = np.asarray(
            linear_steady_response(
                sc, t, duration_s=DURATION, fs_hz=FS, phase_s=PHASE, track_angle=False
            ).attitude
        )
        row["rel_80s_frozen"], row["rel_80s_frozen_axes"] = rel(frozen, nl)
        # PSD loss: linear vs nonlinear, against nominal vs Table 5 (both nonlinear).
        rs = L.precompute(nl * 1e6, FS)
        nl_nom = np.asarray(
            fj.simulate(nom, t, duration_s=DURATION, fs_hz=FS, phase_s=PHASE).attitude
        )
        ref_loss = float(L.loss(jnp.asarray(nl_nom * 1e6), rs, FS))
        row["loss_lin_vs_nl"] = float(L.loss(jnp.asarray(lin * 1e6), rs, FS))
        row["loss_frozen_vs_nl"] = float(L.loss(jnp.asarray(frozen * 1e6), rs, FS))
        row["loss_nominal_vs_table5"] = ref_loss
        row["loss_ratio"] = row["loss_lin_vs_nl"] / ref_loss
        row["loss_ratio_frozen"] = row["loss_frozen_vs_nl"] / ref_loss
        # The linear regime: the step scaled by 1e-2 (amplitudes and the array's turn).
        small = eqx.tree_at(
            lambda s: s.appendages[0].motor.step, sc, sc.appendages[0].motor.step * 1e-2
        )
        nl_s = np.asarray(
            fj.simulate(small, t, duration_s=DURATION, fs_hz=FS, phase_s=PHASE).attitude
        )
        lin_s = np.asarray(
            linear_steady_response(small, t, duration_s=DURATION, fs_hz=FS, phase_s=PHASE).attitude
        )
        row["rel_80s_step_x0.01"], row["rel_80s_step_x0.01_axes"] = rel(lin_s, nl_s)
        out[f"{th:g}"] = row
        print(f"theta {th:g}: {json.dumps(row)}", flush=True)
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=30)
    p.add_argument("--nl-repeats", type=int, default=2)
    p.add_argument("--skip-nonlinear", action="store_true")
    p.add_argument("--accuracy", action="store_true")
    p.add_argument("--skip-timing", action="store_true", help="only the accuracy part")
    p.add_argument("--json", type=Path, default=default_result(__file__))
    a = p.parse_args(argv)
    res = {"machine": machine(), "duration_s": DURATION, "fs_hz": FS}
    if not a.skip_timing:
        res["loss_grad"] = bench_loss_grad(a.repeats, a.nl_repeats, a.skip_nonlinear)
        print(json.dumps(res["loss_grad"], indent=1), flush=True)
        res["landscape"] = bench_landscape()
        print(json.dumps(res["landscape"], indent=1), flush=True)
    if a.accuracy:
        res["accuracy"] = accuracy()
    res["load_end"] = load_average()
    write_result(res, a.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
