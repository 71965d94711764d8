"""Simulation of the stepping response: one jit-compiled entry point, [`simulate`][].

The default solver is [`Kvaerno5Chord`][], Kvaerno's stiff, L-stable 5(4) ESDIRK keeping its
Jacobian between steps (``kvaerno5`` is diffrax's own, several times slower on the stepping
response: ``benchmarks/simulate.py``), with an adaptive PID step-size controller at
``rtol = 1e-7`` (the paper: "a tolerance of at least 1e-7 on the states"). ``atol = 1e-13``
is ``rtol`` times one microradian (or one microunit of any state: positions [m], modal
amplitudes [sqrt(kg) m], rates [1/s]), so the error allowed on a state at the microradian
level of the ADS records is 1e-7 of it. The controller's tolerances are also those of the
implicit solvers' stage iterations (``diffeqsolve`` passes them on). The integrator is
stopped and restarted at every motor step (``jump_ts``): the torque jumps there.
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from ._eom import Dynamics, periodic_schedule, rest_state
from ._esdirk import Kvaerno5Chord
from ._kinematics import quat_conjugate, quat_multiply, rotation_vector
from ._replay import ReplayAdjoint, solve_with_adjoint
from ._sensitivity import StageSensitivities, result_from_code, solve_with_sensitivities
from ._spacecraft import Spacecraft
from ._steady import periodic_state, step_period

IMPLICIT_SOLVERS = {
    "kvaerno5": diffrax.Kvaerno5,
    "kvaerno5chord": Kvaerno5Chord,
    "kvaerno4": diffrax.Kvaerno4,
    "kvaerno3": diffrax.Kvaerno3,
}
EXPLICIT_SOLVERS = {
    "tsit5": diffrax.Tsit5,
    "dopri5": diffrax.Dopri5,
    "dopri8": diffrax.Dopri8,
}
SOLVERS = {**IMPLICIT_SOLVERS, **EXPLICIT_SOLVERS}


class SolverConfig(eqx.Module):
    """Integrator settings (all static: changing them recompiles)."""

    solver: str = eqx.field(static=True, default="kvaerno5chord")
    """One of ``SOLVERS``: implicit ``kvaerno5chord`` (default, [`Kvaerno5Chord`][]:
    Kvaerno's 5(4) ESDIRK with chord iterations on a kept Jacobian, differentiated in
    forward mode by [`StageSensitivities`][] and in reverse mode by [`ReplayAdjoint`][]),
    ``kvaerno5`` (``diffrax.Kvaerno5``, the same tableau with a Jacobian and LU every
    step: several times slower, with diffrax's own adjoints), ``kvaerno4``,
    ``kvaerno3``; explicit ``tsit5``, ``dopri5``, ``dopri8`` for comparison."""
    rtol: float = eqx.field(static=True, default=1e-7)
    """Relative tolerance of the step-size controller (and of the implicit solvers' stage
    iterations, which take it from the controller)."""
    atol: float = eqx.field(static=True, default=1e-13)
    """Absolute tolerance, the same way (module docstring: one microunit times ``rtol``)."""
    dt0: float = eqx.field(static=True, default=1e-3)
    """First step [s]."""
    max_steps: int = eqx.field(static=True, default=500_000)
    pcoeff: float = eqx.field(static=True, default=0.1)
    """PID controller coefficients: 0.1/0.3 rejects fewer steps than the I-controller
    (0/1) on the stepping case at a lower error (``benchmarks/simulate.py --profile``)."""
    icoeff: float = eqx.field(static=True, default=0.3)

    def __check_init__(self):
        if self.solver not in SOLVERS:
            raise ValueError(f"unknown solver {self.solver!r}; choose one of {sorted(SOLVERS)}")


class Simulation(eqx.Module):
    """What [`simulate`][] returns."""

    t: Float[Array, " n"]
    """Sample times [s], from 0."""
    attitude: Float[Array, "n 3"]
    """Roll, pitch, yaw [rad]: the rotation vector of the bus attitude relative to its
    attitude at ``t = 0`` (bus-frame components)."""
    states: Float[Array, "n m"] | None
    """Full states at the samples (``StateLayout``), if asked for."""
    result: diffrax.RESULTS
    num_steps: Int[Array, ""]
    num_rejected: Int[Array, ""]

    @property
    def attitude_urad(self) -> Float[Array, "n 3"]:
        return self.attitude * 1e6

    @property
    def ok(self) -> Array:
        return self.result == diffrax.RESULTS.successful


class SimulationError(RuntimeError):
    """The integrator failed (step limit reached, non-finite state, ...)."""


def _sample_times_np(duration_s: float, fs_hz: float) -> np.ndarray:
    n = int(round(duration_s * fs_hz))
    if n < 2:
        raise ValueError(f"duration {duration_s} s at {fs_hz} Hz gives fewer than 2 samples")
    return np.arange(n, dtype=np.float64) / fs_hz


def sample_times(duration_s: float, fs_hz: float) -> jnp.ndarray:
    """``round(duration * fs)`` samples at ``k / fs`` [s], ``k = 0, 1, ...``."""
    return jnp.asarray(_sample_times_np(duration_s, fs_hz))


def _make_solver(config):
    cls = SOLVERS[config.solver]
    if cls is Kvaerno5Chord:
        # The field is autonomous between motor steps (the command is piecewise constant).
        return cls(clip_stage_times=True)
    return cls()


def _solve(sc, theta0, y0, t_start, t_end, ts, *, first_step, config, motor, damping, adjoint):
    """``(ys, result, num_steps, num_rejected)`` of the stepping response."""
    periods = [float(a.motor.period) for a in sc.articulated] or [1.0]
    # Enough steps to cover [t_start, t_end] for any phase: t_start >= -period.
    schedule = periodic_schedule(sc, first_step, int((t_end + max(periods)) // min(periods)) + 2)
    dyn = Dynamics(sc, theta0, schedule, motor=motor, damping=damping)
    motor_steps = schedule.all_times() is not None and motor
    if isinstance(adjoint, StageSensitivities):
        ys, code, num_steps, num_rejected = solve_with_sensitivities(
            dyn,
            y0,
            t_start,
            ts,
            t_end=t_end,
            config=config,
            motor=motor_steps,
            iterations=adjoint.tangent_iterations,
        )
        return ys, result_from_code(code), num_steps, num_rejected
    if isinstance(adjoint, ReplayAdjoint):
        ys, code, num_steps, num_rejected = solve_with_adjoint(
            (dyn, y0, t_start),
            ts,
            t_end=t_end,
            config=config,
            motor=motor_steps,
            every=adjoint.checkpoint_every,
            iterations=adjoint.adjoint_iterations,
        )
        return ys, result_from_code(code), num_steps, num_rejected
    controller = diffrax.PIDController(
        rtol=config.rtol, atol=config.atol, pcoeff=config.pcoeff, icoeff=config.icoeff
    )
    if motor_steps:
        controller = diffrax.ClipStepSizeController(controller, jump_ts=schedule.all_times())
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(dyn),
        _make_solver(config),
        t0=t_start,
        t1=t_end,
        dt0=config.dt0,
        y0=y0,
        saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=controller,
        max_steps=config.max_steps,
        adjoint=adjoint,
        throw=False,
    )
    return sol.ys, sol.result, sol.stats["num_steps"], sol.stats["num_rejected_steps"]


def _simulate_impl(
    sc,
    theta0,
    y0,
    *,
    duration_s,
    fs_hz,
    start,
    phase_s,
    config,
    save_states,
    motor,
    damping,
    adjoint,
):
    ts_np = _sample_times_np(duration_s, fs_hz)
    ts = jnp.asarray(ts_np)
    t_start = jnp.zeros((), dtype=float)
    if start == "given":
        first_step = phase_s
    elif start == "rest":
        y0 = rest_state(sc)
        first_step = phase_s
    elif start == "steady":
        T = step_period(sc)
        y0 = periodic_state(sc, theta0)
        # The periodic state holds just before a step; the record starts `phase_s` before
        # the first step it contains, so start one step earlier when phase_s > 0.
        t_start = jnp.where(phase_s > 0, phase_s - T, 0.0)
        first_step = t_start
    else:
        raise ValueError(f"start must be 'rest', 'steady' or 'given', got {start!r}")
    t_end = float(ts_np[-1])  # static: it fixes the step schedule
    ys, result, num_steps, num_rejected = _solve(
        sc,
        theta0,
        y0,
        t_start,
        t_end,
        ts,
        first_step=first_step,
        config=config,
        motor=motor,
        damping=damping,
        adjoint=adjoint,
    )
    q = ys[:, 3:7]
    q0inv = quat_conjugate(q[0])
    att = jax.vmap(lambda qq: rotation_vector(quat_multiply(q0inv, qq)))(q)
    return Simulation(
        t=ts,
        attitude=att,
        states=ys if save_states else None,
        result=result,
        num_steps=num_steps,
        num_rejected=num_rejected,
    )


_simulate_counted = eqx.debug.assert_max_traces(_simulate_impl, max_traces=None)
_simulate_jit = eqx.filter_jit(_simulate_counted)


def num_traces() -> int:
    """How many times [`simulate`][] has been traced (compiled) in this process."""
    return eqx.debug.get_num_traces(_simulate_counted)


def simulate(
    spacecraft: Spacecraft,
    theta0_rad: float | Float[Array, " J"],
    *,
    duration_s: float,
    fs_hz: float,
    start: str = "steady",
    phase_s: float = 0.0,
    y0: Float[Array, " m"] | None = None,
    config: SolverConfig | None = None,
    save_states: bool = False,
    motor: bool = True,
    damping: bool = True,
    adjoint: diffrax.AbstractAdjoint | None = None,
    throw: bool = True,
) -> Simulation:
    """Simulate the attitude response to the stepping of every motor.

    **Arguments:**

    - `spacecraft`: the [`Spacecraft`][] (a PyTree: its arrays may be traced; a new
      parameter value does not recompile).
    - `theta0_rad`: start angle of each articulated joint [rad].
    - `duration_s`, `fs_hz`: record length [s] and sampling rate [Hz]; samples at k / fs.
    - `start`: ``"steady"`` (periodic steady state, the default), ``"rest"`` or
      ``"given"`` (then `y0` is the initial state).
    - `phase_s`: time of the first motor step after t = 0 [s], in [0, period).
    - `y0`: the initial state ([`StateLayout`][]) with ``start="given"``.
    - `config`: the [`SolverConfig`][] (default ``SolverConfig()``).
    - `save_states`: also return the full states at the samples.
    - `motor`, `damping`: the motor torque and the modal damping (both on by default;
      off for conservation checks).
    - `adjoint`: how the solve is differentiated; default [`default_adjoint`][]
      (forward mode for the default solver; [`ReplayAdjoint`][] for reverse mode, the
      only reverse-mode adjoint it accepts).
    - `throw`: raise [`SimulationError`][] on solver failure (outside jit); with False,
      check ``Simulation.ok`` yourself (for vmapped sweeps).

    **Returns:**

    A [`Simulation`][]: sample times, attitude, optionally the states, and the solver's
    result and step counts.
    """
    config = SolverConfig() if config is None else config
    adjoint = default_adjoint(config) if adjoint is None else adjoint
    _check_adjoint(config, adjoint)
    theta0 = jnp.atleast_1d(jnp.asarray(theta0_rad, dtype=float))
    if theta0.shape != (spacecraft.n_joints,):
        raise ValueError(
            f"theta0 needs one angle per joint ({spacecraft.n_joints}), got {theta0.shape}"
        )
    if start == "given" and y0 is None:
        raise ValueError("start='given' needs y0")
    if start != "given":
        y0 = None
    if (
        spacecraft.n_joints
        and not isinstance(phase_s, jax.core.Tracer)
        and not 0.0 <= float(phase_s) < min(float(a.motor.period) for a in spacecraft.articulated)
    ):
        raise ValueError(f"phase_s must lie in [0, step period), got {phase_s}")
    phase = jnp.asarray(phase_s, dtype=float)
    sim = _simulate_jit(
        spacecraft,
        theta0,
        y0,
        duration_s=float(duration_s),
        fs_hz=float(fs_hz),
        start=start,
        phase_s=phase,
        config=config,
        save_states=save_states,
        motor=motor,
        damping=damping,
        adjoint=adjoint,
    )
    if throw and not isinstance(sim.attitude, jax.core.Tracer):  # skipped under jit
        if not bool(sim.ok):
            raise SimulationError(_failure_message(sim, config))
        if not bool(jnp.all(jnp.isfinite(sim.attitude))):
            raise SimulationError("the simulation produced non-finite attitudes")
    return sim


def default_adjoint(config: SolverConfig) -> diffrax.AbstractAdjoint:
    """The adjoint [`simulate`][] uses: for ``kvaerno5chord``
    ``StageSensitivities(tangent_iterations=2)``, forward mode (``jax.jvp``,
    ``jax.jacfwd``; with a handful of parameters forward mode is also the cheaper one);
    diffrax's default ``RecursiveCheckpointAdjoint()`` for the others.

    ``diffrax.ForwardMode()`` through ``kvaerno5chord`` is also allowed, and is the one
    that differentiates the stepping phase, but at rtol 1e-7 its Jacobian is off the exact
    one by percents of some columns; the stage sensitivities with two tangent iterations
    are as accurate as the integration (``flexjax/_sensitivity.py``; accuracy and costs
    in ``benchmarks/sensitivity.py`` and ``benchmarks/field_cost.py``)."""
    if SOLVERS[config.solver] is Kvaerno5Chord:
        return StageSensitivities(tangent_iterations=2)
    return diffrax.RecursiveCheckpointAdjoint()


def _check_adjoint(config: SolverConfig, adjoint) -> None:
    # diffrax's reverse mode through Kvaerno5Chord gives wrong gradients (flexjax/_esdirk.py,
    # module docstring); ReplayAdjoint replays the forward steps instead. StageSensitivities
    # and ReplayAdjoint are written for Kvaerno5Chord.
    chord = SOLVERS[config.solver] is Kvaerno5Chord
    if not chord and isinstance(adjoint, ReplayAdjoint):
        raise ValueError(
            f"ReplayAdjoint is the reverse-mode adjoint of solver 'kvaerno5chord', not of "
            f"{config.solver!r}; use diffrax's RecursiveCheckpointAdjoint()"
        )
    if chord and not isinstance(adjoint, (diffrax.ForwardMode, ReplayAdjoint)):
        raise ValueError(
            f"solver 'kvaerno5chord' is differentiated by adjoint=flexjax.StageSensitivities() "
            f"(forward mode, jax.jvp / jax.jacfwd: the default), flexjax.ReplayAdjoint() "
            f"(reverse mode, jax.grad) or diffrax.ForwardMode(), got "
            f"adjoint={type(adjoint).__name__}: diffrax's reverse-mode adjoints recompute "
            "the steps and take other step sizes than the forward pass"
        )
    if not chord and isinstance(adjoint, StageSensitivities):
        raise ValueError(
            f"StageSensitivities is the adjoint of solver 'kvaerno5chord', not of "
            f"{config.solver!r}; use diffrax.ForwardMode() or diffrax's reverse-mode adjoints"
        )


def _failure_message(sim: Simulation, config: SolverConfig) -> str:
    res = sim.result
    if res == diffrax.RESULTS.max_steps_reached:
        return (
            f"the integrator reached its step limit ({config.max_steps} steps, solver "
            f"{config.solver}, rtol {config.rtol:g}); a stiffer model or a tighter tolerance "
            "needs a larger max_steps"
        )
    return f"the integrator failed ({diffrax.RESULTS[res] if hasattr(diffrax.RESULTS, '__getitem__') else res}) with solver {config.solver}"


__all__ = [
    "SOLVERS",
    "SolverConfig",
    "Simulation",
    "SimulationError",
    "default_adjoint",
    "simulate",
    "sample_times",
]
