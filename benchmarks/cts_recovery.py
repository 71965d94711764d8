"""The CTS-like two-array spacecraft identified: the fit's estimates against the truth over
noise seeds, with the mode set its spacecraft file declares.

The spacecraft is ``identify/data/cts_like.toml`` (written by ``identify fem
identify/data/cts_like_array.toml --modes 6``: two motorised arrays, five modes each) with
the ``[identify]`` table :data:`IDENTIFY_TABLE`: the north array's T1 (first torsion) and
OP1 (first out-of-plane bending) modes, their ``alpha`` and ``h`` and both frequencies,
14 parameters named ``array_north.h_T1.y``, ``array_north.f_T1_hz``, ... (the south array
has modes of the same names).

For each seed: a truth drawn around the file's values (each coefficient moved by
``--spread`` times its prior unit, :meth:`identify.parameters.ParameterSet.prior_scale`,
each frequency by ``--spread-f`` relative; a draw whose mass matrix is not positive
definite, or that leaves less than half the file's rigid inertia about a hinge,
:func:`residual_inertia`, is drawn again), the steady response of the frozen linear model (the fit's
``frozen`` model: the linear model held at the record's mean array angle) at theta = 0
with white noise of ``--noise`` microrad, and a fit of all 14 parameters with the line
loss from the file's values (the prior centre, width 3 prior units), no global stage.

Per parameter it reports the share of seeds with ``|estimate - truth| <= 2 SE`` and the
mean share of its variance that comes from the prior. The criterion holds for the
parameters the record determines (median prior share below :data:`DATA_DETERMINED`): their
coverage within the two-sided binomial acceptance interval of 95.4 % at a 5 % level shared
by them (Bonferroni).

    python benchmarks/cts_recovery.py               # 30 seeds (minutes)
    python benchmarks/cts_recovery.py --seeds 40 --json OUT.json

``tests/identify/test_parameter_sets.py`` runs :func:`study` with a few seeds in the
default tier and with 30 in the slow tier, and checks :func:`verdict`.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

from _common import ROOT, default_result, load_average, machine, setup_jax, write_result

setup_jax()

import numpy as np  # noqa: E402

IDENTIFY_TABLE = """
[identify]
appendage = "array_north"
modes = ["T1", "OP1"]
frequencies = ["T1", "OP1"]
"""
"""The mode set of the study, appended to ``identify/data/cts_like.toml``."""
COVERAGE = 0.9545
"""P(|N(0, 1)| <= 2)."""
DATA_DETERMINED = 0.1
"""A parameter is checked when the median over seeds of its prior share (the part of its
posterior variance that comes from the prior) is below this."""
THETA_DEG = 0.0


def spacecraft_file(folder: Path) -> Path:
    """``cts_like.toml`` with :data:`IDENTIFY_TABLE`, written into `folder`."""
    text = (ROOT / "identify" / "data" / "cts_like.toml").read_text() + IDENTIFY_TABLE
    p = Path(folder) / "cts_like_identify.toml"
    p.write_text(text)
    return p


def draw_truth(sc, pset, rng, spread: float, spread_f: float) -> dict[str, float]:
    """Values of `pset` around `sc`'s (module docstring), physically valid at theta."""
    from identify._errors import UserError
    from identify.spacecraft import check_physical

    v = pset.read_values(sc)
    unit = pset.prior_scale(v)
    is_f = pset.is_frequency()
    for _ in range(100):
        z = rng.standard_normal(pset.size)
        x = np.array([v[n] for n in pset.names])
        x = np.where(is_f, x * np.exp(spread_f * z), x + spread * unit * z)
        trial = pset.with_values(sc, x)
        try:
            check_physical(trial, [math.radians(THETA_DEG)] * sc.n_joints)
        except UserError:
            continue
        if residual_inertia(trial) < 0.5 * residual_inertia(sc):
            continue
        return dict(zip(pset.names, x.tolist()))
    raise RuntimeError("no physically valid truth in 100 draws")


def residual_inertia(sc) -> float:
    """The smallest eigenvalue over the appendages of ``inertia - h h^T`` [kg m^2]: the
    inertia about the hinge that the retained modes leave rigid. The file's modes hold
    most of each array's inertia about its axis (the torsion modes' ``h_y``), so that a
    truth with a larger ``h_T1.y`` soon leaves almost none, and a stiff joint mode."""
    out = math.inf
    for a in sc.appendages:
        h = np.asarray(a.h)
        out = min(out, float(np.linalg.eigvalsh(np.asarray(a.inertia) - h @ h.T).min()))
    return out


def truth_record(sc, duration: float, fs: float, noise: float, seed: int):
    """The frozen model's steady response of `sc` plus white noise (a Record)."""
    import jax.numpy as jnp

    import flexjax as fj
    from flexjax.sensors import add_white_noise
    from identify.lines import step_rate_of
    from identify.records import Record

    step = sum(a.motor.step for a in sc.articulated) / max(sc.n_joints, 1)
    th = math.radians(THETA_DEG) + 0.5 * duration * step_rate_of(sc) * step
    clean = fj.linear_steady_response(
        sc, jnp.full(sc.n_joints, th), duration_s=duration, fs_hz=fs, track_angle=False
    ).attitude_urad
    att = np.asarray(add_white_noise(np.random.default_rng(seed), np.asarray(clean), noise))
    t = np.arange(att.shape[0]) / fs
    return Record(t_s=t, attitude_urad=att, fs_hz=fs, theta_deg=THETA_DEG, sensor="corrected")


def study(
    seeds: int = 30,
    *,
    duration: float = 80.0,
    fs: float = 50.0,
    noise: float = 0.02,
    spread: float = 0.03,
    spread_f: float = 0.02,
    first_seed: int = 0,
    log=print,
    on_seed=None,
) -> dict:
    """Fit `seeds` records (module docstring); returns the settings, per seed the truth,
    estimates, standard errors and prior shares, and the summary of :func:`summarise`.
    `on_seed`: called with that document (the seeds so far) after every seed."""
    from identify.fit import (
        FitOptions,
        GlobalSearch,
        Stopping,
        WarmStart,
        build_problem,
        run_fit,
        silent,
    )
    from identify.parameters import parameter_set_of
    from identify.spacecraft import load_model

    with tempfile.TemporaryDirectory() as tmp:
        path = spacecraft_file(Path(tmp))
        sc = load_model(str(path), THETA_DEG)
    pset = parameter_set_of(sc)
    opts = FitOptions(
        theta_deg=THETA_DEG,
        model="frozen",
        loss="lines",
        warm_start=WarmStart(enabled=False),
        global_search=GlobalSearch(enabled=False),
        stopping=Stopping(max_iter=40),
    )
    per = {"truth": [], "est": [], "se": [], "prior_share": [], "converged": [], "adequate": []}
    t0 = time.perf_counter()
    for seed in range(first_seed, first_seed + seeds):
        rng = np.random.default_rng(20_000 + seed)
        while True:  # a truth whose frozen response is not finite (a stiff joint) is drawn again
            truth = draw_truth(sc, pset, rng, spread, spread_f)
            st = pset.with_values(sc, [truth[n] for n in pset.names])
            rec = truth_record(st, duration, fs, noise, seed)
            if np.isfinite(rec.attitude_urad).all():
                break
        res = run_fit(build_problem(rec, sc, opts), opts, progress=silent)
        unc = res.uncertainty
        per["truth"].append([truth[n] for n in pset.names])
        per["est"].append([res.parameters[n] for n in pset.names])
        per["se"].append([unc.standard_errors[n] for n in pset.names])
        per["prior_share"].append([unc.prior_share[n] for n in pset.names])
        per["converged"].append(bool(res.converged))
        per["adequate"].append(unc.adequate)
        z = (np.array(per["est"][-1]) - per["truth"][-1]) / np.array(per["se"][-1])
        log(
            f"seed {seed}: converged {res.converged}, adequate {unc.adequate}, max |z| over "
            f"the data-determined {np.max(np.abs(z[np.array(per['prior_share'][-1]) < DATA_DETERMINED]), initial=0):.2f}"
            f" ({time.perf_counter() - t0:.0f} s)"
        )
        if on_seed is not None:
            on_seed(_document(per, pset, opts, seed - first_seed + 1, first_seed, duration,
                              fs, noise, spread, spread_f, time.perf_counter() - t0))  # fmt: skip
    return _document(per, pset, opts, seeds, first_seed, duration, fs, noise, spread, spread_f,
                     time.perf_counter() - t0)  # fmt: skip


def _document(per, pset, opts, seeds, first_seed, duration, fs, noise, spread, spread_f, wall):
    out = {
        "settings": {
            "spacecraft": "identify/data/cts_like.toml + IDENTIFY_TABLE",
            "identify_table": IDENTIFY_TABLE.strip(),
            "names": list(pset.names),
            "seeds": seeds,
            "first_seed": first_seed,
            "theta_deg": THETA_DEG,
            "model": "frozen",
            "loss": "lines",
            "duration_s": duration,
            "fs_hz": fs,
            "noise_urad": noise,
            "spread_prior_units": spread,
            "spread_frequency_relative": spread_f,
            "prior_width": opts.prior_width,
        },
        "per_seed": per,
        "elapsed_s": wall,
    }
    out["summary"] = summarise(out)
    return out


def summarise(doc: dict, alpha: float = 0.05) -> dict:
    """Per parameter its coverage at 2 SE, RMS of ``(estimate - truth) / SE`` and median
    prior share; the checked parameters (median prior share below
    :data:`DATA_DETERMINED`) and the binomial acceptance interval of their coverage at the
    level `alpha` shared by them (Bonferroni)."""
    from scipy.stats import binom

    names = doc["settings"]["names"]
    per = doc["per_seed"]
    truth, est = np.asarray(per["truth"]), np.asarray(per["est"])
    se = np.asarray(per["se"], dtype=float)
    share = np.asarray(per["prior_share"], dtype=float)
    n = truth.shape[0]
    z = (est - truth) / se
    params = {}
    for i, name in enumerate(names):
        params[name] = {
            "coverage": float(np.mean(np.abs(z[:, i]) <= 2.0)),
            "rms_z": float(np.sqrt(np.mean(z[:, i] ** 2))),
            "mean_z": float(np.mean(z[:, i])),
            "median_prior_share": float(np.median(share[:, i])),
            "median_se": float(np.median(se[:, i])),
            "median_relative_se": float(
                np.median(se[:, i] / np.maximum(np.abs(truth[:, i]), 1e-300))
            ),
        }
    checked = [k for k, e in params.items() if e["median_prior_share"] < DATA_DETERMINED]
    a = alpha / max(len(checked), 1)
    lo = int(binom.ppf(a / 2, n, COVERAGE))
    hi = int(binom.isf(a / 2, n, COVERAGE))
    return {
        "checked": checked,
        "coverage_interval": [lo / n, hi / n],
        "coverage_nominal": COVERAGE,
        "converged": int(sum(per["converged"])),
        "adequate": int(sum(bool(x) for x in per["adequate"])),
        "seeds": n,
        "parameters": params,
    }


def verdict(summary: dict) -> list[str]:
    """What fails the criterion (empty when it holds): at least one checked parameter,
    each one's coverage inside the interval, every fit converged."""
    bad = []
    if not summary["checked"]:
        bad.append("no parameter is determined by the records")
    c_lo, c_hi = summary["coverage_interval"]
    for name in summary["checked"]:
        c = summary["parameters"][name]["coverage"]
        if not c_lo <= c <= c_hi:
            bad.append(f"{name}: coverage {c:.3f} not in [{c_lo:.3f}, {c_hi:.3f}]")
    if summary["converged"] < summary["seeds"]:
        bad.append(f"{summary['seeds'] - summary['converged']} fits did not converge")
    return bad


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=30)
    ap.add_argument("--duration", type=float, default=80.0)
    ap.add_argument("--fs", type=float, default=50.0)
    ap.add_argument("--noise", type=float, default=0.02)
    ap.add_argument("--spread", type=float, default=0.03)
    ap.add_argument("--spread-f", type=float, default=0.02)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--json", default=str(default_result(__file__)))
    args = ap.parse_args(argv)
    print(f"load {load_average()}", file=sys.stderr)
    command = "python benchmarks/cts_recovery.py " + " ".join(argv or sys.argv[1:])

    def partial(doc):  # the seeds so far, should the run be cut short
        doc["command"] = command
        doc["partial"] = True
        write_result(doc, args.json, machine_record=machine())

    doc = study(
        args.seeds,
        duration=args.duration,
        fs=args.fs,
        noise=args.noise,
        spread=args.spread,
        spread_f=args.spread_f,
        first_seed=args.first_seed,
        log=lambda s: print(s, file=sys.stderr),
        on_seed=partial,
    )
    doc["command"] = command
    doc["failures"] = verdict(doc["summary"])
    write_result(doc, args.json, machine_record=machine())
    s = doc["summary"]
    for name, e in s["parameters"].items():
        mark = "*" if name in s["checked"] else " "
        print(
            f"{mark} {name:26s} coverage {e['coverage']:.3f}  rms z {e['rms_z']:.2f}  "
            f"prior share {e['median_prior_share']:.2f}  rel SE {e['median_relative_se']:.2g}"
        )
    print(
        f"checked (*): coverage interval [{s['coverage_interval'][0]:.3f}, "
        f"{s['coverage_interval'][1]:.3f}]; converged {s['converged']}/{s['seeds']}"
    )
    print("failures:", doc["failures"] or "none")
    return 1 if doc["failures"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
