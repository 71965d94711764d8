"""Bode plot of the transfer functions from the commanded array angle to roll, pitch and
yaw (``flexjax.frequency_response``), with the step harmonics and the system modes marked.

Built on a bare ``matplotlib.figure.Figure`` with the Agg canvas (no pyplot state) and
written atomically (temporary file in the same folder, then ``os.replace``), as
:mod:`identify.plots`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from identify.plots import AXES, STEP_HZ, save_figure

__all__ = ["bode_frequencies", "plot_bode"]

COLOURS = ("tab:blue", "tab:orange", "tab:green")


def bode_frequencies(
    f_range: tuple[float, float] = (0.05, 10.0), n: int = 3000, extra: Sequence[float] = ()
) -> np.ndarray:
    """A log-spaced grid over ``f_range`` [Hz] with the ``extra`` frequencies (modes,
    harmonics) inserted, so that the 0.5 %-damped resonances (half-power width 0.01 f)
    show their peaks."""
    lo, hi = f_range
    f = np.geomspace(lo, hi, n)
    ex = np.asarray([x for x in extra if lo <= x <= hi], dtype=float)
    return np.unique(np.concatenate([f, ex]))


def plot_bode(
    f_hz,
    H,
    out_png,
    *,
    step_hz: float = STEP_HZ,
    modes: Sequence[tuple[float, str]] = (),
    title: str = "",
    f_range: tuple[float, float] | None = None,
):
    """Magnitude (log-log) and phase (semilog-x) of ``H`` (nf, 3) for roll, pitch, yaw.

    **Arguments:**

    - `f_hz`: (nf,) frequencies [Hz], ascending.
    - `H`: (nf, 3) complex transfer functions, attitude / commanded joint angle [rad/rad].
    - `out_png`: output image path.
    - `step_hz`: step rate [Hz]; its multiples in range are marked (dashed, labelled
      ``k x``) and the magnitudes there are dotted on the curves.
    - `modes`: ``(frequency [Hz], label)`` of the system modes, marked (dotted) and labelled.
    - `title`: figure title (a second line explains the staircase relation).
    - `f_range`: x-axis range [Hz] (default: that of ``f_hz``).

    **Returns:** the path written.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    f = np.asarray(f_hz, dtype=float)
    H = np.asarray(H)
    if H.shape != (f.size, 3):
        raise ValueError(f"H must be (nf, 3) = ({f.size}, 3), got {H.shape}")
    lo, hi = f_range or (float(f[0]), float(f[-1]))
    fig = Figure(figsize=(9.0, 7.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax_m, ax_p = fig.subplots(2, 1, sharex=True, height_ratios=(3, 2))
    mag = np.abs(H)
    for i, name in enumerate(AXES):
        ax_m.loglog(f, np.maximum(mag[:, i], 1e-300), lw=1.0, color=COLOURS[i], label=name)
        ph = np.degrees(np.unwrap(np.angle(H[:, i])))
        ph -= 360.0 * np.round(ph[0] / 360.0)  # start within [-180, 180]
        ax_p.semilogx(f, ph, lw=0.8, color=COLOURS[i])
    harmonics = [k * step_hz for k in range(1, int(hi / step_hz) + 1) if lo <= k * step_hz <= hi]
    for k, fk in enumerate(harmonics, 1):
        for ax in (ax_m, ax_p):
            ax.axvline(fk, ls="--", lw=0.6, color="0.55", zorder=0)
        if k <= 3 or k % 5 == 0:
            ax_p.text(
                fk,
                1.0,
                f"{k}x" if k > 1 else f"{fk:.4f} Hz",
                transform=ax_p.get_xaxis_transform(),
                ha="center",
                va="bottom",
                fontsize=7,
                color="0.35",
            )
    if harmonics:
        fh = np.asarray(harmonics)
        for i in range(3):
            mh = np.interp(np.log(fh), np.log(f), np.log(np.maximum(mag[:, i], 1e-300)))
            ax_m.plot(fh, np.exp(mh), "o", ms=3, color=COLOURS[i], zorder=3)
    for fm, label in modes:
        if lo <= fm <= hi:
            ax_m.axvline(fm, ls=":", lw=0.9, color="tab:red", zorder=0)
            ax_m.text(
                fm,
                0.99,
                f" {label} {fm:.3f}",
                transform=ax_m.get_xaxis_transform(),
                rotation=90,
                ha="right",
                va="top",
                fontsize=7,
                color="tab:red",
            )
    ax_m.set_ylabel("|H| [rad/rad]")
    ax_m.grid(True, which="both", alpha=0.25)
    ax_m.legend(fontsize=8, loc="lower left")
    ax_p.set_ylabel("phase [deg] (unwrapped)")
    from matplotlib.ticker import MultipleLocator

    span = np.ptp(ax_p.get_ylim())
    ax_p.yaxis.set_major_locator(MultipleLocator(90 if span <= 600 else 180))
    ax_p.grid(True, which="both", alpha=0.25)
    ax_p.set_xlabel("frequency [Hz]")
    ax_p.set_xlim(lo, hi)
    sub = (
        "attitude / commanded joint angle; dashed: step harmonics k / T (dots: |H| there), "
        "dotted: system modes.\nA step delta every T is a staircase: harmonic k has "
        "amplitude |H(k/T)| delta / (pi k) on top of the ramp H(0) delta t / T"
    )
    fig.suptitle(f"{title}\n{sub}" if title else sub, fontsize=9)
    return save_figure(fig, out_png)


def write_bode(sc, theta_deg: float, out_png, params: str = ""):
    """The Bode plot of ``--bode``: ``flexjax.frequency_response`` on a log grid with the
    system modes (joint on its motor) and the step harmonics inserted."""
    import math

    import flexjax as fj

    theta = np.asarray([math.radians(theta_deg)] * sc.n_joints, dtype=float)
    modes = fj.system_modes(sc, theta, locked=False)
    fm = [float(x) for x in np.asarray(modes.frequencies_hz)]
    period = float(sc.articulated[0].motor.period)
    step_hz = 1.0 / period
    f = bode_frequencies((0.05, 10.0), extra=fm + [k * step_hz for k in range(1, 17)])
    H = np.asarray(fj.frequency_response(sc, theta, f))
    title = f"{sc.name}: theta = {theta_deg:g} deg{', ' + params if params else ''}"
    return plot_bode(
        f,
        H,
        out_png,
        step_hz=step_hz,
        modes=list(zip(fm, modes.dominant, strict=True)),
        title=title,
        f_range=(0.05, 10.0),
    )
