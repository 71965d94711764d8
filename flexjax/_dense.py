"""Small dense linear algebra without LAPACK calls, for the hot loop of the simulation.

On the CPU, ``jnp.linalg.solve`` of a 14 x 14 system is a LAPACK custom call that costs
about 3.4 us, three quarters of the whole vector field of Eq. (13). The mass matrix is
symmetric positive definite, so Gauss-Jordan elimination without pivoting is stable
(as Cholesky is), and unrolled it compiles to a few fused XLA loops: 2.1 us here
(benchmarks/README.md).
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


__all__ = ["spd_solve"]
