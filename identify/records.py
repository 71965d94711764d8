"""Attitude records: reading, validating, writing, resampling and windowing.

Record format (project-wide). CSV::

    # theta_deg: 0.0
    # fs_hz: 100.0
    # sensor: corrected
    # seed: 3                      (any further ``# key: value`` lines go to ``meta``)
    t_s,roll_urad,pitch_urad,yaw_urad
    0.000000000,0.1234567891,-0.5,0.25
    ...

Comment lines before the header of the form ``# key: value`` (key: letters, digits, ``_``,
``.``, ``-``) are metadata; other comment lines and blank lines are ignored. Required keys:
``theta_deg`` (solar-array angle [deg]), ``fs_hz`` (sample rate [Hz]) and ``sensor``
(``corrected``: attitude corrected by the inverse ADS transfer function, as the paper's
flight data; ``raw-ads``: raw ADS output). ``.npz``: arrays ``t_s, roll_urad, pitch_urad,
yaw_urad`` (1-D, equal length) and 0-d entries for the metadata keys.

Validation on read (each failure a :class:`identify._errors.UserError` naming the file, the
line or field, and what was expected): the header names exactly the four columns; every
cell is a finite number; time is strictly increasing and uniformly sampled, meaning
``|dt - median(dt)| <= 1e-6 * median(dt) + 1e-9 s`` for every step (the 1e-9 s absolute
part allows for time written with 9 decimals); ``fs_hz`` agrees with the time column,
``|fs_hz * mean(dt) - 1| <= 1e-6``; at least ``min_samples`` samples (and at least 2).

Units: time in seconds, attitude in microradians (records are an edge of the project).
"""

from __future__ import annotations

import io
import math
import re
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

import numpy as np

from flexjax import write_bytes_atomic
from identify._errors import UserError
from identify._io import check_output_file

__all__ = [
    "COLUMNS",
    "SENSORS",
    "Record",
    "read_record",
    "write_record",
    "resample",
    "window",
    "parse_window",
]

COLUMNS = ("t_s", "roll_urad", "pitch_urad", "yaw_urad")
"""CSV header / .npz array names, in order."""
SENSORS = ("corrected", "raw-ads")
"""Allowed values of the ``sensor`` metadata key."""
_REQUIRED = ("theta_deg", "fs_hz", "sensor")
_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_.\-]*$")
_UNIFORM_REL = 1e-6
_UNIFORM_ABS_S = 1e-9
_FS_REL = 1e-6


@dataclass(frozen=True, eq=False)
class Record:
    """One attitude record (arrays are NumPy float64)."""

    t_s: np.ndarray
    """(n,) sample times [s], strictly increasing, uniform."""
    attitude_urad: np.ndarray
    """(n, 3) roll, pitch, yaw [microrad]."""
    fs_hz: float
    """Sample rate [Hz]."""
    theta_deg: float
    """Solar-array angle the record was taken at [deg]."""
    sensor: str
    """``"corrected"`` or ``"raw-ads"`` (see the module docstring)."""
    meta: dict = field(default_factory=dict)
    """Further metadata, ``str -> str`` (e.g. params, start, phase_s, noise_urad, seed)."""
    path: Path | None = None
    """File it was read from, if any."""

    def __post_init__(self):
        t = np.asarray(self.t_s, dtype=float)
        a = np.asarray(self.attitude_urad, dtype=float)
        if t.ndim != 1:
            raise ValueError(f"Record.t_s must be 1-D, got shape {t.shape}")
        if a.shape != (t.size, 3):
            raise ValueError(f"Record.attitude_urad must be ({t.size}, 3), got {a.shape}")
        if self.sensor not in SENSORS:
            raise ValueError(f"Record.sensor must be one of {SENSORS}, got {self.sensor!r}")
        fs = float(self.fs_hz)
        if not (math.isfinite(fs) and fs > 0):
            raise ValueError(f"Record.fs_hz must be a positive number [Hz], got {self.fs_hz!r}")
        theta = float(self.theta_deg)
        if not math.isfinite(theta):
            raise ValueError(f"Record.theta_deg must be finite [deg], got {self.theta_deg!r}")
        meta = {}
        for k, v in dict(self.meta).items():
            k = str(k)
            v = str(v)
            if not _KEY.match(k) or k in _REQUIRED or k in COLUMNS:
                raise ValueError(f"Record.meta: invalid or reserved key {k!r}")
            if "\n" in v or "\r" in v:
                raise ValueError(f"Record.meta[{k!r}] must be a single line")
            meta[k] = v.strip()
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "attitude_urad", a)
        object.__setattr__(self, "fs_hz", fs)
        object.__setattr__(self, "theta_deg", theta)
        object.__setattr__(self, "meta", meta)
        if self.path is not None:
            object.__setattr__(self, "path", Path(self.path))

    @property
    def n_samples(self) -> int:
        return int(self.t_s.size)

    @property
    def duration_s(self) -> float:
        """n / fs [s]."""
        return self.n_samples / self.fs_hz

    @property
    def name(self) -> str:
        """The file's path as given, or ``"<record>"`` for one built in memory."""
        return str(self.path) if self.path is not None else "<record>"

    @property
    def label(self) -> str:
        """A short label for figures: the file's name, or ``"<record>"``."""
        return self.path.name if self.path is not None else "<record>"


# --------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------


def check_writable(path) -> Path:
    """Refuse, before any work, a record path that cannot be written: a folder, a missing
    or read-only folder, an unknown suffix.

    **Raises:** [`identify.UserError`][] naming the path.
    """
    return check_output_file(path, (".csv", ".npz"), "record")


def _atomic_write(path: Path, data: bytes) -> None:
    check_writable(path)
    try:
        write_bytes_atomic(path, data)
    except OSError as e:
        raise UserError(f"{path}: cannot write the record ({e.strerror or e})") from None


def write_record(path, record: Record) -> Path:
    """Write ``record`` to ``path`` (``.csv`` or ``.npz`` by suffix), atomically.

    The file is written to a temporary file in the same folder and moved into place with
    ``os.replace``, so a reader never sees a half-written record. CSV: time with 9 decimals,
    attitude with ``%.10g`` (10 significant digits), metadata floats with ``repr``.
    Returns the path written.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".csv":
        fh = io.StringIO()
        fh.write(f"# theta_deg: {record.theta_deg!r}\n")
        fh.write(f"# fs_hz: {record.fs_hz!r}\n")
        fh.write(f"# sensor: {record.sensor}\n")
        for k, v in record.meta.items():
            fh.write(f"# {k}: {v}\n")
        fh.write(",".join(COLUMNS) + "\n")
        np.savetxt(
            fh,
            np.column_stack([record.t_s, record.attitude_urad]),
            fmt=["%.9f", "%.10g", "%.10g", "%.10g"],
            delimiter=",",
        )
        _atomic_write(path, fh.getvalue().encode("utf-8"))
    elif suffix == ".npz":
        arrays = {
            "t_s": record.t_s,
            "roll_urad": record.attitude_urad[:, 0],
            "pitch_urad": record.attitude_urad[:, 1],
            "yaw_urad": record.attitude_urad[:, 2],
            "theta_deg": np.array(record.theta_deg),
            "fs_hz": np.array(record.fs_hz),
            "sensor": np.array(record.sensor),
        }
        for k, v in record.meta.items():
            arrays[k] = np.array(v)

        buf = io.BytesIO()
        np.savez(buf, **arrays)
        _atomic_write(path, buf.getvalue())
    else:
        raise UserError(f"{path}: unknown record format {path.suffix!r}; expected .csv or .npz")
    return path


# --------------------------------------------------------------------------------------
# Resampling and windows
# --------------------------------------------------------------------------------------


def resample(record: Record, fs_hz: float) -> Record:
    """Resample to ``fs_hz`` [Hz] with an anti-alias polyphase FIR filter.

    Uses ``scipy.signal.resample_poly`` (Kaiser-windowed FIR, beta 5, cutoff at the lower of
    the two Nyquist frequencies) with ``padtype="line"`` so drift does not make edge
    transients. The rate ratio must be a fraction with a denominator <= 1000 (e.g.
    800 -> 100 Hz is 1/8). The new time column starts at the old first time.
    """
    from scipy.signal import resample_poly

    fs_new = float(fs_hz)
    if not (math.isfinite(fs_new) and fs_new > 0):
        raise UserError(f"resample: target rate must be a positive number of Hz, got {fs_hz!r}")
    ratio = fs_new / record.fs_hz
    frac = Fraction(ratio).limit_denominator(1000)
    if abs(float(frac) - ratio) > 1e-12 * ratio:
        raise UserError(
            f"{record.name}: cannot resample {record.fs_hz:g} Hz to {fs_new:g} Hz; the ratio "
            "must be a simple fraction (denominator <= 1000)"
        )
    up, down = frac.numerator, frac.denominator
    if up == down:
        return record
    att = resample_poly(record.attitude_urad, up, down, axis=0, padtype="line")
    t = record.t_s[0] + np.arange(att.shape[0]) / fs_new
    meta = dict(record.meta)
    meta["resampled_from_hz"] = repr(record.fs_hz)
    return Record(
        t_s=t,
        attitude_urad=att,
        fs_hz=fs_new,
        theta_deg=record.theta_deg,
        sensor=record.sensor,
        meta=meta,
        path=record.path,
    )


def parse_window(text: str) -> tuple[float, float]:
    """Parse ``"START:END"`` [s] into ``(start_s, end_s)``; an empty side means open.

    ``"10:90"`` -> (10.0, 90.0); ``"10:"`` -> (10.0, inf); ``":20"`` -> (-inf, 20.0).
    """
    parts = str(text).split(":")
    msg = f"window {text!r}: expected START:END in seconds, e.g. 10:90 (START < END)"
    if len(parts) != 2:
        raise UserError(msg)
    try:
        start = float(parts[0]) if parts[0].strip() else -math.inf
        end = float(parts[1]) if parts[1].strip() else math.inf
    except ValueError:
        raise UserError(msg) from None
    if math.isnan(start) or math.isnan(end) or not start < end:
        raise UserError(msg)
    return start, end


def window(record: Record, start_s: float, end_s: float) -> Record:
    """The samples with ``start_s <= t < end_s`` [s] (times as in the record, not re-zeroed).

    Sample i is kept when ``t_0 + i/fs`` lies in the window, to within 1e-6 of a sample, so
    ``window(r, 10, 20)`` of a 100-Hz record starting at 0 has exactly 1000 samples.
    """
    if not start_s < end_s:
        raise UserError(f"{record.name}: window {start_s:g}:{end_s:g} must have START < END")
    n = record.n_samples
    t0 = record.t_s[0]
    i0 = 0 if start_s == -math.inf else math.ceil((start_s - t0) * record.fs_hz - 1e-6)
    i1 = n if end_s == math.inf else math.ceil((end_s - t0) * record.fs_hz - 1e-6)
    i0, i1 = max(i0, 0), min(i1, n)
    if i1 - i0 < 2:
        raise UserError(
            f"{record.name}: window {start_s:g}:{end_s:g} s holds {max(i1 - i0, 0)} sample(s); "
            f"the record spans {t0:g} to {record.t_s[-1]:g} s"
        )
    meta = dict(record.meta)
    meta["window"] = f"{start_s:g}:{end_s:g}"
    return Record(
        t_s=record.t_s[i0:i1],
        attitude_urad=record.attitude_urad[i0:i1],
        fs_hz=record.fs_hz,
        theta_deg=record.theta_deg,
        sensor=record.sensor,
        meta=meta,
        path=record.path,
    )


STEP_PERIOD_S = 1.69
"""The motor's step period [s] (Tadikonda 1997, Eq. 14)."""
MIN_STEP_PERIODS = 3
"""Fewest step periods a record must span for its spectrum to separate the step harmonics
(resolution ``1/duration`` below a third of the step rate)."""


def require_step_resolution(record: Record, step_period_s: float = STEP_PERIOD_S) -> Record:
    """``record``, if it spans at least :data:`MIN_STEP_PERIODS` step periods.

    **Raises:** [`identify.UserError`][] naming the file, its length and what is needed.
    """
    need = MIN_STEP_PERIODS * step_period_s
    span = record.n_samples / record.fs_hz
    if span < need - 1e-9:
        raise UserError(
            f"{record.name}: {record.n_samples} samples ({span:.3g} s) is too short to resolve "
            f"the step harmonics; expected at least {MIN_STEP_PERIODS} step periods "
            f"({need:.3g} s)",
            source=record.name,
        )
    return record


def record_for_fit(
    record: Record, *, window_text: str | None = None, fs_model_hz: float | None = None
) -> Record:
    """The part of `record` a fit uses: the ``START:END`` window `window_text` [s],
    resampled to the model's rate `fs_model_hz` [Hz] (anti-alias filtered), checked to
    resolve the steps."""
    if window_text:
        record = window(record, *parse_window(window_text))
    if fs_model_hz is not None and abs(record.fs_hz - fs_model_hz) > 1e-9 * fs_model_hz:
        record = resample(record, fs_model_hz)
    return require_step_resolution(record)
