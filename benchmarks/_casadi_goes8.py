"""GOES-8 equations of motion built symbolically in CasADi and integrated with SUNDIALS CVODES.

Same model as ``tests/reference/goes8_numpy.py`` (Tadikonda 1997 Eq. (3), (8), (9), (13),
(14) with the corrections of docs/model.md; Boltzmann-Hamel form), written again with
``casadi.SX`` so that CVODES gets an exact symbolic Jacobian. Used as a speed benchmark and
as a second, independent check of the NumPy reference.

Stepping: theta_hat - theta0 = k*delta on [(k-1)T, kT) enters as the integrator parameter
``p``; the system is autonomous, so one integrator over [0, T] with the per-period output
grid serves every period (cached per distinct grid), and CVODES restarts at every step.

    python benchmarks/_casadi_goes8.py            # 60 s at theta = 0, N1 = 5, N2 = 2
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tests.reference import goes8_numpy as ref  # noqa: E402


def _dm(a):
    return ca.DM(np.atleast_2d(np.asarray(a, dtype=float)).T if np.ndim(a) == 1 else a)


def _mass_pair_sx(p, theta):
    """(M(theta), dM/dtheta) as SX, the same hand-derived blocks as the NumPy reference."""
    N1, N2 = p["N1"], p["N2"]
    n = 7 + N1 + N2
    l = _dm(p["l"])
    L = ca.skew(l)
    L2 = ca.mtimes(L, L)
    c, s = ca.cos(theta), ca.sin(theta)
    E = ca.DM.eye(3)
    C = E + s * L + (1 - c) * L2
    Cp = c * L + s * L2  # dC/dtheta = l~ C
    m1, m2, ms = p["m1"], p["m2"], p["m_s"]
    r1, r2, rc1, rc2 = _dm(p["r1"]), _dm(p["r2"]), _dm(p["rc1"]), _dm(p["rc2"])
    I1 = _dm(p["I1"])
    a1, h1 = _dm(p["alpha1"]), _dm(p["h1"])
    a2, h2 = _dm(p["alpha2"]), _dm(p["h2"])
    mt = ms + m1 + m2

    def outer(a, b):
        return ca.mtimes(a, b.T)

    def dot(a, b):
        return ca.dot(a, b)

    Crc = ca.mtimes(C, rc1)
    mrc = ms * _dm(p["rc_s"]) + m1 * (r1 + Crc) + m2 * (r2 + rc2)
    I1b = ca.mtimes([C, I1, C.T])
    Isys = (
        _dm(p["I_s"])
        + I1b
        + _dm(p["I2"])
        + m1
        * ((dot(r1, r1) + 2 * dot(r1, Crc)) * E - outer(r1, r1) - outer(r1, Crc) - outer(Crc, r1))
        + m2
        * ((dot(r2, r2) + 2 * dot(r2, rc2)) * E - outer(r2, r2) - outer(r2, rc2) - outer(rc2, r2))
    )
    Iq = I1b + m1 * (dot(r1, Crc) * E - outer(Crc, r1))
    Ca1 = ca.mtimes(C, a1)
    Ch1 = ca.mtimes(C, h1)
    S1 = ca.skew(r1)

    def assemble(VV, Vw, Vt, Ve1, Ve2, ww, wt, we1, we2, tt, te1, ee):
        rows = [
            ca.horzcat(VV, Vw, Vt, Ve1, Ve2),
            ca.horzcat(Vw.T, ww, wt, we1, we2),
            ca.horzcat(Vt.T, wt.T, tt, te1, ca.SX.zeros(1, N2)),
            ca.horzcat(Ve1.T, we1.T, te1.T, ee[:N1, :]),
            ca.horzcat(Ve2.T, we2.T, ca.SX.zeros(N2, 1), ee[N1:, :]),
        ]
        M = ca.vertcat(*rows)
        assert M.shape == (n, n)
        return M

    M = assemble(
        mt * E,
        -ca.skew(mrc),
        ca.cross(l, m1 * Crc),
        Ca1,
        a2,
        Isys,
        ca.mtimes(Iq, l),
        ca.mtimes(S1, Ca1) + Ch1,
        ca.mtimes(ca.skew(r2), a2) + h2,
        ca.mtimes([l.T, I1b, l]),
        ca.mtimes(l.T, Ch1),
        ca.DM.eye(N1 + N2),
    )
    dCrc = ca.mtimes(Cp, rc1)
    A = ca.mtimes([Cp, I1, C.T])
    dI1b = A + A.T
    dIsys = dI1b + m1 * (2 * dot(r1, dCrc) * E - outer(r1, dCrc) - outer(dCrc, r1))
    dIq = dI1b + m1 * (dot(r1, dCrc) * E - outer(dCrc, r1))
    dCa1 = ca.mtimes(Cp, a1)
    dM = assemble(
        ca.DM.zeros(3, 3),
        -ca.skew(m1 * dCrc),
        ca.cross(l, m1 * dCrc),
        dCa1,
        ca.DM.zeros(3, N2),
        dIsys,
        ca.mtimes(dIq, l),
        ca.mtimes(S1, dCa1) + ca.mtimes(Cp, h1),
        ca.DM.zeros(3, N2),
        ca.mtimes([l.T, dI1b, l]),
        ca.mtimes([l.T, Cp, h1]),
        ca.DM.zeros(N1 + N2, N1 + N2),
    )
    return M, dM


def build_rhs(p, theta0, motor=True, damping=True, schur=False):
    """SX state, parameter (theta_hat - theta0) and ode expression; state as in the reference.

    ``schur``: solve ``M vdot = f`` as flexjax's field does (``flexjax._eom.solve_mass_matrix``):
    the modal block of ``M`` is the identity, so only the 7 x 7 Schur complement
    ``A - B B^T`` of ``M = [[A, B], [B^T, I]]`` is factorised; otherwise the whole 14 x 14
    ``M`` is (``ca.solve``)."""
    N1, N2 = p["N1"], p["N2"]
    npos = 8 + N1 + N2
    n = 7 + N1 + N2
    x = ca.SX.sym("x", npos + n)
    dhat = ca.SX.sym("dhat")
    q = x[3:7]
    dth = x[7]
    eta = x[8:npos]
    v = x[npos:]
    V, w, thd, etad = v[0:3], v[3:6], v[6], v[7:]
    M, dM = _mass_pair_sx(p, theta0 + dth)
    pm = ca.mtimes(M, v)
    dMv = ca.mtimes(dM, v)
    pV, pw = pm[0:3], pm[3:6]
    gen = -ca.cross(w, pw) - ca.cross(V, pV)
    f_rigid = ca.vertcat(-ca.cross(w, pV), gen, 0.5 * ca.dot(v, dMv))
    if motor:
        Om = p["motor_omega"]
        U7 = -(Om**2 * (dth - dhat) + 2 * p["motor_zeta"] * Om * thd) * p["motor_inertia"]
        f_rigid[6] += U7
    f_flex = -_dm(p["K"]) * eta
    if damping:
        f_flex -= _dm(p["D"]) * etad
    f = -thd * dMv + ca.vertcat(f_rigid, f_flex)
    if schur:
        r = 7
        A, B = M[:r, :r], M[:r, r:]
        f_r, f_f = f[:r], f[r:]
        x_r = ca.solve(A - ca.mtimes(B, B.T), f_r - ca.mtimes(B, f_f))
        vdot = ca.vertcat(x_r, f_f - ca.mtimes(B.T, x_r))
    else:
        vdot = ca.solve(M, f)
    s, qx, qy, qz = q[0], q[1], q[2], q[3]
    Cs0 = ca.vertcat(
        ca.horzcat(1 - 2 * (qy**2 + qz**2), 2 * (qx * qy - s * qz), 2 * (qx * qz + s * qy)),
        ca.horzcat(2 * (qx * qy + s * qz), 1 - 2 * (qx**2 + qz**2), 2 * (qy * qz - s * qx)),
        ca.horzcat(2 * (qx * qz - s * qy), 2 * (qy * qz + s * qx), 1 - 2 * (qx**2 + qy**2)),
    )
    wx, wy, wz = w[0], w[1], w[2]
    qdot = 0.5 * ca.vertcat(
        -qx * wx - qy * wy - qz * wz,
        s * wx + qy * wz - qz * wy,
        s * wy + qz * wx - qx * wz,
        s * wz + qx * wy - qy * wx,
    )
    ode = ca.vertcat(ca.mtimes(Cs0, V), qdot, v[6:], vdot)
    return x, dhat, ode


class CasadiGoes8:
    """CVODES integration of the GOES-8 model with stepping; see build()."""

    def __init__(
        self,
        p,
        theta0_deg,
        fs_hz,
        method="bdf",
        rtol=1e-7,
        atol=1e-12,
        motor=True,
        damping=True,
        opts=None,
        schur=False,
    ):
        self.p = p
        self.theta0 = math.radians(theta0_deg)
        self.fs = float(fs_hz)
        self.motor = motor
        self.T = p["step_period_s"]
        x, dhat, ode = build_rhs(p, self.theta0, motor=motor, damping=damping, schur=schur)
        self.dae = {"x": x, "p": dhat, "ode": ode}
        self.n_state = x.shape[0]
        self.opts = {
            "linear_multistep_method": method,
            "reltol": rtol,
            "abstol": atol,
            "max_num_steps": 1_000_000,
        }
        if opts:
            self.opts.update(opts)
        self._cache = {}
        # Pre-create the integrators for the grids of the first few full periods (for fs*T
        # rational with small denominator that is all of them), so run() measures integration.
        for k in range(8):
            self._integrator(self._grid(k, math.inf)[0])

    def _grid(self, k, t_end):
        """Output offsets (from kT) of the samples in [kT, (k+1)T) and the segment end."""
        t_a = k * self.T
        t_b = min((k + 1) * self.T, t_end)
        j0 = math.ceil(t_a * self.fs - 1e-7)
        j1 = math.ceil(t_b * self.fs - 1e-7)  # samples j0 .. j1-1 (and j1 if t_b = t_end)
        last = t_b >= t_end
        if last:
            j1 = int(round(t_end * self.fs)) + 1
        idx = np.arange(j0, j1)
        offs = np.round((idx / self.fs - t_a) * 1e9) / 1e9
        offs = np.clip(offs, 0.0, None)
        seg = round((t_b - t_a) * 1e9) / 1e9
        grid = tuple(offs.tolist()) + ((seg,) if not (offs.size and offs[-1] >= seg) else ())
        return grid, idx

    def _integrator(self, grid):
        F = self._cache.get(grid)
        if F is None:
            F = ca.integrator("F", "cvodes", self.dae, 0.0, list(grid), self.opts)
            self._cache[grid] = F
        return F

    def run(self, duration_s, y0=None):
        """Integrate from t = 0 (from rest unless y0) to duration_s; returns (t, rpy_urad).
        The states at the samples are left in self.Y."""
        nsamp = int(round(duration_s * self.fs)) + 1
        t_end = (nsamp - 1) / self.fs
        Y = np.empty((nsamp, self.n_state))
        y = ref.rest_state(self.p) if y0 is None else np.asarray(y0, dtype=float)
        k = 0
        while True:
            grid, idx = self._grid(k, t_end)
            F = self._integrator(grid)
            dhat = (k + 1) * self.p["step_rad"] if self.motor else 0.0
            xf = np.asarray(F(x0=y, p=dhat)["xf"])
            Y[idx] = xf[:, : idx.size].T
            y = xf[:, -1]
            if (k + 1) * self.T >= t_end:
                break
            k += 1
        self.Y = Y
        t = np.arange(nsamp) / self.fs
        return t, ref.rotvec_from_quat(Y[:, 3:7]) * 1e6


def build(params, theta0_deg, fs_hz, method="bdf", rtol=1e-7, atol=1e-12, **kw):
    """Construct the symbolic model and CVODES integrators (method "bdf" or "adams")."""
    return CasadiGoes8(params, theta0_deg, fs_hz, method=method, rtol=rtol, atol=atol, **kw)


def main():
    p = ref.load_params(ROOT / "identify" / "data" / "goes8.toml", n_array=5, n_sail=2)
    fs = 100.0
    duration = 60.0
    print(f"GOES-8, theta0 = 0 deg, N1 = 5, N2 = 2, fs = {fs:g} Hz, {duration:g} s of stepping")
    results = {}
    for method in ("bdf", "adams"):
        t0 = time.perf_counter()
        sim = build(p, 0.0, fs, method=method, rtol=1e-7, atol=1e-12)
        t_build = time.perf_counter() - t0
        t0 = time.perf_counter()
        t, rpy = sim.run(duration)
        t_run = time.perf_counter() - t0
        results[method] = (t, rpy)
        print(
            f"  cvodes {method:5s} rtol 1e-7 atol 1e-12: build {t_build:6.3f} s, run {t_run:6.3f} s"
        )

    # Accuracy against the NumPy reference at tight tolerance (10 s).
    t_cmp = 10.0
    t0 = time.perf_counter()
    tr, rpy_ref, _ = ref.simulate(p, 0.0, t_cmp, fs, method="DOP853", rtol=1e-12, atol=1e-16)
    print(
        f"  scipy DOP853 rtol 1e-12 atol 1e-16, {t_cmp:g} s: {time.perf_counter() - t0:.2f} s"
        f"; max |rpy| = {np.abs(rpy_ref).max(axis=0).round(3)} urad"
    )
    nc = rpy_ref.shape[0]
    for method, (_t, rpy) in results.items():
        err = np.abs(rpy[:nc] - rpy_ref).max(axis=0)
        print(f"  max |rpy_cvodes_{method} - rpy_ref| over {t_cmp:g} s (urad): {err}")
    sim = build(p, 0.0, fs, method="bdf", rtol=1e-11, atol=1e-16)
    t0 = time.perf_counter()
    _, rpy = sim.run(t_cmp)
    t_run = time.perf_counter() - t0
    print(
        f"  cvodes bdf rtol 1e-11 atol 1e-16, {t_cmp:g} s: run {t_run:.2f} s, "
        f"max |diff| vs ref (urad) {np.abs(rpy - rpy_ref).max(axis=0)}"
    )


if __name__ == "__main__":
    main()
