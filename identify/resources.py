"""Memory and work estimates made before a run starts, so that a run that would not fit
the machine, or would not end in reasonable time, is refused with the estimate and the
flag that raises the limit, instead of being killed by the kernel or running for days."""

from __future__ import annotations

import math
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


FIT_PROCESS_BYTES = 600 << 20
"""Memory [bytes] a fit process holds beyond its simulation's arrays: JAX's runtime, the
compiled programs of the warm, global and main stages and their work buffers. The peak
resident memory of ``identify fit --theta 0`` (GNU time's maximum resident set size) is
about twice :func:`simulation_bytes` of its simulation; this is the difference, rounded
up."""


def fit_bytes(n_samples: int, n_state: int, n_free: int) -> int:
    """Estimated peak memory [bytes] of one fit process: its simulation with ``n_free``
    tangents (:func:`simulation_bytes`) and :data:`FIT_PROCESS_BYTES`."""
    return simulation_bytes(n_samples, n_state, n_free) + FIT_PROCESS_BYTES


def check_memory(estimate_bytes: int, what: str, *, limit_gb: float | None, hint: str) -> None:
    """Refuse ``what`` when its estimate exceeds ``limit_gb`` (default: 80 % of the memory
    available now).

    **Raises:** [`identify.ResourceError`][] with the estimate, the limit and ``hint``.
    """
    limit = limit_gb * 1e9 if limit_gb is not None else 0.8 * available_memory_bytes()
    if estimate_bytes > limit:
        of = "`max_memory_gb`" if limit_gb else "80 % of the memory available"
        raise ResourceError(
            f"{what} needs about {estimate_bytes / 1e9:.3g} GB of memory, more than the "
            f"{limit / 1e9:.3g} GB limit ({of}); "
            f"{hint}; or raise the limit with `max_memory_gb` if you know better",
            field="max_memory_gb",
        )


def global_search_bytes(fits: int, n_free: int, n_residuals: int = 64) -> int:
    """Bytes the global stage holds for ``fits`` simultaneous LM fits (state, residual and
    Jacobian, each about four times over in the compiled step) and its start draws (50 per
    start)."""
    per_fit = 8 * 4 * (n_residuals * (n_free + 2) + 4 * n_free)
    return int(fits * per_fit + 50 * fits * n_free * 8)


STEPS_PER_CYCLE = 25.0
"""Solver steps per period of the fastest motion at ``rtol = 1e-7``: an implicit 5(4)
method resolving an oscillation to the tolerance takes a number of steps per period that
grows as ``rtol ** (-1/5)``. Checked against the solver's own count by
tests/identify/test_limits.py (within a factor of 3 for the GOES-8 model)."""
STEPS_PER_MOTOR_STEP = 30.0
"""Solver steps after each motor step (the integrator stops at the step and starts again
with a small step, the torque's jump)."""
MAX_SOLVER_STEPS = 500_000
"""The largest estimate a simulation may have without ``--max-steps`` (the solver's own
default step limit, flexjax.SolverConfig.max_steps)."""


def fastest_motion_hz(sc) -> float:
    """The highest frequency [Hz] in the model's data: its modes and its motors' joint
    bandwidths (``omega / 2 pi``)."""
    f = [float(x) for a in sc.appendages for x in list(a.frequency_hz)]
    f += [float(a.motor.omega) / (2 * math.pi) for a in sc.articulated]
    return max(f, default=1.0)


def solver_steps(sc, duration_s: float, rtol: float = 1e-7) -> float:
    """Estimated solver steps of simulating `duration_s` [s] of `sc` at tolerance `rtol`:
    the periods of the fastest motion (:func:`fastest_motion_hz`) times
    :data:`STEPS_PER_CYCLE`, scaled by ``(rtol / 1e-7) ** (-1/5)``, plus
    :data:`STEPS_PER_MOTOR_STEP` per motor step (one step period more: the steady start
    integrates one period first)."""
    per_cycle = STEPS_PER_CYCLE * (rtol / 1e-7) ** -0.2
    steps = duration_s * fastest_motion_hz(sc) * per_cycle
    periods = [float(a.motor.period) for a in sc.articulated]
    if periods:
        steps += (duration_s / min(periods) + 1) * STEPS_PER_MOTOR_STEP
    return steps


def check_steps(
    estimate: float, what: str, *, limit: float | None, field: str = "max_steps", hint: str
) -> None:
    """Refuse `what` when its estimated solver steps exceed `limit` (default
    :data:`MAX_SOLVER_STEPS`).

    **Raises:** [`identify.ResourceError`][] with the estimate, the limit, `hint` and
    the setting `field` that raises the limit.
    """
    limit = MAX_SOLVER_STEPS if limit is None else limit
    if not estimate <= limit:
        raise ResourceError(
            f"{what} needs about {estimate:.3g} solver steps, more than the limit of "
            f"{limit:.3g} (`{field}`); {hint}; or raise the limit with `{field}` if you "
            "know better",
            field=field,
        )
