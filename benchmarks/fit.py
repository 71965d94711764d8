# ruff: noqa: E501
"""Benchmark: the whole ``identify fit --theta 0``, and what its gradients cost.

Measures, in one run on the bundled theta = 0 record (``identify/data/records/goes8_theta0_table5.csv``,
13 free parameters, the CLI defaults: Levenberg-Marquardt, linear warm start, then the
nonlinear model):

1. **The whole command** ``identify fit --theta 0 --out DIR`` as a subprocess, twice: with
   a cold persistent compilation cache (``FLEXJAX_CACHE_DIR`` = a fresh folder) and warm
   (the same folder again). Misfit reduction and iterations come from ``DIR/fit.json``; a
   compile/iteration split is *estimated* from the progress lines (one per iteration, with
   the elapsed seconds; the first two lines of each stage come after the compilation of
   ``lm_init`` and ``lm_step``).
2. **The same fit in this process** (``identify.fit.fit_in_folder``, no persistent cache), with
   the compilation measured exactly: JAX reports the time spans of every trace, lowering
   and XLA compile (``jax.monitoring``); their union inside each iteration is the
   compilation, the rest is running. Also (unless ``--skip-lm-direct``) the LM fit with
   the nonlinear model from u = 0 without the warm start: the counterpart of the
   finite-difference fit of point 4.
3. **Cost of one gradient against one forward simulation**, compiled, best of
   ``--repeats``: ``obj.data_misfit(u)`` (one simulation), the gradient of
   ``0.5 |stacked|^2`` (``identify.objective.value_and_grad``: reverse mode for the linear
   path, forward mode for the default solver, which allows no other), and the
   forward-mode Jacobian of the stacked residual (``identify.fit.jacobian``: 13 tangents in one
   pass, what LM uses), for the nonlinear model and the linear fast path, at u = 0. Also the
   error of 2-point finite-difference Jacobians (SciPy's formula, steps ``--fd-steps``)
   against the forward-mode one: through an adaptive-step solver at rtol 1e-7, SciPy's
   default step (sqrt(eps) = 1.5e-8) differentiates the solver's error control.
4. **The same fit driven by finite differences**: ``scipy.optimize.least_squares``
   (``method="trf"``, ``jac="2-point"``, ``x_scale=1``, ``ftol`` = the fit's 1e-4, ``gtol`` =
   the fit's 1e-6) on the stacked residual (a NumPy wrapper around a jitted
   ``obj.stacked``; an invalid model returns residuals of 1e3), from u = 0: for the linear
   fast path (cheap: iteration counts against LM's warm stage) and for the nonlinear model,
   with SciPy's default step and with the scanned step of smallest Jacobian error
   (``--fd-diff-steps``), each bounded by ``--fd-max-nfev`` and ``--fd-max-minutes``.

    python benchmarks/fit.py                       # everything (the longest benchmark)
    python benchmarks/fit.py --quick               # smoke run: 25 s simulated, few iterations
    python benchmarks/fit.py --skip-cli --skip-fd  # in-process fits and gradient costs only
    python benchmarks/fit.py --fd-max-minutes 5    # bound each nonlinear finite-difference fit
    python benchmarks/fit.py --json OUT.json      # default benchmarks/results/fit.json

Times are wall-clock seconds; the machine's load is logged before and after, since a
shared machine inflates every number.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

# As the CLI (identify/cli.py): equinox runtime errors as NaNs, set before equinox is
# imported (by setup_jax), so the in-process code is the code `identify fit` runs.
from _common import ROOT, default_result, machine, setup_jax, timed, write_result
from _common import load_average as load

setup_jax()

import equinox as eqx  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import flexjax as fj  # noqa: E402
from identify import ProgressMeter  # noqa: E402
from identify.fit import (  # noqa: E402
    FitOptions,
    Stopping,
    WarmStart,
    build_problem,
    fit_in_folder,
    with_model,
)
from identify.fit import jacobian as _jac  # noqa: E402
from identify.models import NonlinearModel, response_model  # noqa: E402
from identify.objective import value_and_grad  # noqa: E402
from identify.records import read_record  # noqa: E402
from identify.spacecraft import default_spacecraft_file  # noqa: E402

THETA_DEG = 0.0
RECORD = ROOT / "identify" / "data" / "records" / "goes8_theta0_table5.csv"
# The CLI defaults (identify/commands/fit.py), which the in-process fits copy.
CLI_MAX_ITER, CLI_WARM_MAX_ITER, FTOL, GTOL = 10, 60, 1e-4, 1e-6
QUICK = {"sim_duration_s": 25.0, "max_iter": 2, "warm_max_iter": 60, "fd_max_nfev": 2}
TARGET_S = 300.0


# ---------------------------------------------------------------------------------------
# Machine and package information
# ---------------------------------------------------------------------------------------


def machine_info() -> dict:
    """:func:`_common.machine`, with the load at the start and the commit measured."""
    info = machine(("optax",))
    info["load_start"] = load()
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
        self.spans: list[tuple[float, float, str, str]] = []
        self.lock = threading.Lock()
        jax.monitoring.register_event_time_span_listener(self._listen)

    def _listen(self, event, start_time, end_time, **kw):
        if event in self.EVENTS:
            with self.lock:
                self.spans.append((start_time, end_time, event, str(kw.get("fun_name", "?"))))

    def between(self, t0: float, t1: float) -> float:
        """Seconds of compilation inside ``[t0, t1]`` (``time.time()`` stamps)."""
        with self.lock:
            spans = sorted(
                (max(a, t0), min(b, t1)) for a, b, _, _ in self.spans if b > t0 and a < t1
            )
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

    def backend_compiles(self, t0: float, t1: float, k: int = 3) -> list[tuple[str, float, int]]:
        """The ``k`` modules with the most XLA compile seconds in ``[t0, t1]``: (name, s, count)."""
        acc: dict[str, list] = {}
        with self.lock:
            for a, b, ev, name in self.spans:
                if ev.endswith("backend_compile_duration") and a >= t0 and b <= t1:
                    e = acc.setdefault(name, [0.0, 0])
                    e[0] += b - a
                    e[1] += 1
        return sorted(((nm, v[0], v[1]) for nm, v in acc.items()), key=lambda x: -x[1])[:k]


CLOCK = CompileClock()


# ---------------------------------------------------------------------------------------
# 1. The whole command
# ---------------------------------------------------------------------------------------

PROGRESS = re.compile(
    r"iter\s+(\d+)/(\d+)\s+([\d.]+) s(?: \(about \d+ s left\))?\s+misfit (\S+)\s+"
    r"\(/(\S+) of start\)\s+(.*)$"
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
                "misfit": float(m.group(4)),
                "elapsed_s": float(m.group(3)),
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
                    "iterations_main": stage_iterations(fit["history"], "main"),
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


def run_against_baseline(commit: str, args) -> dict:
    """The whole ``identify fit --theta 0`` as a process with a cold compilation cache,
    for the tree at ``commit`` (a git worktree) and for this tree, one after the other in
    this run: wall time and the fit each reports."""
    out: dict = {"baseline_commit": commit, "runs": {}}
    extra = ["--no-plots"]
    if args.quick:
        extra += ["--sim-duration", f"{QUICK['sim_duration_s']:g}", "--max-iter", "2"]
    with tempfile.TemporaryDirectory(prefix="flexjax-fitbase-") as tmp:
        wt = Path(tmp) / "baseline"
        subprocess.run(
            ["git", "-C", str(ROOT), "worktree", "add", "-q", "--detach", str(wt), commit],
            check=True,
        )
        try:
            sha = subprocess.run(
                ["git", "-C", str(wt), "rev-parse", "--short", "HEAD"],
                capture_output=True,
                text=True,
            ).stdout.strip()
            for label, tree in (("baseline", wt), ("this tree", ROOT)):
                fit_dir = Path(tmp) / f"fit_{label.replace(' ', '_')}"
                env = dict(
                    os.environ,
                    PYTHONPATH=str(tree),
                    FLEXJAX_CACHE_DIR=str(Path(tmp) / f"cache_{label[0]}"),
                )
                cmd = [
                    sys.executable,
                    "-c",
                    "import sys; from identify.cli import main; sys.exit(main())",
                    "fit",
                    "--theta",
                    f"{THETA_DEG:g}",
                    "--out",
                    str(fit_dir),
                ] + extra
                print(
                    f"\n[{label}: {sha if label == 'baseline' else 'HEAD + working tree'}, cold cache] (load {load()})",
                    flush=True,
                )
                t0 = time.perf_counter()
                p = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tree)
                wall = time.perf_counter() - t0
                run = {
                    "wall_s": wall,
                    "returncode": p.returncode,
                    "commit": sha if label == "baseline" else "this tree",
                }
                try:
                    fit = json.loads((fit_dir / "fit.json").read_text())
                    run.update(
                        {
                            "initial_misfit": fit["initial_loss"],
                            "final_misfit": fit["final_loss"],
                            "reduction": fit["loss_reduction"],
                            "loss": fit.get("loss", "welch"),
                            "converged": fit["converged"],
                            "parameters": fit["parameters"],
                            "standard_errors": fit["standard_errors"],
                        }
                    )
                except (OSError, json.JSONDecodeError, KeyError) as e:
                    run["error"] = f"{e}; {p.stderr[-1500:]}"
                print(f"  wall {wall:.1f} s, exit {p.returncode}", flush=True)
                out["runs"][label] = run
        finally:
            subprocess.run(
                ["git", "-C", str(ROOT), "worktree", "remove", "--force", str(wt)], check=False
            )
    return out


# ---------------------------------------------------------------------------------------
# 2. The same fit in this process, compilation measured
# ---------------------------------------------------------------------------------------


def stage_iterations(history: list[dict], stage: str) -> int:
    """Iterations of one stage (fit.json's ``iterations`` is the largest over both stages)."""
    its = [h["iteration"] for h in history if h.get("stage", "main") == stage]
    return max(its) - min(its) if its else 0


class Recorder(ProgressMeter):
    """The progress of ``fit_in_folder``: time stamps (and compile seconds) of every line."""

    def __init__(self, total: int):
        self.total = total
        self.marks: list[dict] = []

    def update(self, it, total, text=""):
        misfit = float(text.split()[1])
        note = text.split("of start)", 1)[1].strip()
        stage = note.split()[1] if note.startswith("start ") else note.split()[0]
        self.marks.append(
            {
                "t": time.time(),
                "iteration": it,
                "misfit": misfit,
                "stage": stage,
                "note": note,
            }
        )
        print(f"    | {stage:5s} iter {it:3d}  misfit {misfit:.4e}  {note}", flush=True)


def timed_fit(problem, opts, label: str) -> dict:
    rec = Recorder(opts.stopping.max_iter)
    print(f"\n[in-process fit: {label}]  (load {load()})", flush=True)
    with tempfile.TemporaryDirectory(prefix="flexjax-fitbench-") as tmp:
        t0 = time.time()
        res = fit_in_folder(problem, opts, Path(tmp), progress=rec).to_json()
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
            {
                "what": what,
                "stage": stage,
                "wall_s": b - a,
                "compile_s": CLOCK.between(a, b),
                "top_xla_compiles": CLOCK.backend_compiles(a, b),
            }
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
        "final_objective": min(
            h["objective"] for h in res["history"] if h.get("stage", "main") == "main"
        ),
        "reduction": res["loss_reduction"],
        "iterations_main": stage_iterations(res["history"], "main"),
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


@eqx.filter_jit
def _misfit(o, u):
    return o.data_misfit(u)


@eqx.filter_jit
def _grad(o, u):
    def make(forward_mode):
        def half_sq(x):
            r, _ = o.stacked(x, forward_mode=forward_mode)
            return 0.5 * jnp.sum(r**2)

        return half_sq

    return value_and_grad(o, make)(u)[1]


@eqx.filter_jit
def _jac_fwd(o, u):
    return _jac(o.stacked, u)


@eqx.filter_jit
def _stacked(o, u):
    return o.stacked(u)


SCIPY_STEP = math.sqrt(np.finfo(float).eps)
"""SciPy's default relative step for ``jac="2-point"`` (``diff_step=None``)."""


def fd_jacobian(o, u: np.ndarray, rel_step: float) -> tuple[np.ndarray, float]:
    """SciPy's 2-point Jacobian of the stacked residual (step ``rel_step * max(1, |u|)``); s."""
    t0 = time.perf_counter()
    r0 = np.asarray(_stacked(o, jnp.asarray(u))[0])
    cols = []
    for j in range(u.size):
        h = rel_step * (1.0 if u[j] >= 0 else -1.0) * max(1.0, abs(u[j]))
        x = u.copy()
        x[j] += h
        h = x[j] - u[j]
        cols.append((np.asarray(_stacked(o, jnp.asarray(x))[0]) - r0) / h)
    return np.stack(cols, axis=1), time.perf_counter() - t0


def costs(obj, repeats: int, fd_steps: list[float]) -> dict:
    out = {}
    n = obj.space.n_free
    u = jnp.zeros(n)
    for model in ("nonlinear", "linear"):
        o = with_model(obj, response_model(model))
        print(f"\n[costs: {model} model, {o.duration_s:g} s]  (load {load()})", flush=True)
        row = {}
        for name, fn in (("forward", _misfit), ("grad", _grad), ("jacfwd", _jac_fwd)):
            first, best, v = timed(lambda fn=fn, o=o: fn(o, u), repeats=repeats)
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
        fwd = row["forward"]["best_s"]
        row["ratio_grad_forward"] = row["grad"]["best_s"] / fwd
        row["ratio_jacfwd_forward"] = row["jacfwd"]["best_s"] / fwd
        row["ratio_fdjac_jacfwd"] = (n + 1) * fwd / row["jacfwd"]["best_s"]
        row["residuals"] = int(r.size)
        # accuracy of 2-point finite differences against the forward-mode Jacobian
        row["fd_jacobian"] = []
        for step in fd_steps:
            Jfd, t_fd = fd_jacobian(o, np.zeros(n), step)
            col = np.linalg.norm(Jfd - J, axis=0) / np.maximum(np.linalg.norm(J, axis=0), 1e-300)
            e = {
                "rel_step": step,
                "wall_s": t_fd,
                "rel_err": float(np.linalg.norm(Jfd - J) / np.linalg.norm(J)),
                "max_col_rel_err": float(col.max()),
                "median_col_rel_err": float(np.median(col)),
                "grad_rel_err": float(
                    np.linalg.norm(Jfd.T @ r - gJ) / max(np.linalg.norm(gJ), 1e-300)
                ),
            }
            row["fd_jacobian"].append(e)
            print(
                f"    2-point FD Jacobian, step {step:.3g}: {t_fd:.2f} s; error vs forward mode "
                f"{e['rel_err']:.2e} (columns: median {e['median_col_rel_err']:.2e}, max "
                f"{e['max_col_rel_err']:.2e}); gradient {e['grad_rel_err']:.2e}",
                flush=True,
            )
        out[model] = row
    return out


def best_fd_step(costs_res: dict | None, model: str = "nonlinear") -> float | None:
    """The scanned step with the smallest Jacobian error (None without a scan)."""
    rows = (costs_res or {}).get(model, {}).get("fd_jacobian") or []
    return min(rows, key=lambda e: e["rel_err"])["rel_step"] if rows else None


# ---------------------------------------------------------------------------------------
# 4. The same fit driven by finite differences (SciPy least_squares)
# ---------------------------------------------------------------------------------------


class _OutOfTime(Exception):
    pass


def fd_fit(
    obj, model: str, max_nfev: int | None, diff_step: float | None, max_s: float | None, label: str
) -> dict:
    """``least_squares`` trf / 2-point from u = 0, bounded by ``max_nfev`` and ``max_s``.

    ``diff_step=None``: SciPy's own ``jac="2-point"``. A number: the same 2-point formula with
    the step ``diff_step * max(1, |u|)``, as a Jacobian callable (SciPy's ``diff_step`` is
    relative to ``|u|`` alone and falls back to 1.5e-8 where ``u = 0``, i.e. at the start).
    """
    from scipy.optimize import least_squares

    o = with_model(obj, response_model(model))
    n = o.space.n_free
    x0 = np.zeros(n)
    step = SCIPY_STEP if diff_step is None else diff_step
    print(
        f"\n[finite-difference fit: {label}: {model} model, least_squares trf 2-point, step "
        f"{step:.3g}, max_nfev {max_nfev}, budget {max_s if max_s else '-'} s]  (load {load()})",
        flush=True,
    )
    t0 = time.perf_counter()
    jax.block_until_ready(_stacked(o, jnp.asarray(x0)))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(_stacked(o, jnp.asarray(x0)))
    one = time.perf_counter() - t0
    bad = 1e3  # residual entries for an invalid model (the valid ones are O(0.1)-O(10))
    st = {"calls": 0, "invalid": 0, "best": float("inf"), "best_x": x0.copy(), "trace": []}
    t_start = time.perf_counter()
    last = {"x": None, "r": None}

    def residual(x):
        if max_s is not None and time.perf_counter() - t_start > max_s:
            raise _OutOfTime
        st["calls"] += 1
        r, ok = _stacked(o, jnp.asarray(x))
        r = np.asarray(r)
        if not bool(ok):
            st["invalid"] += 1
            return np.full(r.shape, bad), None
        return r, 0.5 * float(r @ r)

    def fun(x):
        r, c = residual(x)
        if c is not None and c < st["best"]:
            st["best"], st["best_x"] = c, np.array(x, dtype=float)
        st["trace"].append([round(time.perf_counter() - t_start, 3), c])
        last["x"], last["r"] = np.array(x, dtype=float), r
        return r

    def jac(x):
        x = np.asarray(x, dtype=float)
        r0 = last["r"] if last["x"] is not None and np.array_equal(last["x"], x) else residual(x)[0]
        cols = []
        for j in range(n):
            h = diff_step * (1.0 if x[j] >= 0 else -1.0) * max(1.0, abs(x[j]))
            xj = x.copy()
            xj[j] += h
            cols.append((residual(xj)[0] - r0) / (xj[j] - x[j]))
        return np.stack(cols, axis=1)

    try:
        res = least_squares(
            fun,
            x0,
            jac="2-point" if diff_step is None else jac,
            method="trf",
            x_scale=1.0,
            ftol=FTOL,
            gtol=GTOL,
            max_nfev=max_nfev,
        )
        x, stop = (
            res.x,
            {
                "status": int(res.status),
                "message": str(res.message),
                "nfev": int(res.nfev),
                "njev": int(res.njev) if res.njev is not None else None,
                "optimality": float(res.optimality),
            },
        )
    except _OutOfTime:
        x = st["best_x"]
        stop = {
            "status": None,
            "message": f"wall-time budget of {max_s:g} s spent (best point kept)",
            "nfev": None,
            "njev": None,
            "optimality": None,
        }
    wall = time.perf_counter() - t_start
    misfit0 = float(_misfit(o, jnp.asarray(x0))[0])
    misfit = float(_misfit(o, jnp.asarray(x))[0])
    out = {
        "label": label,
        "model": model,
        "rel_step": step,
        "compile_s": max(first - one, 0.0),
        "one_residual_s": one,
        "wall_s": wall,
        "calls": st["calls"],
        "invalid_calls": st["invalid"],
        **stop,
        "initial_misfit": misfit0,
        "final_misfit": misfit,
        "reduction": misfit0 / misfit if misfit > 0 else None,
        "max_nfev": max_nfev,
        "max_s": max_s,
        "x": np.asarray(x).tolist(),
        "trace": st["trace"],
        "load_after": load(),
    }
    if model != "nonlinear":
        out["nonlinear_misfit_at_x"] = float(
            _misfit(with_model(obj, NonlinearModel()), jnp.asarray(x))[0]
        )
    print(
        f"    {st['calls']} residual calls ({stop['nfev']} steps, {stop['njev']} Jacobians) in "
        f"{wall:.1f} s; misfit {misfit0:.4e} -> {misfit:.4e}; {stop['message']}",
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
        for iv in r["intervals"]:
            if iv["compile_s"] > 0.5:
                top = ", ".join(f"{nm} {t:.1f} s" for nm, t, _ in iv["top_xla_compiles"])
                L.append(
                    f"   {iv['what']}: {iv['wall_s']:.1f} s, of which compile {iv['compile_s']:.1f} s"
                    + (f" (XLA: {top})" if top else "")
                )
    if "costs" in res:
        L.append("")
        L.append(
            "3. one forward simulation vs one gradient vs one Jacobian at u = 0 (compiled, best of "
            f"{res['settings']['repeats']}; compile = first call - best)"
        )
        L.append(
            "| model | forward s | gradient s | jacfwd (13 tangents) s | grad / fwd | jacfwd / fwd "
            "| FD Jacobian (14 fwd) / jacfwd | compile fwd / grad / jacfwd s | grad vs J^T r |"
        )
        L.append("|---|---:|---:|---:|---:|---:|---:|---|---:|")
        for model, r in res["costs"].items():
            L.append(
                f"| {model} | {r['forward']['best_s']:.4g} | {r['grad']['best_s']:.4g} | {r['jacfwd']['best_s']:.4g} | "
                f"{r['ratio_grad_forward']:.2f} | {r['ratio_jacfwd_forward']:.2f} | {r['ratio_fdjac_jacfwd']:.2f} | "
                f"{r['forward']['compile_s']:.1f} / {r['grad']['compile_s']:.1f} / {r['jacfwd']['compile_s']:.1f} | "
                f"{r['grad_vs_JTr_rel']:.1e} |"
            )
        if any(r.get("fd_jacobian") for r in res["costs"].values()):
            L.append("")
            L.append(
                "   2-point finite-difference Jacobian vs forward mode at u = 0 (relative errors; "
                f"SciPy's default step is {SCIPY_STEP:.3g})"
            )
            L.append(
                "| model | step | \\|J_fd - J\\| / \\|J\\| | column median | column max | J^T r |"
            )
            L.append("|---|---:|---:|---:|---:|---:|")
            for model, r in res["costs"].items():
                for e in r.get("fd_jacobian", []):
                    L.append(
                        f"| {model} | {e['rel_step']:.3g} | {e['rel_err']:.2e} | {e['median_col_rel_err']:.2e} | "
                        f"{e['max_col_rel_err']:.2e} | {e['grad_rel_err']:.2e} |"
                    )
    if "fd" in res:
        L.append("")
        L.append(
            "4. the fit driven by finite differences: scipy least_squares trf, jac 2-point, x_scale 1, "
            f"ftol {FTOL:g}, gtol {GTOL:g}, from u = 0"
        )
        L.append(
            "| fit | model | step | residual calls | steps (nfev) | Jacobians | wall s | s / call "
            "| misfit start -> end | reduction | stop |"
        )
        L.append("|---|---|---:|---:|---:|---:|---:|---:|---|---:|---|")
        for r in res["fd"].values():
            L.append(
                f"| {r['label']} | {r['model']} | {r['rel_step']:.3g} | {r['calls']} | {r['nfev'] if r['nfev'] is not None else '-'} | "
                f"{r['njev'] if r['njev'] is not None else '-'} | {f(r['wall_s'])} | "
                f"{r['wall_s'] / max(r['calls'], 1):.3g} | {r['initial_misfit']:.4e} -> {r['final_misfit']:.4e} | "
                f"{f(r['reduction'], '.3g', 0)} | {r['message'][:70]} |"
            )
    L.append("")
    L.append("summary")
    for line in summary(res):
        L.append("   " + line)
    return "\n".join(L)


def summary(res: dict) -> list[str]:
    out = []
    for label, r in (res.get("cli") or {}).get("runs", {}).items():
        if "error" not in r:
            out.append(
                f"identify fit --theta 0, {label} cache: {r['wall_s']:.0f} s "
                f"({'under' if r['wall_s'] < TARGET_S else 'over'} the {TARGET_S:.0f} s target), "
                f"misfit /{r['reduction']:.3g} in {r['iterations_warm']} linear + {r['iterations_main']} "
                "nonlinear iterations"
            )
    if res["settings"]["quick"]:
        out.append(
            f"--quick: {res['settings']['sim_duration_s']:g} s simulated and few iterations; "
            "not the acceptance run (the target is for the full command)"
        )
    fit = res.get("fit")
    if fit:
        out.append(
            f"in-process fit: {fit['compile_s']:.0f} s of {fit['wall_s']:.0f} s is compilation "
            f"({100 * fit['compile_s'] / fit['wall_s']:.0f} %)"
        )
    c = (res.get("costs") or {}).get("nonlinear")
    if c:
        out.append(
            f"nonlinear model: one gradient (forward mode: the default solver allows no other) = {c['ratio_grad_forward']:.2f} forward "
            f"simulations, one forward-mode Jacobian (13 columns) = {c['ratio_jacfwd_forward']:.2f}; "
            f"a 2-point FD Jacobian costs 14 simulations, {c['ratio_fdjac_jacfwd']:.1f}x the forward-mode one"
        )
    fd = res.get("fd") or {}
    d = res.get("fit_direct")
    for r in fd.values():
        if r["model"] != "nonlinear":
            continue
        line = (
            f"FD fit ({r['label']}, step {r['rel_step']:.3g}): {r['wall_s']:.0f} s, {r['calls']} simulations, "
            f"misfit /{r['reduction']:.3g}"
        )
        if d and r["trace"]:
            target = d["final_objective"] * 1.01
            hit = next(
                (k for k, (_, c) in enumerate(r["trace"]) if c is not None and c <= target), None
            )
            line += (
                "; never reached LM's final objective (+1 %)"
                if hit is None
                else f"; reached LM's final objective (+1 %) after {r['trace'][hit][0]:.0f} s"
            )
        if d:
            line += (
                f"; LM with forward-mode Jacobians from the same start: {d['run_s']:.0f} s run "
                f"(+{d['compile_s']:.0f} s compile), misfit /{d['reduction']:.3g} in {d['iterations_main']} iterations"
            )
        out.append(line)
    lin = fd.get("linear")
    if lin and fit:
        out.append(
            f"linear model: FD {lin['njev']} Jacobians / {lin['calls']} residual calls to misfit "
            f"{lin['final_misfit']:.4e}; LM (warm stage) {fit['iterations_warm']} iterations to "
            f"{fit['warm_misfit_linear_model']:.4e}"
        )
    return out


def parse_steps(spec: str) -> list[float]:
    out = []
    for it in spec.split(","):
        it = it.strip()
        if it:
            out.append(SCIPY_STEP if it == "scipy" else float(it))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--quick",
        action="store_true",
        help=f"smoke run: {QUICK['sim_duration_s']:g} s simulated, main fit max_iter {QUICK['max_iter']}, "
        f"nonlinear FD fits max_nfev {QUICK['fd_max_nfev']}",
    )
    ap.add_argument(
        "--skip-cli", action="store_true", help="no `identify fit` subprocesses (point 1)"
    )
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
        help="least_squares max_nfev of the nonlinear FD fits (default: SciPy's 100 n = 1300; "
        f"--quick: {QUICK['fd_max_nfev']}); each step costs 1 simulation, each Jacobian 13 more",
    )
    ap.add_argument(
        "--fd-max-minutes",
        type=float,
        default=20.0,
        help="wall-time bound of each nonlinear FD fit; the best point so far is reported (default 20)",
    )
    ap.add_argument(
        "--fd-steps",
        default="scipy,1e-5,1e-4,1e-3",
        metavar="LIST",
        help="relative 2-point steps whose Jacobian error is measured in point 3 ('scipy' = sqrt(eps); "
        "default scipy,1e-5,1e-4,1e-3); '' for none",
    )
    ap.add_argument(
        "--fd-diff-steps",
        default="scipy,best",
        metavar="LIST",
        help="diff_step of the nonlinear FD fits: 'scipy' (SciPy's default), 'best' (the scanned step "
        "with the smallest Jacobian error) or numbers (default scipy,best)",
    )
    ap.add_argument(
        "--repeats", type=int, default=3, help="timed repeats in point 3 (best of; default 3)"
    )
    ap.add_argument("--quiet-cli", action="store_true", help="do not echo the CLI's progress lines")
    ap.add_argument(
        "--baseline",
        metavar="COMMIT",
        help="also run the whole fit at COMMIT (a git worktree) and at this tree, cold cache each, "
        "one after the other",
    )
    ap.add_argument(
        "--json", metavar="FILE", default=default_result(__file__), help="write all results as JSON"
    )
    args = ap.parse_args(argv)

    sim_duration = QUICK["sim_duration_s"] if args.quick else None
    max_iter = QUICK["max_iter"] if args.quick else CLI_MAX_ITER
    warm_max_iter = QUICK["warm_max_iter"] if args.quick else CLI_WARM_MAX_ITER
    fd_max_nfev = (
        args.fd_max_nfev
        if args.fd_max_nfev is not None
        else (QUICK["fd_max_nfev"] if args.quick else None)
    )
    fd_steps = parse_steps(args.fd_steps) if not args.skip_fd else []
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
        "fd_max_minutes": args.fd_max_minutes,
        "fd_steps": fd_steps,
        "fd_diff_steps": args.fd_diff_steps,
        "repeats": args.repeats,
    }
    m = res["machine"]
    print(
        f"{m['cpu']}, {m['nproc']} cores; {m['uname']}\n{m.get('uptime')}\n"
        + ", ".join(f"{k} {v}" for k, v in m["versions"].items() if v),
        flush=True,
    )
    t_all = time.perf_counter()

    if args.baseline:
        res["baseline"] = run_against_baseline(args.baseline, args)
    if not args.skip_cli:
        res["cli"] = run_cli(args)

    rec = read_record(RECORD)
    base = fj.load_spacecraft(default_spacecraft_file())
    opts = FitOptions(
        theta_deg=THETA_DEG,
        stopping=Stopping(max_iter=max_iter, ftol=FTOL, gtol=GTOL),
        warm_start=WarmStart(enabled=True, max_iter=warm_max_iter),
        sim_duration_s=sim_duration,
    )
    problem = build_problem(rec, base, opts)
    obj = problem.objective
    res["settings"]["sim_duration_s"] = obj.duration_s

    if not args.skip_inprocess:
        res["fit"] = timed_fit(problem, opts, "default (linear warm start, then nonlinear)")
        if not args.skip_lm_direct:
            # as many iterations as the warm stage gets: from u = 0 the fit needs about as many
            opts_d = dataclasses.replace(
                opts,
                warm_start=WarmStart(enabled=False),
                stopping=Stopping(
                    max_iter=max_iter if args.quick else warm_max_iter, ftol=FTOL, gtol=GTOL
                ),
            )
            res["fit_direct"] = timed_fit(
                build_problem(rec, base, opts_d), opts_d, "nonlinear from u = 0"
            )
    if not args.skip_costs:
        res["costs"] = costs(obj, args.repeats, fd_steps)
    if not args.skip_fd:
        res["fd"] = {"linear": fd_fit(obj, "linear", None, None, None, "linear, SciPy step")}
        done = set()
        for item in (x.strip() for x in args.fd_diff_steps.split(",")):
            if not item:
                continue
            if item == "best":
                step = best_fd_step(res.get("costs"))
                if step is None:
                    print("\n(no Jacobian-error scan: the 'best' FD fit is skipped)", flush=True)
                    continue
            else:
                step = SCIPY_STEP if item == "scipy" else float(item)
            if any(math.isclose(step, d) for d in done):
                continue
            done.add(step)
            label = {"scipy": "SciPy step", "best": "best scanned step"}.get(item, "given step")
            res["fd"][f"nonlinear_{item}"] = fd_fit(
                obj,
                "nonlinear",
                fd_max_nfev,
                None if item == "scipy" else step,
                60.0 * args.fd_max_minutes if args.fd_max_minutes else None,
                label,
            )
    res["load_end"] = load()
    res["total_s"] = time.perf_counter() - t_all
    text = report(res)
    if "baseline" in res:
        lines = [
            "",
            f"whole `identify fit --theta 0`, cold cache, baseline {res['baseline']['baseline_commit']} against this tree:",
        ]
        for label, r in res["baseline"]["runs"].items():
            red = (
                f"misfit {r['initial_misfit']:.4g} -> {r['final_misfit']:.4g} (/{r['reduction']:.3g}, {r['loss']} loss)"
                if "final_misfit" in r
                else r.get("error", "")[:200]
            )
            lines.append(f"  {label:<10} {r['commit']:<10} {r['wall_s']:7.1f} s  {red}")
        text += "\n".join(lines)
    print("\n" + text + f"\n\nbenchmark total {res['total_s']:.0f} s", flush=True)
    write_result(res, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
