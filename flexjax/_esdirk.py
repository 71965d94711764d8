"""A stiff ESDIRK solver for diffrax that keeps its Jacobian between steps.

diffrax's ``Kvaerno5`` evaluates the Jacobian of the vector field and factorises
``I - h gamma J`` at every step, then runs an optimistix root finder (a while loop) in
each of its six implicit stages, several times the cost of a [`Kvaerno5Chord`][] step
(``benchmarks/simulate.py`` times both on the stepping response). Yet the Jacobian of the attitude dynamics at microradian
amplitudes barely changes over a record: it depends on the array angle, which moves
0.007 deg a step, and on the attitude rates, which are microradians per second.

[`Kvaerno5Chord`][] is a diffrax solver (an ``AbstractImplicitSolver`` and
``AbstractAdaptiveSolver``, used through ``diffeqsolve`` with its controllers, ``SaveAt``
and adjoints) with the tableau of ``diffrax.Kvaerno5`` (Kvaerno 2004, 5(4) ESDIRK, read
from ``diffrax.Kvaerno5.tableau``: stages, stage predictors, solution and error weights)
and the same Hermite dense output. It solves each implicit stage by chord (modified
Newton) iterations, as CVODES does:

- the Jacobian ``J`` is kept in the solver state: evaluated (forward mode) in the first step,
  and again only when the iterations converge slowly (contraction rate above
  ``slow_rate``) or fail;
- the inverse iteration matrix ``W = (I - h gamma J)^{-1}`` is kept too and updated to
  each new step size by two Newton-Schulz iterations (four 29 x 29 matrix products),
  inverted afresh only when the step size changes much;
- each implicit stage but the last makes one iteration (a matrix-vector product with
  ``W``), the last makes two; their ratio is the contraction rate ``rho``, and the error
  the single iterations may leave is estimated as ``max_i |delta_i| rho / (1 - rho)``
  in the step-size controller's norm of ``delta / (atol + rtol |y0|)`` (weighted RMS
  with ``diffrax.PIDController``'s default norm);
- the step is accepted when that estimate is below ``kappa_fast`` (1: the error
  tolerance itself). Otherwise it is redone with a fresh Jacobian and two iterations in
  every stage (to diffrax's ``VeryChord`` test, ``kappa = 0.01``), and then rejected (an
  infinite error estimate, so that the PID controller shrinks the step);
- the stages are a ``lax.scan``, so the compiled program holds one copy of the vector
  field: unrolling them compiles longer and runs no faster (``benchmarks/simulate.py``).

``rtol``, ``atol`` and the norm come from the step-size controller, as for diffrax's
implicit solvers: the default ``root_finder`` is
``diffrax.with_stepsize_controller_tols(diffrax.VeryChord)()``, whose tolerances
``diffeqsolve`` fills in from its ``stepsize_controller``. The root finder only carries
them; the stages are solved by the chord iterations above. Outside ``diffeqsolve``
(calling ``step`` directly) give them explicitly:
``Kvaerno5Chord(root_finder=diffrax.VeryChord(rtol=..., atol=..., norm=optimistix.rms_norm))``.

Two more things matter for the stepping problem and for derivatives:

- ``clip_stage_times`` evaluates every stage inside ``[t0, t1]``. Kvaerno5's second stage
  lies at ``t0 + 1.23 h``. A step ending on a motor step would see the next interval's
  field and be rejected over and over. [`flexjax.simulate`][] sets it: its field is
  autonomous between steps.
- Differentiate it with ``flexjax.StageSensitivities`` (forward mode, the default),
  ``flexjax.ReplayAdjoint`` (reverse mode, ``flexjax/_replay.py``) or
  ``diffrax.ForwardMode``; [`flexjax.simulate`][] refuses diffrax's reverse-mode adjoints
  for it. Through them it is wrong by up to ~25 %: ``RecursiveCheckpointAdjoint``
  recomputes the steps from checkpoints in its backward pass, some error estimates there
  differ from the forward pass's in their last bits, and the recomputed step sequence
  differs from the forward one. ``ReplayAdjoint`` replays the recorded steps instead, so
  its backward pass cannot take other steps. Forward mode recomputes
  nothing and agrees with diffrax's ``Kvaerno5`` in reverse mode to ~5e-8
  (``tests/flexjax/test_esdirk.py``). But forward mode differentiates the chord iteration where
  it evaluates the field, at the stage predictor, and the predictor's error stays in the
  tangent: on the stepping response the Jacobian's columns for the mass-matrix
  coefficients are off by percents at rtol 1e-7. ``flexjax.StageSensitivities``
  (``flexjax/_sensitivity.py``) linearises at the iterate instead and is accurate to the
  integration error (``benchmarks/sensitivity.py`` measures both).

For a linear system with an exact ``J`` one chord iteration solves a stage exactly; the
stepping problem's contraction rate is about ``rho ~ 1e-5``, so the single iterations
leave errors far below the truncation error. ``tests/flexjax/test_esdirk.py`` checks the solver
against ``diffrax.Kvaerno5`` and against tight-tolerance references, on the stepping
problem and on stiff and nonlinear test equations.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import ClassVar

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np
import optimistix as optx


def _esdirk_arrays(tableau: diffrax.ButcherTableau):
    """``(gamma, A, P, c, b_sol, b_error)`` of a 7-stage ESDIRK tableau as full arrays:
    ``A`` and the stage predictors ``P`` (7 x 7, strictly lower triangular: ``A[i, :i]``
    are stage ``i``'s weights of the earlier stages) and ``c`` (7,) with the explicit first
    stage's 0. The stage loop below assumes an explicit first stage, one diagonal
    ``gamma`` and a stiffly accurate last stage at ``c = 1``."""
    n = tableau.num_stages
    diag = np.asarray(tableau.a_diagonal)
    gamma = float(diag[1])
    A = np.zeros((n, n))
    P = np.zeros((n, n))
    for i, (a_row, p_row) in enumerate(zip(tableau.a_lower, tableau.a_predictor), start=1):
        A[i, :i] = a_row
        P[i, :i] = p_row
    c = np.concatenate([[0.0], tableau.c])
    b_sol = np.asarray(tableau.b_sol)
    if not (
        n == 7
        and diag[0] == 0.0
        and np.all(diag[1:] == gamma)
        and c[-1] == 1.0
        and np.array_equal(b_sol, np.append(A[-1, :-1], gamma))
    ):
        raise ValueError("Kvaerno5Chord needs a 7-stage, stiffly accurate ESDIRK tableau")
    return gamma, A, P, c, b_sol, np.asarray(tableau.b_error)


_G, _A, _P, _C, _B_SOL, _B_ERR = _esdirk_arrays(diffrax.Kvaerno5.tableau)
# What `with_stepsize_controller_tols` leaves in a root finder for `diffeqsolve` to fill in.
_FROM_CONTROLLER = diffrax.with_stepsize_controller_tols(diffrax.VeryChord)().rtol


class _State(eqx.Module):
    f0: jax.Array
    """Vector field at the start of the step (FSAL)."""
    jac: jax.Array
    """The kept Jacobian of the vector field."""
    W: jax.Array
    """The inverse iteration matrix ``(I - h gamma J)^{-1}`` of the last step."""
    refresh: jax.Array
    """Re-evaluate the Jacobian at the start of the next step."""


def _inverse(jac, h):
    n = jac.shape[0]
    return jax.lax.stop_gradient(jnp.linalg.inv(jnp.eye(n, dtype=jac.dtype) - (h * _G) * jac))


def _iteration_inverse(jac, h, W_old):
    """``(I - h gamma J)^{-1}``, updated from the last step's inverse by two Newton-Schulz
    iterations (four 29 x 29 products instead of an LU and an inversion) when the step
    size changes little: with ``E = I - A W_old``, ``X = W_old (I + E)(I + E^2)`` leaves
    ``I - A X = E^4``. Inverted afresh when ``|E|_F >= 0.05`` (then ``|E^4| < 7e-6``)."""
    n = jac.shape[0]
    A = jnp.eye(n, dtype=jac.dtype) - (h * _G) * jac
    E = jnp.eye(n, dtype=jac.dtype) - A @ W_old

    def update():
        X = W_old + W_old @ E
        return X + X @ (E @ E)

    small = jnp.sqrt(jnp.sum(E * E)) < 0.05
    return jax.lax.stop_gradient(jax.lax.cond(small, update, lambda: _inverse(jac, h)))


def _combine(weights, ks):
    """``weights @ ks`` for the tangent's stages ``ks`` (7, n), as elementwise products
    and a sum. Under ``vmap`` over the tangents (``jax.jacfwd``) the product becomes a
    ``dot_general`` contracting the middle axis of (13, 7, n), which XLA's CPU backend runs
    several times slower than this fused loop (``benchmarks/field_cost.py``). The
    state's stages keep ``@``: the state must be the same to the bit with and without
    tangents."""
    return jnp.sum(weights[:, None] * ks, axis=0)


def _stage_table(dtype):
    """What the stage scan runs over: stage index, ``A`` row, predictor row and ``c`` of
    each implicit stage (1-6)."""
    return (
        jnp.arange(1, 7),
        jnp.asarray(_A[1:], dtype=dtype),
        jnp.asarray(_P[1:], dtype=dtype),
        jnp.asarray(_C[1:], dtype=dtype),
    )


# The stage equation, written once for the solver's attempts (state, and state with its
# tangent) and for the replay of the accepted steps in reverse mode (`flexjax/_replay.py`).
# Stage i of the ESDIRK step solves
#
#     k_i = h f(t_i, Y_i),   Y_i = y_0 + sum_{j<i} a_ij k_j + gamma k_i,
#
# for k_i, by chord iterations k_i <- k_i - W (k_i - h f(t_i, Y_i)) with the kept inverse
# iteration matrix W = (I - h gamma J)^{-1}, from the stage predictor sum_{j<i} p_ij k_j.
# Its tangent (the linearised stage equation, with the field's tangent `f_x dY + f_p dp`
# in place of `f`) is solved by the same iterations with the same W: the residual has the
# same form.


def _stage_time(t0, t1, c_i, clip: bool):
    """The time of stage ``i``: ``t0 + c_i h``, exactly ``t1`` for the last stage (``c =
    1``), and at most ``t1`` when ``clip`` (``Kvaerno5Chord.clip_stage_times``)."""
    ti = jnp.where(c_i == 1.0, t1, t0 + c_i * (t1 - t0))
    return jnp.minimum(ti, t1) if clip else ti


def _matvec(weights, ks):
    return weights @ ks


def _stage_start(y0, ks, a_row, p_row, combine=_matvec):
    """``(y_partial, k)``: the known part of the stage point, ``y_0 + sum_{j<i} a_ij k_j``,
    and the stage predictor ``sum_{j<i} p_ij k_j``, from the earlier stages ``ks`` (7, n)
    (rows not yet computed are zero). ``combine`` forms the sums: ``@`` for the state,
    [`_combine`][] for tangents."""
    return y0 + combine(a_row, ks), combine(p_row, ks)


def _stage_point(y_partial, k):
    """The stage point ``Y_i = y_partial + gamma k_i``."""
    return y_partial + _G * k


def _chord_correction(W, h, k, fk):
    """The correction ``W (k - h f)`` of one chord iteration of the stage equation, ``fk``
    the field (or the field's tangent, for the tangent's stage) at the stage point of
    ``k``; the iteration is ``k - W (k - h f)``."""
    return W @ (k - h * fk)


def _chord_iteration(f, W, h, ti, y_partial, k):
    """One chord iteration of the stage equation from ``k`` with the field ``f(t, y)``:
    ``(k_new, correction, f(ti, Y(k)))``."""
    fk = f(ti, _stage_point(y_partial, k))
    delta = _chord_correction(W, h, k, fk)
    return k - delta, delta, fk


def _step_from_stages(y0, ks, combine=_matvec):
    """``(y1, y_error)``: the step's result and its error estimate from the stages."""
    b_sol = jnp.asarray(_B_SOL, dtype=ks.dtype)
    b_err = jnp.asarray(_B_ERR, dtype=ks.dtype)
    return y0 + combine(b_sol, ks), combine(b_err, ks)


class Kvaerno5Chord(diffrax.AbstractImplicitSolver, diffrax.AbstractAdaptiveSolver):
    """Kvaerno's 5(4) ESDIRK with chord iterations on a kept Jacobian (see module doc).

    For a single ``ODETerm`` whose state is a 1-D array, or a pair ``(state, tangent)``
    with the sensitivity-augmented field of [`flexjax.TangentField`][] (the tangent's
    stages reuse the state's iteration matrix: ``flexjax/_sensitivity.py``).

    **Arguments:**

    - `root_finder`: carries ``rtol``, ``atol`` and ``norm`` of the convergence test
      (its other settings are not used). The default takes them from the step-size
      controller passed to ``diffeqsolve``; outside ``diffeqsolve`` pass e.g.
      ``diffrax.VeryChord(rtol=..., atol=..., norm=optimistix.rms_norm)``.
    - `kappa_fast`, `kappa`, `iterations`, `slow_rate`, `clip_stage_times`: the fields
      below.
    """

    root_finder: optx.AbstractRootFinder = diffrax.with_stepsize_controller_tols(
        diffrax.VeryChord
    )()
    kappa_fast: float = eqx.field(static=True, default=1.0)
    """Accept the fast attempt (``iterations`` per stage, kept Jacobian) when the error it
    is estimated to leave in every stage is below ``kappa_fast`` (in the controller's
    weighted norm, so 1 is the error tolerance)."""
    kappa: float = eqx.field(static=True, default=1e-2)
    """The same for the retry (fresh Jacobian, two iterations per stage): diffrax's
    ``VeryChord`` default."""
    iterations: int = eqx.field(static=True, default=1)
    """Chord iterations in each implicit stage but the last (1 or 2; the last makes 2:
    they measure the contraction rate)."""
    slow_rate: float = eqx.field(static=True, default=0.2)
    """Re-evaluate the Jacobian after a step whose contraction rate exceeds this."""
    tangent_iterations: int = eqx.field(static=True, default=1)
    """Iterations of each tangent stage with a ``(state, tangent)`` state (1 or more):
    each further one is one more jvp of the field along the state per stage (the
    ``(x, ds, None)`` call of [`flexjax.TangentField`][]) and multiplies the tangent's
    stage error by the contraction factor of the kept ``W`` again."""
    clip_stage_times: bool = eqx.field(static=True, default=False)
    """Evaluate every stage at a time in ``[t0, t1]``: ``min(t0 + c_i h, t1)``. Kvaerno5's
    second stage lies beyond the step (``c_2 = 1.23``); when the field jumps at ``t1`` (a
    step ending on a ``jump_ts``), that stage sees the next interval's field, its error
    estimate is large and the step is rejected again and again as it creeps up to the
    jump. Exact only for a field that is autonomous between its jump times (piecewise
    constant inputs, as the stepper command); leave False otherwise."""

    term_structure: ClassVar = diffrax.AbstractTerm
    interpolation_cls: ClassVar[Callable[..., diffrax.ThirdOrderHermitePolynomialInterpolation]] = (
        diffrax.ThirdOrderHermitePolynomialInterpolation.from_k
    )

    @property
    def root_find_max_steps(self) -> int:
        """The most chord iterations a stage makes: 2."""
        return 2

    def order(self, terms):
        return 5

    def error_order(self, terms):
        return 5  # the embedded method is 4th order: error ~ h^5

    def _tolerances(self):
        rf = self.root_finder
        tols = (rf.rtol, rf.atol, rf.norm)
        if any(x is _FROM_CONTROLLER for x in tols):
            raise ValueError(
                "Kvaerno5Chord takes rtol, atol and norm from the step-size controller of "
                "diffeqsolve; outside diffeqsolve give them: Kvaerno5Chord(root_finder="
                "diffrax.VeryChord(rtol=..., atol=..., norm=optimistix.rms_norm))"
            )
        return tols

    def _jac(self, terms, t, y, args):
        if isinstance(y, tuple):  # (state, tangent): the Jacobian of the state's field
            return jax.lax.stop_gradient(
                jax.jacfwd(lambda xx: terms.vf(t, (xx, None), args)[0])(y[0])
            )
        return jax.lax.stop_gradient(jax.jacfwd(lambda yy: terms.vf(t, yy, args))(y))

    def init(self, terms, t0, t1, y0, args):
        # The first step evaluates the Jacobian (`refresh`), so that the compiled program
        # holds one copy fewer of its code. From the identity `W`, `_iteration_inverse`
        # inverts afresh unless |h gamma J| < 0.05, where its update of the identity is
        # accurate to |h gamma J|^4.
        f0 = terms.vf(t0, y0, args)
        x0 = y0[0] if isinstance(y0, tuple) else y0
        n = x0.shape[0]
        jac = jnp.zeros((n, n), x0.dtype)
        return _State(f0=f0, jac=jac, W=jnp.eye(n, dtype=x0.dtype), refresh=jnp.array(True))

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)

    def _attempt(self, terms, t0, t1, y0, args, f0, W, iterations, kappa):
        if isinstance(y0, tuple):
            return self._attempt_tangent(terms, t0, t1, y0, args, f0, W, iterations, kappa)
        return self._attempt_state(terms, t0, t1, y0, args, f0, W, iterations, kappa)

    def _attempt_tangent(self, terms, t0, t1, y0, args, f0, W, iterations, kappa):
        """[`_attempt_state`][] for a state and its tangent ``y0 = (x, s)``, with the field
        ``terms.vf(t, (x, s))= (f, f_x s + f_p dp)`` of [`flexjax.TangentField`][]
        (``s = None``: the state's field alone).

        The state's stages are iterated exactly as [`_attempt_state`][] iterates them.
        Each stage's tangent then makes one iteration of its linearised stage equation
        ``(I - h gamma f_x(Y)) dk = h (f_x(Y) dY_partial + f_p(Y) dp)`` with the same ``W``,
        from the stage predictor, with ``f_x`` and ``f_p`` taken **at the state's iterate
        after its first iteration**, not at the predictor: ``f_p`` is proportional to the
        state (the parameters scale the inertial and elastic forces), so the predictor's
        error, which the state's own iteration removes, would stay in the tangent, at
        first order (percents per column of the Jacobian on the stepping response at
        rtol 1e-7, ``benchmarks/sensitivity.py``). The field's value at that point is the last stage's second
        iteration, as it is without tangents."""
        x0, s0 = y0
        f0x, f0s = f0
        h = t1 - t0
        rtol, atol, norm = self._tolerances()
        scale = jax.lax.stop_gradient(atol + rtol * jnp.abs(x0))

        def wnorm(x):
            return norm((x / scale,))

        kx0 = jnp.zeros((7,) + x0.shape, x0.dtype).at[0].set(h * f0x)
        ks0 = jnp.zeros((7,) + s0.shape, s0.dtype).at[0].set(h * f0s)

        def field(t, x):
            return terms.vf(t, (x, None), args)[0]

        def stage(carry, inp):
            kxs, kss, rate, biggest, _ = carry
            i, a_row, p_row, c_i = inp
            x_partial, kx = _stage_start(x0, kxs, a_row, p_row)
            s_partial, ks = _stage_start(s0, kss, a_row, p_row, _combine)
            ti = _stage_time(t0, t1, c_i, self.clip_stage_times)
            kx, delta, _ = _chord_iteration(field, W, h, ti, x_partial, kx)
            size1 = wnorm(delta)
            x_iterate = _stage_point(x_partial, kx)
            ks_at = ks
            f1, tf = terms.vf(ti, (x_iterate, _stage_point(s_partial, ks)), args)
            ks = ks - _chord_correction(W, h, ks, tf)

            def second(kx):
                delta2 = _chord_correction(W, h, kx, f1)
                size2 = wnorm(delta2)
                return kx - delta2, size2, size2 / size1

            if iterations >= 2:
                kx, size, r = second(kx)
            else:
                kx, size, r = jax.lax.cond(
                    i == 6, second, lambda kx: (kx, size1, jnp.zeros_like(size1)), kx
                )
            # Further tangent iterations, linearised at the same state iterate (its field
            # f1 stays the one the state's second iteration used). The field's tangent is
            # affine in the state's tangent, so each is the last one plus f_x times the
            # change of the stage tangent: a jvp along the state alone, which leaves out
            # the parameters' part (the costlier half of the field's tangent).
            for _ in range(self.tangent_iterations - 1):
                _, dtf, _ = terms.vf(ti, (x_iterate, _G * (ks - ks_at), None), args)
                tf = tf + dtf
                ks_at = ks
                ks = ks - _chord_correction(W, h, ks, tf)
            carry = (
                kxs.at[i].set(kx),
                kss.at[i].set(ks),
                jnp.maximum(rate, r),
                jnp.maximum(biggest, size),
                # The next step's first stage: the field at this stage's point, and the
                # tangent of this stage's derivative (dk / h: exact for the stiffly accurate
                # last stage, whose point is the step's end).
                (f1, ks / h),
            )
            return carry, None

        zero = jnp.zeros((), x0.dtype)
        xs = _stage_table(x0.dtype)
        init = (kx0, ks0, zero, zero, f0)
        (kxs, kss, rate, biggest, f_last), _ = jax.lax.scan(stage, init, xs)
        left = biggest * rate / (1 - rate)
        ok = (rate < 1) & (left < kappa)
        x1, x_error = _step_from_stages(x0, kxs)
        s1, s_error = _step_from_stages(s0, kss, _combine)
        y1, y_error = (x1, s1), (x_error, s_error)
        ok = ok & jnp.all(jnp.isfinite(x1))
        return y1, y_error, (kxs[0], kss[0]), (kxs[6], kss[6]), f_last, ok, rate

    def _attempt_state(self, terms, t0, t1, y0, args, f0, W, iterations, kappa):
        """One try at the step with the inverse iteration matrix ``W``: ``(y1, y_error,
        k0, k6, f1, ok, rate)``, ``f1`` the field at the last stage's previous iterate,
        ``ok`` False if the iterations did not converge.

        The six implicit stages are one ``lax.scan`` (one copy of the vector field in the
        compiled program, as diffrax's own stage loop); ``iterations`` is 1 (the second
        iteration only in the last stage, under a ``lax.cond``) or 2 (every stage)."""
        h = t1 - t0
        rtol, atol, norm = self._tolerances()
        scale = jax.lax.stop_gradient(atol + rtol * jnp.abs(y0))

        def wnorm(x):
            return norm(x / scale)

        def field(t, y):
            return terms.vf(t, y, args)

        def iterate(ti, yi_partial, k):
            k, delta, fk = _chord_iteration(field, W, h, ti, yi_partial, k)
            return k, wnorm(delta), fk

        ks0 = jnp.zeros((7,) + y0.shape, y0.dtype).at[0].set(h * f0)

        def stage(carry, inp):
            ks, rate, biggest, _ = carry
            i, a_row, p_row, c_i = inp
            yi_partial, k = _stage_start(y0, ks, a_row, p_row)
            ti = _stage_time(t0, t1, c_i, self.clip_stage_times)
            k, size1, fk = iterate(ti, yi_partial, k)

            def second(k, fk):
                k2, size2, fk2 = iterate(ti, yi_partial, k)
                return k2, size2, size2 / size1, fk2

            if iterations >= 2:
                k, size, r, fk = second(k, fk)
            else:
                k, size, r, fk = jax.lax.cond(
                    i == 6, second, lambda k, fk: (k, size1, jnp.zeros_like(size1), fk), k, fk
                )
            carry = (ks.at[i].set(k), jnp.maximum(rate, r), jnp.maximum(biggest, size), fk)
            return carry, None

        zero = jnp.zeros((), y0.dtype)
        xs = _stage_table(y0.dtype)
        (ks, rate, biggest, f_last), _ = jax.lax.scan(stage, (ks0, zero, zero, f0), xs)
        # The error left in a stage after its last iteration is about
        # size * rate / (1 - rate), with the contraction rate measured where a stage made
        # two iterations (the same matrix and step for every stage).
        left = biggest * rate / (1 - rate)
        ok = (rate < 1) & (left < kappa)
        y1, y_error = _step_from_stages(y0, ks)
        ok = ok & jnp.all(jnp.isfinite(y1))
        return y1, y_error, ks[0], ks[6], f_last, ok, rate

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        f0 = jax.lax.cond(made_jump, lambda: terms.vf(t0, y0, args), lambda: solver_state.f0)
        h = t1 - t0
        jac = jax.lax.cond(
            solver_state.refresh,
            lambda: self._jac(terms, t0, y0, args),
            lambda: solver_state.jac,
        )
        W = _iteration_inverse(jac, h, solver_state.W)
        out = self._attempt(terms, t0, t1, y0, args, f0, W, self.iterations, self.kappa_fast)

        # Fallback when the fast attempt fails: a fresh Jacobian and two iterations in every
        # stage (to diffrax's VeryChord test); if that fails too, the step is rejected.
        def fresh_jacobian():
            fresh = self._jac(terms, t0, y0, args)
            W = _inverse(fresh, h)
            return fresh, W, self._attempt(terms, t0, t1, y0, args, f0, W, 2, self.kappa)

        jac, W, out = jax.lax.cond(out[5], lambda: (jac, W, out), fresh_jacobian)
        y1, y_error, k0, k6, f1, ok, rate = out
        y_error = jtu.tree_map(lambda e: jnp.where(ok, e, jnp.inf), y_error)
        y1 = jtu.tree_map(lambda a, b: jnp.where(ok, a, b), y1, y0)
        k = jtu.tree_map(lambda a, b: jnp.stack([a, b]), k0, k6)
        dense_info = dict(y0=y0, y1=y1, k=k)
        # Stiffly accurate: the next step's first stage is h f(t1, y1). f(t1, y1) is taken
        # as the field at the last stage's previous iterate (it differs from y1 by that
        # iteration's correction, within the tolerance times the contraction rate), not as
        # k6 / h: a recomputation of the step (RecursiveCheckpointAdjoint's backward pass)
        # does not reproduce the quotient's last bits. Reverse mode is wrong all the same,
        # through the error estimates (module docstring).
        f0_next = jtu.tree_map(lambda a, b: jnp.where(ok, a, b), f1, f0)
        state = _State(f0=f0_next, jac=jac, W=W, refresh=rate > self.slow_rate)
        return y1, y_error, dense_info, state, diffrax.RESULTS.successful


__all__ = ["Kvaerno5Chord"]
