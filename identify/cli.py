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

from flexjax.xla import apply_xla_workarounds  # noqa: E402  (after EQX_ON_ERROR)

apply_xla_workarounds()  # before the first computation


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


def _raise_terminated(signum, frame):
    from identify._errors import Terminated

    raise Terminated()


def main(argv: list[str] | None = None) -> int:
    """Run one sub-command; returns its exit code (the process's, for ``argv=None``)."""
    rc = _run(argv)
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
    from identify._errors import FitFailed, ResourceError, Terminated, UserError
    from identify._runtime import setup_jax
    from identify.commands._args import join_dash_values

    parser = build_parser()
    args = parser.parse_args(join_dash_values(list(sys.argv[1:] if argv is None else argv)))
    setup_jax()
    in_main_thread = hasattr(signal, "SIGTERM") and _is_main_thread()
    if in_main_thread:
        previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        return int(args.func(args) or 0)
    except ResourceError as e:
        print(f"identify {args.command}: refused: {e}", file=sys.stderr)
        return 2
    except UserError as e:
        print(f"identify {args.command}: error: {e}", file=sys.stderr)
        return 2
    except FitFailed as e:
        print(f"identify {args.command}: failed: {e}", file=sys.stderr)
        return 1
    except BrokenPipeError:  # e.g. `identify ... --json | head`
        return 0
    except OSError as e:
        print(f"identify {args.command}: error: {e}", file=sys.stderr)
        return 1
    except Terminated:
        print(f"identify {args.command}: terminated", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print(f"identify {args.command}: interrupted", file=sys.stderr)
        return 130
    finally:
        if in_main_thread:
            signal.signal(signal.SIGTERM, previous)
        if argv is None:
            # The work is done: a Ctrl-C while the interpreter exits (JAX's atexit
            # callbacks) ends the process quietly instead of printing a traceback.
            signal.signal(signal.SIGINT, signal.SIG_DFL)


def _is_main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


if __name__ == "__main__":
    sys.exit(main())
