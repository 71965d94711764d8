"""Figures of a survey: each coefficient against the array angle.

One figure per coefficient (``alpha_IP1``, ``alpha_T1``, ``h_IP1``, ``h_T1``: a panel per
component x, y, z; ``f_T1_hz``): the per-record estimates with their standard errors
(filled where identifiable, open where not), the finite-element value (Table 2) dashed,
Tadikonda's flight values (Table 5, at -90, 0, 45 and 90 deg) as crosses, and where a joint
fit was made its curve with a band of one standard error.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ..parameters import read_values
from ._joint import JointResult

TABLE5_ANGLES_DEG = (-90.0, 0.0, 45.0, 90.0)


def reference_values() -> tuple[dict[str, float], dict[float, dict[str, float]]]:
    """The finite-element values (Table 2) and Tadikonda's Table 5 values by angle [deg]."""
    from ..spacecraft import load_default_spacecraft, load_model

    nominal = read_values(load_default_spacecraft())
    table5 = {a: read_values(load_model("table5", a)) for a in TABLE5_ANGLES_DEG}
    return nominal, table5


def plot_survey(
    rows: list[dict[str, Any]],
    out_dir: Path,
    joint: JointResult | None = None,
    *,
    params: str | None = None,
) -> list[Path]:
    """Write ``survey_<group>.png`` in `out_dir` for each group of the parameter set of the
    model `params` (``nominal``, ``table5`` or a spacecraft TOML; default GOES-8's five:
    the coefficients and ``f_T1_hz``); returns the paths. `joint` is the
    :class:`identify.survey.JointResult` of :func:`identify.survey.joint_fit`. GOES-8's figures show the Table 2 and
    Table 5 values; another spacecraft's show its file's values."""
    from ..parameters import GOES8
    from ..plots import _figure, save_figure
    from ..spacecraft import parameter_set_for

    pset = GOES8 if params is None else parameter_set_for(params)
    if pset is GOES8:
        nominal, table5 = reference_values()
    else:
        from ..spacecraft import _load

        nominal, table5 = pset.read_values(_load(Path(params))), {}
    ok = [r for r in rows if r.get("status") == "ok"]
    out = []
    for group in pset.groups:
        names = [n for n in pset.names if pset.group_of(n) == group]
        fig, axes = _figure(len(names))
        axes = np.atleast_1d(axes)
        unit = pset.unit(names[0])
        for ax, name in zip(axes, names):
            _panel(ax, name, ok, nominal, table5, joint)
            ax.set_ylabel(f"{name} [{unit}]")
            ax.grid(alpha=0.3)
        axes[-1].set_xlabel("array angle theta [deg]")
        axes[0].set_title(
            f"{group}: survey of {len(ok)} records"
            + (" (joint fit: line and band)" if joint else "")
        )
        axes[0].legend(fontsize=7, loc="best")
        out.append(save_figure(fig, Path(out_dir) / f"survey_{group}.png"))
    return out


def _panel(ax, name, rows, nominal, table5, joint):
    th = np.array([r["theta_deg"] for r in rows], dtype=float)
    val = np.array([_num(r.get(name)) for r in rows])
    se = np.array([_num(r.get(f"{name}_se")) for r in rows])
    ident = np.array([bool(r.get(f"{name}_identifiable")) for r in rows])
    for sel, face, label in (
        (ident, "C0", "fit, identifiable"),
        (~ident, "none", "fit, not identifiable"),
    ):
        if sel.any():
            ax.errorbar(
                th[sel],
                val[sel],
                yerr=np.nan_to_num(se[sel]),
                fmt="o",
                mfc=face,
                mec="C0",
                ecolor="C0",
                ms=4,
                capsize=2,
                label=label + " (+-1 SE)",
            )
    ax.axhline(
        nominal[name],
        color="0.4",
        ls="--",
        lw=1,
        label="finite elements (Table 2)" if table5 else "finite elements (the model's file)",
    )
    angles = sorted(table5)
    # Table 5's -90 deg is 270 deg on a survey whose angles run over [0, 360).
    shown = [a + 360.0 if a < 0 and th.size and th.min() >= 0 else a for a in angles]
    if angles:
        ax.plot(
            shown,
            [table5[a][name] for a in angles],
            "x",
            color="C3",
            ms=7,
            mew=1.5,
            label="Tadikonda Table 5",
        )
    # The axis follows the values, not the error bars: a record that does not determine a
    # coefficient has an error bar far larger than the spread of the others (clipped).
    refs = [nominal[name], *(table5[a][name] for a in angles)]
    pts = np.concatenate([val[np.isfinite(val)], refs])
    lo, hi = float(pts.min()), float(pts.max())
    pad = max(0.25 * (hi - lo), 0.05 * max(abs(lo), abs(hi)), 1e-6)
    ax.set_ylim(lo - pad, hi + pad)
    c = joint.curve(name) if joint is not None else None
    if c is not None:
        t = np.asarray(c.theta_deg)
        v, s = np.asarray(c.value), np.asarray(c.se)
        ax.plot(t, v, color="C2", lw=1.2, label=f"joint fit ({c.kind})")
        ax.fill_between(t, v - s, v + s, color="C2", alpha=0.2, lw=0)


def _num(x) -> float:
    return float(x) if isinstance(x, int | float) and math.isfinite(x) else math.nan
