# ruff: noqa: E501
"""Benchmark: the whole ``identify fit --theta 0`` (issue 4), and what its gradients cost.

Measures, in one run on the bundled theta = 0 record (``data/records/goes8_theta0_table5.csv``,
13 free parameters, the CLI defaults: Levenberg-Marquardt, linear warm start, then the
nonlinear model):

1. **The whole command** ``identify fit --theta 0 --out DIR`` as a subprocess, twice: with
   a cold persistent compilation cache (``FLEXJAX_CACHE_DIR`` = a fresh folder) and warm
   (the same folder again). Misfit reduction and iterations come from ``DIR/fit.json``; a
   compile/iteration split is *estimated* from the progress lines (one per iteration, with
   the elapsed seconds; the first two lines of each stage come after the compilation of
   ``lm_init`` and ``lm_step``).
2. **The same fit in this process** (``identify.fit.run_fit``, no persistent cache), with
   the compilation measured exactly: JAX reports the time spans of every trace, lowering
   and XLA compile (``jax.monitoring``); their union inside each iteration is the
   compilation, the rest is running. Also (unless ``--skip-lm-direct``) the LM fit with
   the nonlinear model from u = 0 without the warm start: the counterpart of the
   finite-difference fit of point 4.
3. **Cost of one gradient against one forward simulation**, compiled, best of
   ``--repeats``: ``obj.data_misfit(u)`` (one simulation), ``jax.grad`` of
   ``0.5 |stacked|^2`` (reverse mode, diffrax ``RecursiveCheckpointAdjoint``), and the
   forward-mode Jacobian of the stacked residual (``identify.lm._jac``: 13 tangents in one
   pass, what LM uses), for the nonlinear model and the linear fast path, at u = 0. Also the
   2-point finite-difference Jacobian (SciPy's default step) against the forward-mode one.
4. **The same fit driven by finite differences**: ``scipy.optimize.least_squares``
   (``method="trf"``, ``jac="2-point"``, ``x_scale=1``, ``ftol`` = the fit's 1e-4, ``gtol`` =
   the fit's 1e-6) on the stacked residual (a NumPy wrapper around a jitted
   ``obj.stacked``), from u = 0, for the nonlinear model (bounded by ``--fd-max-nfev``) and
   for the linear fast path (cheap, to compare iteration counts with LM's warm stage).

    python benchmarks/fit.py                       # everything (tens of minutes on 2 cores)
    python benchmarks/fit.py --quick               # smoke run: 25 s simulated, few iterations
    python benchmarks/fit.py --skip-cli --skip-fd  # in-process fit and gradient costs only
    python benchmarks/fit.py --fd-max-nfev 5       # bound the nonlinear finite-difference fit
    python benchmarks/fit.py --json out.json

Times are wall-clock seconds on this machine; the load average is printed before and after,
since a shared machine inflates every number.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import math
import os
import platform
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

# As the CLI (identify/cli.py): equinox runtime errors as NaNs, set before equinox is imported,
# so the in-process code is the code `identify fit` runs.
os.environ.setdefault("EQX_ON_ERROR", "nan")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import flexjax as fj  # noqa: E402
from identify.fit import FitOptions, build_problem, run_fit, with_model  # noqa: E402
from identify.lm import _jac  # noqa: E402
from identify.records import read_record  # noqa: E402
from identify.spacecraft import default_spacecraft_file  # noqa: E402

THETA_DEG = 0.0
RECORD = ROOT / "data" / "records" / "goes8_theta0_table5.csv"
# The CLI defaults (identify/commands/fit.py), which the in-process fits copy.
CLI_MAX_ITER, CLI_WARM_MAX_ITER, FTOL, GTOL = 10, 60, 1e-4, 1e-6
QUICK = {"sim_duration_s": 25.0, "max_iter": 2, "warm_max_iter": 60, "fd_max_nfev": 2}
TARGET_S = 300.0


# ---------------------------------------------------------------------------------------
# Machine and package information
# ---------------------------------------------------------------------------------------


def load() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "unknown"


def machine_info() -> dict:
    info = {
        "uname": " ".join(platform.uname()),
        "nproc": os.cpu_count(),
        "cpu": platform.processor(),
    }
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=10).stdout
        for line in out.splitlines():
            if line.startswith("Model name"):
                info["cpu"] = line.split(":", 1)[1].strip()
    except (OSError, subprocess.SubprocessError):
        pass
    try:
        info["nproc"] = int(subprocess.run(["nproc"], capture_output=True, text=True).stdout)
    except (OSError, ValueError):
        pass
    try:
        info["uptime"] = subprocess.run(
            ["uptime"], capture_output=True, text=True, timeout=10
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        info["uptime"] = None
    info["load_start"] = load()
    versions = {"python": platform.python_version()}
    for pkg in (
        "jax",
        "jaxlib",
        "diffrax",
        "equinox",
        "lineax",
        "optimistix",
        "optax",
        "numpy",
        "scipy",
    ):
        try:
            versions[pkg] = importlib.metadata.version(pkg)
        except importlib.metadata.PackageNotFoundError:
            versions[pkg] = None
    info["versions"] = versions
    info["XLA_FLAGS"] = os.environ.get("XLA_FLAGS", "")
    try:
        info["git"] = subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(ROOT), "status", "--porcelain", "--", "flexjax", "identify"],
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout.strip()
        info["git_dirty_library"] = bool(dirty)
    except (OSError, subprocess.SubprocessError):
        pass
    return info


# ---------------------------------------------------------------------------------------
# Compilation time, from JAX's own events
# ---------------------------------------------------------------------------------------


class CompileClock:
    """Union of the time spans JAX spends tracing, lowering and compiling (``jax.monitoring``).

    Nested traces (a jitted function inside another) overlap; the union counts them once.
    """

    EVENTS = (
        "/jax/core/compile/jaxpr_trace_duration",
        "/jax/core/compile/jaxpr_to_mlir_module_duration",
        "/jax/core/compile/backend_compile_duration",
    )

    def __init__(self):
        self.spans: list[tuple[float, float]] = []
        self.lock = threading.Lock()
        jax.monitoring.register_event_time_span_listener(self._listen)

    def _listen(self, event, start_time, end_time, **kw):
        if event in self.EVENTS:
            with self.lock:
                self.spans.append((start_time, end_time))

    def between(self, t0: float, t1: float) -> float:
        """Seconds of compilation inside ``[t0, t1]`` (``time.time()`` stamps)."""
        with self.lock:
            spans = sorted((max(a, t0), min(b, t1)) for a, b in self.spans if b > t0 and a < t1)
        total, cur_a, cur_b = 0.0, None, None
        for a, b in spans:
            if cur_b is None or a > cur_b:
                if cur_b is not None:
                    total += cur_b - cur_a
                cur_a, cur_b = a, b
            else:
                cur_b = max(cur_b, b)
        if cur_b is not None:
            total += cur_b - cur_a
        return total


CLOCK = CompileClock()


# ---------------------------------------------------------------------------------------
# 1. The whole command
# ---------------------------------------------------------------------------------------

PROGRESS = re.compile(
    r"iter\s+(\d+)/(\d+)\s+misfit (\S+)\s+\(/(\S+) of start\)\s+([\d.]+) s\s+(.*)$"
)


def cli_command() -> list[str] | None:
    exe = shutil.which("identify")
    cand = Path(sys.executable).with_name("identify")
    if cand.exists():
        exe = str(cand)  # the script of this interpreter's environment first
    if exe is None:
        return [sys.executable, "-m", "identify.cli"]
    return [exe]


def parse_progress(stderr: str) -> list[dict]:
    """The progress lines of ``identify fit``: iteration, misfit, elapsed s, stage."""
    rows = []
    for line in stderr.splitlines():
        m = PROGRESS.search(line)
        if not m:
            continue
        note = m.group(6).strip()
        stage = note.split()[1] if note.startswith("start ") else note.split()[0]
        rows.append(
            {
                "iteration": int(m.group(1)),
                "misfit": float(m.group(3)),
                "elapsed_s": float(m.group(5)),
                "stage": stage,
                "note": note,
            }
        )
    return rows


def split_stages(rows: list[dict], t_begin: float = 0.0) -> list[dict]:
    """Per stage: time to its first line (lm_init), to its second (first lm_step), later lines.

    Estimate of the compilation: the time to the second line minus twice the median of the
    later iterations (a compiled ``lm_init`` costs about one accepted ``lm_step``: one
    residual and one Jacobian). The warm stage's first interval also holds the nonlinear
    initial misfit (its compilation and one simulation).
    """
    out = []
    prev_t = t_begin
    stages = []
    for r in rows:
        if not stages or stages[-1][0] != r["stage"]:
            stages.append((r["stage"], []))
        stages[-1][1].append(r)
    for name, rs in stages:
        ts = [prev_t] + [r["elapsed_s"] for r in rs]
        d = np.diff(ts)
        later = list(d[2:])
        steady = statistics.median(later) if later else None
        first_two = float(d[0] + (d[1] if len(d) > 1 else 0.0))
        est = None if steady is None else max(first_two - (2 if len(d) > 1 else 1) * steady, 0.0)
        out.append(
            {
                "stage": name,
                "lines": len(rs),
                "iterations": rs[-1]["iteration"] - rs[0]["iteration"],
                "total_s": float(ts[-1] - ts[0]),
                "to_first_line_s": float(d[0]),
                "first_step_s": float(d[1]) if len(d) > 1 else None,
                "median_later_step_s": steady,
                "compile_estimate_s": est,
                "misfit_start": rs[0]["misfit"],
                "misfit_end": rs[-1]["misfit"],
            }
        )
        prev_t = ts[-1]
    return out


def run_cli(args) -> dict:
    cmd0 = cli_command()
    extra = []
    if args.quick:
        extra = [
            "--sim-duration",
            f"{QUICK['sim_duration_s']:g}",
            "--max-iter",
            str(QUICK["max_iter"]),
            "--warm-max-iter",
            str(QUICK["warm_max_iter"]),
        ]
    out: dict = {"runs": {}}
    with tempfile.TemporaryDirectory(prefix="flexjax-fitbench-") as tmp:
        env = dict(os.environ, FLEXJAX_CACHE_DIR=str(Path(tmp) / "jax-cache"))
        for label in ("cold", "warm"):
            fit_dir = Path(tmp) / f"fit_{label}"
            cmd = cmd0 + ["fit", "--theta", f"{THETA_DEG:g}", "--out", str(fit_dir)] + extra
            out["command"] = "identify " + " ".join(cmd[len(cmd0) :]).replace(str(fit_dir), "DIR")
            print(f"\n[{label} cache] {out['command']}  (load {load()})", flush=True)
            t0 = time.perf_counter()
            p = subprocess.Popen(
                cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT
            )
            lines = []
            t_first_line = None
            for line in p.stderr:
                if t_first_line is None and line.startswith("fitting "):
                    t_first_line = (
                        time.perf_counter() - t0
                    )  # after imports, record and problem set-up
                lines.append(line)
                if not args.quiet_cli:
                    print("    | " + line.rstrip(), flush=True)
            stdout = p.stdout.read()
            rc = p.wait()
            wall = time.perf_counter() - t0
            run = {"wall_s": wall, "returncode": rc, "setup_s": t_first_line, "load_after": load()}
            stderr = "".join(lines)
            if rc != 0:
                run["error"] = (stderr or stdout).strip()[-2000:]
                out["runs"][label] = run
                print(f"  exit {rc}", flush=True)
                break
            try:
                fit = json.loads((fit_dir / "fit.json").read_text())
            except (OSError, json.JSONDecodeError) as e:
                run["error"] = f"fit.json unreadable: {e}"
                out["runs"][label] = run
                break
            warm = fit.get("warm_start") or {}
            rows = parse_progress(stderr)
            run.update(
                {
                    "fit_wall_s": fit["wall_s"],
                    "initial_misfit": fit["initial_loss"],
                    "final_misfit": fit["final_loss"],
                    "reduction": fit["loss_reduction"],
                    "iterations_main": fit["iterations"],
                    "iterations_warm": warm.get("iterations"),
                    "converged": fit["converged"],
                    "stop_reason": fit["stop_reason"],
                    "warm_stop_reason": warm.get("stop_reason"),
                    "sim_duration_s": fit["sim_duration_s"],
                    "progress_end_s": rows[-1]["elapsed_s"] if rows else None,
                    "stages": split_stages(rows),
                }
            )
            out["runs"][label] = run
    return out


# ---------------------------------------------------------------------------------------
# 2. The same fit in this process, compilation measured
# ---------------------------------------------------------------------------------------


class Recorder:
    """A ``progress`` for ``run_fit``: time stamps (and compile seconds) of every line."""

    def __init__(self, total: int):
        self.total = total
        self.marks: list[dict] = []

    def __call__(self, it, misfit, start, note=""):
        stage = note.split()[1] if note.startswith("start ") else note.split()[0]
        self.marks.append(
            {
                "t": time.time(),
                "iteration": it,
                "misfit": float(misfit),
                "stage": stage,
                "note": note,
            }
        )
        print(f"    | {stage:5s} iter {it:3d}  misfit {misfit:.4e}  {note}", flush=True)


def timed_fit(problem, opts, label: str) -> dict:
    rec = Recorder(opts.max_iter)
    print(f"\n[in-process fit: {label}]  (load {load()})", flush=True)
    with tempfile.TemporaryDirectory(prefix="flexjax-fitbench-") as tmp:
        t0 = time.time()
        res = run_fit(problem, opts, Path(tmp), progress=rec)
        t1 = time.time()
    marks = rec.marks
    stamps = [t0] + [m["t"] for m in marks] + [t1]
    intervals = []
    for k in range(len(stamps) - 1):
        a, b = stamps[k], stamps[k + 1]
        what = (
            (
                f"{marks[k]['stage']} {'lm_init' if marks[k]['note'].startswith('start') else 'lm_step'} "
                f"{marks[k]['iteration']}"
            )
            if k < len(marks)
            else "finish (uncertainty, files)"
        )
        stage = marks[k]["stage"] if k < len(marks) else "finish"
        intervals.append(
            {"what": what, "stage": stage, "wall_s": b - a, "compile_s": CLOCK.between(a, b)}
        )
    stages = {}
    for iv in intervals:
        s = stages.setdefault(
            iv["stage"], {"wall_s": 0.0, "compile_s": 0.0, "calls": 0, "steps": []}
        )
        s["wall_s"] += iv["wall_s"]
        s["compile_s"] += iv["compile_s"]
        s["calls"] += 1
        if "lm_step" in iv["what"]:
            s["steps"].append(iv["wall_s"] - iv["compile_s"])
    for s in stages.values():
        steps = s.pop("steps")
        s["run_s"] = s["wall_s"] - s["compile_s"]
        s["lm_steps"] = len(steps)
        s["mean_step_run_s"] = float(np.mean(steps)) if steps else None
    warm = res.get("warm_start") or {}
    total_compile = CLOCK.between(t0, t1)
    return {
        "label": label,
        "wall_s": t1 - t0,
        "compile_s": total_compile,
        "run_s": t1 - t0 - total_compile,
        "initial_misfit": res["initial_loss"],
        "final_misfit": res["final_loss"],
        "reduction": res["loss_reduction"],
        "iterations_main": res["iterations"],
        "iterations_warm": warm.get("iterations"),
        "warm_misfit_linear_model": warm.get("data_misfit_linear_model"),
        "converged": res["converged"],
        "stop_reason": res["stop_reason"],
        "warm_stop_reason": warm.get("stop_reason"),
        "stages": stages,
        "intervals": intervals,
        "load_after": load(),
    }


# ---------------------------------------------------------------------------------------
# 3. Forward simulation vs gradient vs forward-mode Jacobian
# ---------------------------------------------------------------------------------------


def best_of(fn, repeats: int) -> tuple[float, float, object]:
    """(first call s, best later call s, value)."""
    t0 = time.perf_counter()
    v = jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        v = jax.block_until_ready(fn())
        runs.append(time.perf_counter() - t0)
    return first, min(runs), v


@eqx.filter_jit
def _misfit(o, u):
    return o.data_misfit(u)


@eqx.filter_jit
def _grad(o, u):
    def half_sq(x):
        r, _ = o.stacked(x)
        return 0.5 * jnp.sum(r**2)

    return jax.grad(half_sq)(u)


@eqx.filter_jit
def _jac_fwd(o, u):
    return _jac(o.stacked, u)


@eqx.filter_jit
def _stacked(o, u):
    return o.stacked(u)


def fd_jacobian(o, u: np.ndarray) -> tuple[np.ndarray, float]:
    """SciPy's 2-point Jacobian (step sqrt(eps) max(1, |u|)) of the stacked residual; seconds."""
    t0 = time.perf_counter()
    r0 = np.asarray(_stacked(o, jnp.asarray(u))[0])
    cols = []
    for j in range(u.size):
        h = math.sqrt(np.finfo(float).eps) * max(1.0, abs(u[j]))
        x = u.copy()
        x[j] += h
        h = x[j] - u[j]
        cols.append((np.asarray(_stacked(o, jnp.asarray(x))[0]) - r0) / h)
    return np.stack(cols, axis=1), time.perf_counter() - t0


def costs(obj, repeats: int, with_fd_jac: bool) -> dict:
    out = {}
    n = obj.space.n_free
    u = jnp.zeros(n)
    for model in ("nonlinear", "linear"):
        o = with_model(obj, model)
        print(f"\n[costs: {model} model, {o.duration_s:g} s]  (load {load()})", flush=True)
        row = {}
        for name, fn in (("forward", _misfit), ("grad", _grad), ("jacfwd", _jac_fwd)):
            first, best, v = best_of(lambda fn=fn, o=o: fn(o, u), repeats)
            row[name] = {"first_s": first, "best_s": best, "compile_s": max(first - best, 0.0)}
            row[name + "_value"] = v
            print(
                f"    {name:8s} first {first:8.3f} s   best of {repeats} {best:8.4f} s", flush=True
            )
        # consistency: the gradient against J^T r from the forward-mode Jacobian
        r = np.asarray(_stacked(o, u)[0])
        J = np.asarray(row.pop("jacfwd_value"))
        g = np.asarray(row.pop("grad_value"))
        row.pop("forward_value")
        gJ = J.T @ r
        row["grad_vs_JTr_rel"] = float(np.max(np.abs(g - gJ)) / max(np.max(np.abs(gJ)), 1e-300))
        f = row["forward"]["best_s"]
        row["ratio_grad_forward"] = row["grad"]["best_s"] / f
        row["ratio_jacfwd_forward"] = row["jacfwd"]["best_s"] / f
        row["ratio_fdjac_jacfwd"] = (n + 1) * f / row["jacfwd"]["best_s"]
        row["residuals"] = int(r.size)
        if with_fd_jac:
            Jfd, t_fd = fd_jacobian(o, np.zeros(n))
            colerr = np.linalg.norm(Jfd - J, axis=0) / np.maximum(np.linalg.norm(J, axis=0), 1e-300)
            row["fd_jacobian"] = {
                "wall_s": t_fd,
                "max_col_rel_err": float(colerr.max()),
                "median_col_rel_err": float(np.median(colerr)),
                "grad_rel_err": float(
                    np.linalg.norm(Jfd.T @ r - gJ) / max(np.linalg.norm(gJ), 1e-300)
                ),
            }
            print(
                f"    2-point FD Jacobian {t_fd:.2f} s; column errors vs forward mode: max "
                f"{colerr.max():.2e}, median {np.median(colerr):.2e}",
                flush=True,
            )
        out[model] = row
    return out


# ---------------------------------------------------------------------------------------
# 4. The same fit driven by finite differences (SciPy least_squares)
# ---------------------------------------------------------------------------------------


def fd_fit(obj, model: str, max_nfev: int | None, diff_step: float | None, u0=None) -> dict:
    from scipy.optimize import least_squares

    o = with_model(obj, model)
    n = o.space.n_free
    x0 = np.zeros(n) if u0 is None else np.asarray(u0, dtype=float)
    print(
        f"\n[finite-difference fit: {model} model, least_squares trf 2-point, max_nfev {max_nfev}]  "
        f"(load {load()})",
        flush=True,
    )
    t0 = time.perf_counter()
    r0 = jax.block_until_ready(_stacked(o, jnp.asarray(x0)))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    r0, ok0 = jax.block_until_ready(_stacked(o, jnp.asarray(x0)))
    one = time.perf_counter() - t0
    bad = 1e3  # residual entries for an invalid model (the stacked ones are O(1)-O(10))
    calls = {"n": 0, "invalid": 0, "best": float("inf")}

    def fun(x):
        calls["n"] += 1
        r, ok = _stacked(o, jnp.asarray(x))
        r = np.asarray(r)
        if not bool(ok):
            calls["invalid"] += 1
            return np.full(r.shape, bad)
        c = 0.5 * float(r @ r)
        if c < calls["best"]:
            calls["best"] = c
        return r

    t0 = time.perf_counter()
    res = least_squares(
        fun,
        x0,
        jac="2-point",
        method="trf",
        x_scale=1.0,
        ftol=FTOL,
        gtol=GTOL,
        max_nfev=max_nfev,
        diff_step=diff_step,
    )
    wall = time.perf_counter() - t0
    misfit0 = float(_misfit(o, jnp.asarray(x0))[0])
    misfit = float(_misfit(o, jnp.asarray(res.x))[0])
    out = {
        "model": model,
        "compile_s": max(first - one, 0.0),
        "one_residual_s": one,
        "wall_s": wall,
        "calls": calls["n"],
        "invalid_calls": calls["invalid"],
        "nfev": int(res.nfev),
        "njev": int(res.njev) if res.njev is not None else None,
        "status": int(res.status),
        "message": str(res.message),
        "initial_misfit": misfit0,
        "final_misfit": misfit,
        "reduction": misfit0 / misfit if misfit > 0 else None,
        "objective": float(res.cost),
        "optimality": float(res.optimality),
        "max_nfev": max_nfev,
        "diff_step": diff_step,
        "x": res.x.tolist(),
        "load_after": load(),
    }
    if model != "nonlinear":
        nl = with_model(obj, "nonlinear")
        out["nonlinear_misfit_at_x"] = float(_misfit(nl, jnp.asarray(res.x))[0])
    print(
        f"    {calls['n']} residual calls ({res.nfev} steps, {res.njev} Jacobians) in {wall:.1f} s; "
        f"misfit {misfit0:.4e} -> {misfit:.4e}; {res.message}",
        flush=True,
    )
    return out


# ---------------------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------------------


def f(x, spec=".1f", width=9):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-".rjust(width)
    return format(x, spec).rjust(width)


def report(res: dict) -> str:
    L = []
    m = res["machine"]
    L.append(f"machine: {m['cpu']}, {m['nproc']} cores; {m['uname']}")
    L.append(f"uptime at start: {m.get('uptime')}")
    L.append(f"load average: start {m['load_start']}, end {res.get('load_end')}")
    L.append("versions: " + ", ".join(f"{k} {v}" for k, v in m["versions"].items() if v))
    L.append(f"settings: {json.dumps(res['settings'])}")
    if "cli" in res:
        c = res["cli"]
        L.append("")
        L.append(f"1. the whole command: {c.get('command')}")
        L.append(
            "| cache | process s | set-up s | fit s (fit.json) | misfit start -> end | reduction | iter warm + main | converged | target 300 s |"
        )
        L.append("|---|---:|---:|---:|---|---:|---:|---|---|")
        for label, r in c["runs"].items():
            if "error" in r:
                L.append(
                    f"| {label} | {f(r['wall_s'])} | - | - | error: {r['error'][-200:]!r} | | | | |"
                )
                continue
            L.append(
                f"| {label} | {f(r['wall_s'])} | {f(r['setup_s'])} | {f(r['fit_wall_s'])} | "
                f"{r['initial_misfit']:.4e} -> {r['final_misfit']:.4e} | {r['reduction']:.3g} | "
                f"{r['iterations_warm']} + {r['iterations_main']} | {r['converged']} | "
                f"{'met' if r['wall_s'] < TARGET_S else 'not met'} |"
            )
        L.append("")
        L.append(
            "   per stage, from the progress lines (compile = time to a stage's 2nd line - 2 x median later step: an estimate)"
        )
        L.append(
            "| cache | stage | iterations | stage s | to 1st line (lm_init) s | 1st lm_step s | median later step s | compile est. s |"
        )
        L.append("|---|---|---:|---:|---:|---:|---:|---:|")
        for label, r in c["runs"].items():
            for s in r.get("stages", []):
                L.append(
                    f"| {label} | {s['stage']} | {s['iterations']} | {f(s['total_s'])} | {f(s['to_first_line_s'])} | "
                    f"{f(s['first_step_s'])} | {f(s['median_later_step_s'], '.2f')} | {f(s['compile_estimate_s'])} |"
                )
    for key, title in (
        (
            "fit",
            "2. the same fit in-process (no persistent cache), compilation from jax.monitoring",
        ),
        ("fit_direct", "2b. LM, nonlinear model from u = 0, no warm start (counterpart of 4)"),
    ):
        if key not in res:
            continue
        r = res[key]
        L.append("")
        L.append(
            f"{title}: {r['wall_s']:.1f} s = compile {r['compile_s']:.1f} s + run {r['run_s']:.1f} s; "
            f"misfit {r['initial_misfit']:.4e} -> {r['final_misfit']:.4e} (/{r['reduction']:.3g}); "
            f"iterations warm {r['iterations_warm']} + main {r['iterations_main']}; {r['stop_reason']}"
        )
        L.append("| stage | lines | wall s | compile s | run s | lm_steps | mean lm_step (run) s |")
        L.append("|---|---:|---:|---:|---:|---:|---:|")
        for name, s in r["stages"].items():
            L.append(
                f"| {name} | {s['calls']} | {f(s['wall_s'])} | {f(s['compile_s'])} | {f(s['run_s'])} | "
                f"{s['lm_steps']} | {f(s['mean_step_run_s'], '.3f')} |"
            )
        L.append(
            "   first intervals: "
            + "; ".join(
                f"{iv['what']}: {iv['wall_s']:.1f} s ({iv['compile_s']:.1f} compile)"
                for iv in r["intervals"][:3]
            )
        )
    if "costs" in res:
        L.append("")
        L.append(
            "3. one forward simulation vs one gradient vs one Jacobian at u = 0 (compiled, best of "
            f"{res['settings']['repeats']}; compile = first call - best)"
        )
        L.append(
            "| model | forward s | reverse grad s | jacfwd (13 tangents) s | grad / fwd | jacfwd / fwd | FD jac (14 fwd) / jacfwd | compile fwd / grad / jacfwd s | grad vs J^T r | FD jac col. err max / median |"
        )
        L.append("|---|---:|---:|---:|---:|---:|---:|---|---:|---|")
        for model, r in res["costs"].items():
            fd = r.get("fd_jacobian")
            L.append(
                f"| {model} | {r['forward']['best_s']:.4g} | {r['grad']['best_s']:.4g} | {r['jacfwd']['best_s']:.4g} | "
                f"{r['ratio_grad_forward']:.2f} | {r['ratio_jacfwd_forward']:.2f} | {r['ratio_fdjac_jacfwd']:.2f} | "
                f"{r['forward']['compile_s']:.1f} / {r['grad']['compile_s']:.1f} / {r['jacfwd']['compile_s']:.1f} | "
                f"{r['grad_vs_JTr_rel']:.1e} | "
                + (
                    f"{fd['max_col_rel_err']:.1e} / {fd['median_col_rel_err']:.1e} |"
                    if fd
                    else "- |"
                )
            )
    if "fd" in res:
        L.append("")
        L.append(
            "4. the fit driven by finite differences: scipy least_squares trf, jac 2-point, x_scale 1, "
            f"ftol {FTOL:g}, gtol {GTOL:g}, from u = 0"
        )
        L.append(
            "| model | residual calls | steps (nfev) | Jacobians | compile s | wall s | s / call | misfit start -> end | reduction | stop |"
        )
        L.append("|---|---:|---:|---:|---:|---:|---:|---|---:|---|")
        for r in res["fd"].values():
            L.append(
                f"| {r['model']} | {r['calls']} | {r['nfev']} | {r['njev']} | {f(r['compile_s'])} | {f(r['wall_s'])} | "
                f"{r['wall_s'] / max(r['calls'], 1):.3g} | {r['initial_misfit']:.4e} -> {r['final_misfit']:.4e} | "
                f"{f(r['reduction'], '.3g', 0)} | {r['message'][:60]} (status {r['status']}) |"
            )
        lin = res["fd"].get("linear")
        if lin and "fit" in res:
            L.append(
                f"   linear model: FD {lin['njev']} Jacobians / {lin['calls']} calls to misfit {lin['final_misfit']:.4e}; "
                f"LM warm stage {res['fit']['iterations_warm']} iterations to {res['fit']['warm_misfit_linear_model']:.4e}"
            )
    return "\n".join(L)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--quick",
        action="store_true",
        help=f"smoke run: {QUICK['sim_duration_s']:g} s simulated, main fit max_iter {QUICK['max_iter']}, "
        f"nonlinear FD fit max_nfev {QUICK['fd_max_nfev']}",
    )
    ap.add_argument("--skip-cli", action="store_true", help="no `identify fit` subprocesses")
    ap.add_argument("--skip-inprocess", action="store_true", help="no in-process fits (point 2)")
    ap.add_argument(
        "--skip-lm-direct", action="store_true", help="no in-process LM fit without warm start"
    )
    ap.add_argument(
        "--skip-costs", action="store_true", help="no forward/gradient/Jacobian costs (point 3)"
    )
    ap.add_argument("--skip-fd", action="store_true", help="no finite-difference fits (point 4)")
    ap.add_argument(
        "--fd-max-nfev",
        type=int,
        default=None,
        help="bound on least_squares max_nfev for the nonlinear FD fit (default: SciPy's 100 n; "
        f"--quick: {QUICK['fd_max_nfev']}). Each step costs 1 residual + 13 for its Jacobian",
    )
    ap.add_argument(
        "--fd-diff-step",
        type=float,
        default=None,
        help="least_squares diff_step (relative FD step; default SciPy's sqrt(eps))",
    )
    ap.add_argument(
        "--repeats", type=int, default=3, help="timed repeats for point 3 (best of; default 3)"
    )
    ap.add_argument("--quiet-cli", action="store_true", help="do not echo the CLI's progress lines")
    ap.add_argument("--json", metavar="FILE", help="write all results as JSON")
    args = ap.parse_args(argv)

    sim_duration = QUICK["sim_duration_s"] if args.quick else None
    max_iter = QUICK["max_iter"] if args.quick else CLI_MAX_ITER
    warm_max_iter = QUICK["warm_max_iter"] if args.quick else CLI_WARM_MAX_ITER
    fd_max_nfev = (
        args.fd_max_nfev
        if args.fd_max_nfev is not None
        else (QUICK["fd_max_nfev"] if args.quick else None)
    )
    res: dict = {"machine": machine_info()}
    res["settings"] = {
        "quick": args.quick,
        "record": str(RECORD.relative_to(ROOT)),
        "theta_deg": THETA_DEG,
        "sim_duration_s": sim_duration,
        "max_iter": max_iter,
        "warm_max_iter": warm_max_iter,
        "ftol": FTOL,
        "gtol": GTOL,
        "fd_max_nfev": fd_max_nfev,
        "fd_diff_step": args.fd_diff_step,
        "repeats": args.repeats,
    }
    m = res["machine"]
    print(
        f"{m['cpu']}, {m['nproc']} cores; {m['uname']}\n{m.get('uptime')}\n"
        + ", ".join(f"{k} {v}" for k, v in m["versions"].items() if v),
        flush=True,
    )
    t_all = time.perf_counter()

    if not args.skip_cli:
        res["cli"] = run_cli(args)

    rec = read_record(RECORD)
    base = fj.load_spacecraft(default_spacecraft_file())
    opts = FitOptions(
        theta_deg=THETA_DEG,
        max_iter=max_iter,
        warm_max_iter=warm_max_iter,
        ftol=FTOL,
        gtol=GTOL,
        sim_duration_s=sim_duration,
    )
    problem = build_problem(rec, base, opts)
    obj = problem.objective
    res["settings"]["sim_duration_s"] = obj.duration_s

    if not args.skip_inprocess:
        res["fit"] = timed_fit(problem, opts, "default (linear warm start, then nonlinear)")
        if not args.skip_lm_direct:
            import dataclasses

            opts_d = dataclasses.replace(opts, warm_start="none")
            res["fit_direct"] = timed_fit(
                build_problem(rec, base, opts_d), opts_d, "nonlinear from u = 0"
            )
    if not args.skip_costs:
        res["costs"] = costs(obj, args.repeats, with_fd_jac=not args.skip_fd)
    if not args.skip_fd:
        res["fd"] = {
            "linear": fd_fit(obj, "linear", None, args.fd_diff_step),
            "nonlinear": fd_fit(obj, "nonlinear", fd_max_nfev, args.fd_diff_step),
        }
    res["load_end"] = load()
    res["total_s"] = time.perf_counter() - t_all
    text = report(res)
    print("\n" + text + f"\n\nbenchmark total {res['total_s']:.0f} s", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2, default=float) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
