"""Choosing the spacecraft model: ``nominal`` (Tables 1-3 of Tadikonda 1997), ``table5``
(the on-orbit values of Table 5 at the angle given) or a spacecraft TOML file."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import equinox as eqx
import jax.numpy as jnp
import numpy as np

import flexjax as fj

from ._errors import UserError
from ._runtime import data_dir


def default_spacecraft_file() -> Path:
    """The bundled GOES-8 spacecraft file (``identify/data/goes8.toml``)."""
    return data_dir() / "goes8.toml"


def _load(path: Path, **kwargs) -> fj.Spacecraft:
    try:
        return fj.load_spacecraft(path, **kwargs)
    except fj.SpacecraftFileError as e:
        raise UserError(str(e), source=str(path)) from None


def load_default_spacecraft() -> fj.Spacecraft:
    """The nominal GOES-8 model (the prior of a fit)."""
    return _load(default_spacecraft_file())


def load_model(
    params: str,
    theta_deg: float,
    *,
    modes: Mapping[str, int] | None = None,
    damping_ratio: float | None = None,
) -> fj.Spacecraft:
    """The spacecraft named by `params`, checked to be physically valid at `theta_deg`.

    **Arguments:**

    - `params`: ``nominal``, ``table5`` or the path of a spacecraft TOML file.
    - `theta_deg`: array angle [deg] (selects the Table 5 values; every joint starts there).
    - `modes`: modes kept per appendage name (default: each file's ``default_modes``).
    - `damping_ratio`: modal damping ratio of every mode [-] (default: the file's).

    **Raises:** [`identify.UserError`][] naming the file and field, or the setting.
    """
    if damping_ratio is not None and not (math.isfinite(damping_ratio) and 0 <= damping_ratio < 1):
        raise UserError(
            f"`damping_ratio` {damping_ratio!r}: expected a damping ratio in [0, 1)",
            field="damping_ratio",
        )
    kwargs = dict(modes=dict(modes or {}), damping_ratio=damping_ratio)
    if params in ("nominal", "table5"):
        path = default_spacecraft_file()
        variant = "table5" if params == "table5" else None
        sc = _load(path, variant=variant, theta_deg=theta_deg, **kwargs)
    else:
        path = Path(params)
        if path.is_dir():
            raise UserError(
                f"`params` {params}: is a folder; expected a spacecraft TOML file",
                field="params",
            )
        if not path.exists():
            raise UserError(
                f"`params` {params}: no such file (or 'nominal', 'table5')", field="params"
            )
        sc = _load(path, **kwargs)
    check_physical(sc, [math.radians(theta_deg)] * sc.n_joints, source=str(path))
    return sc


def parameter_set_for(params: str):
    """The parameter set (:func:`identify.parameters.parameter_set_of`) of the model
    `params` names (``nominal``, ``table5`` or a spacecraft TOML), whatever the angle.

    **Raises:** [`identify.UserError`][] as :func:`load_model`."""
    from .parameters import GOES8, parameter_set_of

    if params in ("nominal", "table5"):
        return GOES8
    path = Path(params)
    if path.is_dir() or not path.exists():
        raise UserError(f"`params` {params}: no such file (or 'nominal', 'table5')", field="params")
    return parameter_set_of(_load(path))


def check_physical(sc: fj.Spacecraft, theta_rad, source: str | None = None) -> None:
    """The mass matrix must be positive definite at the angle ``theta_rad`` [rad].

    **Raises:** [`identify.UserError`][] naming the file and the appendage whose modal
    momentum coefficients are too large for the body masses and inertias.
    """
    theta = jnp.atleast_1d(jnp.asarray(theta_rad, dtype=float))
    if bool(fj.is_positive_definite(fj.mass_matrix(sc, theta))):
        return
    culprits = []
    for k, a in enumerate(sc.appendages):
        # The appendage alone on the bus (the others' coefficients set to zero).
        trial = sc
        for j, b in enumerate(sc.appendages):
            if j != k:
                trial = eqx.tree_at(
                    lambda s, j=j: (s.appendages[j].alpha, s.appendages[j].h),
                    trial,
                    (jnp.zeros_like(b.alpha), jnp.zeros_like(b.h)),
                )
        if not bool(fj.is_positive_definite(fj.mass_matrix(trial, theta))):
            culprits.append(a.name)
    M = np.asarray(fj.mass_matrix(sc, theta))
    where = f"{source}: " if source else ""
    names = ", ".join(f"appendages '{c}'" for c in culprits) or "the appendages together"
    if np.all(np.isfinite(M)):
        smallest = f"smallest eigenvalue {np.linalg.eigvalsh(M).min():.3g}"
    else:
        smallest = "entries beyond the floating-point range"
    raise UserError(
        f"{where}spacecraft {sc.name!r}: the mass matrix is not positive definite "
        f"({smallest}); the modal momentum coefficients "
        f"(alpha, h) of {names} are too large for the body masses and inertias",
        source=source,
        field="alpha/h",
    )


def component_frequencies(sc: fj.Spacecraft) -> dict[str, float]:
    """``{"array.T1": f_hz, ...}``: every component mode's frequency [Hz]."""
    return {
        f"{a.name}.{m}": float(a.frequency_hz[j])
        for a in sc.appendages
        for j, m in enumerate(a.mode_names)
    }


START_LIMIT = 1e6
"""The largest magnitude of a start coefficient [sqrt(kg), sqrt(kg) m] and of a start
f_T1 [Hz] that :func:`read_start_values` accepts."""


def read_start_values(path: str | Path | None, pset=None) -> dict[str, float] | None:
    """Start values of a fit (``None``: none given) from a ``fit.json`` (its
    ``parameters``, or an object of the same shape) or a spacecraft TOML.

    The values are those of the parameter set `pset` (default GOES-8's,
    :data:`identify.parameters.GOES8`). A JSON file must give each coefficient group
    (GOES-8: ``alpha_IP1``, ``alpha_T1``, ``h_IP1``, ``h_T1``) as a list of three finite
    numbers and each frequency (``f_T1_hz``) as a positive number of Hz (``true`` is not a
    number), each of magnitude at most :data:`START_LIMIT`.

    **Raises:** [`identify.UserError`][] naming the file and the field.
    """
    if path is None:
        return None
    from ._io import Fields, read_json
    from .parameters import AXES, GOES8

    p = Path(path)
    if p.is_dir() or not p.exists():
        raise UserError(
            f"`start` {p}: expected a fit.json or spacecraft TOML file",
            source=str(p),
            field="start",
        )
    if p.suffix.lower() != ".json":
        return (pset or GOES8).read_values(_load(p))
    d = read_json(p, "start values file")
    F = Fields(p, "start values file")
    if not isinstance(d, dict):
        raise F.fail("parameters", "a JSON object with 'parameters' (a fit.json)", d)
    where = "parameters"
    if "parameters" in d:
        d = F.mapping(d, "parameters")
    else:
        where = ""
    out: dict[str, float] = {}
    pset = pset or GOES8
    for g in pset.coefficient_groups:
        field = f"{where}.{g}" if where else g
        v = F.array(d, g, field, shape=(len(AXES),), lo=-START_LIMIT, hi=START_LIMIT)
        out.update({f"{g}.{a}": float(x) for a, x in zip(AXES, v, strict=True)})
    for g in pset.frequencies:
        field = f"{where}.{g}" if where else g
        out[g] = float(F.number(d, g, field, lo=0, lo_open=True, hi=START_LIMIT))
    return out
