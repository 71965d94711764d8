"""The stepping simulation: an independent implementation, conservation laws, the periodic
steady state, gradients, and compilation."""

import math

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import GOES8, goes8
from reference import goes8_numpy as ref

import flexjax as fj
from flexjax import _simulate

T_STEP = 1.69
DELTA = math.radians(0.007)


def _rel(a, b):
    return float(np.abs(np.asarray(a) - np.asarray(b)).max() / np.abs(np.asarray(b)).max())


@pytest.mark.parametrize(("theta_deg", "variant"), [(0.0, None), (90.0, "table5")])
def test_agrees_with_independent_scipy_implementation(theta_deg, variant):
    """10 s of stepping from rest: flexjax (default Kvaerno5Chord, rtol 1e-7) vs NumPy/SciPy
    DOP853."""
    sc = goes8(variant=variant, theta_deg=theta_deg)
    p = ref.load_params(GOES8, 5, 2, variant=variant, theta_deg=theta_deg)
    t_ref, rpy_ref, _ = ref.simulate(
        p, theta_deg, 10.0, 100.0, method="DOP853", rtol=1e-11, atol=1e-15
    )
    sim = fj.simulate(sc, math.radians(theta_deg), duration_s=10.0, fs_hz=100.0, start="rest")
    n = sim.t.shape[0]
    np.testing.assert_allclose(sim.t, t_ref[:n], atol=1e-12)
    assert _rel(sim.attitude_urad, rpy_ref[:n]) < 1e-4


@pytest.mark.slow
def test_explicit_solver_agrees_with_implicit():
    sc = goes8()
    kw = dict(duration_s=5.0, fs_hz=100.0)
    a = fj.simulate(sc, 0.0, **kw).attitude_urad
    b = fj.simulate(sc, 0.0, config=fj.SolverConfig(solver="dopri8"), **kw).attitude_urad
    assert _rel(a, b) < 1e-5


def test_conservation_without_motor_and_damping():
    """Free joint, no damping, nonzero speeds: momentum (inertial) and energy conserved."""
    sc = goes8()
    rng = np.random.default_rng(0)
    y0 = np.array(fj.rest_state(sc))
    y0[7:15] = 1e-3 * rng.standard_normal(8)  # joint offset and modal amplitudes
    y0[15:] = 1e-3 * rng.standard_normal(14)  # V, omega, thetadot, etadot
    y0 = jnp.asarray(y0)
    theta0 = jnp.array([0.2])
    cfg = fj.SolverConfig(solver="kvaerno5", rtol=1e-12, atol=1e-16, max_steps=2_000_000)
    sim = fj.simulate(
        sc,
        theta0,
        duration_s=20.0,
        fs_hz=2.0,
        start="given",
        y0=y0,
        config=cfg,
        save_states=True,
        motor=False,
        damping=False,
    )
    P0, H0, E0 = fj.invariants(sc, theta0, y0)
    for y in sim.states[1:]:
        P, H, E = fj.invariants(sc, theta0, y)
        assert float(jnp.linalg.norm(P - P0) / jnp.linalg.norm(P0)) < 1e-9
        assert float(jnp.linalg.norm(H - H0) / jnp.linalg.norm(H0)) < 1e-9
        assert abs(float((E - E0) / E0)) < 1e-9
    # ... and the motion is not trivial: the joint and the bus turn.
    assert float(jnp.abs(sim.states[-1, 7] - y0[7])) > 1e-3


def _flex(y, k):
    """Flexible state (theta - theta_hat, eta, rates) after k steps."""
    y = np.asarray(y)
    return np.concatenate([[y[7] - k * DELTA], y[8:15], y[22:]])


def test_steady_state_repeats_each_period():
    sc = goes8()
    n = int(round(T_STEP * 100))
    sim = fj.simulate(sc, 0.0, duration_s=3 * T_STEP + 0.01, fs_hz=100.0, save_states=True)
    z0 = _flex(fj.periodic_state(sc, jnp.zeros(1)), 0)
    for k in (1, 2, 3):
        # Up to the slow change of theta itself (0.007 deg a period): ~7e-6 per period.
        assert _rel(_flex(sim.states[k * n], k), z0) < 2e-5 * k
    a = np.asarray(sim.attitude_urad)
    inc1, inc2 = a[n : 2 * n] - a[:n], a[2 * n : 3 * n] - a[n : 2 * n]
    assert np.abs(inc2 - inc1).max() < 1e-5 * np.abs(a).max()
    # The rigid-body drift: the bus pitches back as the array steps forward.
    assert inc1[0, 1] < 0


def test_from_rest_converges_to_steady_state():
    """From rest the transient decays onto the periodic orbit (damping raised to 5 % so
    that this takes ~100 s instead of ~15 min; the default 0.5 % case is the same code)."""
    sc = goes8(damping_ratio=0.05)
    n = int(round(T_STEP * 100))
    k_end = 60
    sim = fj.simulate(
        sc,
        0.0,
        duration_s=k_end * T_STEP + 0.01,
        fs_hz=100.0,
        start="rest",
        save_states=True,
        config=fj.SolverConfig(solver="dopri8"),
    )
    # Compare with the periodic state at the current angle theta0 + k delta (the array
    # turns 0.007 deg a step, which changes M(theta) and so the periodic state slowly).
    errs = [
        _rel(_flex(sim.states[k * n], k), _flex(fj.periodic_state(sc, jnp.array([k * DELTA])), 0))
        for k in (1, 20, 40, k_end)
    ]
    assert errs[0] > 0.2  # far from it at first
    assert errs[1] > errs[2] > errs[3]
    assert errs[3] < 1e-5


def test_phase_shifts_the_steps():
    sc = goes8()
    kw = dict(duration_s=3 * T_STEP + 0.01, fs_hz=100.0)
    a = fj.simulate(sc, 0.0, **kw).attitude_urad
    traces = _simulate.num_traces()
    b = fj.simulate(sc, 0.0, phase_s=0.69, **kw).attitude_urad
    assert _simulate.num_traces() == traces  # the phase is traced, not static
    # Shifting the steps by 0.69 s: b(t) is a(t + T - 0.69) re-referenced to its start.
    k = int(round((T_STEP - 0.69) * 100))
    n = int(round(T_STEP * 100))
    seg = np.asarray(a[k : k + n] - a[k])
    assert np.abs(np.asarray(b[:n]) - seg).max() < 1e-5 * np.abs(seg).max()


def _score(sc, duration=1.5, solver="kvaerno5chord"):
    sim = fj.simulate(
        sc,
        0.0,
        duration_s=duration,
        fs_hz=50.0,
        config=fj.SolverConfig(rtol=1e-10, atol=1e-16, solver=solver),
        throw=False,
    )
    a = sim.attitude_urad
    a = a - jnp.mean(a, axis=0)
    return jnp.sum(a**2) / a.shape[0]


def _with(sc, h_entry=None, f_T1=None):
    arr = sc.appendage("array")
    if h_entry is not None:
        (i, j), val = h_entry
        arr = eqx.tree_at(lambda a: a.h, arr, arr.h.at[i, j].set(val))
    if f_T1 is not None:
        arr = eqx.tree_at(lambda a: a.frequency_hz, arr, arr.frequency_hz.at[3].set(f_T1))
    return eqx.tree_at(lambda s: s.appendages[0], sc, arr)


def _put(sc, p):
    """h_IP1.x, h_T1.y, f_T1 [Hz] from the vector ``p``."""
    arr = sc.appendage("array")
    h = arr.h.at[0, 1].set(p[0]).at[1, 3].set(p[1])
    arr = eqx.tree_at(lambda a: (a.h, a.frequency_hz), arr, (h, arr.frequency_hz.at[3].set(p[2])))
    return eqx.tree_at(lambda s: s.appendages[0], sc, arr)


@pytest.mark.parametrize(
    "solver, mode",
    [
        pytest.param("kvaerno5chord", "forward", marks=pytest.mark.slow),
        pytest.param("kvaerno5", "reverse", marks=pytest.mark.slow),
    ],
)
def test_gradients_match_finite_differences(solver, mode):
    """d(score)/d(h_IP1.x, h_T1.y, f_T1): the default solver in forward mode (the only mode
    it allows), diffrax's Kvaerno5 in reverse mode, against central differences."""
    sc = goes8()
    arr = sc.appendage("array")
    p0 = jnp.array([arr.h[0, 1], arr.h[1, 3], arr.frequency_hz[3]])

    def f(p):
        return _score(_put(sc, p), solver=solver)

    grads = np.asarray(jax.jit(jax.jacfwd(f) if mode == "forward" else jax.grad(f))(p0))
    fj_ = jax.jit(f)
    for k, eps in enumerate(
        [1e-4 * max(1.0, abs(float(p0[0]))), 1e-4 * max(1.0, abs(float(p0[1]))), 1e-5]
    ):
        e = jnp.zeros(3).at[k].set(eps)
        fd = (float(fj_(p0 + e)) - float(fj_(p0 - e))) / (2 * eps)
        assert np.isfinite(grads[k])
        assert grads[k] == pytest.approx(fd, rel=2e-4, abs=1e-6 * abs(fd) + 1e-12), k


def test_diffrax_reverse_mode_through_the_default_solver_is_refused():
    sc = goes8()
    with pytest.raises(ValueError, match="ReplayAdjoint"):
        fj.simulate(
            sc, 0.0, duration_s=1.0, fs_hz=50.0, adjoint=diffrax.RecursiveCheckpointAdjoint()
        )


def test_no_recompilation_for_new_parameter_values():
    sc = goes8()
    kw = dict(duration_s=1.0, fs_hz=50.0)
    fj.simulate(sc, 0.0, **kw)
    before = _simulate.num_traces()
    for k in range(3):
        sc2 = _with(sc, h_entry=((1, 3), 4.0 + 0.1 * k), f_T1=1.8 + 0.01 * k)
        out = fj.simulate(sc2, 0.1 * k, **kw)
        assert out.attitude.dtype == jnp.float64
    assert _simulate.num_traces() == before


def test_solver_failure_is_a_clear_error():
    sc = goes8()
    with pytest.raises(fj.SimulationError, match="step limit"):
        fj.simulate(sc, 0.0, duration_s=2.0, fs_hz=50.0, config=fj.SolverConfig(max_steps=20))
    sim = fj.simulate(
        sc, 0.0, duration_s=2.0, fs_hz=50.0, config=fj.SolverConfig(max_steps=20), throw=False
    )
    assert sim.result == diffrax.RESULTS.max_steps_reached
