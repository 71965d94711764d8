"""Work-precision of the 60-s stepping simulation: flexjax against CasADi CVODES at matched
error.

One tolerance per solver does not compare solvers: CVODES Adams at rtol 1e-7 is about 3x
more accurate than ``kvaerno5chord`` at rtol 1e-7 on this problem, BDF about 2x less
(``benchmarks/simulate.py``). This script sweeps the tolerance of each method, measures
its error against a tight reference and its run time, and reads off, by log-log
interpolation between the two bracketing tolerances, what each CVODES method costs at the
error of flexjax's default (``kvaerno5chord`` at rtol 1e-7): the comparison "at matched
error" of the issue.

Every method solves the same equations from rest at theta = 0, 60 s at 100 Hz
(``benchmarks/simulate.py``'s runners): flexjax's field, and the CasADi model that solves
the mass matrix as flexjax does (the Schur complement of the identity modal block,
``benchmarks/_casadi_goes8.py``, ``schur=True``). ``atol = rtol * 1e-6`` throughout (the
flexjax default's ratio: one microunit of every state). The error is ``max |rpy - ref| /
max |ref|`` over all samples and axes, ref flexjax ``dopri8`` at rtol 1e-12, atol 1e-18.

Run times: ``--rounds`` rounds, each running every method and tolerance once in turn
(compiled beforehand), so that the machine's drift within minutes falls on all of them
alike; the median of the rounds is reported, and the minimum beside it.

    python benchmarks/work_precision.py [--rounds 7] [--json OUT] [--plot docs/work_precision.png]
    python benchmarks/work_precision.py --quick      # 10 s, 3 rounds (smoke run)
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np  # noqa: E402

# First: simulate (through _common) applies the XLA flags and float64 before flexjax is imported.
import simulate as sb  # noqa: I001
from _common import ROOT, default_result, write_result

import flexjax as fj  # noqa: E402
from tests.reference import goes8_numpy as ref  # noqa: E402

DEFAULT_RTOL = 1e-7
METHODS = {
    "kvaerno5chord": ("flexjax kvaerno5chord (default)", [1e-6, 3e-7, 1e-7, 3e-8, 1e-8]),
    "adams": ("CasADi CVODES Adams, Schur complement", [1e-5, 3e-6, 1e-6, 3e-7, 1e-7, 3e-8]),
    "bdf": ("CasADi CVODES BDF, Schur complement", [1e-6, 3e-7, 1e-7, 3e-8, 1e-8]),
}


def _runner(method, sc, p, duration, rtol):
    """``(run, info)``: a function that runs the method once and returns its attitude
    [urad], after a first (compiling or constructing) run whose time is ``info``."""
    atol = rtol * 1e-6
    if method == "kvaerno5chord":
        cfg = fj.SolverConfig(solver="kvaerno5chord", rtol=rtol, atol=atol)

        def run():
            sim = fj.simulate(
                sc,
                np.radians(sb.THETA_DEG),
                duration_s=duration,
                fs_hz=sb.FS_HZ,
                start="rest",
                config=cfg,
            )
            sim.attitude.block_until_ready()
            run.steps = int(sim.num_steps)
            return np.asarray(sim.attitude_urad)

    else:
        from benchmarks import _casadi_goes8 as cg

        obj = cg.build(p, sb.THETA_DEG, sb.FS_HZ, method=method, rtol=rtol, atol=atol, schur=True)

        def run():
            run.steps = None
            return obj.run(duration)[1]

    t0 = time.perf_counter()
    rpy = run()
    return run, {"first_s": time.perf_counter() - t0, "rpy": rpy, "steps": run.steps}


def matched_time(errors, times, target):
    """The run time at error ``target``: log-log linear interpolation between the two
    tolerances whose errors bracket it (None if none do)."""
    e, t = np.log(np.asarray(errors)), np.log(np.asarray(times))
    lt = math.log(target)
    for i in range(len(e) - 1):
        lo, hi = sorted((e[i], e[i + 1]))
        if lo <= lt <= hi and e[i] != e[i + 1]:
            w = (lt - e[i]) / (e[i + 1] - e[i])
            return float(math.exp(t[i] + w * (t[i + 1] - t[i])))
    return None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="10 s simulated, 3 rounds")
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--json", metavar="OUT.json", default=default_result(__file__))
    ap.add_argument("--plot", metavar="OUT.png", help="the work-precision diagram")
    args = ap.parse_args(argv)
    duration = 10.0 if args.quick else 60.0
    rounds = 3 if args.quick else args.rounds
    info = sb.machine_info()
    print(f"work-precision, {duration:g} s of stepping at theta = 0 from rest, 100 Hz")
    print(f"cpu: {info['cpu']}, {info['cores']} cores, load {info['load']}")
    print("versions: " + ", ".join(f"{k} {v}" for k, v in info["versions"].items() if v))
    sc = fj.load_spacecraft(ROOT / "identify" / "data" / "goes8.toml")
    p = ref.load_params(ROOT / "identify" / "data" / "goes8.toml", n_array=5, n_sail=2)
    tight = sb.run_flexjax(sc, duration, "dopri8", rtol=1e-12, atol=1e-18, repeats=1)
    ref_rpy = tight["rpy"]

    entries = []
    for method, (label, rtols) in METHODS.items():
        for rtol in rtols:
            run, first = _runner(method, sc, p, duration, rtol)
            err = sb.rel_error(first["rpy"], ref_rpy)
            entries.append(
                {
                    "method": method,
                    "label": label,
                    "rtol": rtol,
                    "error": err,
                    "first_s": first["first_s"],
                    "steps": first["steps"],
                    "runs_s": [],
                    "_run": run,
                }
            )
            print(f"  {label}, rtol {rtol:g}: error {err:.2e}, first run {first['first_s']:.2f} s")
            sys.stdout.flush()
    for k in range(rounds):
        for e in entries:
            t0 = time.perf_counter()
            e["_run"]()
            e["runs_s"].append(time.perf_counter() - t0)
        print(f"  round {k + 1}/{rounds} done ({sb.load()})")
        sys.stdout.flush()
    for e in entries:
        del e["_run"]
        e["median_s"] = float(np.median(e["runs_s"]))
        e["min_s"] = float(np.min(e["runs_s"]))

    print()
    print(f"{'method':44s} {'rtol':>7s} {'error':>9s} {'median s':>9s} {'min s':>7s} {'steps':>6s}")
    for e in entries:
        steps = "-" if e["steps"] is None else str(e["steps"])
        print(
            f"{e['label']:44s} {e['rtol']:7.0e} {e['error']:9.2e} {e['median_s']:9.3f} "
            f"{e['min_s']:7.3f} {steps:>6s}"
        )
    default = next(
        e for e in entries if e["method"] == "kvaerno5chord" and e["rtol"] == DEFAULT_RTOL
    )
    target = default["error"]
    matched = {}
    print()
    print(
        f"at the default's error {target:.2e} (kvaerno5chord rtol {DEFAULT_RTOL:g}: median "
        f"{default['median_s']:.3f} s):"
    )
    for method in ("adams", "bdf"):
        rows = [e for e in entries if e["method"] == method]
        out = {}
        for stat in ("median_s", "min_s"):
            t = matched_time([e["error"] for e in rows], [e[stat] for e in rows], target)
            out[stat] = t
            out["speedup_" + stat] = None if t is None else t / default[stat]
        matched[method] = out
        if out["median_s"] is None:
            print(f"  {METHODS[method][0]}: its errors do not bracket the target")
        else:
            print(
                f"  {METHODS[method][0]}: {out['median_s']:.3f} s (median; min {out['min_s']:.3f} s)"
                f" -> flexjax is {out['speedup_median_s']:.2f}x faster (min: "
                f"{out['speedup_min_s']:.2f}x)"
            )
    fastest = [m for m in matched.values() if m["median_s"] is not None]
    if fastest:
        best = min(fastest, key=lambda m: m["median_s"])
        print(
            f"against the faster CVODES method at matched error: {best['speedup_median_s']:.2f}x "
            "(the target: at least 1.5x)"
        )
    result = {
        "machine": info,
        "duration_s": duration,
        "rounds": rounds,
        "reference": "flexjax dopri8 rtol 1e-12 atol 1e-18",
        "entries": entries,
        "default_error": target,
        "matched": matched,
    }
    write_result(result, args.json, machine_record=info)
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6.4, 4.4))
        for method, (label, _) in METHODS.items():
            rows = [e for e in entries if e["method"] == method]
            ax.loglog([e["error"] for e in rows], [e["median_s"] for e in rows], "o-", label=label)
            for e in rows:
                ax.annotate(f"{e['rtol']:g}", (e["error"], e["median_s"]), fontsize=7)
        ax.axvline(target, color="0.6", lw=0.8, ls="--")
        ax.set_xlabel("error: max |rpy - ref| / max |ref|")
        ax.set_ylabel(f"run time of {duration:g} s simulated [s] (median of {rounds})")
        ax.set_title(f"work-precision, {info.get('cpu')}, {info['nproc']} cores", fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)
        print(f"wrote {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
