"""Element matrices against Gauss quadrature of their shape functions (Eq. 97-101)."""

import jax.numpy as jnp
import numpy as np
import pytest

from flexjax import fem

G = np.polynomial.legendre.leggauss(6)


def _gauss(f, h):
    x, w = G
    return sum(wi * f(0.5 * h * (xi + 1)) for xi, wi in zip(x, w, strict=True)) * 0.5 * h


def _hermite(s, L):
    x = s / L
    N = np.array(
        [
            1 - 3 * x**2 + 2 * x**3,
            L * (x - 2 * x**2 + x**3),
            3 * x**2 - 2 * x**3,
            L * (-(x**2) + x**3),
        ]
    )
    dN = (
        np.array(
            [
                -6 * x + 6 * x**2,
                L * (1 - 4 * x + 3 * x**2),
                6 * x - 6 * x**2,
                L * (-2 * x + 3 * x**2),
            ]
        )
        / L
    )
    d2N = np.array([-6 + 12 * x, L * (-4 + 6 * x), 6 - 12 * x, L * (-2 + 6 * x)]) / L**2
    return N, dN, d2N


@pytest.mark.parametrize("L", [0.3, 1.7])
def test_beam_matrices_from_hermite_shape_functions(L):
    EI, P, rho = 2.3, -4.1, 0.7
    KE = _gauss(lambda s: EI * np.outer(_hermite(s, L)[2], _hermite(s, L)[2]), L)
    KG = _gauss(lambda s: P * np.outer(_hermite(s, L)[1], _hermite(s, L)[1]), L)
    M = _gauss(lambda s: rho * np.outer(_hermite(s, L)[0], _hermite(s, L)[0]), L)
    np.testing.assert_allclose(fem.beam_elastic_stiffness(EI, L), KE, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(fem.beam_initial_stress_stiffness(P, L), KG, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(fem.beam_mass(rho, L), M, rtol=1e-12, atol=1e-12)


def test_plate_matrices_from_bilinear_shape_functions():
    a, e, Nyy, Nzz, sigma = 0.4, 0.9, 3.0, 0.5, 1.3
    x, w = G

    def N(z, y):  # node order of Fig. 8: (z0,y0), (z0+a,y0), (z0,y0+e), (z0+a,y0+e)
        return np.array(
            [(1 - z / a) * (1 - y / e), z / a * (1 - y / e), (1 - z / a) * y / e, z / a * y / e]
        )

    def dN(z, y):
        dz = np.array([-(1 - y / e), 1 - y / e, -y / e, y / e]) / a
        dy = np.array([-(1 - z / a), -z / a, 1 - z / a, z / a]) / e
        return dz, dy

    K = np.zeros((4, 4))
    M = np.zeros((4, 4))
    for xi, wi in zip(x, w, strict=True):
        for xj, wj in zip(x, w, strict=True):
            z, y = 0.5 * a * (xi + 1), 0.5 * e * (xj + 1)
            wt = wi * wj * 0.25 * a * e
            dz, dy = dN(z, y)
            K += wt * (Nyy * np.outer(dy, dy) + Nzz * np.outer(dz, dz))
            M += wt * sigma * np.outer(N(z, y), N(z, y))
    np.testing.assert_allclose(fem.plate_initial_stress_stiffness(Nyy, a, e, Nzz), K, rtol=1e-12)
    np.testing.assert_allclose(fem.plate_mass(sigma, a, e), M, rtol=1e-12)


def test_plate_matrices_match_the_legible_entries_of_eq97_eq98():
    # The OCR of Eq. (97)-(98) shows the lower triangles [2; -2 2; -1 1 2; 1 -1 -2 2] and
    # [4; 2 4; 1 2 4; 2 1 2 4], in the report's node order (around the element):
    # 1 = (z0, y0), 2 = (z0, y0+e), 3 = (z0+a, y0+e), 4 = (z0+a, y0). Prefactors P0/(6e)
    # (P0 = N_yy a, the load on the element) and sigma a e / 36.
    perm = [0, 2, 3, 1]
    a, e, P0, sigma = 0.4, 0.9, 2.0, 1.5
    Kr = np.array([[2, -2, -1, 1], [-2, 2, 1, -1], [-1, 1, 2, -2], [1, -1, -2, 2]]) * P0 / (6 * e)
    Mr = np.array([[4, 2, 1, 2], [2, 4, 2, 1], [1, 2, 4, 2], [2, 1, 2, 4]]) * sigma * a * e / 36
    K = np.asarray(fem.plate_initial_stress_stiffness(P0 / a, a, e))[np.ix_(perm, perm)]
    M = np.asarray(fem.plate_mass(sigma, a, e))[np.ix_(perm, perm)]
    np.testing.assert_allclose(K, Kr, rtol=1e-12)
    np.testing.assert_allclose(M, Mr, rtol=1e-12)


def test_eq102_line_mass_and_rigid_body_mass():
    assert float(jnp.sum(fem.line_mass_eq102(2.5))) == pytest.approx(2.5)
    m, c, Ic = 3.0, np.array([0.1, -0.4, 0.2]), np.diag([1.0, 2.0, 3.0])
    M6 = np.asarray(fem.rigid_body_mass(m, c, Ic))
    # Kinetic energy of a sampled point cloud with the same properties at a random velocity.
    rng = np.random.default_rng(0)
    v = rng.normal(size=6)
    V, w = v[:3], v[3:]
    vc = V + np.cross(w, c)
    T = 0.5 * m * vc @ vc + 0.5 * w @ Ic @ w
    assert 0.5 * v @ M6 @ v == pytest.approx(T, rel=1e-12)
    np.testing.assert_allclose(M6, M6.T, atol=1e-14)


def test_constraint_matrix_and_assembly():
    C, free = fem.constraint_matrix(5, fixed=[0], slaves={3: [(1, 0.5), (2, 2.0)], 4: [(0, 1.0)]})
    assert list(free) == [1, 2]
    np.testing.assert_allclose(C, [[0, 0], [1, 0], [0, 1], [0.5, 2.0], [0, 0]])
    K = fem.assemble(3, jnp.ones((2, 2, 2)), np.array([[0, 1], [1, 2]]))
    np.testing.assert_allclose(K, [[1, 1, 0], [1, 2, 1], [0, 1, 1]])
    with pytest.raises(ValueError):
        fem.constraint_matrix(3, fixed=[1], slaves={1: [(0, 1.0)]})
