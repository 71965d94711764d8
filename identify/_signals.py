"""SIGINT and SIGTERM in an ``identify`` process: the process ends within about a second
of the signal, with exit code 130 or 143, whatever it is doing.

Python runs a signal handler only when the main thread executes Python code. A compiled
JAX program (an XLA compilation or a long simulation) keeps the main thread in C++ for
minutes, and a ``KeyboardInterrupt`` raised inside a garbage-collector callback is only
printed and dropped. Three things make a signal act anyway:

- :func:`install`, called by :func:`identify.cli.main` before JAX is imported, routes
  every signal, as soon as the kernel delivers it, through a wake-up pipe to a watcher
  thread, which does not need the main thread;
- inside an :func:`interruptible` region (a fit, a sweep, a survey: work that writes what
  it has when interrupted) the Python handler raises ``KeyboardInterrupt``, or
  [`identify.Terminated`][] for SIGTERM, and the watcher ends the process with
  ``os._exit`` :data:`GRACE_S` after the signal if the main thread has not ended it by
  then. Elsewhere, and on a second signal, the watcher ends the process at once. It never
  lets the interpreter shut down while XLA's threads run (which can crash the process);
- :func:`call_interruptibly` runs a long compiled call in a worker thread while the main
  thread waits in Python, so that the handler runs at once and the unwinding starts
  within milliseconds.

Outside a process set up by :func:`install` (a notebook, a test calling
``identify.cli.main([...])``) nothing changes: :func:`call_interruptibly` calls its
function directly.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time

GRACE_S = 1.0
"""Seconds the main thread has, after the first signal, to unwind and write what it had
computed (a fit's best point) before the watcher ends the process."""

EXIT_CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}
WORKER_THREAD_NAME = "identify-compiled-call"


class _State:
    owner: int | None = None  # pid of the process that installed the handlers
    command = "identify"
    signum: int | None = None  # the first signal received
    armed = 0  # depth of interruptible() regions: the handler raises there
    raised = False  # the handler has raised in the main thread
    done = False  # the command has returned: exit at once on a signal
    reported = False  # a line about the interruption has been printed
    lock = threading.Lock()


def installed() -> bool:
    """:func:`install` has run in this process."""
    return _State.owner == os.getpid()


def received() -> int | None:
    """The first signal this process received (``signal.SIGINT`` or ``SIGTERM``), or None."""
    return _State.signum if installed() else None


def exit_code() -> int | None:
    """130 after SIGINT, 143 after SIGTERM, None without a signal."""
    s = received()
    return None if s is None else EXIT_CODES[s]


def set_command(name: str) -> None:
    """The sub-command named in the watcher's message."""
    _State.command = f"identify {name}"


def mark_reported() -> None:
    """The interruption has been reported (the watcher prints no line of its own)."""
    _State.reported = True


def mark_done() -> None:
    """The command has returned; a signal from now on ends the process at once."""
    _State.done = True


def install() -> None:
    """Install the handlers and the watcher (main thread only; once per process)."""
    if installed() or threading.current_thread() is not threading.main_thread():
        return
    r, w = os.pipe()
    os.set_blocking(w, False)
    for s in EXIT_CODES:
        signal.signal(s, _handler)
    signal.set_wakeup_fd(w, warn_on_full_buffer=False)
    _State.owner = os.getpid()
    sys.unraisablehook = _unraisable(sys.unraisablehook)
    threading.Thread(target=_watch, args=(r,), name="identify-signal-watcher", daemon=True).start()
    if hasattr(os, "register_at_fork"):
        os.register_at_fork(after_in_child=_reset_in_child)


def _reset_in_child() -> None:
    # A forked child is not the process the watcher ends: default handling there.
    try:
        signal.set_wakeup_fd(-1)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
    except (ValueError, OSError):
        pass


def _handler(signum, frame):
    if not installed():  # a forked child that kept the handler
        signal.signal(signum, signal.SIG_DFL)
        os.kill(os.getpid(), signum)
        return
    with _State.lock:
        if _State.signum is None:
            _State.signum = signum
        first, _State.raised = not _State.raised, True
    if not first or _State.done or not _State.armed:
        return  # the watcher ends the process
    if signum == signal.SIGTERM:
        from ._errors import Terminated

        raise Terminated()
    raise KeyboardInterrupt()


def _watch(r: int) -> None:
    import select

    deadline = None
    while True:
        timeout = None if deadline is None else max(0.0, deadline - time.monotonic())
        ready, _, _ = select.select([r], [], [], timeout)
        if not ready:
            _exit_now()
        for signum in os.read(r, 64):
            if signum not in EXIT_CODES:
                continue
            with _State.lock:
                if _State.signum is None:
                    _State.signum = signum
            if deadline is not None or _State.done or not _State.armed:
                _exit_now()
            deadline = time.monotonic() + GRACE_S


def _exit_now() -> None:
    signum = _State.signum or signal.SIGINT
    line = None
    if not _State.reported and not _State.done:
        what = "terminated" if signum == signal.SIGTERM else "interrupted"
        line = f"{_State.command}: {what}\n"
    finish(EXIT_CODES[signum], line)


FLUSH_WAIT_S = 0.2
"""How long :func:`finish` waits for stdout and stderr to flush [s]."""


def finish(rc: int, line: str | None = None) -> None:
    """Flush stdout and stderr (waiting at most :data:`FLUSH_WAIT_S`: a pipe nobody reads
    does not hold the process), write `line` to stderr and end the process with `rc`,
    without the interpreter's shutdown."""
    flusher = threading.Thread(target=_flush, daemon=True)
    flusher.start()
    flusher.join(FLUSH_WAIT_S)
    if line:
        try:
            os.write(2, line.encode())
        except OSError:
            pass
    os._exit(rc)


def _flush() -> None:
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass


@contextlib.contextmanager
def interruptible():
    """A region of the main thread where a signal raises ``KeyboardInterrupt`` (or
    [`identify.Terminated`][]) so that the code unwinds and writes what it has; the
    watcher ends the process :data:`GRACE_S` later if it has not ended by then. Outside
    such regions (imports, where a ``KeyboardInterrupt`` turns into an ``ImportError``,
    and work with nothing to save) a signal ends the process at once."""
    _State.armed += 1
    try:
        yield
    finally:
        _State.armed -= 1


def _unraisable(hook):
    def quiet(unraisable):
        # A KeyboardInterrupt raised inside a garbage-collector or weakref callback is
        # dropped by Python; the watcher ends the process instead.
        if isinstance(unraisable.exc_value, KeyboardInterrupt) and received() is not None:
            return
        hook(unraisable)

    return quiet


def call_interruptibly(fn, *args, **kwargs):
    """``fn(*args, **kwargs)``; in a process set up by :func:`install`, run in a worker
    thread while the main thread waits in Python, so that a signal interrupts the wait at
    once (the worker is abandoned: the process ends soon after)."""
    if not installed() or threading.current_thread() is not threading.main_thread():
        return fn(*args, **kwargs)
    box: dict = {}
    done = threading.Event()

    def target():
        try:
            box["value"] = fn(*args, **kwargs)
        except BaseException as e:  # re-raised in the caller's thread
            box["error"] = e
        finally:
            done.set()

    threading.Thread(target=target, name=WORKER_THREAD_NAME, daemon=True).start()
    with interruptible():
        while not done.wait(0.05):
            pass
    if "error" in box:
        raise box["error"]
    return box["value"]
