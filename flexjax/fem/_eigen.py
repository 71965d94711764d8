"""A differentiable symmetric generalised eigensolver, K phi = omega^2 M phi.

Cholesky M = L L^T, then the standard symmetric problem L^-1 K L^-T v = lambda v by
``jnp.linalg.eigh``, and phi = L^-T v, so Phi^T M Phi = I (mass-normalised). JAX
differentiates eigh; the eigenvector derivative has 1 / (lambda_i - lambda_j) terms,
so gradients are defined only for distinct eigenvalues (repeated ones, e.g. from
symmetry, give inf/NaN in the eigenvector gradients, though eigenvalue gradients of
a simple eigenvalue stay fine). The tests differentiate well-separated modes only.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl

__all__ = ["generalized_eigh", "frequencies_hz"]


def generalized_eigh(K, M):
    """Eigenvalues (ascending, [rad^2/s^2]) and M-orthonormal eigenvectors of (K, M).

    K: (n, n) symmetric; M: (n, n) symmetric positive definite.
    Returns (lam (n,), Phi (n, n)) with K Phi = M Phi diag(lam), Phi^T M Phi = I.
    Each eigenvector's sign is fixed so its largest-magnitude entry (ties broken
    towards higher DOF numbers) is positive.
    """
    K = 0.5 * (K + K.T)
    M = 0.5 * (M + M.T)
    L = jnp.linalg.cholesky(M)
    A = jsl.solve_triangular(L, K, lower=True)
    A = jsl.solve_triangular(L, A.T, lower=True)
    A = 0.5 * (A + A.T)
    lam, V = jnp.linalg.eigh(A)
    Phi = jsl.solve_triangular(L.T, V, lower=False)
    # Sign: the entry of largest |phi_i| (1 + i / 2n) is positive. The index weight
    # breaks the exact ties of symmetric structures (mirror entries +-phi), so the
    # choice does not flip under small parameter changes.
    n = Phi.shape[0]
    wts = 1.0 + 0.5 * jnp.arange(n) / n
    idx = jnp.argmax(jnp.abs(jax.lax.stop_gradient(Phi)) * wts[:, None], axis=0)
    sign = jnp.sign(Phi[idx, jnp.arange(Phi.shape[1])])
    return lam, Phi * jax.lax.stop_gradient(sign)


def frequencies_hz(lam):
    """Natural frequencies [Hz] from eigenvalues omega^2 [rad^2/s^2] (negatives clipped)."""
    return jnp.sqrt(jnp.clip(lam, 0.0)) / (2 * jnp.pi)
