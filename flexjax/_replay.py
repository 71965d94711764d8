"""Reverse-mode derivatives of [`Kvaerno5Chord`][] that replay the forward pass's steps.

diffrax's ``RecursiveCheckpointAdjoint`` re-runs the solver from checkpoints in its
backward pass, step-size control included. Through [`Kvaerno5Chord`][] that recomputation
takes other steps than the forward pass did (some error estimates differ in their last
bits, ``flexjax/_esdirk.py``), and the gradient is wrong by up to 25 %. Here the backward
pass cannot drift: it differentiates the sequence of accepted steps that the forward pass
recorded, and nothing decides a step size again.

**Forward pass.** One ``diffeqsolve``, as without derivatives, which also saves the start
time of every accepted step and the state after every ``checkpoint_every``-th one (the
checkpoints).

**Backward pass**, segment by segment from the end. A segment's steps are replayed from its
checkpoint at their recorded times: each stage by one chord iteration from its predictor,
with a Jacobian evaluated at the segment's start and the iteration matrix
``W = (I - h gamma J)^{-1}`` updated to each step size (``checkpoint_every`` states, stages
and matrices are held at a time). Then the adjoint of each step, from the last one back:
the discrete adjoint of the converged stage equations, not of the iterations. Stage ``i``
of the ESDIRK step, ``K_i = h f(t_i, Y_i)`` with ``Y_i = y_n + sum_{j<i} a_ij K_j +
gamma K_i``, has the cotangent equation

    (I - h gamma f_y(Y_i))^T nu_i = kappa_i,

``kappa_i`` the cotangent of ``K_i`` (from the step's result ``y_{n+1} = y_n + sum_i b_i
K_i``, from the samples interpolated in the step, and from the later stages). It is solved
by ``adjoint_iterations`` iterations with ``W^T`` from ``nu = W^T kappa_i``, each a
vector-Jacobian product of the field at ``Y_i`` (``jax.vjp``: one linearisation per stage,
applied ``adjoint_iterations`` times). Then ``h f_y^T nu_i`` goes to ``y_n`` and to the
earlier stages (times ``a_ij``), and ``h f_p^T nu_i`` to the parameters. The samples are
the Hermite interpolants diffrax saves (``ThirdOrderHermitePolynomialInterpolation``, from
``y_n``, ``y_{n+1}`` and the first and last stages): their cotangents enter the step that
saved them.

Why two iterations (the default): the matrix is the state's, not ``f_y`` at the stage, and
the field's gyroscopic terms (quadratic in the rates) change some entries of ``f_y`` by
percents within 10 ms. It is the same reason as for the forward sensitivities
(``flexjax/_sensitivity.py``), where one iteration leaves an error well above the
discretisation error and two leave the discretisation error.

What is not differentiated: the step sizes (piecewise constant in the parameters, as in
``diffrax``'s adjoints, whose controller gradient is stopped), and the motor step times and
the start time (the stepping phase), which move the field's discontinuities; a
``ValueError`` says so if they are being differentiated. The replayed stages differ from
the forward pass's by the chord iterations' residual, far below the tolerance, so the
gradient is that of a trajectory within the iteration error of the one returned.

Costs and accuracy against diffrax's ``Kvaerno5`` in reverse mode, central differences
and the forward sensitivities: ``benchmarks/sensitivity.py``.
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import equinox.internal as eqxi
import jax
import jax.flatten_util
import jax.numpy as jnp
import jax.tree_util as jtu
import optimistix as optx

from ._esdirk import (
    _B_SOL,
    _G,
    _chord_iteration,
    _inverse,
    _iteration_inverse,
    _stage_point,
    _stage_start,
    _stage_table,
    _stage_time,
    _step_from_stages,
)
from ._sensitivity import _diffeqsolve


class ReplayAdjoint(eqx.Module):
    """Reverse mode (``jax.grad``, ``jax.vjp``) for [`flexjax.simulate`][] with
    ``kvaerno5chord``: the backward pass replays the forward pass's accepted steps (module
    docstring). Forward mode (``jax.jvp``) is not defined for it; use
    [`flexjax.StageSensitivities`][] (the default) there.

    **Arguments:**

    - `checkpoint_every`: accepted steps between two saved states. Memory: in the forward
      pass ``n`` floats per checkpoint and one float per step, in buffers sized for
      ``SolverConfig.max_steps`` (8 MB at the default 500 000); in the backward pass
      ``checkpoint_every`` times ``n (n + 8)`` floats (``n = 29`` for GOES-8: 8.6 kB a
      step, 0.55 MB for the default 64).
    - `adjoint_iterations`: iterations of each stage's cotangent equation with the state's
      iteration matrix (default 2; each is one vector-Jacobian product of the field).
    """

    checkpoint_every: int = eqx.field(static=True, default=64)
    adjoint_iterations: int = eqx.field(static=True, default=2)

    def __check_init__(self):
        if self.checkpoint_every < 1 or self.adjoint_iterations < 1:
            raise ValueError(
                "ReplayAdjoint needs checkpoint_every >= 1 and adjoint_iterations >= 1, got "
                f"{self.checkpoint_every} and {self.adjoint_iterations}"
            )


def _zero(t, y, args):
    return jnp.zeros((), y.dtype)


def _forward(field, y0, t_start, ts, *, t_end, config, motor, every):
    jumps = field.schedule.all_times() if motor else None
    saveat = diffrax.SaveAt(
        subs=[
            diffrax.SubSaveAt(ts=ts),
            # The start time of every accepted step after the first (diffrax saves the time
            # the next step starts from); the values are not used.
            diffrax.SubSaveAt(steps=True, fn=_zero),
            diffrax.SubSaveAt(steps=every),
        ]
    )
    sol = _diffeqsolve(
        diffrax.ODETerm(field),
        y0,
        t_start,
        t_end,
        ts,
        config=config,
        jumps=jumps,
        norm=optx.rms_norm,
        adjoint=diffrax.ForwardMode(),
        saveat=saveat,
    )
    outputs = (
        sol.ys[0],
        sol.result._value,
        sol.stats["num_steps"],
        sol.stats["num_rejected_steps"],
    )
    starts = jnp.concatenate([jnp.reshape(t_start, (1,)).astype(sol.ts[1].dtype), sol.ts[1]])
    return outputs, (starts, sol.ys[2], sol.stats["num_accepted_steps"])


def _step_end(start_next, jumps):
    """The end time of a step from the start time of the next. A step that ends on a motor
    step ends just before it (``prevbefore``), and the next one starts just after it
    (``nextafter``: ``diffrax.ClipStepSizeController``'s ``jump_ts``)."""
    if jumps is None:
        return start_next
    before = eqxi.prevbefore(start_next)
    on_jump = jnp.any(before == jumps)
    return jnp.where(on_jump, eqxi.prevbefore(before), start_next)


def _hermite_weights(theta):
    """Weights of ``y0, y1, k0, k1`` in diffrax's ``ThirdOrderHermitePolynomialInterpolation``
    at ``theta = (t - t0) / (t1 - t0)``."""
    t2 = theta * theta
    t3 = t2 * theta
    return 2 * t3 - 3 * t2 + 1, 3 * t2 - 2 * t3, t3 - 2 * t2 + theta, t3 - t2


@eqx.filter_custom_vjp
def solve_with_adjoint(vjp_arg, ts, *, t_end, config, motor, every=64, iterations=2):
    """``(ys, result code, num_steps, num_rejected)`` of ``field`` from ``y0`` at
    ``t_start`` (``vjp_arg = (field, y0, t_start)``) to ``t_end`` [s], saved at ``ts``, as
    [`flexjax.solve_with_sensitivities`][] computes them; differentiated in reverse mode by
    replaying the accepted steps (module docstring)."""
    field, y0, t_start = vjp_arg
    outputs, _ = _forward(
        field, y0, t_start, ts, t_end=t_end, config=config, motor=motor, every=every
    )
    return outputs


@solve_with_adjoint.def_fwd
def _solve_fwd(perturbed, vjp_arg, ts, *, t_end, config, motor, every=64, iterations=2):
    field, y0, t_start = vjp_arg
    if any(jtu.tree_leaves(perturbed[0].schedule)) or perturbed[2]:
        raise ValueError(
            "ReplayAdjoint does not differentiate the motor step times or the start time "
            "(the stepping phase); use adjoint=diffrax.ForwardMode() with jax.jvp"
        )
    return _forward(field, y0, t_start, ts, t_end=t_end, config=config, motor=motor, every=every)


@solve_with_adjoint.def_bwd
def _solve_bwd(
    residuals, grad_obj, perturbed, vjp_arg, ts, *, t_end, config, motor, every=64, iterations=2
):
    field, y0, t_start = vjp_arg
    starts, checkpoints, n_accepted = residuals
    ys_bar = grad_obj[0]
    diff, static = eqx.partition(field, perturbed[0])
    diff = eqx.filter(diff, eqx.is_inexact_array)
    flat, unravel = jax.flatten_util.ravel_pytree(diff)
    if ys_bar is None:
        ys_bar = jnp.zeros((ts.shape[0],) + y0.shape, y0.dtype)

    def f(t, y, p):
        return eqx.combine(unravel(p), static)(t, y, None)

    jumps = field.schedule.all_times() if motor else None
    b_sol = jnp.asarray(_B_SOL, dtype=y0.dtype)
    stage_index, a_rows, p_rows, c_rows = _stage_table(y0.dtype)
    n_ts = ts.shape[0]
    last = n_accepted  # starts[last] is t_end

    def times(n):
        # Start and end of accepted step n; a step past the last one is empty, at t_end.
        valid = n < n_accepted
        m = jnp.minimum(n, last)
        t0 = starts[m]
        t1 = jnp.where(valid, _step_end(starts[jnp.minimum(n + 1, last)], jumps), t0)
        return t0, t1, valid

    def stages(t0, t1, y, W):
        # One chord iteration per stage from the stage predictor, with no convergence
        # test: the forward pass accepted this step, and its contraction rate (~1e-5 on
        # the stepping problem) leaves the stages within that rate times the predictor's
        # error of the converged ones. The stage times, predictors and chord iteration
        # are the solver's own (`flexjax/_esdirk.py`); only ``W`` differs, from the
        # Jacobian at the segment's start.
        h = t1 - t0
        ks = jnp.zeros((7,) + y.shape, y.dtype).at[0].set(h * f(t0, y, flat))

        def field(t, yy):
            return f(t, yy, flat)

        def stage(ks, row):
            i, a_row, p_row, c_i = row
            ti = _stage_time(t0, t1, c_i, True)
            y_partial, k = _stage_start(y, ks, a_row, p_row)
            k, _, _ = _chord_iteration(field, W, h, ti, y_partial, k)
            return ks.at[i].set(k), None

        ks, _ = jax.lax.scan(stage, ks, (stage_index, a_rows, p_rows, c_rows))
        return ks

    def replay(s):
        """The states, stages, iteration matrices and times of the steps of segment
        ``s``."""
        n0 = s * every
        y_start = jnp.where(s == 0, y0, checkpoints[jnp.maximum(s - 1, 0)])
        t_first, t1_first, _ = times(n0)
        jac = jax.jacfwd(lambda y: f(t_first, y, flat))(y_start)
        W_first = _inverse(jac, t1_first - t_first)
        t_before = jnp.where(n0 == 0, -jnp.inf, times(jnp.maximum(n0 - 1, 0))[1])

        def one(carry, k):
            y, W, t_prev_end = carry
            t0, t1, valid = times(n0 + k)
            W = _iteration_inverse(jac, t1 - t0, W)
            ks = stages(t0, t1, y, W)
            y1 = jnp.where(valid, _step_from_stages(y, ks)[0], y)
            return (y1, W, t1), (y, ks, W, t0, t1, t_prev_end, valid)

        _, rec = jax.lax.scan(one, (y_start, W_first, t_before), jnp.arange(every))
        return rec

    def samples(t_before, t0, t1, j):
        """Cotangents of ``y_n, y_{n+1}, k_0, k_6`` from the samples saved in the step
        ``(t0, t1]``: ``ts[j], ts[j-1], ...`` down to the end of the step before,
        ``t_before``."""
        zero = jnp.zeros_like(y0)

        def cond(c):
            j = c[0]
            return (j >= 0) & (ts[jnp.maximum(j, 0)] > t_before)

        def body(c):
            j, a0, a1, b0, b1 = c
            theta = jnp.where(t1 == t0, 0.0, (ts[j] - t0) / (t1 - t0))
            w0, w1, v0, v1 = _hermite_weights(theta)
            g = ys_bar[j]
            return j - 1, a0 + w0 * g, a1 + w1 * g, b0 + v0 * g, b1 + v1 * g

        return jax.lax.while_loop(cond, body, (j, zero, zero, zero, zero))

    def adjoint_step(carry, inp):
        lam, pbar, j = carry
        y, ks, W, t0, t1, t_before, valid = inp
        h = t1 - t0
        j_new, a0, a1, b0, b1 = samples(t_before, t0, t1, j)
        lam_end = lam + a1
        kappa = b_sol[:, None] * lam_end[None, :]
        kappa = kappa.at[0].add(b0).at[6].add(b1)
        ybar = lam_end + a0

        def stage(c, row):
            kappa, ybar, pbar = c
            i, a_row, c_i = row
            ti = _stage_time(t0, t1, c_i, True)
            Yi = _stage_point(y + a_row @ ks, ks[i])
            _, vjp = jax.vjp(lambda yy, p: h * f(ti, yy, p), Yi, flat)
            k_i = kappa[i]
            nu = k_i @ W
            for _ in range(iterations - 1):
                gy, _ = vjp(nu)
                nu = nu - (nu - _G * gy - k_i) @ W
            gy, gp = vjp(nu)
            kappa = kappa + a_row[:, None] * gy[None, :]
            return (kappa, ybar + gy, pbar + gp), None

        rows = (stage_index[::-1], a_rows[::-1], c_rows[::-1])
        (kappa, ybar, pbar_new), _ = jax.lax.scan(stage, (kappa, ybar, pbar), rows)
        _, vjp0 = jax.vjp(lambda yy, p: h * f(t0, yy, p), y, flat)
        gy, gp = vjp0(kappa[0])
        ybar = ybar + gy
        pbar_new = pbar_new + gp
        lam = jnp.where(valid, ybar, lam)
        pbar = jnp.where(valid, pbar_new, pbar)
        return (lam, pbar, jnp.where(valid, j_new, j)), None

    def segment(carry):
        s, lam, pbar, j = carry
        (lam, pbar, j), _ = jax.lax.scan(adjoint_step, (lam, pbar, j), replay(s), reverse=True)
        return s - 1, lam, pbar, j

    n_segments = (n_accepted + every - 1) // every
    init = (n_segments - 1, jnp.zeros_like(y0), jnp.zeros_like(flat), jnp.asarray(n_ts - 1))
    # Step 0 takes every sample left, those at the start time included (weight 1 on y0).
    _, lam, pbar, _ = jax.lax.while_loop(lambda c: c[0] >= 0, segment, init)
    return unravel(pbar), lam, None


__all__ = ["ReplayAdjoint", "solve_with_adjoint"]
