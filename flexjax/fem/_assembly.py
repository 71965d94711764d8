"""Assembly of element matrices into a structure, and the structure's rigid-body modes.

A `Structure` is the assembled stiffness and inertia matrices of a component (the
script K and M of Eq. (23) and (26)) together with its rigid-body mode matrix ``R``:
row i of R gives nodal DOF i under a rigid motion (translation t, rotation theta)
about the component's interface point, so that d = R [t; theta]. With that, the
Craig-Bampton coupling ``Phi^T M R`` gives the modal momentum coefficients alpha, h.

DOF kinds and their rows of R (r: node position from the interface point; e: unit
direction of the DOF; s: unit direction along which a slope is taken):

- translation along e at r: [e, r x e]        (since e . (theta x r) = theta . (r x e))
- slope d(e . u)/ds along s:  [0, s x e]
- rotation about e:           [0, e]
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np

__all__ = ["Structure", "assemble", "translation_rows", "slope_rows", "rotation_rows"]


class Structure(eqx.Module):
    """An assembled component: K, M on n nodal DOFs, and its rigid-body modes R.

    K: (n, n) stiffness [N/m, N, N m per DOF pair]; M: (n, n) inertia [kg, kg m, kg m^2];
    R: (n, 6) nodal DOFs under unit rigid translations (x, y, z) [m/m] and rotations
    (x, y, z) [m/rad] about the interface point, in the component frame.
    """

    K: jnp.ndarray
    M: jnp.ndarray
    R: jnp.ndarray

    def __check_init__(self):
        n = self.K.shape[0]
        if self.K.shape != (n, n) or self.M.shape != (n, n) or self.R.shape != (n, 6):
            raise ValueError(
                f"Structure: expected K, M (n, n) and R (n, 6), got {self.K.shape}, "
                f"{self.M.shape}, {self.R.shape}"
            )


def assemble(n_dof: int, element_matrices, element_dofs) -> jnp.ndarray:
    """Sum element matrices into an (n_dof, n_dof) matrix: K = sum_i P_i^T K_i P_i (Eq. 26).

    element_matrices: (E, k, k) array (or a list of such arrays with their own k);
    element_dofs: (E, k) integer global DOF numbers (numpy, static), matching.
    Uses a scatter-add, so it is jit-friendly and differentiable in the matrices.
    """
    if isinstance(element_matrices, (list, tuple)):
        out = jnp.zeros((n_dof, n_dof), dtype=jnp.result_type(*element_matrices))
        for km, dofs in zip(element_matrices, element_dofs, strict=True):
            out = out + assemble(n_dof, km, dofs)
        return out
    km = jnp.asarray(element_matrices)
    dofs = np.asarray(element_dofs)
    if km.ndim != 3 or dofs.shape != km.shape[:2] or km.shape[1] != km.shape[2]:
        raise ValueError(f"assemble: matrices {km.shape} do not match DOF table {dofs.shape}")
    rows = np.broadcast_to(dofs[:, :, None], km.shape)
    cols = np.broadcast_to(dofs[:, None, :], km.shape)
    out = jnp.zeros((n_dof, n_dof), dtype=km.dtype)
    return out.at[rows, cols].add(km)


def translation_rows(r, e) -> np.ndarray:
    """Rows of R for translational DOFs along unit e (3,) at positions r (n, 3) [m]."""
    r = np.atleast_2d(np.asarray(r, dtype=float))
    e = np.broadcast_to(np.asarray(e, dtype=float), r.shape)
    return np.concatenate([e, np.cross(r, e)], axis=1)


def slope_rows(n: int, e, s) -> np.ndarray:
    """Rows of R for n slope DOFs d(e . u)/ds (e: displacement direction, s: along)."""
    row = np.concatenate([np.zeros(3), np.cross(np.asarray(s, float), np.asarray(e, float))])
    return np.tile(row, (n, 1))


def rotation_rows(n: int, e) -> np.ndarray:
    """Rows of R for n rotational DOFs about unit e."""
    row = np.concatenate([np.zeros(3), np.asarray(e, float)])
    return np.tile(row, (n, 1))
