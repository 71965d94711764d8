"""Element matrices: Euler-Bernoulli beam, tensioned rectangular plate, rigid bodies.

Sources (Nguyen & Hughes, UTIAS Report 205, 1976):

- beam: Eq. (99) elastic stiffness, Eq. (100) initial-stress stiffness, Eq. (101)
  consistent mass (quoted there from Przemieniecki). Degrees of freedom
  ``(w1, w1', w2, w2')``: transverse displacement [m] and slope dw/ds [-] at the two ends.
- plate: Eq. (97) initial-stress stiffness and Eq. (98) consistent inertia for the
  four-node rectangle with out-of-plane displacement only (Fig. 6, Appendix E). The OCR
  of those equations is damaged, so they are derived here from the bilinear shape
  functions (exact integrals, written as Kronecker products of the 1-D linear-element
  integrals); ``tests/flexjax/test_fem_elements.py`` checks them against Gauss quadrature of the
  shape functions and against the entries the OCR does show.
- tip mass: Eq. (102), the beam mass (101) with the rotational DOFs dropped, used there
  for the pressure plate as a line mass.

All functions are pure ``jax.numpy`` and differentiable in every physical argument.
"""

from __future__ import annotations

import jax.numpy as jnp

from .._spacecraft import skew

__all__ = [
    "beam_elastic_stiffness",
    "beam_initial_stress_stiffness",
    "beam_mass",
    "plate_initial_stress_stiffness",
    "plate_mass",
    "line_mass_eq102",
    "rigid_body_mass",
    "skew",
]


def beam_elastic_stiffness(EI, L):
    """Eq. (99): Euler-Bernoulli elastic stiffness, (4, 4).

    EI: bending stiffness [N m^2]; L: element length [m]. DOFs (w1, w1', w2, w2').
    """
    L = jnp.asarray(L)
    k = jnp.array(
        [
            [12.0, 6 * L, -12.0, 6 * L],
            [6 * L, 4 * L**2, -6 * L, 2 * L**2],
            [-12.0, -6 * L, 12.0, -6 * L],
            [6 * L, 2 * L**2, -6 * L, 4 * L**2],
        ]
    )
    return EI / L**3 * k


def beam_initial_stress_stiffness(P, L):
    """Eq. (100): initial-stress (geometric) stiffness, (4, 4).

    P: axial load [N], tension positive (a compressed boom has P < 0); L [m].
    It is ``P * int N'^T N' ds`` for the cubic Hermite shape functions N.
    """
    L = jnp.asarray(L)
    k = jnp.array(
        [
            [36.0, 3 * L, -36.0, 3 * L],
            [3 * L, 4 * L**2, -3 * L, -(L**2)],
            [-36.0, -3 * L, 36.0, -3 * L],
            [3 * L, -(L**2), -3 * L, 4 * L**2],
        ]
    )
    return P / (30.0 * L) * k


def beam_mass(rho, L):
    """Eq. (101): consistent mass, (4, 4). rho: linear density [kg/m]; L [m]."""
    L = jnp.asarray(L)
    m = jnp.array(
        [
            [156.0, 22 * L, 54.0, -13 * L],
            [22 * L, 4 * L**2, 13 * L, -3 * L**2],
            [54.0, 13 * L, 156.0, -22 * L],
            [-13 * L, -3 * L**2, -22 * L, 4 * L**2],
        ]
    )
    return rho * L / 420.0 * m


def _linear_1d(h):
    """Integrals of the two linear shape functions on [0, h]: (int N N^T, int N' N'^T)."""
    mass = h / 6.0 * jnp.array([[2.0, 1.0], [1.0, 2.0]])
    stiff = 1.0 / h * jnp.array([[1.0, -1.0], [-1.0, 1.0]])
    return mass, stiff


def plate_initial_stress_stiffness(N_yy, a, e, N_zz=0.0):
    """Eq. (97), derived: initial-stress stiffness of a bilinear rectangle, (4, 4).

    The element spans ``a`` [m] across (z, direction 1 of Fig. 8) and ``e`` [m] along
    (y, direction 2). N_yy, N_zz: membrane stress resultants [N/m] (tension positive);
    a blanket with total tension P across width w has N_yy = P / w, so the load on one
    element is P0 = N_yy a as in Eq. (97). Node order (Fig. 8): (z0, y0), (z0+a, y0),
    (z0, y0+e), (z0+a, y0+e). K = int (N_yy dN/dy dN/dy^T + N_zz dN/dz dN/dz^T) dA;
    with N_zz = 0 it is P0/(6 e) [[2,1,-2,-1],[1,2,-1,-2],[-2,-1,2,1],[-1,-2,1,2]].
    """
    mz, kz = _linear_1d(a)
    my, ky = _linear_1d(e)
    return N_yy * jnp.kron(ky, mz) + N_zz * jnp.kron(my, kz)


def plate_mass(sigma, a, e):
    """Eq. (98), derived: consistent inertia of a bilinear rectangle, (4, 4).

    sigma: area density [kg/m^2]; a, e [m] as in `plate_initial_stress_stiffness`.
    Equals sigma a e / 36 [[4,2,2,1],[2,4,1,2],[2,1,4,2],[1,2,2,4]].
    """
    mz, _ = _linear_1d(a)
    my, _ = _linear_1d(e)
    return sigma * jnp.kron(my, mz)


def line_mass_eq102(mass):
    """Eq. (102): a line-mass element of total ``mass`` [kg] on two translational DOFs.

    The beam mass (101) with the rotational DOFs deleted: mass/420 [[156, 54], [54, 156]].
    Rigid translation carries the full mass; it is not the consistent mass of linear
    interpolation, so a rigid tip plate is better modelled by `rigid_body_mass`.
    """
    return mass / 420.0 * jnp.array([[156.0, 54.0], [54.0, 156.0]])


def rigid_body_mass(mass, r_c, inertia_c):
    """Rigid-body mass matrix (6, 6) about a reference point, for velocities (V, omega).

    mass [kg]; r_c (3,) centre of mass from the reference point [m]; inertia_c (3, 3)
    about the centre of mass [kg m^2]. The kinetic energy of a body whose reference point
    moves with V and rotates with omega is 1/2 [V; omega]^T M [V; omega], with
    M = [[m 1, -m r_c^x], [m r_c^x, J]] and J = inertia_c - m r_c^x r_c^x.
    """
    r_c = jnp.asarray(r_c)
    S = skew(r_c)
    J = jnp.asarray(inertia_c) - mass * S @ S
    top = jnp.concatenate([mass * jnp.eye(3), -mass * S], axis=1)
    bot = jnp.concatenate([mass * S, J], axis=1)
    return jnp.concatenate([top, bot], axis=0)
