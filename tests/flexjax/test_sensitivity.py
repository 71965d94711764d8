"""Stage sensitivities of Kvaerno5Chord (flexjax/_sensitivity.py) against an independent
solver's derivatives: forward mode through the explicit dopri8 at a tight tolerance, which
has no implicit stages, no kept matrix and no chord iterations."""

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import array_attitude, array_parameters, goes8

import flexjax as fj

DURATION = 12.0
FREE = ("alpha_T1.y", "h_T1.y", "f_T1_hz")
"""Three parameters whose columns ``diffrax.ForwardMode`` through kvaerno5chord gets worst
(alpha_T1.y, h_T1.y: 6 % and 12 % at 20 s) and best (f_T1: 4e-6)."""


@pytest.fixture(scope="module")
def jacobians():
    attitude = array_attitude(FREE, DURATION)
    u0 = jnp.zeros(len(FREE))

    tight = fj.SolverConfig(solver="dopri8", rtol=1e-11, atol=1e-17)
    exact = jax.jit(jax.jacfwd(lambda u: attitude(u, tight, diffrax.ForwardMode())))(u0)
    stage = jax.jit(jax.jacfwd(attitude))(u0)  # the default adjoint
    plain = jax.jit(attitude)(u0)
    stage_primal = jax.jit(lambda u: attitude(u, adjoint=fj.StageSensitivities()))(u0)
    return (
        np.asarray(exact).reshape(-1, len(FREE)),
        np.asarray(stage).reshape(-1, len(FREE)),
        np.asarray(plain),
        np.asarray(stage_primal),
    )


@pytest.mark.slow
def test_stage_sensitivities_match_an_independent_solver(jacobians):
    exact, stage, _, _ = jacobians
    assert np.all(np.isfinite(stage))
    err = np.abs(stage - exact).max(0) / np.abs(exact).max(0)
    print("stage sensitivities against dopri8, per column:", err)
    # The default, two tangent iterations per stage: measured 9.0e-7, 1.5e-6 and 1.6e-6
    # (the discretisation error at rtol 1e-7). Measured at 12 s with one:
    # 3.0e-4, 2.1e-4 and 1.6e-6; diffrax.ForwardMode through the same solver: 2.4e-2,
    # 4.2e-2 and 4.5e-6 (so this bound fails for both).
    assert err.max() < 1e-5, err


@pytest.mark.slow
def test_stage_sensitivities_leave_the_simulation_unchanged(jacobians):
    _, _, plain, stage_primal = jacobians
    np.testing.assert_array_equal(plain, stage_primal)


@pytest.mark.parametrize(
    "adjoint, derivative",
    [
        (fj.StageSensitivities(), lambda f, x: jax.jvp(f, (x,), (jnp.ones_like(x),))),
        (fj.ReplayAdjoint(), lambda f, x: jax.grad(lambda y: f(y).sum())(x)),
    ],
    ids=["StageSensitivities-jvp", "ReplayAdjoint-grad"],
)
def test_derivatives_refuse_a_phase_tangent(adjoint, derivative):
    """The stage sensitivities (forward) and the replay (reverse) differentiate the
    parameters at fixed step times: a derivative by the motor's phase is refused."""
    sc = goes8(theta_deg=0.0)

    def f(phase):
        return fj.simulate(
            sc, 0.0, duration_s=1.0, fs_hz=50.0, phase_s=phase, adjoint=adjoint, throw=False
        ).attitude

    with pytest.raises(ValueError, match="step times"):
        derivative(f, jnp.asarray(0.3))


@pytest.mark.parametrize(
    "adjoint, solver",
    [(fj.StageSensitivities(), "tsit5"), (fj.ReplayAdjoint(), "kvaerno5")],
    ids=["StageSensitivities", "ReplayAdjoint"],
)
def test_derivatives_only_for_kvaerno5chord(adjoint, solver):
    """Both derivatives are those of the default solver's steps: another solver is refused."""
    with pytest.raises(ValueError, match="kvaerno5chord"):
        fj.simulate(
            goes8(theta_deg=0.0),
            0.0,
            duration_s=1.0,
            fs_hz=50.0,
            config=fj.SolverConfig(solver=solver),
            adjoint=adjoint,
        )


TABLE5 = (
    "alpha_IP1.x",
    "alpha_IP1.y",
    "alpha_IP1.z",
    "alpha_T1.x",
    "alpha_T1.y",
    "alpha_T1.z",
    "h_IP1.x",
    "h_IP1.y",
    "h_IP1.z",
    "h_T1.x",
    "h_T1.y",
    "h_T1.z",
    "f_T1_hz",
)
"""The 13 parameters of Table 5 (``identify.parameters.NAMES``), as the fit frees them."""


@pytest.mark.slow
def test_thirteen_column_jacobian_matches_diffrax_kvaerno5():
    """All 13 tangents together (one batch through each stage, with the state's kept
    iteration matrix) against an independent implicit solver: diffrax's ``Kvaerno5``, its
    own Newton iterations differentiated in forward mode."""
    spacecraft = array_parameters(goes8(theta_deg=0.0), TABLE5)
    u0 = jnp.zeros(len(TABLE5))

    def attitude(u, config=None, adjoint=None):
        return fj.simulate(
            spacecraft(u),
            0.0,
            duration_s=4.0,
            fs_hz=100.0,
            config=config,
            adjoint=adjoint,
            throw=False,
        ).attitude_urad

    stage = np.asarray(jax.jit(jax.jacfwd(attitude))(u0)).reshape(-1, len(TABLE5))
    k5 = fj.SolverConfig(solver="kvaerno5")
    reference = jax.jit(jax.jacfwd(lambda u: attitude(u, k5, diffrax.ForwardMode())))(u0)
    reference = np.asarray(reference).reshape(-1, len(TABLE5))
    err = np.abs(stage - reference).max() / np.abs(reference).max()
    print("13-column Jacobian against diffrax Kvaerno5 (of its largest entry):", err)
    assert np.all(np.isfinite(stage))
    assert err < 1e-6, err
