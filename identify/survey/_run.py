"""Running a survey on Dask: a local cluster of worker processes, or an existing cluster.

Each worker is a separate process (spawned, never forked: JAX must not be forked once it
has started) running one fit at a time, so the functions it compiled for the first
record are reused for the next records of the same length and rate, and the persistent
compilation cache (``FLEXJAX_CACHE_DIR``) is shared by the workers of one machine. Dask
reschedules the record of a worker that dies; the record's fit then continues from its
checkpoint (:mod:`._task`).
"""

from __future__ import annotations

import dataclasses
import logging
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .._errors import Terminated, UserError
from .._progress import ProgressMeter, silent
from ..parameters import GOES8
from ..spacecraft import parameter_set_for
from ._table import read_rows, write_table
from ._task import RecordTask, fit_record

ALLOWED_FAILURES = 2
"""How many times Dask reschedules a record whose worker died before it gives up (the
record is then a ``failed`` row, the survey goes on)."""


BLAS_THREADS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
"""The BLAS thread counts that Dask sets to 1 in its workers unless told otherwise; the
survey's local workers keep this process's (:func:`worker_env`)."""


HEARTBEAT_S = 60.0
"""Seconds without a finished record after which ``progress`` is called with no row."""


class SurveyInterrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM during a survey: the finished rows are written (``rows``); the
    fits that were running keep their checkpoints, and ``--resume`` continues."""

    def __init__(self, rows: list[dict[str, Any]], signal_name: str = "SIGINT"):
        super().__init__(signal_name)
        self.rows, self.signal_name = rows, signal_name


@dataclasses.dataclass
class SurveyRun:
    """What :func:`run_survey` returns."""

    rows: list[dict[str, Any]]
    """Every record's row (finished before and now)."""
    skipped: list[str]
    """Records whose finished rows were kept from an earlier run (``--resume``)."""
    wall_s: float
    """Wall time of this run [s], the cluster's start included."""
    workers: int
    """Workers the records were fitted on."""
    files: list[Path]
    """``survey.csv``, ``survey.json``."""


def worker_env() -> dict[str, str]:
    """Environment of the local workers: set before their first import of equinox and
    JAX (equinox's checks as NaN, so that the compiled simulation can be cached; the XLA
    flags of :mod:`flexjax.xla`; float64; this process's compilation cache).

    The BLAS thread counts (``OMP_NUM_THREADS``, ``OPENBLAS_NUM_THREADS``, ...) stay
    those of this process, as ``identify fit`` would have them: OpenBLAS sums in another
    order on one thread than on several, so the record's lines (a NumPy regression) and
    with them the fit's path and end point would differ from ``identify fit``'s in the
    last digits, and the programs that hold the lines as constants (the noise draws of
    the standard errors) would miss the compilation cache that ``identify fit`` fills.
    The BLAS work of a fit is the record's regression, once: the threads cost nothing
    worth that difference (``benchmarks/survey.py``, part ``speed``)."""
    from flexjax.xla import apply_xla_workarounds

    from .._runtime import cache_dir

    apply_xla_workarounds()
    return {
        "EQX_ON_ERROR": "nan",
        "XLA_FLAGS": os.environ["XLA_FLAGS"],
        "JAX_ENABLE_X64": "1",
        "FLEXJAX_CACHE_DIR": str(cache_dir()),
    }


def run_survey(
    tasks: Sequence[RecordTask],
    out_dir: Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    meta: dict[str, Any] | None = None,
    progress: ProgressMeter = silent,
) -> SurveyRun:
    """Fit every task's record and write ``survey.csv`` and ``survey.json`` in `out_dir`
    after each one.

    **Arguments:**

    - `tasks`: one :class:`RecordTask` per record (their folders under `out_dir`).
    - `out_dir`: the survey's folder.
    - `workers`: local worker processes (default: one per core, at most one per record).
    - `scheduler`: address of an existing Dask scheduler (``tcp://host:8786``); its
      workers must see the records and `out_dir` at the same paths.
    - `resume`: keep the finished rows of the survey in `out_dir` and fit only the rest.
    - `meta`: the survey's settings, written into ``survey.json``.
    - `progress`: a :class:`identify.ProgressMeter`: ``update(done, total, text)`` after
      each record (the text: :func:`row_text`), and after :data:`HEARTBEAT_S` without one.

    **Returns:** a :class:`SurveyRun`.

    **Raises:** [`identify.UserError`][] for an `out_dir` that already holds a survey
    (without `resume`) or a scheduler that cannot be reached; :class:`SurveyInterrupted`
    on Ctrl-C or SIGTERM, after writing the finished rows.
    """
    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    old = read_rows(out_dir)
    if old and not resume:
        raise UserError(
            f"`out_dir` {out_dir}: holds a survey already (survey.json, {len(old)} rows); "
            "continue it with `resume` or choose another `out_dir`",
            source=str(out_dir),
            field="out_dir",
        )
    rows: dict[str, dict[str, Any]] = {}
    todo: list[RecordTask] = []
    previous = {r.get("record"): r for r in old}
    for task in tasks:
        row = previous.get(task.record)
        if row is not None and row.get("status") == "ok" and row.get("key") == task.key():
            rows[task.record] = row
        else:
            todo.append(task)
    skipped = list(rows)
    meta = dict(meta or {})
    pset = parameter_set_for(tasks[0].source.params) if tasks else GOES8
    files = write_table(out_dir, list(rows.values()), meta, pset)
    if not todo:
        return SurveyRun(list(rows.values()), skipped, time.perf_counter() - t0, 0, files)

    client, cluster = _connect(scheduler, workers, len(todo))
    n_workers = (
        len(client.scheduler_info(n_workers=-1)["workers"]) if scheduler else cluster_size(cluster)
    )
    done = len(rows)
    total = len(tasks)
    futures = []
    try:
        from distributed import wait

        futures = client.map(
            fit_record,
            todo,
            key=[f"fit-{Path(t.out_dir).name}-{t.key()}" for t in todo],
            retries=0,
        )
        which = {f.key: t for f, t in zip(futures, todo)}
        pending = set(futures)
        while pending:
            try:
                finished, pending = wait(
                    list(pending), timeout=HEARTBEAT_S, return_when="FIRST_COMPLETED"
                )
            except TimeoutError:  # nothing finished for a while: say that it runs
                progress.update(done, total, "fitting ...")
                continue
            for fut in finished:
                task = which[fut.key]
                try:
                    row = fut.result()
                except Exception as e:  # the worker died ALLOWED_FAILURES + 1 times
                    row = {
                        "record": task.record,
                        "fit_dir": task.out_dir,
                        "status": "failed",
                        "error": f"{type(e).__name__}: {e}",
                    }
                # Released once read: a result kept on a worker that then dies would be
                # recomputed by Dask (the task would find its row, but need not run).
                fut.release()
                rows[task.record] = {**row, "record": task.record}
                done += 1
                files = write_table(out_dir, list(rows.values()), meta, pset)
                progress.update(done, total, row_text(row))
    except KeyboardInterrupt as e:
        for f in futures:
            f.cancel()
        write_table(out_dir, list(rows.values()), meta, pset)
        raise SurveyInterrupted(
            list(rows.values()), "SIGTERM" if isinstance(e, Terminated) else "SIGINT"
        ) from None
    finally:
        _close(client, cluster)
    return SurveyRun(list(rows.values()), skipped, time.perf_counter() - t0, n_workers, files)


def row_text(row: dict[str, Any]) -> str:
    """One record's verdict, for progress lines: its angle, misfit and adequacy, or why it
    failed."""
    name = Path(row.get("record", "?")).name
    if row.get("status") != "ok":
        return f"{name}: FAILED: {row.get('error')}"
    return (
        f"{name}: theta {row['theta_deg']:g} deg, misfit {row['misfit']:.4g}, "
        f"{'adequate' if row.get('adequate') else 'NOT adequate'}"
        + (" (kept from before)" if row.get("reused") else "")
    )


def cluster_size(cluster) -> int:
    return len(cluster.workers) if cluster is not None else 0


def _connect(scheduler: str | None, workers: int | None, n_tasks: int):
    import dask
    from distributed import Client, LocalCluster

    dask.config.set(
        {
            "distributed.scheduler.allowed-failures": ALLOWED_FAILURES,
            # JAX is running in this process: its workers are spawned, never forked.
            "distributed.worker.multiprocessing-method": "spawn",
            # Dask pins the workers' BLAS to one thread by default; they keep this
            # process's thread counts instead, as `identify fit` has them (worker_env).
            **{f"distributed.nanny.pre-spawn-environ.{k}": None for k in BLAS_THREADS},
        }
    )
    if scheduler:
        try:
            return Client(scheduler, timeout="30s"), None
        except (OSError, TimeoutError) as e:
            raise UserError(
                f"`scheduler` {scheduler}: cannot reach a Dask scheduler there ({e})",
                field="scheduler",
            ) from None
    n = workers or min(os.cpu_count() or 1, n_tasks)
    cluster = LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        dashboard_address=":0",  # any free port: several surveys may run at once
        silence_logs=logging.ERROR,
        env=worker_env(),
    )
    return Client(cluster), cluster


def _close(client, cluster) -> None:
    try:
        client.close()
        if cluster is not None:
            cluster.close()
    except Exception as e:  # closing must not hide what the survey did
        print(f"identify survey: closing the Dask cluster: {e}", file=sys.stderr)
