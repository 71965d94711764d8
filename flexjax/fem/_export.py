"""Component data in the GOES-8 spacecraft schema (``flexjax.spacecraft/1``), as dicts.

The appendage table holds mass_kg, r_c_m (centre of mass from the interface point),
interface_m, inertia_kg_m2 (about the interface point), joint, axis, and
[[appendages.modes]] with alpha, h, frequency_hz, all in the appendage frame. An
appendage mounted the other way round (the south array along -y) is written with its
data rotated into the bus-aligned frame: vectors v -> C v, inertia I -> C I C^T, so its
frame at joint angle 0 is the bus frame as in identify/data/goes8.toml.
"""

from __future__ import annotations

import numpy as np

from ._system import ComponentAppendage

__all__ = ["mode_names", "appendage_record", "appendage_from_record"]


def mode_names(twist_fraction) -> list[str]:
    """Names OP1, OP2, ... (out-of-plane bending) and T1, T2, ... (twisting > 50 %)."""
    names, n_op, n_t = [], 0, 0
    for tf in np.asarray(twist_fraction):
        if tf > 0.5:
            n_t += 1
            names.append(f"T{n_t}")
        else:
            n_op += 1
            names.append(f"OP{n_op}")
    return names


def appendage_record(
    name, modes, mass, r_c, inertia, interface, rotation=None, names=None, **extra
):
    """A ``[[appendages]]`` dict from component modes and rigid properties.

    modes: `ComponentModes` (alpha, h, frequency_hz); mass [kg]; r_c (3,) [m] and
    inertia (3, 3) [kg m^2] about the interface, component frame; interface (3,) [m],
    bus frame; rotation: (3, 3) applied to all component-frame data (default identity);
    names: mode names; extra: further keys (joint, axis, motor, damping_ratio, ...).
    """
    C = np.eye(3) if rotation is None else np.asarray(rotation, float)
    alpha = np.asarray(modes.alpha) @ C.T
    h = np.asarray(modes.h) @ C.T
    f = np.asarray(modes.frequency_hz)
    names = names or [f"M{j + 1}" for j in range(len(f))]
    rec = {
        "name": name,
        "mass_kg": float(mass),
        "r_c_m": [float(x) for x in C @ np.asarray(r_c, float)],
        "interface_m": [float(x) for x in np.asarray(interface, float)],
        "inertia_kg_m2": (C @ np.asarray(inertia, float) @ C.T).tolist(),
    }
    rec.update(extra)
    rec["modes"] = [
        {
            "name": names[j],
            "alpha": alpha[j].tolist(),
            "h": h[j].tolist(),
            "frequency_hz": float(f[j]),
        }
        for j in range(len(f))
    ]
    return rec


def appendage_from_record(rec, rotation=None) -> ComponentAppendage:
    """A `ComponentAppendage` (for the system-level analysis) from a ``[[appendages]]`` dict."""
    C = np.eye(3) if rotation is None else np.asarray(rotation, float)
    modes = rec.get("modes", [])
    f = np.array([m["frequency_hz"] for m in modes], float)
    return ComponentAppendage(
        mass=np.asarray(rec["mass_kg"], float),
        r_c=np.asarray(rec["r_c_m"], float),
        inertia=np.asarray(rec["inertia_kg_m2"], float),
        interface=np.asarray(rec["interface_m"], float),
        rotation=C,
        alpha=np.array([m["alpha"] for m in modes], float).reshape(-1, 3),
        h=np.array([m["h"] for m in modes], float).reshape(-1, 3),
        omega2=(2 * np.pi * f) ** 2,
    )
