"""Independent NumPy/SciPy reference model of GOES-8 (Tadikonda 1997, Eq. (1)-(14)).

Written from the paper and the project's notes (``docs/model.md``) only; it does not import
or read ``flexjax`` or ``identify``. It exists to check the JAX implementation.

Model
-----
Generalised velocities ``v = (V(3), w(3), thetadot, etadot1(N1), etadot2(N2))``: ``V`` is the
velocity of the bus-frame origin and ``w`` the bus angular velocity, both in bus components.
The mass matrix ``M(theta)`` is Eq. (3), checked here against the kinetic energy (see
``_derivation_notes`` below), with the corrections of ``docs/model.md`` ("Mass matrix"):

* V-theta block ``l x (m_1 C r_c1)`` (Eq. (3) prints [0]);
* w-eta2 block ``r~_2 alpha2 + h2`` (Eq. (3) prints ``h2`` alone);
* ``I_1`` in Eq. (8)-(9) is ``C I_1 C^T`` (array inertia rotated into the bus frame);
* ``m_t r_c`` includes the bus's own centre-of-mass offset ``m_s r_cs``.

Equations of motion (Boltzmann-Hamel form), with ``p = M v`` and ``T = v^T M v / 2``::

    M vdot = -(dM/dtheta thetadot) v - [w x p_V; w x p_w + V x p_V; -dT/dtheta; 0]
             - D etadot - K eta + U

``dM/dtheta`` is derived by hand from ``dC/dtheta = l~ C`` (no finite differences, no autodiff).

State ``y = [R(3), q(4), theta - theta0, eta1(N1), eta2(N2), V(3), w(3), thetadot,
etadot1(N1), etadot2(N2)]``; ``q`` is the scalar-first quaternion of the bus attitude
relative to the initial attitude (bus -> inertial), ``R`` the inertial position of the bus
origin. Angles passed to the functions below are in radians unless the name ends in ``_deg``.

Derivation notes (Eq. (8) checked against the kinetic energy)
--------------------------------------------------------------
A point of the array at ``r`` (array frame, from the hinge) with elastic displacement
``u = Phi eta`` has bus-frame velocity ``v_p = V + w x r_1 + W x C (r + u) + C udot`` with
``W = w + l thetadot``. Keeping the terms of ``T = 1/2 int |v_p|^2 dm`` that are independent
of ``eta`` (quadratic in the rigid velocities) or linear in ``etadot`` (and the modal kinetic
energy ``1/2 etadot^T etadot``, mass-normalised modes), with ``c = m_1 C r_c1``:

* ``1/2 m_1 |w x r_1|^2 -> m_1 (r_1^T r_1 U - r_1 r_1^T)`` (Eq. (8) 2nd term);
* ``(w x r_1).(w x c) -> m_1 [2 r_1^T C r_c1 U - r_1 (C r_c1)^T - C r_c1 r_1^T]`` (3rd term);
* ``1/2 W^T C I_1 C^T W -> C I_1 C^T`` in w-w (so Eq. (8)'s ``I_1`` must be the rotated one),
  ``C I_1 C^T l`` in w-theta and ``l^T I_1 l`` in theta-theta (since ``C^T l = l``);
* ``(w x r_1).(l x c) thetadot -> m_1 (r_1^T C r_c1 U - C r_c1 r_1^T) l`` in w-theta (Eq. (9));
* ``V.(W x c) -> -c~`` in V-w and ``l x c`` in V-theta (Eq. (3) prints [0] for the latter);
* ``(V + w x r_1).C alpha etadot -> C alpha`` (V-eta), ``r~_1 C alpha`` (w-eta);
* ``W.(C int r x udot dm) -> C h`` (w-eta), ``l^T C h`` (theta-eta).

The sail is the same with ``C = U`` and no theta, giving Eq. (8)'s ``m_2`` term, and
``r~_2 alpha2 + h2`` in w-eta2 (Eq. (3)'s ``h2`` alone would be about the sail interface
point, not the bus origin: misprint). Eq. (8) itself agrees with T once ``I_1 -> C I_1 C^T``.
Discrepancy in wording: T also has terms linear in ``eta`` times rigid velocities
(``(V + w x r_1).(W x C u)`` and ``(W x C r).(W x C u)``), i.e. "first order in eta"
would make ``M`` depend on ``eta``; Eq. (3) (and this implementation) drops them, so ``M``
depends on ``theta`` only. With that ``T``, the model is still an exact Lagrangian system,
so momentum and energy are conserved exactly without damping and motor.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp
from scipy.linalg import eigh

__all__ = [
    "load_params",
    "mass_matrix",
    "dmass_dtheta",
    "rhs",
    "simulate",
    "locked_frequencies_hz",
    "invariants",
    "state_layout",
    "rest_state",
    "rotvec_from_quat",
    "quat_to_dcm",
]

# --------------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------------


def _apply_variant(doc: dict, variant: str, theta_deg: float | None) -> None:
    """Apply, in place, the ``variants`` entry named ``variant`` whose angles contain theta."""
    if theta_deg is None:
        raise ValueError(f"variant {variant!r} needs theta_deg")
    matches = [
        v
        for v in doc.get("variants", [])
        if v["name"] == variant
        and any(abs(float(a) - float(theta_deg)) < 1e-9 for a in v["angles_deg"])
    ]
    if not matches:
        raise ValueError(f"no variant {variant!r} for theta = {theta_deg} deg")
    for var in matches:
        app = next(a for a in doc["appendages"] if a["name"] == var["appendage"])
        for mode_name, override in var["modes"].items():
            mode = next(m for m in app["modes"] if m["name"] == mode_name)
            mode.update(override)


def load_params(
    toml_path,
    n_array: int = 5,
    n_sail: int = 2,
    variant: str | None = None,
    theta_deg: float | None = None,
    damping_ratio: float | None = None,
) -> dict:
    """Read the spacecraft TOML into a flat dict of float64 arrays.

    ``variant="table5"`` applies the ``variants`` entry whose ``angles_deg`` contains
    ``theta_deg``. Modes are truncated to the first ``n_array`` / ``n_sail`` listed.
    ``damping_ratio`` overrides the modal damping ratio of every mode (TOML default 0.005).
    """
    with open(Path(toml_path), "rb") as fh:
        doc = tomllib.load(fh)
    if variant is not None:
        _apply_variant(doc, variant, theta_deg)
    bus = doc["bus"]
    arr = next(a for a in doc["appendages"] if a["name"] == "array")
    sail = next(a for a in doc["appendages"] if a["name"] == "sail")
    if not (0 <= n_array <= len(arr["modes"]) and 0 <= n_sail <= len(sail["modes"])):
        raise ValueError("mode count out of range")
    m1 = arr["modes"][:n_array]
    m2 = sail["modes"][:n_sail]

    def cols(modes, key):
        return np.array([md[key] for md in modes], dtype=float).reshape(len(modes), 3).T

    l = np.array(arr["axis"], dtype=float)
    l = l / np.linalg.norm(l)
    z1 = arr.get("damping_ratio", 0.005) if damping_ratio is None else damping_ratio
    z2 = sail.get("damping_ratio", 0.005) if damping_ratio is None else damping_ratio
    f1 = np.array([md["frequency_hz"] for md in m1], dtype=float)
    f2 = np.array([md["frequency_hz"] for md in m2], dtype=float)
    om = 2.0 * np.pi * np.concatenate([f1, f2])
    zeta = np.concatenate([np.full(n_array, float(z1)), np.full(n_sail, float(z2))])
    motor = arr["motor"]
    return {
        "N1": n_array,
        "N2": n_sail,
        "m_s": float(bus["mass_kg"]),
        "rc_s": np.array(bus["r_c_m"], dtype=float),
        "I_s": np.array(bus["inertia_kg_m2"], dtype=float),
        "m1": float(arr["mass_kg"]),
        "rc1": np.array(arr["r_c_m"], dtype=float),
        "r1": np.array(arr["interface_m"], dtype=float),
        "I1": np.array(arr["inertia_kg_m2"], dtype=float),
        "alpha1": cols(m1, "alpha"),
        "h1": cols(m1, "h"),
        "freq1_hz": f1,
        "m2": float(sail["mass_kg"]),
        "rc2": np.array(sail["r_c_m"], dtype=float),
        "r2": np.array(sail["interface_m"], dtype=float),
        "I2": np.array(sail["inertia_kg_m2"], dtype=float),
        "alpha2": cols(m2, "alpha"),
        "h2": cols(m2, "h"),
        "freq2_hz": f2,
        "l": l,
        "zeta_modes": zeta,
        "K": om**2,  # diagonal of K (flexible DOFs only)
        "D": 2.0 * zeta * om,  # diagonal of D (flexible DOFs only)
        "motor_omega": float(motor["omega_rad_s"]),
        "motor_zeta": float(motor["zeta"]),
        "motor_inertia": float(motor["inertia_kg_m2"]),
        "step_rad": math.radians(float(motor["step_deg"])),
        "step_period_s": float(motor["period_s"]),
        "mode_names1": [md["name"] for md in m1],
        "mode_names2": [md["name"] for md in m2],
    }


# --------------------------------------------------------------------------------------------
# Kinematics helpers
# --------------------------------------------------------------------------------------------


_EYE3 = np.eye(3)


def _cross(a, b):
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _skew(a):
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def _rot_axis(l, theta):
    """Right-handed rotation by theta about unit axis l (Rodrigues). For l = +y this is
    [[c, 0, s], [0, 1, 0], [-s, 0, c]] (project convention)."""
    L = _skew(l)
    return np.eye(3) + math.sin(theta) * L + (1.0 - math.cos(theta)) * (L @ L)


def quat_to_dcm(q):
    """Rotation matrix C_s^0 (bus components -> inertial) of the scalar-first quaternion q."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q)
    return _dcm_unnormalised(*q)


def _dcm_unnormalised(s, x, y, z):
    """C_s^0 of q (assumed unit; used inside the rhs, where |q| = 1 up to integration error)."""
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - s * z), 2 * (x * z + s * y)],
            [2 * (x * y + s * z), 1 - 2 * (x * x + z * z), 2 * (y * z - s * x)],
            [2 * (x * z - s * y), 2 * (y * z + s * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def rotvec_from_quat(q):
    """Rotation vector phi = 2 atan2(|q_v|, q_s) q_v/|q_v| of q (..., 4); shape (..., 3)."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    qs = q[..., :1]
    qv = q[..., 1:]
    n = np.linalg.norm(qv, axis=-1, keepdims=True)
    ang = 2.0 * np.arctan2(n, qs)
    # small-angle limit of ang/n is 2/qs
    with np.errstate(invalid="ignore", divide="ignore"):
        fac = np.where(n > 1e-300, ang / np.where(n > 0, n, 1.0), 2.0 / qs)
    return fac * qv


def state_layout(p) -> dict:
    """Slices of the state vector."""
    N1, N2 = p["N1"], p["N2"]
    npos = 8 + N1 + N2
    n = 7 + N1 + N2
    return {
        "R": slice(0, 3),
        "q": slice(3, 7),
        "theta": 7,
        "eta1": slice(8, 8 + N1),
        "eta2": slice(8 + N1, npos),
        "eta": slice(8, npos),
        "v": slice(npos, npos + n),
        "V": slice(npos, npos + 3),
        "w": slice(npos + 3, npos + 6),
        "thetadot": npos + 6,
        "etadot": slice(npos + 7, npos + n),
        "n_pos": npos,
        "n_v": n,
        "n_state": npos + n,
    }


def rest_state(p) -> np.ndarray:
    """Everything zero, q = (1, 0, 0, 0), theta = theta0 (offset 0)."""
    y = np.zeros(state_layout(p)["n_state"])
    y[3] = 1.0
    return y


# --------------------------------------------------------------------------------------------
# Mass matrix and its theta derivative
# --------------------------------------------------------------------------------------------


def _sym_from_upper(A):
    """Fill the strict lower triangle from the upper one (A is built upper-block-wise)."""
    return np.triu(A) + np.triu(A, 1).T


def _mass_pair(p, theta, want_d=True):
    """(M(theta), dM/dtheta or None). Both typed by hand; dC/dtheta = l~ C = c l~ + s l~^2."""
    N1, N2 = p["N1"], p["N2"]
    n = 7 + N1 + N2
    l = p["l"]
    c, s = math.cos(theta), math.sin(theta)
    L = _skew(l)
    L2 = L @ L
    C = _EYE3 + s * L + (1.0 - c) * L2  # = [[c,0,s],[0,1,0],[-s,0,c]] for l = +y
    m1, m2, ms = p["m1"], p["m2"], p["m_s"]
    r1, r2, rc2 = p["r1"], p["r2"], p["rc2"]
    I1, a1, h1, a2, h2 = p["I1"], p["alpha1"], p["h1"], p["alpha2"], p["h2"]
    Crc = C @ p["rc1"]
    mt = ms + m1 + m2
    mrc = ms * p["rc_s"] + m1 * (r1 + Crc) + m2 * (r2 + rc2)  # m_t r_c
    I1b = C @ I1 @ C.T  # array inertia about the hinge, bus frame
    r1r1 = r1 @ r1
    r1c = r1 @ Crc
    Isys = (
        p["I_s"]
        + I1b
        + p["I2"]
        + m1
        * ((r1r1 + 2.0 * r1c) * _EYE3 - np.outer(r1, r1) - np.outer(r1, Crc) - np.outer(Crc, r1))
        + m2
        * (
            (r2 @ r2 + 2.0 * (r2 @ rc2)) * _EYE3
            - np.outer(r2, r2)
            - np.outer(r2, rc2)
            - np.outer(rc2, r2)
        )
    )  # Eq. (8) with I_1 -> C I_1 C^T
    Iq = I1b + m1 * (r1c * _EYE3 - np.outer(Crc, r1))  # Eq. (9) with I_1 -> C I_1 C^T
    Ca1 = C @ a1
    Ch1 = C @ h1
    S1 = _skew(r1)
    e1 = slice(7, 7 + N1)
    e2 = slice(7 + N1, n)

    M = np.zeros((n, n))
    M[0:3, 0:3] = mt * _EYE3
    M[0:3, 3:6] = -_skew(mrc)  # -m_t r~_c
    M[0:3, 6] = _cross(l, m1 * Crc)  # l x (m_1 C r_c1); Eq. (3) prints [0]
    M[0:3, e1] = Ca1
    M[0:3, e2] = a2
    M[3:6, 3:6] = Isys
    M[3:6, 6] = Iq @ l
    M[3:6, e1] = S1 @ Ca1 + Ch1
    M[3:6, e2] = _skew(r2) @ a2 + h2  # Eq. (3) prints h2 alone (misprint)
    M[6, 6] = l @ I1b @ l  # = l^T I_1 l since C^T l = l
    M[6, e1] = l @ Ch1  # = l^T h1 since C^T l = l
    M[7:, 7:] = np.eye(N1 + N2)
    M = _sym_from_upper(M)
    if not want_d:
        return M, None

    Cp = c * L + s * L2  # dC/dtheta = l~ C
    dCrc = Cp @ p["rc1"]
    A = Cp @ I1 @ C.T
    dI1b = A + A.T  # d(C I1 C^T)/dtheta
    r1dc = r1 @ dCrc
    dIsys = dI1b + m1 * (2.0 * r1dc * _EYE3 - np.outer(r1, dCrc) - np.outer(dCrc, r1))
    dIq = dI1b + m1 * (r1dc * _EYE3 - np.outer(dCrc, r1))
    dCa1 = Cp @ a1
    dCh1 = Cp @ h1
    dM = np.zeros((n, n))
    dM[0:3, 3:6] = -_skew(m1 * dCrc)
    dM[0:3, 6] = _cross(l, m1 * dCrc)
    dM[0:3, e1] = dCa1
    dM[3:6, 3:6] = dIsys
    dM[3:6, 6] = dIq @ l
    dM[3:6, e1] = S1 @ dCa1 + dCh1
    dM[6, 6] = l @ dI1b @ l  # = 0 (Cp^T l = 0)
    dM[6, e1] = l @ dCh1  # = 0 (l^T l~ = 0)
    return M, _sym_from_upper(dM)


def mass_matrix(p, theta) -> np.ndarray:
    """M(theta), Eq. (3) with the docs/model.md corrections; theta in rad (absolute)."""
    return _mass_pair(p, theta, want_d=False)[0]


def dmass_dtheta(p, theta) -> np.ndarray:
    """dM/dtheta, derived by hand with dC/dtheta = l~ C (no finite differences/autodiff)."""
    return _mass_pair(p, theta, want_d=True)[1]


# --------------------------------------------------------------------------------------------
# Right-hand side
# --------------------------------------------------------------------------------------------


def _motor_torque(p, dth_err, thetadot):
    """Eq. (14): U(7) = -[Omega^2 (theta - theta_hat) + 2 zeta Omega thetadot] I_1(2,2)."""
    Om = p["motor_omega"]
    return -(Om * Om * dth_err + 2.0 * p["motor_zeta"] * Om * thetadot) * p["motor_inertia"]


def _rhs_core(t, y, p, theta0, dhat, motor=True, damping=True):
    """ydot with theta_hat given as the offset dhat = theta_hat - theta0 (rad)."""
    N1, N2 = p["N1"], p["N2"]
    npos = 8 + N1 + N2
    q = y[3:7]
    dth = y[7]
    eta = y[8:npos]
    v = y[npos:]
    V = v[0:3]
    w = v[3:6]
    thd = v[6]
    etad = v[7:]
    M, dM = _mass_pair(p, theta0 + dth)
    pm = M @ v
    dMv = dM @ v
    pV = pm[0:3]
    f = -thd * dMv
    f[0:3] -= _cross(w, pV)
    f[3:6] -= _cross(w, pm[3:6]) + _cross(V, pV)
    f[6] += 0.5 * (v @ dMv)  # + dT/dtheta
    f[7:] -= p["K"] * eta
    if damping:
        f[7:] -= p["D"] * etad
    if motor:
        f[6] += _motor_torque(p, dth - dhat, thd)
    vdot = np.linalg.solve(M, f)

    ydot = np.empty_like(y)
    s, x, yy, z = q
    ydot[0:3] = _dcm_unnormalised(s, x, yy, z) @ V
    wx, wy, wz = w
    # dq/dt = 1/2 q (x) (0, w)
    ydot[3] = 0.5 * (-x * wx - yy * wy - z * wz)
    ydot[4] = 0.5 * (s * wx + yy * wz - z * wy)
    ydot[5] = 0.5 * (s * wy + z * wx - x * wz)
    ydot[6] = 0.5 * (s * wz + x * wy - yy * wx)
    ydot[7:npos] = v[6:]
    ydot[npos:] = vdot
    return ydot


def rhs(t, y, p, theta0, theta_hat, motor=True, damping=True) -> np.ndarray:
    """State derivative. theta0, theta_hat in rad (absolute angles; theta_hat may also be a
    callable t -> theta_hat). y[7] holds theta - theta0."""
    th = theta_hat(t) if callable(theta_hat) else theta_hat
    return _rhs_core(t, np.asarray(y, dtype=float), p, theta0, th - theta0, motor, damping)


def theta_hat_offset(p, t):
    """theta_hat - theta0 at time t: k*delta on [(k-1)T, kT), k = 1, 2, ...; 0 before t = 0."""
    if t < 0:
        return 0.0
    k = math.floor(t / p["step_period_s"]) + 1
    return k * p["step_rad"]


# --------------------------------------------------------------------------------------------
# Simulation
# --------------------------------------------------------------------------------------------


def simulate(
    p,
    theta0_deg,
    duration_s,
    fs_hz,
    y0=None,
    method="Radau",
    rtol=1e-10,
    atol=1e-14,
    motor=True,
    damping=True,
):
    """Integrate from t = 0 (from rest unless y0 is given) to duration_s.

    One solve_ivp call per step period (restart at every step time t = kT, where theta_hat
    jumps by delta); samples at t = k/fs, k = 0..round(duration*fs), taken with t_eval.
    Returns (t, rpy_urad (n, 3), Y (n, n_state)); rpy = rotation vector of q in microrad.

    Speed: the model is only mildly stiff (motor Omega = 80 rad/s); at tight tolerances
    method="DOP853" is ~10x faster than the default "Radau" (finite-difference Jacobian;
    many small steps), e.g. 10 s: DOP853 rtol 1e-12 ~5 s, Radau rtol 1e-10 ~50 s (2 CPUs).
    """
    theta0 = math.radians(theta0_deg)
    y = rest_state(p) if y0 is None else np.array(y0, dtype=float)
    nsamp = int(round(duration_s * fs_hz)) + 1
    t_out = np.arange(nsamp) / fs_hz
    T = p["step_period_s"]
    t_end = t_out[-1]
    Y = np.empty((nsamp, y.size))
    k = 0
    t_a = 0.0
    j = 0  # next sample index to fill
    while True:
        t_b = min((k + 1) * T, t_end)
        last = t_b >= t_end
        dhat = (k + 1) * p["step_rad"] if motor else 0.0
        hi = (t_out <= t_end) if last else (t_out < t_b)
        sel = np.nonzero((t_out >= t_a) & hi)[0]
        sel = sel[sel >= j]
        if t_b > t_a:
            # t_eval = the samples in [t_a, t_b) plus t_b itself (the restart state).
            te = np.append(t_out[sel], t_b)
            if sel.size and te[-2] >= t_b:
                te = te[:-1]
            sol = solve_ivp(
                _rhs_core,
                (t_a, t_b),
                y,
                method=method,
                t_eval=te,
                rtol=rtol,
                atol=atol,
                args=(p, theta0, dhat, motor, damping),
            )
            if not sol.success:
                raise RuntimeError(f"solve_ivp failed on [{t_a}, {t_b}]: {sol.message}")
            Y[sel] = sol.y[:, : sel.size].T
            y = sol.y[:, -1].copy()
        else:
            Y[sel] = y
        if sel.size:
            j = sel[-1] + 1
        if last:
            break
        t_a = t_b
        k += 1
    rpy = rotvec_from_quat(Y[:, 3:7]) * 1e6
    return t_out, rpy, Y


# --------------------------------------------------------------------------------------------
# Linearised, locked-array frequencies
# --------------------------------------------------------------------------------------------


def locked_frequencies_hz(p, theta_deg) -> np.ndarray:
    """Nonzero system frequencies (Hz) with the array locked at theta_deg (theta not a DOF),
    linearised about rest: eigenvalues of K x = lambda M_r x, the 6 rigid zeros dropped."""
    M = mass_matrix(p, math.radians(theta_deg))
    keep = [i for i in range(M.shape[0]) if i != 6]
    Mr = M[np.ix_(keep, keep)]
    Kr = np.diag(np.concatenate([np.zeros(6), p["K"]]))
    lam = eigh(Kr, Mr, eigvals_only=True)
    lam = np.sort(lam)[6:]
    return np.sort(np.sqrt(np.abs(lam)) / (2.0 * np.pi))


# --------------------------------------------------------------------------------------------
# Invariants
# --------------------------------------------------------------------------------------------


def invariants(p, theta0, y, theta_hat=None) -> dict:
    """Inertial linear momentum C p_V, inertial angular momentum about the inertial origin
    C (p_w + R_b x p_V) with R_b = C^T R, and energy 1/2 v^T M v + 1/2 eta^T K eta.
    theta0 in rad. If theta_hat (rad, absolute) is given, the motor spring energy
    1/2 Omega^2 I_1(2,2) (theta - theta_hat)^2 is added (motor on)."""
    y = np.asarray(y, dtype=float)
    lay = state_layout(p)
    v = y[lay["v"]]
    eta = y[lay["eta"]]
    M = mass_matrix(p, theta0 + y[7])
    pm = M @ v
    Cs0 = quat_to_dcm(y[3:7])
    Rb = Cs0.T @ y[0:3]
    energy = 0.5 * v @ pm + 0.5 * eta @ (p["K"] * eta)
    if theta_hat is not None:
        err = y[7] - (theta_hat - theta0)
        energy += 0.5 * p["motor_omega"] ** 2 * p["motor_inertia"] * err * err
    return {
        "linear_momentum_inertial": Cs0 @ pm[0:3],
        "angular_momentum_inertial": Cs0 @ (pm[3:6] + np.cross(Rb, pm[0:3])),
        "energy": float(energy),
    }
