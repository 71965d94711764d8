"""Spacecraft files: TOML in the ``flexjax.spacecraft/1`` schema (see ``data/goes8.toml``).

Loading validates everything before an array is built; every error names the file and
the field (``appendages[0].modes[3].h``) and says what was expected.
"""

from __future__ import annotations

import math
import os
import tempfile
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import jax.numpy as jnp
import numpy as np

from ._spacecraft import Appendage, Bus, Motor, Spacecraft
from ._toml import dumps

SCHEMA = "flexjax.spacecraft/1"


class SpacecraftFileError(ValueError):
    """A spacecraft file (or dict) that does not follow the schema."""


class _Reader:
    def __init__(self, source: str):
        self.source = source

    def fail(self, field: str, msg: str):
        raise SpacecraftFileError(f"{self.source}: field '{field}': {msg}")

    def get(self, table: Mapping, key: str, where: str, default: Any = ...):
        if key not in table:
            if default is ...:
                self.fail(f"{where}{key}", "missing (required)")
            return default
        return table[key]

    def number(self, table, key, where, *, positive=False, nonneg=False, default=...):
        v = self.get(table, key, where, default)
        field = f"{where}{key}"
        if isinstance(v, bool) or not isinstance(v, int | float):
            self.fail(field, f"expected a number, got {v!r}")
        v = float(v)
        if not math.isfinite(v):
            self.fail(field, f"expected a finite number, got {v!r}")
        if positive and v <= 0:
            self.fail(field, f"expected a positive number, got {v!r}")
        if nonneg and v < 0:
            self.fail(field, f"expected a non-negative number, got {v!r}")
        return v

    def array(self, table, key, where, shape, default=...):
        v = self.get(table, key, where, default)
        field = f"{where}{key}"
        try:
            a = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            self.fail(field, f"expected numbers of shape {shape}, got {v!r}")
        if a.shape != shape:
            self.fail(field, f"expected shape {shape}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            self.fail(field, "expected finite numbers")
        return a

    def inertia(self, table, key, where):
        a = self.array(table, key, where, (3, 3))
        field = f"{where}{key}"
        if not np.allclose(a, a.T, rtol=0, atol=1e-9 * max(1.0, np.abs(a).max())):
            self.fail(field, "expected a symmetric 3x3 matrix")
        ev = np.linalg.eigvalsh(0.5 * (a + a.T))
        if ev.min() <= 0:
            self.fail(field, f"expected a positive definite inertia, eigenvalues {ev.tolist()}")
        return 0.5 * (a + a.T)


def _f(x) -> jnp.ndarray:
    return jnp.asarray(x, dtype=float)


def spacecraft_from_dict(
    data: Mapping[str, Any],
    *,
    source: str = "<spacecraft>",
    modes: Mapping[str, int] | None = None,
    variant: str | None = None,
    theta_deg: float | None = None,
    damping_ratio: float | None = None,
) -> Spacecraft:
    """Build a [`Spacecraft`][] from parsed TOML.

    **Arguments:**

    - `modes`: number of modes to keep per appendage name (default: each appendage's
      ``default_modes``, else all).
    - `variant`: apply the ``[[variants]]`` of that name whose ``angles_deg`` holds
      `theta_deg` (``table5``: Tadikonda's Table 5).
    - `damping_ratio`: override every modal damping ratio [-].
    """
    r = _Reader(source)
    data = dict(data)
    schema = data.get("schema", SCHEMA)
    if schema != SCHEMA:
        r.fail("schema", f"expected {SCHEMA!r}, got {schema!r}")
    name = str(data.get("name", Path(source).stem))
    bus_t = r.get(data, "bus", "")
    if not isinstance(bus_t, Mapping):
        r.fail("bus", "expected a table")
    bus = Bus(
        mass=_f(r.number(bus_t, "mass_kg", "bus.", positive=True)),
        r_c=_f(r.array(bus_t, "r_c_m", "bus.", (3,))),
        inertia=_f(r.inertia(bus_t, "inertia_kg_m2", "bus.")),
    )
    apps_t = r.get(data, "appendages", "")
    if not isinstance(apps_t, list) or not all(isinstance(a, Mapping) for a in apps_t):
        r.fail("appendages", "expected an array of tables [[appendages]]")
    modes = dict(modes or {})
    overrides = _variant_overrides(r, data, variant, theta_deg, [a.get("name") for a in apps_t])
    known = {a.get("name") for a in apps_t}
    for k in modes:
        if k not in known:
            r.fail("appendages", f"no appendage named {k!r} (have {sorted(map(str, known))})")
    appendages = []
    for i, a in enumerate(apps_t):
        w = f"appendages[{i}]."
        aname = r.get(a, "name", w)
        if not isinstance(aname, str) or not aname:
            r.fail(f"{w}name", "expected a non-empty string")
        mass = r.number(a, "mass_kg", w, positive=True)
        r_c = r.array(a, "r_c_m", w, (3,))
        interface = r.array(a, "interface_m", w, (3,))
        inertia = r.inertia(a, "inertia_kg_m2", w)
        mounting = r.array(a, "mounting", w, (3, 3), default=np.eye(3).tolist())
        if (
            not np.allclose(mounting @ mounting.T, np.eye(3), atol=1e-9)
            or np.linalg.det(mounting) < 0
        ):
            r.fail(f"{w}mounting", "expected a proper rotation matrix")
        joint = r.get(a, "joint", w, "fixed")
        if joint not in ("fixed", "revolute"):
            r.fail(f"{w}joint", f"expected 'fixed' or 'revolute', got {joint!r}")
        axis = motor = None
        if joint == "revolute":
            axis = r.array(a, "axis", w, (3,))
            n = np.linalg.norm(axis)
            if not abs(n - 1) < 1e-9:
                r.fail(f"{w}axis", f"expected a unit vector, got norm {n}")
            m = r.get(a, "motor", w)
            if not isinstance(m, Mapping):
                r.fail(f"{w}motor", "expected a table [appendages.motor]")
            mw = f"{w}motor."
            default_inertia = float(axis @ inertia @ axis)
            motor = Motor(
                omega=_f(r.number(m, "omega_rad_s", mw, positive=True)),
                zeta=_f(r.number(m, "zeta", mw, nonneg=True)),
                step=_f(math.radians(r.number(m, "step_deg", mw))),
                period=r.number(m, "period_s", mw, positive=True),
                inertia=_f(
                    r.number(m, "inertia_kg_m2", mw, positive=True, default=default_inertia)
                ),
            )
        zeta_default = r.number(a, "damping_ratio", w, nonneg=True, default=0.005)
        if damping_ratio is not None:
            zeta_default = float(damping_ratio)
        modes_t = r.get(a, "modes", w, [])
        if not isinstance(modes_t, list):
            r.fail(f"{w}modes", "expected an array of tables [[appendages.modes]]")
        n_keep = modes.get(aname, a.get("default_modes", len(modes_t)))
        if isinstance(n_keep, bool) or not isinstance(n_keep, int) or n_keep < 0:
            r.fail(f"{w}default_modes", f"expected a non-negative integer, got {n_keep!r}")
        if n_keep > len(modes_t):
            r.fail(
                f"{w}modes", f"{n_keep} modes requested for {aname!r}, the file has {len(modes_t)}"
            )
        names, alphas, hs, fs, zs = [], [], [], [], []
        ov = overrides.get(aname, {})
        for j, md in enumerate(modes_t[:n_keep]):
            mw = f"{w}modes[{j}]."
            mname = r.get(md, "name", mw)
            if not isinstance(mname, str) or not mname:
                r.fail(f"{mw}name", "expected a non-empty string")
            md = {**md, **ov.get(mname, {})}
            names.append(mname)
            alphas.append(r.array(md, "alpha", mw, (3,)))
            hs.append(r.array(md, "h", mw, (3,)))
            fs.append(r.number(md, "frequency_hz", mw, positive=True))
            z = r.number(md, "damping_ratio", mw, nonneg=True, default=zeta_default)
            zs.append(zeta_default if damping_ratio is not None else z)
        if len(set(names)) != len(names):
            r.fail(f"{w}modes", f"mode names must be unique, got {names}")
        appendages.append(
            Appendage(
                name=aname,
                mode_names=tuple(names),
                mass=_f(mass),
                r_c=_f(r_c),
                interface=_f(interface),
                inertia=_f(inertia),
                mounting=_f(mounting),
                axis=None if axis is None else _f(axis),
                motor=motor,
                alpha=_f(np.array(alphas).T.reshape(3, len(names))),
                h=_f(np.array(hs).T.reshape(3, len(names))),
                frequency_hz=_f(np.array(fs, dtype=float)),
                damping_ratio=_f(np.array(zs, dtype=float)),
            )
        )
    try:
        return Spacecraft(name=name, bus=bus, appendages=tuple(appendages))
    except ValueError as e:
        raise SpacecraftFileError(f"{source}: {e}") from None


def _variant_overrides(r: _Reader, data, variant, theta_deg, app_names) -> dict:
    if variant is None:
        return {}
    vs = data.get("variants", [])
    if theta_deg is None:
        r.fail("variants", f"variant {variant!r} needs the joint angle theta_deg")
    rows = [v for v in vs if v.get("name") == variant]
    if not rows:
        r.fail("variants", f"no variant named {variant!r}")
    out: dict[str, dict] = {}
    avail = []
    for k, v in enumerate(vs):
        if v.get("name") != variant:
            continue
        angles = r.array(v, "angles_deg", f"variants[{k}].", (len(v.get("angles_deg", [])),))
        avail.extend(angles.tolist())
        if np.any(np.abs(angles - theta_deg) < 1e-9):
            app = r.get(v, "appendage", f"variants[{k}].")
            if app not in app_names:
                r.fail(f"variants[{k}].appendage", f"no appendage named {app!r}")
            md = r.get(v, "modes", f"variants[{k}].")
            if not isinstance(md, Mapping):
                r.fail(f"variants[{k}].modes", "expected a table of modes")
            for mname, vals in md.items():
                out.setdefault(app, {}).setdefault(mname, {}).update(vals)
    if not out:
        r.fail(
            "variants",
            f"variant {variant!r} has no row for theta = {theta_deg:g} deg "
            f"(rows exist for {sorted(set(avail))} deg)",
        )
    return out


def load_spacecraft(path: str | os.PathLike, **kwargs) -> Spacecraft:
    """Read and validate a spacecraft TOML file. Keyword arguments as [`spacecraft_from_dict`][]."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise SpacecraftFileError(f"{path}: no such spacecraft file") from None
    except tomllib.TOMLDecodeError as e:
        raise SpacecraftFileError(f"{path}: not valid TOML: {e}") from None
    return spacecraft_from_dict(data, source=str(path), **kwargs)


def spacecraft_to_dict(sc: Spacecraft) -> dict[str, Any]:
    """The schema dict of a spacecraft (all retained modes, no variants)."""

    def l(x):  # noqa: E743
        return np.asarray(x, dtype=float).tolist()

    apps = []
    for a in sc.appendages:
        d: dict[str, Any] = {
            "name": a.name,
            "mass_kg": float(a.mass),
            "r_c_m": l(a.r_c),
            "interface_m": l(a.interface),
            "inertia_kg_m2": l(a.inertia),
            "mounting": l(a.mounting),
            "joint": "revolute" if a.articulated else "fixed",
        }
        if a.articulated:
            d["axis"] = l(a.axis)
        d["default_modes"] = a.n_modes
        if a.motor is not None:
            d["motor"] = {
                "omega_rad_s": float(a.motor.omega),
                "zeta": float(a.motor.zeta),
                "step_deg": math.degrees(float(a.motor.step)),
                "period_s": float(a.motor.period),
                "inertia_kg_m2": float(a.motor.inertia),
            }
        d["modes"] = [
            {
                "name": m,
                "alpha": l(a.alpha[:, j]),
                "h": l(a.h[:, j]),
                "frequency_hz": float(a.frequency_hz[j]),
                "damping_ratio": float(a.damping_ratio[j]),
            }
            for j, m in enumerate(a.mode_names)
        ]
        apps.append(d)
    return {
        "schema": SCHEMA,
        "name": sc.name,
        "bus": {
            "mass_kg": float(sc.bus.mass),
            "r_c_m": l(sc.bus.r_c),
            "inertia_kg_m2": l(sc.bus.inertia),
        },
        "appendages": apps,
    }


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically (a temporary file in the same folder, renamed)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def save_spacecraft(path: str | os.PathLike, sc: Spacecraft, header: str = "") -> None:
    """Write a spacecraft file (atomically) that [`load_spacecraft`][] reads back exactly."""
    write_text_atomic(path, dumps(spacecraft_to_dict(sc), header=header))
