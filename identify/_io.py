"""Files at the edge of the application.

- Writing what other tools read: strict JSON (RFC 8259: no ``NaN``/``Infinity``) and CSV,
  each written atomically (:func:`write_json_atomic`, :func:`write_csv_atomic`).
- Reading JSON that a person or another program may have damaged: :func:`read_json`
  (strict JSON, a size limit) and :class:`Fields`, which checks each field's type and
  range and names the file, the field and what was expected in its
  [`identify.UserError`][].
- Output folders: :func:`check_writable` (a probe file, right for root too, for whom
  permission bits do not apply) and :class:`OutputLock`, one run per output folder.
"""

from __future__ import annotations

import contextlib
import csv
import errno
import io
import json
import math
import os
import socket
import sys
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from flexjax._spacecraft_file import write_bytes_atomic, write_text_atomic
from flexjax._toml import dumps_toml

from ._errors import UserError

__all__ = [
    "Fields",
    "OutputLock",
    "check_output_file",
    "check_writable",
    "dumps_toml",
    "probe_write",
    "read_json",
    "strict",
    "write_bytes_atomic",
    "write_csv_atomic",
    "write_json_atomic",
    "write_text_atomic",
]

MAX_JSON_BYTES = 1 << 30
"""The largest JSON file :func:`read_json` reads [bytes] (a checkpoint of the Welch loss
with 13 free parameters holds a Jacobian of some megabytes)."""


def strict(obj: Any) -> Any:
    """``obj`` with every non-finite float replaced by ``None`` (JSON ``null``) and NumPy
    scalars and arrays turned into Python numbers and lists."""
    if isinstance(obj, dict):
        return {str(k): strict(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [strict(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return strict(obj.tolist())
    if isinstance(obj, np.generic):
        return strict(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def write_json_atomic(path: Path, obj: Any) -> None:
    """Write ``obj`` as strict JSON (RFC 8259: non-finite numbers become ``null``)."""
    write_text_atomic(Path(path), json.dumps(strict(obj), indent=2, allow_nan=False) + "\n")


def write_csv_atomic(
    path: Path,
    columns: Sequence[str],
    rows: Iterable[Mapping[str, Any]],
    *,
    comments: Iterable[str] = (),
) -> None:
    """Write `rows` as CSV with the header `columns` (cells of other keys are left out),
    after ``# `` comment lines; ``None`` and non-finite floats are empty cells, floats are
    written in full precision (``repr``)."""

    def cell(v):
        if v is None:
            return ""
        if isinstance(v, np.generic):
            v = v.item()
        if isinstance(v, float):
            return repr(v) if math.isfinite(v) else ""
        return v

    buf = io.StringIO()
    for line in comments:
        buf.write(f"# {line}\n")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([cell(r.get(c)) for c in columns])
    write_text_atomic(Path(path), buf.getvalue())


# ---- reading JSON


def read_json(path, what: str, *, max_bytes: int = MAX_JSON_BYTES) -> Any:
    """The strict JSON document in `path` (`what` names it in messages, e.g. ``checkpoint``).

    **Raises:** [`identify.UserError`][] naming the file for a missing, unreadable, too
    large or malformed file, and for ``NaN``/``Infinity``, which RFC 8259 does not have.
    """
    p = Path(path)
    try:
        size = p.stat().st_size
        if size > max_bytes:
            raise UserError(
                f"{p}: {size} bytes, more than a {what} can hold ({max_bytes} bytes)",
                source=str(p),
            )
        text = p.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise UserError(f"{p}: no such file", source=str(p)) from None
    except IsADirectoryError:
        raise UserError(f"{p}: is a folder; expected a {what} (JSON)", source=str(p)) from None
    except (OSError, UnicodeDecodeError) as e:
        raise UserError(f"{p}: cannot read the {what} ({e})", source=str(p)) from None

    def refuse(constant):
        raise ValueError(f"{constant} is not JSON (RFC 8259 has no non-finite numbers)")

    def finite_float(text):
        x = float(text)
        if not math.isfinite(x):
            raise ValueError(f"number {text[:20]!r} is out of the float64 range")
        return x

    try:
        return json.loads(text, parse_constant=refuse, parse_float=finite_float)
    except RecursionError:
        raise UserError(f"{p}: not a {what}: nested too deeply", source=str(p)) from None
    except ValueError as e:  # json.JSONDecodeError, and int's digit limit
        raise UserError(f"{p}: not a readable {what} (JSON: {e})", source=str(p)) from None


def _finite(x: int | float) -> bool:
    try:
        return math.isfinite(x)
    except OverflowError:  # an int beyond the float64 range
        return False


def _kind(v) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return repr(v).lower()
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, str):
        return repr(v) if len(v) <= 40 else repr(v[:40] + "...")
    return {dict: "an object", list: "a list"}.get(type(v), type(v).__name__)


class Fields:
    """Checked access to the fields of a parsed JSON document.

    Each method returns the value of ``obj[key]`` when it has the type and range asked
    for, else raises [`identify.UserError`][] with ``source`` the file and ``field`` its
    dotted path (``optimiser.mu``, ``history[3].objective``), and a message that says what
    was expected and what was found.
    """

    def __init__(self, source: Path | str, what: str):
        self.source, self.what = str(source), what

    def fail(self, field: str, expected: str, got: Any = ..., hint: str = "") -> UserError:
        found = "" if got is ... else f", got {_kind(got)}"
        return UserError(
            f"{self.source}: field {field!r}: expected {expected}{found}"
            + (f"; {hint}" if hint else ""),
            source=self.source,
            field=field,
        )

    def get(self, obj: Mapping, key: str, field: str):
        if key not in obj:
            raise UserError(
                f"{self.source}: field {field!r} is missing from the {self.what}",
                source=self.source,
                field=field,
            )
        return obj[key]

    def mapping(self, obj, key, field=None, *, nullable=False) -> dict | None:
        field = field or key
        v = self.get(obj, key, field)
        if v is None and nullable:
            return None
        if not isinstance(v, dict):
            raise self.fail(field, "an object" + (" or null" if nullable else ""), v)
        return v

    def number(
        self,
        obj,
        key,
        field=None,
        *,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
        integer: bool = False,
        nullable: bool = False,
    ) -> float | int | None:
        field = field or key
        v = self.get(obj, key, field)
        return self.check_number(
            v, field, lo=lo, hi=hi, lo_open=lo_open, integer=integer, nullable=nullable
        )

    def check_number(
        self, v, field, *, lo=None, hi=None, lo_open=False, integer=False, nullable=False
    ):
        if v is None and nullable:
            return None
        kind = "an integer" if integer else "a number"
        ok_type = isinstance(v, int) if integer else isinstance(v, int | float)
        if isinstance(v, bool) or not ok_type or not _finite(v):
            raise self.fail(field, kind + (" or null" if nullable else ""), v)
        if lo is not None and (v <= lo if lo_open else v < lo):
            raise self.fail(field, f"{kind} {'>' if lo_open else '>='} {lo:g}", v)
        if hi is not None and v > hi:
            raise self.fail(field, f"{kind} <= {hi:g}", v)
        return v

    def string(self, obj, key, field=None, *, choices=None, nullable=False) -> str | None:
        field = field or key
        v = self.get(obj, key, field)
        if v is None and nullable:
            return None
        if not isinstance(v, str):
            raise self.fail(field, "a string" + (" or null" if nullable else ""), v)
        if choices is not None and v not in choices:
            raise self.fail(field, "one of " + ", ".join(repr(c) for c in choices), v)
        return v

    def boolean(self, obj, key, field=None, *, nullable=False) -> bool | None:
        field = field or key
        v = self.get(obj, key, field)
        if v is None and nullable:
            return None
        if not isinstance(v, bool):
            raise self.fail(field, "true or false" + (" or null" if nullable else ""), v)
        return v

    def array(
        self, obj, key, field=None, *, shape: tuple[int | None, ...], lo=None, hi=None
    ) -> np.ndarray:
        """A list (of lists) of finite numbers of `shape` (``None``: any length) as float64."""
        field = field or key
        v = self.get(obj, key, field)
        return self.check_array(v, field, shape=shape, lo=lo, hi=hi)

    def check_array(self, v, field, *, shape, lo=None, hi=None) -> np.ndarray:
        want = " x ".join("N" if s is None else str(s) for s in shape)
        expected = f"a list of {want} finite numbers" if len(shape) == 1 else f"{want} numbers"

        def walk(x, depth):
            if depth == len(shape):
                if isinstance(x, bool) or not isinstance(x, int | float) or not _finite(x):
                    raise self.fail(field, expected, x)
                return
            if not isinstance(x, list):
                raise self.fail(field, expected, x)
            if shape[depth] is not None and len(x) != shape[depth]:
                raise self.fail(field, f"{expected} (length {shape[depth]})", f"length {len(x)}")
            for y in x:
                walk(y, depth + 1)

        walk(v, 0)
        a = np.asarray(v, dtype=np.float64)
        if a.ndim != len(shape):  # an empty list
            a = a.reshape((0, *(s or 0 for s in shape[1:])))
        if lo is not None and a.size and a.min() < lo:
            raise self.fail(field, f"values >= {lo:g}", float(a.min()))
        if hi is not None and a.size and a.max() > hi:
            raise self.fail(field, f"values <= {hi:g}", float(a.max()))
        return a


# ---- output folders and files


def probe_write(folder: Path) -> OSError | None:
    """Create and remove a file in `folder`: ``None`` if that worked, else the error.

    What root may write is not what the permission bits say (``os.access`` says yes to
    root for any folder); a file actually created is the test that holds for everyone,
    and it fails on a read-only file system, in ``/proc`` or under a regular file."""
    try:
        fd, name = tempfile.mkstemp(prefix=".write-test-", dir=folder)
    except OSError as e:
        return e
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(name)
    return None


def check_writable(folder, label: str) -> Path:
    """Refuse a folder in which no file can be created; `label` starts the message (the
    flag and its value, e.g. ``--out runs/x``).

    **Raises:** [`identify.UserError`][] naming the folder and the system's reason.
    """
    folder = Path(folder)
    err = probe_write(folder)
    if err is not None:
        raise UserError(
            f"{label}: folder {str(folder)!r} is not writable ({err.strerror or err})",
            source=str(folder),
        )
    return folder


def check_output_file(path, suffixes: tuple[str, ...], what: str) -> Path:
    """Refuse, before any work, an output file that cannot be written: a folder, an
    unknown suffix, a missing folder or one in which no file can be created.

    **Raises:** [`identify.UserError`][] naming the path and what was expected.
    """
    path = Path(path)
    expected = " or ".join(suffixes)
    if path.is_dir():
        raise UserError(f"{path}: is a folder; expected a {what} file name ({expected})")
    if path.suffix.lower() not in suffixes:
        raise UserError(f"{path}: unknown {what} format {path.suffix!r}; expected {expected}")
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise UserError(f"{path}: folder {str(folder)!r} does not exist")
    check_writable(folder, str(path))
    return path


LOCK_FILE = ".identify.lock"
"""The lock of an output folder (:class:`OutputLock`), removed when its run ends."""


class OutputLock:
    """One run per output folder: the lock file :data:`LOCK_FILE` in it, held from
    :meth:`acquire` (or ``with``) to :meth:`release`.

    The lock is an exclusive ``flock`` on the file, which the kernel drops with the
    process however it ends, so a lock left by a killed run is free. The file holds the
    holder's PID, host, command and start; where the file system has no ``flock``, that
    PID decides: a lock of a process that no longer runs on this host is stale and taken
    over.

    **Arguments:**

    - `folder`: the output folder (it must exist).
    - `command`: what holds it, for the message of a refused run (e.g. ``identify fit``).
    - `field`: the setting that named the folder, for the message (default ``out_dir``).
    """

    def __init__(self, folder, command: str, *, field: str = "out_dir"):
        self.folder, self.command, self.field = Path(folder), command, field
        self.path = self.folder / LOCK_FILE
        self._fd: int | None = None

    def __enter__(self) -> OutputLock:
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def acquire(self) -> None:
        """Take the lock.

        **Raises:** [`identify.UserError`][] naming the run that holds it.
        """
        import fcntl

        for _ in range(100):
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as e:
                raise UserError(
                    f"`{self.field}` {self.folder}: cannot create its lock file "
                    f"({e.strerror or e})",
                    source=str(self.folder),
                    field=self.field,
                ) from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _holder_text(fd)
                os.close(fd)
                raise self._refusal(holder) from None
            except OSError as e:
                if e.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL):
                    os.close(fd)
                    raise
                # No flock on this file system: the PID in the file decides.
                holder = _holder(fd)
                if holder is not None and _alive(holder) and holder.get("pid") != os.getpid():
                    os.close(fd)
                    raise self._refusal(_describe(holder)) from None
            # The file locked must still be the one at the path: a run that ended
            # between our open and our flock removed it, and a third run may hold a new one.
            try:
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                self._fd = fd
                break
            os.close(fd)
        else:  # pragma: no cover - a lock file replaced a hundred times in a row
            raise self._refusal("a lock file that keeps changing")
        me = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "command": self.command,
            "argv": sys.argv[1:],
            "started_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        }
        os.ftruncate(self._fd, 0)
        os.pwrite(self._fd, (json.dumps(me) + "\n").encode(), 0)

    def release(self) -> None:
        """Give the lock back and remove its file (idempotent)."""
        fd, self._fd = self._fd, None
        if fd is None:
            return
        with contextlib.suppress(OSError):
            os.unlink(self.path)
        os.close(fd)

    def _refusal(self, holder: str) -> UserError:
        return UserError(
            f"`{self.field}` {self.folder}: in use by another run ({holder}); wait for it to "
            f"end or choose another `{self.field}`",
            source=str(self.folder),
            field=self.field,
        )


def _holder(fd: int) -> dict | None:
    try:
        data = json.loads(os.pread(fd, 4096, 0).decode("utf-8", "replace"))
    except (OSError, ValueError, RecursionError):
        return None
    return data if isinstance(data, dict) else None


def _describe(h: dict) -> str:
    parts = []
    cmd = h.get("command")
    if isinstance(cmd, str):
        parts.append(cmd[:80])
    pid, host = h.get("pid"), h.get("host")
    if isinstance(pid, int):
        parts.append(f"PID {pid}" + (f" on {host[:80]}" if isinstance(host, str) else ""))
    started = h.get("started_utc")
    if isinstance(started, str):
        parts.append(f"since {started[:40]}")
    return ", ".join(parts) or "a run that left no details"


def _holder_text(fd: int) -> str:
    h = _holder(fd)
    return _describe(h) if h is not None else "a run that is starting"


def _alive(h: dict) -> bool:
    pid, host = h.get("pid"), h.get("host")
    if not isinstance(pid, int) or isinstance(pid, bool) or pid <= 0:
        return False
    if host != socket.gethostname():
        return True  # another host's process: cannot be checked, so not stale
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OverflowError:
        return False
    return True
