"""Memory estimates made before a run starts, so that a run that would not fit the
machine is refused with the estimate, instead of being killed by the kernel."""

from __future__ import annotations

import os

from ._errors import ResourceError

BYTES_PER_VALUE = 8  # float64
COPIES = 6
"""Buffers of the saved trajectory alive at once (solver output, attitude, sensor model,
spectra, host copies), measured as about 4-5 on a 60-s simulation at 1 kHz; 6 is the
margin the estimate keeps."""


def available_memory_bytes() -> int:
    """Memory this process can still use [bytes]: ``MemAvailable`` of ``/proc/meminfo``,
    else the physical memory."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError):  # pragma: no cover - not POSIX
        return 8 << 30


def simulation_bytes(n_samples: int, n_state: int, n_tangents: int = 0) -> int:
    """Estimated peak memory [bytes] of simulating ``n_samples`` output samples of a state
    of ``n_state`` numbers, with ``n_tangents`` forward-mode tangents carried along."""
    per_sample = (n_state + 4) * BYTES_PER_VALUE * COPIES
    return int(n_samples * per_sample * (1 + n_tangents)) + (300 << 20)


def check_memory(estimate_bytes: int, what: str, *, limit_gb: float | None, hint: str) -> None:
    """Refuse ``what`` when its estimate exceeds ``limit_gb`` (default: 80 % of the memory
    available now).

    **Raises:** [`identify.ResourceError`][] with the estimate, the limit and ``hint``.
    """
    limit = limit_gb * 1e9 if limit_gb is not None else 0.8 * available_memory_bytes()
    if estimate_bytes > limit:
        raise ResourceError(
            f"{what} needs about {estimate_bytes / 1e9:.3g} GB of memory, more than the "
            f"{limit / 1e9:.3g} GB limit ({'--max-memory-gb' if limit_gb else '80 % of the memory available'}); "
            f"{hint}; or raise the limit with --max-memory-gb if you know better",
            field="memory",
        )


def global_search_bytes(fits: int, n_free: int, n_residuals: int = 64) -> int:
    """Bytes the global stage holds for ``fits`` simultaneous LM fits (state, residual and
    Jacobian, each about four times over in the compiled step) and its start draws (50 per
    start)."""
    per_fit = 8 * 4 * (n_residuals * (n_free + 2) + 4 * n_free)
    return int(fits * per_fit + 50 * fits * n_free * 8)
