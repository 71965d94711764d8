"""The fit objective: spectral residuals of a model against a record, plus a prior.

Stacked residual (what Levenberg-Marquardt minimises as ``0.5 |r|^2``):

    r(u) = [ r_data(u) / noise_scale ;  (u - u0) / prior_width ]

``r_data`` are the residuals of the line-spectrum loss (:func:`identify.lines.line_residuals`:
the lines at the step harmonics, already in units of their noise, ``noise_scale = 1``) or
of the Welch loss (:func:`identify.loss.residuals`: log-PSD and coherency differences over
the band, ``noise_scale`` their noise level estimated from the record before the fit,
:func:`record_noise_scale`). Either way the data term counts as a chi-square and the
prior (Gaussian, centred on the start, i.e. the finite-element values) only decides the
directions the record does not determine. The *data misfit* reported everywhere is
``0.5 |r_data|^2`` (the loss of the records issue), without the prior.
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import flexjax as fj
from flexjax.spectra import remove_polynomial, welch

from .lines import (
    LineSettings,
    RecordLines,
    linear_lines,
    lines_residuals_from_amplitudes,
    model_lines,
    step_rate_of,
)
from .loss import (
    LossSettings,
    RecordSpectra,
    precompute,
    prepare_model_output,
    residuals,
    spectra_residuals,
    split_runs,
    welch_runs,
)
from .parameters import ParameterSpace

MODELS = ("nonlinear", "linear", "frozen")
"""``nonlinear``: the stiff simulation; ``linear``: the exact linear fast path, following
the array's turn; ``frozen``: the linear model held at the record's mean array angle,
whose lines come straight from its transfer function (the global stage's model; for
studies of the fit itself, microseconds a model)."""


class Objective(eqx.Module):
    """Residuals of the model ``space.spacecraft(u)`` against ``spectra``."""

    space: ParameterSpace
    spectra: RecordSpectra
    theta0: jnp.ndarray
    """Array angle [rad] (shape (1,))."""
    prior_width: jnp.ndarray
    """(n_free,) prior standard deviations in ``u`` units."""
    u_prior: jnp.ndarray
    """(n_free,) prior centre (the finite-element values) in ``u`` units."""
    noise_scale: jnp.ndarray
    """Noise level of one data residual (record estimate) [-]."""
    settings: LossSettings
    duration_s: float = eqx.field(static=True)
    """Simulated duration [s]."""
    fs_hz: float = eqx.field(static=True)
    model: str = eqx.field(static=True, default="nonlinear")
    config: fj.SolverConfig = eqx.field(static=True, default_factory=fj.SolverConfig)
    nonlinear_window_s: float | None = eqx.field(static=True, default=None)
    """Integrate the nonlinear model over this window [s] only and extend it over a longer
    ``duration_s`` (:func:`flexjax.extended_response`); ``None``: the whole duration."""
    lines: RecordLines | None = None
    """The record's lines at the step harmonics (:mod:`identify.lines`): the data of the
    line-spectrum loss, and of the global search whichever loss is fitted."""
    line_settings: LineSettings = eqx.field(default_factory=LineSettings)
    loss: str = eqx.field(static=True, default="welch")
    """``lines`` (residuals of :func:`identify.lines.line_residuals`) or ``welch``
    (:func:`identify.loss.residuals` against ``spectra``)."""

    def attitude_urad(self, u, *, forward_mode: bool = False):
        """Model attitude [microrad] (n, 3) and whether the model was valid and solved."""
        sc = self.space.spacecraft(u)
        valid = mass_matrix_ok(sc, self.theta0)
        if self.model in ("linear", "frozen"):
            frozen = self.model == "frozen"
            att = fj.linear_steady_response(
                sc,
                self.theta_mean if frozen else self.theta0,
                duration_s=self.duration_s,
                fs_hz=self.fs_hz,
                track_angle=not frozen,
            ).attitude_urad
            ok = valid
        else:
            # Forward mode: the solver's forward adjoint (the stage sensitivities for
            # kvaerno5chord). Reverse mode: the replaying adjoint for kvaerno5chord,
            # diffrax's checkpointed one for the others.
            adjoint = fj.default_adjoint(self.config)
            if forward_mode and not isinstance(adjoint, diffrax.ForwardMode):
                adjoint = diffrax.ForwardMode()
            elif not forward_mode and isinstance(adjoint, diffrax.ForwardMode):
                adjoint = fj.ReplayAdjoint()
            kw = dict(fs_hz=self.fs_hz, config=self.config, adjoint=adjoint, throw=False)
            if self.extended:
                sim = fj.extended_response(
                    sc,
                    self.theta0,
                    duration_s=self.duration_s,
                    window_s=self.nonlinear_window_s,
                    **kw,
                )
            else:
                sim = fj.simulate(sc, self.theta0, duration_s=self.duration_s, **kw)
            att = sim.attitude_urad
            ok = valid & sim.ok
        ok = ok & jnp.all(jnp.isfinite(att))
        return jnp.where(ok, att, 0.0), ok

    @property
    def extended(self) -> bool:
        """Whether the nonlinear model is integrated over a window and extended."""
        w = self.nonlinear_window_s
        return self.model == "nonlinear" and w is not None and self.duration_s > w

    @property
    def theta_mean(self) -> jnp.ndarray:
        """The commanded array angle at the middle of the simulated record [rad], (1,)."""
        sc = self.space.base
        step = sum(a.motor.step for a in sc.articulated) / max(sc.n_joints, 1)
        return self.theta0 + 0.5 * self.duration_s * step_rate_of(sc) * step

    def model_lines(self, u, *, forward_mode: bool = False):
        """(K, 3) complex amplitudes [microrad] of the model at the record's harmonics
        (:mod:`identify.lines`) and whether the model was valid and solved."""
        if self.model == "frozen":
            sc = self.space.spacecraft(u)
            m = linear_lines(sc, self.theta_mean, self.lines, self.line_settings)
            ok = mass_matrix_ok(sc, self.theta0) & jnp.all(jnp.isfinite(m))
            return jnp.where(ok, m, 0.0), ok
        att, ok = self.attitude_urad(u, forward_mode=forward_mode)
        m = model_lines(att, self.lines, step_rate_of(self.space.base), self.line_settings)
        return m, ok

    def data_residuals(self, u, *, forward_mode: bool = False):
        if self.loss == "lines":
            m, ok = self.model_lines(u, forward_mode=forward_mode)
            return lines_residuals_from_amplitudes(m, self.lines), ok
        att, ok = self.attitude_urad(u, forward_mode=forward_mode)
        return residuals(att, self.spectra, self.fs_hz, self.settings), ok

    def stacked(self, u, *, forward_mode: bool = False):
        r, ok = self.data_residuals(u, forward_mode=forward_mode)
        prior = (u - self.u_prior) / self.prior_width
        return jnp.concatenate([r / self.noise_scale, prior]), ok

    @eqx.filter_jit
    def outputs(self, u):
        """``(r_data, output, attitude, ok)`` at ``u`` in one compiled call: the data
        residuals, the model's output (its lines (K, 3) [microrad, complex] with the line
        loss, its attitude with the Welch loss), its attitude (N, 3) [microrad] (``None``
        for the frozen model's lines, which need none) and whether the model was valid and
        solved.

        Compiled whole, not run op by op: around the simulation the loss is hundreds of
        small operations (the lines' regression, the alignment), each compiled on its own
        the first time (dozens of compilations; ``benchmarks/compile.py`` lists them). The figures
        of a fit take the attitude from here too, so that the simulation is compiled once."""
        if self.loss == "lines":
            if self.model == "frozen":
                m, ok = self.model_lines(u)
                att = None
            else:
                att, ok = self.attitude_urad(u)
                m = model_lines(att, self.lines, step_rate_of(self.space.base), self.line_settings)
            return lines_residuals_from_amplitudes(m, self.lines), m, att, ok
        att, ok = self.attitude_urad(u)
        return residuals(att, self.spectra, self.fs_hz, self.settings), att, att, ok

    def data_misfit(self, u):
        """``(0.5 |r_data|^2, ok)`` at ``u`` (:meth:`outputs`)."""
        r, _, _, ok = self.outputs(u)
        return 0.5 * jnp.sum(r**2), ok


def value_and_grad(obj: Objective, make_f, *, has_aux: bool = False):
    """``jax.value_and_grad`` of the scalar ``make_f(forward_mode=False)``: reverse mode,
    which every model allows (the default nonlinear solver, kvaerno5chord, through
    ``flexjax.ReplayAdjoint``, which costs less than the 13 forward tangents:
    ``benchmarks/sensitivity.py``)."""
    del obj  # every model of an Objective is differentiable in reverse mode
    return jax.value_and_grad(make_f(False), has_aux=has_aux)


def mass_matrix_ok(sc: fj.Spacecraft, theta0) -> jnp.ndarray:
    """True where the mass matrix is positive definite at ``theta0`` (physically valid)."""
    return fj.is_positive_definite(fj.mass_matrix(sc, theta0))


def record_noise_scale(
    rec_urad: np.ndarray, fs_hz: float, settings: LossSettings, sensor: str
) -> float:
    """RMS noise of one data residual, estimated from the record alone.

    The two halves of the record are compared through the same residuals: for a steady
    state they differ only by noise, disturbances and the stepping phase, the things the
    fit cannot explain either. Each half's spectra carry the noise of half the segments,
    so the RMS of the half-vs-half residual is divided by 2 (a difference of two estimates
    with twice the variance of the full record's). Returns at least 1e-6. A record with
    gaps (NaN rows) is split into the first and second half of its Welch segments
    (:func:`identify.loss.split_runs`) instead of its two halves in time.
    """
    x = np.asarray(rec_urad, dtype=float)
    valid = ~np.isnan(x).any(axis=1)
    if not valid.all():
        half_a, half_b = split_runs(
            welch_runs(valid, settings.nperseg, settings.noverlap),
            settings.nperseg,
            settings.noverlap,
        )
        if not half_a:
            return 1e-2
        sa = precompute(x, fs_hz, settings, sensor=sensor, runs=half_a)
        sb = precompute(x, fs_hz, settings, sensor=sensor, runs=half_b)
        r = spectra_residuals(sa.psd, sa.coherency, sb, settings, xp=np)
        return max(float(np.sqrt(np.mean(r**2))) / 2.0, 1e-6)
    n = rec_urad.shape[0] // 2
    if n < settings.nperseg:
        return 1e-2
    a, b = rec_urad[:n], rec_urad[n : 2 * n]
    sb = precompute(b, fs_hz, settings, sensor=sensor)
    sa = precompute(a, fs_hz, settings, sensor=sensor)
    r = spectra_residuals(sa.psd, sa.coherency, sb, settings, xp=np)
    return max(float(np.sqrt(np.mean(r**2))) / 2.0, 1e-6)


def white_noise_rms(rec_urad, fs_hz: float, model_urad=None) -> np.ndarray:
    """Per-axis RMS [microrad] of the record's white measurement noise, from its spectrum
    between 40 % and 95 % of the Nyquist frequency (20-47.5 Hz at 100 Hz): above the
    structural modes (< 3 Hz) and the motor (80 rad/s = 12.7 Hz). The stepping itself
    reaches that band (each step is a jump in the motor command: a noise-free GOES-8
    record reads 0.04-0.08 microrad there), so the model's spectrum ``model_urad`` (the
    fitted model, same length and rate) is subtracted first: both are Welch estimates, so
    the stepping phase does not matter. A white noise of variance s^2 has the one-sided
    PSD ``2 s^2 / fs``."""
    p = _high_band_psd(rec_urad, fs_hz)
    if model_urad is not None:
        # the model through the record's gaps, so that both spectra are of the same runs
        rec = np.asarray(rec_urad, dtype=float)
        model = np.asarray(model_urad, dtype=float)
        if model.shape == rec.shape:
            model = np.where(np.isnan(rec).any(axis=1)[:, None], np.nan, model)
        p = np.maximum(p - _high_band_psd(model, fs_hz), 0.0)
    return np.sqrt(p * fs_hz / 2.0)


def _high_band_psd(x_urad, fs_hz: float) -> np.ndarray:
    """Band-mean Welch PSD [microrad^2/Hz] per axis over 40-95 % of Nyquist; with gaps
    (NaN rows), the mean over the gap-free runs of at least 64 samples, weighted by their
    length."""
    xa = np.asarray(x_urad, dtype=float)
    valid = ~np.isnan(xa).any(axis=1)
    if not valid.all():
        runs = [(a, b) for a, b in welch_runs(valid, 64)]
        if not runs:
            return np.full(3, np.nan)
        w = np.array([b - a for a, b in runs], dtype=float)
        p = np.stack([_high_band_psd(xa[a:b], fs_hz) for a, b in runs])
        return w @ p / w.sum()
    x = remove_polynomial(jnp.asarray(x_urad, dtype=float), 1)
    nseg = int(min(1024, max(64, x.shape[0] // 4)))
    f, psd = welch(x, fs_hz, nperseg=nseg, axis=0)
    f, psd = np.asarray(f), np.asarray(psd)
    sel = (f >= 0.4 * fs_hz / 2) & (f <= 0.95 * fs_hz / 2)
    return psd[sel].mean(axis=0)


def noise_residuals(
    model_urad,
    noise_rms_urad,
    fs_hz: float,
    settings: LossSettings,
    sensor: str,
    n_draws: int,
    seed: int = 0,
    runs=None,
) -> np.ndarray:
    """(n_draws, m) data residuals of the model ``model_urad`` (n, 3) [microrad] against
    itself plus white noise of the record's level (``noise_rms_urad``, per axis): draws of
    the residual vector's noise at the optimum, for the standard errors. ``runs``: the
    record's gap-free runs (:attr:`identify.loss.RecordSpectra.runs`), so that the draws'
    spectra come from the segments the record's do."""
    sim = jnp.asarray(model_urad)
    clean = prepare_model_output(sim, sensor, fs_hz, settings.ads)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_draws):
        noise = rng.standard_normal(clean.shape) * np.asarray(noise_rms_urad)[None, :]
        out.append(
            np.asarray(_noise_draw(sim, clean, jnp.asarray(noise), fs_hz, settings, sensor, runs))
        )
    return np.stack(out)


@eqx.filter_jit
def _noise_draw(sim, clean, noise, fs_hz, settings, sensor, runs=None):
    rs = precompute(clean + noise, fs_hz, settings, sensor=sensor, runs=runs)
    return residuals(sim, rs, fs_hz, settings)
