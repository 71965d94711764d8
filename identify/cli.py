"""The ``identify`` command line: argument parsing only; the work is in library functions."""

from __future__ import annotations

import argparse
import os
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
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in _commands():
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    from identify._runtime import setup_jax

    parser = build_parser()
    args = parser.parse_args(argv)
    setup_jax()
    from identify._errors import UserError

    try:
        return int(args.func(args) or 0)
    except UserError as e:
        print(f"identify {args.command}: error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # e.g. `identify ... --json | head`
        return 0
    except KeyboardInterrupt:
        print(f"identify {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
