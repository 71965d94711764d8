"""Generate ``benchmarks/README.md``: per script, what it measures, how to run it, and its
latest results, rendered from ``benchmarks/results/<script>*.json`` with the machine each
ran on.

    python benchmarks/make_readme.py           # write benchmarks/README.md
    python benchmarks/make_readme.py --check   # exit 1 if it differs from what is generated

Standard library only, so that a test can import :func:`render`. A result without a
machine record (older files) renders as "machine not recorded"; host names are not shown.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
README = HERE / "README.md"
MAX_LINES = 250


# --------------------------------------------------------------------------------------
# Formatting
# --------------------------------------------------------------------------------------


def num(x, spec: str = ".3g") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, (int, float)):
        return format(x, spec)
    return str(x)


def pct(x) -> str:
    return "-" if x is None else f"{100 * x:.1f} %"


def table(header: list[str], rows: list[list], align: str | None = None) -> list[str]:
    align = align or "l" + "r" * (len(header) - 1)
    sep = ["---:" if a == "r" else "---" for a in align]
    out = ["| " + " | ".join(header) + " |", "|" + "|".join(sep) + "|"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return out


def machine_text(m) -> str:
    """One line for a machine record: CPU, cores, memory, Python and jax versions."""
    if not m:
        return "machine not recorded"
    if isinstance(m, str):  # an early record: a free-form line (its host name dropped)
        parts = []
        cores = re.search(r"(\d+) cores", m)
        arch = re.search(r"\b(x86_64|aarch64|arm64)\b", m)
        py = re.search(r"Python (\S+)", m)
        if arch:
            parts.append(arch.group(1))
        if cores:
            parts.append(f"{cores.group(1)} cores")
        if py:
            parts.append(f"Python {py.group(1)}")
        return ", ".join(parts) + " (CPU model not recorded)" if parts else "machine not recorded"
    versions = dict(m.get("versions") or {})
    for k in ("python", "jax", "jaxlib", "diffrax", "casadi"):
        if k in m and k not in versions:
            versions[k] = m[k]
    parts = [m.get("cpu") or "CPU model not recorded"]
    cores = m.get("cores") or m.get("nproc")
    if cores:
        parts.append(f"{cores} cores")
    if m.get("memory_gib"):
        parts.append(f"{m['memory_gib']:g} GiB")
    parts += [f"{k} {versions[k]}" for k in ("python", "jax") if versions.get(k)]
    return ", ".join(str(p) for p in parts)


def load(name: str):
    p = RESULTS / name
    return json.loads(p.read_text()) if p.exists() else None


def machine_line(name: str, record) -> str:
    text = machine_text(record)
    if text == "machine not recorded":
        return f"`results/{name}` ({text})."
    return f"`results/{name}`, machine: {text}."


def with_machine(name: str, doc, lines: list[str]) -> list[str]:
    return [machine_line(name, doc.get("machine")), "", *lines]


# --------------------------------------------------------------------------------------
# One renderer per result file; each returns markdown lines
# --------------------------------------------------------------------------------------


def r_simulate(d):
    rows = [
        [k, num(v.get("compile_s"), ".1f"), num(v.get("run_s"), ".3f"), num(v.get("steps"), "d"),
         num(v.get("rel_error"), ".1e")]
        for k, v in d.get("results", {}).items()
    ]  # fmt: skip
    return table(["method", "compile s", "run s", "steps", "rel. error"], rows)


def r_compile(d):
    rows = []
    for what, s in d.get("floor", {}).items():
        rows.append([f"`{what}`", num(s, ".2f"), "-", "-", "-"])
    for dur, trees in d.get("simulate", {}).items():
        t = trees.get("this tree") or next(iter(trees.values()))
        c, w = t["cold"], t["warm"]
        rows.append([f"`identify simulate --duration {dur}`", num(c["wall_s"], ".1f"),
                     num(w["wall_s"], ".1f"), num(c["compile_total_s"]["compile"], ".1f"),
                     num(c["compilations"], "d")])  # fmt: skip
    if "radau_20s" in d:
        rows.append(
            ["SciPy Radau, 20 s (process)", num(d["radau_20s"]["wall_s"], ".1f"), "-", "-", "-"]
        )
    fit = d.get("fit", {})
    t = fit.get("this tree") or (next(iter(fit.values())) if fit else None)
    top = []
    if t:
        c, w = t["cold"], t["warm"]
        rows.append(["`identify fit --theta 0 --no-plots`", num(c["wall_s"], ".1f"),
                     num(w["wall_s"], ".1f"), num(c["compile_total_s"]["compile"], ".1f"),
                     num(c["compilations"], "d")])  # fmt: skip
        fns = sorted(c["by_function"].items(), key=lambda kv: -kv[1].get("compile", 0.0))[:4]
        top = [f"`{k}` {v.get('compile', 0.0):.1f} s" for k, v in fns]
    out = table(["process", "cold s", "warm s", "XLA compile s (cold)", "compilations"], rows)
    if top:
        out += ["", "Longest XLA compilations of the cold fit: " + ", ".join(top) + "."]
    return out


def r_field_cost(d):
    best = d["best"].get("this tree") or next(iter(d["best"].values()))
    keys = [
        ("field_us", "field of Eq. (13), per evaluation [us]"),
        ("field_13_tangents_us", "field with 13 parameter tangents [us]"),
        ("field_state_jacobian_us", "29-column state Jacobian of the field [us]"),
        ("simulation_s", f"one simulation of {d.get('duration_s', 0):g} s [s]"),
        ("jacobian_s", "its 13-column Jacobian [s]"),
        ("jacobian_simulations", "Jacobian / simulation (median)"),
        ("simulation_compile_s", "compile: simulation [s]"),
        ("jacobian_compile_s", "compile: Jacobian [s]"),
    ]
    return table(
        ["quantity", "value"], [[t, num(best.get(k), ".3g")] for k, t in keys if k in best]
    )


def r_sensitivity(d):
    rows = [
        [k, num(v.get("run_s"), ".2f"), num(v.get("compile_s"), ".1f"),
         num(v.get("simulations_median", v.get("simulations")), ".2f")]
        for k, v in d["results"].items()
        if isinstance(v, dict) and "run_s" in v
    ]  # fmt: skip
    out = table(["computation", "run s", "compile s", "simulations"], rows)
    acc = [
        (k, v)
        for k, v in d["results"].items()
        if (k.endswith("_rel") or k.startswith("gradient_vs")) and isinstance(v, float)
    ]
    if acc:
        out += ["", "Accuracy (relative): " + ", ".join(f"{k} {v:.1e}" for k, v in acc) + "."]
    return out


def r_work_precision(d):
    rows = [
        [e["label"], num(e["rtol"], ".0e"), num(e["error"], ".1e"), num(e["median_s"], ".3f"),
         num(e.get("steps"), "d")]
        for e in d["entries"]
    ]  # fmt: skip
    out = table(["method", "rtol", "rel. error", "median s", "steps"], rows)
    m = d.get("matched") or {}
    if m:
        out += ["", f"At the default's error ({d['default_error']:.1e}), CVODES interpolated: "
                + ", ".join(f"{k} {v['median_s']:.3f} s ({v['speedup_median_s']:.2f}x the default)"
                            for k, v in m.items()) + "."]  # fmt: skip
    return out


def _triple(v) -> str:
    return " / ".join(f"{x:.1e}" for x in v)


def r_long_record_accuracy(d):
    rows = [
        [f"{a['theta_deg']:g}", a["params"], f"{a['duration_s']:g}", f"{a['window_s']:g}",
         _triple(a["linear"]["quadratic"]), _triple(a["composed"]["quadratic"]),
         _triple(a["extended"]["quadratic"])]
        for a in d["accuracy"]
    ]  # fmt: skip
    return [
        "Error against the full integration, roll / pitch / yaw, relative to each axis's "
        "largest oscillation (quadratic trend removed):",
        "",
        *table(
            ["theta", "model", "record s", "window s", "linear", "+ composition", "extended"],
            rows,
            "lllrrrr",
        ),  # fmt: skip
    ]


def r_long_record_fit(d):
    rows = [
        [f["label"], num(f["sim_duration_s"], "g"), num(f["nonlinear_window_s"], "g"),
         num(f["process_s"], ".1f"), num(f["final_loss"], ".4g"), num(f["converged"]),
         num(f["adequate"])]
        for f in d["fit"]
        if "label" in f
    ]  # fmt: skip
    out = table(
        ["fit", "simulated s", "window s", "process s", "loss", "converged", "adequate"], rows
    )
    ratio = [f for f in d["fit"] if "ratio_whole_over_80s" in f]
    if ratio:
        out += ["", f"Whole record over its first 80 s: {ratio[0]['ratio_whole_over_80s']:.2f}x."]
    return out


def r_long_record_simulate(d):
    rows = [
        [num(s["duration_s"], "g"), num(s["nonlinear_window_s"], "g") if s["nonlinear_window_s"] else "whole",
         num(s["process_s"], ".1f")]
        for s in d["simulate"]
    ]  # fmt: skip
    return table(["simulated s", "nonlinear window s", "process s (cold cache)"], rows)


def r_recovery(files: list[str]):
    rows = []
    for name in files:
        d = load(name)
        for theta, a in d["angles"].items():
            for tier, s in a["summary"].items():
                rows.append([name.removeprefix("recovery_").removesuffix(".json"), theta, tier,
                             s["fits"], pct(s["global_rate"]), s["misses_adequate_true"],
                             pct(s["coverage_2se"]), pct(s["coverage_3se"]),
                             num(s["wall_s_median"], ".0f")])  # fmt: skip
    machines = sorted({machine_text(load(n).get("machine")) for n in files})
    return [
        f"`results/recovery_*.json`, machine: {'; '.join(machines)}.",
        "",
        *table(
            [
                "file",
                "angle",
                "tier",
                "fits",
                "global min.",
                "misses adequate",
                "2-SE cov.",
                "3-SE cov.",
                "median s/fit",
            ],
            rows,
            "lrlrrrrrr",
        ),  # fmt: skip
    ]


def r_survey(d):
    t = d.get("throughput", {})
    rows = [
        [k.replace("workers_", "") + " worker(s)", num(v["records"], "d"), num(v["wall_s"], ".0f"),
         num(v["records_per_min"], ".2f")]
        for k, v in t.items()
        if k.startswith("workers_")
    ]  # fmt: skip
    out = table(["workers", "records", "wall s", "records/min"], rows)
    checks = [
        f"{p}: {'passed' if d[p].get('passed') else 'FAILED'}" for p in ("kill", "resume") if p in d
    ]
    if checks:
        out += [
            "",
            f"Model `{d.get('model')}`; "
            + "; ".join(checks)
            + " (every record `ok`, none fitted twice).",
        ]
    return out


def r_survey_joint(d):
    lr = d["likelihood_ratio"]
    return [
        f"Joint fit: {d['iterations']} iterations, converged {num(d['converged'])}, "
        f"{d['joint_wall_s']:.0f} s; likelihood ratio {lr['statistic']:.1f} on {lr['dof']} "
        f"degrees of freedom (tail {lr['tail_probability']:.2f}); worst identifiable "
        f"coefficient {d['worst_identifiable_abs_z']:.2f} SE from the truth; "
        f"{'passed' if d['passed'] else 'FAILED'}."
    ]


def r_survey_table5(d):
    rows = [
        [f"{r['theta_deg']:g}", num(r["adequate"]), r["identifiable"],
         num(max(map(abs, r["z"].values())), ".2f"), num(r["wall_s"], ".0f")]
        for r in d["records"]
    ]  # fmt: skip
    return table(["theta", "adequate", "identifiable", "worst abs(error)/SE", "wall s"], rows)


def r_fem(d):
    m = d["mesh"]
    rows = [
        ["first call (compile + run)", num(d["first_call_s"], ".2f")],
        ["assembly + constraints", num(d["assembly_s"], ".4f")],
        ["assembly + eigensolution + alpha, h", num(d["assembly_eigensolution_s"], ".4f")],
        ["`scipy.linalg.eigh` on the same matrices", num(d["scipy_eigh_s"], ".4f")],
    ]
    return [
        f"Mesh {m['along']} x {m['across']}, {m['nodal_dof']} nodal and {d['reduced_dof']} "
        f"reduced DOFs; eigenvalues agree with SciPy's to {d['eigenvalue_rel_diff_all']:.1e}.",
        "",
        *table(["flexjax.fem (jit), best of repeats", "s"], rows),
    ]


def r_generic(d):
    """Scalar results at the top two levels, for a result file without a renderer."""
    rows = []
    for k, v in d.items():
        if k == "machine":
            continue
        if isinstance(v, (int, float, str, bool)) and len(str(v)) < 60:
            rows.append([k, num(v)])
        elif isinstance(v, dict):
            rows += [[f"{k}.{kk}", num(vv)] for kk, vv in v.items()
                     if isinstance(vv, (int, float, bool)) and not isinstance(vv, dict)]  # fmt: skip
    return table(["result", "value"], rows[:8])


def r_global_stage(d):
    """benchmarks/global_stage.py: both implementations' first and warm calls and best
    basin, and how far their end points differ."""
    rows = [
        [name, num(d[name]["first_call_s"]), num(d[name]["warm_s"]),
         num(d[name]["best_objective"], ".9g"), num(d[name]["reached_best"])]
        for name in ("fixed", "rows") if name in d
    ]  # fmt: skip
    a = d.get("agreement", {})
    out = table(["fits", "first call [s]", "warm [s]", "best objective", "reached best"], rows)
    return out + [
        "",
        f"End points of {a.get('fits')} fits: largest difference of u "
        f"{num(a.get('max_abs_u_difference'))}, of cost (relative) "
        f"{num(a.get('max_rel_cost_difference'))}; reports equal: "
        f"{num(a.get('reports_equal'))}.",
    ]


def r_gaps(d):
    """benchmarks/gaps.py: per parameter, coverage at 2 SE and SD over SE with and without
    gaps, and the SE growth, against their intervals."""
    s = d["summary"]
    rows = [
        [
            name,
            num(e["gaps"]["coverage"]),
            num(e["full"]["coverage"]),
            num(e["gaps"]["sd_over_se"]),
            num(e["full"]["sd_over_se"]),
            num(e["se_growth"]),
        ]
        for name, e in s["parameters"].items()
    ]
    head = ["parameter", "coverage, gaps", "coverage, none", "SD/SE, gaps", "SD/SE, none",
            "SE growth"]  # fmt: skip
    c, q = s["coverage_interval"], s["sd_over_se_interval"]
    note = (
        f"{d['settings']['seeds']} seeds, {num(s['mean_missing_share'])} of the samples "
        f"missing; intervals: coverage {num(c[0])}-{num(c[1])}, SD/SE {num(q[0])}-{num(q[1])}, "
        f"expected SE growth {num(s['se_growth_expected'])}; failures: "
        f"{'; '.join(d.get('failures') or []) or 'none'}."
    )
    return table(head, rows) + ["", note]


def r_cts_recovery(d):
    """benchmarks/cts_recovery.py: per parameter the records determine, coverage at 2 SE,
    RMS of (estimate - truth) / SE and the prior's share, against the coverage interval."""
    s = d["summary"]
    rows = [
        [
            f"`{name}`",
            num(e["coverage"]),
            num(e["rms_z"]),
            num(e["median_prior_share"]),
            num(e["median_relative_se"]),
        ]
        for name, e in s["parameters"].items()
        if name in s["checked"]
    ]
    head = ["parameter (checked)", "coverage", "RMS z", "prior share", "relative SE"]
    c = s["coverage_interval"]
    note = (
        f"{s['seeds']} seeds{' (partial run)' if d.get('partial') else ''}, "
        f"{len(s['parameters'])} parameters fitted, {s['converged']} fits converged, "
        f"{s['adequate']} adequate; coverage interval {num(c[0])}-{num(c[1])}; failures: "
        f"{'; '.join(d.get('failures') or []) or 'none'}."
    )
    return table(head, rows) + ["", note]


def r_optimiser_choice(d):
    """benchmarks/optimiser_choice.py: per solver, over the problems, how often it ends at
    identify's end point and at the best of all solvers, its steps, evaluations, warm step
    and first call."""
    s = d["summary"]
    rows = [
        [f"`{k}`", f"{v['same_minimum_as_identify']} / {v['reached_best']} / {v['higher_basin']}",
         num(v["median_steps"]), num(v["median_steps_to_best"]),
         f"{v['total_residual_evaluations']} / {v['total_jacobians']}", num(v["invalid_proposals"]),
         num(1e3 * v["warm_step_median_s"], ".2f") if v.get("warm_step_median_s") else "-",
         num(v["compile_s"], ".1f")]
        for k, v in s.items()
    ]  # fmt: skip
    head = ["solver", "identify's / best / higher end", "steps", "steps to best",
            "residuals / Jacobians", "invalid", "warm step [ms]", "first call [s]"]  # fmt: skip
    st = d["settings"]
    caps = "; ".join(
        f"`{k}` against `{c['against']}`: higher end on {c['uncapped_higher']}, lower on "
        f"{c['capped_higher']}, the same on {c['same_objective']}"
        for k, c in ((k, v.get("cap_comparison")) for k, v in s.items()) if c
    )  # fmt: skip
    note = (
        f"{len(d['problems'])} problems ({st['model']} model, {st['loss']} loss, from the "
        f"finite-element start), at most {st['max_steps']} steps; load "
        f"{d.get('load_average_start')}. Without the cap: {caps or '-'}."
    )
    return table(head, rows) + ["", note]


# --------------------------------------------------------------------------------------
# The scripts
# --------------------------------------------------------------------------------------

# (script, what it measures, how to run it, [(result file, renderer), ...])
SCRIPTS = [
    ("simulate.py",
     "60 s of stepping at theta = 0 from rest (N1 = 5, N2 = 2, 100 Hz, rtol 1e-7): flexjax's "
     "solvers, SciPy Radau/BDF on the independent NumPy model and CasADi CVODES, compile and "
     "run time apart, error against a tight dopri8 reference; `identify simulate` as a process. "
     "`--profile` compares solver settings.",
     "python benchmarks/simulate.py [--quick] [--skip-scipy] [--profile]",
     [("simulate.json", r_simulate), ("simulate_profile.json", r_generic)]),
    ("work_precision.py",
     "Work-precision: run time against error over a range of rtol for the default solver and "
     "CVODES (CasADi), interleaved, and CVODES's time at the default's error.",
     "python benchmarks/work_precision.py [--quick] [--plot OUT.png]",
     [("work_precision.json", r_work_precision)]),
    ("sensitivity.py",
     "What a derivative of the nonlinear simulation costs on the 80-s record, as a multiple of "
     "one simulation (median of adjacent pairs): the 13-column Jacobian (`StageSensitivities`), "
     "the gradient in forward and reverse mode (`ReplayAdjoint`), and their accuracy against an "
     "exact Jacobian.",
     "python benchmarks/sensitivity.py [--skip-reverse] [--skip-fd]",
     [("sensitivity.json", r_sensitivity)]),
    ("tangent_iterations.py",
     "The 13-column Jacobian per adjoint (`diffrax.ForwardMode`, `StageSensitivities` with 1, 2, "
     "3 tangent iterations): error against the exact one and cost in simulations.",
     "python benchmarks/tangent_iterations.py [DURATION_S]",
     [("tangent_iterations.json", r_generic)]),
    ("field_cost.py",
     "The vector field per evaluation (alone, with 13 parameter tangents, its state Jacobian), "
     "a simulation and its 13-column Jacobian; optionally against a baseline commit.",
     "python benchmarks/field_cost.py [--baseline COMMIT] [--duration 80]",
     [("field_cost.json", r_field_cost)]),
    ("compile.py",
     "What a CLI user waits for: whole `identify` processes with a cold and a warm compilation "
     "cache, every compilation logged per function (`jax.monitoring`); SciPy Radau as a process.",
     "python benchmarks/compile.py [--parts floor,simulate,radau,fit] [--baseline COMMIT]",
     [("compile.json", r_compile)]),
    ("linear.py",
     "The exact linear fast path against the nonlinear simulation: loss and gradient cost, a "
     "50 x 50 loss landscape, and (`--accuracy`) the difference of the responses and losses.",
     "python benchmarks/linear.py [--accuracy] [--skip-nonlinear]",
     [("linear.json", r_generic)]),
    ("long_record.py",
     "Cost against record length: the extended response (a nonlinear window, extended by the "
     "angle-tracking linear response) against the full integration; fits and simulations of "
     "long records as processes.",
     "python benchmarks/long_record.py --record FILE [--parts accuracy,fit,simulate]",
     [("long_record.json", r_generic), ("long_record_accuracy.json", r_long_record_accuracy),
      ("long_record_fit.json", r_long_record_fit),
      ("long_record_simulate.json", r_long_record_simulate)]),
    ("fit.py",
     "The whole `identify fit --theta 0`: as a process (cold and warm cache), in process with "
     "its compilation measured, the cost of a gradient against a simulation, and the same fit "
     "driven by finite differences (`scipy.optimize.least_squares`).",
     "python benchmarks/fit.py [--quick] [--skip-cli] [--skip-fd] [--baseline COMMIT]",
     [("fit.json", r_generic)]),
    ("global_stage.py",
     "The global stage (`identify.fit.global_search`, 41 x 4 starts, default options) warm, "
     "its fits stopped once settled against every fit run its full count; the end points of "
     "both compared.",
     "python benchmarks/global_stage.py",
     [("global_stage.json", r_global_stage)]),
    ("recovery.py",
     "Does `identify fit` reach the global minimum and do its standard errors cover the truth, "
     "on records it did not make: drawn truths per angle, a linear tier (exact linear records) "
     "and a reference tier (the independent NumPy/SciPy model, the full fit).",
     "python benchmarks/recovery.py --angles 0 --truths 50 --json benchmarks/results/recovery_theta0.json",
     "recovery"),
    ("optimiser_choice.py",
     "identify's Levenberg-Marquardt (`identify.fit.lm_step`, step capped) against optimistix's "
     "(`LevenbergMarquardt`, and with its step capped by a descent), step by step, on the fit's "
     "stacked residual from the finite-element start: end points, steps, evaluations, cost.",
     "python benchmarks/optimiser_choice.py [--max-steps 1500] [--truths 0]",
     [("optimiser_choice.json", r_optimiser_choice)]),
    ("robustness_lines.py",
     "An unmodelled line: the flight-like 800-Hz records with and without a 0.5-microrad line, "
     "fitted with each loss: identifiable sets, errors over standard errors, `adequate`.",
     "python benchmarks/robustness_lines.py",
     [("robustness_lines.json", r_generic)]),
    ("gaps.py",
     "Records with gaps: line fits over noise seeds with 20 % of the samples missing in random "
     "dropouts and without: coverage at 2 SE, SD of the estimates over the SE, SE growth "
     "against sqrt(1 / 0.8).",
     "python benchmarks/gaps.py [--seeds 30] [--model frozen|linear]",
     [("gaps.json", r_gaps)]),
    ("cts_recovery.py",
     "Another spacecraft identified: the CTS-like two-array model with a declared `[identify]` "
     "mode set (14 parameters), fitted over noise seeds from drawn truths (frozen model, line "
     "loss): coverage at 2 SE of the parameters the records determine.",
     "python benchmarks/cts_recovery.py [--seeds 30]",
     [("cts_recovery.json", r_cts_recovery)]),
    ("survey.py",
     "`identify survey` on Dask: throughput on 1 and 2 workers, a killed worker, an interrupted "
     "run resumed; the joint fit of the full-turn set and Table 5 from the bundled records.",
     "python benchmarks/survey.py [--parts throughput,kill,resume,joint,table5] [--model linear]",
     [("survey.json", r_survey), ("survey_joint.json", r_survey_joint),
      ("survey_table5.json", r_survey_table5)]),
    ("fem.py",
     "Assembly and eigensolution of a ~2000-DOF CTS-like array mesh (`flexjax.fem`) against "
     "`scipy.linalg.eigh` on the same matrices.",
     "python benchmarks/fem.py [--along 44 --across 44]",
     [("fem.json", r_fem)]),
]  # fmt: skip


def _recovery_files() -> list[str]:
    return sorted(
        p.name
        for p in RESULTS.glob("recovery*.json")
        # the paired warm-start studies: one line below the table
        if "mu0" not in p.name and "compare_warm" not in p.name
    )


def r_recovery_paired() -> list[str]:
    """One line for the paired studies (each reference record fitted with the warm stage on
    and off): fits, global-minimum and 2-SE coverage rates over all their angles."""
    names = sorted(p.name for p in RESULTS.glob("recovery_compare_warm*.json"))
    if not names:
        return []
    fits = glob = cov = 0.0
    for name in names:
        for a in load(name)["angles"].values():
            for s in a["summary"].values():
                fits += s["fits"]
                glob += s["fits"] * (s["global_rate"] or 0.0)
                cov += s["fits"] * (s["coverage_2se"] or 0.0)
    return [
        "",
        f"Paired warm-start studies ({', '.join(f'`results/{n}`' for n in names)}): "
        f"{fits:.0f} fits, global minimum {pct(glob / fits)}, 2-SE coverage {pct(cov / fits)}.",
    ]


def render() -> str:
    lines = [
        "# Benchmarks",
        "",
        "<!-- Generated by benchmarks/make_readme.py from benchmarks/results/*.json "
        "(and its descriptions): run `make bench-readme`. -->",
        "",
        "Each script compiles first and times after, and writes its results with the machine "
        "they ran on to `benchmarks/results/<script>.json` (`--json FILE` elsewhere). Numbers "
        "are comparable within one result file only: another machine, or a busy one, changes "
        "all of them. Shared helpers (JAX set-up, timer, machine record): "
        "`benchmarks/_common.py`. Run from the repository root with the project's environment; "
        "CasADi is the optional `bench` extra (`pip install -e '.[bench]'`). Scripts: "
        + ", ".join(f"[`{s}`](#{s.replace('.', '')})" for s, _, _, _ in SCRIPTS)
        + ".",
    ]
    for script, what, how, results in SCRIPTS:
        lines += ["", f"## {script}", "", f"{what} Run: `{how}`", ""]
        if results == "recovery":
            files = _recovery_files()
            if files:
                lines += r_recovery(files) + r_recovery_paired()
            else:
                lines.append("No result in `benchmarks/results/` yet.")
            continue
        shown = False
        for name, fn in results:
            doc = load(name)
            if doc is None:
                continue
            if shown:
                lines.append("")
            lines += with_machine(name, doc, fn(doc))
            shown = True
        if not shown:
            lines.append("No result in `benchmarks/results/` yet.")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if README.md is not current")
    args = ap.parse_args(argv)
    text = render()
    n = len(text.splitlines())
    if n > MAX_LINES:
        print(f"benchmarks/README.md would have {n} lines (at most {MAX_LINES})", file=sys.stderr)
        return 1
    if args.check:
        current = README.read_text() if README.exists() else ""
        return 0 if current == text else 1
    README.write_text(text)
    print(f"wrote {README} ({n} lines)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
