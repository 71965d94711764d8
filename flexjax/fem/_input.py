"""The finite-element input of a CTS-like spacecraft (schema ``flexjax.fem.cts/1``).

A TOML file (``identify/data/cts_like_array.toml``) with the array's physical data ``[array]``,
the mesh ``[mesh]``, a rigid bus ``[bus]``, the mounting of each array ``[[arrays]]``,
``[modal]`` defaults and the joint ``[motor]``. [`load_cts_input`][] reads and checks
it (every error a [`flexjax.SchemaError`][] naming the file and the field; unknown keys
refused with the nearest valid name); [`analyse_cts`][] computes the fixed-free
component modes of the array, builds the spacecraft in the ``flexjax.spacecraft/1``
schema (two articulated arrays) and the system-level summary.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import jax.numpy as jnp
import numpy as np

from .._schema import SchemaError, SchemaReader, load_toml
from ._cts import CTSArray, cts_constraint, cts_mesh, cts_rigid_properties, cts_structure
from ._export import appendage_from_record, appendage_record, mode_names
from ._modes import component_modes
from ._system import gyroscopic_frequencies, hybrid_system, unconstrained_modes

__all__ = [
    "CTS_SCHEMA",
    "CTSInput",
    "CTSAnalysis",
    "load_cts_input",
    "cts_input_from_dict",
    "analyse_cts",
]

CTS_SCHEMA = "flexjax.fem.cts/1"

_TOP_KEYS = ("schema", "name", "array", "mesh", "bus", "arrays", "modal", "motor")
_ARRAY_KEYS = {  # file key -> CTSInput.array key
    "length_m": "length",
    "width_m": "width",
    "blanket_density_kg_m2": "sigma",
    "tension_n": "tension",
    "boom_ei_n_m2": "boom_EI",
    "boom_density_kg_m": "boom_rho",
    "tip_mass_kg": "tip_mass",
    "tip_depth_m": "tip_depth",
    "transverse_stress_n_m": "transverse_stress",
}
_MESH_KEYS = ("n_along", "n_across", "across")
_BUS_KEYS = ("mass_kg", "r_c_m", "inertia_kg_m2", "wheel_momentum_n_m_s")
_MOUNT_KEYS = ("name", "interface_m", "direction")
_MODAL_KEYS = ("default_modes", "damping_ratio")
_MOTOR_KEYS = ("omega_rad_s", "zeta", "step_deg", "period_s")


@dataclasses.dataclass(frozen=True, eq=False)
class CTSInput:
    """A checked ``flexjax.fem.cts/1`` input: plain Python and NumPy numbers, SI units.

    - `array`: ``length``, ``width``, ``sigma`` (blanket area density), ``tension``,
      ``boom_EI``, ``boom_rho``, ``tip_mass``, ``tip_depth``, ``transverse_stress``.
    - `mesh`: ``n_along``, ``n_across``, ``across`` (``"chord"``, ``"twist"``, ``"free"``).
    - `bus`: ``mass``, ``r_c`` (3,), ``inertia`` (3, 3) about the bus-frame origin,
      ``wheel`` (3,) stored angular momentum or None.
    - `arrays`: per array ``name``, ``interface`` (3,), ``direction`` (``"+y"``/``"-y"``).
    - `modal`: ``default_modes``, ``damping_ratio``.
    - `motor`: ``omega_rad_s``, ``zeta``, ``step_deg``, ``period_s``.

    Change a block with ``dataclasses.replace(inp, mesh={**inp.mesh, "n_along": 10})``.
    """

    source: str
    name: str
    array: Mapping[str, float]
    mesh: Mapping[str, Any]
    bus: Mapping[str, Any]
    arrays: tuple[Mapping[str, Any], ...]
    modal: Mapping[str, Any]
    motor: Mapping[str, float]

    def fe_mesh(self):
        """The ``CTSMesh`` of `mesh` (boom included)."""
        m = self.mesh
        return cts_mesh(m["n_along"], m["n_across"], m["across"], boom=True)

    def max_modes(self) -> int:
        """The constrained mesh's degrees of freedom: the most modes it has."""
        return int(self.fe_mesh().C.shape[1])


@dataclasses.dataclass(frozen=True, eq=False)
class CTSAnalysis:
    """What [`analyse_cts`][] returns.

    - `craft`: the spacecraft dict (``flexjax.spacecraft/1``; write it with
      ``flexjax.dumps_toml``, read it with ``flexjax.spacecraft_from_dict``).
    - `summary`: JSON-ready component frequencies, names and twist fractions, rigid
      properties, the unconstrained system frequencies [Hz] (rigid modes dropped) and,
      with a wheel, those with its stored angular momentum.
    - `modes` (``ComponentModes``), `mesh` (``CTSMesh``), `params` (``CTSArray``): the
      finite-element model, e.g. for plots. `n_modes`: the modes computed.
    """

    craft: dict[str, Any]
    summary: dict[str, Any]
    modes: Any
    mesh: Any
    params: Any
    n_modes: int


def load_cts_input(path: str | os.PathLike) -> CTSInput:
    """Read and check a finite-element input file (TOML, ``flexjax.fem.cts/1``).

    Raises [`flexjax.SchemaError`][] for a missing file, invalid TOML or any field that
    does not follow the schema (including unknown keys).
    """
    path = Path(path)
    data = load_toml(path)
    return cts_input_from_dict(data, source=str(path))


def cts_input_from_dict(data: Mapping[str, Any], *, source: str = "<fem input>") -> CTSInput:
    """Check parsed TOML against ``flexjax.fem.cts/1``; see [`load_cts_input`][]."""
    r = SchemaReader(source)
    if not isinstance(data, Mapping):
        r.fail(None, f"expected a table of the {CTS_SCHEMA} schema, got {type(data).__name__}")
    r.keys(data, "", _TOP_KEYS)
    if data.get("schema", CTS_SCHEMA) != CTS_SCHEMA:
        r.fail("schema", f"expected {CTS_SCHEMA!r}, got {data.get('schema')!r}")
    name = r.string(data, "name", "", default=Path(source).stem)

    a = r.table(data, "array", "", _ARRAY_KEYS)
    arr = {}
    for key, k in _ARRAY_KEYS.items():
        if key in ("tip_depth_m", "transverse_stress_n_m"):  # optional, may be zero
            arr[k] = r.number(a, key, "array.", nonneg=True, default=0.0)
        else:
            arr[k] = r.number(a, key, "array.", positive=True)

    m = r.table(data, "mesh", "", _MESH_KEYS)
    across = r.choice(m, "across", "mesh.", ("chord", "twist", "free"), default="chord")
    if across == "free" and arr["transverse_stress"] <= 0:
        r.fail("array.transverse_stress_n_m", "must be positive with mesh.across = 'free'")
    mesh = dict(
        n_along=r.integer(m, "n_along", "mesh.", lo=1),
        n_across=r.integer(m, "n_across", "mesh.", lo=1),
        across=across,
    )

    b = r.table(data, "bus", "", _BUS_KEYS)
    bus = dict(
        mass=r.number(b, "mass_kg", "bus.", positive=True),
        r_c=r.array(b, "r_c_m", "bus.", (3,)),
        inertia=r.inertia(b, "inertia_kg_m2", "bus."),
        wheel=r.array(b, "wheel_momentum_n_m_s", "bus.", (3,))
        if "wheel_momentum_n_m_s" in b
        else None,
    )

    mounts = []
    for k, x in enumerate(r.tables(data, "arrays", "", _MOUNT_KEYS, nonempty=True)):
        w = f"arrays[{k}]."
        mounts.append(
            dict(
                name=r.string(x, "name", w),
                interface=r.array(x, "interface_m", w, (3,)),
                direction=r.choice(x, "direction", w, ("+y", "-y"), default="+y"),
            )
        )
    names = [x["name"] for x in mounts]
    if len(set(names)) != len(names):
        r.fail("arrays", f"array names must be unique, got {names}")

    md = r.table(data, "modal", "", _MODAL_KEYS, default={})
    modal = dict(
        default_modes=r.integer(md, "default_modes", "modal.", lo=1, default=5),
        damping_ratio=r.number(md, "damping_ratio", "modal.", nonneg=True, default=0.005),
    )

    mo = r.table(
        data,
        "motor",
        "",
        _MOTOR_KEYS,
        refused={
            "inertia_kg_m2": "not read: the motor inertia is the array's inertia about the "
            "joint axis, computed by the analysis"
        },
    )
    motor = {k: r.number(mo, k, "motor.", positive=(k != "step_deg")) for k in _MOTOR_KEYS}
    return CTSInput(
        source=source,
        name=name,
        array=arr,
        mesh=mesh,
        bus=bus,
        arrays=tuple(mounts),
        modal=modal,
        motor=motor,
    )


def analyse_cts(inp: CTSInput, n_modes: int | None = None) -> CTSAnalysis:
    """Component modes of the array, the spacecraft dict and the system-level summary.

    `n_modes`: fixed-free modes to compute per array (default ``modal.default_modes``);
    each array's ``default_modes`` in the spacecraft is the smaller of the two. Raises
    ``ValueError`` if `n_modes` is not positive or exceeds the mesh's degrees of freedom
    (a [`flexjax.SchemaError`][] naming ``modal.default_modes`` when that is the default).
    """
    from_file = n_modes is None
    if from_file:
        n_modes = inp.modal["default_modes"]
    if isinstance(n_modes, bool) or not isinstance(n_modes, int) or n_modes < 1:
        raise ValueError(f"expected a positive integer number of modes, got {n_modes!r}")
    a = inp.array
    w, p, d = a["width"], a["tip_mass"], a["tip_depth"]
    J_tip = jnp.diag(jnp.array([p * (w**2 + d**2) / 12, p * w**2 / 12, p * d**2 / 12]))
    params = CTSArray(
        length=a["length"],
        width=w,
        sigma=a["sigma"],
        tension=a["tension"],
        boom_EI=a["boom_EI"],
        boom_rho=a["boom_rho"],
        tip_mass=p,
        tip_inertia=J_tip,
        transverse_stress=a["transverse_stress"],
    )
    mesh = inp.fe_mesh()
    n_q = mesh.C.shape[1]
    if n_modes > n_q:
        msg = f"{n_modes} modes requested, the mesh has only {n_q} degrees of freedom"
        if from_file:
            raise SchemaError(inp.source, "modal.default_modes", msg)
        raise ValueError(msg)
    s = cts_structure(params, mesh)
    modes = component_modes(s, cts_constraint(mesh, w), n_modes)
    phi = np.asarray(modes.phi)
    anti = 0.5 * (phi - mesh.mirror @ phi)
    twist = np.einsum("ij,ik,kj->j", anti, np.asarray(s.M), anti)
    names = mode_names(twist)
    mass, r_c, inertia = (np.asarray(x) for x in cts_rigid_properties(params, mesh))
    apps = []
    for mt in inp.arrays:
        C = np.eye(3) if mt["direction"] == "+y" else np.diag([1.0, -1.0, -1.0])
        motor = dict(inp.motor)
        motor["inertia_kg_m2"] = float(inertia[1, 1])
        apps.append(
            appendage_record(
                mt["name"],
                modes,
                mass,
                r_c,
                inertia,
                mt["interface"],
                rotation=C,
                names=names,
                joint="revolute",
                axis=[0.0, 1.0, 0.0],
                default_modes=min(inp.modal["default_modes"], n_modes),
                damping_ratio=inp.modal["damping_ratio"],
                motor=motor,
            )
        )
    bus = inp.bus
    craft = {
        "schema": "flexjax.spacecraft/1",
        "name": inp.name,
        "bus": {
            "mass_kg": bus["mass"],
            "r_c_m": bus["r_c"].tolist(),
            "inertia_kg_m2": bus["inertia"].tolist(),
        },
        "appendages": apps,
    }
    system = hybrid_system(
        bus["mass"], bus["r_c"], bus["inertia"], [appendage_from_record(x) for x in apps]
    )
    f_unc, _ = unconstrained_modes(system)
    summary = {
        "component": {
            "frequency_hz": [float(x) for x in modes.frequency_hz],
            "names": names,
            "twist_fraction": [float(x) for x in twist],
            "mass_kg": float(mass),
            "r_c_m": r_c.tolist(),
            "inertia_kg_m2": inertia.tolist(),
        },
        "system_unconstrained_hz": [float(x) for x in np.asarray(f_unc)[6:]],
    }
    if bus["wheel"] is not None:
        fg = np.asarray(gyroscopic_frequencies(system, jnp.asarray(bus["wheel"])))
        summary["wheel_momentum_n_m_s"] = bus["wheel"].tolist()
        summary["system_with_wheel_hz"] = [float(x) for x in fg[fg > 1e-6]]
    return CTSAnalysis(
        craft=craft, summary=summary, modes=modes, mesh=mesh, params=params, n_modes=n_modes
    )
