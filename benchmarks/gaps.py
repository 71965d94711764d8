"""Records with gaps: the line fit's estimates and standard errors over noise seeds, with a
share of the samples missing in random dropouts, against the same records without gaps.

For each seed: the steady response of the Table 5 model at theta = 0 (``--model frozen``:
the linear model held at the record's mean angle, exactly the fit's frozen model;
``--model linear``: the angle-tracking linear path, slower), plus white noise of
``--noise`` microrad, and the same record with ``--missing`` of its samples removed in
dropouts of random length (1 to ``--max-gap`` samples each, at random places, until that
share is missing; a NaN row each, as :mod:`identify.records` reads them). Both are fitted
with the line loss from a start away from the truth (the free parameters scaled by
:data:`START`), no global stage, the prior's centre drawn from the prior around the truth
(the same draw for both records of a seed): the standard errors are those of an estimate
whose prior centre is that far off (:func:`identify.fit.uncertainty`), so a prior centred
on the truth would make the estimates spread less than their errors wherever the prior
carries weight.

Per free parameter it reports, with gaps and without:

- ``coverage``: the share of seeds with ``|estimate - truth| <= 2 SE`` against 95.4 %,
  with the binomial acceptance interval at a 5 % level shared by the parameters
  (Bonferroni);
- ``sd_over_se``: the standard deviation of the estimates over the seeds divided by the
  RMS standard error, with the chi-square interval of a sample SD of that many seeds
  (same level); where it lies outside that interval without gaps too (the standard
  errors' own calibration), the ratio of the one with gaps to the one without is held
  to the F interval of two such SDs instead (:func:`verdict`);
- ``se_growth``: the geometric mean over seeds of the standard error with gaps over the
  one without, against ``sqrt(1 / (1 - missing))`` (the information left by samples
  missing at random), and the same ratio of the estimates' SDs.

    python benchmarks/gaps.py                       # 30 seeds, frozen model (minutes)
    python benchmarks/gaps.py --seeds 40 --model linear
    python benchmarks/gaps.py --seeds 100 --first-seed 1000   # another block of seeds
    python benchmarks/gaps.py --json OUT.json       # default benchmarks/results/gaps.json
    python benchmarks/gaps.py --summarise gaps.json # the summary and verdict of a result

``tests/identify/test_gaps.py`` runs :func:`study` in its slow tier and checks
:func:`verdict`.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

from _common import default_result, load_average, machine, setup_jax, write_result

setup_jax()

import numpy as np  # noqa: E402

FREE = ("h_IP1.x", "h_T1.y", "f_T1_hz")
"""The free parameters: the array's IP1 coupling, the trim tab's T1 coupling and the T1
frequency (all identifiable from a 40-s record at theta = 0)."""
START = (1.03, 0.97, 1.005)
"""The fit's start: each free parameter's truth times this."""
COVERAGE = 0.9545
"""P(|N(0, 1)| <= 2)."""


def dropouts(n: int, missing: float, max_gap: int, rng) -> np.ndarray:
    """(n,) bool, True where a sample is present: dropouts of 1..`max_gap` samples at
    uniform random places until at least the share `missing` of the samples is gone."""
    valid = np.ones(n, dtype=bool)
    while np.count_nonzero(~valid) < missing * n:
        length = int(rng.integers(1, max_gap + 1))
        a = int(rng.integers(0, n - length + 1))
        valid[a : a + length] = False
    return valid


def _truth_record(sc, model: str, duration: float, fs: float, noise: float, seed: int):
    import jax.numpy as jnp

    import flexjax as fj
    from flexjax.sensors import add_white_noise
    from identify.lines import step_rate_of
    from identify.records import Record

    theta0 = 0.0
    if model == "frozen":
        step = sum(a.motor.step for a in sc.articulated) / max(sc.n_joints, 1)
        th = theta0 + 0.5 * duration * step_rate_of(sc) * step
        clean = fj.linear_steady_response(
            sc, jnp.array([th]), duration_s=duration, fs_hz=fs, track_angle=False
        ).attitude_urad
    else:
        clean = fj.linear_steady_response(
            sc, jnp.array([theta0]), duration_s=duration, fs_hz=fs
        ).attitude_urad
    att = np.asarray(add_white_noise(np.random.default_rng(seed), np.asarray(clean), noise))
    t = np.arange(att.shape[0]) / fs
    return Record(t_s=t, attitude_urad=att, fs_hz=fs, theta_deg=0.0, sensor="corrected")


def _fit(rec, sc, opts, start, z):
    import dataclasses

    import equinox as eqx

    from identify.fit import build_problem, run_fit, silent

    prob = build_problem(rec, sc, opts, start_values=start)
    # the prior's centre drawn from the prior around the truth (z standard normal, one per
    # free parameter), as the standard errors assume
    obj = prob.objective
    obj = eqx.tree_at(lambda o: o.u_prior, obj, obj.u_prior + obj.prior_width * z)
    prob = dataclasses.replace(prob, objective=obj)
    res = run_fit(prob, opts, progress=silent)
    out = res.to_json()
    p, s = out["parameters"], out["standard_errors"]

    def pick(d):
        return [d["h_IP1"][0], d["h_T1"][1], d["f_T1_hz"]]

    return pick(p), pick(s), bool(out.get("converged", True))


def study(
    seeds: int = 30,
    *,
    missing: float = 0.2,
    max_gap: int = 50,
    model: str = "frozen",
    duration: float = 40.0,
    fs: float = 50.0,
    noise: float = 0.02,
    first_seed: int = 0,
    log=print,
) -> dict:
    """Fit `seeds` records (seeds `first_seed`, `first_seed` + 1, ...) with and without
    dropouts (module docstring); returns the per-seed estimates, standard errors and
    missing shares, and the summary of :func:`summarise`."""
    from identify.fit import FitOptions, GlobalSearch, Stopping, WarmStart
    from identify.parameters import read_values
    from identify.records import require_step_resolution

    sys_path_helpers()
    from helpers import goes8

    sc = goes8(variant="table5", theta_deg=0.0)
    values = read_values(sc)
    truth = np.array([values[n] for n in FREE])
    start = {n: values[n] * f for n, f in zip(FREE, START, strict=True)}
    opts = FitOptions(
        theta_deg=0.0,
        free=FREE,
        model=model,
        loss="lines",
        warm_start=WarmStart(enabled=False),
        global_search=GlobalSearch(enabled=False),
        stopping=Stopping(max_iter=40),
    )
    rows = {"full": {"est": [], "se": []}, "gaps": {"est": [], "se": []}}
    shares, unconverged = [], 0
    t0 = time.perf_counter()
    for seed in range(first_seed, first_seed + seeds):
        rec = _truth_record(sc, model, duration, fs, noise, seed)
        valid = dropouts(rec.n_samples, missing, max_gap, np.random.default_rng(10_000 + seed))
        gapped = type(rec)(
            t_s=rec.t_s,
            attitude_urad=np.where(valid[:, None], rec.attitude_urad, np.nan),
            fs_hz=rec.fs_hz,
            theta_deg=rec.theta_deg,
            sensor=rec.sensor,
        )
        require_step_resolution(gapped)
        shares.append(1.0 - gapped.n_valid / gapped.n_samples)
        z = np.random.default_rng(20_000 + seed).standard_normal(len(FREE))
        for key, r in (("full", rec), ("gaps", gapped)):
            est, se, conv = _fit(r, sc, opts, start, z)
            rows[key]["est"].append(est)
            rows[key]["se"].append(se)
            unconverged += not conv
        log(
            f"seed {seed}: missing {shares[-1]:.3f}, {len(gapped.gaps)} gaps, "
            f"SE ratio {np.round(np.array(rows['gaps']['se'][-1]) / rows['full']['se'][-1], 3)}"
            f" ({time.perf_counter() - t0:.0f} s)"
        )
    out = {
        "settings": {
            "seeds": seeds,
            "first_seed": first_seed,
            "missing": missing,
            "max_gap_samples": max_gap,
            "model": model,
            "duration_s": duration,
            "fs_hz": fs,
            "noise_urad": noise,
            "free": list(FREE),
            "start_factors": list(START),
            "truth": truth.tolist(),
        },
        "missing_share": shares,
        "unconverged_fits": unconverged,
        "per_seed": {
            k: {kk: np.asarray(vv).tolist() for kk, vv in v.items()} for k, v in rows.items()
        },
        "elapsed_s": time.perf_counter() - t0,
    }
    out["summary"] = summarise(out)
    return out


def sys_path_helpers() -> None:
    """``tests/`` on the path, for ``helpers.goes8``."""
    from _common import ROOT

    p = str(ROOT / "tests")
    if p not in sys.path:
        sys.path.insert(0, p)


def summarise(doc: dict, alpha: float = 0.05) -> dict:
    """Coverage, SD over SE and SE growth per parameter (module docstring), with their
    acceptance intervals at the level `alpha` shared by the parameters (Bonferroni)."""
    from scipy.stats import binom, chi2
    from scipy.stats import f as fdist

    truth = np.asarray(doc["settings"]["truth"])
    n = doc["settings"]["seeds"]
    a = alpha / len(FREE)
    # two-sided binomial acceptance interval of the count covered
    lo = int(binom.ppf(a / 2, n, COVERAGE))
    hi = int(binom.isf(a / 2, n, COVERAGE))
    sd_lo = math.sqrt(chi2.ppf(a / 2, n - 1) / (n - 1))
    sd_hi = math.sqrt(chi2.isf(a / 2, n - 1) / (n - 1))
    q = float(np.mean(doc["missing_share"]))
    f_lo = math.sqrt(fdist.ppf(a / 2, n - 1, n - 1))
    f_hi = math.sqrt(fdist.isf(a / 2, n - 1, n - 1))
    out = {
        "coverage_interval": [lo / n, hi / n],
        "sd_over_se_ratio_interval": [f_lo, f_hi],
        "coverage_nominal": COVERAGE,
        "sd_over_se_interval": [sd_lo, sd_hi],
        "se_growth_expected": math.sqrt(1.0 / (1.0 - q)),
        "mean_missing_share": q,
        "parameters": {},
    }
    per = doc["per_seed"]
    for i, name in enumerate(FREE):
        entry = {}
        for key in ("full", "gaps"):
            est = np.asarray(per[key]["est"])[:, i]
            se = np.asarray(per[key]["se"])[:, i]
            err = est - truth[i]
            rms_se = float(np.sqrt(np.mean(se**2)))
            entry[key] = {
                "coverage": float(np.mean(np.abs(err) <= 2 * se)),
                "sd_over_se": float(np.std(est, ddof=1) / rms_se),
                "bias_over_se": float(np.mean(err) / rms_se),
                "mean_se": float(np.mean(se)),
                "sd": float(np.std(est, ddof=1)),
            }
        se_g = np.asarray(per["gaps"]["se"])[:, i]
        se_f = np.asarray(per["full"]["se"])[:, i]
        entry["se_growth"] = float(np.exp(np.mean(np.log(se_g / se_f))))
        entry["sd_growth"] = entry["gaps"]["sd"] / entry["full"]["sd"]
        out["parameters"][name] = entry
    return out


def verdict(summary: dict) -> list[str]:
    """What fails the criteria (empty when all hold): with gaps and without, each
    parameter's coverage inside its interval; with gaps, its SD over SE inside the
    chi-square interval, or, for a parameter whose SD over SE without gaps is already
    outside it (the standard errors' own calibration, not the gaps'), within the F
    interval of the one without gaps (:func:`summarise`'s ``sd_over_se_ratio_interval``);
    the SE larger with gaps, its growth within 15 % of the expected."""
    bad = []
    c_lo, c_hi = summary["coverage_interval"]
    s_lo, s_hi = summary["sd_over_se_interval"]
    f_lo, f_hi = summary["sd_over_se_ratio_interval"]
    g = summary["se_growth_expected"]
    for name, e in summary["parameters"].items():
        for key in ("gaps", "full"):
            if not c_lo <= e[key]["coverage"] <= c_hi:
                bad.append(
                    f"{name} {key}: coverage {e[key]['coverage']:.3f} not in [{c_lo}, {c_hi}]"
                )
        sg, sf = e["gaps"]["sd_over_se"], e["full"]["sd_over_se"]
        if s_lo <= sf <= s_hi:
            if not s_lo <= sg <= s_hi:
                bad.append(f"{name} gaps: SD/SE {sg:.3f} not in [{s_lo:.3f}, {s_hi:.3f}]")
        elif not f_lo <= sg / sf <= f_hi:
            bad.append(
                f"{name}: SD/SE with gaps over without {sg / sf:.3f} not in "
                f"[{f_lo:.3f}, {f_hi:.3f}]"
            )
        if not (e["se_growth"] > 1.0 and abs(e["se_growth"] / g - 1.0) <= 0.15):
            bad.append(f"{name}: SE growth {e['se_growth']:.3f}, expected {g:.3f} (+-15 %)")
    return bad


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=30)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--missing", type=float, default=0.2)
    ap.add_argument("--max-gap", type=int, default=50, help="longest dropout [samples]")
    ap.add_argument("--model", choices=("frozen", "linear"), default="frozen")
    ap.add_argument("--duration", type=float, default=40.0)
    ap.add_argument("--fs", type=float, default=50.0)
    ap.add_argument("--noise", type=float, default=0.02)
    ap.add_argument("--json", default=str(default_result(__file__)))
    ap.add_argument("--summarise", metavar="JSON", help="summarise a result file again (no fits)")
    args = ap.parse_args(argv)
    if args.summarise:
        import json
        from pathlib import Path

        doc = json.loads(Path(args.summarise).read_text())
        doc["summary"] = summarise(doc)
        doc["failures"] = verdict(doc["summary"])
        write_result(doc, args.summarise)
    else:
        print(f"load {load_average()}", file=sys.stderr)
        doc = study(
            args.seeds,
            missing=args.missing,
            max_gap=args.max_gap,
            model=args.model,
            duration=args.duration,
            fs=args.fs,
            noise=args.noise,
            first_seed=args.first_seed,
            log=lambda s: print(s, file=sys.stderr),
        )
        doc["command"] = "python benchmarks/gaps.py " + " ".join(argv or sys.argv[1:])
        doc["failures"] = verdict(doc["summary"])
        write_result(doc, args.json, machine_record=machine())
    s = doc["summary"]
    for name, e in s["parameters"].items():
        print(
            f"{name:9s} coverage gaps {e['gaps']['coverage']:.3f} full {e['full']['coverage']:.3f}"
            f" | SD/SE gaps {e['gaps']['sd_over_se']:.3f} full {e['full']['sd_over_se']:.3f}"
            f" | SE growth {e['se_growth']:.3f} (SD growth {e['sd_growth']:.3f})"
        )
    print(
        f"intervals: coverage {s['coverage_interval']}, SD/SE "
        f"[{s['sd_over_se_interval'][0]:.3f}, {s['sd_over_se_interval'][1]:.3f}], "
        f"expected SE growth {s['se_growth_expected']:.3f}"
    )
    print("failures:", doc["failures"] or "none")
    return 1 if doc["failures"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
