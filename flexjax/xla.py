"""XLA settings that the entry points (CLI, tests, benchmarks, notebooks) apply.

The library itself changes no global setting; call [`apply_xla_workarounds`][] before the
first JAX computation of a process (it edits ``XLA_FLAGS``, which XLA reads when the CPU
backend starts).

- ``--xla_cpu_enable_concurrency_optimized_scheduler=false``: with jax/jaxlib 0.10.2 on
  the CPU, the reverse-mode gradient of the angle-tracking linear response (vmapped
  ``expm`` and products inside ``lax.map``) deadlocks at run time: every thread idle,
  ``block_until_ready`` never returns (reproducible in a bare script, 2 cores). With the
  concurrency-optimised scheduler off it runs; no measurable cost elsewhere.
- ``--xla_cpu_multi_thread_eigen=false``: the vmapped Levenberg-Marquardt steps of the
  global stage (``identify.fit._global``: batched complex solves, under ``vmap``)
  intermittently wedge XLA's Eigen thread pool the same way (one record in eight hung in
  a 16-record run here); single-threaded Eigen avoids it, as PyAutoFit found for their
  vmap graphs (github.com/PyAutoLabs/PyAutoFit issue 1530). The project's arrays are
  small (14 x 14, 43 x 13), so Eigen's threads bought nothing measurable.
- ``--xla_cpu_use_fusion_emitters=false`` (with jaxlib 0.10, where it was measured:
  [`COMPILE_FLAGS`][]): compile time, not a workaround. XLA's newer
  CPU fusion emitters lower every fused kernel through MLIR before LLVM; the project's
  programs are hundreds of small kernels (the 20-s simulation about 520), and the older
  emitters, which generate LLVM IR directly, compile them faster. Measured on a 2-core
  machine (benchmarks/README.md, ``compile.py``): the cold ``identify fit --theta 0``
  compiles in 56.0 s of XLA time against 81.1 s (its Levenberg-Marquardt step 23.9 s
  against 34.0 s), runs no slower and results equal to rounding; the plain simulation's
  compile gains less (5.0-5.2 s against 6.2-7.2 s with the newer emitters, alternating
  in one process; within the noise of whole ``identify simulate`` processes).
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
