"""Writing records, atomically."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from identify._errors import UserError
from identify._io import check_output_file

from .._io import write_bytes_atomic
from ._record import COLUMNS, Record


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
