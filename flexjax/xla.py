"""XLA settings that the entry points (CLI, tests, benchmarks, notebooks) apply.

The library itself changes no global setting; call [`apply_xla_workarounds`][] before the
first JAX computation of a process (it edits ``XLA_FLAGS``, which XLA reads when the CPU
backend starts).

- ``--xla_cpu_enable_concurrency_optimized_scheduler=false``: with jax/jaxlib 0.10.2 on
  the CPU, the reverse-mode gradient of the angle-tracking linear response (batched
  ``expm`` and products inside ``lax.map``) deadlocks at run time: every thread idle,
  ``block_until_ready`` never returns (reproducible in a bare script, 2 cores). With the
  concurrency-optimised scheduler off it runs; no measurable cost elsewhere.
- ``--xla_cpu_multi_thread_eigen=false``: batched complex solves such as those of the
  global stage's Levenberg-Marquardt steps (``identify.fit._global``) can wedge XLA's
  Eigen thread pool the same way, intermittently; single-threaded Eigen avoids it, as
  PyAutoFit found for their vmap graphs (github.com/PyAutoLabs/PyAutoFit issue 1530).
  The project's arrays are small (14 x 14, 43 x 13), so Eigen's threads buy nothing.
- ``--xla_cpu_use_fusion_emitters=false`` (for jaxlib 0.10: [`COMPILE_FLAGS`][]): compile
  time, not a workaround. XLA's newer CPU fusion emitters lower every fused kernel
  through MLIR before LLVM; the project's programs are hundreds of small kernels, and
  the older emitters, which generate LLVM IR directly, compile them faster, most of all
  the fit's Levenberg-Marquardt step; the programs run no slower and their results are
  equal to rounding. ``benchmarks/compile.py`` measures every compilation; run it with
  ``XLA_FLAGS=--xla_cpu_use_fusion_emitters=true`` (which the entry points keep) to
  compare.
"""

from __future__ import annotations

import importlib.metadata
import os
import re

XLA_CPU_FLAGS = (
    "--xla_cpu_enable_concurrency_optimized_scheduler=false",
    "--xla_cpu_multi_thread_eigen=false",
)
"""The workarounds, set whatever the jaxlib."""

COMPILE_FLAGS = {"--xla_cpu_use_fusion_emitters=false": ((0, 10), (0, 11))}
"""Flags for compile time, each with the ``[from, to)`` range of jaxlib versions it was
measured on: an XLA that does not know a flag of ``XLA_FLAGS`` aborts the process at its
start (older jaxlibs, which the project's ``jax>=0.4.30`` admits, have no such flag, and a
later one may drop it), so outside that range it is left out."""


def _version(text: str) -> tuple[int, int]:
    m = re.match(r"(\d+)\.(\d+)", text)
    return (int(m.group(1)), int(m.group(2))) if m else (0, 0)


def xla_flags(jaxlib_version: str | None = None) -> tuple[str, ...]:
    """The flags [`apply_xla_workarounds`][] sets for the installed jaxlib (or for
    `jaxlib_version`): [`XLA_CPU_FLAGS`][], and those of [`COMPILE_FLAGS`][] whose range
    holds it."""
    if jaxlib_version is None:
        try:
            jaxlib_version = importlib.metadata.version("jaxlib")
        except importlib.metadata.PackageNotFoundError:
            jaxlib_version = "0.0"
    v = _version(jaxlib_version)
    return XLA_CPU_FLAGS + tuple(f for f, (lo, hi) in COMPILE_FLAGS.items() if lo <= v < hi)


def apply_xla_workarounds() -> None:
    """Add [`xla_flags`][] to ``XLA_FLAGS`` (kept if the user set them otherwise)."""
    flags = os.environ.get("XLA_FLAGS", "")
    for flag in xla_flags():
        if flag.split("=")[0] not in flags:
            flags = f"{flags} {flag}".strip()
    os.environ["XLA_FLAGS"] = flags


__all__ = ["COMPILE_FLAGS", "XLA_CPU_FLAGS", "apply_xla_workarounds", "xla_flags"]
