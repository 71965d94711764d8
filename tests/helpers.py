"""Shared test helpers."""

import shutil
import subprocess
import sys
from pathlib import Path

import flexjax as fj

ROOT = Path(__file__).resolve().parents[1]
GOES8 = ROOT / "identify" / "data" / "goes8.toml"

# The console script installed next to this interpreter (the venv's), else on PATH.
_BESIDE = Path(sys.executable).with_name("identify")
EXE = (
    str(_BESIDE)
    if _BESIDE.exists()
    else (shutil.which("identify") or [sys.executable, "-m", "identify.cli"])
)


def run_identify(*args, check=True):
    cmd = ([EXE] if isinstance(EXE, str) else list(EXE)) + list(args)
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=900)
    if check and p.returncode != 0:
        raise AssertionError(f"{cmd} failed ({p.returncode}):\n{p.stderr}")
    return p


# Tadikonda (1997) Table 4, "present method" (computed with N1 = 7, N2 = 5): the ten
# frequencies that N1 = N2 = 5 can reproduce [Hz].
TABLE4_PRESENT = [
    0.19950,
    0.25791,
    0.33056,
    0.97920,
    1.11905,
    1.14354,
    1.81379,
    1.82298,
    1.85410,
    2.59547,
]


def goes8(**kwargs) -> fj.Spacecraft:
    return fj.load_spacecraft(GOES8, **kwargs)


def header_truth(meta) -> dict:
    """The 13 truth values of a record made by tests/reference (its ``truth_*`` header
    lines), named as in identify.parameters.NAMES."""
    out = {}
    for g in ("alpha_IP1", "alpha_T1", "h_IP1", "h_T1"):
        for a, v in zip("xyz", meta[f"truth_{g}"].split(",")):
            out[f"{g}.{a}"] = float(v)
    out["f_T1_hz"] = float(meta["truth_f_T1_hz"])
    return out


def linear_record(sc, theta_deg, duration, fs, noise, seed):
    """A record of the linear steady response of ``sc`` at ``theta_deg`` [deg], ``duration``
    [s] at ``fs`` [Hz], with white noise of ``noise`` [urad] (seeded); returns the clean
    attitude and the noisy :class:`identify.records.Record`."""
    import math

    import jax.numpy as jnp
    import numpy as np

    from flexjax.sensors import add_white_noise
    from identify.records import Record

    th = jnp.array([math.radians(theta_deg)])
    clean = np.asarray(
        fj.linear_steady_response(sc, th, duration_s=duration, fs_hz=fs).attitude_urad
    )
    att = np.asarray(add_white_noise(np.random.default_rng(seed), clean, noise))
    t = np.arange(clean.shape[0]) / fs
    return clean, Record(
        t_s=t, attitude_urad=att, fs_hz=fs, theta_deg=theta_deg, sensor="corrected"
    )
