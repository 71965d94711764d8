"""Figures of attitude records: PSDs and time histories (PNG, matplotlib's Agg renderer).

The figures are built on a bare ``matplotlib.figure.Figure`` with the Agg canvas, so no
pyplot state or global backend is touched, and written atomically (temporary file in the
same folder, then ``os.replace``).
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from identify._errors import UserError
from identify._io import check_output_file
from identify.records import Record

from ._io import write_bytes_atomic

__all__ = [
    "STEP_HZ",
    "AXES",
    "check_image_path",
    "default_nperseg",
    "plot_psd",
    "plot_time",
    "save_figure",
]

STEP_HZ = 1.0 / 1.69
"""Step rate [Hz]: one step every 1.69 s (Tadikonda 1997: 0.5917 Hz)."""
AXES = ("roll", "pitch", "yaw")


def default_nperseg(fs_hz: float, n_samples: int, segment_s: float = 20.48) -> int:
    """Welch segment length for display: ``segment_s`` [s] of samples (0.049 Hz resolution,
    as the loss's default at 100 Hz), at most the record length."""
    return int(max(8, min(round(segment_s * fs_hz), n_samples)))


def _figure(nrows: int):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.0, 2.4 * nrows + 0.6), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, 1, sharex=True)
    return fig, axes


IMAGE_FORMATS = ("png", "pdf", "svg")


def check_image_path(out_png) -> Path:
    """Refuse, before any work, an image path that cannot be written.

    **Raises:** [`identify.UserError`][] naming the path and what was expected.
    """
    return check_output_file(out_png, tuple(f".{f}" for f in IMAGE_FORMATS), "image")


def save_figure(fig, out_png) -> Path:
    """Write a matplotlib figure atomically (PNG, PDF or SVG by the suffix)."""
    out = check_image_path(out_png)
    buf = io.BytesIO()
    fig.savefig(buf, format=out.suffix.lower().lstrip("."), dpi=120)
    try:
        write_bytes_atomic(out, buf.getvalue())
    except OSError as e:
        raise UserError(f"{out}: cannot write the image ({e.strerror or e})") from None
    return out


def _check_records(records) -> list[tuple[str, Record]]:
    out = list(records)
    if not out:
        raise UserError("no records to plot")
    for item in out:
        if not (isinstance(item, tuple) and len(item) == 2 and isinstance(item[1], Record)):
            raise TypeError("records must be a list of (label, Record) pairs")
    return out


def plot_psd(
    records: Sequence[tuple[str, Record]],
    out_png,
    *,
    step_hz: float = STEP_HZ,
    n_harmonics: int = 3,
    band: tuple[float, float] = (0.05, 5.0),
    loss_band: tuple[float, float] | None = (0.3, 3.0),
    nperseg: int | None = None,
) -> Path:
    """PSD of roll, pitch and yaw (3 stacked panels, semilog-y) [microrad^2/Hz].

    The spectra are those the loss sees (drift removed, Welch with a Hann window; see
    :func:`identify.loss.attitude_psd`). The step rate and its harmonics are marked with
    dashed vertical lines and labelled; the loss band is shaded.

    **Arguments:**

    - `records`: ``(label, Record)`` pairs, drawn in order.
    - `out_png`: output image path (format from the suffix, normally ``.png``).
    - `step_hz`: step rate [Hz]; n_harmonics: how many multiples to mark.
    - `band`: frequency range shown [Hz].
    - `loss_band`: band to shade [Hz] (None: none).
    - `nperseg`: Welch segment [samples] (default :func:`default_nperseg`).

    **Returns:** the path written.
    """
    from identify.loss import attitude_psd

    recs = _check_records(records)
    fig, axes = _figure(3)
    for label, rec in recs:
        nps = nperseg or default_nperseg(rec.fs_hz, rec.longest_run)
        f, psd = attitude_psd(rec.attitude_urad, rec.fs_hz, nperseg=nps)
        sel = (f >= band[0]) & (f <= band[1])
        for i, ax in enumerate(axes):
            y = np.maximum(psd[sel, i], np.finfo(float).tiny)
            ax.semilogy(f[sel], y, lw=1.0, label=f"{label} ({rec.sensor})")
    for i, ax in enumerate(axes):
        if loss_band is not None:
            ax.axvspan(*loss_band, color="0.92", zorder=0)
        for k in range(1, n_harmonics + 1):
            fk = k * step_hz
            if band[0] <= fk <= band[1]:
                ax.axvline(fk, ls="--", lw=0.8, color="0.4")
                if i == 0:
                    ax.text(
                        fk,
                        1.0,
                        f" {fk:.4f} Hz" if k == 1 else f" {k}x: {fk:.4f}",
                        transform=ax.get_xaxis_transform(),
                        va="bottom",
                        ha="left",
                        fontsize=8,
                        color="0.3",
                    )
        ax.set_ylabel(f"{AXES[i]} PSD\n[µrad²/Hz]")
        ax.grid(True, which="major", alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("frequency [Hz]")
    axes[-1].set_xlim(*band)
    fig.suptitle(f"Attitude PSD (dashed: step rate {step_hz:.4f} Hz and harmonics)", fontsize=10)
    return save_figure(fig, out_png)


def plot_time(
    records: Sequence[tuple[str, Record]],
    out_png,
    window: tuple[float, float] | None = None,
) -> Path:
    """Time histories of roll, pitch and yaw (3 stacked panels) [microrad] against t [s].

    **Arguments:**

    - `records`: ``(label, Record)`` pairs.
    - `out_png`: output image path.
    - `window`: ``(start_s, end_s)`` to show (see :func:`identify.records.window`).

    **Returns:** the path written.
    """
    from identify.records import window as cut

    recs = _check_records(records)
    fig, axes = _figure(3)
    for label, rec in recs:
        r = cut(rec, *window) if window is not None else rec
        for i, ax in enumerate(axes):
            ax.plot(r.t_s, r.attitude_urad[:, i], lw=0.8, label=f"{label} ({r.sensor})")
    for i, ax in enumerate(axes):
        ax.set_ylabel(f"{AXES[i]} [µrad]")
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("Attitude time histories", fontsize=10)
    return save_figure(fig, out_png)
