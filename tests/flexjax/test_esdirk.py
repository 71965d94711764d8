"""The chord-iteration Kvaerno5 solver against diffrax's Kvaerno5 and exact solutions."""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest

import flexjax as fj

jax.config.update("jax_enable_x64", True)


def _solve(solver, f, y0, t1, rtol, atol, ts):
    ctrl = diffrax.PIDController(rtol=rtol, atol=atol)
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(f),
        solver,
        0.0,
        t1,
        1e-3,
        y0,
        saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=ctrl,
        max_steps=200_000,
    )
    return sol


def _stiff_linear_system():
    """y' = A y with eigenvalues from -1e4 to -0.1 and an oscillation."""
    rng = np.random.default_rng(1)
    Q, _ = np.linalg.qr(rng.standard_normal((6, 6)))
    L = np.diag([-1e4, -300.0, -0.1, -2.0, 0.0, 0.0])
    L[4, 5], L[5, 4] = 5.0, -5.0
    return jnp.asarray(Q @ L @ Q.T), jnp.asarray(rng.standard_normal(6))


def test_stiff_linear_system_exact():
    """The stiff linear system against its exact solution by expm."""
    A, y0 = _stiff_linear_system()
    ts = jnp.linspace(0.0, 3.0, 31)
    rtol, atol = 1e-8, 1e-10
    sol = _solve(fj.Kvaerno5Chord(), lambda t, y, a: A @ y, y0, 3.0, rtol, atol, ts)
    exact = jnp.stack([jax.scipy.linalg.expm(A * t) @ y0 for t in ts])
    assert float(jnp.max(jnp.abs(sol.ys - exact))) < 1e-6


def test_tolerances_come_from_the_step_size_controller():
    """By default rtol, atol and norm of the stage iterations are the controller's (as for
    diffrax's implicit solvers): the same steps as with them given to the root finder.
    Without a controller to take them from, ``step`` asks for them."""
    A, y0 = _stiff_linear_system()
    ts = jnp.linspace(0.0, 3.0, 4)
    rtol, atol = 1e-8, 1e-10
    f = lambda t, y, a: A @ y  # noqa: E731
    given = fj.Kvaerno5Chord(
        root_finder=diffrax.VeryChord(rtol=rtol, atol=atol, norm=optx.rms_norm)
    )
    a = _solve(fj.Kvaerno5Chord(), f, y0, 3.0, rtol, atol, ts)
    b = _solve(given, f, y0, 3.0, rtol, atol, ts)
    assert int(a.stats["num_steps"]) == int(b.stats["num_steps"])
    np.testing.assert_array_equal(np.asarray(a.ys), np.asarray(b.ys))
    term = diffrax.ODETerm(f)
    state = fj.Kvaerno5Chord().init(term, 0.0, 1e-3, y0, None)
    with pytest.raises(ValueError, match="step-size controller"):
        fj.Kvaerno5Chord().step(term, 0.0, 1e-3, y0, None, state, jnp.array(False))


def test_nonlinear_van_der_pol_matches_diffrax():
    """Stiff, strongly nonlinear (mu = 100): the kept Jacobian must be refreshed."""
    mu = 100.0

    def f(t, y, args):
        return jnp.array([y[1], mu * ((1 - y[0] ** 2) * y[1]) - y[0]])

    y0 = jnp.array([2.0, 0.0])
    ts = jnp.linspace(0.0, 150.0, 16)
    rtol, atol = 1e-8, 1e-10
    a = _solve(fj.Kvaerno5Chord(), f, y0, 150.0, rtol, atol, ts)
    ref = _solve(diffrax.Kvaerno5(), f, y0, 150.0, 1e-12, 1e-14, ts)
    assert float(jnp.max(jnp.abs(a.ys[:, 0] - ref.ys[:, 0]))) < 1e-4
    assert int(a.stats["num_steps"]) < 50_000


@pytest.mark.slow
def test_stepping_problem_agrees_with_diffrax_kvaerno5():
    sc = fj.load_spacecraft("identify/data/goes8.toml")
    kw = dict(duration_s=5.0, fs_hz=100.0, start="rest")
    ref = fj.simulate(
        sc, 0.0, config=fj.SolverConfig(solver="dopri8", rtol=1e-12, atol=1e-18), **kw
    )
    ours = fj.simulate(sc, 0.0, config=fj.SolverConfig(solver="kvaerno5chord"), **kw)
    theirs = fj.simulate(sc, 0.0, config=fj.SolverConfig(solver="kvaerno5"), **kw)
    scale = float(jnp.max(jnp.abs(ref.attitude)))
    e_ours = float(jnp.max(jnp.abs(ours.attitude - ref.attitude))) / scale
    e_theirs = float(jnp.max(jnp.abs(theirs.attitude - ref.attitude))) / scale
    # Same tableau, same controller: errors of the same size, and small.
    assert e_ours < 1e-6
    assert e_ours < 3 * e_theirs + 1e-9
    # At most as many steps: fewer, as its stage times stay within the step
    # (clip_stage_times), so steps ending on a motor step are not rejected over and over.
    assert int(ours.num_steps) <= 1.02 * int(theirs.num_steps)


@pytest.mark.slow  # 3 compilations (~35 s); stepping_problem_agrees_with_diffrax_kvaerno5 stays
def test_tightening_tolerance_converges():
    sc = fj.load_spacecraft("identify/data/goes8.toml")
    kw = dict(duration_s=4.0, fs_hz=100.0, start="rest")
    ref = fj.simulate(
        sc, 0.0, config=fj.SolverConfig(solver="dopri8", rtol=1e-12, atol=1e-18), **kw
    )
    errs = []
    for rtol in (1e-6, 1e-8, 1e-10):
        cfg = fj.SolverConfig(solver="kvaerno5chord", rtol=rtol, atol=rtol * 1e-6)
        sim = fj.simulate(sc, 0.0, config=cfg, **kw)
        errs.append(float(jnp.max(jnp.abs(sim.attitude - ref.attitude))))
    assert errs[1] < 0.1 * errs[0] and errs[2] < 0.1 * errs[1], errs


@pytest.mark.slow  # ~1 min: the default suite checks the gradients against FD (test_simulation)
def test_forward_mode_gradient_matches_diffrax_reverse_mode():
    """Kvaerno5Chord in forward mode (its only mode: reverse mode through it is wrong,
    flexjax/_esdirk.py) against diffrax's Kvaerno5 in reverse mode, over a record with
    motor steps and rejected steps."""
    from jax.flatten_util import ravel_pytree

    sc = fj.load_spacecraft("identify/data/goes8.toml")
    arr = sc.appendage("array")
    kw = dict(duration_s=2.5, fs_hz=20.0, phase_s=1.0, throw=False)
    p0, unravel = ravel_pytree((arr.h, arr.damping_ratio, arr.frequency_hz))

    def put(p):
        h, z, f = unravel(p)
        a = eqx.tree_at(lambda q: (q.h, q.damping_ratio, q.frequency_hz), arr, (h, z, f))
        return eqx.tree_at(lambda s: s.appendages[0], sc, a)

    w = jnp.asarray(np.random.default_rng(0).standard_normal((50, 3)))

    def score(p, solver):
        cfg = fj.SolverConfig(solver=solver, rtol=1e-10, atol=1e-16)
        return jnp.sum(w * fj.simulate(put(p), 0.0, config=cfg, **kw).attitude_urad)

    g = jax.jit(jax.grad(lambda p: score(p, "kvaerno5")))(p0)
    v = jnp.asarray(np.random.default_rng(1).standard_normal(p0.shape)) * p0
    _, jv = jax.jit(lambda p, v: jax.jvp(lambda q: score(q, "kvaerno5chord"), (p,), (v,)))(p0, v)
    cfg = fj.SolverConfig(rtol=1e-10, atol=1e-16)
    assert int(fj.simulate(sc, 0.0, config=cfg, **kw).num_rejected) > 0
    assert float(jv) == pytest.approx(float(g @ v), rel=1e-6)
