"""The stepping response of a long record at the cost of a short one (docs/model.md,
"Long records").

The stiff integration costs in proportion to the simulated time, but the steady stepping
response repeats every step period up to the slow turn of the array. So
[`extended_response`][] integrates the nonlinear model over a window only and builds the
record from three parts whose cost is small or does not grow with the record:

1. **The linear angle-tracking response** over the whole record
   ([`linear_steady_response`][], ``track_angle=True``): exact for the linearised
   dynamics, re-linearised at every step's commanded angle.
2. **The second-order attitude kinematics.** The linear model's attitude ``a`` is the
   integral of the body rate; the rotation vector ``phi`` of the bus obeys
   ``phi' = omega + phi x omega / 2 + O(|phi|^2 |omega|)``, so
   ``phi = a + (1/2) int a x da``, summed exactly for a piecewise-linear ``a`` as
   ``sum_k a_k x a_(k+1)``. The bus drifts by about a milliradian in pitch over ten
   minutes (the array's momentum), and this term turns that drift into roll/yaw mixing of
   1e-3 of the oscillation: the largest error of the linear path on long records.
3. **The nonlinear correction from the window.** Over the window the difference between
   the integration and parts 1+2 is fitted, by linear least squares, as a sum of (a) the
   step harmonics ``k / T``, ``k = 1..harmonics``: the periodic nonlinear correction,
   extended over the record unchanged; (b) the free responses ``exp(lambda_j t)`` of the
   linear model's lightly damped modes at the start angle: the transient that the start
   state (the *linear* periodic state, [`periodic_state`][]) leaves in the nonlinear
   model, extrapolated as it decays; (c) a quadratic in time over the window only (the
   slow drift difference, below every loss band; not extended).

``benchmarks/long_record.py`` compares it with the full integration of the GOES-8 model
at theta = 0 over ten minutes, per axis, relative to that axis's largest oscillation after
removing a quadratic trend, and with the linear response alone.

The basis of the least squares (the modes' eigenvalues) is held out of differentiation:
derivatives are those of the fitted coefficients, with the basis fixed, which changes the
derivatives of the correction (itself ~1e-4 of the response) at second order only.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._linear_response import linear_steady_response
from ._linearise import flexible_model
from ._simulate import Simulation, SolverConfig, sample_times, simulate
from ._steady import step_period


def compose_small_rotations(a: Float[Array, "n 3"]) -> Float[Array, "n 3"]:
    """Rotation vector [rad] from the integrated body rate ``a`` [rad] (n, 3), to second
    order: ``a + (1/2) sum_(j<k) a_j x a_(j+1)`` (module docstring, part 2)."""
    inc = jnp.cross(a[:-1], a[1:])
    acc = jnp.concatenate([jnp.zeros((1, 3), a.dtype), jnp.cumsum(inc, axis=0)])
    return a + 0.5 * acc


def _mode_eigenvalues(sc, theta0) -> Array:
    """Eigenvalues of the linear flexible model at ``theta0`` [1/s] (2n complex)."""
    A = flexible_model(sc, theta0, locked=False).state_matrix()
    return jnp.linalg.eigvals(jax.lax.stop_gradient(A))


def correction_basis(
    t: Float[Array, " n"],
    *,
    period_s: float,
    harmonics: int,
    eigenvalues: Array,
    fs_hz: float,
    window_s: float,
    min_decay_s: float,
) -> tuple[Array, Array]:
    """Columns of the window fit (module docstring, part 3), each scaled to unit RMS over
    the window, and the mask of those extended beyond it.

    Returns ``(B, extend)``: ``B`` (n, 3 + 2 harmonics + 2 len(eigenvalues)) and
    ``extend`` (columns,) bool. Modes are used once per conjugate pair (``Im >= 0``), if
    they decay more slowly than ``min_decay_s`` and lie below the Nyquist frequency; the
    others' columns are zero (the fit's ridge gives them zero weight).
    """
    x = 2.0 * t / window_s - 1.0
    poly = [jnp.ones_like(t), x, 1.5 * x**2 - 0.5]
    w = 2.0 * jnp.pi / period_s
    harm = []
    for k in range(1, harmonics + 1):
        harm += [jnp.sqrt(2.0) * jnp.cos(k * w * t), jnp.sqrt(2.0) * jnp.sin(k * w * t)]
    lam = eigenvalues
    use = (
        (lam.imag >= 0)
        & (lam.real < 0)
        & (-1.0 / jnp.minimum(lam.real, -1e-300) >= min_decay_s)
        & (jnp.abs(lam.imag) < jnp.pi * fs_hz)
    )
    e = jnp.exp(jnp.outer(t, lam))  # (n, modes)
    modes = jnp.stack([e.real, e.imag], axis=-1).reshape(t.shape[0], -1)
    use2 = jnp.repeat(use, 2)
    B = jnp.concatenate([jnp.stack(poly + harm, axis=1), jnp.where(use2, modes, 0.0)], axis=1)
    extend = jnp.concatenate([jnp.zeros(3, bool), jnp.ones(2 * harmonics, bool), use2])
    return B, extend


@eqx.filter_jit
def _extend(spacecraft, theta0, window_attitude, lin, *, period_s, harmonics, fs_hz):
    """The record (n, 3) [rad] from the window's attitude and the linear response ``lin``
    (module docstring, parts 2 and 3), compiled as one program."""
    base = compose_small_rotations(lin)
    n_w = window_attitude.shape[0]
    t = jnp.arange(lin.shape[0], dtype=lin.dtype) / fs_hz  # k / fs, as sample_times
    window_span = (n_w - 1) / float(fs_hz)  # static: the last window sample's time [s]
    B, extend = correction_basis(
        t,
        period_s=period_s,
        harmonics=harmonics,
        eigenvalues=_mode_eigenvalues(spacecraft, theta0),
        fs_hz=fs_hz,
        window_s=window_span,
        min_decay_s=5.0 / fs_hz,
    )
    B = jax.lax.stop_gradient(B)
    Bw = B[:n_w]
    scale = jnp.sqrt(jnp.mean(Bw**2, axis=0))
    live = scale > 0
    Bw = Bw / jnp.where(live, scale, 1.0)
    # Ridge-regularised normal equations: the unused (zero) columns get zero weight, and
    # nearly collinear ones (a mode close to a harmonic) stay bounded.
    G = Bw.T @ Bw + 1e-10 * n_w * jnp.eye(B.shape[1])
    r = window_attitude - base[:n_w]
    coef = jnp.linalg.solve(G, Bw.T @ r) / jnp.where(live, scale, 1.0)[:, None]
    correction = B @ jnp.where(extend[:, None], coef, 0.0)
    return base + correction


def extended_response(
    spacecraft,
    theta0_rad,
    *,
    duration_s: float,
    fs_hz: float,
    window_s: float,
    phase_s: float = 0.0,
    config: SolverConfig | None = None,
    adjoint=None,
    harmonics: int = 16,
    throw: bool = True,
) -> Simulation:
    """Steady stepping response over ``duration_s`` from a nonlinear integration over
    ``window_s`` only (module docstring).

    The same samples, step times, start and reference attitude as ``simulate(spacecraft,
    theta0_rad, duration_s=duration_s, fs_hz=fs_hz, start="steady", phase_s=phase_s)``;
    with ``duration_s <= window_s`` it is exactly that call.

    **Arguments:**

    - `spacecraft`, `theta0_rad`, `duration_s`, `fs_hz`, `phase_s`, `config`, `adjoint`,
      `throw`: as [`simulate`][] (the window is integrated with them).
    - `window_s`: the integrated window [s], at least 8 step periods (the fit of the
      correction needs them; ``benchmarks/long_record.py`` checks the window the fit uses
      on GOES-8).
    - `harmonics`: step harmonics in the correction (above the Nyquist frequency none are
      used).

    **Returns:**

    A [`Simulation`][] over ``duration_s`` with ``states=None``; ``result`` and the step
    counts are the window's.
    """
    sim_kw = dict(fs_hz=fs_hz, phase_s=phase_s, config=config, adjoint=adjoint, throw=throw)
    if duration_s <= window_s:
        return simulate(spacecraft, theta0_rad, duration_s=duration_s, **sim_kw)
    T = step_period(spacecraft)
    if window_s < 8 * T:
        raise ValueError(
            f"window_s must cover at least 8 step periods ({8 * T:g} s) to fit the "
            f"nonlinear correction, got {window_s:g} s"
        )
    harmonics = int(min(harmonics, (0.5 * fs_hz * T) - 1e-9))
    if harmonics < 1:
        raise ValueError(f"no step harmonic lies below the Nyquist frequency at {fs_hz:g} Hz")
    theta0 = jnp.atleast_1d(jnp.asarray(theta0_rad, dtype=float))
    window = simulate(spacecraft, theta0, duration_s=window_s, **sim_kw)
    lin = linear_steady_response(
        spacecraft, theta0, duration_s=duration_s, fs_hz=fs_hz, phase_s=phase_s
    ).attitude
    att = _extend(
        spacecraft, theta0, window.attitude, lin, period_s=T, harmonics=harmonics, fs_hz=fs_hz
    )
    return Simulation(
        t=sample_times(duration_s, fs_hz),
        attitude=att,
        states=None,
        result=window.result,
        num_steps=window.num_steps,
        num_rejected=window.num_rejected,
    )


__all__ = ["compose_small_rotations", "correction_basis", "extended_response"]
