"""What a CLI user waits for: whole ``identify`` processes, cold and warm compilation
cache, with every compilation logged per function.

Each run is a fresh process (``python -c "from identify.cli import main; ..."``) with its
own empty ``FLEXJAX_CACHE_DIR`` (cold), then the same command again on that cache (warm),
with a listener on JAX's monitoring events (``jax.monitoring``) that logs every trace,
lowering and XLA compilation of the process, per function. Parts
(``--parts``, default all):

``floor``
    ``import jax`` and ``import identify.cli`` alone: what no change to the project's
    compiled code can remove.

``simulate``
    ``identify simulate --theta 0 --duration D`` for D in ``--durations`` (default 20, 60).

``radau``
    The SciPy ``solve_ivp`` Radau integration of the independent NumPy model
    (``tests/reference/goes8_numpy.py``) over the same 20 s at rtol 1e-7, atol 1e-13, as a
    whole process (what the CLI's simulation is compared with).

``fit``
    ``identify fit --theta 0 --no-plots`` on the bundled record: wall time, the fit's
    misfit and parameters (which the change must leave unchanged).

With ``--baseline COMMIT`` every part but ``floor`` and ``radau`` also runs for the tree at
COMMIT (a git worktree), alternating with this tree, so the two are measured in the same
run. Run from the repository root; everything goes to ``benchmarks/results/compile.json``
(``--json FILE`` elsewhere).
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

from _common import ROOT, default_result, machine, write_result

# The process the benchmark runs: ``identify.cli.main`` with a listener on JAX's
# monitoring events that writes, at exit, every trace, lowering and XLA compilation (and
# persistent-cache read) of the process with its function's name. The listener is here,
# not in the tree measured, so that a baseline tree is measured the same way.
MAIN = """
import atexit, json, os, sys, time
import jax
from jax import monitoring
STAGES = {
    "/jax/core/compile/jaxpr_trace_duration": "trace",
    "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
    "/jax/core/compile/backend_compile_duration": "compile",
    "/jax/compilation_cache/cache_retrieval_time_sec": "cache_read",
}
events = []
start = time.perf_counter()
def listen(event, duration, **kw):
    if event in STAGES:
        events.append((kw.get("fun_name", ""), STAGES[event], duration, time.perf_counter() - start))
monitoring.register_event_duration_secs_listener(listen)
def write():
    by = {}
    for fun, stage, d, _ in events:
        e = by.setdefault(fun, {"count": 0})
        e[stage] = e.get(stage, 0.0) + d
        e["count"] += stage == "compile"
    total = {s: sum(d for _, st, d, _ in events if st == s) for s in STAGES.values()}
    with open(os.environ["BENCH_COMPILE_LOG"], "w") as f:
        json.dump({"events": events, "by_function": by, "total_s": total}, f)
atexit.register(write)
from identify.cli import main
sys.exit(main())
"""
RADAU = """
import sys, time
t0 = time.perf_counter()
from tests.reference import goes8_numpy as ref
p = ref.load_params("identify/data/goes8.toml", n_array=5, n_sail=2)
t1 = time.perf_counter()
ref.simulate(p, 0.0, {duration}, 100.0, method="Radau", rtol=1e-7, atol=1e-13)
print(f"import {{t1 - t0:.2f}} solve {{time.perf_counter() - t1:.2f}}")
"""


def run_process(tree: Path, argv: list[str], cache: Path, log: Path | None) -> dict:
    """One whole process in `tree`: wall time, exit code, the tail of its output and,
    with `log`, the compile log it wrote."""
    env = dict(os.environ, PYTHONPATH=str(tree), FLEXJAX_CACHE_DIR=str(cache))
    if log is not None:
        env["BENCH_COMPILE_LOG"] = str(log)
    t0 = time.perf_counter()
    p = subprocess.run(
        [sys.executable, "-c", *argv], capture_output=True, text=True, env=env, cwd=tree
    )
    out = {
        "wall_s": time.perf_counter() - t0,
        "returncode": p.returncode,
        "stdout_tail": p.stdout[-600:],
        "stderr_tail": p.stderr[-600:],
    }
    if log is not None and log.exists():
        doc = json.loads(log.read_text())
        out["compile_total_s"] = doc["total_s"]
        top = sorted(
            doc["by_function"].items(),
            key=lambda kv: -(kv[1].get("compile", 0.0) + kv[1].get("trace", 0.0)),
        )
        out["by_function"] = dict(top[:12])
        # JAX reports a persistent-cache hit inside a compile event (its duration is then
        # the cache read), so the compile events count hits too.
        out["compilations"] = sum(d["count"] for d in doc["by_function"].values())
        out["cache_hits"] = sum(1 for e in doc["events"] if e[1] == "cache_read")
        # (function, stage, seconds, at_s) in order: when each was compiled.
        out["events"] = [e for e in doc["events"] if e[2] >= 0.05]
    return out


def identify_runs(tree: Path, argv: list[str], tmp: Path, tag: str, extra_out=None) -> dict:
    """`argv` (after ``identify``) cold, then warm on the same cache."""
    cache = tmp / f"cache_{tag}"
    res = {}
    for label in ("cold", "warm"):
        a = list(argv)
        if extra_out is not None:
            a += extra_out(label)
        res[label] = run_process(tree, [MAIN, *a], cache, tmp / f"log_{tag}_{label}.json")
        r = res[label]
        c = r.get("compile_total_s", {})
        print(
            f"  {label}: wall {r['wall_s']:6.1f} s (exit {r['returncode']}); trace "
            f"{c.get('trace', 0):5.1f} s, lower {c.get('lower', 0):4.1f} s, XLA compile "
            f"{c.get('compile', 0):5.1f} s in {r.get('compilations', 0)} programs "
            f"({r.get('cache_hits', 0)} from the cache)",
            flush=True,
        )
    return res


def fit_summary(fit_dir: Path) -> dict:
    try:
        fit = json.loads((fit_dir / "fit.json").read_text())
    except (OSError, json.JSONDecodeError) as e:
        return {"error": str(e)}
    return {
        "final_misfit": fit["final_loss"],
        "converged": fit["converged"],
        "iterations": fit.get("iterations"),
        "parameters": fit["parameters"],
        "standard_errors": fit["standard_errors"],
    }


def trees(args, tmp: Path):
    out = [("this tree", ROOT)]
    if args.baseline:
        wt = tmp / "baseline"
        subprocess.run(
            ["git", "-C", str(ROOT), "worktree", "add", "-q", "--detach", str(wt), args.baseline],
            check=True,
        )
        out.insert(0, ("baseline " + args.baseline, wt))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--parts", default="floor,simulate,radau,fit")
    ap.add_argument("--durations", default="20,60", help="simulate durations [s]")
    ap.add_argument("--baseline", help="also run the tree at this commit (git worktree)")
    ap.add_argument("--json", default=default_result(__file__), help="write the results here")
    args = ap.parse_args()
    parts = set(args.parts.split(","))
    res: dict = {
        "machine": machine(),
        "started": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
    }
    print(f"machine: {res['machine']}", flush=True)
    with tempfile.TemporaryDirectory(prefix="flexjax-compile-") as tmpname:
        tmp = Path(tmpname)
        tlist = trees(args, tmp)
        try:
            if "floor" in parts:
                res["floor"] = {}
                for what, code in (
                    ("import jax", "import jax"),
                    ("import identify.cli", "import identify.cli"),
                ):
                    walls = [
                        run_process(ROOT, [code], tmp / "c0", None)["wall_s"] for _ in range(3)
                    ]
                    res["floor"][what] = min(walls)
                    print(f"{what}: {min(walls):.2f} s (best of 3)", flush=True)
            if "simulate" in parts:
                res["simulate"] = {}
                for d in [float(x) for x in args.durations.split(",")]:
                    for label, tree in tlist:
                        print(f"identify simulate --theta 0 --duration {d:g} [{label}]", flush=True)
                        tag = f"sim{d:g}_{label.split()[0]}"
                        res["simulate"].setdefault(f"{d:g}", {})[label] = identify_runs(
                            tree,
                            ["simulate", "--theta", "0", "--duration", f"{d:g}"],
                            tmp,
                            tag,
                            extra_out=lambda lab, tag=tag: ["--out", str(tmp / f"{tag}_{lab}.csv")],
                        )
            if "radau" in parts:
                p = run_process(ROOT, [RADAU.format(duration=20.0)], tmp / "c0", None)
                res["radau_20s"] = p
                print(
                    f"SciPy Radau, 20 s, whole process: {p['wall_s']:.1f} s ({p['stdout_tail'].strip()})",
                    flush=True,
                )
            if "fit" in parts:
                res["fit"] = {}
                for label, tree in tlist:
                    print(f"identify fit --theta 0 --no-plots [{label}]", flush=True)
                    tag = f"fit_{label.split()[0]}"
                    runs = identify_runs(
                        tree,
                        ["fit", "--theta", "0", "--no-plots", "--quiet"],
                        tmp,
                        tag,
                        extra_out=lambda lab, tag=tag: ["--out", str(tmp / f"{tag}_{lab}")],
                    )
                    for lab in runs:
                        runs[lab]["fit"] = fit_summary(tmp / f"{tag}_{lab}")
                        f = runs[lab]["fit"]
                        if "final_misfit" in f:
                            print(
                                f"    {lab}: misfit {f['final_misfit']:.6f}, converged {f['converged']}"
                            )
                    res["fit"][label] = runs
        finally:
            if args.baseline:
                subprocess.run(
                    [
                        "git",
                        "-C",
                        str(ROOT),
                        "worktree",
                        "remove",
                        "--force",
                        str(tmp / "baseline"),
                    ],
                    check=False,
                )
    write_result(res, args.json)


if __name__ == "__main__":
    main()
