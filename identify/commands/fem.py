"""``identify fem FILE --modes N --out FILE [--plot FILE.png]``: component modes by FEM.

Reads a CTS-like finite-element input (``identify/data/cts_like_array.toml``), computes the
fixed-free modes of the array (flexjax.fem), and writes a spacecraft file in the
GOES-8 schema with a bus and two articulated arrays (north and south). Prints the
component modes (names and frequencies), the array's rigid mass and the files written;
with ``--json``, one JSON object instead: component frequencies and names, the rigid
properties, the unconstrained system frequencies, and those with the stored angular
momentum of the input.

The schema, its checks and the analysis are ``flexjax.fem.load_cts_input`` and
``flexjax.fem.analyse_cts``; this module parses the arguments, writes and prints.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

from identify._errors import UserError
from identify.commands._args import in_range


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "fem",
        help="finite-element component modes of a CTS-like array -> spacecraft file",
        description=__doc__.split("\n\n")[1] if __doc__ else None,
    )
    p.add_argument(
        "file", help="finite-element input (TOML), e.g. identify/data/cts_like_array.toml"
    )
    p.add_argument(
        "--modes",
        type=in_range(1, 100, kind=int),
        default=None,
        help="modes to keep per array, 1 to 100 (default: [modal].default_modes)",
    )
    p.add_argument("--out", required=True, help="spacecraft file to write (TOML, GOES-8 schema)")
    p.add_argument("--plot", default=None, help="write a PNG of the mode shapes")
    p.add_argument(
        "--json",
        action="store_true",
        help="print one JSON object on stdout (frequencies, rigid properties, files) "
        "instead of the summary",
    )
    p.set_defaults(func=run)


def plot_modes(result, path: Path) -> None:
    """A PNG of the out-of-plane mode shapes of a ``flexjax.fem.CTSAnalysis``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np


    mesh, modes, params = result.mesh, result.modes, result.params
    phi = np.asarray(modes.phi)
    names = result.summary["component"]["names"]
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
    buf = io.BytesIO()
    fig.savefig(buf, dpi=110, format="png")
    plt.close(fig)
    from identify._io import write_bytes_atomic

    write_bytes_atomic(path, buf.getvalue())


def _write(path: Path, write) -> None:
    try:
        write()
    except OSError as e:
        raise UserError(f"{path}: cannot write: {e.strerror or e}") from None


def run(args) -> int:
    import flexjax as fj
    from flexjax import fem

    path = Path(args.file)
    try:
        inp = fem.load_cts_input(path)
    except fj.SchemaError as e:
        raise UserError(str(e)) from None
    except OSError as e:
        raise UserError(f"{path}: cannot read: {e.strerror or e}") from None
    n_modes = inp.modal["default_modes"] if args.modes is None else args.modes
    if n_modes < 1:
        raise UserError(f"--modes: expected a positive integer, got {n_modes}")
    if args.modes is not None and args.modes > (n_q := inp.max_modes()):
        raise UserError(f"--modes {n_modes}: the mesh has only {n_q} degrees of freedom")
    try:
        result = fem.analyse_cts(inp, args.modes)
    except fj.SchemaError as e:
        raise UserError(str(e)) from None
    header = (
        f"{inp.name} spacecraft: written by `identify fem {path.name} --modes {n_modes}`.\n"
        "Modal data from the finite-element model of Nguyen & Hughes (UTIAS Report 205, 1976)\n"
        f"in {path.name}; see identify/data/README.md. Values marked ILLUSTRATIVE there are not CTS data.\n"
        "Units: mass_kg [kg], r_c_m / interface_m [m], inertia_kg_m2 [kg m^2], alpha [sqrt(kg)],\n"
        "h [sqrt(kg) m], frequency_hz [Hz]. Array frames: x normal to the array, y along the\n"
        "north array, z across; the south array's data are given in the bus-aligned frame."
    )
    from identify._io import dumps_toml, write_text_atomic

    text = dumps_toml(result.craft, header=header)
    out = Path(args.out)
    _write(out, lambda: write_text_atomic(out, text))
    if args.plot:
        _write(Path(args.plot), lambda: plot_modes(result, Path(args.plot)))
    summary = dict(result.summary, out=str(out), plot=args.plot)
    if args.json:
        print(json.dumps(summary, allow_nan=False))
        return 0
    comp = summary["component"]
    print(
        f"{inp.name}: {len(comp['names'])} fixed-free component modes per array, rigid mass "
        f"{comp['mass_kg']:.4g} kg"
    )
    for name, f_hz in zip(comp["names"], comp["frequency_hz"], strict=True):
        print(f"  {name:<4} {f_hz:8.4f} Hz")
    print(f"wrote {out}")
    if args.plot:
        print(f"wrote {args.plot}")
    return 0
