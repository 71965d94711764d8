"""``identify survey`` on Dask: throughput on 1 and 2 local workers, a killed worker, an
interrupted run resumed, and the joint fit on the full-turn synthetic set.

Parts (each optional, all by default):

- ``throughput``: the same N records (``--records``, default the first 6 of the full-turn
  set) surveyed on 1 and then 2 local workers in the same run, each with a cold
  compilation cache of its own. Reported: the wall time, records per minute, and per
  worker the wall time of its first record (compilation and fit) against the median of
  its later ones (fit only): the compile cost is paid once per worker, not once per record.
- ``kill``: the full-turn set on 2 workers of a LocalCluster made here; once every worker
  is fitting, one worker process is killed (SIGKILL). Dask reschedules its record, which
  continues from its checkpoint. Checked: every record has an ``ok`` row, and no record was
  fitted to the end twice (``attempts.log`` in each record's folder: ``start``, ``resume``,
  ``done``).
- ``resume``: ``identify survey`` on the full-turn set in a subprocess, SIGINT to its
  process group (Ctrl-C: the survey and its workers) once two
  records are done, then the same command with ``--resume``. Checked: the rows kept, every
  record ``ok``, none fitted to the end twice.
- ``table5`` (not in the default parts: four default nonlinear fits, the longest part):
  ``identify survey identify/data/records/goes8_theta*_table5.csv`` with every default,
  each identifiable parameter against Tadikonda's Table 5 value at its angle (within 3
  standard errors). ``--table5-dir DIR`` only checks a survey made before.
- ``speed`` (not in the default parts): the four Table 5 records fitted one after another
  by ``identify fit`` and surveyed by ``identify survey --workers 2`` (``--workers``), each
  as a whole process, in the same run and with the same compilation cache (``--cache``,
  warmed by a survey first unless ``--no-warm-up``; ``--rounds`` repeats). Reported: both
  wall times, their ratio, the CPU time of each (the survey's workers included), the load
  average around each, and whether every record's ``fit.json`` (parameters, standard
  errors, iterations, final loss) is the same from both. Issue 34 asks for at most 0.6.
- ``joint``: the survey of the full-turn set and its joint fit (every alpha and h component
  a first-order Fourier series in the angle, f_T1 shared), against the truth in
  ``identify/data/records/survey/truth.json``: each identifiable coefficient's Fourier coefficients
  within 3 standard errors, and the joint standard errors of h_IP1.z, alpha_IP1.z, h_T1.x
  at the records' angles against the per-record ones.

Usage::

    python benchmarks/survey.py [--parts throughput,kill,resume,joint,table5,speed]
        [--model linear] [--json OUT.json] [--joint-dir DIR | --table5-dir DIR]
        [--workers 2] [--rounds 1] [--cache DIR] [--no-warm-up]

The records are made by ``identify/data/records/make_survey_set.sh`` (the independent NumPy/SciPy
model). The model is ``--model`` (default linear: the exact linear fast path, so that the
full-turn set is minutes, not hours, on a 2-core machine).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import ROOT, default_result, machine, write_result

SET = ROOT / "identify" / "data" / "records" / "survey"
EXE = Path(sys.executable).with_name("identify")
FOURIER = ("alpha_IP1", "alpha_T1", "h_IP1", "h_T1")
WEAK = ("h_IP1.z", "alpha_IP1.z", "h_T1.x")
ARGS: argparse.Namespace


def full_turn() -> list[Path]:
    recs = sorted(SET.glob("fourier_theta*.csv"), key=lambda p: float(p.stem.split("theta")[1]))
    if not recs:
        raise SystemExit(f"no records in {SET}: run identify/data/records/make_survey_set.sh")
    return recs


def survey_cmd(records, out, model, *extra) -> list[str]:
    return [str(EXE), "survey", *map(str, records), "--model", model, "--out", str(out),
            "--no-plots", *extra]  # fmt: skip


def rms(v) -> float:
    return math.sqrt(sum(x * x for x in v) / len(v)) if v else float("nan")


def header_truth(path: Path) -> dict[str, float]:
    """The truth in a record's ``# truth_*`` header lines, by parameter name."""
    from identify.records import read_record

    meta = read_record(path).meta
    t = {}
    for g in FOURIER:
        for a, v in zip("xyz", meta[f"truth_{g}"].split(",")):
            t[f"{g}.{a}"] = float(v)
    t["f_T1_hz"] = float(meta["truth_f_T1_hz"])
    return t


def run(cmd, env=None, timeout=7200) -> tuple[subprocess.CompletedProcess, float]:
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout, cwd=ROOT)
    return p, time.perf_counter() - t0


def cold_env() -> dict:
    return {**os.environ, "FLEXJAX_CACHE_DIR": tempfile.mkdtemp(prefix="flexjax-cache-")}


def rows_of(out: Path) -> list[dict]:
    return json.loads((out / "survey.json").read_text())["rows"]


def attempts(out: Path) -> dict[str, list[str]]:
    res = {}
    for d in sorted((out / "records").iterdir()):
        log = d / "attempts.log"
        res[d.name] = log.read_text().split("\n")[:-1] if log.exists() else []
    return res


def per_worker(rows) -> dict:
    by = {}
    for r in sorted(rows, key=lambda r: r.get("finished_utc") or ""):
        by.setdefault(r.get("worker"), []).append(r["wall_s"])
    return {
        w: {
            "records": len(t),
            "first_s": t[0],
            "later_median_s": statistics.median(t[1:]) if len(t) > 1 else None,
        }
        for w, t in by.items()
    }


def throughput(records, model) -> dict:
    out = {}
    for n in (1, 2):
        d = Path(tempfile.mkdtemp(prefix=f"survey-w{n}-"))
        p, wall = run(survey_cmd(records, d, model, "--workers", str(n), "--quiet"), cold_env())
        if p.returncode != 0:
            raise SystemExit(f"survey on {n} workers failed:\n{p.stderr[-3000:]}")
        rows = rows_of(d)
        out[f"workers_{n}"] = {
            "wall_s": wall,
            "records": len(rows),
            "records_per_min": 60.0 * len(rows) / wall,
            "per_worker": per_worker(rows),
            "out": str(d),
        }
        print(f"throughput, {n} worker(s): {len(rows)} records in {wall:.1f} s "
              f"({60 * len(rows) / wall:.2f} /min); {out[f'workers_{n}']['per_worker']}", flush=True)  # fmt: skip
    out["speedup"] = out["workers_1"]["wall_s"] / out["workers_2"]["wall_s"]
    return out


def kill(records, model) -> dict:
    from distributed import Client, LocalCluster

    from identify.survey._run import worker_env

    d = Path(tempfile.mkdtemp(prefix="survey-kill-"))
    env = worker_env()
    env["FLEXJAX_CACHE_DIR"] = tempfile.mkdtemp(prefix="flexjax-cache-")
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           dashboard_address=":0", env=env)  # fmt: skip
    client = Client(cluster)
    try:
        cmd = survey_cmd(records, d, model, "--scheduler", cluster.scheduler_address)
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                cwd=ROOT)  # fmt: skip
        # Once two records are done (the workers are warm), kill the worker of a running
        # record that has a checkpoint, so that its rescheduled fit resumes from there.
        killed = None
        while proc.poll() is None and killed is None:
            time.sleep(2.0)
            if not (d / "records").exists():
                continue
            att = attempts(d)
            done = sum(any(a.startswith("done") for a in v) for v in att.values())
            if done < 2:
                continue
            for name, lines in att.items():
                running = lines and not any(a.startswith("done") for a in lines)
                if running and (d / "records" / name / "checkpoint.json").exists():
                    victim = lines[-1].split()[-1].split(":", 1)[1]  # the worker's name
                    info = client.scheduler_info(n_workers=-1)["workers"]
                    addr = next(a for a, w in info.items() if str(w["name"]) == victim)
                    pid = client.run(os.getpid, workers=[addr])[addr]
                    os.kill(pid, signal.SIGKILL)
                    killed = {"worker": addr, "pid": pid, "record": name,
                              "at_s": time.perf_counter() - t0, "records_done_before": done}  # fmt: skip
                    print(f"kill: SIGKILL to worker {addr} (pid {pid}) fitting {name} at "
                          f"{killed['at_s']:.0f} s", flush=True)  # fmt: skip
                    break
        stdout, stderr = proc.communicate(timeout=7200)
        wall = time.perf_counter() - t0
    finally:
        client.close()
        cluster.close()
    rows = rows_of(d)
    att = attempts(d)
    twice = {k: v for k, v in att.items() if sum(a.startswith("done") for a in v) > 1}
    resumed = {k: v for k, v in att.items() if any(a.startswith("resume") for a in v)}
    res = {
        "returncode": proc.returncode,
        "wall_s": wall,
        "killed": killed,
        "records": len(records),
        "rows_ok": sum(r["status"] == "ok" for r in rows),
        "started_twice": twice,
        "resumed_from_checkpoint": resumed,
        "out": str(d),
        "stderr_tail": stderr[-1500:],
    }
    res["passed"] = (killed is not None and res["rows_ok"] == len(records) and not twice
                     and proc.returncode == 0)  # fmt: skip
    print(f"kill: {res['rows_ok']}/{len(records)} ok, started twice: {list(twice)}, resumed: "
          f"{list(resumed)}; passed {res['passed']}", flush=True)  # fmt: skip
    return res


def resume(records, model) -> dict:
    d = Path(tempfile.mkdtemp(prefix="survey-resume-"))
    env = cold_env()
    cmd = survey_cmd(records, d, model, "--workers", "2")
    t0 = time.perf_counter()
    # Its own process group, so that SIGINT reaches the survey and its workers together,
    # as Ctrl-C in a terminal does.
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=ROOT, env=env, start_new_session=True)  # fmt: skip
    while proc.poll() is None:
        time.sleep(1.0)
        if (d / "survey.json").exists() and len(rows_of(d)) >= 2:
            os.killpg(proc.pid, signal.SIGINT)
            break
    _, err1 = proc.communicate(timeout=600)
    before = {r["record"]: r for r in rows_of(d)}
    first = {"returncode": proc.returncode, "rows": len(rows_of(d)), "wall_s": time.perf_counter() - t0,
             "stderr_tail": err1[-800:]}  # fmt: skip
    print(f"resume: interrupted with {first['rows']} rows (exit {proc.returncode})", flush=True)
    p, wall = run([*cmd, "--resume"], env)
    rows = rows_of(d)
    att = attempts(d)
    twice = {k: v for k, v in att.items() if sum(a.startswith("done") for a in v) > 1}
    res = {
        "interrupted": first,
        "resumed": {"returncode": p.returncode, "wall_s": wall, "stderr_tail": p.stderr[-1500:]},
        "rows_ok": sum(r["status"] == "ok" for r in rows),
        # Rows of the interrupted run that the resumed one kept as they were.
        "kept": sum(1 for r in rows if before.get(r["record"]) == r),
        "started_twice": twice,
        "attempts": att,
        "out": str(d),
    }
    res["passed"] = (first["returncode"] == 130 and p.returncode == 0 and res["rows_ok"] == len(records)
                     and not twice)  # fmt: skip
    print(
        f"resume: {res['rows_ok']}/{len(records)} ok, started twice: {list(twice)}; passed {res['passed']}",
        flush=True,
    )
    return res


def joint(records, model) -> dict:
    d = Path(tempfile.mkdtemp(prefix="survey-joint-"))
    cmd = survey_cmd(records, d, model, "--workers", "2", "--joint", "--joint-shared", "f_T1_hz",
                     "--joint-fourier", ",".join(FOURIER), "--fourier-order", "1")  # fmt: skip
    cmd.remove("--no-plots")
    p, wall = run(cmd)
    if p.returncode != 0:
        raise SystemExit(f"joint survey failed:\n{p.stderr[-3000:]}")
    return {"wall_s": wall, **joint_check(d)}


def joint_check(d: Path) -> dict:
    """The joint fit in the survey folder `d` against the set's truth."""
    doc = json.loads((d / "joint.json").read_text())
    truth = json.loads((SET / "truth.json").read_text())["truth"]
    rows = rows_of(d)
    coef = doc["coefficients"]
    checks, worst = [], 0.0
    for g in FOURIER:
        for a, axis in enumerate("xyz"):
            n = f"{g}.{axis}"
            c = coef[n]
            for key, tkey in (("c0", "mean"), ("cos1", "cos"), ("sin1", "sin")):
                est, se = c[key]["value"], c[key]["se"]
                tv = truth[g][tkey][a]
                z = (est - tv) / se
                # Determined: the standard error is below 10 % of the component's size
                # (its estimated constant term, or this coefficient if larger).
                identifiable = se < 0.1 * max(abs(c["c0"]["value"]), abs(est))
                checks.append({"parameter": n, "coefficient": key, "estimate": est, "se": se,
                               "truth": tv, "z": z, "identifiable": identifiable})  # fmt: skip
                if identifiable:
                    worst = max(worst, abs(z))
    f = coef["f_T1_hz"]
    fz = (f["value"] - truth["f_T1_hz"]["mean"]) / f["se"]
    se_cmp = {}
    per = {r["record"]: r for r in rows}
    for n in WEAK:
        ratios = []
        for jr, path in zip(doc["per_record"], doc["record_paths"]):
            s_rec = per[path].get(f"{n}_se")
            if s_rec:
                ratios.append(jr[f"{n}_se"] / s_rec)
        se_cmp[n] = {"median_joint_over_record": statistics.median(ratios), "max": max(ratios),
                     "records": len(ratios)}  # fmt: skip
    smaller = [n for n, v in se_cmp.items() if v["max"] < 1.0]
    # Bias: every record's parameters against the truth in its header, from its own fit
    # (identifiable ones) and under the joint model (all), in standard errors.
    z_rec, z_joint = [], []
    for jr, path in zip(doc["per_record"], doc["record_paths"]):
        t = header_truth(Path(path))
        r = per[path]
        for n in t:
            if r.get(f"{n}_identifiable") and r.get(f"{n}_se"):
                z_rec.append((r[n] - t[n]) / r[f"{n}_se"])
            if jr.get(f"{n}_se"):
                z_joint.append((jr[n] - t[n]) / jr[f"{n}_se"])
    zc = [c["z"] for c in checks] + [fz]
    bias = {
        "coefficients_rms_z": rms(zc),
        "coefficients_chi2": sum(z * z for z in zc),
        "coefficients_n": len(zc),
        "per_record_fits_identifiable": {
            "n": len(z_rec),
            "rms_z": rms(z_rec),
            "max_abs_z": max(map(abs, z_rec)),
        },  # fmt: skip
        "joint_at_each_record_all": {
            "n": len(z_joint),
            "rms_z": rms(z_joint),
            "max_abs_z": max(map(abs, z_joint)),
        },  # fmt: skip
    }
    res = {
        "joint_wall_s": doc["wall_s"],
        "iterations": doc["iterations"],
        "converged": doc["converged"],
        "likelihood_ratio": doc["likelihood_ratio"],
        "se_inflation": doc["se_inflation"],
        "coefficients": checks,
        "worst_identifiable_abs_z": worst,
        "f_T1_z": fz,
        "se_joint_vs_record": se_cmp,
        "smaller_se_for": smaller,
        "bias": bias,
        "out": str(d),
    }
    res["passed"] = worst <= 3.0 and abs(fz) <= 3.0 and len(smaller) >= 2
    print(f"joint: bias {bias}", flush=True)
    print(f"joint: worst |z| of identifiable Fourier coefficients {worst:.2f} "
          f"({sum(c['identifiable'] for c in checks)} of {len(checks)} identifiable), f_T1 z {fz:.2f}; "
          f"SE joint/record {se_cmp}; passed {res['passed']}", flush=True)  # fmt: skip
    return res


TABLE5 = ROOT / "identify" / "data" / "records"


def table5_records() -> list[Path]:
    return sorted(TABLE5.glob("goes8_theta*_table5.csv"))


def load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def timed_children(cmd, env) -> dict:
    """`cmd` run to its end: wall time [s], CPU time of it and its children [s] (the
    survey's workers included), the load average before and after."""
    before, r0 = load(), resource.getrusage(resource.RUSAGE_CHILDREN)
    p, wall = run(cmd, env)
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(map(str, cmd[:2]))} failed:\n{p.stderr[-3000:]}")
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return {"wall_s": wall, "cpu_s": cpu, "load_before": before, "load_after": load()}


def fit_values(path: Path) -> dict:
    """A fit.json's parameters, standard errors, iterations and final loss."""
    d = json.loads(path.read_text())
    keys = ("parameters", "standard_errors", "iterations", "final_loss", "adequate")
    return {k: d.get(k) for k in keys}


def speed(_records, _model) -> dict:
    """The four Table 5 records fitted one after another by ``identify fit`` and surveyed
    on ``--workers`` local workers, each as a whole process, in the same run and with the
    same compilation cache (``--cache``; warmed first by a survey of the records unless
    ``--no-warm-up``). Reported: both wall times and their ratio, the CPU time of each
    (the workers included), the load average around each, and whether every record's
    fit.json parameters, standard errors, iterations and final loss are the same in both."""
    recs = table5_records()
    cache = ARGS.cache or Path(tempfile.mkdtemp(prefix="flexjax-cache-"))
    env = {**os.environ, "FLEXJAX_CACHE_DIR": str(cache)}
    base = Path(tempfile.mkdtemp(prefix="survey-speed-"))
    workers = str(ARGS.workers)

    def survey(d):
        cmd = [str(EXE), "survey", *map(str, recs), "--out", str(d), "--workers", workers,
               "--no-plots", "--quiet"]  # fmt: skip
        return timed_children(cmd, env)

    res: dict = {"cache": str(cache), "workers": ARGS.workers, "records": [p.name for p in recs]}
    if ARGS.warm_up:
        res["warm_up"] = survey(base / "warm_up")
        print(f"speed: warm-up survey {res['warm_up']}", flush=True)
    rounds = []
    for k in range(ARGS.rounds):
        # The survey first: a program that the cache lacks is compiled in its time.
        sv = survey(base / f"survey{k}")
        print(f"speed: round {k}: survey: {sv}", flush=True)
        seq = []
        for p in recs:
            cmd = [str(EXE), "fit", "--record", str(p), "--out", str(base / f"fit{k}_{p.stem}"),
                   "--no-plots", "--quiet"]  # fmt: skip
            seq.append(timed_children(cmd, env))
            print(f"speed: round {k}: identify fit {p.name}: {seq[-1]}", flush=True)
        same = {}
        for p in recs:
            a = fit_values(base / f"fit{k}_{p.stem}" / "fit.json")
            b = fit_values(base / f"survey{k}" / "records" / p.stem / "fit.json")
            same[p.stem] = a == b
        rows = rows_of(base / f"survey{k}")
        seq_wall = sum(s["wall_s"] for s in seq)
        rounds.append({
            "sequential": {"wall_s": seq_wall, "cpu_s": sum(s["cpu_s"] for s in seq), "fits": seq},
            "survey": {**sv, "per_worker": per_worker(rows)},
            "ratio_wall": sv["wall_s"] / seq_wall,
            "ratio_cpu": sv["cpu_s"] / sum(s["cpu_s"] for s in seq),
            "results_identical": same,
        })  # fmt: skip
        print(f"speed: round {k}: survey / sequential wall {rounds[-1]['ratio_wall']:.3f}, "
              f"CPU {rounds[-1]['ratio_cpu']:.3f}; identical results {same}", flush=True)  # fmt: skip
    res["rounds"] = rounds
    res["out"] = str(base)
    res["passed"] = all(r["ratio_wall"] <= 0.6 and all(r["results_identical"].values())
                        for r in rounds)  # fmt: skip
    return res


def table5(_records, _model) -> dict:
    recs = table5_records()
    d = Path(tempfile.mkdtemp(prefix="survey-table5-"))
    p, wall = run([str(EXE), "survey", *map(str, recs), "--out", str(d)], cold_env())
    if p.returncode != 0:
        raise SystemExit(f"table5 survey failed:\n{p.stderr[-3000:]}")
    return {"wall_s": wall, "out": str(d), "stderr_tail": p.stderr[-4000:], **table5_check(d)}


def table5_check(d: Path) -> dict:
    """The survey of the four bundled Table 5 records in `d`: every parameter reported
    identifiable within 3 standard errors of Tadikonda's Table 5 value at its angle."""
    from identify.parameters import NAMES
    from identify.survey import reference_values

    _, table5 = reference_values()
    out, worst = [], 0.0
    for r in sorted(rows_of(d), key=lambda r: r.get("theta_deg", 0)):
        if r["status"] != "ok":
            out.append({"record": r["record"], "status": r["status"], "error": r.get("error")})
            worst = math.inf
            continue
        t5 = table5[float(r["theta_deg"])]
        zs = {n: (r[n] - t5[n]) / r[f"{n}_se"] for n in NAMES if r[f"{n}_identifiable"]}
        worst = max([worst, *map(abs, zs.values())])
        out.append({"theta_deg": r["theta_deg"], "adequate": r["adequate"], "wall_s": r["wall_s"],
                    "identifiable": len(zs), "z": zs})  # fmt: skip
        print(f"table5: theta {r['theta_deg']:g}: {len(zs)} identifiable, max |z| "
              f"{max(map(abs, zs.values())):.2f}, adequate {r['adequate']}", flush=True)  # fmt: skip
    return {"records": out, "worst_abs_z": worst, "passed": worst <= 3.0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--parts", default="throughput,kill,resume,joint")
    ap.add_argument("--model", default="linear", choices=("nonlinear", "linear", "frozen"))
    ap.add_argument("--records", type=int, default=6, help="records of the throughput part")
    ap.add_argument(
        "--json",
        type=Path,
        help="write the results here (default benchmarks/results/survey.json; "
        "survey_joint.json and survey_table5.json for the checks of a folder)",
    )
    ap.add_argument("--joint-dir", type=Path, help="only check the joint fit of this survey folder")
    ap.add_argument("--table5-dir", type=Path, help="only check this survey of the Table 5 records")
    ap.add_argument("--workers", type=int, default=2, help="workers of the speed part")
    ap.add_argument("--rounds", type=int, default=1, help="rounds of the speed part")
    ap.add_argument("--cache", type=Path, help="compilation cache of the speed part "
                    "(default: a new one, warmed by the warm-up survey)")  # fmt: skip
    ap.add_argument("--no-warm-up", dest="warm_up", action="store_false",
                    help="speed part: no warm-up survey (a --cache warm already)")  # fmt: skip
    a = ap.parse_args(argv)
    global ARGS
    ARGS = a
    if a.joint_dir or a.table5_dir:
        res = joint_check(a.joint_dir) if a.joint_dir else table5_check(a.table5_dir)
        name = "survey_joint" if a.joint_dir else "survey_table5"
        write_result(res, a.json or default_result(name))
        return 0 if res["passed"] else 1
    recs = full_turn()
    parts = a.parts.split(",")
    res = {
        "machine": machine(("dask", "distributed")),
        "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "model": a.model,
        "records": [p.name for p in recs],
    }
    for part, fn, rr in (("throughput", throughput, recs[: a.records]), ("kill", kill, recs),
                         ("resume", resume, recs), ("joint", joint, recs),
                         ("table5", table5, recs), ("speed", speed, recs)):  # fmt: skip
        if part in parts:
            res[part] = fn(rr, a.model)
            write_result(res, a.json or default_result(__file__))
    ok = all(res[p].get("passed", True) for p in parts if p in res)
    return 0 if ok else 1


if __name__ == "__main__":
    os.environ.setdefault("EQX_ON_ERROR", "nan")
    sys.exit(main())
