"""Choosing the spacecraft model from CLI arguments: ``--params nominal|table5|FILE``."""

from __future__ import annotations

import argparse
from pathlib import Path

import flexjax as fj

from ._errors import UserError
from ._runtime import repo_data_dir


def default_spacecraft_file() -> Path:
    return repo_data_dir() / "goes8.toml"


def add_model_arguments(p: argparse.ArgumentParser) -> None:
    """``--params``, ``--array-modes``, ``--sail-modes``, ``--modes``, ``--damping``."""
    p.add_argument(
        "--params",
        default="nominal",
        metavar="nominal|table5|FILE",
        help="spacecraft data: 'nominal' (Tables 1-3 of Tadikonda 1997), 'table5' (the on-orbit "
        "values of Table 5 for the array angle given), or a spacecraft TOML file "
        "(schema of data/goes8.toml)",
    )
    p.add_argument("--array-modes", type=int, metavar="N", help="array modes kept (1-5; default 5)")
    p.add_argument("--sail-modes", type=int, metavar="N", help="sail modes kept (0-5; default 2)")
    p.add_argument(
        "--modes",
        metavar="NAME=N,...",
        help="modes kept per appendage, by name (for spacecraft files with other appendages)",
    )
    p.add_argument(
        "--damping",
        type=float,
        metavar="ZETA",
        help="modal damping ratio of every mode (default 0.005)",
    )


def _mode_counts(args) -> dict[str, int]:
    counts: dict[str, int] = {}
    if getattr(args, "modes", None):
        for item in args.modes.split(","):
            name, _, n = item.partition("=")
            try:
                counts[name.strip()] = int(n)
            except ValueError:
                raise UserError(
                    f"--modes {args.modes!r}: expected NAME=N,... e.g. array=5,sail=2"
                ) from None
    for flag, name, lo, hi in (("array_modes", "array", 1, 5), ("sail_modes", "sail", 0, 5)):
        n = getattr(args, flag, None)
        if n is not None:
            if not lo <= n <= hi:
                raise UserError(f"--{flag.replace('_', '-')} {n}: expected {lo} to {hi}")
            counts[name] = n
    return counts


def load_model(args, theta_deg: float) -> fj.Spacecraft:
    """The spacecraft selected by ``--params`` and the mode options, validated."""
    params = args.params
    counts = _mode_counts(args)
    kwargs = dict(modes=counts, damping_ratio=getattr(args, "damping", None))
    try:
        if params in ("nominal", "table5"):
            path = default_spacecraft_file()
            variant = "table5" if params == "table5" else None
            return fj.load_spacecraft(path, variant=variant, theta_deg=theta_deg, **kwargs)
        return fj.load_spacecraft(Path(params), **kwargs)
    except fj.SpacecraftFileError as e:
        raise UserError(str(e)) from None


def check_physical(sc: fj.Spacecraft, theta_rad) -> None:
    """The mass matrix must be positive definite at the start angle."""
    import jax.numpy as jnp
    import numpy as np

    M = np.asarray(fj.mass_matrix(sc, jnp.atleast_1d(jnp.asarray(theta_rad, dtype=float))))
    ev = np.linalg.eigvalsh(M)
    if ev.min() <= 0:
        raise UserError(
            f"spacecraft {sc.name!r}: the mass matrix is not positive definite (smallest "
            f"eigenvalue {ev.min():.3g}); the modal momentum coefficients are too large for "
            "the body masses and inertias"
        )
