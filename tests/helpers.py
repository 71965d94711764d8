"""Shared test helpers (``tests/flexjax`` uses only those that do not import ``identify``)."""

import contextlib
import io
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import equinox as eqx
import jax.numpy as jnp
import numpy as np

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


def run_identify(*args, check=True, timeout=900):
    """The installed ``identify`` console script, as a process (for tests/e2e)."""
    cmd = ([EXE] if isinstance(EXE, str) else list(EXE)) + [str(a) for a in args]
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=timeout)
    if check and p.returncode != 0:
        raise AssertionError(f"{cmd} failed ({p.returncode}):\n{p.stderr}")
    return p


def cli(*args, check=True):
    """``identify ARGS`` in this process (``identify.cli.main``): an object with the exit
    code (``returncode``; argparse's own refusals exit 2 as well) and what it wrote to
    ``stdout`` and ``stderr``, as :func:`run_identify` returns for the process. One
    difference: equinox read ``EQX_ON_ERROR`` when this process imported it, before
    ``identify.cli`` sets it, so a failing solve raises here where the console script
    returns NaNs (a failing simulation's exit code is a test for tests/e2e)."""
    from identify.cli import main

    argv = [str(a) for a in args]
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main(argv)
        except SystemExit as e:  # argparse: bad flags, -h
            rc = e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
    p = SimpleNamespace(returncode=rc, stdout=out.getvalue(), stderr=err.getvalue())
    if check and rc != 0:
        raise AssertionError(f"identify {' '.join(argv)} failed ({rc}):\n{p.stderr}")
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


def array_parameters(sc: fj.Spacecraft, free):
    """``u -> spacecraft``: ``sc`` with the named array parameters changed (names as in
    identify.parameters: ``alpha_T1.y``, ``h_IP1.x``, ``f_T1_hz``), scaled as identify
    scales them (a coefficient ``start + scale * u``, ``scale = max(|start|, 0.1 * max
    |column|)``; the frequency ``start * exp(0.05 * u)``). With flexjax alone, for the
    library's derivative tests."""
    k = [a.name for a in sc.appendages].index("array")
    arr = sc.appendages[k]
    where = []  # (field, row or None, mode column, start, scale)
    for name in free:
        if name == "f_T1_hz":
            j = arr.mode_names.index("T1")
            where.append(("frequency_hz", None, j, float(arr.frequency_hz[j]), 0.05))
            continue
        group, axis = name.split(".")
        kind, mode = group.split("_")
        j, i = arr.mode_names.index(mode), "xyz".index(axis)
        column = np.asarray(getattr(arr, kind))[:, j]
        scale = max(abs(column[i]), 0.1 * np.abs(column).max())
        where.append((kind, i, j, float(column[i]), float(scale)))

    def spacecraft(u):
        fields = {"alpha": arr.alpha, "h": arr.h, "frequency_hz": arr.frequency_hz}
        for n, (field, i, j, x0, s) in enumerate(where):
            if field == "frequency_hz":
                fields[field] = fields[field].at[j].set(x0 * jnp.exp(s * u[n]))
            else:
                fields[field] = fields[field].at[i, j].set(x0 + s * u[n])
        a = eqx.tree_at(
            lambda m: (m.alpha, m.h, m.frequency_hz),
            arr,
            (fields["alpha"], fields["h"], fields["frequency_hz"]),
        )
        return eqx.tree_at(lambda q: q.appendages[k], sc, a)

    return spacecraft


def array_attitude(free, duration_s: float, fs_hz: float = 100.0):
    """``attitude(u, config=None, adjoint=None)``: the (n, 3) attitude [microrad] of GOES-8
    at theta = 0 over `duration_s` with the array parameters `free` moved by ``u``
    (:func:`array_parameters`), the solver's failure left to the result (``throw=False``)."""
    spacecraft = array_parameters(goes8(theta_deg=0.0), free)

    def attitude(u, config=None, adjoint=None):
        return fj.simulate(
            spacecraft(u),
            0.0,
            duration_s=duration_s,
            fs_hz=fs_hz,
            config=config,
            adjoint=adjoint,
            throw=False,
        ).attitude_urad

    return attitude


def few_parameters(sc: fj.Spacecraft):
    """A vector of six physical parameters of ``sc`` (an array ``h`` and T1 frequency, a
    damping ratio, the motor rate, the bus yaw inertia, the sail's first frequency) and
    the function that puts them back: ``get(sc) -> p``, ``put(sc, p) -> sc``."""
    arr = sc.appendage("array")
    ip1, t1 = arr.mode_names.index("IP1"), arr.mode_names.index("T1")

    def get(s):
        a = s.appendages[0]
        return jnp.stack(
            [
                a.h[0, ip1],
                a.frequency_hz[t1],
                a.damping_ratio[ip1],
                a.motor.omega,
                s.bus.inertia[2, 2],
                s.appendages[1].frequency_hz[0],
            ]
        )

    def put(s, p):
        a = s.appendages[0]
        a = eqx.tree_at(
            lambda q: (q.h, q.frequency_hz, q.damping_ratio, q.motor.omega),
            a,
            (
                a.h.at[0, ip1].set(p[0]),
                a.frequency_hz.at[t1].set(p[1]),
                a.damping_ratio.at[ip1].set(p[2]),
                p[3],
            ),
        )
        s = eqx.tree_at(
            lambda q: (q.appendages[0], q.bus.inertia), s, (a, s.bus.inertia.at[2, 2].set(p[4]))
        )
        sail = s.appendages[1]
        return eqx.tree_at(
            lambda q: q.appendages[1].frequency_hz, s, sail.frequency_hz.at[0].set(p[5])
        )

    return get, put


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


NUMBER = r"([-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?)"
"""A printed number, as a regular expression group."""


def landscape_minimum(text: str) -> tuple[float, float, float]:
    """What the loss-landscape notebook printed (its stream output `text`), checked: both
    slices have their grid minimum at the fitted point, with the fit's objective and data
    misfit. Returns the fit's objective, its data misfit and the profile's minimum
    distance from the fitted f_T1 in grid steps (``nan`` where the notebook did not
    print the fitted f_T1)."""
    import math
    import re

    m = re.search(rf"fit: objective {NUMBER}, data misfit {NUMBER}", text)
    assert m, text
    f_fit, m_fit = float(m[1]), float(m[2])
    slices = re.findall(
        rf"slice ([\w ]+): minimum at offset \({NUMBER}, {NUMBER}\) GN std, objective {NUMBER}, "
        rf"data misfit {NUMBER}",
        text,
    )
    assert len(slices) == 2, text
    for name, a, b, f, mis in slices:
        # The grid's minimum is the fitted point (offset 0, 0 to rounding of the grid),
        # with the fit's numbers.
        assert abs(float(a)) < 1e-9 and abs(float(b)) < 1e-9, (name, a, b)
        assert math.isclose(float(f), f_fit, rel_tol=1e-5), (name, f, f_fit)
        assert math.isclose(float(mis), m_fit, rel_tol=1e-5), (name, mis, m_fit)
    m = re.search(rf"profile minimum at f_T1 = {NUMBER} Hz \(grid step {NUMBER} Hz\)", text)
    assert m, text
    fitted = re.search(rf"fitted f_T1 = {NUMBER} Hz", text)
    steps = abs(float(m[1]) - float(fitted[1])) / float(m[2]) if fitted else math.nan
    return f_fit, m_fit, steps
