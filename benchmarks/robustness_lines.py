# ruff: noqa: E402
"""The unmodelled-line acceptance of issue 11: the flight-like 800-Hz records from the
independent implementation (0.3 microrad noise; one with an unmodelled 0.5-microrad line at
0.83 Hz in roll, the same noise), fitted with each loss (linear model, run at 100 Hz): the
identifiable sets, each identifiable parameter's error over its standard error, the misfit
and ``adequate``. From the repository root: ``python benchmarks/robustness_lines.py``
(about 6 minutes on 2 cores)."""

import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))
os.environ.setdefault("EQX_ON_ERROR", "nan")
from flexjax.xla import apply_xla_workarounds

apply_xla_workarounds()
import jax

jax.config.update("jax_enable_x64", True)

from helpers import header_truth  # tests/helpers.py: the truth in a record's header

from identify.fit import FitOptions, build_problem, run_fit, silent
from identify.records import read_record, record_for_fit
from identify.spacecraft import load_default_spacecraft

RECORDS = ("flight_theta0_800hz", "flight_theta0_800hz_line")


def main() -> None:
    base = load_default_spacecraft()
    tmp = Path(tempfile.mkdtemp())
    for loss in ("lines", "welch"):
        sets = []
        for name in RECORDS:
            raw = read_record(ROOT / "identify" / "data" / "records" / f"{name}.csv")
            rec = record_for_fit(raw, fs_model_hz=100.0)
            truth = header_truth(raw.meta)
            opts = FitOptions(theta_deg=0.0, model="linear", loss=loss)
            r = run_fit(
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
        print(
            f"{loss}: identifiable only with or only without the line: {sorted(sets[0] ^ sets[1])}"
        )


if __name__ == "__main__":
    main()
