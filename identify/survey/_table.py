"""The survey's table: ``survey.csv`` (a row per record, for spreadsheets and pandas) and
``survey.json`` (the same rows with the survey's settings and units), written atomically
after every record so that an interrupted survey loses nothing it finished."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any

from flexjax import write_text_atomic

from .._errors import UserError
from .._io import write_json_atomic
from ..parameters import NAMES

SCHEMA = "identify.survey/1"

COLUMNS: tuple[str, ...] = (
    "record",
    "theta_deg",
    "status",
    *(c for n in NAMES for c in (n, f"{n}_se", f"{n}_identifiable")),
    "misfit",
    "initial_misfit",
    "adequate",
    "converged",
    "stop_reason",
    "wall_s",
    "worker",
    "finished_utc",
    "resumed",
    "fit_dir",
    "error",
)
"""The columns of ``survey.csv``: a parameter ``NAME``, its standard error ``NAME_se``
(after the fit's profile check) and ``NAME_identifiable`` (relative standard error below
10 %), for the 13 names of :data:`identify.parameters.NAMES`. ``status`` is ``ok`` or
``failed`` (``error`` says why); ``misfit`` is the data misfit ``0.5 |r_data|^2`` at the
fitted values; ``adequate`` whether the model explains the record (``identify fit``'s
fit-quality test); ``wall_s`` the fit's wall time [s] on ``worker``."""

UNITS = {
    **{n: "sqrt(kg)" for n in NAMES if n.startswith("alpha")},
    **{n: "sqrt(kg) m" for n in NAMES if n.startswith("h_")},
    "f_T1_hz": "Hz",
    "theta_deg": "deg",
    "wall_s": "s",
    "misfit": "-",
}


def write_table(out_dir: Path, rows: list[dict[str, Any]], meta: dict[str, Any]) -> list[Path]:
    """Write ``survey.csv`` and ``survey.json`` in `out_dir` (rows sorted by angle, then
    record); returns the paths."""
    out_dir = Path(out_dir)
    rows = sorted(rows, key=lambda r: (_angle(r), r["record"]))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({c: _cell(r.get(c)) for c in COLUMNS})
    write_text_atomic(out_dir / "survey.csv", buf.getvalue())
    doc = {
        "schema": SCHEMA,
        **meta,
        "units": UNITS,
        "columns": list(COLUMNS),
        "records": len(rows),
        "failed": sum(r["status"] != "ok" for r in rows),
        "rows": rows,
    }
    write_json_atomic(out_dir / "survey.json", doc)
    return [out_dir / "survey.csv", out_dir / "survey.json"]


def read_rows(out_dir: Path) -> list[dict[str, Any]]:
    """The rows of ``survey.json`` in `out_dir` (none if there is no file).

    **Raises:** [`identify.UserError`][] naming the file when it is not a survey table.
    """
    p = Path(out_dir) / "survey.json"
    if not p.exists():
        return []
    try:
        doc = json.loads(p.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise UserError(f"{p}: not readable as JSON ({e}); move it away to start afresh") from None
    if (
        not isinstance(doc, dict)
        or doc.get("schema") != SCHEMA
        or not isinstance(doc.get("rows"), list)
    ):
        raise UserError(
            f"{p}: field 'schema': expected {SCHEMA!r} with a list of 'rows'",
            source=str(p),
            field="schema",
        )
    return doc["rows"]


def _angle(row) -> float:
    t = row.get("theta_deg")
    return t if isinstance(t, int | float) and math.isfinite(t) else math.inf


def _cell(v):
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""
    return v


def load_table(path) -> list[dict[str, Any]]:
    """The rows of a survey, from its folder or its ``survey.json``."""
    p = Path(path)
    return read_rows(p.parent if p.name == "survey.json" else p)
