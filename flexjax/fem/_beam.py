"""A uniform Euler-Bernoulli beam along y (out-of-plane bending in x), root clamped.

The building block of the boom (Eq. 99-101), also used on its own for the cantilever
and axial-load checks. DOFs of node j (at y = j L / n): displacement u_x [m] = 2 j,
slope du_x/dy [-] = 2 j + 1; an optional tip point mass sits on the last node.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from ._assembly import Structure, assemble, slope_rows
from ._constraints import constraint_matrix
from ._elements import beam_elastic_stiffness, beam_initial_stress_stiffness, beam_mass

__all__ = ["cantilever_beam"]


def cantilever_beam(EI, rho, length, n_elements: int, axial_load=0.0, tip_mass=0.0):
    """Assembled (Structure, C) of a clamped-free beam.

    EI [N m^2]; rho [kg/m]; length [m]; axial_load [N], tension positive (a dead load of
    fixed direction, so the free end has EI w''' - P w' = 0); tip_mass [kg].
    """
    s = _beam(EI, rho, length, n_elements, axial_load, tip_mass)
    C, _ = constraint_matrix(2 * (n_elements + 1), fixed=[0, 1])
    return s, C


@eqx.filter_jit
def _beam(EI, rho, length, n_elements: int, axial_load, tip_mass):
    n = n_elements
    le = length / n
    ke = beam_elastic_stiffness(EI, le) + beam_initial_stress_stiffness(axial_load, le)
    me = beam_mass(rho, le)
    dofs = np.array([[2 * j, 2 * j + 1, 2 * j + 2, 2 * j + 3] for j in range(n)])
    nd = 2 * (n + 1)
    K = assemble(nd, jnp.broadcast_to(ke, (n, 4, 4)), dofs)
    M = assemble(nd, jnp.broadcast_to(me, (n, 4, 4)), dofs)
    M = M.at[nd - 2, nd - 2].add(tip_mass)
    y = jnp.linspace(0.0, 1.0, n + 1) * length
    R = jnp.zeros((nd, 6))
    R = R.at[0::2, 0].set(1.0).at[0::2, 5].set(-y)  # u_x = t_x - theta_z y
    R = R.at[1::2].set(jnp.asarray(slope_rows(n + 1, [1.0, 0, 0], [0, 1.0, 0])))
    return Structure(K=K, M=M, R=R)
