"""Shared test helpers."""

from pathlib import Path

import flexjax as fj

ROOT = Path(__file__).resolve().parents[1]
GOES8 = ROOT / "data" / "goes8.toml"

# Tadikonda (1997) Table 4, "present method" (computed with N1 = 7, N2 = 5): the ten
# frequencies that N1 = N2 = 5 can reproduce [Hz].
TABLE4_PRESENT = [
    0.19950,
    0.25791,
    0.33056,
    0.97920,
    1.11905,
    1.14354,
    1.81379,
    1.82298,
    1.85410,
    2.59547,
]


def goes8(**kwargs) -> fj.Spacecraft:
    return fj.load_spacecraft(GOES8, **kwargs)


def header_truth(meta) -> dict:
    """The 13 truth values of a record made by tests/reference (its ``truth_*`` header
    lines), named as in identify.parameters.NAMES."""
    out = {}
    for g in ("alpha_IP1", "alpha_T1", "h_IP1", "h_T1"):
        for a, v in zip("xyz", meta[f"truth_{g}"].split(",")):
            out[f"{g}.{a}"] = float(v)
    out["f_T1_hz"] = float(meta["truth_f_T1_hz"])
    return out
