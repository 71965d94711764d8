"""The ``identify`` command line: argument parsing only; the work is in library functions.

Exit codes: 0 success; 1 a fit or run that failed (the message says why); 2 bad input
(the file, field or flag is named); 130 interrupted by Ctrl-C; 143 by SIGTERM. An
interrupted fit or sweep writes what it had computed first.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys

# equinox's runtime checks compile to host callbacks, and JAX does not put executables with
# host callbacks in its persistent compilation cache; as NaNs instead (which `simulate`
# turns into a SimulationError), the compiled simulation is reused across CLI runs. Must
# be set before equinox is imported.
os.environ.setdefault("EQX_ON_ERROR", "nan")


def _commands():
    # Each module exposes ``register(subparsers)``, which adds one sub-command and sets
    # ``func`` (called with the parsed namespace, returns an exit code).
    from identify import commands

    return commands.ALL


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="identify",
        description="Simulate the GOES-8 attitude response to solar-array stepping and identify "
        "the array's modal coupling coefficients from attitude records.",
    )
    parser.add_argument("--version", action="version", version=f"identify {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in _commands():
        module.register(sub)
    return parser


def _version() -> str:
    """The installed distribution's version (the package is ``flexjax``, pyproject.toml)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("flexjax")
    except PackageNotFoundError:
        return "unknown (not installed)"


SAVES_ON_INTERRUPT = ("fit", "sweep", "survey")
"""Commands that write what they have computed when a signal interrupts them (their
work runs in an :func:`identify._signals.interruptible` region)."""


def _raise_terminated(signum, frame):
    from identify._errors import Terminated

    raise Terminated()


def main(argv: list[str] | None = None) -> int:
    """Run one sub-command; returns its exit code (the process's, for ``argv=None``).

    For ``argv=None`` (the process's own command) the signal handling of
    :mod:`identify._signals` is installed first, before JAX is imported: SIGINT and
    SIGTERM end the process within about a second, with exit code 130 or 143.
    """
    from identify import _signals

    if argv is None:
        _signals.install()
        if len(sys.argv) > 1 and not sys.argv[1].startswith("-"):
            _signals.set_command(sys.argv[1])
    try:
        from flexjax.xla import apply_xla_workarounds

        apply_xla_workarounds()  # before the first computation
        rc = _run(argv)
    except KeyboardInterrupt as e:  # before or after the command (imports, parsing)
        if argv is not None:
            raise
        rc = _interrupted(e, _signals._State.command)
    if argv is None and _signals.received() is not None:
        # Never the interpreter's shutdown after a signal: XLA's threads may still run
        # the abandoned computation, and the shutdown then crashes or waits for it.
        _signals.mark_done()
        _signals.finish(_signals.exit_code() if rc == 0 else rc)
    if argv is None and _compiling_in_background():
        # An interrupted or failed fit can leave a step compiling in a daemon thread
        # (identify.fit._lm.StepAhead). When XLA hands that thread back to Python during
        # the interpreter's shutdown, Python ends it by unwinding its C++ frames, which
        # aborts the process ("terminate called ..."). Everything is written by now:
        # flush and end the process without the shutdown.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(rc)
    return rc


def _compiling_in_background() -> bool:
    import threading

    lm = sys.modules.get("identify.fit._lm")
    name = getattr(lm, "AHEAD_THREAD_NAME", None)
    return name is not None and any(t.name == name and t.is_alive() for t in threading.enumerate())


def _run(argv: list[str] | None) -> int:
    from identify import _signals
    from identify._errors import FitFailed, ResourceError, UserError
    from identify._runtime import setup_jax
    from identify.commands._args import flag_text, join_dash_values

    parser = build_parser()
    args = parser.parse_args(join_dash_values(list(sys.argv[1:] if argv is None else argv)))
    setup_jax()
    # In the process's own command SIGTERM is _signals' already.
    in_main_thread = hasattr(signal, "SIGTERM") and _is_main_thread() and not _signals.installed()
    if in_main_thread:
        previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        if args.command in SAVES_ON_INTERRUPT:
            with _signals.interruptible():
                return int(args.func(args) or 0)
        return int(args.func(args) or 0)
    # The library names settings in its own terms (`theta_deg`); the user reads the flags.
    except ResourceError as e:
        print(f"identify {args.command}: refused: {flag_text(str(e))}", file=sys.stderr)
        return 2
    except UserError as e:
        print(f"identify {args.command}: error: {flag_text(str(e))}", file=sys.stderr)
        return 2
    except FitFailed as e:
        print(f"identify {args.command}: failed: {flag_text(str(e))}", file=sys.stderr)
        return 1
    except BrokenPipeError:  # e.g. `identify ... --json | head`
        return 0
    except OSError as e:
        print(f"identify {args.command}: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as e:  # Terminated (SIGTERM) too
        return _interrupted(e, f"identify {args.command}")
    except Exception as e:
        if _signals.received() is None:
            raise
        # e.g. an ImportError made of a KeyboardInterrupt inside an import
        return _interrupted(e, f"identify {args.command}")
    finally:
        if in_main_thread:
            signal.signal(signal.SIGTERM, previous)
        if argv is None:
            # The work is done: a signal from now on (JAX's atexit callbacks) ends the
            # process at once and quietly.
            _signals.mark_done()


def _interrupted(e: BaseException, command: str) -> int:
    from identify import _signals
    from identify._errors import Terminated

    term = isinstance(e, Terminated) or _signals.received() == signal.SIGTERM
    print(f"{command}: {'terminated' if term else 'interrupted'}", file=sys.stderr)
    _signals.mark_reported()
    return 143 if term else 130


def _is_main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


if __name__ == "__main__":
    sys.exit(main())
