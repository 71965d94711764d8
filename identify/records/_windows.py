"""Resampling and windows: the part of a record an analysis uses."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np

from identify._errors import UserError

from ._record import Record, gap_free_runs


def resample(record: Record, fs_hz: float) -> Record:
    """Resample to ``fs_hz`` [Hz] with an anti-alias polyphase FIR filter.

    Uses ``scipy.signal.resample_poly`` (Kaiser-windowed FIR, beta 5, cutoff at the lower of
    the two Nyquist frequencies) with ``padtype="line"`` so drift does not make edge
    transients. The rate ratio must be a fraction with a denominator <= 1000 (e.g.
    800 -> 100 Hz is 1/8). The new time column starts at the old first time.

    A record with gaps is resampled one gap-free run at a time, so the filter never reaches
    across a gap: each run starts at its first sample on the new grid (up to ``down - 1``
    old samples, ``up / down`` the reduced ratio, are dropped at its start) and ends at its
    last new sample not after its last old one. New samples outside every run are missing.
    """
    from scipy.signal import resample_poly

    fs_new = float(fs_hz)
    if not (math.isfinite(fs_new) and fs_new > 0):
        raise UserError(f"resample: target rate must be a positive number of Hz, got {fs_hz!r}")
    ratio = fs_new / record.fs_hz
    frac = Fraction(ratio).limit_denominator(1000)
    if abs(float(frac) - ratio) > 1e-12 * ratio:
        raise UserError(
            f"{record.name}: cannot resample {record.fs_hz:g} Hz to {fs_new:g} Hz; the ratio "
            "must be a simple fraction (denominator <= 1000)"
        )
    up, down = frac.numerator, frac.denominator
    if up == down:
        return record
    if not record.has_gaps:
        att = resample_poly(record.attitude_urad, up, down, axis=0, padtype="line")
    else:
        n_new = -(-record.n_samples * up // down)
        att = np.full((n_new, 3), np.nan)
        for a, b in gap_free_runs(record.valid):
            a0 = -(-a // down) * down  # first old sample on the new grid
            if a0 >= b:
                continue
            j0 = a0 * up // down
            m = (b - 1 - a0) * up // down + 1  # new samples up to the run's last old time
            if b - a0 == 1:
                piece = record.attitude_urad[a0:b]
            else:
                piece = resample_poly(record.attitude_urad[a0:b], up, down, axis=0, padtype="line")[
                    :m
                ]
            att[j0 : j0 + piece.shape[0]] = piece
    t = record.t_s[0] + np.arange(att.shape[0]) / fs_new
    meta = dict(record.meta)
    meta["resampled_from_hz"] = repr(record.fs_hz)
    return Record(
        t_s=t,
        attitude_urad=att,
        fs_hz=fs_new,
        theta_deg=record.theta_deg,
        sensor=record.sensor,
        meta=meta,
        path=record.path,
    )


def parse_window(text: str) -> tuple[float, float]:
    """Parse ``"START:END"`` [s] into ``(start_s, end_s)``; an empty side means open.

    ``"10:90"`` -> (10.0, 90.0); ``"10:"`` -> (10.0, inf); ``":20"`` -> (-inf, 20.0).
    """
    parts = str(text).split(":")
    msg = f"window {text!r}: expected START:END in seconds, e.g. 10:90 (START < END)"
    if len(parts) != 2:
        raise UserError(msg)
    try:
        start = float(parts[0]) if parts[0].strip() else -math.inf
        end = float(parts[1]) if parts[1].strip() else math.inf
    except ValueError:
        raise UserError(msg) from None
    if math.isnan(start) or math.isnan(end) or not start < end:
        raise UserError(msg)
    return start, end


def window(record: Record, start_s: float, end_s: float) -> Record:
    """The samples with ``start_s <= t < end_s`` [s] (times as in the record, not re-zeroed).

    Sample i is kept when ``t_0 + i/fs`` lies in the window, to within 1e-6 of a sample, so
    ``window(r, 10, 20)`` of a 100-Hz record starting at 0 has exactly 1000 samples.
    """
    if not start_s < end_s:
        raise UserError(f"{record.name}: window {start_s:g}:{end_s:g} must have START < END")
    n = record.n_samples
    t0 = record.t_s[0]
    # Clipped to a sample beyond the record first: a bound of 1e308 s overflows otherwise.
    span = n / record.fs_hz
    a, b = max(start_s, t0 - span), min(end_s, t0 + 2 * span)
    i0 = math.ceil((a - t0) * record.fs_hz - 1e-6)
    i1 = math.ceil((b - t0) * record.fs_hz - 1e-6)
    i0, i1 = max(i0, 0), min(i1, n)
    if i1 - i0 < 2:
        raise UserError(
            f"{record.name}: window {start_s:g}:{end_s:g} s holds {max(i1 - i0, 0)} sample(s); "
            f"the record spans {t0:g} to {record.t_s[-1]:g} s"
        )
    meta = dict(record.meta)
    meta["window"] = f"{start_s:g}:{end_s:g}"
    return Record(
        t_s=record.t_s[i0:i1],
        attitude_urad=record.attitude_urad[i0:i1],
        fs_hz=record.fs_hz,
        theta_deg=record.theta_deg,
        sensor=record.sensor,
        meta=meta,
        path=record.path,
    )


STEP_PERIOD_S = 1.69
"""The motor's step period [s] (Tadikonda 1997, Eq. 14)."""
MIN_STEP_PERIODS = 3
"""Fewest step periods a record must span for its spectrum to separate the step harmonics
(resolution ``1/duration`` below a third of the step rate)."""


def require_step_resolution(record: Record, step_period_s: float = STEP_PERIOD_S) -> Record:
    """``record``, if it spans at least :data:`MIN_STEP_PERIODS` step periods and, with
    gaps, its samples present cover that much too (``n_valid / fs``).

    **Raises:** [`identify.UserError`][] naming the file, its length and what is needed
    (and, for a record with gaps, the gaps).
    """
    need = MIN_STEP_PERIODS * step_period_s
    span = record.n_samples / record.fs_hz
    if span < need - 1e-9:
        raise UserError(
            f"{record.name}: {record.n_samples} samples ({span:.3g} s) is too short to resolve "
            f"the step harmonics; expected at least {MIN_STEP_PERIODS} step periods "
            f"({need:.3g} s)",
            source=record.name,
        )
    covered = record.n_valid / record.fs_hz
    if covered < need - 1e-9:
        raise UserError(
            f"{record.name}: the samples present cover {covered:.3g} s of its {span:.3g} s, "
            f"fewer than {MIN_STEP_PERIODS} step periods ({need:.3g} s); " + record.describe_gaps(),
            source=record.name,
        )
    return record


MIN_NYQUIST_HZ = 2.0
"""The lowest Nyquist frequency [Hz] of a record a fit reads: above the T1 mode (1.83 Hz,
Table 5 of Tadikonda 1997) with its 5 % prior width."""
MAX_ATTITUDE_URAD = 2e6 * math.pi
"""The largest attitude excursion [microrad] of a physical record: one turn."""
MIN_ATTITUDE_URAD = 1e-6
"""The smallest peak-to-peak attitude [microrad] a fit reads: far below any sensor's
resolution, where the loss's squares approach float64 underflow."""


def require_physical(record: Record, *, nyquist: bool = True) -> Record:
    """``record``, if its attitude lies within the physical scale
    (:data:`MIN_ATTITUDE_URAD` to :data:`MAX_ATTITUDE_URAD`) and, with `nyquist`, its
    Nyquist frequency above the T1 mode (:data:`MIN_NYQUIST_HZ`).

    **Raises:** [`identify.UserError`][] naming the file and what is wrong.
    """
    if nyquist and record.fs_hz / 2 < MIN_NYQUIST_HZ:
        raise UserError(
            f"{record.name}: sampled at {record.fs_hz:g} Hz, its Nyquist frequency "
            f"{record.fs_hz / 2:g} Hz lies below the T1 mode (about 1.83 Hz); a fit needs a "
            f"rate of at least {2 * MIN_NYQUIST_HZ:g} Hz",
            source=record.name,
            field="fs_hz",
        )
    att = record.attitude_urad
    with np.errstate(invalid="ignore"):
        peak = float(np.nanmax(np.abs(att - np.nanmean(att, axis=0))))
        pp = float(np.nanmax(np.nanmax(att, axis=0) - np.nanmin(att, axis=0)))
    if not peak <= MAX_ATTITUDE_URAD:
        raise UserError(
            f"{record.name}: attitude excursions of {peak:.3g} microrad, beyond the physical "
            f"scale (at most one turn, {MAX_ATTITUDE_URAD:.3g} microrad); check the units "
            "(the record is in microradians)",
            source=record.name,
            field="attitude",
        )
    if not pp >= MIN_ATTITUDE_URAD:
        raise UserError(
            f"{record.name}: peak-to-peak attitude {pp:.3g} microrad, below "
            f"{MIN_ATTITUDE_URAD:g} microrad: no signal to fit; check the units (the record "
            "is in microradians)",
            source=record.name,
            field="attitude",
        )
    return record


def record_for_fit(
    record: Record, *, window_text: str | None = None, fs_model_hz: float | None = None
) -> Record:
    """The part of `record` a fit uses: the ``START:END`` window `window_text` [s],
    resampled to the model's rate `fs_model_hz` [Hz] (anti-alias filtered), checked to
    resolve the steps and to lie within the physical scale (:func:`require_physical`)."""
    if window_text:
        record = window(record, *parse_window(window_text))
    require_physical(require_step_resolution(record))
    if fs_model_hz is not None and abs(record.fs_hz - fs_model_hz) > 1e-9 * fs_model_hz:
        record = resample(record, fs_model_hz)
    return require_step_resolution(record)
