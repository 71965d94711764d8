"""Small dense linear algebra without LAPACK calls, for the hot loop of the simulation.

On the CPU a LAPACK custom call has a fixed cost (and allocations) that dominates for the
small systems of the vector field: ``jnp.linalg.solve`` of the 14 x 14 mass matrix would
take most of a field evaluation (``benchmarks/field_cost.py`` times the field). So the
field solves only
the 7 x 7 positive definite Schur complement of the mass matrix
([`flexjax._eom.solve_mass_matrix`][]), inverting it with [`spd_inverse`][]: Gauss-Jordan
elimination without pivoting (stable for positive definite matrices, as Cholesky is),
unrolled into a few fused XLA loops. The inverse, not a solve, so that the tangents of a
Jacobian (13 right-hand sides under ``vmap``) are one matrix product with it.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def _gauss_jordan(A, B):
    """``A^{-1} B``: the eliminations are computed from ``A`` and applied to ``B``, so that
    the result is visibly linear in ``B`` (JAX transposes it for reverse mode)."""
    n = A.shape[0]
    for k in range(n):
        piv = A[k, k]
        row_a = A[k] / piv
        col = A[:, k].at[k].set(0.0)
        A = (A - jnp.outer(col, row_a)).at[k].set(row_a)
        row_b = B[k] / piv
        B = (B - jnp.outer(col, row_b)).at[k].set(row_b)
    return B


@jax.custom_jvp
def spd_solve(A: jax.Array, b: jax.Array) -> jax.Array:
    """``A^{-1} b`` for a symmetric positive definite ``A`` (n x n) and ``b`` (n,).

    No pivoting: only for positive definite matrices (the mass matrix). Derivatives by
    the usual rule ``d(A^{-1} b) = A^{-1} (db - dA A^{-1} b)``, through the same solve.
    """
    return _gauss_jordan(A, b[:, None])[:, 0]


@spd_solve.defjvp
def _spd_solve_jvp(primals, tangents):
    A, b = primals
    dA, db = tangents
    x = spd_solve(A, b)
    return x, spd_solve(A, db - dA @ x)


@jax.custom_jvp
def spd_inverse(A: jax.Array) -> jax.Array:
    """``A^{-1}`` of a symmetric positive definite ``A`` (n x n), by the same elimination
    as [`spd_solve`][] applied to the identity. Derivative ``-A^{-1} dA A^{-1}``."""
    return _gauss_jordan(A, jnp.eye(A.shape[0], dtype=A.dtype))


@spd_inverse.defjvp
def _spd_inverse_jvp(primals, tangents):
    (A,), (dA,) = primals, tangents
    A_inv = spd_inverse(A)
    return A_inv, -A_inv @ dA @ A_inv


__all__ = ["spd_inverse", "spd_solve"]
