"""The Welch loss: PSD matching between a simulated attitude history and a record.

Why spectra: the phase of the stepping relative to a flight record is unknown, and the
record may start anywhere; Welch spectra averaged over many segments are nearly invariant
to a time shift, and the normalised cross-spectra (coherencies) of the three axes are
invariant to a common shift while still carrying the relative signs and phases of roll,
pitch and yaw.

Processing, the same for simulation and record:

1. sensor: if the record is ``raw-ads``, the simulation goes through the forward ADS model
   (:func:`prepare_model_output`); if ``corrected``, it is compared as it is;
2. drift removal (:func:`flexjax.spectra.remove_drift`, ``settings.drift``);
3. the Welch cross-spectral matrix S (nf, 3, 3) [microrad^2/Hz], Hann window,
   ``settings.nperseg`` / ``settings.noverlap``, restricted to ``settings.band_hz``.

A record with gaps (NaN rows, :mod:`identify.records`) gives its spectra from the
segments that fit between its gaps: every gap-free run of at least ``nperseg`` samples
has its drift removed on its own and its segments averaged with the others' (weighted by
their number, so that a record without gaps is the usual Welch estimate); runs shorter
than a segment are not used (:func:`welch_runs`), and a record with no such run is
refused with its gaps named. The model, simulated on the whole grid, is compared as it
is: its spectra are those of its steady state, which the record's segments estimate.

Residuals (all divided by sqrt(n_band), so each block is a mean over the band):

- auto: ``w_i * (log(S_ii^sim + c_i) - log(S_ii^rec + c_i))`` for each axis i;
- cross (if ``settings.cross_terms``): ``w_x * (gamma_ij^sim - gamma_ij^rec)``, real and
  imaginary parts, for the pairs (roll, pitch), (roll, yaw), (pitch, yaw), with the
  regularised coherency ``gamma_ij = S_ij / sqrt((S_ii + d_i)(S_jj + d_j))`` (|gamma| <= 1).

The floors ``c_i = psd_floor_rel * L_i`` and ``d_i = coherency_floor_rel * L_i``, with
``L_i`` the record's band-mean PSD on axis i, come from the record alone, so the same
numbers are added on both sides: bins far below the record's level (between harmonics,
where only noise and window leakage live) count little, and the logs stay finite.

``loss = 0.5 * sum(residuals**2)`` = 0.5 * (sum_i w_i^2 * band-mean of the squared log-PSD
error + w_x^2 * sum over pairs of the band-mean of |delta gamma|^2).
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from flexjax.sensors import ADSModel
from flexjax.spectra import (
    DriftSettings,
    cross_spectral_matrix,
    remove_drift,
    remove_polynomial,
    welch,
)
from identify._errors import UserError
from identify.records import describe_gaps, gap_free_runs

from ._base import NoiseDraws

__all__ = [
    "LossSettings",
    "RecordSpectra",
    "WelchLoss",
    "PAIRS",
    "band_indices",
    "welch_runs",
    "split_runs",
    "attitude_psd",
    "prepare_model_output",
    "precompute",
    "precompute_record",
    "residuals",
    "spectra_residuals",
    "loss",
    "record_noise_scale",
    "white_noise_rms",
    "noise_residuals",
]

PAIRS = ((0, 1), (0, 2), (1, 2))
"""Axis pairs (roll, pitch), (roll, yaw), (pitch, yaw) of the cross terms."""


class LossSettings(eqx.Module):
    """Settings of the PSD-matching loss (all static except the ADS model's parameters).

    Defaults and why:

    - ``band_hz = (0.3, 3.0)``: holds the step rate 0.5917 Hz and its harmonics 1.1834 and
      1.7751 Hz (Tadikonda 1997, flight data) and the IP1 (0.69 Hz) and T1 (1.83 Hz) system
      modes they excite; above the slow OP1/sail modes (0.2-0.26 Hz) and the drift.
    - ``nperseg = 2048`` samples (20.48 s at 100 Hz, resolution 0.049 Hz), ``noverlap =
      1024``: an 80-s 100-Hz record gives 6 segments. The steady-state response is a line
      spectrum at the step harmonics (0.59 Hz = 12 bins apart); what makes a Welch PSD
      depend on the stepping phase is window leakage of two harmonics into the same bin,
      and doubling the resolution cuts that about 20-fold (synthetic three-harmonic
      test: worst loss over start phases 9e-6 at 2048 vs 2e-4 at 1024, against 3e-2 for a
      1.5x change of one harmonic). It also puts T1 (1.83 Hz) a bin away from the third
      harmonic (1.775 Hz). For noisy, shorter records a smaller ``nperseg`` averages more;
      at other sample rates scale ``nperseg`` with fs to keep the resolution.
    - ``psd_floor_rel = 1e-2``: PSD values 20 dB below the record's band-mean level (the
      leakage and noise between harmonics) count little; the peaks sit 10-30 dB above it.
    - ``coherency_floor_rel = 0.1``: the coherency is taken with a larger floor so it is
      near zero between peaks (where its phase is a mixture of two harmonics' leakage) and
      near its full value, +-1 times the relative phase, at the peaks.
    - ``cross_weight = 1``: a coherency difference of 1 (e.g. a sign flip at a peak)
      weighs like a log-PSD error of 1 (a factor e in power).
    """

    band_hz: tuple[float, float] = eqx.field(static=True, default=(0.3, 3.0))
    """Frequency band compared [Hz], inclusive."""
    nperseg: int = eqx.field(static=True, default=2048)
    """Welch segment length [samples]."""
    noverlap: int | None = eqx.field(static=True, default=None)
    """Welch overlap [samples]; None: nperseg // 2."""
    axis_weights: tuple[float, float, float] = eqx.field(static=True, default=(1.0, 1.0, 1.0))
    """Multipliers of the roll, pitch, yaw log-PSD residuals [-]."""
    cross_terms: bool = eqx.field(static=True, default=True)
    """Include the coherency residuals."""
    cross_weight: float = eqx.field(static=True, default=1.0)
    """Multiplier of the coherency residuals [-]."""
    psd_floor_rel: float = eqx.field(static=True, default=1e-2)
    """Floor added to each PSD, relative to the record's band-mean PSD on that axis [-]."""
    coherency_floor_rel: float = eqx.field(static=True, default=0.1)
    """Floor in the coherency's denominator, relative to the record's band-mean PSD [-]."""
    detrend: str | None = eqx.field(static=True, default="constant")
    """Per-segment Welch detrend (as scipy.signal.welch)."""
    drift: DriftSettings = eqx.field(default_factory=DriftSettings)
    """Rigid-body drift removal applied to both sides before the spectra."""
    ads: ADSModel = eqx.field(default_factory=ADSModel)
    """ADS model applied to the simulation when the record is ``raw-ads``."""

    def __check_init__(self):
        lo, hi = self.band_hz
        if not 0 <= lo < hi:
            raise ValueError(f"LossSettings.band_hz must satisfy 0 <= lo < hi, got {self.band_hz}")
        if len(self.axis_weights) != 3:
            raise ValueError("LossSettings.axis_weights must have 3 entries (roll, pitch, yaw)")
        if not (self.psd_floor_rel > 0 and self.coherency_floor_rel > 0):
            raise ValueError("LossSettings.psd_floor_rel and coherency_floor_rel must be > 0")


class RecordSpectra(eqx.Module):
    """The record side of the loss, computed once by :func:`precompute`."""

    f_hz: jnp.ndarray
    """(nb,) frequencies of the band bins [Hz]."""
    psd: jnp.ndarray
    """(3, nb) record auto PSDs in band [microrad^2/Hz]."""
    floor: jnp.ndarray
    """(3,) PSD floors c_i [microrad^2/Hz] of the log-PSD terms."""
    coh_floor: jnp.ndarray
    """(3,) PSD floors d_i [microrad^2/Hz] of the coherency terms."""
    coherency: jnp.ndarray
    """(3, nb) complex regularised coherencies of the pairs in :data:`PAIRS` [-]."""
    fs_hz: float = eqx.field(static=True)
    """Sample rate [Hz] the spectra were computed at."""
    nperseg: int = eqx.field(static=True)
    """Welch segment length used [samples]."""
    sensor: str = eqx.field(static=True, default="corrected")
    """The record's sensor: ``corrected`` or ``raw-ads``."""
    runs: tuple[tuple[int, int], ...] | None = eqx.field(static=True, default=None)
    """The gap-free runs ``(start, stop)`` [samples] the spectra were computed from
    (:func:`welch_runs`); ``None``: the whole record, which has no gaps."""


def _n_segments(n: int, nperseg: int, noverlap: int | None) -> int:
    step = nperseg - (nperseg // 2 if noverlap is None else noverlap)
    return 0 if n < nperseg else (n - nperseg) // step + 1


def welch_runs(valid, nperseg: int, noverlap: int | None = None) -> tuple[tuple[int, int], ...]:
    """The gap-free runs ``(start, stop)`` of the mask `valid` (n,) (samples present)
    that hold at least one Welch segment of `nperseg` samples."""
    return tuple((a, b) for a, b in gap_free_runs(valid) if b - a >= nperseg)


def split_runs(runs, nperseg: int, noverlap: int | None = None):
    """Two run lists of half the Welch segments of ``runs`` each: the first ``N // 2``
    segments and the next ``N // 2`` (``N`` segments in all, a last odd one left out),
    as sub-runs ``(start, stop)`` that hold exactly those segments."""
    step = nperseg - (nperseg // 2 if noverlap is None else noverlap)
    segs = [(a, j) for a, b in runs for j in range(_n_segments(b - a, nperseg, noverlap))]
    half = len(segs) // 2

    def group(part):
        out: dict[int, list[int]] = {}
        for a, j in part:
            out.setdefault(a, []).append(j)
        return tuple((a + js[0] * step, a + js[-1] * step + nperseg) for a, js in out.items())

    return group(segs[:half]), group(segs[half : 2 * half])


def _record_runs(rec_urad, fs_hz: float, nperseg: int, noverlap: int | None, what: str):
    """The runs of a record array with gaps (NaN rows), ``None`` without; a traced array
    has none. **Raises:** UserError when no run holds a segment."""
    if isinstance(rec_urad, jax.core.Tracer):
        return None
    x = np.asarray(rec_urad)
    if x.ndim != 2:
        return None
    valid = ~np.isnan(x).any(axis=1)
    if valid.all():
        return None
    runs = welch_runs(valid, nperseg, noverlap)
    if not runs:
        raise UserError(
            f"{what}: no gap-free stretch holds a Welch segment of {nperseg} samples "
            f"({nperseg / fs_hz:g} s); " + describe_gaps(valid, fs_hz)
        )
    return runs


def band_indices(fs_hz: float, settings: LossSettings) -> np.ndarray:
    """Indices of the rFFT bins (segment length ``settings.nperseg``) inside the band."""
    f = np.fft.rfftfreq(settings.nperseg, 1.0 / float(fs_hz))
    lo, hi = settings.band_hz
    idx = np.flatnonzero((f >= lo - 1e-9) & (f <= hi + 1e-9))
    if idx.size == 0:
        raise UserError(
            f"no frequency bins in the band {lo:g}-{hi:g} Hz with nperseg = {settings.nperseg} "
            f"at {fs_hz:g} Hz"
        )
    return idx


def _check_attitude(x, what: str, nperseg: int):
    shape = tuple(jnp.shape(x))
    if len(shape) != 2 or shape[1] != 3:
        raise UserError(f"{what}: attitude must be (n, 3) roll/pitch/yaw, got shape {shape}")
    if shape[0] < nperseg:
        raise UserError(
            f"{what}: {shape[0]} samples, fewer than one Welch segment (nperseg = {nperseg})"
        )


def _band_csm(x_urad, fs_hz, settings: LossSettings, idx, runs=None):
    """The band's cross-spectral matrix of the whole record, or with ``runs`` the average
    over the segments of those gap-free runs, each run's drift removed on its own."""
    if runs is None:
        runs, whole = ((0, x_urad.shape[0]),), True
    else:
        whole = False
    total, acc = 0, None
    for a, b in runs:
        piece = x_urad if whole else x_urad[a:b]
        y = remove_drift(piece, fs_hz, settings.drift, axis=0)
        _, s = cross_spectral_matrix(
            y, fs_hz, settings.nperseg, settings.noverlap, detrend=settings.detrend
        )
        k = _n_segments(b - a, settings.nperseg, settings.noverlap)
        acc = k * s[idx] if acc is None else acc + k * s[idx]
        total += k
    return acc / total


def _auto_and_coherency(s, floor, coh_floor):
    auto = jnp.stack([jnp.real(s[:, i, i]) for i in range(3)])  # (3, nb)
    reg = auto + floor[:, None]
    creg = auto + coh_floor[:, None]
    coh = jnp.stack([s[:, i, j] / jnp.sqrt(creg[i] * creg[j]) for i, j in PAIRS])
    return auto, reg, coh


def attitude_psd(
    att_urad,
    fs_hz: float,
    *,
    nperseg: int,
    noverlap: int | None = None,
    drift: DriftSettings | None = None,
):
    """Auto PSDs of an attitude history as the loss sees them (drift removed, Welch/Hann;
    with gaps, NaN rows, from the segments between them, as :func:`precompute`).

    **Arguments:**

    - `att_urad`: (n, 3) roll/pitch/yaw [microrad].
    - `fs_hz`: sample rate [Hz].

        nperseg, noverlap: Welch segment settings [samples].
        drift: drift removal (default :class:`DriftSettings`).
    **Returns:** NumPy ``(f_hz (nf,), psd (nf, 3))`` [Hz], [microrad^2/Hz].
    """
    _check_attitude(att_urad, "attitude_psd", nperseg)
    runs = _record_runs(att_urad, fs_hz, nperseg, noverlap, "attitude_psd")
    x = jnp.asarray(att_urad)
    total, acc = 0, 0.0
    for a, b in runs or ((0, x.shape[0]),):
        y = remove_drift(x[a:b], fs_hz, drift, axis=0)
        f, s = cross_spectral_matrix(y, fs_hz, nperseg, noverlap)
        k = _n_segments(b - a, nperseg, noverlap)
        acc = acc + k * np.stack([np.real(np.asarray(s[:, i, i])) for i in range(3)], axis=1)
        total += k
    return np.asarray(f), acc / total


def prepare_model_output(
    sim_urad, sensor: str, fs_hz: float, ads: ADSModel | None = None, *, detrend_degree: int = 2
):
    """Put a simulated attitude (n, 3) [microrad] into the form of a record's ``sensor``.

    ``corrected``: returned unchanged. ``raw-ads``: the polynomial trend of degree
    ``detrend_degree`` is removed first (the physical ADS, a high-pass of order >= 2, does not
    pass a ramp in steady state, and removing it keeps the FFT's periodic extension from
    seeing a jump), then the forward ADS model :func:`flexjax.sensors.ads_forward` is applied.
    Differentiable in ``sim_urad`` and the ADS parameters.
    """
    if sensor == "corrected":
        return jnp.asarray(sim_urad)
    if sensor == "raw-ads":
        m = ADSModel() if ads is None else ads
        x = remove_polynomial(jnp.asarray(sim_urad), detrend_degree, axis=0)
        return m.forward(x, fs_hz, axis=0)
    raise UserError(f"unknown sensor {sensor!r}; expected 'corrected' or 'raw-ads'")


def precompute(
    rec_urad,
    fs_hz: float,
    settings: LossSettings | None = None,
    *,
    sensor: str = "corrected",
    runs=None,
) -> RecordSpectra:
    """Record-side spectra of the loss, computed once per fit.

    **Arguments:**

    - `rec_urad`: (n', 3) record attitude [microrad], as stored (raw or corrected).
    - `fs_hz`: its sample rate [Hz] (the simulation must use the same).
    - `settings`: :class:`LossSettings`.
    - `sensor`: the record's sensor (``corrected`` or ``raw-ads``).
    - `runs`: the gap-free runs ``(start, stop)`` [samples] to take the segments from
      (module docstring); default: those of the record's NaN rows (:func:`welch_runs`),
      or the whole record when it has none.

    **Raises:** UserError when the record's gaps leave no room for a segment.
    """
    s = LossSettings() if settings is None else settings
    if sensor not in ("corrected", "raw-ads"):
        raise UserError(f"unknown sensor {sensor!r}; expected 'corrected' or 'raw-ads'")
    _check_attitude(rec_urad, "record", s.nperseg)
    if runs is None:
        runs = _record_runs(rec_urad, fs_hz, s.nperseg, s.noverlap, "record")
    else:
        runs = tuple((int(a), int(b)) for a, b in runs)
    idx = band_indices(fs_hz, s)
    csm = _band_csm(jnp.asarray(rec_urad), fs_hz, s, idx, runs)
    auto = jnp.stack([jnp.real(csm[:, i, i]) for i in range(3)])
    level = jnp.mean(auto, axis=1)
    # never exactly 0 (an all-zero axis): 1e-9 of the strongest axis, or a tiny absolute value
    level = jnp.maximum(level, jnp.maximum(1e-9 * jnp.max(level), 1e-300))
    floor = s.psd_floor_rel * level
    coh_floor = s.coherency_floor_rel * level
    _, _, coh = _auto_and_coherency(csm, floor, coh_floor)
    f = np.fft.rfftfreq(s.nperseg, 1.0 / float(fs_hz))[idx]
    return RecordSpectra(
        f_hz=jnp.asarray(f),
        psd=auto,
        floor=floor,
        coh_floor=coh_floor,
        coherency=coh,
        fs_hz=float(fs_hz),
        nperseg=s.nperseg,
        sensor=sensor,
        runs=runs,
    )


def precompute_record(record, settings: LossSettings | None = None) -> RecordSpectra:
    """:func:`precompute` for an :class:`identify.records.Record` (its fs and sensor)."""
    return precompute(record.attitude_urad, record.fs_hz, settings, sensor=record.sensor)


def residuals(sim_urad, rec, fs_hz: float, settings: LossSettings | None = None, *, sensor=None):
    """Residual vector of the PSD-matching loss (module docstring for the definition).

    **Arguments:**

    - `sim_urad`: (n, 3) simulated true attitude [microrad], JAX array (differentiable).
    - `rec`: (n', 3) record attitude [microrad] or its :class:`RecordSpectra`.
    - `fs_hz`: common sample rate [Hz].
    - `settings`: :class:`LossSettings` (default instance if None).
    - `sensor`: the record's sensor when ``rec`` is an array (default ``corrected``); taken
      from ``rec`` when it is a :class:`RecordSpectra`.

    **Returns:** 1-D array: 3*nb auto residuals (roll, pitch, yaw), then, with cross terms,
        3*nb real and 3*nb imaginary coherency residuals.
    """
    s = LossSettings() if settings is None else settings
    if isinstance(rec, RecordSpectra):
        if sensor is not None and sensor != rec.sensor:
            raise UserError(f"sensor {sensor!r} disagrees with the precomputed {rec.sensor!r}")
        if abs(rec.fs_hz - float(fs_hz)) > 1e-9 * rec.fs_hz or rec.nperseg != s.nperseg:
            raise UserError(
                f"record spectra were computed at {rec.fs_hz:g} Hz, nperseg {rec.nperseg}; "
                f"the loss is evaluated at {float(fs_hz):g} Hz, nperseg {s.nperseg}"
            )
        rs = rec
    else:
        rs = precompute(rec, fs_hz, s, sensor="corrected" if sensor is None else sensor)
    _check_attitude(sim_urad, "simulation", s.nperseg)
    idx = band_indices(fs_hz, s)
    if idx.size != rs.f_hz.shape[0]:
        raise UserError("record spectra do not match the loss settings' band")
    x = prepare_model_output(sim_urad, rs.sensor, fs_hz, s.ads, detrend_degree=2)
    csm = _band_csm(x, fs_hz, s, idx)
    auto, _, coh = _auto_and_coherency(csm, rs.floor, rs.coh_floor)
    return spectra_residuals(auto, coh, rs, s)


def spectra_residuals(auto, coherency, rs: RecordSpectra, settings: LossSettings, *, xp=jnp):
    """The residual vector of :func:`residuals` from the other side's band spectra: its
    auto-PSDs ``auto`` (3, nb) [microrad^2/Hz] and coherencies ``coherency`` (3, nb),
    against the record spectra ``rs``. The one place the residual is defined.

    ``xp=numpy`` weighs and stacks the differences on the host (for a quantity computed
    once, such as the record's noise scale) instead of in the traced graph."""
    s = settings
    nb = rs.f_hz.shape[0]
    d_auto = jnp.log(auto + rs.floor[:, None]) - jnp.log(rs.psd + rs.floor[:, None])
    d_coh = coherency - rs.coherency
    if xp is np:
        d_auto, d_coh = np.asarray(d_auto), np.asarray(d_coh)
    w = xp.asarray(s.axis_weights, dtype=d_auto.dtype)[:, None]
    parts = [(w * d_auto / np.sqrt(nb)).ravel()]
    if s.cross_terms:
        d = d_coh * (s.cross_weight / np.sqrt(nb))
        parts += [xp.real(d).ravel(), xp.imag(d).ravel()]
    return xp.concatenate(parts)


def loss(sim_urad, rec, fs_hz: float, settings: LossSettings | None = None, *, sensor=None):
    """Scalar PSD-matching loss ``0.5 * sum(residuals(...)**2)`` [-]; same arguments."""
    r = residuals(sim_urad, rec, fs_hz, settings, sensor=sensor)
    return 0.5 * jnp.sum(r**2)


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
    (:func:`split_runs`) instead of its two halves in time.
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
    record's gap-free runs (:attr:`RecordSpectra.runs`), so that the draws' spectra come
    from the segments the record's do."""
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


class WelchLoss(eqx.Module):
    """The Welch loss of one record (module docstring): its spectra, its settings and the
    noise level of one residual, estimated from the record before the fit
    (:func:`record_noise_scale`). The model output it compares is the attitude."""

    spectra: RecordSpectra
    """The record's band spectra (:func:`precompute`)."""
    noise_scale: jnp.ndarray
    """Noise level of one residual [-] (:func:`record_noise_scale`)."""
    settings: LossSettings = eqx.field(default_factory=LossSettings)

    name: ClassVar[str] = "welch"
    """The loss's name in ``fit.json``, checkpoints and the command line."""
    output: ClassVar[str] = "attitude"
    """The model output the residuals compare: the attitude history (n, 3) [microrad]."""
    profiled: ClassVar[bool] = False
    """The profile check of the standard errors (its surrogate fits the line loss) does
    not apply to this loss."""

    @classmethod
    def of_record(cls, rec_urad, fs_hz: float, settings: LossSettings, sensor: str) -> WelchLoss:
        """The loss of the record ``rec_urad`` (n, 3) [microrad] at ``fs_hz`` [Hz].

        **Raises:** UserError when the record's gaps leave no room for a segment."""
        spectra = precompute(rec_urad, fs_hz, settings, sensor=sensor)
        s0 = record_noise_scale(rec_urad, fs_hz, settings, sensor)
        return cls(spectra=spectra, noise_scale=jnp.asarray(s0), settings=settings)

    def model_output(self, model, obj, u, *, forward_mode: bool = False):
        """``(attitude, attitude, ok)`` of ``model`` in the objective ``obj`` at ``u``."""
        att, ok = model.attitude_urad(obj, u, forward_mode=forward_mode)
        return att, att, ok

    def residuals(self, output):
        """The residual vector (:func:`residuals`) of the model attitude ``output``."""
        return residuals(output, self.spectra, self.spectra.fs_hz, self.settings)

    def noise_draws(self, output, rec_urad, n_draws: int, seed: int = 0) -> NoiseDraws:
        """Residuals of the model attitude ``output`` against itself plus white noise of
        the record's level (:func:`white_noise_rms` of ``rec_urad``, the model's spectrum
        subtracted), :func:`noise_residuals`."""
        model = np.asarray(output)
        fs = self.spectra.fs_hz
        noise = white_noise_rms(rec_urad, fs, model)
        draws = noise_residuals(
            model, noise, fs, self.settings, self.spectra.sensor, n_draws, seed,
            runs=self.spectra.runs,
        )
        return NoiseDraws(white_noise_rms_urad=noise, residuals=draws)
