# ruff: noqa: E402
"""Robustness to an unmodelled line: the flight-like 800-Hz records from the
independent implementation (0.3 microrad noise; one with an unmodelled 0.5-microrad line at
0.83 Hz in roll, the same noise), fitted with each loss (linear model, run at 100 Hz): the
identifiable sets, each identifiable parameter's error over its standard error, the misfit
and ``adequate``. From the repository root: ``python benchmarks/robustness_lines.py``; the
results go to ``benchmarks/results/robustness_lines.json``."""

import sys
import tempfile
from pathlib import Path

from _common import ROOT, default_result, setup_jax, write_result

sys.path.insert(0, str(ROOT / "tests"))
setup_jax()

from helpers import header_truth  # tests/helpers.py: the truth in a record's header

from identify.fit import FitOptions, build_problem, fit_in_folder, silent
from identify.records import read_record, record_for_fit
from identify.spacecraft import load_default_spacecraft

RECORDS = ("flight_theta0_800hz", "flight_theta0_800hz_line")


def main() -> None:
    base = load_default_spacecraft()
    tmp = Path(tempfile.mkdtemp())
    rows = []
    for loss in ("lines", "welch"):
        sets = []
        for name in RECORDS:
            raw = read_record(ROOT / "identify" / "data" / "records" / f"{name}.csv")
            rec = record_for_fit(raw, fs_model_hz=100.0)
            truth = header_truth(raw.meta)
            opts = FitOptions(theta_deg=0.0, model="linear", loss=loss)
            r = fit_in_folder(
                build_problem(rec, base, opts), opts, tmp / f"{loss}_{name}", progress=silent
            )
            u = r.uncertainty
            z = {n: (r.parameters[n] - truth[n]) / u.standard_errors[n] for n in u.identifiable}
            sets.append(set(u.identifiable))
            print(
                f"{loss} {name}: adequate {u.adequate}, misfit {r.final_misfit:.4g}, "
                f"{len(z)} identifiable, error/SE { ({k: round(v, 2) for k, v in z.items()}) }",
                flush=True,
            )
            rows.append(
                {
                    "loss": loss,
                    "record": name,
                    "adequate": bool(u.adequate),
                    "misfit": float(r.final_misfit),
                    "error_over_se": {k: float(v) for k, v in z.items()},
                }
            )
        print(
            f"{loss}: identifiable only with or only without the line: {sorted(sets[0] ^ sets[1])}"
        )
    write_result({"records": list(RECORDS), "fits": rows}, default_result(__file__))


if __name__ == "__main__":
    main()
