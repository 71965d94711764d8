"""Levenberg-Marquardt on a residual vector, one jitted step at a time.

Each step is a pure JAX function of (objective, state), so a multi-start fit maps the
same step over its starts (the global stage: ``lax.map`` in one executable,
:mod:`identify.fit._global`). Damping follows Nielsen (1999): ``mu`` shrinks by
``max(1/3, 1 - (2 rho - 1)^3)`` after an accepted step and grows by ``nu`` (doubling)
after a rejected one. The damping matrix is the identity (Levenberg): the unknowns are
already scaled (:mod:`identify.parameters`), and Marquardt's ``diag(J^T J)`` scaling lets
the poorly determined directions take enormous steps (coefficients thrown hundreds of
scales away into a wrong basin). Steps are also capped at ``max_step`` (u units, max-norm).
A step into an invalid model (mass matrix not positive definite, solver failure) is
rejected like a step that increases the cost.

Hand-written rather than optimistix's Gauss-Newton family, on measurement:
``benchmarks/optimiser_choice.py`` compares this step with ``optimistix.LevenbergMarquardt``,
and with the same solver whose descent caps its step as this one does, on the fit's stacked
residual from the finite-element start, each solver driven one step at a time through its
``init``/``step``/``terminate``. Optimistix offers the same control between iterations
(progress, checkpoints, interruption) and a pure step, and the cap is a small custom
descent: none of these decides. Where the solvers end in the same basin they end at the same
minimum. Each step of this one costs less (a Jacobian only after an accepted step;
optimistix linearises at every proposal, accepted or not), and over all the records it
needs fewer steps and far less time. The cap matters to both: without it, each falls into
a higher basin on a record where its capped form does not. With optimistix's damping
(absolute, ``1 / step size``, driven towards Gauss-Newton by its trust region) the capped
solver takes fewer steps than this one on some records but creeps one capped step at a
time on others, far out along the poorly determined directions and back, needing many
times the steps or more than the benchmark allows. From the finite-element start at 45
degrees, though, this step stops at an invalid-model wall that both optimistix solvers
pass; in a fit it starts from the basin the global stage (:mod:`identify.fit._global`)
found.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp


class LMState(eqx.Module):
    """The state between two steps (all arrays, so that it vmaps)."""

    u: jnp.ndarray
    """(n,) current point, scaled units."""
    r: jnp.ndarray
    """(m,) stacked residual at ``u``."""
    cost: jnp.ndarray
    """``0.5 |r|^2``."""
    J: jnp.ndarray
    """(m, n) Jacobian of ``r`` at ``u`` (forward mode)."""
    mu: jnp.ndarray
    """Damping, relative to the largest diagonal entry of ``J^T J``."""
    nu: jnp.ndarray
    """Growth factor of ``mu`` after a rejected step."""
    ok: jnp.ndarray
    """The current point is valid."""
    accepted: jnp.ndarray
    """The last step was accepted."""
    invalid_proposal: jnp.ndarray
    """The last proposal was an invalid model."""
    grad_norm: jnp.ndarray


def jacobian(fun, u):
    """Forward-mode Jacobian of the residual ``fun(u)[0]`` (one tangent per column)."""

    def f(x):
        r, _ = fun(x, forward_mode=True)
        return r

    return jax.jacfwd(f)(u)


def value_and_jacobian(fun, u):
    """``(r, J, ok)`` of ``fun(u)`` with its forward-mode Jacobian, from one pass: the
    tangents' simulation carries the state, so the residual comes with the Jacobian for
    the cost of the Jacobian alone (:func:`jacobian` and a separate ``fun(u)`` simulate
    the state twice)."""

    def f(x):
        r, ok = fun(x, forward_mode=True)
        return r, (r, ok)

    J, (r, ok) = jax.jacfwd(f, has_aux=True)(u)
    return r, J, ok


def blank_state(u, m: int, mu0=1e-3, nu0=2.0) -> LMState:
    """The state :func:`lm_step` turns into the state at ``u`` (:func:`lm_init`): zero
    Jacobian and infinite cost, so that the step is zero and accepted. ``u`` is (..., n)
    for a batch of them; ``m`` is the residual's length."""
    u = jnp.asarray(u)
    batch = u.shape[:-1]
    f64 = jnp.float64
    full = lambda x, dt=f64: jnp.full(batch, x, dtype=dt)  # noqa: E731
    return LMState(
        u=u,
        r=jnp.zeros(batch + (m,), dtype=u.dtype),
        cost=full(jnp.inf),
        J=jnp.zeros(batch + (m, u.shape[-1]), dtype=u.dtype),
        mu=full(mu0),
        nu=full(nu0),
        ok=full(False, bool),
        accepted=full(True, bool),
        invalid_proposal=full(False, bool),
        grad_norm=full(0.0),
    )


def started(s: LMState, blank: LMState) -> LMState:
    """The state of one :func:`lm_step` from ``blank``, with the damping ``blank`` had:
    the step's update of it is for a step taken."""
    return eqx.tree_at(lambda t: (t.mu, t.nu, t.accepted), s, (blank.mu, blank.nu, blank.accepted))


def lm_init(
    fun,
    u,
    mu0=1e-3,
    nu0=2.0,
    max_step: float = 1.0,
    step: Callable | None = None,
    jacobian_with_proposal: bool = False,
):
    """The state at ``u``: residual, Jacobian, damping ``mu0`` and growth factor ``nu0``
    (given when resuming from a checkpoint).

    Computed as one :func:`lm_step` from :func:`blank_state`, so that a stage compiles one
    function, not two: for the nonlinear model each is a simulation with its forward-mode
    Jacobian, tens of seconds of XLA compilation. Pass the ``max_step`` the stage's steps
    and ``jacobian_with_proposal`` the stage's steps use (static arguments of
    :func:`lm_step`), and as ``step`` the stage's own ``state -> state`` (e.g. a
    :class:`StepAhead`) if it has one. An invalid start point stays one: ``ok`` False,
    infinite cost, zero Jacobian."""
    u = jnp.asarray(u)
    m = jax.eval_shape(lambda x: fun(x)[0], u).shape[0]
    blank = blank_state(u, m, mu0, nu0)
    if step is not None:
        s = step(blank)
    else:
        s = lm_step(fun, blank, max_step, jacobian_with_proposal)
    return started(s, blank)


def lm_propose(s: LMState, max_step: float = 1.0):
    """The damped Gauss-Newton step from ``s`` (module docstring): ``(delta, pred)``, the
    step capped at ``max_step`` and the decrease of the cost its linearisation predicts."""
    g = s.J.T @ s.r
    H = s.J.T @ s.J
    scale = jnp.maximum(jnp.max(jnp.diag(H)), 1e-12)
    delta = jnp.linalg.solve(H + s.mu * scale * jnp.eye(H.shape[0]), -g)
    delta = delta * jnp.minimum(1.0, max_step / jnp.maximum(jnp.max(jnp.abs(delta)), 1e-300))
    pred = -(g @ delta + 0.5 * delta @ H @ delta)
    return delta, pred


def lm_update(s: LMState, delta, pred, r_new, ok_new, jacobian_at) -> LMState:
    """The state after the proposal ``s.u + delta`` with residual ``r_new`` (valid if
    ``ok_new``): accepted when it lowers the cost by a fair share of ``pred``, with
    Nielsen's damping update. ``jacobian_at(accept, u)`` gives the Jacobian at the new
    point (``s.J`` when the step was rejected): traced inside :func:`lm_step`, a Python
    callback in a loop on the host (the survey's joint fit), so that both run one rule."""
    u_new = s.u + delta
    cost_new = 0.5 * r_new @ r_new
    rho = (s.cost - cost_new) / jnp.maximum(pred, 1e-300)
    accept = ok_new & jnp.isfinite(cost_new) & (rho > 1e-4) & (cost_new < s.cost)
    mu_acc = s.mu * jnp.maximum(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
    mu = jnp.where(accept, mu_acc, s.mu * s.nu)
    nu = jnp.where(accept, 2.0, 2.0 * s.nu)
    u = jnp.where(accept, u_new, s.u)
    r = jnp.where(accept, r_new, s.r)
    J = jacobian_at(accept, u)
    g_new = J.T @ r
    return LMState(
        u=u,
        r=r,
        cost=jnp.where(accept, cost_new, s.cost),
        J=J,
        mu=mu,
        nu=nu,
        ok=jnp.where(accept, ok_new, s.ok),
        accepted=accept,
        invalid_proposal=~ok_new,
        grad_norm=jnp.max(jnp.abs(g_new)),
    )


@eqx.filter_jit
def lm_step(
    fun, s: LMState, max_step: float = 1.0, jacobian_with_proposal: bool = False
) -> LMState:
    """One damped Gauss-Newton step from ``s``, accepted or rejected (module docstring;
    :func:`lm_propose` then :func:`lm_update`).

    With ``jacobian_with_proposal`` the proposal's residual and Jacobian come from one
    forward-mode pass ([`value_and_jacobian`][]), kept if the step is accepted: the
    compiled step holds one simulation instead of two and an accepted step costs the
    Jacobian alone, a rejected one the Jacobian instead of a simulation. For a stage that
    rarely rejects (the main stage, which starts near the optimum); otherwise the Jacobian
    follows an accepted step."""
    delta, pred = lm_propose(s, max_step)
    u_new = s.u + delta
    if jacobian_with_proposal:
        r_new, J_new, ok_new = value_and_jacobian(fun, u_new)
        jacobian_at = lambda accept, u: jnp.where(accept, J_new, s.J)  # noqa: E731
    else:
        r_new, ok_new = fun(u_new)
        jacobian_at = lambda accept, u: jax.lax.cond(  # noqa: E731
            jnp.any(accept), lambda: jacobian(fun, u), lambda: s.J
        )
    return lm_update(s, delta, pred, r_new, ok_new, jacobian_at)


AHEAD_THREAD_NAME = "identify-lm-step-ahead"


class StepAhead:
    """:func:`lm_step` for one residual function ``fun`` and ``max_step``, compiled in a
    background thread while the caller does other work.

    The main stage of a fit needs the nonlinear model's step, a simulation with its
    13-column forward-mode Jacobian whose XLA compilation is the largest single cost of a
    cold fit (about a minute and a half on a 2-core machine); the stages before it (the
    global search, the linear warm stage) need other functions. XLA compiles without the
    GIL, so on a machine with a second core that compilation overlaps the earlier stages
    instead of following them. The executable is the one ``lm_step(fun, s, max_step)``
    would compile for the same argument shapes, so the results are the same to the bit.

    Calling it waits for the compilation (and is interruptible: Ctrl-C reaches the
    caller). If the compilation failed, or a state of other shapes or dtypes comes, the
    call falls back to :func:`lm_step`, which compiles (or raises) as it always would.
    The thread is a daemon: an interrupted fit does not wait for it (and the command line
    ends the process without the interpreter's shutdown while one is alive, which XLA's
    frames in the thread would abort: ``identify.cli.main``).

    **Arguments:**

    - `fun`: ``fun(u) -> (r, ok)``, as for :func:`lm_step`.
    - `n`: the length of ``u``.
    - `max_step`, `jacobian_with_proposal`: the stage's static arguments of
      :func:`lm_step`.
    - `after`: another ``StepAhead`` to wait for before compiling (one compilation at a
      time beside the caller's work: the stage needed first is compiled first).
    """

    def __init__(
        self,
        fun,
        n: int,
        max_step: float = 1.0,
        jacobian_with_proposal: bool = False,
        after: StepAhead | None = None,
    ):
        self.fun, self.max_step = fun, max_step
        self.jacobian_with_proposal = jacobian_with_proposal
        self.after = after
        self._compiled = None
        self.error: BaseException | None = None
        self._done = threading.Event()
        self._thread = threading.Thread(
            target=self._compile, args=(n,), name=AHEAD_THREAD_NAME, daemon=True
        )
        self._thread.start()

    def _compile(self, n: int) -> None:
        if self.after is not None:
            self.after._done.wait()
        try:
            u = jnp.zeros(n, dtype=jnp.float64)
            m = jax.eval_shape(lambda x: self.fun(x)[0], u).shape[0]
            blank = blank_state(u, m)
            self._compiled = lm_step.lower(
                self.fun, blank, self.max_step, self.jacobian_with_proposal
            ).compile()
        except Exception as e:  # reported through `error`; the call falls back
            self.error = e
        finally:
            self._done.set()

    @property
    def ready(self) -> bool:
        """The compilation has ended (successfully or not)."""
        return self._done.is_set()

    def __call__(self, s: LMState) -> LMState:
        while not self._done.wait(0.25):
            pass  # short waits, so that a signal reaches the main thread promptly
        if self._compiled is not None:
            try:
                return self._compiled(self.fun, s, self.max_step, self.jacobian_with_proposal)
            except TypeError:
                pass  # a state of other shapes or dtypes than the blank one compiled for
        return lm_step(self.fun, s, self.max_step, self.jacobian_with_proposal)
