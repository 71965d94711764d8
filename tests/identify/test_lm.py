"""The Levenberg-Marquardt step of identify.fit on residuals with known answers."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from identify.fit._lm import blank_state, lm_init, lm_step


def rosenbrock(u, *, forward_mode=False):
    """Rosenbrock's function as a residual: minimum 0 at (1, 1)."""
    r = jnp.stack([10.0 * (u[1] - u[0] ** 2), 1.0 - u[0]])
    return r, jnp.asarray(True)


def half_plane(u, *, forward_mode=False):
    """A residual whose model is valid only for u[0] < 0.5."""
    r, _ = rosenbrock(u)
    return r, u[0] < 0.5


def test_start_state_is_the_residual_and_jacobian_at_the_start():
    u = jnp.array([-1.2, 1.0])
    s = lm_init(rosenbrock, u, 1e-2, 3.0, 1.0)
    r, _ = rosenbrock(u)
    J = jax.jacfwd(lambda x: rosenbrock(x)[0])(u)
    np.testing.assert_array_equal(np.asarray(s.u), np.asarray(u))
    np.testing.assert_allclose(np.asarray(s.r), np.asarray(r), rtol=1e-15)
    np.testing.assert_allclose(np.asarray(s.J), np.asarray(J), rtol=1e-15)
    assert float(s.cost) == pytest.approx(0.5 * float(r @ r), rel=1e-15)
    assert float(s.grad_norm) == pytest.approx(float(jnp.max(jnp.abs(J.T @ r))), rel=1e-15)
    # The damping the caller gave, not the update of a step taken.
    assert float(s.mu) == 1e-2 and float(s.nu) == 3.0
    assert bool(s.ok) and bool(s.accepted)


def test_steps_from_the_start_reach_the_minimum():
    s = lm_init(rosenbrock, jnp.array([-1.2, 1.0]), 1e-3, 2.0, 1.0)
    for _ in range(100):
        s = lm_step(rosenbrock, s, 1.0)
    np.testing.assert_allclose(np.asarray(s.u), [1.0, 1.0], atol=1e-8)


def test_invalid_start_stays_invalid_and_no_step_is_taken():
    s = lm_init(half_plane, jnp.array([0.8, 0.0]), 1e-3, 2.0, 1.0)
    assert not bool(s.ok) and not np.isfinite(float(s.cost))
    s2 = lm_step(half_plane, s, 1.0)
    np.testing.assert_array_equal(np.asarray(s2.u), [0.8, 0.0])
    assert not bool(s2.accepted)


def test_blank_states_batch():
    b = blank_state(jnp.zeros((5, 3)), 7)
    assert b.r.shape == (5, 7) and b.J.shape == (5, 7, 3) and b.cost.shape == (5,)
    assert bool(jnp.all(jnp.isinf(b.cost)))


def broken(u, *, forward_mode=False):
    """A residual whose tracing fails (as a model that cannot be built would)."""
    raise ValueError("no model")


def test_step_compiled_ahead_is_the_same_step():
    from identify.fit._lm import StepAhead

    ahead = StepAhead(rosenbrock, 2, 0.5)
    s_a = lm_init(rosenbrock, jnp.array([-1.2, 1.0]), 1e-3, 2.0, 0.5, ahead)
    s_b = lm_init(rosenbrock, jnp.array([-1.2, 1.0]), 1e-3, 2.0, 0.5)
    assert ahead.ready and ahead.error is None
    for _ in range(20):
        s_a, s_b = ahead(s_a), lm_step(rosenbrock, s_b, 0.5)
    for a, b in zip(jax.tree_util.tree_leaves(s_a), jax.tree_util.tree_leaves(s_b)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # A state of another length than the one compiled for falls back to lm_step.
    other = StepAhead(lambda u, **k: (u - 1.0, jnp.asarray(True)), 3)
    s3 = lm_init(lambda u, **k: (u - 1.0, jnp.asarray(True)), jnp.zeros(4), step=other)
    np.testing.assert_allclose(np.asarray(other(s3).u), 1.0, atol=1e-2)


def test_step_compiled_ahead_reports_a_failed_compilation_and_falls_back():
    from identify.fit._lm import StepAhead

    ahead = StepAhead(broken, 2)
    ahead._done.wait(60)
    assert isinstance(ahead.error, ValueError)
    with pytest.raises(ValueError, match="no model"):
        ahead(blank_state(jnp.zeros(2), 2))


def test_value_and_jacobian_is_the_residual_and_the_analytic_jacobian():
    from identify.fit._lm import value_and_jacobian

    u = jnp.array([-1.2, 1.0])
    r, J, ok = value_and_jacobian(rosenbrock, u)
    np.testing.assert_allclose(np.asarray(r), [10.0 * (1.0 - 1.44), 2.2], rtol=1e-15)
    np.testing.assert_allclose(np.asarray(J), [[-20.0 * -1.2, 10.0], [-1.0, 0.0]], rtol=1e-15)
    assert bool(ok)


def test_jacobian_with_the_proposal_takes_the_same_steps():
    """Residual and Jacobian from one pass at every proposal: the same path as the
    Jacobian after an accepted step, rejected steps included, and the same minimum."""
    s_a = lm_init(rosenbrock, jnp.array([-1.2, 1.0]), 1e-3, 2.0, 0.5, jacobian_with_proposal=True)
    s_b = lm_init(rosenbrock, jnp.array([-1.2, 1.0]), 1e-3, 2.0, 0.5)
    rejected = 0
    for _ in range(60):
        s_a = lm_step(rosenbrock, s_a, 0.5, True)
        s_b = lm_step(rosenbrock, s_b, 0.5)
        rejected += not bool(s_b.accepted)
        assert bool(s_a.accepted) == bool(s_b.accepted)
        for a, b in zip(jax.tree_util.tree_leaves(s_a), jax.tree_util.tree_leaves(s_b)):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-14)
    assert rejected > 0  # the comparison covered rejected steps
    np.testing.assert_allclose(np.asarray(s_a.u), [1.0, 1.0], atol=1e-8)
    # A proposal into the invalid half plane keeps the Jacobian of the current point.
    s = lm_init(half_plane, jnp.array([0.3, 0.0]), 1e-6, 2.0, 1.0, jacobian_with_proposal=True)
    s2 = lm_step(half_plane, s, 1.0, True)  # the Gauss-Newton step goes to u[0] = 1.0
    assert not bool(s2.accepted)
    np.testing.assert_array_equal(np.asarray(s2.J), np.asarray(s.J))
    np.testing.assert_array_equal(np.asarray(s2.u), np.asarray(s.u))


def test_steps_compiled_ahead_one_after_the_other():
    from identify.fit._lm import StepAhead

    first = StepAhead(rosenbrock, 2, 0.5)
    second = StepAhead(rosenbrock, 2, 0.5, True, after=first)
    s = lm_init(rosenbrock, jnp.array([-1.2, 1.0]), 1e-3, 2.0, 0.5, second)
    assert first.ready and second.ready and second.error is None
    s_b = lm_init(rosenbrock, jnp.array([-1.2, 1.0]), 1e-3, 2.0, 0.5, jacobian_with_proposal=True)
    for _ in range(10):
        s, s_b = second(s), lm_step(rosenbrock, s_b, 0.5, True)
    for a, b in zip(jax.tree_util.tree_leaves(s), jax.tree_util.tree_leaves(s_b)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_fits_in_chunks_are_the_fits_in_one_batch():
    """The global stage and the profile check run their fits in chunks of one compiled
    step (identify.fit._global._run_lm): each row's fit is the same whatever the chunk."""
    import equinox as eqx

    from identify.fit._global import _run_lm, chunk_rows

    class Held(eqx.Module):
        held: jnp.ndarray
        free_mask: jnp.ndarray

        def __call__(self, u, *, forward_mode=False):
            return rosenbrock(jnp.where(self.free_mask, u, self.held))

    U0 = jax.random.normal(jax.random.PRNGKey(3), (7, 2)) + jnp.array([-1.0, 1.0])
    masks = jnp.ones((7, 2), dtype=bool).at[2, 1].set(False)
    model = Held(jnp.zeros(2), jnp.ones(2, dtype=bool))
    whole = _run_lm(model, U0, U0, masks, 8, 0.5)
    for chunk in (3, 7, 1):
        parts = _run_lm(model, U0, U0, masks, 8, 0.5, chunk)
        for a, b in zip(parts, whole):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-13, atol=1e-15)
    assert float(whole[0][2, 1]) == float(U0[2, 1])  # the held entry stayed
    assert whole[3].shape == (7,) and bool(jnp.all(whole[3] > 0))  # each fit's damping
    assert chunk_rows(164, 13) == 28 and chunk_rows(20, 13) == 20 and chunk_rows(4, 13) == 4
    assert chunk_rows(53, 13) >= 26


def test_a_rejected_step_where_gauss_newton_predicts_less_than_ftol_converges():
    """MINPACK's test on the undamped step (identify.fit._steppers.LMStepper.terminate):
    the Gauss-Newton decrease of a linear residual is exactly the cost above its
    minimum, and a rejected step from a point that close to it ends the stage as
    converged, where one from farther away does not."""
    from identify.fit._options import Stopping
    from identify.fit._steppers import INVALID, LMStepper, StepInfo, gauss_newton_decrease

    rng = np.random.default_rng(0)
    A, b = rng.normal(size=(9, 3)), rng.normal(size=9)
    u_star = np.linalg.lstsq(A, b, rcond=None)[0]

    def cost(u):
        return 0.5 * float(np.sum((A @ u - b) ** 2))

    u0 = u_star + np.array([0.3, -0.2, 0.1])
    assert gauss_newton_decrease(A, A @ u0 - b) == pytest.approx(cost(u0) - cost(u_star), rel=1e-12)

    def info(u, accepted=False, note="step rejected: no decrease"):
        gn = gauss_newton_decrease(A, A @ u - b)
        return StepInfo(
            np.asarray(u), cost(u), cost(u), accepted, True, note, 1.0, {"mu": 1e-12}, gn
        )

    stop = Stopping(ftol=1e-4, gtol=0.0)
    near = u_star + 1e-4 * np.array([1.0, 1.0, 1.0])
    far = u0
    reason = LMStepper.terminate(None, info(near), info(near), stop)
    assert reason is not None and reason.startswith(LMStepper.converging)
    assert "predicted" in reason
    assert LMStepper.terminate(None, info(far), info(far), stop) is None
    # an invalid proposal says nothing about the minimum
    assert LMStepper.terminate(None, info(near, note=INVALID), info(near), stop) is None
