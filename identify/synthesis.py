"""Records from the model: a simulation as a record, and synthetic records with the ADS
sensor model and white measurement noise."""

from __future__ import annotations

import math
import time

import jax
import numpy as np

import flexjax as fj

from ._errors import UserError
from ._signals import call_interruptibly
from .records import Record
from .resources import (
    check_memory,
    check_steps,
    fastest_motion_hz,
    simulation_bytes,
    solver_steps,
)

MAX_NOISE_URAD = 1e6
"""The largest white-noise RMS [microrad] of a synthetic record: one radian."""


def state_size(sc: fj.Spacecraft) -> int:
    """Numbers in the simulated state: generalised coordinates and rates, and the
    attitude quaternion."""
    return 2 * (6 + sc.n_joints + sum(a.n_modes for a in sc.appendages)) + 4


def _on_host(fn, *args, **kwargs):
    # The compiled call and the copy of its result to the host, in one worker thread
    # (identify._signals.call_interruptibly): the main thread waits in Python.
    sim = fn(*args, **kwargs)
    return jax.tree_util.tree_map(np.asarray, sim)


def simulate_record(
    sc: fj.Spacecraft,
    theta_deg: float,
    *,
    duration_s: float,
    fs_hz: float,
    start: str = "steady",
    phase_s: float = 0.0,
    config: fj.SolverConfig | None = None,
    params_label: str = "",
    max_memory_gb: float | None = None,
    nonlinear_window_s: float | None = None,
    max_steps: int | None = None,
) -> tuple[Record, fj.Simulation, float]:
    """Simulate the stepping response of `sc` with every joint starting at `theta_deg`.

    **Arguments:**

    - `duration_s`, `fs_hz`: record length [s] and sample rate [Hz].
    - `start`: ``steady`` (the periodic steady state of the stepping) or ``rest``.
    - `phase_s`: time of the first step after t = 0 [s].
    - `config`: the integrator (default ``fj.SolverConfig()``).
    - `params_label`: what the record's ``params`` header says the model was.
    - `max_memory_gb`: memory limit of the run (default: 80 % of what is available).
    - `nonlinear_window_s`: integrate only this window [s] and extend it over
      `duration_s` (:func:`flexjax.extended_response`; steady start only); ``None``: the
      whole record.
    - `max_steps`: the most solver steps the run may take, estimated before it starts
      (:func:`identify.resources.solver_steps`) and given to the solver as its step limit
      (default :data:`identify.resources.MAX_SOLVER_STEPS`).

    **Returns:** the record (attitude [microrad], sensor ``corrected``), the simulation
    and its wall time [s].

    **Raises:** [`identify.UserError`][] for bad settings, a failed simulation, or a run
    that would not fit in memory or take more solver steps than `max_steps`
    ([`identify.ResourceError`][]).
    """
    config = config or fj.SolverConfig()
    extend = nonlinear_window_s is not None and duration_s > nonlinear_window_s
    if extend and start != "steady":
        raise UserError(
            f"`nonlinear_window_s` extends the periodic steady state; it needs `start` "
            f"steady, got `start` {start}",
            field="nonlinear_window_s",
        )
    integrated = nonlinear_window_s if extend else duration_s
    check_steps(
        solver_steps(sc, integrated, config.rtol),
        f"simulating {integrated:g} s (motor step period "
        f"{min((float(a.motor.period) for a in sc.articulated), default=math.inf):g} s, "
        f"fastest mode or joint {fastest_motion_hz(sc):.4g} Hz, rtol {config.rtol:g})",
        limit=max_steps,
        hint="simulate a shorter `duration_s`, or check the spacecraft file's motor and modes",
    )
    if max_steps is not None and max_steps != config.max_steps:
        config = fj.SolverConfig(
            solver=config.solver, rtol=config.rtol, atol=config.atol, max_steps=int(max_steps)
        )
    n = int(integrated * fs_hz) + 1
    check_memory(
        simulation_bytes(n, state_size(sc)),
        f"simulating {duration_s:g} s at {fs_hz:g} Hz ({n} samples)",
        limit_gb=max_memory_gb,
        hint="lower `fs_hz` or `duration_s`",
    )
    t0 = time.perf_counter()
    theta0 = [math.radians(theta_deg)] * sc.n_joints
    kw = dict(duration_s=duration_s, fs_hz=fs_hz, phase_s=phase_s, config=config)
    try:
        if extend:
            sim = call_interruptibly(
                _on_host, fj.extended_response, sc, theta0, window_s=nonlinear_window_s, **kw
            )
        else:
            sim = call_interruptibly(_on_host, fj.simulate, sc, theta0, start=start, **kw)
    except (ValueError, fj.SimulationError) as e:
        raise UserError(str(e)) from None
    att = np.asarray(sim.attitude_urad)
    wall = time.perf_counter() - t0
    meta = {
        "source": "identify simulate",
        "params": params_label,
        "start": start,
        "phase_s": repr(float(phase_s)),
        "solver": config.solver,
        "rtol": repr(config.rtol),
        "atol": repr(config.atol),
        "modes": ",".join(f"{a.name}={a.n_modes}" for a in sc.appendages),
        "num_steps": str(int(sim.num_steps)),
    }
    if extend:
        meta["nonlinear_window_s"] = repr(float(nonlinear_window_s))
    rec = Record(
        t_s=np.asarray(sim.t),
        attitude_urad=att,
        fs_hz=fs_hz,
        theta_deg=theta_deg,
        sensor="corrected",
        meta=meta,
    )
    return rec, sim, wall


def synthesize(
    sc: fj.Spacecraft,
    theta_deg: float,
    *,
    duration_s: float,
    fs_hz: float,
    noise_urad: float,
    sensor: str = "corrected",
    seed: int = 0,
    phase_s: float = 0.0,
    config: fj.SolverConfig | None = None,
    params_label: str = "",
    max_memory_gb: float | None = None,
    nonlinear_window_s: float | None = None,
    max_steps: int | None = None,
) -> tuple[Record, float]:
    """A synthetic steady-state record: the simulation, through the ADS sensor model when
    `sensor` is ``raw-ads``, plus white noise of RMS `noise_urad` [microrad] per axis.

    **Returns:** the record and the simulation's wall time [s].
    """
    from flexjax.sensors import ADSModel, add_white_noise

    from .loss import prepare_model_output

    if not (math.isfinite(noise_urad) and 0 <= noise_urad <= MAX_NOISE_URAD):
        raise UserError(
            f"`noise_urad` {noise_urad!r}: expected an RMS [microrad] from 0 to "
            f"{MAX_NOISE_URAD:g} (one radian)",
            field="noise_urad",
        )
    rec, _, wall = simulate_record(
        sc,
        theta_deg,
        duration_s=duration_s,
        fs_hz=fs_hz,
        start="steady",
        phase_s=phase_s,
        config=config,
        params_label=params_label,
        max_memory_gb=max_memory_gb,
        nonlinear_window_s=nonlinear_window_s,
        max_steps=max_steps,
    )
    att = np.asarray(prepare_model_output(rec.attitude_urad, sensor, fs_hz, ADSModel()))
    if noise_urad > 0:
        att = np.asarray(add_white_noise(np.random.default_rng(seed), att, noise_urad))
    meta = dict(rec.meta)
    meta.update(source="identify synth", noise_urad=repr(float(noise_urad)), seed=str(seed))
    if sensor == "raw-ads":
        meta["ads"] = "2nd-order Butterworth high-pass, 2 Hz (flexjax.sensors.ADSModel)"
    return Record(
        t_s=rec.t_s,
        attitude_urad=att,
        fs_hz=rec.fs_hz,
        theta_deg=theta_deg,
        sensor=sensor,
        meta=meta,
    ), wall
