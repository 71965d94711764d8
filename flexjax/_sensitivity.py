"""Forward sensitivities of [`Kvaerno5Chord`][] from the linearised stage equations.

Differentiating stage ``i`` of the ESDIRK step, ``k_i = h f(t_i, Y_i, p)`` with ``Y_i =
y_0 + sum_j a_ij k_j + gamma k_i``, gives a *linear* equation for its tangent,

    (I - h gamma f_y(Y_i)) dk_i = h [f_y(Y_i) (dy_0 + sum_{j<i} a_ij dk_j) + f_p(Y_i) dp],

whose matrix is the one the chord iterations invert. As in the staggered/simultaneous
corrector of CVODES's forward sensitivities (Hindmarsh et al. 2005), the tangents reuse
it: [`Kvaerno5Chord`][] integrates the sensitivity-augmented field of [`TangentField`][],
``(x, s) -> (f(x), f_x s + f_p dp)`` (one ``jax.jvp`` of the vector field; under
``jax.jacfwd``, a ``vmap`` over the tangents, the state part is computed once and the
tangent part for all columns at once), and iterates each tangent stage with the kept
inverse iteration matrix ``W``, from the stage predictor (``tangent_iterations`` times,
``Kvaerno5Chord._attempt_tangent``).

What differs from ``jax.jvp`` through the solver (``diffrax.ForwardMode``), which also
iterates the tangents with ``W`` (its gradient is stopped) but evaluates ``f_x`` and
``f_p`` where the state's iteration evaluates ``f``, at the stage predictor: here they
are taken at the state's iterate *after* its first chord iteration. ``f_p`` is
proportional to the state (the parameters scale inertial and elastic forces), so the
predictor's error, which the state's own iteration removes, would stay in the tangent at
first order. On the stepping response at rtol 1e-7 ``diffrax.ForwardMode`` through
``Kvaerno5Chord`` is off the exact Jacobian by percents of some coefficients' columns;
these sensitivities with one tangent iteration are off by a small fraction of the largest
entry, and with two as little as diffrax's Kvaerno5 with its full Newton iterations (the
discretisation error). ``benchmarks/tangent_iterations.py`` measures all three against
the exact Jacobian. What the second iteration supplies is ``f_x`` at the stage: the kept Jacobian
lacks the terms of the field that are quadratic in the speeds (the gyroscopic
``omega x p``), whose entries change by percents within 10 ms (the modal accelerations'
dependence on ``omega_z``). Correcting with the kept Jacobian instead (matrix products
only) does not reduce the error. So the second iteration is a jvp of the field along the
state alone, the cheaper half of its tangent. Costs: ``benchmarks/field_cost.py``.

- The step-size control is not differentiated (diffrax stops the gradient through the
  controller's factor); the derivative is that of the solution for the step sequence the
  state takes, piecewise constant in the parameters. The controller's norm
  ([`state_norm`][]) reads the state alone. A rejected step leaves state and tangent as
  they were.
- The tangent of the result is returned through an ``equinox.filter_custom_jvp`` on the
  whole solve ([`solve_with_sensitivities`][]), so that ``jax.jvp`` and ``jax.jacfwd`` of
  [`flexjax.simulate`][] use it (the default adjoint of ``kvaerno5chord``, with two
  tangent iterations per stage; ``adjoint=diffrax.ForwardMode()`` gives the old
  derivatives). Its jvp rule is itself a ``diffeqsolve`` (a loop JAX cannot transpose),
  so reverse mode goes through [`flexjax.ReplayAdjoint`][] instead
  (``flexjax/_replay.py``: the transposed stage equations, backwards over the recorded
  steps).
- Not differentiated (a ``ValueError`` says so if a tangent arrives): the motor step
  times and the start time, which move the field's discontinuities (the stepping phase).
  ``diffrax.ForwardMode`` differentiates those.
"""

from __future__ import annotations

from collections.abc import Callable

import diffrax
import equinox as eqx
import jax.numpy as jnp
import jax.tree_util as jtu
import optimistix as optx

from ._esdirk import Kvaerno5Chord


class StageSensitivities(diffrax.ForwardMode):
    """The default adjoint of [`flexjax.simulate`][] for ``kvaerno5chord``: forward sensitivities from the linearised stage equations,
    taken at the stage iterate (module docstring). A subclass of ``diffrax.ForwardMode``:
    differentiate with ``jax.jvp``/``jax.jacfwd``.

    **Arguments:**

    - `tangent_iterations`: iterations of each tangent stage with the kept matrix (default
      2; each further one costs one more jvp of the field along the state per stage). On the 20-s
      stepping response at rtol 1e-7 the Jacobian of the 13 parameters is off the exact
      one by 4.8e-4 of its largest entry with 1, by 2.0e-7 with 2 (as diffrax's Kvaerno5:
      the discretisation error), and no closer with 3.
    """

    tangent_iterations: int = eqx.field(static=True, default=2)


class TangentField(eqx.Module):
    """``(t, (x, s), args) -> (f(t, x), d f)``: a vector field and its tangent along ``s``
    (state) and ``tangent`` (the field's own arrays: the parameters); ``(t, (x, None),
    args) -> (f(t, x), None)``; ``(t, (x, ds, None), args) -> (x, f_x(x) ds, None)``, the
    tangent along the state alone (the solver's further tangent iterations: the tangent
    is affine in ``s``, and this part of it is the cheaper one).

    **Arguments:**

    - `field`: the vector field ``field(t, x, args)``, an ``equinox.Module`` whose float
      arrays are the parameters.
    - `tangent`: the tangent of `field` (same structure, ``None`` where zero).
    """

    field: Callable
    tangent: object

    def __call__(self, t, y, args):
        if len(y) == 3:  # (x, ds, None): f_x ds alone; x comes back for the tree structure
            x, ds, _ = y
            return x, eqx.filter_jvp(lambda xx: self.field(t, xx, args), (x,), (ds,))[1], None
        x, s = y
        if s is None:  # the state's field alone (the stages' own iterations)
            return self.field(t, x, args), None

        def f(xx, fld):
            return fld(t, xx, args)

        return eqx.filter_jvp(f, (x, self.field), (s, self.tangent))


def state_norm(y):
    """RMS norm of the state block of ``(state, tangent)`` (the controller's norm for the
    augmented solve: the tangents do not set the step size)."""
    return optx.rms_norm(y[0])


def _controller(config, jumps, norm):
    controller = diffrax.PIDController(
        rtol=config.rtol,
        atol=config.atol,
        pcoeff=config.pcoeff,
        icoeff=config.icoeff,
        norm=norm,
    )
    if jumps is not None:
        controller = diffrax.ClipStepSizeController(controller, jump_ts=jumps)
    return controller


def _diffeqsolve(
    term, y0, t_start, t_end, ts, *, config, jumps, norm, adjoint, iterations=1, saveat=None
):
    """``Kvaerno5Chord(clip_stage_times=True)`` with the PID controller of ``config``,
    saved at ``ts`` (or as ``saveat`` says)."""
    return diffrax.diffeqsolve(
        term,
        Kvaerno5Chord(clip_stage_times=True, tangent_iterations=iterations),
        t0=t_start,
        t1=t_end,
        dt0=config.dt0,
        y0=y0,
        saveat=diffrax.SaveAt(ts=ts) if saveat is None else saveat,
        stepsize_controller=_controller(config, jumps, norm),
        max_steps=config.max_steps,
        adjoint=adjoint,
        throw=False,
    )


def _outputs(sol):
    # The result as its integer code: a custom_jvp returns arrays only.
    return sol.result._value, sol.stats["num_steps"], sol.stats["num_rejected_steps"]


def result_from_code(code) -> diffrax.RESULTS:
    """The ``diffrax.RESULTS`` item of an integer code from [`solve_with_sensitivities`][]."""
    return eqx.tree_at(lambda r: r._value, diffrax.RESULTS.successful, code)


@eqx.filter_custom_jvp
def solve_with_sensitivities(field, y0, t_start, ts, *, t_end, config, motor, iterations=1):
    """``(ys, result code, num_steps, num_rejected)`` of ``field`` from ``y0`` at ``t_start``
    to ``t_end`` [s], saved at ``ts``, by ``Kvaerno5Chord(clip_stage_times=True)`` with
    the PID controller of ``config`` (clipped to the motor steps when ``motor``);
    differentiated by the stage sensitivities of the module docstring, with ``iterations``
    tangent iterations per stage."""
    jumps = field.schedule.all_times() if motor else None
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
    )
    return (sol.ys,) + _outputs(sol)


@solve_with_sensitivities.def_jvp
def _solve_jvp(primals, tangents, *, t_end, config, motor, iterations=1):
    field, y0, t_start, ts = primals
    d_field, d_y0, d_t_start, d_ts = tangents
    d_times = getattr(d_field, "schedule", None)
    if d_t_start is not None or d_ts is not None or jtu.tree_leaves(d_times):
        raise ValueError(
            "the stage sensitivities of kvaerno5chord do not differentiate the motor step "
            "times or the start time (the stepping phase); use adjoint=diffrax.ForwardMode()"
        )
    d_y0 = jnp.zeros_like(y0) if d_y0 is None else d_y0
    jumps = field.schedule.all_times() if motor else None
    sol = _diffeqsolve(
        diffrax.ODETerm(TangentField(field, d_field)),
        (y0, d_y0),
        t_start,
        t_end,
        ts,
        config=config,
        jumps=jumps,
        norm=state_norm,
        adjoint=diffrax.ForwardMode(),
        iterations=iterations,
    )
    ys, d_ys = sol.ys
    return (ys,) + _outputs(sol), (d_ys, None, None, None)


__all__ = ["StageSensitivities", "TangentField", "solve_with_sensitivities", "state_norm"]
