# ruff: noqa: E501
"""Benchmark: 60 s of GOES-8 solar-array stepping at theta = 0 (N1 = 5, N2 = 2, rtol 1e-7).

Compares, in one process and on the same equations:

* flexjax (JAX + diffrax): the implicit default ``kvaerno5`` and explicit ``tsit5`` and
  ``dopri8``, compile time and run time separately;
* SciPy ``solve_ivp`` Radau and BDF on the independent NumPy reference
  (``tests/reference/goes8_numpy.py``);
* CasADi + SUNDIALS CVODES (BDF and Adams) on the same equations built symbolically
  (``benchmarks/_casadi_goes8.py``; CasADi is an optional ``bench`` dependency: skipped
  with a note when it is not installed);
* ``identify simulate --duration 60`` as a whole process (compilation included), with a
  cold and then a warm persistent compilation cache (skipped when the command is missing).

Every method starts from rest at theta = 0 with samples at 100 Hz, at rtol 1e-7 and
atol 1e-13 (the flexjax default). Errors are ``max |rpy - ref| / max |ref|`` over all
samples and axes against a tight-tolerance reference: flexjax ``dopri8`` at rtol 1e-12,
atol 1e-18, itself checked against SciPy DOP853 at rtol 1e-12 on the NumPy reference.

    python benchmarks/simulate.py                 # everything (minutes; SciPy Radau the most)
    python benchmarks/simulate.py --quick         # 10 s instead of 60 s (smoke run)
    python benchmarks/simulate.py --skip-scipy    # no SciPy runs (speed-up vs RECORDED_SCIPY)
    python benchmarks/simulate.py --json OUT.json # default benchmarks/results/simulate.json
    python benchmarks/simulate.py --profile       # where the kvaerno5 time goes (separate)

Timed runs are repeated (``--repeats``, default 2) after the first (compiling) call and the
minimum is reported; "compile" is the first call's time minus that minimum. The SciPy runs
take minutes and are run ``--scipy-repeats`` times (default 1).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import ROOT, default_result, machine, setup_jax, write_result
from _common import load_average as load

setup_jax()

import jax  # noqa: E402
import numpy as np  # noqa: E402

import flexjax as fj  # noqa: E402
from tests.reference import goes8_numpy as ref  # noqa: E402

THETA_DEG = 0.0
FS_HZ = 100.0
RTOL, ATOL = 1e-7, 1e-13
RECORDED_SCIPY = {
    "Radau": 132.0,
    "BDF": 45.0,
}  # s for 60 s, the reference baseline with --skip-scipy


def machine_info() -> dict:
    """:func:`_common.machine` with CasADi's version and the load at the start."""
    return {**machine(("casadi",)), "load": load()}


# ---------------------------------------------------------------------------------------
# Runners: each returns a dict with compile_s, run_s, runs, steps, rpy (n, 3) [urad]
# ---------------------------------------------------------------------------------------


def run_flexjax(sc, duration, solver, rtol=RTOL, atol=ATOL, repeats=2):
    cfg = fj.SolverConfig(solver=solver, rtol=rtol, atol=atol)

    def once():
        sim = fj.simulate(
            sc, np.radians(THETA_DEG), duration_s=duration, fs_hz=FS_HZ, start="rest", config=cfg
        )
        return jax.block_until_ready(sim)

    t0 = time.perf_counter()
    sim = once()
    first = time.perf_counter() - t0
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        sim = once()
        runs.append(time.perf_counter() - t0)
    return {
        "compile_s": max(first - min(runs), 0.0),
        "run_s": min(runs),
        "runs_s": runs,
        "steps": int(sim.num_steps),
        "rejected": int(sim.num_rejected),
        "rpy": np.asarray(sim.attitude_urad),
    }


def run_scipy(p, duration, method, rtol=RTOL, atol=ATOL, repeats=1):
    runs = []
    for _ in range(max(repeats, 1)):
        t0 = time.perf_counter()
        _, rpy, _ = ref.simulate(p, THETA_DEG, duration, FS_HZ, method=method, rtol=rtol, atol=atol)
        runs.append(time.perf_counter() - t0)
    return {
        "compile_s": 0.0,
        "run_s": min(runs),
        "runs_s": runs,
        "steps": None,
        "rejected": None,
        "rpy": rpy,
    }


def run_casadi(p, duration, method, rtol=RTOL, atol=ATOL, repeats=2, schur=False):
    from benchmarks import _casadi_goes8 as cg

    t0 = time.perf_counter()
    obj = cg.build(p, THETA_DEG, FS_HZ, method=method, rtol=rtol, atol=atol, schur=schur)
    build_s = time.perf_counter() - t0
    runs = []
    for _ in range(max(repeats, 1)):
        t0 = time.perf_counter()
        _, rpy = obj.run(duration)
        runs.append(time.perf_counter() - t0)
    # CVODES step counts: one more (untimed) run that reads each period's statistics.
    steps = rejected = 0
    counts = []
    orig = obj._integrator

    def counting(grid):
        F = orig(grid)

        def call(**kw):
            res = F(**kw)
            st = F.stats()
            counts.append((int(st.get("nsteps", 0)), int(st.get("netfails", 0))))
            return res

        return call

    try:
        obj._integrator = counting
        obj.run(duration)
        steps = sum(c[0] for c in counts)
        rejected = sum(c[1] for c in counts)
    except Exception:  # noqa: BLE001 - statistics are informative only
        steps = rejected = None
    finally:
        obj._integrator = orig
    return {
        "compile_s": build_s,
        "run_s": min(runs),
        "runs_s": runs,
        "steps": steps,
        "rejected": rejected,
        "rpy": rpy,
    }


def rel_error(rpy, ref_rpy) -> float:
    n = min(len(rpy), len(ref_rpy))
    return float(np.abs(rpy[:n] - ref_rpy[:n]).max() / np.abs(ref_rpy[:n]).max())


# ---------------------------------------------------------------------------------------
# identify simulate as a whole process
# ---------------------------------------------------------------------------------------


def cli_available() -> str | None:
    exe = shutil.which("identify")
    if exe is None:
        cand = Path(sys.executable).with_name("identify")
        exe = str(cand) if cand.exists() else None
    if exe is None:
        return None
    r = subprocess.run([exe, "simulate", "--help"], capture_output=True, text=True)
    return exe if r.returncode == 0 else None


def run_cli(duration) -> dict:
    exe = cli_available()
    if exe is None:
        return {"note": "`identify simulate` is not available: skipped"}
    out = {}
    with tempfile.TemporaryDirectory(prefix="flexjax-cache-") as cache:
        env = dict(os.environ, FLEXJAX_CACHE_DIR=cache)
        cmd = [
            exe,
            "simulate",
            "--theta",
            "0",
            "--duration",
            f"{duration:g}",
            "--fs",
            f"{FS_HZ:g}",
            "--out",
            str(Path(cache) / "x.csv"),
        ]
        out["command"] = " ".join(cmd[1:-1]) + " x.csv"
        for label in ("cold", "warm"):
            t0 = time.perf_counter()
            r = subprocess.run(cmd, capture_output=True, text=True, env=env)
            wall = time.perf_counter() - t0
            out[label + "_s"] = wall
            if r.returncode != 0:
                out["note"] = f"exit {r.returncode}: {(r.stderr or r.stdout).strip()[-300:]}"
                break
    return out


# ---------------------------------------------------------------------------------------
# Main benchmark
# ---------------------------------------------------------------------------------------


def fmt(x, spec):
    width = int("".join(c for c in spec if c.isdigit()) or 0)
    return "-".rjust(width) if x is None else format(x, spec)


def main_benchmark(args) -> dict:
    duration = 10.0 if args.quick else 60.0
    info = machine_info()
    print(
        f"GOES-8 stepping benchmark: theta0 = {THETA_DEG:g} deg, N1 = 5, N2 = 2, from rest, "
        f"{duration:g} s at {FS_HZ:g} Hz, rtol {RTOL:g}, atol {ATOL:g}"
    )
    print(f"machine: {info['system']}")
    print(f"cpu: {info['cpu']}, {info['cores']} cores, load {info['load']}")
    print("versions: " + ", ".join(f"{k} {v}" for k, v in info["versions"].items() if v))
    if info["XLA_FLAGS"]:
        print(f"XLA_FLAGS={info['XLA_FLAGS']}")
    sys.stdout.flush()

    sc = fj.load_spacecraft(ROOT / "identify" / "data" / "goes8.toml")
    p = ref.load_params(ROOT / "identify" / "data" / "goes8.toml", n_array=5, n_sail=2)
    results: dict[str, dict] = {}

    # Tight references.
    t0 = time.perf_counter()
    tight = run_flexjax(sc, duration, "dopri8", rtol=1e-12, atol=1e-18, repeats=1)
    ref_rpy = tight["rpy"]
    print(
        f"reference: flexjax dopri8 rtol 1e-12 atol 1e-18: {tight['steps']} steps, "
        f"{time.perf_counter() - t0:.1f} s; max |rpy| = {np.abs(ref_rpy).max(axis=0).round(4)} urad"
    )
    check = {}
    if not args.skip_scipy:
        t0 = time.perf_counter()
        _, rpy853, _ = ref.simulate(
            p, THETA_DEG, duration, FS_HZ, method="DOP853", rtol=1e-12, atol=1e-18
        )
        wall = time.perf_counter() - t0
        check = {
            "scipy_dop853_s": wall,
            "rel_diff": rel_error(rpy853, ref_rpy),
            "max_abs_diff_urad": float(np.abs(rpy853[: len(ref_rpy)] - ref_rpy).max()),
        }
        print(
            f"check: SciPy DOP853 rtol 1e-12 atol 1e-18 on the NumPy reference ({wall:.1f} s) "
            f"vs flexjax dopri8: rel. diff {check['rel_diff']:.2e} "
            f"(max {check['max_abs_diff_urad']:.2e} urad)"
        )
    sys.stdout.flush()

    plan = [
        (
            "flexjax kvaerno5chord (implicit, default)",
            lambda: run_flexjax(sc, duration, "kvaerno5chord", repeats=args.repeats),
        ),
        (
            "flexjax kvaerno5 (diffrax.Kvaerno5)",
            lambda: run_flexjax(sc, duration, "kvaerno5", repeats=min(args.repeats, 2)),
        ),
        (
            "flexjax tsit5 (explicit)",
            lambda: run_flexjax(sc, duration, "tsit5", repeats=args.repeats),
        ),
        (
            "flexjax dopri8 (explicit)",
            lambda: run_flexjax(sc, duration, "dopri8", repeats=args.repeats),
        ),
    ]
    try:
        import casadi  # noqa: F401

        plan += [
            ("CasADi CVODES BDF", lambda: run_casadi(p, duration, "bdf", repeats=args.repeats)),
            ("CasADi CVODES Adams", lambda: run_casadi(p, duration, "adams", repeats=args.repeats)),
            (
                "CasADi CVODES BDF, Schur complement",
                lambda: run_casadi(p, duration, "bdf", repeats=args.repeats, schur=True),
            ),
            (
                "CasADi CVODES Adams, Schur complement",
                lambda: run_casadi(p, duration, "adams", repeats=args.repeats, schur=True),
            ),
        ]
    except ImportError:
        print("note: casadi is not installed (pip install '.[bench]'): CasADi/SUNDIALS skipped")
    if not args.skip_scipy:
        plan += [
            ("SciPy Radau", lambda: run_scipy(p, duration, "Radau", repeats=args.scipy_repeats)),
            ("SciPy BDF", lambda: run_scipy(p, duration, "BDF", repeats=args.scipy_repeats)),
        ]
    for name, fn in plan:
        r = fn()
        r["rel_error"] = rel_error(r["rpy"], ref_rpy)
        results[name] = r
        print(
            f"  {name}: compile/construction {r['compile_s']:.2f} s, run "
            f"{r['run_s']:.3f} s (runs {', '.join(f'{x:.3f}' for x in r['runs_s'])}), "
            f"rel. error {r['rel_error']:.1e}  [{load()}]",
            flush=True,
        )

    scipy_runs = {k.split()[-1]: v["run_s"] for k, v in results.items() if k.startswith("SciPy")}
    if scipy_runs:
        base_name = min(scipy_runs, key=scipy_runs.get)
        base = scipy_runs[base_name]
        base_note = f"SciPy {base_name}, measured in this run: {base:.1f} s"
    else:
        base_name = "BDF"
        base = RECORDED_SCIPY["BDF"] * (duration / 60.0)
        base_note = (
            f"SciPy BDF as recorded in RECORDED_SCIPY (45 s for 60 s, scaled to {duration:g} s:"
            f" {base:.1f} s); not measured in this run"
        )

    cli = {}
    if not args.skip_cli:
        cli = run_cli(duration)

    # Table.
    print()
    print(
        f"{duration:g} s of stepping, theta = 0, N1 = 5, N2 = 2, rtol {RTOL:g}, atol {ATOL:g}; "
        f"{load()}"
    )
    hdr = f"{'method':54s} {'compile/constr. s':>17s} {'run s':>8s} {'steps':>7s} {'rejected':>8s} {'rel. error':>10s} {'speed-up':>8s}"
    print(hdr)
    print("-" * len(hdr))
    for name, r in results.items():
        r["speedup"] = base / r["run_s"]
        print(
            f"{name:54s} {r['compile_s']:17.2f} {r['run_s']:8.3f} {fmt(r['steps'], '7d')} "
            f"{fmt(r['rejected'], '8d')} {r['rel_error']:10.1e} {r['speedup']:7.1f}x"
        )
    print(f"speed-up: against the faster of SciPy Radau and BDF ({base_note}).")
    print(
        "rel. error: max |rpy - ref| / max |ref| over all samples and axes, ref = flexjax "
        "dopri8 rtol 1e-12 atol 1e-18."
    )
    if cli:
        if "cold_s" in cli:
            print(
                f"`identify {cli['command']}` (default --start steady) whole process: cold cache {cli['cold_s']:.1f} s"
                + (f", warm cache {cli['warm_s']:.1f} s" if "warm_s" in cli else "")
            )
        if "note" in cli:
            print(f"identify simulate: {cli['note']}")

    impl = results.get("flexjax kvaerno5chord (implicit, default)")
    if impl is not None:
        print(
            f"target 20x vs faster SciPy: kvaerno5chord {impl['speedup']:.1f}x "
            f"({'met' if impl['speedup'] >= 20 else 'NOT met'})"
        )
    if "warm_s" in cli:
        print(
            f"target identify simulate < 20 s: cold {cli['cold_s']:.1f} s "
            f"({'met' if cli['cold_s'] < 20 else 'not met'}), warm {cli['warm_s']:.1f} s "
            f"({'met' if cli['warm_s'] < 20 else 'not met'})"
        )

    return {
        "duration_s": duration,
        "theta_deg": THETA_DEG,
        "fs_hz": FS_HZ,
        "rtol": RTOL,
        "atol": ATOL,
        "machine": info,
        "load_end": load(),
        "reference": {
            "method": "flexjax dopri8 rtol 1e-12 atol 1e-18",
            "steps": tight["steps"],
            "max_abs_urad": np.abs(ref_rpy).max(axis=0).tolist(),
            "scipy_check": check,
        },
        "speedup_baseline": {"method": f"SciPy {base_name}", "run_s": base, "note": base_note},
        "results": {k: {kk: vv for kk, vv in v.items() if kk != "rpy"} for k, v in results.items()},
        "identify_simulate": cli,
    }


# ---------------------------------------------------------------------------------------
# Profile of the implicit solve
# ---------------------------------------------------------------------------------------


def profile(args) -> dict:
    """Where the kvaerno5 time goes, and which solver settings change it."""
    import diffrax
    import equinox as eqx
    import jax.numpy as jnp
    import lineax as lx
    import optimistix as optx

    duration = 10.0 if args.quick else 60.0
    info = machine_info()
    print(
        f"profile of the implicit solve: {duration:g} s from rest, theta 0, rtol {RTOL:g}, "
        f"atol {ATOL:g}"
    )
    print(f"cpu: {info.get('cpu')}, nproc {info['nproc']}, {info['load']}")
    if info["XLA_FLAGS"]:
        print(f"XLA_FLAGS={info['XLA_FLAGS']}")
    sc = fj.load_spacecraft(ROOT / "identify" / "data" / "goes8.toml")
    lay = fj.StateLayout.of(sc)
    out: dict = {"machine": info, "micro_us": {}, "variants": {}}

    # --- micro-benchmarks inside a compiled loop -----------------------------------------
    sched = fj.make_schedule(sc, 0.0, duration, 0.0)
    dyn = fj.Dynamics(sc, jnp.zeros(sc.n_joints), sched)
    y0 = fj.rest_state(sc) + 1e-6 * jnp.arange(lay.size, dtype=float)
    N = 20_000
    A = jnp.eye(lay.size) + 0.01 * jax.random.normal(jax.random.PRNGKey(0), (lay.size,) * 2)
    lu = jax.scipy.linalg.lu_factor(A)
    Mpd = fj.mass_matrix(sc, jnp.zeros(sc.n_joints))
    A0 = jax.jacfwd(lambda yy: dyn(0.1, yy))(y0)
    W0 = jnp.linalg.inv(jnp.eye(lay.size) - 1e-3 * 0.26 * A0)
    from flexjax._dense import spd_solve
    from flexjax._esdirk import _iteration_inverse

    def jac(d, t, y):
        return jax.jacfwd(lambda yy: d(t, yy))(y)

    bodies = {
        "vector field": lambda d: lambda i, y: y + 1e-9 * d(i * 1e-3, y),
        "Jacobian (jacfwd of the vector field)": lambda d: (
            lambda i, y: y + 1e-9 * jac(d, i * 1e-3, y)[0]
        ),
        "Jacobian + lineax LU solve of I - h J": lambda d: (
            lambda i, y: (
                y
                + 1e-9
                * lx.linear_solve(
                    lx.MatrixLinearOperator(jnp.eye(lay.size) - 1e-3 * jac(d, i * 1e-3, y)),
                    y,
                    lx.LU(),
                ).value
            )
        ),
        f"LU factor + solve, {lay.size}x{lay.size} (jnp.linalg.solve)": lambda d: (
            lambda i, y: y + 1e-9 * jnp.linalg.solve(A + 1e-12 * y[0], y)
        ),
        f"LU triangular solves only, {lay.size}": lambda d: (
            lambda i, y: y + 1e-9 * jax.scipy.linalg.lu_solve(lu, y)
        ),
        f"LAPACK solve of a {lay.n_v}x{lay.n_v} SPD matrix (jnp.linalg.solve)": lambda d: (
            lambda i, y: y.at[: lay.n_v].add(
                1e-9 * jnp.linalg.solve(Mpd + 1e-12 * y[0], y[: lay.n_v])
            )
        ),
        "the same by unrolled Gauss-Jordan (flexjax spd_solve, in the field)": lambda d: (
            lambda i, y: y.at[: lay.n_v].add(1e-9 * spd_solve(Mpd + 1e-12 * y[0], y[: lay.n_v]))
        ),
        f"inverse of {lay.size}x{lay.size} I - h gamma J (jnp.linalg.inv)": lambda d: (
            lambda i, y: y + 1e-9 * jnp.linalg.inv(A + 1e-12 * y[0])[0]
        ),
        "Newton-Schulz update of that inverse (Kvaerno5Chord)": lambda d: (
            lambda i, y: y + 1e-9 * _iteration_inverse(A0 + 1e-12 * y[0], 1e-3, W0)[0]
        ),
    }
    print(f"\ncost inside a compiled lax.fori_loop of {N} iterations (min of 3):")
    for name, body in bodies.items():
        f = eqx.filter_jit(lambda d, y, body=body: jax.lax.fori_loop(0, N, body(d), y))
        jax.block_until_ready(f(dyn, y0))
        ts = []
        for _ in range(3):
            t0 = time.perf_counter()
            jax.block_until_ready(f(dyn, y0))
            ts.append(time.perf_counter() - t0)
        us = min(ts) / N * 1e6
        out["micro_us"][name] = us
        print(f"  {name:52s} {us:7.2f} us")

    # --- one solver step at a fixed step size ---------------------------------------------
    print("\none step of each solver at h = 3 ms inside a compiled loop of 2000 steps (min of 3):")
    term = diffrax.ODETerm(dyn)
    ys = fj.periodic_state(sc, jnp.zeros(sc.n_joints))
    steppers = {
        "diffrax.Kvaerno5 (Jacobian, LU, VeryChord every step)": diffrax.Kvaerno5(
            root_finder=diffrax.VeryChord(rtol=RTOL, atol=ATOL)
        ),
        "flexjax Kvaerno5Chord (default)": fj.Kvaerno5Chord(
            root_finder=diffrax.VeryChord(rtol=RTOL, atol=ATOL, norm=optx.rms_norm)
        ),
        "diffrax.Dopri8 (explicit, 12 stages)": diffrax.Dopri8(),
    }
    for name, solver in steppers.items():
        h, n_steps = 3e-3, 2000

        def run_steps(y, solver=solver, h=h, n_steps=n_steps):
            t0_ = jnp.asarray(0.1)
            st = solver.init(term, t0_, t0_ + h, y, None)

            def body(i, c):
                y, st = c
                ta = t0_ + i * h
                y1, _, _, st, _ = solver.step(term, ta, ta + h, y, None, st, jnp.array(False))
                return y1, st

            return jax.lax.fori_loop(0, n_steps, body, (y, st))[0]

        f = jax.jit(run_steps)
        jax.block_until_ready(f(ys))
        tt = []
        for _ in range(3):
            t0 = time.perf_counter()
            jax.block_until_ready(f(ys))
            tt.append(time.perf_counter() - t0)
        us = min(tt) / n_steps * 1e6
        out["micro_us"]["step: " + name] = us
        print(f"  {name:52s} {us:7.1f} us")

    # --- solver variants --------------------------------------------------------------------
    ts_out = fj.sample_times(duration, FS_HZ)
    t_end = float(ts_out[-1])
    tight = fj.simulate(
        sc,
        0.0,
        duration_s=duration,
        fs_hz=FS_HZ,
        start="rest",
        config=fj.SolverConfig(solver="dopri8", rtol=1e-12, atol=1e-18),
    )
    ref_att = np.asarray(tight.attitude)

    w = np.ones(lay.size)
    w[0:3] = 0.0  # R
    w[lay.n_q : lay.n_q + 3] = 0.0  # V
    w = jnp.asarray(w)

    def norm_ignore_RV(y):
        return jnp.sqrt(jnp.sum((w * y) ** 2) / jnp.sum(w))

    def make(solver, ctrl_kw, norm):
        @eqx.filter_jit
        def run(sc):
            sch = fj.make_schedule(sc, 0.0, t_end, 0.0)
            d = fj.Dynamics(sc, jnp.zeros(sc.n_joints), sch)
            kw = dict(rtol=RTOL, atol=ATOL)
            kw.update(ctrl_kw)
            if norm is not None:
                kw["norm"] = norm
            c = diffrax.ClipStepSizeController(diffrax.PIDController(**kw), jump_ts=sch.all_times())
            sol = diffrax.diffeqsolve(
                diffrax.ODETerm(d),
                solver,
                0.0,
                t_end,
                1e-3,
                fj.rest_state(sc),
                saveat=diffrax.SaveAt(ts=ts_out),
                stepsize_controller=c,
                max_steps=500_000,
                throw=False,
            )
            att = jax.vmap(fj.rotation_vector)(sol.ys[:, 3:7])
            return (
                att,
                sol.stats["num_steps"],
                sol.stats["num_rejected_steps"],
                sol.result == diffrax.RESULTS.successful,
            )

        return run

    K5 = diffrax.Kvaerno5
    KC = fj.Kvaerno5Chord
    chord = dict(pcoeff=0.1, icoeff=0.3)
    variants = [
        ("Kvaerno5Chord (flexjax default, PID 0.1/0.3)", KC(rtol=RTOL, atol=ATOL), chord, None),
        ("Kvaerno5Chord kappa_fast 0.1", KC(rtol=RTOL, atol=ATOL, kappa_fast=0.1), chord, None),
        ("Kvaerno5Chord 2 iterations a stage", KC(rtol=RTOL, atol=ATOL, iterations=2), chord, None),
        ("kvaerno5 default (PID 0/1, VeryChord, 10 its)", K5(), {}, None),
        ("PID pcoeff 0.3 icoeff 0.4", K5(), dict(pcoeff=0.3, icoeff=0.4), None),
        ("PID pcoeff 0.2 icoeff 0.6", K5(), dict(pcoeff=0.2, icoeff=0.6), None),
        ("PID pcoeff 0.1 icoeff 0.3", K5(), dict(pcoeff=0.1, icoeff=0.3), None),
        ("PID 0/1 factormax 5", K5(), dict(factormax=5.0), None),
        ("PID 0/1 factormin 0.1", K5(), dict(factormin=0.1), None),
        ("PID 0/1 safety 0.8", K5(), dict(safety=0.8), None),
        ("PID 0/1 dtmin 1e-6", K5(), dict(dtmin=1e-6), None),
        ("root_find_max_steps 4", K5(root_find_max_steps=4), {}, None),
        ("root_find_max_steps 6", K5(root_find_max_steps=6), {}, None),
        (
            "VeryChord kappa 0.1",
            K5(root_finder=diffrax.VeryChord(rtol=RTOL, atol=ATOL, kappa=0.1)),
            {},
            None,
        ),
        (
            "VeryChord kappa 1e-3",
            K5(root_finder=diffrax.VeryChord(rtol=RTOL, atol=ATOL, kappa=1e-3)),
            {},
            None,
        ),
        ("error norm ignores R, V", K5(), {}, norm_ignore_RV),
        ("PID 0.1/0.3 + norm ignores R, V", K5(), dict(pcoeff=0.1, icoeff=0.3), norm_ignore_RV),
    ]
    if args.variants:
        keep = [int(i) for i in args.variants.split(",")]
        variants = [variants[i] for i in keep]
    print(
        f"\nkvaerno5 variants ({duration:g} s; run = min of {args.repeats}; "
        "rel. error vs dopri8 rtol 1e-12):"
    )
    for name, solver, kw, norm in variants:
        run = make(solver, kw, norm)
        t0 = time.perf_counter()
        res = jax.block_until_ready(run(sc))
        first = time.perf_counter() - t0
        runs = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            res = jax.block_until_ready(run(sc))
            runs.append(time.perf_counter() - t0)
        att, ns, nr, ok = res
        err = float(np.abs(np.asarray(att) - ref_att).max() / np.abs(ref_att).max())
        r = {
            "compile_s": first - min(runs),
            "run_s": min(runs),
            "runs_s": runs,
            "steps": int(ns),
            "rejected": int(nr),
            "rel_error": err,
            "ok": bool(ok),
            "us_per_step": min(runs) / max(int(ns), 1) * 1e6,
            "load": load(),
        }
        out["variants"][name] = r
        print(
            f"  {name:48s} compile {r['compile_s']:5.1f} s run {r['run_s']:6.3f} s "
            f"steps {r['steps']:6d} rej {r['rejected']:5d} {r['us_per_step']:6.1f} us/step "
            f"err {err:.1e}{'' if ok else ' FAILED'}  [{r['load']}]",
            flush=True,
        )
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="10 s instead of 60 s (smoke run)")
    ap.add_argument("--skip-scipy", action="store_true", help="skip the SciPy runs (minutes)")
    ap.add_argument("--skip-cli", action="store_true", help="skip the `identify simulate` timing")
    ap.add_argument(
        "--json",
        metavar="OUT.json",
        default=None,
        help="write the results as JSON "
        "(default benchmarks/results/simulate.json; with --profile simulate_profile.json)",
    )
    ap.add_argument(
        "--repeats", type=int, default=5, help="timed runs after compiling (min reported)"
    )
    ap.add_argument("--scipy-repeats", type=int, default=1, help="timed SciPy runs (default 1)")
    ap.add_argument(
        "--profile",
        action="store_true",
        help="profile the kvaerno5 solve and compare solver settings (instead of the benchmark)",
    )
    ap.add_argument(
        "--variants", metavar="I,J,...", help="with --profile: only these variants (indices)"
    )
    args = ap.parse_args(argv)
    result = profile(args) if args.profile else main_benchmark(args)
    if args.json is None:
        args.json = default_result("simulate_profile" if args.profile else __file__)
    write_result(result, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
