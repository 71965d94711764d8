"""Component modes: fixed-free (constrained) modes and their momentum coefficients.

For a component fixed at its interface point (root DOFs held by the constraint
matrix C), the constrained eigenproblem (Eq. 31, 72) K_c phi = omega^2 M_c phi with
K_c = C^T K C, M_c = C^T M C gives mass-normalised modes; on the nodal DOFs
Phi = C Phi_q (zero at the root). The Craig-Bampton mass matrix of the component in
(rigid motion of the interface, modal amplitudes) is

    [[R^T M R, (Phi^T M R)^T], [Phi^T M R, 1]],

and the coupling rows Phi^T M R = [alpha_j^T, h_j^T] are the GOES-8 modal momentum
coefficients: alpha_j = sum m phi_j [sqrt(kg)], h_j = sum r x (m phi_j) + rotary terms
about the interface point [sqrt(kg) m], in the component frame.

Modal identities. With all modes kept, Phi_q Phi_q^T = M_c^-1, so

    sum_j [alpha_j; h_j][alpha_j; h_j]^T = R^T M C M_c^-1 C^T M R = R^T M R - M_root,

where M_root = R^T M R - R^T M C M_c^-1 C^T M R (positive semidefinite) is the
Craig-Bampton residual (interface) mass: the part of the consistent mass that moves
only with the held root DOFs. It is zero in the continuum and falls as O(h) with the
element size h next to the root; R^T M R itself equals the exact rigid mass, first
moment and inertia on the directions the discretised model can move in.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp

from ._assembly import Structure
from ._eigen import frequencies_hz, generalized_eigh

__all__ = ["ComponentModes", "component_modes", "rigid_mass_matrix", "modal_sums"]


class ComponentModes(eqx.Module):
    """Fixed-free, mass-normalised modes of a component and their coupling coefficients.

    frequency_hz: (N,) natural frequencies [Hz], ascending.
    omega2: (N,) eigenvalues omega^2 [rad^2/s^2].
    phi: (n, N) mode shapes on the nodal DOFs (zero at the root), Phi^T M Phi = 1.
    alpha: (N, 3) modal linear-momentum coefficients [sqrt(kg)], component frame.
    h: (N, 3) modal angular-momentum coefficients about the interface [sqrt(kg) m].
    """

    frequency_hz: jnp.ndarray
    omega2: jnp.ndarray
    phi: jnp.ndarray
    alpha: jnp.ndarray
    h: jnp.ndarray


@eqx.filter_jit
def component_modes(structure: Structure, C, n_modes: int | None = None) -> ComponentModes:
    """Constrained modes of ``structure`` under d = C q (C from `constraint_matrix`).

    n_modes: keep the lowest N (all if None). Differentiable in K and M (distinct
    eigenvalues; see `generalized_eigh`).
    """
    C = jnp.asarray(C, dtype=structure.K.dtype)
    Kc = C.T @ structure.K @ C
    Mc = C.T @ structure.M @ C
    lam, Phi_q = generalized_eigh(Kc, Mc)
    if n_modes is not None:
        lam, Phi_q = lam[:n_modes], Phi_q[:, :n_modes]
    phi = C @ Phi_q
    coupling = phi.T @ (structure.M @ structure.R)
    return ComponentModes(
        frequency_hz=frequencies_hz(lam),
        omega2=lam,
        phi=phi,
        alpha=coupling[:, :3],
        h=coupling[:, 3:],
    )


def rigid_mass_matrix(structure: Structure) -> jnp.ndarray:
    """R^T M R (6, 6): the rigid mass matrix [[m 1, -S^x], [S^x, J]] the model carries.

    Blocks: mass [kg] on translations, first moment S = m r_c [kg m], inertia J about
    the interface [kg m^2], each only on the directions the model's DOFs can move in.
    """
    return structure.R.T @ structure.M @ structure.R


def modal_sums(modes: ComponentModes) -> jnp.ndarray:
    """sum_j [alpha_j; h_j][alpha_j; h_j]^T (6, 6): blocks alpha alpha^T, alpha h^T, h h^T."""
    L = jnp.concatenate([modes.alpha, modes.h], axis=1)
    return L.T @ L
