"""Spacecraft files: TOML in the ``flexjax.spacecraft/1`` schema (see ``identify/data/goes8.toml``).

Loading validates everything before an array is built ([`SchemaReader`][]): every error
names the file and the field (``appendages[0].modes[3].h``) and says what was expected,
and a key the schema does not know is refused with the nearest valid name.
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import jax.numpy as jnp
import numpy as np

from ._schema import SchemaError, SchemaReader, load_toml
from ._spacecraft import Appendage, Bus, Motor, Spacecraft
from ._toml import dumps

SCHEMA = "flexjax.spacecraft/1"


class SpacecraftFileError(SchemaError):
    """A spacecraft file (or dict) that does not follow the schema (a [`SchemaError`][])."""


# The keys of every table of the schema (plus METADATA_KEYS, accepted everywhere).
_TOP_KEYS = ("schema", "name", "bus", "appendages", "variants", "identify")
_BUS_KEYS = ("mass_kg", "r_c_m", "inertia_kg_m2")
_APPENDAGE_KEYS = (
    "name",
    "mass_kg",
    "r_c_m",
    "interface_m",
    "inertia_kg_m2",
    "mounting",
    "joint",
    "axis",
    "motor",
    "default_modes",
    "damping_ratio",
    "modes",
)
# Physical ranges of the fields (beyond them a file describes no spacecraft, and the
# simulation's work grows without bound: steps per motor step, per mode period).
MAX_OMEGA_RAD_S = 1e4
"""The motor's joint bandwidth [rad/s] (``omega_rad_s``) at most."""
MAX_MOTOR_ZETA = 100.0
"""The motor's damping ratio (``zeta``) at most."""
MAX_STEP_DEG = 90.0
"""A motor step [deg] (``step_deg``) of at most a quarter turn either way."""
MIN_PERIOD_S, MAX_PERIOD_S = 1e-3, 1e7
"""The motor's step period [s] (``period_s``): at most 1000 steps a second."""
MAX_MODE_HZ = 1e4
"""A mode's frequency [Hz] at most."""

_MOTOR_KEYS = ("omega_rad_s", "zeta", "step_deg", "period_s", "inertia_kg_m2")
_MODE_DATA_KEYS = ("alpha", "h", "frequency_hz", "damping_ratio")
_MODE_KEYS = ("name", *_MODE_DATA_KEYS)
_VARIANT_KEYS = ("name", "angles_deg", "appendage", "modes")
_IDENTIFY_KEYS = ("appendage", "modes", "frequencies")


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
    r = SchemaReader(source, SpacecraftFileError)
    if not isinstance(data, Mapping):
        r.fail(None, f"expected a table of the {SCHEMA} schema, got {type(data).__name__}")
    data = dict(data)
    r.keys(data, "", _TOP_KEYS)
    schema = data.get("schema", SCHEMA)
    if schema != SCHEMA:
        r.fail("schema", f"expected {SCHEMA!r}, got {schema!r}")
    name = r.string(data, "name", "", default=Path(source).stem)
    bus_t = r.table(data, "bus", "", _BUS_KEYS)
    bus = Bus(
        mass=_f(r.number(bus_t, "mass_kg", "bus.", positive=True)),
        r_c=_f(r.array(bus_t, "r_c_m", "bus.", (3,))),
        inertia=_f(r.inertia(bus_t, "inertia_kg_m2", "bus.")),
    )
    apps_t = r.tables(data, "appendages", "", _APPENDAGE_KEYS)
    # Every [[appendages.modes]] table's keys (also of the modes not kept) and names.
    mode_names_t = {}
    for i, a in enumerate(apps_t):
        w = f"appendages[{i}]."
        modes_t = r.tables(a, "modes", w, _MODE_KEYS, default=[])
        mode_names_t[r.string(a, "name", w)] = [
            r.string(md, "name", f"{w}modes[{j}].") for j, md in enumerate(modes_t)
        ]
    modes = dict(modes or {})
    overrides = _variant_overrides(r, data, variant, theta_deg, mode_names_t)
    known = [a.get("name") for a in apps_t]
    for k in modes:
        if k not in known:
            r.unknown("appendages", k, known, what=f"no appendage named {k!r}")
    appendages = []
    for i, a in enumerate(apps_t):
        w = f"appendages[{i}]."
        aname = r.string(a, "name", w)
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
        joint = r.choice(a, "joint", w, ("fixed", "revolute"), default="fixed")
        axis = motor = None
        if joint == "revolute":
            axis = r.array(a, "axis", w, (3,))
            n = np.linalg.norm(axis)
            if not abs(n - 1) < 1e-9:
                r.fail(f"{w}axis", f"expected a unit vector, got norm {n}")
            m = r.table(a, "motor", w, _MOTOR_KEYS)
            mw = f"{w}motor."
            default_inertia = float(axis @ inertia @ axis)
            motor = Motor(
                omega=_f(r.number(m, "omega_rad_s", mw, positive=True, at_most=MAX_OMEGA_RAD_S)),
                zeta=_f(r.number(m, "zeta", mw, nonneg=True, at_most=MAX_MOTOR_ZETA)),
                step=_f(
                    math.radians(
                        r.number(m, "step_deg", mw, at_least=-MAX_STEP_DEG, at_most=MAX_STEP_DEG)
                    )
                ),
                period=r.number(m, "period_s", mw, at_least=MIN_PERIOD_S, at_most=MAX_PERIOD_S),
                inertia=_f(
                    r.number(m, "inertia_kg_m2", mw, positive=True, default=default_inertia)
                ),
            )
        else:
            for k in ("axis", "motor"):
                if k in a:
                    r.fail(f"{w}{k}", "only read with joint = 'revolute' (this joint is 'fixed')")
        zeta_default = r.number(a, "damping_ratio", w, nonneg=True, below=1.0, default=0.005)
        if damping_ratio is not None:
            zeta_default = float(damping_ratio)
        modes_t = a.get("modes", [])
        n_keep = r.integer(a, "default_modes", w, lo=0, default=len(modes_t))
        n_keep = modes.get(aname, n_keep)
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
            mname = r.string(md, "name", mw)
            md = {**md, **ov.get(mname, {})}
            names.append(mname)
            alphas.append(r.array(md, "alpha", mw, (3,)))
            hs.append(r.array(md, "h", mw, (3,)))
            fs.append(r.number(md, "frequency_hz", mw, positive=True, at_most=MAX_MODE_HZ))
            z = r.number(md, "damping_ratio", mw, nonneg=True, below=1.0, default=zeta_default)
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
    identify = _identify_tables(r, data, mode_names_t)
    try:
        return Spacecraft(name=name, bus=bus, appendages=tuple(appendages), identify=identify)
    except ValueError as e:
        raise SpacecraftFileError(source, None, str(e)) from None


def _identify_tables(r: SchemaReader, data, mode_names: Mapping[str, list[str]]) -> tuple:
    """The ``[identify]`` table (or ``[[identify]]`` tables) as ``((appendage, modes,
    frequencies), ...)``: names checked against the file's appendages and modes, no mode
    twice in a list, no appendage twice."""
    if "identify" not in data:
        return ()
    v = data["identify"]
    if isinstance(v, Mapping):
        r.keys(v, "identify.", _IDENTIFY_KEYS)
        rows = [v]
    else:
        rows = r.tables(data, "identify", "", _IDENTIFY_KEYS, nonempty=True)
    out, seen = [], set()
    for i, t in enumerate(rows):
        w = "identify." if isinstance(v, Mapping) else f"identify[{i}]."
        app = r.string(t, "appendage", w)
        if app not in mode_names:
            r.unknown(f"{w}appendage", app, mode_names, what=f"no appendage named {app!r}")
        if app in seen:
            r.fail(f"{w}appendage", f"appendage {app!r} has more than one [identify] table")
        seen.add(app)
        lists = []
        for key in ("modes", "frequencies"):
            names = r.get(t, key, w, default=[])
            if not isinstance(names, list | tuple) or not all(isinstance(n, str) for n in names):
                r.fail(f"{w}{key}", 'expected a list of mode names, e.g. ["T1", "OP1"]')
            for n in names:
                if n not in mode_names[app]:
                    r.unknown(
                        f"{w}{key}", n, mode_names[app], f"appendage {app!r} has no mode {n!r}"
                    )
            if len(set(names)) != len(names):
                r.fail(f"{w}{key}", f"a mode named more than once: {list(names)}")
            lists.append(tuple(names))
        if not (lists[0] or lists[1]):
            r.fail(w.rstrip("."), "expected at least one mode in 'modes' or 'frequencies'")
        out.append((app, *lists))
    return tuple(out)


def _variant_overrides(
    r: SchemaReader, data, variant, theta_deg, mode_names: Mapping[str, list[str]]
) -> dict:
    """The mode data replaced by `variant` at `theta_deg`: {appendage: {mode: {key: value}}}.

    Every ``[[variants]]`` row is checked (keys, appendage and mode names), whichever
    variant is selected; the values are checked where they are used.
    """
    vs = r.tables(data, "variants", "", _VARIANT_KEYS, default=[])
    for k, v in enumerate(vs):
        w = f"variants[{k}]."
        r.string(v, "name", w)
        app = r.string(v, "appendage", w)
        if app not in mode_names:
            r.unknown(f"{w}appendage", app, mode_names, what=f"no appendage named {app!r}")
        md = r.table(v, "modes", w)
        for mname, vals in md.items():
            mw = f"{w}modes.{mname}"
            if mname not in mode_names[app]:
                r.unknown(mw, mname, mode_names[app], f"appendage {app!r} has no mode {mname!r}")
            if not isinstance(vals, Mapping):
                r.fail(mw, "expected a table of mode data, e.g. { h = [...] }")
            r.keys(vals, f"{mw}.", _MODE_DATA_KEYS)
    if variant is None:
        return {}
    if theta_deg is None:
        r.fail("variants", f"variant {variant!r} needs the joint angle theta_deg")
    rows = [v for v in vs if v.get("name") == variant]
    if not rows:
        r.unknown("variants", variant, {v["name"] for v in vs}, f"no variant named {variant!r}")
    out: dict[str, dict] = {}
    avail = []
    for k, v in enumerate(vs):
        if v.get("name") != variant:
            continue
        angles = r.array(v, "angles_deg", f"variants[{k}].", (len(v.get("angles_deg", [])),))
        avail.extend(angles.tolist())
        if np.any(np.abs(angles - theta_deg) < 1e-9):
            for mname, vals in v["modes"].items():
                vals = {key: x for key, x in vals.items() if key in _MODE_DATA_KEYS}
                out.setdefault(v["appendage"], {}).setdefault(mname, {}).update(vals)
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
    data = load_toml(path, SpacecraftFileError, what="spacecraft file")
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
    out = {
        "schema": SCHEMA,
        "name": sc.name,
        "bus": {
            "mass_kg": float(sc.bus.mass),
            "r_c_m": l(sc.bus.r_c),
            "inertia_kg_m2": l(sc.bus.inertia),
        },
        "appendages": apps,
    }
    if sc.identify:
        out["identify"] = [
            {"appendage": app, "modes": list(m), "frequencies": list(f)}
            for app, m, f in sc.identify
        ]
    return out


def _umask() -> int:
    try:  # Linux: read it without changing it (os.umask sets it, for all threads)
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> None:
    """Write `data` to `path` atomically; see [`write_text_atomic`][]."""
    path = Path(path)
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        with open(fd, "wb") as f:
            os.fchmod(f.fileno(), 0o644 & ~_umask())
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        tmp = None
    except OSError as e:
        if e.errno is None:
            raise OSError(f"{path}: {e}") from e
        raise OSError(e.errno, e.strerror, str(path)) from e
    finally:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass
    try:  # make the rename itself durable
        dfd = os.open(path.parent, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(dfd)
    except OSError:
        pass
    finally:
        os.close(dfd)


def write_text_atomic(path: str | os.PathLike, text: str, encoding: str = "utf-8") -> None:
    """Write `text` to `path` atomically: readers see the old file or the new one, never part.

    The text goes to a temporary file in the same folder (created if missing), which is
    flushed to disk (``fsync``), given mode 0o644 less the umask, and renamed over
    `path` (``os.replace``); on any failure the temporary file is removed and `path` is
    left as it was. Errors are ``OSError`` (its errno's subclass, e.g.
    ``PermissionError``) naming `path`.
    """
    write_bytes_atomic(path, text.encode(encoding))


def save_spacecraft(path: str | os.PathLike, sc: Spacecraft, header: str = "") -> None:
    """Write a spacecraft file (atomically) that [`load_spacecraft`][] reads back exactly."""
    write_text_atomic(path, dumps(spacecraft_to_dict(sc), header=header))
