"""The line-spectrum loss: the record's lines at the step harmonics against the model's.

Why lines: in steady state the array steps every ``T`` seconds and the response is
periodic in ``T`` (up to the slow turn of the array), so everything the model explains
sits in the lines at the harmonics ``k / T``. Between them lie only noise, window leakage
and whatever the model does not contain (a wheel line, a thruster firing, a sloshing
mode). The Welch loss (:mod:`identify.losses`, :class:`WelchLoss`) compares every bin of the band; this one
compares only the harmonics.

Processing, the same for the record (once) and the model (every evaluation):

1. sensor: a ``raw-ads`` record is compared with the model put through the forward ADS
   model (:func:`identify.losses.prepare_model_output`);
2. harmonic regression: the least-squares fit of ``x(t) = p(t) + sum_k Re(c_k e^{2 pi i k
   f t})`` per axis, with ``p`` a polynomial of degree ``settings.degree`` (the drift) and
   ``k`` every harmonic inside ``settings.band_hz``, weighted by a Hann taper over the
   whole record. The taper makes the estimate blind to a line that is not at a harmonic:
   its leakage into a harmonic ``d`` Hz away falls as ``(d * duration)^-3``, where an
   untapered fit lets up to 1 / (pi d duration) of it through (1.7 % for a line 0.24 Hz
   from the first harmonic of an 80-s record: 0.7 of the noise of a 0.3-microrad record
   in ``tests/identify/test_lines.py``, against 0.02 with the taper). The taper costs a third of the record's information.
   A record with gaps (:mod:`identify.records`) is regressed on the samples present:
   the taper is zero at a missing sample, the variance factor of each amplitude and the
   noise level beside it (below) are those of the samples present, so the residuals stay
   in units of their noise and the standard errors grow with the information lost; every
   other step harmonic up to 98 % of Nyquist is fitted with the band's
   (:func:`nuisance_harmonics`). The model's lines come from the regression over its
   whole simulation (no gaps) with the same harmonics; for a periodic response the
   record's estimate is unbiased for them whichever samples are present.
3. the step rate: the record's is estimated (:func:`estimate_step_rate`: the rate that
   maximises the tapered power at its harmonics, within ``settings.search_rel`` of the
   model's; with gaps, the power the regression explains); the model's is its motor's.

Residuals: for each harmonic ``k``, the record's complex amplitudes ``d_k`` (3 axes) and
the model's ``m_k``, in units of their noise ``sigma_k`` (per axis, real and imaginary
parts each):

    r_k = (d_k - m_k e^{i k phi}) / sigma_k

``phi = 2 pi f tau`` removes the unknown stepping phase of the record (a time shift
``tau`` turns ``c_k`` into ``c_k e^{-2 pi i k f tau}``), one shift for all harmonics
(:func:`align_shift`); ``LineSettings(phase="harmonic")`` turns each harmonic by its own
phase instead (:func:`align`), which compares only each harmonic's auto and cross powers.
``sigma_k`` comes from the record alone: the periodogram level of the regression residual
within ``settings.noise_halfwidth_hz`` of the harmonic (a mean with the bins of any line
left out, :func:`clipped_mean_level`, so an unmodelled line nearby does not raise it), times
the regression's variance factor. With
the noise right, each residual is a standard normal: the misfit ``0.5 |r|^2`` of a right
model is about ``0.5 * (6 K - 1)``.
"""

from __future__ import annotations

import math
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import flexjax as fj
from flexjax.sensors import ADSModel

from .._errors import UserError
from ._base import NoiseDraws
from ._welch import prepare_model_output

__all__ = [
    "LineSettings",
    "RecordLines",
    "LineLoss",
    "PHASES",
    "harmonics_in_band",
    "harmonic_regression",
    "nuisance_harmonics",
    "estimate_step_rate",
    "precompute_lines",
    "model_lines",
    "linear_lines",
    "align",
    "align_shift",
    "line_noise_residuals",
    "line_residuals",
    "lines_residuals_from_amplitudes",
    "step_rate_of",
]


PHASES = ("shift", "harmonic")


class LineSettings(eqx.Module):
    """Settings of the line-spectrum loss (module docstring).

    Defaults and why:

    - ``band_hz = (0.3, 3.0)``: the band of the Welch loss, holding the first five
      harmonics of the 0.5917 Hz step rate and the IP1 (0.69 Hz) and T1 (1.83 Hz) modes.
    - ``degree = 2``: offset, rate and acceleration of the rigid-body drift, fitted with the
      lines (as :class:`flexjax.spectra.DriftSettings` removes them before the Welch loss).
    - ``search_rel = 0.01``: the record's step rate is looked for within 1 % of the
      model's (a motor clock is good to far better; a wrong sample rate is not).
    - ``noise_halfwidth_hz = None``: the noise beside a harmonic is read from half the
      harmonic spacing (half the step rate) either side of it: local, so a noise that
      rises toward a mode is read where it acts, and wide enough for many periodogram bins
      (a 40-s record at GOES-8's rate: 17; the level read from them scatters by
      ``1 / sqrt(bins)`` between records, and with it every standard error that one
      harmonic sets).
    """

    band_hz: tuple[float, float] = eqx.field(static=True, default=(0.3, 3.0))
    """Harmonics compared lie in this band [Hz], inclusive."""
    degree: int = eqx.field(static=True, default=2)
    """Degree of the drift polynomial fitted with the lines."""
    search_rel: float = eqx.field(static=True, default=0.01)
    """Relative half-width of the step-rate search [-]."""
    step_rate_hz: float | None = eqx.field(static=True, default=None)
    """The record's step rate [Hz]; None: estimated from the record."""
    noise_halfwidth_hz: float | None = eqx.field(static=True, default=None)
    """Half-width of the noise window beside each harmonic [Hz]; ``None``: half the step
    rate."""
    phase: str = eqx.field(static=True, default="shift")
    """How the record's unknown stepping phase is removed: ``shift``, one time shift for
    all harmonics (:func:`align_shift`), or ``harmonic``, a phase for each harmonic
    (:func:`align`: only each harmonic's auto and cross powers are compared)."""
    ads: ADSModel = eqx.field(default_factory=ADSModel)
    """ADS model applied to the simulation when the record is ``raw-ads``."""

    def __check_init__(self):
        lo, hi = self.band_hz
        if not 0 < lo < hi:
            raise ValueError(f"LineSettings.band_hz must satisfy 0 < lo < hi, got {self.band_hz}")
        if not (isinstance(self.degree, int) and self.degree >= 0):
            raise ValueError(f"LineSettings.degree must be an integer >= 0, got {self.degree}")
        if not 0 < self.search_rel < 0.2:
            raise ValueError(f"LineSettings.search_rel must lie in (0, 0.2), got {self.search_rel}")
        if self.step_rate_hz is not None and not self.step_rate_hz > 0:
            raise ValueError(f"LineSettings.step_rate_hz must be > 0, got {self.step_rate_hz}")
        if self.noise_halfwidth_hz is not None and not self.noise_halfwidth_hz > 0:
            raise ValueError("LineSettings.noise_halfwidth_hz must be > 0")
        if self.phase not in PHASES:
            raise ValueError(f"LineSettings.phase must be one of {PHASES}, got {self.phase!r}")


class RecordLines(eqx.Module):
    """The record side of the line-spectrum loss, computed once by :func:`precompute_lines`."""

    amplitudes: jnp.ndarray
    """(K, 3) complex amplitudes ``c_k`` of the harmonics [microrad]."""
    sigma: jnp.ndarray
    """(K, 3) noise standard deviation of the real and of the imaginary part of each
    amplitude [microrad]."""
    noise_psd: jnp.ndarray
    """(K, 3) one-sided noise PSD beside each harmonic [microrad^2/Hz]."""
    step_rate_hz: jnp.ndarray
    """The record's step rate [Hz] (estimated unless given); a leaf, not static, so that
    records with slightly different rates share one compilation."""
    harmonics: tuple[int, ...] = eqx.field(static=True)
    """The harmonic numbers ``k`` compared."""
    fs_hz: float = eqx.field(static=True)
    sensor: str = eqx.field(static=True, default="corrected")
    phase: str = eqx.field(static=True, default="shift")
    """:attr:`LineSettings.phase`."""
    nuisance: tuple[int, ...] = eqx.field(static=True, default=())
    """Harmonic numbers fitted with the lines and not compared: with gaps, every other
    harmonic up to 98 % of Nyquist (:func:`nuisance_harmonics`); none without."""


def harmonics_in_band(step_rate_hz: float, band_hz: tuple[float, float]) -> tuple[int, ...]:
    """The harmonic numbers ``k >= 1`` with ``k * step_rate_hz`` inside ``band_hz``."""
    lo, hi = band_hz
    k = np.arange(1, int(hi / step_rate_hz) + 2)
    f = k * step_rate_hz
    return tuple(int(x) for x in k[(f >= lo - 1e-9) & (f <= hi + 1e-9)])


def _taper(n: int, xp=jnp):
    """The Hann taper over the whole record, unit mean."""
    j = xp.arange(n, dtype=float)
    return 1.0 - xp.cos(2.0 * math.pi * (j + 0.5) / n)


def _design(n: int, fs_hz, step_rate_hz, harmonics, degree: int, xp=jnp):
    """(n, degree + 1 + 2K) regressors: Legendre polynomials on [-1, 1], then cos and sin
    of every harmonic."""
    t = xp.arange(n, dtype=float) / fs_hz
    s = 2.0 * xp.arange(n, dtype=float) / max(n - 1, 1) - 1.0
    cols = [xp.ones(n)]
    if degree >= 1:
        cols.append(s)
    for d in range(2, degree + 1):
        cols.append(((2 * d - 1) * s * cols[-1] - (d - 1) * cols[-2]) / d)
    ph = 2.0 * math.pi * step_rate_hz * t
    for k in harmonics:
        cols += [xp.cos(k * ph), xp.sin(k * ph)]
    return xp.stack(cols, axis=1)


def _present(x, valid):
    """``(x with its missing rows zeroed, the (n,) float mask of the samples present)`` of a
    NumPy record (a NaN row is a missing sample, :mod:`identify.records`), or ``(x, None)``
    when every sample is present."""
    x = np.asarray(x, dtype=float)
    v = ~np.isnan(x).any(axis=1) if valid is None else np.asarray(valid, dtype=bool)
    if v.all():
        return x, None
    return np.where(v[:, None], x, 0.0), v.astype(float)


def harmonic_regression(
    x, fs_hz: float, step_rate_hz, harmonics, degree: int = 2, xp=jnp, *, valid=None, nuisance=()
):
    """Tapered least-squares harmonic regression of ``x`` (n, 3) [microrad].

    With ``xp=numpy`` a record with gaps (NaN rows, or ``valid`` (n,) bool False) is
    regressed on the samples present: the weights are the taper times the mask of the
    samples present, so a missing sample neither enters the fit nor its variance factor,
    which grows with the information lost (for white noise, by about ``1 / (1 - q)`` with a
    share ``q`` of the samples missing at random). ``nuisance``: further harmonic numbers
    fitted with them and not returned (:func:`nuisance_harmonics`).

    **Returns:** ``(c, var, resid)``: the (K, 3) complex amplitudes ``c_k = a_k - i b_k``
    of ``a_k cos + b_k sin`` [microrad]; the (K,) factor ``v_k`` such that white noise of
    variance ``s^2`` gives each of ``a_k``, ``b_k`` the variance ``v_k s^2``; and the
    residual ``x`` minus the fit (n, 3), zero at a missing sample. Differentiable in ``x``
    (and ``step_rate_hz``) with ``xp=jnp``.
    """
    n = x.shape[0]
    mask = None
    if xp is np:
        x, mask = _present(x, valid)
    X = _design(n, fs_hz, step_rate_hz, tuple(harmonics) + tuple(nuisance), degree, xp)
    w = _taper(n, xp)
    if mask is not None:
        w = w * mask
    Xw = X * w[:, None]
    A = Xw.T @ X
    beta = xp.linalg.solve(A, Xw.T @ x)
    resid = x - X @ beta
    if mask is not None:
        resid = resid * mask[:, None]
    # Sandwich: Cov(beta) = A^-1 X^T W^2 X A^-1 * s^2.
    Ainv = xp.linalg.inv(A)
    B = Xw.T @ Xw
    cov = Ainv @ B @ Ainv
    p = degree + 1
    K = len(harmonics)
    ab = beta[p : p + 2 * K].reshape(K, 2, 3)
    c = ab[:, 0, :] - 1j * ab[:, 1, :]
    d = xp.diagonal(cov)[p : p + 2 * K].reshape(K, 2)
    return c, 0.5 * (d[:, 0] + d[:, 1]), resid


def _harmonic_power(x: np.ndarray, fs_hz: float, f: np.ndarray, harmonics) -> np.ndarray:
    """Tapered power at the harmonics of every candidate step rate ``f`` (summed over
    harmonics and axes)."""
    n = x.shape[0]
    t = np.arange(n) / fs_hz
    xw = (x - x.mean(axis=0)) * _taper(n, np)[:, None]
    out = np.zeros(f.size)
    for k in harmonics:
        e = np.exp(-2j * math.pi * k * np.outer(f, t))  # (nf, n)
        out += np.sum(np.abs(e @ xw) ** 2, axis=1)
    return out


def nuisance_harmonics(step_rate_hz: float, fs_hz: float, harmonics) -> tuple[int, ...]:
    """The harmonic numbers ``k`` of `step_rate_hz` up to 98 % of the Nyquist frequency
    that are not in `harmonics`: fitted with a record's lines when it has gaps.

    Why: the gaps' spectral window (the taper times the mask of the samples present) has
    no sidelobe decay, so the step harmonics outside the band, which the taper alone keeps
    to their own frequencies, would leak into the lines and into the noise read beside
    them (the noise level read 2 to 25 times too high with a fifth of the samples missing
    in random dropouts, benchmarks/gaps.py's records). Fitted, they leave the residual the
    noise; the model's lines are fitted with the same harmonics (:func:`model_lines`)."""
    kmax = int(math.floor(0.49 * fs_hz / step_rate_hz))
    own = set(harmonics)
    return tuple(k for k in range(1, kmax + 1) if k not in own)


def _explained_power(x, mask, fs_hz, rate, harmonics, degree) -> float:
    """The tapered power of ``x`` (n, 3) that the harmonic regression at ``rate`` [Hz]
    explains over the samples present (``mask``, 0/1), summed over the axes. With gaps
    this, not the periodogram, is the criterion: the gaps' spectral window mixes the
    harmonics into each other's periodogram, which moves its maximum (3e-4 of the rate
    with a fifth of the samples missing at random), where the regression separates them.
    Every harmonic up to 98 % of Nyquist is fitted (:func:`nuisance_harmonics`)."""
    harmonics = tuple(harmonics) + nuisance_harmonics(rate, fs_hz, harmonics)
    X = _design(x.shape[0], fs_hz, rate, harmonics, degree, np)
    Xw = X * (_taper(x.shape[0], np) * mask)[:, None]
    b = Xw.T @ x
    return float(np.sum(b * np.linalg.solve(Xw.T @ X, b)))


def estimate_step_rate(
    x_urad, fs_hz: float, nominal_hz: float, settings: LineSettings | None = None
) -> float:
    """The record's step rate [Hz]: the rate within ``settings.search_rel`` of
    `nominal_hz` whose harmonics (in ``settings.band_hz``) carry the most tapered power.

    A grid of 1/8 of the record's harmonic resolution, then a parabola through the best
    point and its neighbours. The phase of the stepping and the drift do not matter.
    """
    s = LineSettings() if settings is None else settings
    x, mask = _present(x_urad, None)
    n = x.shape[0]
    s_axis = np.linspace(-1.0, 1.0, n)
    V = np.polynomial.legendre.legvander(s_axis, s.degree)
    if mask is None:
        x = x - V @ np.linalg.lstsq(V, x, rcond=None)[0]
    else:  # the drift fitted on the samples present
        m = mask[:, None]
        x = (x - V @ np.linalg.lstsq(V * m, x * m, rcond=None)[0]) * m
    harmonics = harmonics_in_band(nominal_hz, s.band_hz)
    kmax = max(harmonics)
    duration = n / fs_hz
    df = 1.0 / (8.0 * kmax * duration)
    half = s.search_rel * nominal_hz
    m = int(math.ceil(half / df))
    f = nominal_hz + df * np.arange(-m, m + 1)
    # Chunks keep the (nf, n) phasor matrix small for long records.
    p = np.concatenate(
        [_harmonic_power(x, fs_hz, f[i : i + 64], harmonics) for i in range(0, f.size, 64)]
    )
    if mask is not None:
        # With gaps the periodogram's maximum is only near the rate: the explained power
        # over the 8 grid points either side of it decides.
        j = int(np.argmax(p))
        lo, hi = max(j - 8, 0), min(j + 9, f.size)
        p = np.full(f.size, -np.inf)
        p[lo:hi] = [_explained_power(x, mask, fs_hz, fi, harmonics, s.degree) for fi in f[lo:hi]]
    j = int(np.argmax(p))
    if mask is not None:
        # The harmonics up to Nyquist make the maximum narrower than the grid: refined
        # by Brent's method within a grid step either side.
        from scipy.optimize import minimize_scalar

        r = minimize_scalar(
            lambda fi: -_explained_power(x, mask, fs_hz, fi, harmonics, s.degree),
            bounds=(f[j] - df, f[j] + df),
            method="bounded",
            options={"xatol": 1e-4 * df},
        )
        return float(r.x) if -r.fun >= p[j] else float(f[j])
    if 0 < j < f.size - 1:
        a, b, c = p[j - 1], p[j], p[j + 1]
        den = a - 2 * b + c
        shift = 0.5 * (a - c) / den if den < 0 else 0.0
        return float(f[j] + np.clip(shift, -1.0, 1.0) * df)
    return float(f[j])


def _local_noise_psd(
    resid: np.ndarray, fs_hz: float, freqs, halfwidth_hz: float, band_hz, mask=None
):
    """(K, 3) one-sided PSD [microrad^2/Hz] of ``resid`` beside each frequency, read from
    the tapered periodogram over ``halfwidth_hz`` either side, outside the main lobes of
    every harmonic, by :func:`clipped_mean_level`: the mean of the bins, with those above
    :data:`CLIP` times the level left out (an unmodelled line), so white noise reads its
    own level whatever the number of bins. Where a record is too short to leave 5 bins
    beside a harmonic, the bins of the whole band (outside the harmonics' lobes) are used
    for it instead. With gaps (``mask`` (n,) 0/1, the samples present) the taper is zero at
    a missing sample and the periodogram is normalised by the taper's power over the
    samples present, so white noise reads its own level."""
    n = resid.shape[0]
    w = _taper(n, np) if mask is None else _taper(n, np) * mask
    X = np.fft.rfft(resid * w[:, None], axis=0)
    per = 2.0 * np.abs(X) ** 2 / (fs_hz * np.sum(w**2))
    fgrid = np.fft.rfftfreq(n, 1.0 / fs_hz)
    df = fgrid[1]
    clear = np.ones(fgrid.size, dtype=bool)
    for fk in freqs:
        clear &= np.abs(fgrid - fk) > 3 * df
    lo, hi = band_hz
    pooled = clear & (fgrid >= lo - halfwidth_hz) & (fgrid <= hi + halfwidth_hz)
    if np.count_nonzero(pooled) < 5:
        raise UserError(
            f"the record ({n / fs_hz:g} s) is too short to read its noise between the step "
            f"harmonics (resolution {df:.3g} Hz); a record of at least 20 s is needed"
        )
    out = np.empty((len(freqs), 3))
    for i, fk in enumerate(freqs):
        sel = clear & (np.abs(fgrid - fk) <= halfwidth_hz)
        if np.count_nonzero(sel) < 5:
            sel = pooled
        out[i] = clipped_mean_level(per[sel])
    return out


CLIP = 10.0
"""A periodogram bin above this many times the noise level is taken for a line, not noise
(white noise puts a bin there with probability ``exp(-10)``, 5e-5)."""


def clipped_mean_level(bins: np.ndarray, clip: float = CLIP) -> np.ndarray:
    """(3,) the noise level of periodogram bins ``(m, 3)``: the mean of the bins at or
    below `clip` times the level, divided by the mean of a unit exponential truncated at
    `clip`, iterated from the median over ``ln 2`` until the bins kept no longer change.

    A bin of white noise's periodogram is its PSD times a unit exponential. The mean reads
    that PSD without bias for any number of bins, correlated (a taper's neighbours) or not,
    where a median of few bins over ``ln 2`` reads high (13 % for 6); the clip keeps the
    bins of an unmodelled line, thousands of times the noise, out of it."""
    bins = np.asarray(bins, dtype=float)
    kept_mean = 1.0 - clip * math.exp(-clip) / (1.0 - math.exp(-clip))
    level = np.median(bins, axis=0) / math.log(2.0)
    keep = None
    for _ in range(20):
        new_keep = bins <= clip * level
        if keep is not None and np.array_equal(new_keep, keep):
            break
        keep = new_keep
        level = np.sum(np.where(keep, bins, 0.0), axis=0) / np.count_nonzero(keep, axis=0)
        level = level / kept_mean
    return level


def precompute_lines(
    rec_urad,
    fs_hz: float,
    model_step_rate_hz: float,
    settings: LineSettings | None = None,
    *,
    sensor: str = "corrected",
) -> RecordLines:
    """The record side of the line-spectrum loss (module docstring).

    **Arguments:**

    - `rec_urad`: (n, 3) record attitude [microrad], as stored (raw or corrected).
    - `fs_hz`: its sample rate [Hz].
    - `model_step_rate_hz`: the model's step rate [Hz], the centre of the search.
    - `settings`: :class:`LineSettings`.
    - `sensor`: the record's sensor.
    """
    s = LineSettings() if settings is None else settings
    x = np.asarray(rec_urad, dtype=float)
    _, mask = _present(x, None)
    rate = s.step_rate_hz or estimate_step_rate(x, fs_hz, model_step_rate_hz, s)
    harmonics = harmonics_in_band(rate, s.band_hz)
    if not harmonics:
        raise UserError(f"no step harmonic of {rate:.4f} Hz lies in the band {s.band_hz} Hz")
    nuisance = () if mask is None else nuisance_harmonics(rate, fs_hz, harmonics)
    n_present = x.shape[0] if mask is None else int(mask.sum())
    n_fitted = s.degree + 1 + 2 * (len(harmonics) + len(nuisance))
    if n_present < 2 * n_fitted:
        raise UserError(
            f"the record has {n_present} samples present, too few to fit the "
            f"{n_fitted} regressors of its lines"
        )
    c, v, resid = harmonic_regression(x, fs_hz, rate, harmonics, s.degree, xp=np, nuisance=nuisance)
    halfwidth = s.noise_halfwidth_hz if s.noise_halfwidth_hz is not None else 0.5 * rate
    psd = _local_noise_psd(resid, fs_hz, [k * rate for k in harmonics], halfwidth, s.band_hz, mask)
    # White noise of one-sided PSD P has the variance P fs / 2 per sample. The floor, a
    # billionth of the largest line on the axis, keeps a noise-free record finite.
    sigma = np.sqrt(v[:, None] * psd * fs_hz / 2.0)
    sigma = np.maximum(sigma, 1e-9 * np.max(np.abs(c), axis=0, initial=1e-12)[None, :])
    return RecordLines(
        amplitudes=jnp.asarray(c),
        sigma=jnp.asarray(np.maximum(sigma, 1e-15)),
        noise_psd=jnp.asarray(psd),
        step_rate_hz=jnp.asarray(float(rate)),
        harmonics=harmonics,
        fs_hz=float(fs_hz),
        sensor=sensor,
        phase=s.phase,
        nuisance=nuisance,
    )


def model_lines(sim_urad, lines: RecordLines, model_step_rate_hz, settings: LineSettings):
    """(K, 3) complex amplitudes of the model's attitude ``sim_urad`` (n, 3) [microrad] at
    the record's harmonic numbers, through the record's sensor."""
    x = prepare_model_output(sim_urad, lines.sensor, lines.fs_hz, settings.ads, detrend_degree=2)
    c, _, _ = harmonic_regression(
        x,
        lines.fs_hz,
        model_step_rate_hz,
        lines.harmonics,
        settings.degree,
        nuisance=lines.nuisance,
    )
    return c


def linear_lines(sc, theta_rad, lines: RecordLines, settings: LineSettings):
    """(K, 3) complex amplitudes [microrad] of the frozen linear model's periodic response
    at the record's harmonics, straight from its transfer function (no time series):
    ``c_k = 2 sum_j H_j(i 2 pi f_k) delta_j / (i 2 pi k)`` over the joints ``j`` and their
    steps ``delta_j`` (:func:`flexjax.frequency_response`),
    through the ADS model for a ``raw-ads`` record. The model is linearised at
    `theta_rad`, held there: the array's turn over the record is left out (pick the
    record's mean angle). Microseconds an evaluation, for the global search."""
    rate = step_rate_of(sc)
    k = jnp.asarray(lines.harmonics, dtype=float)
    f = k * rate
    # Every joint steps by its own motor's step: the response is the sum over the joints
    # of each one's transfer function times its step.
    c = sum(
        2e6
        * fj.frequency_response(sc, theta_rad, f, joint=j)  # (K, 3) [rad/rad]
        * (a.motor.step / (2j * jnp.pi * k))[:, None]
        for j, a in enumerate(sc.articulated)
    )
    if lines.sensor == "raw-ads":
        c = c * settings.ads.transfer(f)[:, None]
    return c


def align(d, m, sigma):
    """``m`` rotated, harmonic by harmonic, to the phase that best matches ``d`` (weights
    ``1 / sigma^2``); ``d``, ``m`` (K, 3) complex, ``sigma`` (K, 3)."""
    z = jnp.sum(jnp.conj(m) * d / sigma**2, axis=1)
    az = jnp.abs(z)
    rot = jnp.where(az > 0, z / jnp.where(az > 0, az, 1.0), 1.0)
    return m * rot[:, None]


def align_shift(d, m, sigma, harmonics):
    """``m`` delayed by the one time shift that best matches ``d`` (weights ``1 /
    sigma^2``): harmonic ``k`` turned by ``e^{i k phi}``, ``phi = 2 pi f tau``.

    ``phi`` maximises ``S(phi) = sum_k Re(z_k e^{-i k phi})``, ``z_k = sum_axes conj(m_k)
    d_k / sigma_k^2``, a trigonometric polynomial with as many local maxima as the highest
    harmonic: its grid maximum (32 points per period of the highest harmonic) is refined by
    Newton steps. The shift is a nuisance parameter profiled out, so its derivative with
    respect to the model follows from the implicit function theorem, ``dphi = -dS' /
    S''``: that is what one last Newton step from the converged value, with the value
    itself held constant, differentiates to."""
    k = jnp.asarray(harmonics, dtype=float)
    z = jnp.sum(jnp.conj(m) * d / sigma**2, axis=1)

    def dS(phi):
        e = z * jnp.exp(-1j * k * phi)
        return jnp.sum(k * jnp.imag(e)), -jnp.sum(k**2 * jnp.real(e))

    def newton(phi):
        g, h = dS(phi)
        return jnp.where(h < 0, phi - g / jnp.where(h < 0, h, -1.0), phi)

    grid = jnp.linspace(0.0, 2 * jnp.pi, 32 * max(harmonics), endpoint=False)
    s = jnp.real(jnp.exp(-1j * grid[:, None] * k[None, :]) @ z)
    phi = jax.lax.stop_gradient(grid[jnp.argmax(s)])
    for _ in range(4):
        phi = jax.lax.stop_gradient(newton(phi))
    phi = newton(phi)
    return m * jnp.exp(1j * k * phi)[:, None]


def _aligned(d, m, lines: RecordLines):
    if lines.phase == "shift":
        return align_shift(d, m, lines.sigma, lines.harmonics)
    return align(d, m, lines.sigma)


def line_noise_residuals(m, lines: RecordLines, n_draws: int, seed: int = 0) -> np.ndarray:
    """(n_draws, 6K) residuals of the model amplitudes ``m`` (K, 3) against themselves plus
    the record's noise: each amplitude's real and imaginary parts perturbed by independent
    normal noise of standard deviation ``lines.sigma``, then aligned and compared exactly
    as the record's are. Draws of the residual vector's noise at the optimum, for the
    standard errors and the fit-quality test."""
    rng = np.random.default_rng(seed)
    sig = np.asarray(lines.sigma)
    m = np.asarray(m)
    z = rng.standard_normal((n_draws, 2) + sig.shape)
    d = m[None] + sig[None] * (z[:, 0] + 1j * z[:, 1])

    return np.asarray(_draw_residuals(jnp.asarray(d), jnp.asarray(m), lines))


# Compiled whole (op by op, each of the alignment's operations would compile on its own),
# and once per shape: the record's lines are an argument, not constants of a new closure.
@eqx.filter_jit
def _draw_residuals(d, m, lines: RecordLines):
    def one(dk):
        e = (dk - _aligned(dk, m, lines)) / lines.sigma
        return jnp.concatenate([jnp.real(e).ravel(), jnp.imag(e).ravel()])

    return jax.vmap(one)(d)


def line_residuals(sim_urad, lines: RecordLines, model_step_rate_hz, settings: LineSettings):
    """The residual vector of the line-spectrum loss (module docstring): real parts, then
    imaginary parts, of ``(d_k - m_k e^{i psi_k}) / sigma_k``, harmonic-major."""
    m = model_lines(sim_urad, lines, model_step_rate_hz, settings)
    return lines_residuals_from_amplitudes(m, lines)


def lines_residuals_from_amplitudes(m, lines: RecordLines):
    """:func:`line_residuals` from the model's amplitudes ``m`` (K, 3): the one place the
    residual is defined."""
    d, sig = lines.amplitudes, lines.sigma
    e = (d - _aligned(d, m, lines)) / sig
    return jnp.concatenate([jnp.real(e).ravel(), jnp.imag(e).ravel()])


def step_rate_of(sc) -> float:
    """The step rate of a spacecraft's motors [Hz] (1 / step period)."""
    return 1.0 / fj.step_period(sc)


class LineLoss(eqx.Module):
    """The line-spectrum loss of one record (module docstring): its lines at the step
    harmonics and the settings the model's lines are computed with. The residuals are in
    units of their noise already: the noise scale of one residual is 1. The model output
    it compares is the lines (K, 3) [microrad, complex]."""

    lines: RecordLines
    """The record's lines (:func:`precompute_lines`)."""
    settings: LineSettings = eqx.field(default_factory=LineSettings)

    name: ClassVar[str] = "lines"
    """The loss's name in ``fit.json``, checkpoints and the command line."""
    output: ClassVar[str] = "lines"
    """The model output the residuals compare: the complex amplitudes at the harmonics."""
    profiled: ClassVar[bool] = True
    """The profile check of the standard errors applies: its surrogate (the frozen
    model's lines) fits this loss."""

    @classmethod
    def of_record(
        cls,
        rec_urad,
        fs_hz: float,
        model_step_rate_hz: float,
        settings: LineSettings | None = None,
        *,
        sensor: str = "corrected",
    ) -> LineLoss:
        """The loss of the record ``rec_urad`` (n, 3) [microrad] (:func:`precompute_lines`)."""
        s = LineSettings() if settings is None else settings
        return cls(precompute_lines(rec_urad, fs_hz, model_step_rate_hz, s, sensor=sensor), s)

    @property
    def noise_scale(self):
        """Noise level of one residual [-]: 1, the residuals are in units of their noise."""
        return jnp.asarray(1.0)

    def model_output(self, model, obj, u, *, forward_mode: bool = False):
        """``(lines, attitude or None, ok)`` of ``model`` in the objective ``obj`` at
        ``u`` (:meth:`identify.models.ResponseModel.lines_urad`)."""
        return model.lines_urad(obj, u, self, forward_mode=forward_mode)

    def lines_of_attitude(self, att_urad, model_step_rate_hz):
        """(K, 3) the model's lines from its attitude ``att_urad`` (n, 3) [microrad]
        (:func:`model_lines`)."""
        return model_lines(att_urad, self.lines, model_step_rate_hz, self.settings)

    def residuals(self, output):
        """The residual vector (:func:`lines_residuals_from_amplitudes`) of the model lines
        ``output`` (K, 3)."""
        return lines_residuals_from_amplitudes(output, self.lines)

    def noise_draws(self, output, rec_urad, n_draws: int, seed: int = 0) -> NoiseDraws:
        """Residuals of the model lines ``output`` against themselves plus the record's
        noise beside each harmonic (:func:`line_noise_residuals`); the level per axis is
        the record's noise PSD beside the harmonics, averaged (``rec_urad`` is not read:
        the record's noise is in its lines)."""
        del rec_urad
        noise = np.sqrt(np.mean(np.asarray(self.lines.noise_psd), axis=0) * self.lines.fs_hz / 2.0)
        return NoiseDraws(
            white_noise_rms_urad=noise,
            residuals=line_noise_residuals(output, self.lines, n_draws, seed),
        )
