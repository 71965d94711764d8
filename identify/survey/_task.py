"""One record of a survey: the fit a worker runs, and the row it returns.

A task is a plain, picklable description (:class:`identify.fit.RecordSource` and
:class:`identify.fit.FitOptions`), so that Dask can send it to a worker process on this
machine or another. The worker fits the record at the angle in its header with
:func:`identify.fit.fit_record`, exactly as ``identify fit`` does, into the record's own
folder, and returns one row (:data:`identify.survey.COLUMNS`). A task is idempotent: a
record whose folder already holds the finished row of the same task (same record bytes,
same options) is not fitted again, and a fit that was cut off (a killed worker, a killed
survey) continues from its last checkpoint.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import socket
import time
import traceback
from pathlib import Path
from typing import Any

from .._errors import FitFailed, UserError
from .._io import read_json, write_json_atomic
from ..fit import FitOptions, RecordSource

ROW_FILE = "row.json"
"""The finished row of a record, in its folder: the survey's record that it is done."""
ATTEMPTS_FILE = "attempts.log"
"""A line per start of a record's fit (``start`` from scratch or ``resume`` from its
checkpoint) and per finished fit (``done``), with the UTC time and the worker: how often a
record was fitted, and from where."""


@dataclasses.dataclass(frozen=True)
class RecordTask:
    """The fit of one record of a survey.

    **Arguments:**

    - `source`: the record and model (:class:`identify.fit.RecordSource`; its files are
      read on the worker: a cluster needs a shared file system).
    - `out_dir`: the record's own folder (``fit.json``, ``checkpoint.json``, figures, ``row.json``).
    - `options`: the fit's settings; the array angle is the record's (its header).
    - `plots`: write the fit's figures.
    """

    source: RecordSource
    out_dir: str
    options: FitOptions
    plots: bool = True

    @property
    def record(self) -> str:
        return self.source.record

    def key(self) -> str:
        """What makes two tasks the same fit: the bytes of the record and of the model
        and start files, and every setting."""
        src = self.source
        h = hashlib.sha256()
        h.update(Path(src.record).read_bytes())
        opts = dataclasses.replace(self.options, theta_deg=None)
        settings = [_canonical(opts), src.window, repr(float(src.fs_model_hz)), src.params]
        h.update(json.dumps(settings, sort_keys=True).encode())
        for extra in (src.start, None if src.params in ("nominal", "table5") else src.params):
            if extra:
                h.update(Path(extra).read_bytes())
        return h.hexdigest()[:16]


def _canonical(obj):
    """Settings as plain JSON values, the same in every process (an equinox repr is not:
    it leaves out defaults and wraps lines at the terminal's width)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        fields = {f.name: _canonical(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
        return {"__type__": type(obj).__qualname__, **fields}
    if isinstance(obj, list | tuple):
        return [_canonical(v) for v in obj]
    if isinstance(obj, dict):
        return {str(k): _canonical(v) for k, v in obj.items()}
    if isinstance(obj, float):
        return repr(obj)
    if obj is None or isinstance(obj, bool | int | str):
        return obj
    return f"{type(obj).__qualname__}:{obj!r}"


def finished_row(task: RecordTask) -> dict[str, Any] | None:
    """The row in `task`'s folder if it is the finished row of this very task, else ``None``."""
    p = Path(task.out_dir) / ROW_FILE
    if not p.exists():
        return None
    try:
        row = read_json(p, "survey row")
        ok = isinstance(row, dict) and row.get("status") == "ok"
        return row if ok and row.get("key") == task.key() else None
    except (OSError, UserError):  # damaged: the record is fitted again
        return None


def worker_setup() -> None:
    """What a fresh worker process needs before its first JAX computation: the XLA flags,
    float64 and the persistent compilation cache (idempotent)."""
    os.environ.setdefault("EQX_ON_ERROR", "nan")
    from flexjax.xla import apply_xla_workarounds

    from .._runtime import setup_jax

    apply_xla_workarounds()
    setup_jax()


def fit_record(task: RecordTask) -> dict[str, Any]:
    """Fit `task`'s record and return its row; a failure is a row too (``status`` and
    ``error`` say what happened), so one bad record stops nothing. Runs on a worker."""
    worker_setup()
    t0 = time.perf_counter()
    base_row = {"record": task.record, "fit_dir": task.out_dir, "worker": _worker_name()}
    try:
        done = finished_row(task)
        if done is not None:  # this very fit, finished before (the paths may be new)
            return {**done, "reused": True, "record": task.record, "fit_dir": task.out_dir}
        row = _fit(task)
    except (UserError, FitFailed) as e:
        row = {**base_row, "status": "failed", "error": str(e)}
    except Exception as e:  # a bug or a crash of the model: the row keeps the traceback's end
        tb = traceback.format_exception_only(type(e), e)[-1].strip()
        row = {**base_row, "status": "failed", "error": f"{type(e).__name__}: {tb}"}
    from datetime import UTC, datetime

    row = {
        **base_row,
        **row,
        "wall_s": time.perf_counter() - t0,
        "finished_utc": datetime.now(UTC).isoformat(timespec="seconds"),
    }
    try:
        row["key"] = task.key()
    except OSError:
        row["key"] = None
    if row["status"] == "ok":
        write_json_atomic(Path(task.out_dir) / ROW_FILE, row)
        _log_attempt(Path(task.out_dir), "done")
    return row


def _fit(task: RecordTask) -> dict[str, Any]:
    from ..fit import fit_record, prepare_output_dir

    out = Path(task.out_dir)
    prepare_output_dir(out)
    # A checkpoint of this very fit continues; one of other settings (a survey resumed
    # with new options) or a damaged one is set aside, and the record is fitted afresh.
    _, result, _ = fit_record(
        task.source,
        task.options,
        out,
        resume=None,
        plots=task.plots,
        on_start=lambda resumed: _log_attempt(out, "resume" if resumed else "start"),
    )
    return row_of(result, resumed=result.resumed)


def row_of(result, *, resumed: bool = False) -> dict[str, Any]:
    """The survey row of an :class:`identify.fit.FitResult`: the angle, every parameter
    with its standard error and whether it is identifiable, and the fit's verdicts."""
    unc = result.uncertainty
    row: dict[str, Any] = {
        "status": "ok",
        "theta_deg": result.theta_deg,
        "misfit": result.final_misfit,
        "initial_misfit": result.initial_misfit,
        "adequate": unc.adequate,
        "converged": result.converged,
        "stop_reason": result.stop_reason,
        "resumed": resumed,
    }
    for n in result.parameter_set.names:
        row[n] = result.parameters[n]
        row[f"{n}_se"] = unc.standard_errors.get(n)
        row[f"{n}_identifiable"] = n in unc.identifiable
    row["error"] = None
    return row


def _log_attempt(out: Path, what: str) -> None:
    from datetime import UTC, datetime

    stamp = datetime.now(UTC).isoformat(timespec="seconds")
    with open(out / ATTEMPTS_FILE, "a") as f:
        f.write(f"{what} {stamp} {_worker_name()}\n")


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return f"{socket.gethostname()}:{get_worker().name}"
    except (ImportError, ValueError):
        return f"{socket.gethostname()}:{os.getpid()}"
