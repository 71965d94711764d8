"""Reading and validating records (the format: :mod:`identify.records`)."""

from __future__ import annotations

import math
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from identify._errors import UserError

from ._record import (
    _FS_REL,
    _KEY,
    _REQUIRED,
    _UNIFORM_ABS_S,
    _UNIFORM_REL,
    COLUMNS,
    SENSORS,
    Record,
)


def read_record(path, *, min_samples: int | None = None) -> Record:
    """Read and validate a ``.csv`` or ``.npz`` record (format: module docstring).

    **Arguments:**

    - `path`: file path; the suffix picks the format.
    - `min_samples`: fewest samples accepted (e.g. one Welch segment); default 2.

    **Raises:** :class:`UserError` naming the file, line/field and what was expected.
    """
    path = Path(path)
    if not path.exists():
        raise UserError(f"{path}: no such file")
    if not path.is_file():
        raise UserError(f"{path}: not a file")
    suffix = path.suffix.lower()
    if suffix == ".csv":
        t, att, meta, where, meta_where = _read_csv(path)
    elif suffix == ".npz":
        t, att, meta, where, meta_where = _read_npz(path)
    else:
        raise UserError(f"{path}: unknown record format {path.suffix!r}; expected .csv or .npz")
    return _validate(path, t, att, meta, where, meta_where, min_samples)


def _read_csv(path: Path):
    name = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise UserError(f"{name}: cannot read the file ({e})") from None
    # A UTF-8 byte-order mark (spreadsheet exports) is not part of the first column's name.
    text = text.removeprefix("\ufeff")
    lines = text.splitlines()
    meta: dict[str, str] = {}
    meta_line: dict[str, int] = {}
    header_at = None
    for i, line in enumerate(lines):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            body = s[1:].strip()
            if ":" in body:
                key, value = (p.strip() for p in body.split(":", 1))
                if _KEY.match(key):
                    if key in meta:
                        raise UserError(
                            f"{name} line {i + 1}: metadata key {key!r} given twice "
                            f"(first on line {meta_line[key]})"
                        )
                    meta[key] = value
                    meta_line[key] = i + 1
            continue
        header_at = i
        break
    if header_at is None:
        raise UserError(f"{name}: no header line; expected {','.join(COLUMNS)!r}")
    cols = [c.strip() for c in lines[header_at].split(",")]
    if all(_is_number(c) for c in cols):
        raise UserError(
            f"{name} line {header_at + 1}: expected the header {','.join(COLUMNS)!r} before "
            "the data, got a data row"
        )
    if tuple(cols) != COLUMNS:
        missing = [c for c in COLUMNS if c not in cols]
        extra = [c for c in cols if c not in COLUMNS]
        detail = []
        if missing:
            detail.append("missing column(s) " + ", ".join(repr(c) for c in missing))
        if extra:
            detail.append("unexpected column(s) " + ", ".join(repr(c) for c in extra))
        if not detail:
            detail.append("columns in the wrong order or repeated")
        raise UserError(
            f"{name} line {header_at + 1}: header must be {','.join(COLUMNS)!r}; "
            + "; ".join(detail)
        )
    rows: list[str] = []
    row_line: list[int] = []
    for i in range(header_at + 1, len(lines)):
        s = lines[i].strip()
        if s and not s.startswith("#"):
            rows.append(s)
            row_line.append(i + 1)
    if not rows:
        raise UserError(f"{name}: no data rows after the header (line {header_at + 1})")
    data = None
    try:
        data = np.loadtxt(rows, delimiter=",", dtype=float, ndmin=2)
    except ValueError:
        data = None
    if data is None or data.shape != (len(rows), len(COLUMNS)):
        _find_bad_cell(name, rows, row_line)  # raises
        raise UserError(f"{name}: could not parse the data rows")  # pragma: no cover
    row_line_arr = np.asarray(row_line)

    def where(i: int, col: int | None = None) -> str:
        s = f"{name} line {row_line_arr[i]}"
        return s if col is None else f"{s}, column {COLUMNS[col]!r}"

    def meta_where(key: str) -> str:
        return f"{name} line {meta_line[key]}" if key in meta_line else name

    return data[:, 0], data[:, 1:], meta, where, meta_where


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _find_bad_cell(name, rows, row_line):
    for s, ln in zip(rows, row_line, strict=True):
        cells = [c.strip() for c in s.split(",")]
        if len(cells) != len(COLUMNS):
            raise UserError(
                f"{name} line {ln}: expected {len(COLUMNS)} comma-separated values "
                f"({','.join(COLUMNS)}), got {len(cells)}"
            )
        for c, col in zip(cells, COLUMNS, strict=True):
            try:
                float(c)
            except ValueError:
                raise UserError(
                    f"{name} line {ln}, column {col!r}: {c!r} is not a number"
                ) from None


def _read_npz(path: Path):
    name = str(path)
    if not zipfile.is_zipfile(path):
        raise UserError(
            f"{name}: not a .npz file (an .npz is a zip archive of NumPy arrays, written by "
            "numpy.savez); for a text record use the .csv suffix"
        )
    try:
        with np.load(path, allow_pickle=False) as z:
            entries = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
        raise UserError(f"{name}: not a readable .npz file ({e})") from None
    arrays = []
    for col in COLUMNS:
        if col not in entries:
            raise UserError(f"{name}: missing array {col!r}; expected arrays {', '.join(COLUMNS)}")
        a = entries[col]
        if a.ndim != 1:
            raise UserError(f"{name}: array {col!r} must be 1-D, got shape {a.shape}")
        if not (np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)):
            raise UserError(f"{name}: array {col!r} must be real numbers, got dtype {a.dtype}")
        arrays.append(a.astype(float))
    n = arrays[0].size
    for col, a in zip(COLUMNS, arrays, strict=True):
        if a.size != n:
            raise UserError(
                f"{name}: array {col!r} has {a.size} samples but 't_s' has {n}; "
                "all arrays must have the same length"
            )
    meta = {}
    for k, v in entries.items():
        if k in COLUMNS:
            continue
        if v.ndim != 0:
            raise UserError(f"{name}: metadata entry {k!r} must be a scalar, got shape {v.shape}")
        meta[k] = str(v.item()).strip()

    def where(i: int, col: int | None = None) -> str:
        return f"{name}: {COLUMNS[0 if col is None else col]}[{i}]"

    def meta_where(key: str) -> str:
        return f"{name}: entry {key!r}"

    return arrays[0], np.column_stack(arrays[1:]), meta, where, meta_where


def _validate(
    path: Path,
    t: np.ndarray,
    att: np.ndarray,
    meta: dict[str, str],
    where: Callable[..., str],
    meta_where: Callable[[str], str],
    min_samples: int | None,
) -> Record:
    name = str(path)
    is_csv = path.suffix.lower() == ".csv"
    for key, what in (
        ("theta_deg", "the solar-array angle in degrees"),
        ("fs_hz", "the sample rate in Hz"),
        ("sensor", "one of " + ", ".join(SENSORS)),
    ):
        if key not in meta:
            how = f"a comment line '# {key}: <value>'" if is_csv else f"an entry {key!r}"
            raise UserError(f"{name}: missing metadata {key!r} ({what}); add {how}")
    try:
        theta = float(meta["theta_deg"])
    except ValueError:
        theta = math.nan
    if not math.isfinite(theta):
        raise UserError(
            f"{meta_where('theta_deg')}: theta_deg must be a finite number of degrees, "
            f"got {meta['theta_deg']!r}"
        )
    try:
        fs = float(meta["fs_hz"])
    except ValueError:
        fs = math.nan
    if not (math.isfinite(fs) and fs > 0):
        raise UserError(
            f"{meta_where('fs_hz')}: fs_hz must be a positive number of Hz, got {meta['fs_hz']!r}"
        )
    sensor = meta["sensor"]
    if sensor not in SENSORS:
        raise UserError(
            f"{meta_where('sensor')}: unknown sensor {sensor!r}; expected one of "
            + ", ".join(repr(s) for s in SENSORS)
        )
    values = np.column_stack([t, att])
    bad = ~np.isfinite(values)
    if bad.any():
        i, c = np.argwhere(bad)[0]
        raise UserError(
            f"{where(int(i), int(c))}: non-finite value {float(values[i, c])!r}; "
            "every value must be a finite number"
        )
    n = t.size
    need = max(2, int(min_samples or 0))
    if n < need:
        raise UserError(f"{name}: {n} sample(s), at least {need} needed")
    dt = np.diff(t)
    nonincr = np.flatnonzero(dt <= 0)
    if nonincr.size:
        i = int(nonincr[0]) + 1
        raise UserError(
            f"{where(i, 0)}: t_s = {float(t[i])!r} is not greater than the previous "
            f"t_s = {float(t[i - 1])!r}; "
            "time must be strictly increasing"
        )
    med = float(np.median(dt))
    tol = _UNIFORM_REL * med + _UNIFORM_ABS_S
    off = np.flatnonzero(np.abs(dt - med) > tol)
    if off.size:
        i = int(off[0]) + 1
        raise UserError(
            f"{where(i, 0)}: time step {dt[i - 1]:.9g} s differs from the median step "
            f"{med:.9g} s; samples must be uniformly spaced "
            f"(|dt - median dt| <= 1e-6 * median dt + 1e-9 s)"
        )
    mean_dt = (t[-1] - t[0]) / (n - 1)
    if abs(fs * mean_dt - 1.0) > _FS_REL:
        raise UserError(
            f"{meta_where('fs_hz')}: fs_hz = {fs:g} disagrees with the time column, which is "
            f"sampled at {1.0 / mean_dt:.9g} Hz (mean step {mean_dt:.9g} s)"
        )
    extra = {k: v for k, v in meta.items() if k not in _REQUIRED}
    return Record(
        t_s=t, attitude_urad=att, fs_hz=fs, theta_deg=theta, sensor=sensor, meta=extra, path=path
    )
