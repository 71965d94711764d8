"""``identify fem FILE --modes N --out FILE [--plot FILE.png]``: component modes by FEM.

Reads a CTS-like finite-element input (``data/cts_like_array.toml``), computes the
fixed-free modes of the array (flexjax.fem), and writes a spacecraft file in the
GOES-8 schema with a bus and two articulated arrays (north and south). Prints a JSON
summary: component frequencies and names, the rigid properties, the unconstrained
system frequencies, and those with the stored angular momentum of the input.
"""

from __future__ import annotations

import json
import os
import tempfile
import tomllib
from pathlib import Path

from identify._errors import UserError

SCHEMA = "flexjax.fem.cts/1"


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "fem",
        help="finite-element component modes of a CTS-like array -> spacecraft file",
        description=__doc__.split("\n\n")[1] if __doc__ else None,
    )
    p.add_argument("file", help="finite-element input (TOML), e.g. data/cts_like_array.toml")
    p.add_argument(
        "--modes",
        type=int,
        default=None,
        help="modes to keep per array (default: [modal].default_modes)",
    )
    p.add_argument("--out", required=True, help="spacecraft file to write (TOML, GOES-8 schema)")
    p.add_argument("--plot", default=None, help="write a PNG of the mode shapes")
    p.set_defaults(func=run)


def _atomic_write(path: Path, write) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


class _Reader:
    def __init__(self, src: str):
        self.src = src

    def fail(self, field: str, msg: str):
        raise UserError(f"{self.src}: {field}: {msg}")

    def table(self, d, key, where=""):
        v = d.get(key)
        if not isinstance(v, dict):
            self.fail(f"{where}{key}", "expected a table")
        return v

    def num(self, d, key, where, positive=False, nonneg=False, default=None):
        if key not in d:
            if default is not None:
                return float(default)
            self.fail(f"{where}{key}", "missing (required)")
        v = d[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.fail(f"{where}{key}", f"expected a number, got {v!r}")
        if positive and not v > 0:
            self.fail(f"{where}{key}", f"expected a positive number, got {v!r}")
        if nonneg and not v >= 0:
            self.fail(f"{where}{key}", f"expected a non-negative number, got {v!r}")
        return float(v)

    def integer(self, d, key, where, lo=1):
        v = d.get(key)
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            self.fail(f"{where}{key}", f"expected an integer >= {lo}, got {v!r}")
        return v

    def vec(self, d, key, where, shape):
        import numpy as np

        v = d.get(key)
        try:
            a = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            a = None
        if a is None or a.shape != shape or not np.all(np.isfinite(a)):
            self.fail(f"{where}{key}", f"expected numbers of shape {shape}, got {v!r}")
        return a


def load_input(path: Path) -> dict:
    """Parse and check the FEM input; returns plain numbers (no JAX)."""
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise UserError(f"{path}: no such file") from None
    except tomllib.TOMLDecodeError as e:
        raise UserError(f"{path}: not valid TOML: {e}") from None
    r = _Reader(str(path))
    if data.get("schema", SCHEMA) != SCHEMA:
        r.fail("schema", f"expected {SCHEMA!r}, got {data.get('schema')!r}")
    a = r.table(data, "array")
    arr = dict(
        length=r.num(a, "length_m", "array.", positive=True),
        width=r.num(a, "width_m", "array.", positive=True),
        sigma=r.num(a, "blanket_density_kg_m2", "array.", positive=True),
        tension=r.num(a, "tension_n", "array.", positive=True),
        boom_EI=r.num(a, "boom_ei_n_m2", "array.", positive=True),
        boom_rho=r.num(a, "boom_density_kg_m", "array.", positive=True),
        tip_mass=r.num(a, "tip_mass_kg", "array.", positive=True),
        tip_depth=r.num(a, "tip_depth_m", "array.", nonneg=True, default=0.0),
        transverse_stress=r.num(a, "transverse_stress_n_m", "array.", nonneg=True, default=0.0),
    )
    m = r.table(data, "mesh")
    across = m.get("across", "chord")
    if across not in ("chord", "twist", "free"):
        r.fail("mesh.across", f"expected 'chord', 'twist' or 'free', got {across!r}")
    if across == "free" and arr["transverse_stress"] <= 0:
        r.fail("array.transverse_stress_n_m", "must be positive with mesh.across = 'free'")
    mesh = dict(
        n_along=r.integer(m, "n_along", "mesh."),
        n_across=r.integer(m, "n_across", "mesh."),
        across=across,
    )
    b = r.table(data, "bus")
    bus = dict(
        mass=r.num(b, "mass_kg", "bus.", positive=True),
        r_c=r.vec(b, "r_c_m", "bus.", (3,)),
        inertia=r.vec(b, "inertia_kg_m2", "bus.", (3, 3)),
        wheel=r.vec(b, "wheel_momentum_n_m_s", "bus.", (3,))
        if "wheel_momentum_n_m_s" in b
        else None,
    )
    arrays = data.get("arrays")
    if not isinstance(arrays, list) or not arrays or not all(isinstance(x, dict) for x in arrays):
        r.fail("arrays", "expected an array of tables [[arrays]]")
    mounts = []
    for k, x in enumerate(arrays):
        w = f"arrays[{k}]."
        name = x.get("name")
        if not isinstance(name, str) or not name:
            r.fail(f"{w}name", "expected a string")
        d = x.get("direction", "+y")
        if d not in ("+y", "-y"):
            r.fail(f"{w}direction", f"expected '+y' or '-y', got {d!r}")
        mounts.append(dict(name=name, interface=r.vec(x, "interface_m", w, (3,)), direction=d))
    md = data.get("modal", {})
    modal = dict(
        default_modes=r.integer(md, "default_modes", "modal.") if "default_modes" in md else 5,
        damping_ratio=r.num(md, "damping_ratio", "modal.", nonneg=True, default=0.005),
    )
    mo = r.table(data, "motor")
    motor = {
        k: r.num(mo, k, "motor.", positive=(k != "step_deg"))
        for k in ("omega_rad_s", "zeta", "step_deg", "period_s")
    }
    return dict(
        name=str(data.get("name", path.stem)),
        array=arr,
        mesh=mesh,
        bus=bus,
        arrays=mounts,
        modal=modal,
        motor=motor,
    )


def analyse(cfg: dict, n_modes: int) -> dict:
    """Run the FEM and system analysis; returns the spacecraft dict and a summary."""
    import jax.numpy as jnp
    import numpy as np

    from flexjax import fem

    a = cfg["array"]
    w, p, d = a["width"], a["tip_mass"], a["tip_depth"]
    J_tip = jnp.diag(jnp.array([p * (w**2 + d**2) / 12, p * w**2 / 12, p * d**2 / 12]))
    params = fem.CTSArray(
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
    mesh = fem.cts_mesh(
        cfg["mesh"]["n_along"], cfg["mesh"]["n_across"], cfg["mesh"]["across"], boom=True
    )
    n_q = mesh.C.shape[1]
    if n_modes > n_q:
        raise UserError(f"--modes {n_modes}: the mesh has only {n_q} degrees of freedom")
    s = fem.cts_structure(params, mesh)
    modes = fem.component_modes(s, fem.cts_constraint(mesh, w), n_modes)
    phi = np.asarray(modes.phi)
    anti = 0.5 * (phi - mesh.mirror @ phi)
    twist = np.einsum("ij,ik,kj->j", anti, np.asarray(s.M), anti)
    names = fem.mode_names(twist)
    mass, r_c, inertia = (np.asarray(x) for x in fem.cts_rigid_properties(params, mesh))
    apps = []
    for mt in cfg["arrays"]:
        C = np.eye(3) if mt["direction"] == "+y" else np.diag([1.0, -1.0, -1.0])
        motor = dict(cfg["motor"])
        motor["inertia_kg_m2"] = float(inertia[1, 1])
        apps.append(
            fem.appendage_record(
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
                default_modes=min(cfg["modal"]["default_modes"], n_modes),
                damping_ratio=cfg["modal"]["damping_ratio"],
                motor=motor,
            )
        )
    bus = cfg["bus"]
    craft = {
        "schema": "flexjax.spacecraft/1",
        "name": cfg["name"],
        "bus": {
            "mass_kg": bus["mass"],
            "r_c_m": bus["r_c"].tolist(),
            "inertia_kg_m2": bus["inertia"].tolist(),
        },
        "appendages": apps,
    }
    system = fem.hybrid_system(
        bus["mass"], bus["r_c"], bus["inertia"], [fem.appendage_from_record(x) for x in apps]
    )
    f_unc, _ = fem.unconstrained_modes(system)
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
        fg = np.asarray(fem.gyroscopic_frequencies(system, jnp.asarray(bus["wheel"])))
        summary["wheel_momentum_n_m_s"] = bus["wheel"].tolist()
        summary["system_with_wheel_hz"] = [float(x) for x in fg[fg > 1e-6]]
    return dict(craft=craft, summary=summary, modes=modes, mesh=mesh, params=params)


def plot_modes(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    mesh, modes, params = result["mesh"], result["modes"], result["params"]
    phi = np.asarray(modes.phi)
    names = result["summary"]["component"]["names"]
    n = phi.shape[1]
    L, w = float(params.length), float(params.width)
    fig, axes = plt.subplots(1, n, figsize=(2.2 * n + 1, 5), squeeze=False, sharey=True)
    for j in range(n):
        ax = axes[0, j]
        u = phi[mesh.blanket, j]
        vmax = np.abs(u).max() or 1.0
        im = ax.imshow(
            u,
            origin="lower",
            extent=[-w / 2, w / 2, 0, L],
            aspect="auto",
            cmap="RdBu_r",
            vmin=-vmax,
            vmax=vmax,
        )
        ax.plot(
            phi[mesh.boom_u, j] / vmax * w / 4,
            mesh.eta * L,
            "k-",
            lw=1.5,
            label="boom u_x (scaled)",
        )
        ax.set_title(f"{names[j]}  {float(modes.frequency_hz[j]):.3f} Hz", fontsize=9)
        ax.set_xlabel("z [m]")
    axes[0, 0].set_ylabel("y [m] (along the array)")
    axes[0, 0].legend(fontsize=7, loc="lower left")
    fig.colorbar(im, ax=axes[0, :].tolist(), label="blanket u_x (mass-normalised)", shrink=0.8)
    fig.suptitle("CTS-like array: fixed-free component modes (out of plane)")
    _atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    plt.close(fig)


def run(args) -> int:
    from flexjax._toml import dumps

    path = Path(args.file)
    cfg = load_input(path)
    n_modes = cfg["modal"]["default_modes"] if args.modes is None else args.modes
    if n_modes < 1:
        raise UserError(f"--modes: expected a positive integer, got {n_modes}")
    result = analyse(cfg, n_modes)
    header = (
        f"{cfg['name']} spacecraft: written by `identify fem {path.name} --modes {n_modes}`.\n"
        "Modal data from the finite-element model of Nguyen & Hughes (UTIAS Report 205, 1976)\n"
        f"in {path.name}; see data/README.md. Values marked ILLUSTRATIVE there are not CTS data.\n"
        "Units: mass_kg [kg], r_c_m / interface_m [m], inertia_kg_m2 [kg m^2], alpha [sqrt(kg)],\n"
        "h [sqrt(kg) m], frequency_hz [Hz]. Array frames: x normal to the array, y along the\n"
        "north array, z across; the south array's data are given in the bus-aligned frame."
    )
    text = dumps(result["craft"], header=header)
    out = Path(args.out)
    _atomic_write(out, lambda tmp: Path(tmp).write_text(text))
    if args.plot:
        plot_modes(result, Path(args.plot))
    summary = dict(result["summary"], out=str(out), plot=args.plot)
    print(json.dumps(summary, indent=2))
    return 0
