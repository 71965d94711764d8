"""XLA settings that the entry points (CLI, tests, benchmarks, notebooks) apply.

The library itself changes no global setting; call [`apply_xla_workarounds`][] before the
first JAX computation of a process (it edits ``XLA_FLAGS``, which XLA reads when the CPU
backend starts).

- ``--xla_cpu_enable_concurrency_optimized_scheduler=false``: with jax/jaxlib 0.10.2 on
  the CPU, the reverse-mode gradient of the angle-tracking linear response (vmapped
  ``expm`` and products inside ``lax.map``) deadlocks at run time: every thread idle,
  ``block_until_ready`` never returns (reproducible in a bare script, 2 cores). With the
  concurrency-optimised scheduler off it runs; no measurable cost elsewhere.
"""

from __future__ import annotations

import os

XLA_CPU_FLAGS = ("--xla_cpu_enable_concurrency_optimized_scheduler=false",)


def apply_xla_workarounds() -> None:
    """Add [`XLA_CPU_FLAGS`][] to ``XLA_FLAGS`` (kept if the user set them otherwise)."""
    flags = os.environ.get("XLA_FLAGS", "")
    for flag in XLA_CPU_FLAGS:
        if flag.split("=")[0] not in flags:
            flags = f"{flags} {flag}".strip()
    os.environ["XLA_FLAGS"] = flags


__all__ = ["XLA_CPU_FLAGS", "apply_xla_workarounds"]
