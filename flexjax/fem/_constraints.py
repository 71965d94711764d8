"""Root constraints and general linear constraints, applied by a constraint matrix.

Nodal displacements d (n) are written d = C q with q (n_q) the independent
coordinates; the reduced problem C^T K C, C^T M C stays symmetric (Appendix F of
Nguyen & Hughes: a conservative system with linear holonomic constraints). A fixed
(root) DOF has a zero row; a slave DOF, such as the blanket nodes of Eq. (103),

    d_i / x_i = d_{i+1} / x_{i+1} = ... = d_{i+m} / x_{i+m},   (d_{i+m} at the edge),

has the row of its masters times the coefficients (here d_k = (x_k / x_{i+m}) d_{i+m}).
C depends only on the mesh and geometry, so it is a constant numpy array.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import numpy as np

__all__ = ["constraint_matrix"]


def constraint_matrix(
    n_dof: int,
    fixed: Iterable[int] = (),
    slaves: Mapping[int, Sequence[tuple[int, float]]] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Build C (n_dof, n_q) with d = C q, and the DOF numbers of q (the masters kept).

    fixed: DOFs held at zero (the root). slaves: {slave DOF: [(master DOF, coefficient),
    ...]}, d_slave = sum coefficient * d_master. A master must be neither fixed nor a
    slave; a slave whose masters are all fixed is simply zero.
    """
    fixed = {int(i) for i in fixed}
    slaves = {int(k): [(int(m), float(c)) for m, c in v] for k, v in (slaves or {}).items()}
    bad = fixed & set(slaves)
    if bad:
        raise ValueError(f"constraint_matrix: DOFs {sorted(bad)} are both fixed and slaves")
    for s, terms in slaves.items():
        for m, _ in terms:
            if m in slaves:
                raise ValueError(f"constraint_matrix: master {m} of slave {s} is itself a slave")
            if not 0 <= m < n_dof:
                raise ValueError(f"constraint_matrix: master {m} out of range")
    free = [i for i in range(n_dof) if i not in fixed and i not in slaves]
    col = {d: j for j, d in enumerate(free)}
    C = np.zeros((n_dof, len(free)))
    for d, j in col.items():
        C[d, j] = 1.0
    for s, terms in slaves.items():
        for m, c in terms:
            if m in fixed:
                continue
            C[s, col[m]] += c
    return C, np.asarray(free, dtype=int)
