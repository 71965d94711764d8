"""Figures of a fit: record vs initial and fitted model PSDs, time histories, loss history."""

from __future__ import annotations

import math

from pathlib import Path

import numpy as np

from .plots import plot_psd, plot_time, save_figure
from .records import Record


def _model_record(problem, u, label_sensor: str) -> Record:
    obj = problem.objective
    att = obj.outputs(u)[2]  # the fit's compiled simulation, not a second compilation
    if att is None:
        att, _ = obj.attitude_urad(u)
    att = np.asarray(att)
    if problem.record.sensor == "raw-ads":
        from .loss import prepare_model_output

        att = np.asarray(
            prepare_model_output(
                att, "raw-ads", problem.record.fs_hz, problem.objective.settings.ads
            )
        )
    t = np.arange(att.shape[0]) / problem.record.fs_hz
    return Record(
        t_s=t,
        attitude_urad=att,
        fs_hz=problem.record.fs_hz,
        theta_deg=problem.record.theta_deg,
        sensor=problem.record.sensor,
        meta={"source": label_sensor},
    )


def plot_loss_history(history, out_png) -> Path:
    """``loss.png``: the data misfit over the iterations of `history` (the
    :class:`identify.fit.Iteration` entries of a fit), rejected steps marked."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 3.6))
    ax = fig.add_subplot(1, 1, 1)
    kept = [h for h in history if math.isfinite(h.data_misfit)]
    it = [h.iteration for h in kept]
    y = [h.data_misfit for h in kept]
    ax.semilogy(it, y, "o-", label="data misfit")
    rej = [h.iteration for h in history if not h.accepted]
    if rej:
        ax.semilogy(rej, [np.interp(r, it, y) for r in rej], "x", color="C3", label="rejected step")
    ax.set_xlabel("iteration")
    ax.set_ylabel("data misfit 0.5 |r|^2 [-]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    return save_figure(fig, out_png)


def plot_fit_results(problem, result, out_dir: Path) -> list[Path]:
    """``psd.png``, ``time.png`` and ``loss.png`` of a [`identify.fit.FitResult`][]."""
    import jax.numpy as jnp

    space = problem.space
    u_fit = space.u_of(result.parameters)
    initial = _model_record(problem, jnp.zeros(space.n_free), "initial model")
    fitted = _model_record(problem, u_fit, "fitted model")
    rec = problem.record
    nper = problem.objective.settings.nperseg
    files = [
        plot_psd(
            [
                (f"record {rec.label}", rec),
                ("initial model (nominal)", initial),
                ("fitted model", fitted),
            ],
            out_dir / "psd.png",
            nperseg=nper,
        ),
        plot_time(
            [(f"record {rec.label}", rec), ("fitted model", fitted)],
            out_dir / "time.png",
            window=(0.0, min(10.0, rec.duration_s)),
        ),
        plot_loss_history(result.history, out_dir / "loss.png"),
    ]
    return files
