"""The mass matrix: Table 4, the hand-typed Eq. (3) of an independent implementation, and
its structure."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import GOES8, TABLE4_PRESENT, goes8
from reference import goes8_numpy as ref

import flexjax as fj
from flexjax._mass_matrix import mass_matrix_series


def test_table4_locked_frequencies():
    sc = goes8(modes={"array": 5, "sail": 5})
    f = np.asarray(fj.system_modes(sc, 0.0, locked=True).frequencies_hz)
    assert f.shape == (10,)
    np.testing.assert_allclose(f, TABLE4_PRESENT, rtol=5e-3)
    # The dominant component modes pair up as in Table 4's rows.
    modes = fj.system_modes(sc, 0.0, locked=True)
    assert modes.dominant[0] == "array.OP1" and modes.dominant[5] == "array.IP1"
    assert modes.dominant[8] == "array.T1"


@pytest.mark.parametrize("variant", [None, "table5"])
@pytest.mark.parametrize("theta_deg", [-90.0, 0.0, 45.0, 90.0])
def test_mass_matrix_matches_hand_typed_eq3(theta_deg, variant):
    """Autodiff Hessian of the kinetic energy == Eq. (3), (8), (9) typed by hand (corrected)."""
    sc = goes8(modes={"array": 5, "sail": 5}, variant=variant, theta_deg=theta_deg)
    p = ref.load_params(GOES8, 5, 5, variant=variant, theta_deg=theta_deg)
    th = np.radians(theta_deg)
    M, _, _, dM = (np.asarray(x) for x in _series_vs_hessian(sc, jnp.array([th])))
    M_ref = ref.mass_matrix(p, th)
    np.testing.assert_allclose(M, M_ref, rtol=0, atol=1e-11 * np.abs(M_ref).max())
    np.testing.assert_allclose(
        dM, ref.dmass_dtheta(p, th), rtol=0, atol=1e-11 * np.abs(M_ref).max()
    )
    assert np.linalg.eigvalsh(M).min() > 0


@eqx.filter_jit
def _series_vs_hessian(sc, t):
    ser = mass_matrix_series(sc)
    dM = jax.jacfwd(lambda x: fj.mass_matrix(sc, x))(t)[..., 0]
    return ser(t), fj.mass_matrix(sc, t), ser.derivative(t)[0], dM


def test_fourier_series_is_exact():
    sc = goes8()
    for th in np.linspace(-3, 3, 7):
        a, b, da, db = _series_vs_hessian(sc, jnp.array([th]))
        np.testing.assert_allclose(a, b, atol=1e-10)
        np.testing.assert_allclose(da, db, atol=1e-10)


def test_vector_field_matches_autodiff_definition():
    sc = goes8()
    dyn = fj.Dynamics(sc, jnp.array([0.4]), fj.make_schedule(sc, 0.0, 10.0))
    y = fj.periodic_state(sc, jnp.array([0.4]))
    y = y + 1e-3 * jax.random.normal(jax.random.PRNGKey(0), y.shape)
    both = eqx.filter_jit(lambda d, t, y: (d(t, y), d.reference(t, y)))
    for t in (0.1, 1.7, 3.5):
        a, b = both(dyn, t, y)
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12)


def test_vector_field_matches_independent_rhs():
    """flexjax's vector field == the NumPy reference's hand-derived G terms."""
    p = ref.load_params(GOES8, 5, 2)
    sc = goes8()
    theta0 = 0.3
    dyn = fj.Dynamics(sc, jnp.array([theta0]), fj.make_schedule(sc, 0.0, 10.0))
    rng = np.random.default_rng(1)
    y = np.asarray(fj.rest_state(sc)) + 1e-2 * rng.standard_normal(29)
    y[3:7] /= np.linalg.norm(y[3:7])
    t = 2.0  # two steps taken (at 0 and 1.69 s)
    theta_hat = theta0 + 2 * np.radians(0.007)
    np.testing.assert_allclose(
        np.asarray(dyn(t, jnp.asarray(y))),
        ref.rhs(t, y, p, theta0, theta_hat),
        rtol=1e-9,
        atol=1e-12,
    )


def test_mass_matrix_separable_in_joints():
    """No kinetic-energy term couples two joints, which the Fourier series relies on."""
    base = fj.load_spacecraft(GOES8)
    arr = base.appendage("array")
    sail = base.appendage("sail")
    second = fj.Appendage(
        name="array2",
        mode_names=arr.mode_names,
        mass=arr.mass,
        r_c=-arr.r_c,
        interface=arr.interface * jnp.array([1.0, -1.0, 1.0]),
        inertia=arr.inertia,
        mounting=jnp.eye(3),
        axis=jnp.array([0.0, 1.0, 0.0]),
        motor=arr.motor,
        alpha=arr.alpha,
        h=arr.h,
        frequency_hz=arr.frequency_hz,
        damping_ratio=arr.damping_ratio,
    )
    sc = fj.Spacecraft(name="two-arrays", bus=base.bus, appendages=(arr, second, sail))
    f = eqx.filter_jit(lambda sc, t: (mass_matrix_series(sc)(t), fj.mass_matrix(sc, t)))
    for th in ([0.3, -1.0], [2.0, 0.5]):
        a, b = f(sc, jnp.array(th))
        np.testing.assert_allclose(a, b, atol=1e-10)


@pytest.mark.parametrize("theta_deg", [-90.0, 0.0, 45.0])
def test_structured_mass_matrix_solve(theta_deg):
    """The Schur-complement solve of the field (identity modal block) against LAPACK, for
    GOES-8 and for the same spacecraft with sail modes dropped (another partition)."""
    from flexjax._eom import solve_mass_matrix

    rng = np.random.default_rng(3)
    for sc in (goes8(), goes8(modes={"sail": 0})):
        th = jnp.array([np.radians(theta_deg)])
        M = fj.mass_matrix(sc, th)
        n = M.shape[0]
        np.testing.assert_array_equal(np.asarray(M[7:, 7:]), np.eye(n - 7))
        f = jnp.asarray(rng.standard_normal(n)) * jnp.diag(M)
        x = solve_mass_matrix(M, f, 7)
        ref = jnp.linalg.solve(M, f)
        np.testing.assert_allclose(np.asarray(x), np.asarray(ref), rtol=1e-11, atol=1e-14)
