"""CTS-like array: tensioned blanket and tip plate against continuum solutions,
modal identities, rigid properties, and gradients against finite differences."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import brentq

from flexjax import fem

L, W, SIGMA, P, EI, RHO, TIP = 6.5532, 1.2954, 0.6, 20.0, 1500.0, 0.2, 2.0
# Tip plate about its centre: a bar across z with some depth (I_yy != p w^2/12 keeps the
# bending and twisting strings from having identical frequencies).
J_TIP = jnp.diag(jnp.array([TIP * W**2 / 12, TIP * W**2 / 8, 0.0]))


def _params(**kw):
    d = dict(
        length=L,
        width=W,
        sigma=SIGMA,
        tension=P,
        boom_EI=EI,
        boom_rho=RHO,
        tip_mass=TIP,
        tip_inertia=J_TIP,
    )
    d.update(kw)
    return fem.CTSArray(**d)


def _modes(params, mesh, n_modes=None):
    s = fem.cts_structure(params, mesh)
    return s, fem.component_modes(s, fem.cts_constraint(mesh, params.width), n_modes)


def _twist_fraction(mesh, s, modes):
    phi = np.asarray(modes.phi)
    anti = 0.5 * (phi - mesh.mirror @ phi)
    return np.einsum("ij,ik,kj->j", anti, np.asarray(s.M), anti)


def _tip_roots(ratio, k):
    """Roots of x tan x = ratio (string / torsional string with an end inertia)."""
    return np.array(
        [
            brentq(
                lambda x: x * np.tan(x) - ratio, n * np.pi + 1e-12, n * np.pi + np.pi / 2 - 1e-12
            )
            for n in range(k)
        ]
    )


def _continuum(k):
    c = np.sqrt(P / (SIGMA * W))  # wave speed of both the bending and the twisting string
    bend = _tip_roots(SIGMA * W * L / TIP, k) * c / L / (2 * np.pi)
    twist = _tip_roots((SIGMA * W**3 / 12) * L / float(J_TIP[1, 1]), k) * c / L / (2 * np.pi)
    return bend, twist


def test_taut_string_with_tip_mass_and_twisting_blanket_match_continuum():
    # Blanket only (no boom), chord constraint: bending = taut string with tip mass p,
    # twisting = torsional string with the plate's inertia; frequency eq. x tan x = ratio.
    mesh = fem.cts_mesh(80, 2, across="chord", boom=False)
    s, m = _modes(_params(), mesh)
    tf = _twist_fraction(mesh, s, m)
    f = np.asarray(m.frequency_hz)
    bend_fe, twist_fe = f[tf < 0.5][:4], f[tf > 0.5][:4]
    assert np.all((tf < 1e-12) | (tf > 1 - 1e-12))  # symmetric and antisymmetric split exactly
    bend, twist = _continuum(4)
    np.testing.assert_allclose(bend_fe, bend, rtol=1e-3)
    np.testing.assert_allclose(twist_fe, twist, rtol=1e-3)


def test_eq103_twist_constraint_matches_continuum_and_converges_at_order_two():
    _, twist = _continuum(3)
    errs = []
    for ny in (10, 20, 40):
        mesh = fem.cts_mesh(ny, 4, across="twist", boom=False)
        _, m = _modes(_params(), mesh)
        errs.append(np.abs(np.asarray(m.frequency_hz[:3]) / twist - 1))
    errs = np.array(errs)
    assert np.all(errs[-1] < 2e-3), errs[-1]
    rates = np.log2(errs[:-1] / errs[1:])
    assert np.all(rates > 1.9) and np.all(rates < 2.1), rates


def test_rigid_mass_matrix_is_exact_on_the_directions_the_model_moves():
    mesh = fem.cts_mesh(12, 4)
    p = _params()
    s = fem.cts_structure(p, mesh)
    m, rc, I = fem.cts_rigid_properties(p, mesh)
    M6 = fem.rigid_body_mass(m, rc, I + m * fem.skew(rc) @ fem.skew(rc))
    RMR = np.asarray(fem.rigid_mass_matrix(s))
    M6 = np.asarray(M6)
    idx = [0, 4, 5]  # x translation, rotations about y (twist) and z (out-of-plane bending)
    np.testing.assert_allclose(RMR[np.ix_(idx, idx)], M6[np.ix_(idx, idx)], rtol=1e-12, atol=1e-10)
    other = [1, 2, 3]
    np.testing.assert_allclose(RMR[other], 0.0, atol=1e-14)


@pytest.mark.parametrize("across", ["chord", "free"])
def test_modal_identities_with_all_modes(across):
    # sum_j [alpha; h][alpha; h]^T + M_root = R^T M R, exactly (Craig-Bampton); M_root is
    # the interface residual mass (see flexjax/fem/_modes.py) and falls as O(h).
    res = []
    for ny in (8, 16, 32):
        mesh = fem.cts_mesh(ny, 4, across=across)
        p = _params(transverse_stress=2.0 if across == "free" else 0.0)
        s, modes = _modes(p, mesh)
        C = jnp.asarray(fem.cts_constraint(mesh, p.width))
        MR = s.M @ s.R
        Mc = C.T @ s.M @ C
        M_root = s.R.T @ MR - MR.T @ C @ jnp.linalg.solve(Mc, C.T @ MR)
        S = fem.modal_sums(modes)
        np.testing.assert_allclose(S + M_root, fem.rigid_mass_matrix(s), rtol=0, atol=1e-10 * 180)
        mass = float(fem.rigid_mass_matrix(s)[0, 0])
        res.append(1 - float(S[0, 0]) / mass)
    res = np.array(res)
    assert np.all(res > 0) and res[-1] < 0.01
    rates = np.log2(res[:-1] / res[1:])
    assert np.all(rates > 0.9), rates


def test_orthonormal_modes_and_positive_frequencies():
    mesh = fem.cts_mesh(10, 4)
    s, m = _modes(_params(), mesh)
    np.testing.assert_allclose(m.phi.T @ s.M @ m.phi, np.eye(m.phi.shape[1]), atol=1e-10)
    assert np.all(np.diff(np.asarray(m.frequency_hz)) >= 0) and float(m.frequency_hz[0]) > 0


def test_gradients_against_finite_differences():
    # d(out)/d(log x) for x = blanket tension and boom EI, central differences in log x.
    # The eigensolution carries ~1e-9 relative noise (K spans ~8 decades), hence the step.
    mesh = fem.cts_mesh(10, 2)

    def out(logs):
        t, ei = P * jnp.exp(logs[0]), EI * jnp.exp(logs[1])
        _, m = _modes(_params(tension=t, boom_EI=ei), mesh, 6)
        return jnp.concatenate([m.frequency_hz, m.alpha[:, 0], m.h[:, 1], m.h[:, 2]])

    x0 = jnp.zeros(2)
    f = np.asarray(out(x0)[:6])
    # well-separated modes only (eigenvector gradients need distinct eigenvalues)
    gaps = np.minimum(np.r_[np.inf, np.diff(f)], np.r_[np.diff(f), np.inf]) / f
    keep = np.where(gaps > 0.02)[0]
    assert len(keep) >= 4
    sel = np.concatenate([keep + 6 * k for k in range(4)])
    J = np.asarray(jax.jacfwd(out)(x0))
    np.testing.assert_allclose(np.asarray(jax.jacrev(out)(x0)), J, rtol=1e-8, atol=1e-9)
    scale = np.abs(np.asarray(out(x0))).max()
    for i in range(2):
        e = np.zeros(2)
        e[i] = 1e-4
        fd = (np.asarray(out(x0 + e)) - np.asarray(out(x0 - e))) / 2e-4
        np.testing.assert_allclose(J[sel, i], fd[sel], rtol=1e-4, atol=1e-5 * scale)
    # frequencies rise with tension and boom stiffness (twist modes do not see the boom)
    assert np.all(J[:6, 0] > 0) and np.all(J[:6, 1] > -1e-9) and J[:6, 1].max() > 0.01
