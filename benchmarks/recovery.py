# ruff: noqa: E501
"""Recovery study: does ``identify fit`` reach the global minimum, and do its
standard errors cover the truth, on records it did not make, from the finite-element start?

Truths are drawn around and beyond Table 5, per array angle: every IP1/T1 coefficient
``nominal + s (Table5 - nominal)``, ``s ~ U(0.5, 1.5)`` (one ``s`` per truth), times ``1 +
0.03 N(0, 1)`` of scatter each, and ``f_T1 ~ U(1.75, 1.90) Hz``; only truths with a positive
definite mass matrix at the angle are kept. Every record is 80 s at 100 Hz, steady state
with a random stepping phase, 0.02 microrad white noise, sensor ``corrected``.

Two tiers:

- **linear** (``--truths`` per angle): records through flexjax's exact linear fast path,
  following the array's turn (``flexjax.linear_steady_response``), fitted by
  :func:`identify.fit.fit_in_folder` with the default settings except the local model:
  ``--model linear`` (the same path; ``--model frozen`` is the global stage's own model,
  the linear model held at the record's mean angle, faster and approximate). The fit does
  not know the truth, the stepping phase or the noise.
- **reference** (``--reference`` per angle): records from the independent NumPy/SciPy
  implementation (``tests/reference/``: nonlinear, its own steady-state search, DOP853),
  fitted with the default settings as they are (global stage, the nonlinear model): the
  whole of ``identify fit``. ``--compare-warm`` fits each of these records a second time
  with the other warm-start setting (the linear warm stage, off by default after the
  global stage), for a paired comparison (``reference_warm_on`` in the JSON).

Per fit: whether it reached the global minimum (final data misfit at most 1.5x the misfit
at the truth, both with the fit's own objective), ``adequate``, and for every parameter
reported identifiable the error over its standard error. Per angle and tier: the rate of
reaching the global minimum, how many misses said ``adequate: true``, the 2-SE and 3-SE
coverage, and the wall time per fit.

    python benchmarks/recovery.py --angles 0 --truths 50 --json benchmarks/results/recovery_theta0.json
    python benchmarks/recovery.py --report benchmarks/results/recovery_*.json   # the tables
    python benchmarks/recovery.py --quick                             # smoke run

Without ``--json`` the results go to ``benchmarks/results/recovery.json``. Two processes
with different ``--angles`` (and ``--json`` files) use both cores of a 2-core machine.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

from _common import ROOT, default_result, machine, setup_jax, write_result

if str(ROOT / "tests" / "reference") not in sys.path:
    sys.path.insert(0, str(ROOT / "tests" / "reference"))
setup_jax()


import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import flexjax as fj  # noqa: E402
from identify.fit import (  # noqa: E402
    FitOptions,
    GlobalSearch,
    WarmStart,
    build_problem,
    fit_in_folder,
    silent,
)
from identify.objective import mass_matrix_ok  # noqa: E402
from identify.parameters import GROUPS, NAMES, read_values, with_values  # noqa: E402
from identify.records import Record  # noqa: E402
from identify.spacecraft import load_model  # noqa: E402

DURATION_S, FS_HZ, NOISE_URAD = 80.0, 100.0, 0.02
GLOBAL_FACTOR = 1.5
"""A fit reached the global minimum when its misfit is at most this times the truth's."""


def draw_truths(theta_deg: float, n: int, seed: int) -> tuple[object, np.ndarray]:
    """(nominal spacecraft, (n, 13) truths in NAMES order) as the module docstring says."""
    nom = load_model("nominal", theta_deg)
    t5 = load_model("table5", theta_deg)
    v0 = np.array([read_values(nom)[k] for k in NAMES])
    v5 = np.array([read_values(t5)[k] for k in NAMES])
    rng = np.random.default_rng(seed)
    th = jnp.array([math.radians(theta_deg)])
    out = []
    while len(out) < n:
        s = rng.uniform(0.5, 1.5)
        x = (v0 + s * (v5 - v0)) * (1.0 + 0.03 * rng.standard_normal(13))
        x[12] = rng.uniform(1.75, 1.90)
        if bool(mass_matrix_ok(with_values(nom, jnp.asarray(x)), th)):
            out.append(x)
    return nom, np.array(out)


def linear_record(nom, x, theta_deg, seed) -> Record:
    rng = np.random.default_rng(10_000 + seed)
    sc = with_values(nom, jnp.asarray(x))
    phase = float(rng.uniform(0.0, fj.step_period(sc)))
    att = np.asarray(
        fj.linear_steady_response(
            sc,
            jnp.array([math.radians(theta_deg)]),
            duration_s=DURATION_S,
            fs_hz=FS_HZ,
            phase_s=phase,
        ).attitude_urad
    )
    att = att + rng.normal(0.0, NOISE_URAD, att.shape)
    n = att.shape[0]
    meta = {"source": "benchmarks/recovery.py (linear path)", "phase_s": repr(phase)}
    return Record(np.arange(n) / FS_HZ, att, FS_HZ, theta_deg, "corrected", meta)


def reference_record(x, theta_deg, seed) -> Record:
    """The record of truth ``x`` from the independent NumPy/SciPy implementation."""
    import goes8_numpy as ref
    import make_independent_record as mir

    truth = {g: tuple(float(v) for v in x[3 * i : 3 * i + 3]) for i, g in enumerate(GROUPS)}
    truth["f_T1_hz"] = float(x[12])
    p, lam = mir.truth_params(truth, theta_deg)
    if p is None:
        raise ValueError(f"truth not physically valid over a turn (min eigenvalue {lam:g})")
    theta0 = math.radians(theta_deg)
    z, _, _ = mir.steady_state(p, theta0)
    y0 = mir.full_state(p, theta0, z)
    t, rpy, _ = ref.simulate(
        p, theta_deg, DURATION_S, FS_HZ, y0=y0, method="DOP853", rtol=mir.SIM_RTOL, atol=mir.ATOL
    )
    n = int(round(DURATION_S * FS_HZ))
    att = rpy[:n] + np.random.default_rng(20_000 + seed).normal(0.0, NOISE_URAD, (n, 3))
    meta = {"source": "benchmarks/recovery.py (tests/reference, independent)"}
    return Record(t[:n], att, FS_HZ, theta_deg, "corrected", meta)


def fit_one(record: Record, nom, x_true, opts: FitOptions, out_dir: Path) -> dict:
    problem = build_problem(record, nom, opts)
    t0 = time.perf_counter()
    res = fit_in_folder(problem, opts, out_dir, progress=silent)
    wall = time.perf_counter() - t0
    obj = problem.objective
    truth = {n: float(v) for n, v in zip(NAMES, x_true)}
    u_true = problem.space.u_of(truth)
    m_true = float(obj.data_misfit(u_true)[0])
    unc = res.uncertainty
    z = {}
    for n in unc.identifiable:
        se = unc.standard_errors[n]
        z[n] = (res.parameters[n] - truth[n]) / se if se else math.inf
    z_all = {
        n: (res.parameters[n] - truth[n]) / unc.standard_errors[n]
        for n in problem.space.free
        if unc.standard_errors.get(n)
    }
    g = res.global_search
    return {
        "misfit": float(res.final_misfit),
        "misfit_at_truth": m_true,
        "global": bool(res.final_misfit <= GLOBAL_FACTOR * m_true),
        "adequate": unc.adequate,
        "converged": bool(res.converged),
        "identifiable": list(unc.identifiable),
        "z": z,
        "z_all": z_all,
        "prior_share": dict(unc.prior_share),
        "relative_se": {n: unc.relative_standard_errors[n] for n in problem.space.free},
        "wall_s": wall,
        "truth_f_T1_hz": truth["f_T1_hz"],
        "fitted_f_T1_hz": res.parameters["f_T1_hz"],
        "global_reached_best": g.reached_best if g else None,
        "global_runner_up_ratio": (
            g.runner_up_objective / g.best_objective if g and g.runner_up_objective else None
        ),
        "uncertainty_error": unc.error,
    }


def summarise(fits: list[dict]) -> dict:
    n = len(fits)
    hits = [f for f in fits if f["global"]]
    misses = [f for f in fits if not f["global"]]
    zs = [abs(v) for f in fits for v in f["z"].values()]
    per_param: dict[str, list[float]] = {}
    for f in fits:
        for k, v in f["z"].items():
            per_param.setdefault(k, []).append(abs(v))
    return {
        "fits": n,
        "global_rate": len(hits) / n if n else None,
        "misses_adequate_true": sum(1 for f in misses if f["adequate"]),
        "hits_adequate_true": sum(1 for f in hits if f["adequate"]),
        "coverage_2se": float(np.mean(np.array(zs) <= 2)) if zs else None,
        "coverage_3se": float(np.mean(np.array(zs) <= 3)) if zs else None,
        "identifiable_estimates": len(zs),
        "per_parameter": {
            k: {
                "n": len(v),
                "cov2": float(np.mean(np.array(v) <= 2)),
                "cov3": float(np.mean(np.array(v) <= 3)),
            }
            for k, v in sorted(per_param.items())
        },
        "wall_s_median": float(np.median([f["wall_s"] for f in fits])) if fits else None,
        "wall_s_max": float(np.max([f["wall_s"] for f in fits])) if fits else None,
    }


def _report(theta, tier, i, r, made) -> None:
    print(
        f"theta {theta:g} {tier} {i}: global {r['global']} adequate {r['adequate']} "
        f"misfit {r['misfit']:.4g} (truth {r['misfit_at_truth']:.4g}), "
        f"{len(r['identifiable'])} identifiable, max |z| "
        f"{max(map(abs, r['z'].values()), default=0):.2f}, fit {r['wall_s']:.1f} s "
        f"(record {made:.0f} s)",
        flush=True,
    )


def run(args) -> dict:
    out: dict = {
        "machine": machine(),
        "settings": {
            "duration_s": DURATION_S,
            "fs_hz": FS_HZ,
            "noise_urad": NOISE_URAD,
            "truths": args.truths,
            "reference": args.reference,
            "loss": args.loss,
            "seed": args.seed,
            "global_stage": not args.no_global,
            "linear_tier_model": args.model,
            "prior_width": args.prior_width,
        },
        "angles": {},
    }
    tmp = Path(tempfile.mkdtemp(prefix="recovery-"))
    for theta in args.angles:
        nom, X = draw_truths(theta, max(args.truths, args.reference), args.seed + int(theta) + 1000)
        res = {"linear": [], "reference": []}
        glob = GlobalSearch(enabled=not args.no_global)
        pw = {} if args.prior_width is None else {"prior_width": args.prior_width}
        lin = FitOptions(
            theta_deg=theta, model=args.model, loss=args.loss, global_search=glob, **pw
        )
        for i in range(args.truths):
            rec = linear_record(nom, X[i], theta, i)
            r = fit_one(rec, nom, X[i], lin, tmp / f"lin_{theta:g}_{i}")
            res["linear"].append(r)
            print(
                f"theta {theta:g} linear {i}: global {r['global']} adequate {r['adequate']} "
                f"misfit {r['misfit']:.4g} (truth {r['misfit_at_truth']:.4g}) f_T1 "
                f"{r['truth_f_T1_hz']:.4f} -> {r['fitted_f_T1_hz']:.4f}, "
                f"{len(r['identifiable'])} identifiable, max |z| "
                f"{max(map(abs, r['z'].values()), default=0):.2f} "
                f"({max(r['z'], key=lambda k: abs(r['z'][k]), default='-')}), {r['wall_s']:.1f} s",
                flush=True,
            )
        full = FitOptions(theta_deg=theta, loss=args.loss, global_search=glob, **pw)
        for i in range(args.reference):
            t0 = time.perf_counter()
            rec = reference_record(X[i], theta, i)
            made = time.perf_counter() - t0
            r = fit_one(rec, nom, X[i], full, tmp / f"ref_{theta:g}_{i}")
            r["record_s"] = made
            res["reference"].append(r)
            _report(theta, "reference", i, r, made)
            if args.compare_warm:
                # The same record, the other warm-start setting: a paired comparison.
                other = eqx.tree_at(
                    lambda o: o.warm_start,
                    full,
                    WarmStart(enabled=not full.uses_warm_start),
                )
                key = "reference_warm_" + ("on" if other.uses_warm_start else "off")
                r2 = fit_one(rec, nom, X[i], other, tmp / f"ref2_{theta:g}_{i}")
                res.setdefault(key, []).append(r2)
                _report(theta, key, i, r2, made)
        out["angles"][f"{theta:g}"] = {
            "fits": res,
            "summary": {k: summarise(v) for k, v in res.items() if v},
        }
        write_result(out, args.json)
    return out


def report(paths: list[str]) -> None:
    rows = []
    for p in paths:
        d = json.loads(Path(p).read_text())
        for theta, a in d["angles"].items():
            for tier, s in a["summary"].items():
                rows.append((float(theta), tier, s, d["machine"]))
    print(
        "| angle | tier | fits | global min. | misses adequate | 2-SE cov. | 3-SE cov. | estimates | wall s/fit (median, max) |"
    )
    print("|---:|---|---:|---:|---:|---:|---:|---:|---:|")
    for theta, tier, s, _ in sorted(rows, key=lambda r: (r[1], r[0])):
        print(
            f"| {theta:g} | {tier} | {s['fits']} | {100 * s['global_rate']:.0f} % | "
            f"{s['misses_adequate_true']} | {100 * (s['coverage_2se'] or 0):.1f} % | "
            f"{100 * (s['coverage_3se'] or 0):.1f} % | {s['identifiable_estimates']} | "
            f"{s['wall_s_median']:.1f}, {s['wall_s_max']:.1f} |"
        )
    names = sorted({k for _, _, s, _ in rows for k in s.get("per_parameter", {})})
    if names:
        print("\nPer parameter, within 2 SE / 3 SE (fits where it was reported identifiable):\n")
        print("| angle | tier | " + " | ".join(f"`{k}`" for k in names) + " |")
        print("|---:|---|" + "---:|" * len(names))
        for theta, tier, s, _ in sorted(rows, key=lambda r: (r[1], r[0])):
            pp = s.get("per_parameter", {})
            cells = [
                f"{100 * pp[k]['cov2']:.0f} / {100 * pp[k]['cov3']:.0f} ({pp[k]['n']})"
                if k in pp
                else "-"
                for k in names
            ]
            print(f"| {theta:g} | {tier} | " + " | ".join(cells) + " |")
    if rows:
        m = rows[0][3]
        if isinstance(m, dict):
            m = f"{m.get('cpu')}, {m.get('cores')} cores"
        print(f"\nmachine: {m}")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--angles", type=float, nargs="+", default=[-90.0, 0.0, 45.0, 90.0])
    ap.add_argument("--truths", type=int, default=50, help="linear-tier truths per angle")
    ap.add_argument("--reference", type=int, default=2, help="reference-tier truths per angle")
    ap.add_argument(
        "--compare-warm",
        action="store_true",
        help="fit each reference record also with the other warm-start setting (paired)",
    )
    ap.add_argument("--loss", choices=("lines", "welch"), default="lines")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--prior-width", type=float, default=None, help="default: the fit's")
    ap.add_argument(
        "--model",
        choices=("linear", "frozen"),
        default="linear",
        help="local model of the linear tier (frozen: the global stage's, faster, approximate)",
    )
    ap.add_argument("--no-global", action="store_true", help="the local fit alone (for comparison)")
    ap.add_argument("--json", metavar="FILE", default=default_result(__file__))
    ap.add_argument("--quick", action="store_true", help="2 linear truths at theta = 0")
    ap.add_argument("--report", nargs="+", metavar="JSON", help="print the tables of saved runs")
    args = ap.parse_args(argv)
    if args.report:
        report(args.report)
        return
    if args.quick:
        args.angles, args.truths, args.reference = [0.0], 2, 0
    run(args)
    if args.json:
        report([args.json])


if __name__ == "__main__":
    main()
