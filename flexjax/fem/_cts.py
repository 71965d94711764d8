"""A CTS-like solar array (Nguyen & Hughes Section 3, Fig. 4): blanket, boom, tip plate.

Component frame (as GOES-8): origin at the array root (the interface point), y along
the array, x normal to the array plane, z across the width. The idealisation follows
Section 3.1:

- blanket: width w, length L, area density sigma, no bending stiffness; stiffness
  only from the tension P (assumption 3.4), out-of-plane displacement only (3.5):
  bilinear plate elements (Eq. 97-98), n_across x n_along, numbered as Fig. 8
  (across fastest). Root row held (3.1).
- boom: along the centreline z = 0 in the blanket plane (3.2), cantilevered at the root
  (1.1), EI and linear density rho (1.2), no rotary inertia (1.3), compressed by the
  tension P the pressure plate passes on (Eq. 99-101 with axial load -P); it does not
  twist (1.4): its tip carries the plate through a bearing about y.
- tip pressure plate: a rigid body (2.1) of mass p on the boom tip, with its own twist
  DOF about y (the bearing); the blanket's tip row is attached to it, so
  u(z) = u_tip + z theta_tip there.

Across the width, the interior rows of blanket nodes are either free (``"free"``; then
the blanket needs a transverse stress N_zz to be well posed), held to a straight chord
u(z) = a + z b (``"chord"``: bending plus twisting, the Fig. 12 and Fig. 14 constraints
together), or held by Eq. (103) to pure twisting u(z) = (z / (w/2)) u_edge
(``"twist"``, as in Section 4.2.1). All are linear constraints d = C q.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from ._assembly import Structure, assemble, rotation_rows, slope_rows
from ._constraints import constraint_matrix
from ._elements import (
    beam_elastic_stiffness,
    beam_initial_stress_stiffness,
    beam_mass,
    plate_initial_stress_stiffness,
    plate_mass,
    rigid_body_mass,
)

__all__ = [
    "CTSArray",
    "CTSMesh",
    "cts_mesh",
    "cts_structure",
    "cts_constraint",
    "cts_rigid_properties",
]

_X = np.array([1.0, 0.0, 0.0])
_Y = np.array([0.0, 1.0, 0.0])


class CTSArray(eqx.Module):
    """Physical parameters of one CTS-like array (all differentiable).

    length: blanket and boom length L [m]. width: blanket width w [m].
    sigma: blanket area density [kg/m^2]. tension: blanket tension P [N] (total across the
    width; the boom carries -P). boom_EI: boom bending stiffness [N m^2] (out of plane).
    boom_rho: boom linear density [kg/m]. tip_mass: pressure-plate mass p [kg].
    tip_inertia: (3, 3) plate inertia about its centre, on the boom tip [kg m^2].
    transverse_stress: N_zz [N/m], blanket stress across the width (0 for CTS).
    """

    length: float | jnp.ndarray
    width: float | jnp.ndarray
    sigma: float | jnp.ndarray
    tension: float | jnp.ndarray
    boom_EI: float | jnp.ndarray
    boom_rho: float | jnp.ndarray
    tip_mass: float | jnp.ndarray
    tip_inertia: jnp.ndarray
    transverse_stress: float | jnp.ndarray = 0.0


@dataclasses.dataclass(frozen=True, eq=False)
class CTSMesh:
    """Mesh, DOF numbering and constraints of a CTS-like array (static, numpy).

    n_along, n_across: elements along y and across z. across: "chord" | "twist" | "free".
    boom: whether the boom is modelled. tip_translation: whether the tip plate has its
    own translation DOF (blanket only, no boom, not "twist").
    Node coordinates are in units of the length and width (y / L, z / w), so one mesh
    serves every value of the differentiable geometry.
    """

    n_along: int
    n_across: int
    across: str
    boom: bool
    n_dof: int
    boom_u: np.ndarray  # (n_along + 1,) DOF of boom displacement at each station
    boom_s: np.ndarray  # (n_along + 1,) DOF of boom slope
    blanket: np.ndarray  # (n_along + 1, n_across + 1) DOF of each blanket node
    tip_theta: int  # DOF of the tip-plate twist about y
    tip_u: int  # DOF of the tip translation (boom tip or own), -1 if none
    eta: np.ndarray  # (n_along + 1,) y / L of each station
    zeta: np.ndarray  # (n_across + 1,) z / w of each blanket column, in [-1/2, 1/2]
    C: np.ndarray  # (n_dof, n_q) constraint matrix, d = C q
    free: np.ndarray  # (n_q,) DOFs kept as coordinates
    mirror: np.ndarray  # (n_dof, n_dof) reflection z -> -z on the DOFs


def cts_mesh(n_along: int, n_across: int, across: str = "chord", boom: bool = True) -> CTSMesh:
    """Numbering (Fig. 8), root constraints and across-width constraints of the array."""
    if across not in ("chord", "twist", "free"):
        raise ValueError(f"cts_mesh: across must be 'chord', 'twist' or 'free', got {across!r}")
    if n_along < 1 or n_across < 1:
        raise ValueError("cts_mesh: need at least one element along and across")
    ny, nz = n_along, n_across
    k = 0
    if boom:
        boom_u = np.arange(ny + 1) * 2
        boom_s = boom_u + 1
        k = 2 * (ny + 1)
    else:
        boom_u = boom_s = np.zeros(0, dtype=int)
    blanket = k + np.arange((ny + 1) * (nz + 1)).reshape(ny + 1, nz + 1)
    k += (ny + 1) * (nz + 1)
    tip_theta = k
    k += 1
    if boom:
        tip_u = int(boom_u[-1])
    elif across != "twist":
        tip_u = k
        k += 1
    else:
        tip_u = -1
    n = k
    eta = np.linspace(0.0, 1.0, ny + 1)
    zeta = np.linspace(-0.5, 0.5, nz + 1)

    fixed = list(blanket[0])
    if boom:
        fixed += [int(boom_u[0]), int(boom_s[0])]
    slaves: dict[int, list[tuple[int, float]]] = {}
    for j in range(1, ny):
        row = blanket[j]
        if across == "chord" and nz >= 2:
            for i in range(1, nz):
                wl = 0.5 - zeta[i]  # weight of the z = -w/2 edge
                slaves[int(row[i])] = [(int(row[0]), wl), (int(row[-1]), 1.0 - wl)]
        elif across == "twist":
            # Eq. (103): d_i / x_i equal along the row; master at the edge z = +w/2.
            for i in range(nz):
                slaves[int(row[i])] = [(int(row[-1]), zeta[i] / 0.5)]
    for i in range(nz + 1):
        terms = [(tip_theta, zeta[i])]  # times w: scaled in cts_structure via C
        if tip_u >= 0 and across != "twist":
            terms.append((tip_u, 1.0))
        slaves[int(blanket[ny, i])] = terms
    C, free = constraint_matrix(n, fixed, slaves)

    P = np.eye(n)
    for j in range(ny + 1):
        P[blanket[j]] = 0.0
        for i in range(nz + 1):
            P[blanket[j, i], blanket[j, nz - i]] = 1.0
    P[tip_theta, tip_theta] = -1.0
    return CTSMesh(
        n_along=ny,
        n_across=nz,
        across=across,
        boom=boom,
        n_dof=n,
        boom_u=boom_u,
        boom_s=boom_s,
        blanket=blanket,
        tip_theta=tip_theta,
        tip_u=tip_u,
        eta=eta,
        zeta=zeta,
        C=C,
        free=free,
        mirror=P,
    )


def cts_constraint(mesh: CTSMesh, width) -> jnp.ndarray:
    """The constraint matrix with the tip-row coefficients z = zeta w in metres.

    The tip row u = u_tip + z theta has coefficients proportional to the width; they are
    stored per unit width in ``mesh.C`` and scaled here (so w stays differentiable).
    """
    C = jnp.asarray(mesh.C)
    col = int(np.searchsorted(mesh.free, mesh.tip_theta))
    return C.at[mesh.blanket[-1], col].multiply(width)


@eqx.filter_jit
def cts_structure(params: CTSArray, mesh: CTSMesh) -> Structure:
    """Assembled K, M and rigid modes R of the array (before constraints)."""
    L, w = params.length, params.width
    ny, nz = mesh.n_along, mesh.n_across
    n = mesh.n_dof
    dtype = jnp.result_type(float)
    K = jnp.zeros((n, n), dtype)
    M = jnp.zeros((n, n), dtype)
    R = np.zeros((n, 6))
    y = mesh.eta * 1.0  # per unit length; R is scaled below
    # Blanket plate elements (Fig. 8: element k = j n + i has nodes k+j, k+j+1, ...).
    a, e = w / nz, L / ny
    kp = plate_initial_stress_stiffness(params.tension / w, a, e, params.transverse_stress)
    mp = plate_mass(params.sigma, a, e)
    bl = mesh.blanket
    dofs = np.array(
        [
            [bl[j, i], bl[j, i + 1], bl[j + 1, i], bl[j + 1, i + 1]]
            for j in range(ny)
            for i in range(nz)
        ]
    )
    ne = dofs.shape[0]
    K = K + assemble(n, jnp.broadcast_to(kp, (ne, 4, 4)), dofs)
    M = M + assemble(n, jnp.broadcast_to(mp, (ne, 4, 4)), dofs)
    if mesh.boom:
        kb = beam_elastic_stiffness(params.boom_EI, e) + beam_initial_stress_stiffness(
            -params.tension, e
        )
        mb = beam_mass(params.boom_rho, e)
        bd = np.array(
            [
                [mesh.boom_u[j], mesh.boom_s[j], mesh.boom_u[j + 1], mesh.boom_s[j + 1]]
                for j in range(ny)
            ]
        )
        K = K + assemble(n, jnp.broadcast_to(kb, (ny, 4, 4)), bd)
        M = M + assemble(n, jnp.broadcast_to(mb, (ny, 4, 4)), bd)
    # Tip plate: rigid body about the tip point (0, L, 0); DOFs map to (V, omega) there.
    M6 = rigid_body_mass(params.tip_mass, jnp.zeros(3), params.tip_inertia)
    tip_dofs, cols = [mesh.tip_theta], [np.array([0, 0, 0, 0, 1.0, 0])]
    if mesh.tip_u >= 0:
        tip_dofs.append(mesh.tip_u)
        cols.append(np.array([1.0, 0, 0, 0, 0, 0]))
    if mesh.boom:
        tip_dofs.append(int(mesh.boom_s[-1]))
        cols.append(np.array([0, 0, 0, 0, 0, -1.0]))  # omega_z = -dw/dy
    B = jnp.asarray(np.stack(cols, axis=1))
    M = M + assemble(n, (B.T @ M6 @ B)[None], np.array([tip_dofs]))

    # Rigid-body rows, as functions of L, w (kept in jnp so they stay differentiable).
    Rj = jnp.asarray(R)
    rows_bl = []
    for j in range(ny + 1):
        for i in range(nz + 1):
            r = jnp.array([0.0, y[j] * L, mesh.zeta[i] * w])
            rows_bl.append(jnp.concatenate([jnp.asarray(_X), jnp.cross(r, jnp.asarray(_X))]))
    Rj = Rj.at[bl.reshape(-1)].set(jnp.stack(rows_bl))
    if mesh.boom:
        rb = jnp.stack([jnp.array([0.0, y[j] * L, 0.0]) for j in range(ny + 1)])
        Rj = Rj.at[mesh.boom_u].set(
            jnp.concatenate([jnp.tile(jnp.asarray(_X), (ny + 1, 1)), jnp.cross(rb, _X)], axis=1)
        )
        Rj = Rj.at[mesh.boom_s].set(jnp.asarray(slope_rows(ny + 1, _X, _Y)))
    Rj = Rj.at[mesh.tip_theta].set(jnp.asarray(rotation_rows(1, _Y)[0]))
    if mesh.tip_u >= 0 and not mesh.boom:
        Rj = Rj.at[mesh.tip_u].set(
            jnp.concatenate([jnp.asarray(_X), jnp.cross(jnp.array([0.0, L, 0.0]), _X)])
        )
    return Structure(K=K, M=M, R=Rj)


def cts_rigid_properties(params: CTSArray, mesh: CTSMesh | None = None):
    """Exact rigid properties of the whole array (3-D mass distribution, not the FE model).

    Returns (mass [kg], r_c (3,) centre of mass from the root [m], inertia (3, 3) about
    the root [kg m^2]) in the array frame. Blanket: thin rectangle in the y-z plane;
    boom: line along y (omitted when ``mesh.boom`` is False); tip plate: its inertia
    about its centre plus the parallel-axis term at (0, L, 0).
    """
    L, w = params.length, params.width
    mb = params.sigma * w * L
    I = jnp.diag(jnp.array([mb * (L**2 / 3 + w**2 / 12), mb * w**2 / 12, mb * L**2 / 3]))
    m = mb
    S = mb * jnp.array([0.0, L / 2, 0.0])
    if mesh is None or mesh.boom:
        mr = params.boom_rho * L
        I = I + jnp.diag(jnp.array([mr * L**2 / 3, 0.0, mr * L**2 / 3]))
        m = m + mr
        S = S + mr * jnp.array([0.0, L / 2, 0.0])
    p = params.tip_mass
    I = I + jnp.asarray(params.tip_inertia) + p * jnp.diag(jnp.array([L**2, 0.0, L**2]))
    m = m + p
    S = S + p * jnp.array([0.0, L, 0.0])
    return m, S / m, I
