"""Reading and validating records (the format: :mod:`identify.records`)."""

from __future__ import annotations

import math
import warnings
import zipfile
import zlib
from collections.abc import Callable
from pathlib import Path

import numpy as np

from identify._errors import ResourceError, UserError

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


MAX_LINE_CHARS = 1 << 20
"""The longest comment or header line of a CSV record [characters]."""
MAX_NPZ_BYTES = 1 << 31
"""The most bytes the arrays of an ``.npz`` record may hold once inflated (2 GiB: 67
million samples of the four float64 columns, 23 hours at 800 Hz); checked from the
archive's directory and the arrays' headers before anything is inflated."""
MAX_NPZ_ENTRIES = 1000
"""The most entries (arrays and metadata) an ``.npz`` record may hold."""


def _read_csv(path: Path):
    """Stream the CSV record: the comment lines and the header line by line, then the
    data rows straight into one float64 array (``numpy.loadtxt`` in chunks), so that the
    memory is that of the array, not of the text. Line numbers for messages are found
    again by a second pass, only when there is something to report."""
    name = str(path)
    try:
        # utf-8-sig: a byte-order mark (spreadsheet exports) is not part of the first name.
        f = open(path, encoding="utf-8-sig", newline=None)  # noqa: SIM115 (closed below)
    except OSError as e:
        raise UserError(f"{name}: cannot read the file ({e.strerror or e})") from None
    with f:
        meta, meta_line, cols, header_line = _csv_head(name, f)
        count = [0]

        def rows():
            for line in f:
                s = line.strip()
                if s and not s.startswith("#"):
                    count[0] += 1
                    yield s

        data = None
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # "input contained no data": said below
                data = np.loadtxt(rows(), delimiter=",", dtype=np.float64, ndmin=2)
        except UnicodeDecodeError as e:
            raise UserError(f"{name}: not a UTF-8 text file ({e})") from None
        except (ValueError, OverflowError):
            data = None
        except OSError as e:
            raise UserError(f"{name}: cannot read the file ({e.strerror or e})") from None
    if data is not None and data.size == 0 and count[0] == 0:
        raise UserError(f"{name}: no data rows after the header (line {header_line})")
    if data is None or data.ndim != 2 or data.shape[1] != len(COLUMNS):
        _find_bad_cell(name, _data_lines(path, header_line))  # raises
        raise UserError(f"{name}: could not parse the data rows")  # pragma: no cover

    def where(i: int, col: int | None = None) -> str:
        s = f"{name} line {_data_line_number(path, header_line, i)}"
        return s if col is None else f"{s}, column {COLUMNS[col]!r}"

    def meta_where(key: str) -> str:
        return f"{name} line {meta_line[key]}" if key in meta_line else name

    return data[:, 0], data[:, 1:], meta, where, meta_where


def _csv_head(name: str, f):
    """The metadata comments and the header of a CSV record, read line by line from `f`
    (left at the first data row): ``(meta, meta_line, columns, header_line)``."""
    meta: dict[str, str] = {}
    meta_line: dict[str, int] = {}
    i = 0
    while True:
        try:
            line = f.readline(MAX_LINE_CHARS + 1)
        except UnicodeDecodeError as e:
            raise UserError(f"{name} line {i + 1}: not UTF-8 text ({e})") from None
        except OSError as e:
            raise UserError(f"{name}: cannot read the file ({e.strerror or e})") from None
        if not line:
            raise UserError(f"{name}: no header line; expected {','.join(COLUMNS)!r}")
        i += 1
        if len(line) > MAX_LINE_CHARS:
            raise UserError(
                f"{name} line {i}: longer than {MAX_LINE_CHARS} characters; expected "
                f"'# key: value' comments, then the header {','.join(COLUMNS)!r}"
            )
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
                            f"{name} line {i}: metadata key {key!r} given twice "
                            f"(first on line {meta_line[key]})"
                        )
                    meta[key] = value
                    meta_line[key] = i
            continue
        break
    cols = [c.strip() for c in s.split(",")]
    if all(_is_number(c) for c in cols):
        raise UserError(
            f"{name} line {i}: expected the header {','.join(COLUMNS)!r} before "
            "the data, got a data row"
        )
    if tuple(cols) != COLUMNS:
        missing = [c for c in COLUMNS if c not in cols]
        extra = [c for c in cols if c not in COLUMNS]
        detail = []
        if missing:
            detail.append("missing column(s) " + ", ".join(repr(c) for c in missing))
        if extra:
            shown = ", ".join(repr(c[:40]) for c in extra[:5])
            detail.append(f"unexpected column(s) {shown}" + (" ..." if len(extra) > 5 else ""))
        if not detail:
            detail.append("columns in the wrong order or repeated")
        raise UserError(
            f"{name} line {i}: header must be {','.join(COLUMNS)!r}; " + "; ".join(detail)
        )
    return meta, meta_line, cols, i


def _data_lines(path: Path, header_line: int):
    """``(line number, stripped text)`` of every data row after the header (second pass)."""
    with open(path, encoding="utf-8-sig", errors="replace") as f:
        for i, line in enumerate(f, start=1):
            if i <= header_line:
                continue
            s = line.strip()
            if s and not s.startswith("#"):
                yield i, s


def _data_line_number(path: Path, header_line: int, row: int) -> int:
    for k, (i, _) in enumerate(_data_lines(path, header_line)):
        if k == row:
            return i
    return -1  # pragma: no cover - the row was read in the first pass


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _find_bad_cell(name, lines):
    for ln, s in lines:
        cells = [c.strip() for c in s.split("#", 1)[0].split(",")]
        if len(cells) != len(COLUMNS):
            raise UserError(
                f"{name} line {ln}: expected {len(COLUMNS)} comma-separated values "
                f"({','.join(COLUMNS)}), got {len(cells)}"
            )
        for c, col in zip(cells, COLUMNS, strict=True):
            try:
                float(c)
                ok = "_" not in c  # Python's float() takes 1_000; numpy does not
            except ValueError:
                ok = False
            if not ok:
                raise UserError(f"{name} line {ln}, column {col!r}: {c[:40]!r} is not a number")


def _read_npz(path: Path):
    """Read an ``.npz`` record without trusting it: the archive's directory and each
    array's ``.npy`` header are checked (entry names, compression, declared sizes, no
    overlapping entries, dtypes, shapes, and a header's element count against the bytes
    its entry holds) before any array is allocated or inflated (:data:`MAX_NPZ_BYTES`)."""
    name = str(path)
    try:
        zf = zipfile.ZipFile(path)
    except NotImplementedError as e:  # zipfile: a later zip version, encryption
        raise UserError(
            f"{name}: not a readable .npz file ({e}); an .npz is the plain zip archive "
            "numpy.savez writes"
        ) from None
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as e:
        if isinstance(e, OSError) and not isinstance(e, zipfile.BadZipFile):
            raise UserError(f"{name}: cannot read the file ({e.strerror or e})") from None
        raise UserError(
            f"{name}: not a .npz file (an .npz is a zip archive of NumPy arrays, written by "
            "numpy.savez); for a text record use the .csv suffix"
        ) from None
    with zf:
        infos = _npz_directory(name, zf, path.stat().st_size)
        headers, entries = {}, {}
        try:
            # Every header first: the lengths must agree before any array is inflated.
            for key, info in infos.items():
                headers[key] = _npz_header(name, zf, key, info)
            n = headers[COLUMNS[0]][0][0]
            for col in COLUMNS[1:]:
                m = headers[col][0][0]
                if m != n:
                    raise UserError(
                        f"{name}: array {col!r} has {m} samples but 't_s' has {n}; "
                        "all arrays must have the same length"
                    )
            for key, info in infos.items():
                entries[key] = _npz_data(name, zf, key, info, *headers[key])
        except (
            zipfile.BadZipFile,
            OSError,
            EOFError,
            ValueError,
            zlib.error,
            NotImplementedError,  # zipfile: a later zip version, encryption
        ) as e:
            if isinstance(e, UserError):
                raise
            raise UserError(
                f"{name}: not a readable .npz file ({e}); an .npz is the plain zip archive "
                "numpy.savez writes"
            ) from None
    arrays = [entries[col] for col in COLUMNS]
    meta = {}
    for k, v in entries.items():
        if k in COLUMNS:
            continue
        meta[k] = str(v.item()).strip()

    def where(i: int, col: int | None = None) -> str:
        return f"{name}: {COLUMNS[0 if col is None else col]}[{i}]"

    def meta_where(key: str) -> str:
        return f"{name}: entry {key!r}"

    return arrays[0], np.column_stack(arrays[1:]), meta, where, meta_where


def _npz_directory(name: str, zf: zipfile.ZipFile, file_size: int) -> dict[str, zipfile.ZipInfo]:
    """The entries of the archive by array name, checked from its directory alone."""
    infos = zf.infolist()
    if len(infos) > MAX_NPZ_ENTRIES:
        raise UserError(
            f"{name}: {len(infos)} entries; an .npz record holds at most {MAX_NPZ_ENTRIES}"
        )
    out: dict[str, zipfile.ZipInfo] = {}
    total = 0
    spans = []
    for info in infos:
        key = info.filename.removesuffix(".npy")
        if key == info.filename or not key or "/" in key:
            raise UserError(
                f"{name}: entry {info.filename[:60]!r} is not a NumPy array (.npy) of an "
                ".npz record"
            )
        if key in out:
            raise UserError(f"{name}: entry {key!r} given twice")
        if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
            raise UserError(
                f"{name}: entry {key!r}: compression method {info.compress_type} is not one "
                "numpy.savez writes (stored or deflated)"
            )
        if info.flag_bits & 0x1:
            raise UserError(f"{name}: entry {key!r} is encrypted")
        total += info.file_size
        if total > MAX_NPZ_BYTES:
            raise ResourceError(
                f"{name}: the arrays hold more than {MAX_NPZ_BYTES / 2**30:g} GiB once "
                "inflated, more than a record may; split the record",
                source=name,
            )
        if info.compress_type == zipfile.ZIP_STORED and info.compress_size != info.file_size:
            raise UserError(f"{name}: entry {key!r}: stored size disagrees with its size")
        if info.header_offset + info.compress_size > file_size:
            raise UserError(f"{name}: entry {key!r} reaches past the end of the file")
        spans.append(
            (
                info.header_offset,
                info.header_offset + 30 + len(info.filename) + info.compress_size,
                key,
            )
        )
        out[key] = info
    spans.sort()
    for (_, a1, ka), (b0, _, kb) in zip(spans, spans[1:]):
        if b0 < a1:
            raise UserError(
                f"{name}: entries {ka!r} and {kb!r} overlap in the file (a zip bomb's trick)"
            )
    for col in COLUMNS:
        if col not in out:
            raise UserError(f"{name}: missing array {col!r}; expected arrays {', '.join(COLUMNS)}")
    return out


def _npz_header(name: str, zf: zipfile.ZipFile, key: str, info: zipfile.ZipInfo):
    """``(shape, dtype, offset)`` of one array of the archive, from its ``.npy`` header
    alone, checked against what a record's array or metadata entry may be and against
    the bytes its entry holds."""
    fmt = np.lib.format
    with zf.open(info) as f:
        version = fmt.read_magic(f)
        if version == (1, 0):
            shape, fortran, dtype = fmt.read_array_header_1_0(f, max_header_size=10000)
        elif version == (2, 0):
            shape, fortran, dtype = fmt.read_array_header_2_0(f, max_header_size=10000)
        else:
            raise UserError(f"{name}: entry {key!r}: unsupported .npy version {version}")
        is_column = key in COLUMNS
        if is_column:
            if len(shape) != 1:
                raise UserError(f"{name}: array {key!r} must be 1-D, got shape {shape}")
            if dtype.kind not in "iuf" or dtype.fields is not None or dtype.subdtype:
                raise UserError(f"{name}: array {key!r} must be real numbers, got dtype {dtype}")
        else:
            if len(shape) != 0:
                raise UserError(
                    f"{name}: metadata entry {key!r} must be a scalar, got shape {shape}"
                )
            if dtype.kind not in "biufUS" or dtype.fields is not None or dtype.subdtype:
                raise UserError(
                    f"{name}: metadata entry {key!r} must be a number or a string, got "
                    f"dtype {dtype}"
                )
        count = math.prod(shape)
        nbytes = count * dtype.itemsize
        held = info.file_size - f.tell()
        if nbytes != held:
            raise UserError(
                f"{name}: entry {key!r}: its header claims shape {shape} of {dtype} "
                f"({nbytes} bytes), but the entry holds {held} bytes"
            )
        return shape, dtype, f.tell()


def _npz_data(name, zf, key, info, shape, dtype, offset) -> np.ndarray:
    """The array of one entry whose header :func:`_npz_header` checked: exactly its bytes."""
    count = math.prod(shape)
    nbytes = count * dtype.itemsize
    with zf.open(info) as f:
        f.read(offset)
        buf = f.read(nbytes)
        if len(buf) != nbytes:
            raise UserError(f"{name}: entry {key!r}: truncated ({len(buf)} of {nbytes} bytes)")
    a = np.frombuffer(buf, dtype=dtype, count=count)
    if key in COLUMNS:
        return a.astype(np.float64)
    return a.reshape(shape)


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
    # A NaN attitude value marks its sample missing (a dropout, identify.records._record);
    # a NaN time and an infinity anywhere are errors.
    bad = ~np.isfinite(values)
    bad[:, 1:] &= ~np.isnan(values[:, 1:])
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
    # Plus the float64 rounding of the stamps themselves: two ulps of the largest |t|
    # (1.2e-7 s per step at Unix epoch seconds, t ~ 1e9 s).
    tol = _UNIFORM_REL * med + _UNIFORM_ABS_S + 2 * float(np.spacing(np.abs(t).max()))
    # A gap in the time stamps is a whole number k of steps, to within k tolerances.
    steps = np.maximum(np.rint(dt / med), 1.0)
    off = np.flatnonzero(np.abs(dt - steps * med) > steps * tol)
    if off.size:
        i = int(off[0]) + 1
        if steps[i - 1] == 1:
            raise UserError(
                f"{where(i, 0)}: time step {dt[i - 1]:.9g} s differs from the median step "
                f"{med:.9g} s; samples must be uniformly spaced "
                f"(|dt - median dt| <= 1e-6 * median dt + 1e-9 s + 2 ulp of |t|)"
            )
        raise UserError(
            f"{where(i, 0)}: time step {dt[i - 1]:.9g} s is not a whole number of median "
            f"steps ({med:.9g} s); a gap in the time stamps must skip whole samples "
            f"(to within 1e-6 * median dt + 1e-9 s per step)"
        )
    index = np.concatenate([[0], np.cumsum(steps)]).astype(np.int64)
    n_grid = int(index[-1]) + 1
    if n_grid > 10 * n + 1_000_000:
        raise UserError(
            f"{name}: the time stamps' gaps leave {n} samples on a grid of {n_grid}; "
            "split the record at its long gaps"
        )
    mean_dt = (t[-1] - t[0]) / (n_grid - 1)
    if abs(fs * mean_dt - 1.0) > _FS_REL:
        raise UserError(
            f"{meta_where('fs_hz')}: fs_hz = {fs:g} disagrees with the time column, which is "
            f"sampled at {1.0 / mean_dt:.9g} Hz (mean step {mean_dt:.9g} s)"
        )
    if n_grid > n:
        # Missing time stamps: their samples on the grid, marked missing (NaN rows).
        t = np.interp(np.arange(n_grid), index, t)
        full = np.full((n_grid, 3), np.nan)
        full[index] = att
        att = full
    if np.isnan(att).any(axis=1).all():
        raise UserError(f"{name}: every sample is missing (NaN); no data to use")
    extra = {k: v for k, v in meta.items() if k not in _REQUIRED}
    return Record(
        t_s=t, attitude_urad=att, fs_hz=fs, theta_deg=theta, sensor=sensor, meta=extra, path=path
    )
