"""Make a steady-state attitude record WITHOUT flexjax or identify (issue 4, acceptance).

The record tests that ``identify fit`` recovers the parameters of a record the project did
not make itself: it is produced here by the independent NumPy/SciPy model
``tests/reference/goes8_numpy.py`` (written from Tadikonda 1997 and model-notes only), with
its own periodic-steady-state search (shooting, below), at another sampling rate (80 Hz,
not the project's 100 Hz) and with IP1/T1 values that are neither Table 2 nor Table 5.

Steps
-----
1. Parameters: GOES-8 nominal (``data/goes8.toml``, N1 = 5, N2 = 2); the array's IP1 and T1
   alpha [sqrt(kg)] and h [sqrt(kg) m] columns and the T1 frequency [Hz] replaced by
   ``TRUTH`` (K and D rebuilt from the frequencies; M(theta) checked positive definite).
2. Periodic steady state by shooting: unknowns ``z = (theta - theta0, eta(7), thetadot,
   etadot(7))`` just before the step at t = 0 (theta_hat = theta0); V, w from zero total
   linear and angular momentum (p_V = p_w = 0); R = 0, q = identity. The one-period map
   integrates [0, T] with theta_hat = theta0 + delta (DOP853, rtol 1e-11); the fixed point
   is ``z(T) - delta e_theta = z(0)``. Newton with a forward-difference Jacobian (the map is
   linear to ~1e-6, so the Jacobian is computed once and reused).
3. 60 s from that state at theta0 = 0 deg (steps at t = 0, T, 2T, ...; DOP853 rtol 1e-10),
   sampled at 80 Hz (round(60 * 80) = 4800 samples at k / 80 s, the project's convention);
   attitude = rotation vector of the bus quaternion relative to the start [microrad]
   (roll, pitch, yaw = bus x, y, z components); white noise 0.02 microrad RMS
   (``numpy.random.default_rng(7)``).
4. Written atomically to ``data/records/independent_theta0_80hz.csv`` in the project's
   record format, with the truth values in ``# truth_*`` header lines.

Run from the repository root: ``python tests/reference/make_independent_record.py``
(about a minute on one core).
"""

from __future__ import annotations

import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).resolve().parent))
import goes8_numpy as ref  # noqa: E402  (independent model; no flexjax / identify)

ROOT = Path(__file__).resolve().parents[2]
TOML = ROOT / "data" / "goes8.toml"
OUT = ROOT / "data" / "records" / "independent_theta0_80hz.csv"

THETA0_DEG = 0.0
FS_HZ = 80.0
DURATION_S = 60.0
NOISE_URAD = 0.02
SEED = 7
SHOOT_RTOL = 1e-11
SIM_RTOL = 1e-10
ATOL = 1e-14

# Neither Table 2 nor Table 5 (array frame; alpha [sqrt(kg)], h [sqrt(kg) m], f [Hz]).
TRUTH = {
    "alpha_IP1": (-0.0004, 0.0611, 7.0),
    "alpha_T1": (-0.30, -0.0079, -0.25),
    "h_IP1": (31.5, 0.55, 0.9),
    "h_T1": (-1.40, 4.60, 1.20),
    "f_T1_hz": 1.81,
}


def truth_params() -> dict:
    p = ref.load_params(TOML, 5, 2)
    names = p["mode_names1"]
    i_ip1, i_t1 = names.index("IP1"), names.index("T1")
    p["alpha1"] = p["alpha1"].copy()
    p["h1"] = p["h1"].copy()
    p["freq1_hz"] = p["freq1_hz"].copy()
    p["alpha1"][:, i_ip1] = TRUTH["alpha_IP1"]
    p["alpha1"][:, i_t1] = TRUTH["alpha_T1"]
    p["h1"][:, i_ip1] = TRUTH["h_IP1"]
    p["h1"][:, i_t1] = TRUTH["h_T1"]
    p["freq1_hz"][i_t1] = TRUTH["f_T1_hz"]
    om = 2.0 * np.pi * np.concatenate([p["freq1_hz"], p["freq2_hz"]])
    p["K"] = om**2
    p["D"] = 2.0 * p["zeta_modes"] * om
    # Positive definite mass matrix over a full turn of the array (and at theta0).
    lam_min = min(
        np.linalg.eigvalsh(ref.mass_matrix(p, math.radians(a))).min()
        for a in [THETA0_DEG, *range(-180, 181, 15)]
    )
    if not lam_min > 0:
        raise SystemExit(f"mass matrix not positive definite (min eigenvalue {lam_min:g})")
    p["_lam_min"] = float(lam_min)
    return p


def full_state(p, theta0, z) -> np.ndarray:
    """State with flexible part z, R = 0, q = 1 and V, w from p_V = p_w = 0."""
    lay = ref.state_layout(p)
    nf = z.size // 2  # theta offset + eta
    y = ref.rest_state(p)
    y[7 : 7 + nf] = z[:nf]
    M = ref.mass_matrix(p, theta0 + z[0])
    vflex = z[nf:]
    y[lay["thetadot"]] = vflex[0]
    y[lay["etadot"]] = vflex[1:]
    y[lay["V"].start : lay["w"].stop] = np.linalg.solve(M[:6, :6], -M[:6, 6:] @ vflex)
    return y


def flex_part(p, y) -> np.ndarray:
    lay = ref.state_layout(p)
    return np.concatenate([y[7 : lay["n_pos"]], y[lay["thetadot"] : lay["n_state"]]])


def period_map(p, theta0, z) -> np.ndarray:
    """z(T-) with theta offset reduced by delta, from z(0-) (step at t = 0)."""
    T, delta = p["step_period_s"], p["step_rad"]
    sol = solve_ivp(
        ref.rhs,
        (0.0, T),
        full_state(p, theta0, z),
        method="DOP853",
        rtol=SHOOT_RTOL,
        atol=ATOL,
        args=(p, theta0, theta0 + delta),
    )
    if not sol.success:
        raise RuntimeError(sol.message)
    out = flex_part(p, sol.y[:, -1])
    out[0] -= delta
    return out


def steady_state(p, theta0):
    n = 2 * (1 + p["N1"] + p["N2"])
    z = np.zeros(n)
    F = period_map(p, theta0, z) - z
    J = np.empty((n, n))
    eps = 1e-6
    for j in range(n):
        dz = np.zeros(n)
        dz[j] = eps
        J[:, j] = (period_map(p, theta0, z + dz) - (z + dz) - F) / eps
    history = [float(np.max(np.abs(F)))]
    for _ in range(4):
        z = z - np.linalg.solve(J, F)
        F = period_map(p, theta0, z) - z
        history.append(float(np.max(np.abs(F))))
        if history[-1] <= 1e-13 * max(1.0, float(np.max(np.abs(z)))) or history[-1] < 1e-15:
            break
    return z, F, history


def write_record(path: Path, t, att, meta: dict) -> None:
    lines = [f"# {k}: {v}" for k, v in meta.items()]
    lines.append("t_s,roll_urad,pitch_urad,yaw_urad")
    lines += [f"{ti:.9f},{a:.10g},{b:.10g},{c:.10g}" for ti, (a, b, c) in zip(t, att, strict=True)]
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write("\n".join(lines) + "\n")
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def main() -> None:
    t0 = time.perf_counter()
    p = truth_params()
    theta0 = math.radians(THETA0_DEG)
    print(f"mass matrix positive definite: min eigenvalue {p['_lam_min']:.4g}")

    z, F, hist = steady_state(p, theta0)
    t1 = time.perf_counter()
    print("shooting |F|_inf per iteration: " + ", ".join(f"{h:.3g}" for h in hist))
    print(
        f"fixed-point residual |F|_inf = {np.max(np.abs(F)):.3g}, |z|_inf = "
        f"{np.max(np.abs(z)):.3g} (relative {np.max(np.abs(F)) / np.max(np.abs(z)):.3g}); "
        f"{t1 - t0:.1f} s"
    )

    y0 = full_state(p, theta0, z)
    t, rpy, _ = ref.simulate(
        p, THETA0_DEG, DURATION_S, FS_HZ, y0=y0, method="DOP853", rtol=SIM_RTOL, atol=ATOL
    )
    n = int(round(DURATION_S * FS_HZ))  # project convention: k / fs, k = 0 .. n-1
    t, rpy = t[:n], rpy[:n]
    att = rpy + np.random.default_rng(SEED).normal(0.0, NOISE_URAD, size=rpy.shape)
    t2 = time.perf_counter()
    print(f"simulation {DURATION_S:g} s at {FS_HZ:g} Hz: {t2 - t1:.1f} s")

    trip = lambda v: ",".join(f"{x:g}" for x in v)  # noqa: E731
    meta = {
        "theta_deg": f"{THETA0_DEG:.1f}",
        "fs_hz": f"{FS_HZ:.1f}",
        "sensor": "corrected",
        "source": (
            "tests/reference/make_independent_record.py (independent NumPy/SciPy implementation)"
        ),
        "params": "goes8 nominal (Table 2) with IP1/T1 replaced by the truth_* values",
        "truth_alpha_IP1": trip(TRUTH["alpha_IP1"]),
        "truth_alpha_T1": trip(TRUTH["alpha_T1"]),
        "truth_h_IP1": trip(TRUTH["h_IP1"]),
        "truth_h_T1": trip(TRUTH["h_T1"]),
        "truth_f_T1_hz": f"{TRUTH['f_T1_hz']:g}",
        "start": "steady",
        "steady_residual": f"{np.max(np.abs(F)):.3g}",
        "solver": "scipy DOP853",
        "rtol": f"{SIM_RTOL:g}",
        "atol": f"{ATOL:g}",
        "modes": f"array={p['N1']},sail={p['N2']}",
        "damping_ratio": "0.005",
        "noise_urad": f"{NOISE_URAD:g}",
        "seed": str(SEED),
    }
    write_record(OUT, t, att, meta)
    print(f"wrote {OUT.relative_to(ROOT)} ({n} samples); total {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
