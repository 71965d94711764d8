"""Reverse mode through Kvaerno5Chord by replaying the accepted steps (flexjax/_replay.py),
against references that replay nothing: central differences of an independent explicit
solver at a tight tolerance (dopri8, no implicit stages, no kept matrix), diffrax's
Kvaerno5 in reverse mode (its own RecursiveCheckpointAdjoint; slow), and the forward stage
sensitivities of the same solver."""

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import array_attitude

import flexjax as fj

DURATION = 4.0
"""Three motor steps (0, 1.69, 3.38 s), one of them on a sample (1.69 s)."""
FREE = ("alpha_T1.y", "h_T1.y", "f_T1_hz")
U_REF = jnp.array([0.04, -0.03, 0.02])
"""The record the loss compares with: other parameters than those differentiated at (0)."""
EVERY = 5
"""Checkpoints every 5 steps: many segments, the last one partial."""


@pytest.fixture(scope="module")
def problem():
    attitude = array_attitude(FREE, DURATION)

    record = jax.jit(attitude)(U_REF)

    def loss(u, config=None, adjoint=None):
        return 0.5 * jnp.sum((attitude(u, config, adjoint) - record) ** 2)

    return loss


@pytest.fixture(scope="module")
def replay_gradient(problem):
    u0 = jnp.zeros(len(FREE))
    g = jax.jit(jax.grad(lambda u: problem(u, adjoint=fj.ReplayAdjoint(checkpoint_every=EVERY))))
    return np.asarray(g(u0))


@pytest.mark.slow
def test_replay_gradient_matches_central_differences(problem, replay_gradient):
    tight = fj.SolverConfig(solver="dopri8", rtol=1e-11, atol=1e-17)
    loss = jax.jit(lambda u: problem(u, tight, diffrax.ForwardMode()))
    step = 1e-4
    fd = np.array([(loss(step * e) - loss(-step * e)) / (2 * step) for e in np.eye(len(FREE))])
    err = np.abs(replay_gradient - fd).max() / np.abs(fd).max()
    print("replay gradient", replay_gradient, "central differences", fd, "error", err)
    assert np.all(np.isfinite(replay_gradient))
    assert err < 1e-5, err


@pytest.mark.slow
def test_replay_gradient_matches_forward_sensitivities(problem, replay_gradient):
    # Two derivatives of the same discrete solution, one forward through the stage
    # equations, one backward through their transposes (replayed from checkpoints).
    forward = np.asarray(jax.jit(jax.jacfwd(problem))(jnp.zeros(len(FREE))))
    err = np.abs(replay_gradient - forward).max() / np.abs(forward).max()
    print("replay against forward stage sensitivities:", err)
    assert err < 1e-7, err


@pytest.mark.slow
def test_replay_gradient_matches_kvaerno5_reverse_mode(problem, replay_gradient):
    kvaerno5 = fj.SolverConfig(solver="kvaerno5")
    reverse = np.asarray(jax.jit(jax.grad(lambda u: problem(u, kvaerno5)))(jnp.zeros(len(FREE))))
    err = np.abs(replay_gradient - reverse).max() / np.abs(reverse).max()
    print("replay against diffrax Kvaerno5 reverse mode:", err)
    # Measured 8.3e-7 at 3 s: the two solvers' discretisation errors, the same as between
    # the forward sensitivities and Kvaerno5.
    assert err < 1.5e-6, err


@pytest.mark.slow
def test_replay_gradient_does_not_depend_on_the_checkpoints(problem, replay_gradient):
    every_step = jax.jit(
        jax.grad(lambda u: problem(u, adjoint=fj.ReplayAdjoint(checkpoint_every=1)))
    )(jnp.zeros(len(FREE)))
    np.testing.assert_allclose(every_step, replay_gradient, rtol=1e-9)


def test_replay_adjoint_refuses_no_checkpoints():
    with pytest.raises(ValueError, match="checkpoint_every"):
        fj.ReplayAdjoint(checkpoint_every=0)
