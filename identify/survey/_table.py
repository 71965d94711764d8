"""The survey's table: ``survey.csv`` (a row per record, for spreadsheets and pandas) and
``survey.json`` (the same rows with the survey's settings and units), written atomically
after every record so that an interrupted survey loses nothing it finished."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from .._io import Fields, read_json, write_csv_atomic, write_json_atomic
from ..parameters import GOES8, ParameterSet

SCHEMA = "identify.survey/1"


def columns_for(pset: ParameterSet) -> tuple[str, ...]:
    """The columns of ``survey.csv`` for the parameter set `pset` (:data:`COLUMNS`: GOES-8's)."""
    return (
        "record",
        "theta_deg",
        "status",
        *(c for n in pset.names for c in (n, f"{n}_se", f"{n}_identifiable")),
        *_TAIL,
    )


_TAIL = (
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
COLUMNS: tuple[str, ...] = columns_for(GOES8)
"""The columns of ``survey.csv``: a parameter ``NAME``, its standard error ``NAME_se``
(after the fit's profile check) and ``NAME_identifiable`` (relative standard error below
10 %), for the names of the parameter set (here GOES-8's 13,
:data:`identify.parameters.NAMES`; :func:`columns_for` another set's). ``status`` is ``ok`` or
``failed`` (``error`` says why); ``misfit`` is the data misfit ``0.5 |r_data|^2`` at the
fitted values; ``adequate`` whether the model explains the record (``identify fit``'s
fit-quality test); ``wall_s`` the fit's wall time [s] on ``worker``."""


def units_for(pset: ParameterSet) -> dict[str, str]:
    """The units of the columns of :func:`columns_for` `pset` (:data:`UNITS`: GOES-8's)."""
    return {
        **{n: pset.unit(n) for n in pset.names},
        "theta_deg": "deg",
        "wall_s": "s",
        "misfit": "-",
    }


UNITS = units_for(GOES8)


def write_table(
    out_dir: Path, rows: list[dict[str, Any]], meta: dict[str, Any], pset: ParameterSet = GOES8
) -> list[Path]:
    """Write ``survey.csv`` and ``survey.json`` in `out_dir` (rows sorted by angle, then
    record; the columns of the parameter set `pset`); returns the paths."""
    out_dir = Path(out_dir)
    rows = sorted(rows, key=lambda r: (_angle(r), r["record"]))
    columns = columns_for(pset)
    write_csv_atomic(out_dir / "survey.csv", columns, rows)
    doc = {
        "schema": SCHEMA,
        **meta,
        "units": units_for(pset),
        "columns": list(columns),
        "records": len(rows),
        "failed": sum(r["status"] != "ok" for r in rows),
        "rows": rows,
    }
    write_json_atomic(out_dir / "survey.json", doc)
    return [out_dir / "survey.csv", out_dir / "survey.json"]


_BOOLEAN = {"adequate", "converged", "resumed", "reused"}
_TEXT = {"record", "stop_reason", "worker", "finished_utc", "fit_dir", "error", "key", "status"}


def read_rows(out_dir: Path) -> list[dict[str, Any]]:
    """The rows of ``survey.json`` in `out_dir` (none if there is no file), each checked:
    ``record`` a text, ``status`` ``ok`` or ``failed``, and every other column of
    :data:`COLUMNS` (or a parameter of another set, :func:`columns_for`) a number, a truth
    value or a text as it is written (or ``null``).

    **Raises:** [`identify.UserError`][] naming the file and the field when it is not a
    survey table.
    """
    p = Path(out_dir) / "survey.json"
    if not p.exists():
        return []
    hint = "move it away to start afresh"
    doc = read_json(p, "survey table")
    F = Fields(p, "survey table")
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        got = doc.get("schema") if isinstance(doc, dict) else doc
        raise F.fail("schema", repr(SCHEMA), got, hint)
    rows = F.get(doc, "rows", "rows")
    if not isinstance(rows, list):
        raise F.fail("rows", "a list of rows", rows, hint)
    for k, row in enumerate(rows):
        where = f"rows[{k}]"
        if not isinstance(row, dict):
            raise F.fail(where, "an object", row, hint)
        F.string(row, "record", f"{where}.record")
        F.string(row, "status", f"{where}.status", choices=("ok", "failed"))
        for c, v in row.items():
            if v is None or c in ("record", "status"):
                continue
            field = f"{where}.{c}"
            if c in _BOOLEAN or c.endswith("_identifiable"):
                F.boolean(row, c, field)
            elif c in _TEXT:
                F.string(row, c, field)
            elif c in COLUMNS or "." in c or c.endswith(("_hz", "_se")):  # a parameter's
                F.check_number(v, field)
    return rows


def _angle(row) -> float:
    t = row.get("theta_deg")
    return t if isinstance(t, int | float) and math.isfinite(t) else math.inf


def load_table(path) -> list[dict[str, Any]]:
    """The rows of a survey, from its folder or its ``survey.json``."""
    p = Path(path)
    return read_rows(p.parent if p.name == "survey.json" else p)
