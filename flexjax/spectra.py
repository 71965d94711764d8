"""Spectral estimates in JAX: drift removal, Welch PSD, cross-spectral densities.

Everything here is a pure, differentiable function of the signal. Frequency grids depend
only on static quantities (segment length and sample rate), so ``fs_hz`` and the segment
settings must be Python numbers (static under ``jax.jit``); the returned frequency arrays
are NumPy arrays.

Conventions, chosen to match SciPy exactly (``scipy.signal.welch`` / ``scipy.signal.csd``
with their defaults ``window="hann"``, ``detrend="constant"``, ``scaling="density"``,
``return_onesided=True``, ``average="mean"``):

- the Hann window is SciPy's "periodic" (DFT-even) one, ``0.5 - 0.5 cos(2 pi k / nperseg)``;
- segments start at multiples of ``nperseg - noverlap``; trailing samples that do not fill a
  segment are dropped;
- ``csd(x, y)`` averages ``conj(X) Y`` over segments, so ``S_xy = E[conj(X) Y]``;
- one-sided spectra double every bin except DC and (for even ``nperseg``) Nyquist.

Rigid-body drift (the paper removes it from simulations "by using a high-pass digital
filter with a very low cutoff frequency", Tadikonda 1997, Simulation Results) is removed
by [`remove_drift`][]: a least-squares polynomial trend, then a zero-phase FFT-domain
high-pass (see [`DriftSettings`][] for the defaults and why).
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np

__all__ = [
    "DriftSettings",
    "remove_polynomial",
    "highpass_fft",
    "remove_drift",
    "hann",
    "welch",
    "csd",
    "cross_spectral_matrix",
]


# --------------------------------------------------------------------------------------
# Drift removal
# --------------------------------------------------------------------------------------


class DriftSettings(eqx.Module):
    """How rigid-body drift is removed before spectra are taken.

    Two zero-phase steps, applied in this order:

    1. subtract the least-squares polynomial trend of degree ``degree`` over the whole
       record (``degree=2`` removes offset, a constant rate and a constant acceleration:
       the shape of rigid-body attitude drift under a constant residual torque);
    2. if ``cutoff_hz`` is not None, a zero-phase FFT-domain high-pass whose gain is 0
       below ``taper * cutoff_hz``, 1 above ``cutoff_hz``, and a raised cosine between.

    Defaults (``degree=2``, ``cutoff_hz=0.05``, ``taper=0.5``): the identification band is
    0.3-3 Hz and the lowest system mode (OP1) is near 0.2 Hz, so a 0.05 Hz cutoff is "very
    low" in the paper's sense (a factor 4 below every mode) while still removing the slow
    wander a polynomial leaves. The high-pass subtracts only content below ``cutoff_hz``
    (the removed part is band-limited by construction), so even though the FFT treats the
    record as periodic, nothing changes in the identification band; the polynomial step
    first takes out the large ramp so the removed low-frequency part stays small.
    """

    degree: int | None = eqx.field(static=True, default=2)
    """Degree of the polynomial trend removed (None: no polynomial step)."""
    cutoff_hz: float | None = eqx.field(static=True, default=0.05)
    """High-pass cutoff [Hz]: gain 1 at and above it (None: no FFT high-pass)."""
    taper: float = eqx.field(static=True, default=0.5)
    """Gain is 0 at and below ``taper * cutoff_hz`` [-], 0 <= taper < 1."""

    def __check_init__(self):
        if self.degree is not None and self.degree < 0:
            raise ValueError(f"DriftSettings.degree must be >= 0 or None, got {self.degree}")
        if self.cutoff_hz is not None and not self.cutoff_hz > 0:
            raise ValueError(f"DriftSettings.cutoff_hz must be > 0 or None, got {self.cutoff_hz}")
        if not 0 <= self.taper < 1:
            raise ValueError(f"DriftSettings.taper must be in [0, 1), got {self.taper}")


def _poly_basis(n: int, degree: int) -> np.ndarray:
    """Orthonormal basis (n, degree+1) of polynomials of degree <= ``degree`` on n samples."""
    u = np.linspace(-1.0, 1.0, n) if n > 1 else np.zeros(1)
    v = np.polynomial.legendre.legvander(u, degree)  # well conditioned on [-1, 1]
    q, _ = np.linalg.qr(v)
    return q


def remove_polynomial(x, degree: int = 2, *, axis: int = 0):
    """Subtract the least-squares polynomial trend of degree `degree` along `axis`.

    Exact projection onto the orthogonal complement of the polynomials (a fixed linear map of
    `x`, so differentiable and zero-phase).

    **Arguments:**

    - `x`: signal, any units, time along `axis`.
    - `degree`: degree of the trend (at most the number of samples minus one is used).
    - `axis`: the time axis.

    **Returns:**

    `x` less its trend, same shape and units.
    """
    x = jnp.asarray(x)
    x = jnp.moveaxis(x, axis, -1)
    n = x.shape[-1]
    q = jnp.asarray(_poly_basis(n, min(degree, n - 1)), dtype=x.dtype)
    y = x - (x @ q) @ q.T
    return jnp.moveaxis(y, -1, axis)


def _highpass_gain(f_hz: np.ndarray, cutoff_hz: float, taper: float) -> np.ndarray:
    f_lo = taper * cutoff_hz
    g = np.ones_like(f_hz)
    g[f_hz <= f_lo] = 0.0
    mid = (f_hz > f_lo) & (f_hz < cutoff_hz)
    g[mid] = 0.5 * (1.0 - np.cos(np.pi * (f_hz[mid] - f_lo) / (cutoff_hz - f_lo)))
    return g


def highpass_fft(x, fs_hz: float, cutoff_hz: float = 0.05, *, taper: float = 0.5, axis: int = 0):
    """Zero-phase FFT-domain high-pass along ``axis``.

    Gain (real, so no phase shift): 0 for f <= taper*cutoff_hz, 1 for f >= cutoff_hz, a raised
    cosine in between. The FFT treats the record as one period of a periodic signal; since the
    gain is 1 above ``cutoff_hz``, the filter only ever subtracts content below ``cutoff_hz``.

    **Arguments:**

    - `x`: signal, any units, time along `axis`.
    - `fs_hz`: sample rate [Hz] (static).
    - `cutoff_hz`: [Hz], gain 1 at and above.
    - `taper`: [-], gain 0 at and below ``taper * cutoff_hz``.
    - `axis`: the time axis.

    **Returns:**

    The filtered signal, same shape and units as `x`.
    """
    x = jnp.asarray(x)
    n = x.shape[axis]
    f = np.fft.rfftfreq(n, 1.0 / float(fs_hz))
    g = _highpass_gain(f, float(cutoff_hz), float(taper))
    shape = [1] * x.ndim
    shape[axis] = f.size
    xf = jnp.fft.rfft(x, axis=axis) * jnp.asarray(g.reshape(shape), dtype=x.dtype)
    return jnp.fft.irfft(xf, n=n, axis=axis)


def remove_drift(x, fs_hz: float, settings: DriftSettings | None = None, *, axis: int = 0):
    """Remove rigid-body drift: polynomial trend, then the FFT high-pass ([`DriftSettings`][]).

    **Arguments:**

    - `x`: attitude or any signal, time along `axis` (default 0: an (n, 3) attitude array).
    - `fs_hz`: sample rate [Hz] (static).
    - `settings`: [`DriftSettings`][] (default: degree 2, cutoff 0.05 Hz).
    - `axis`: the time axis.

    **Returns:**

    The signal without its drift, same shape and units as `x`.
    """
    s = DriftSettings() if settings is None else settings
    y = jnp.asarray(x)
    if s.degree is not None:
        y = remove_polynomial(y, s.degree, axis=axis)
    if s.cutoff_hz is not None:
        y = highpass_fft(y, fs_hz, s.cutoff_hz, taper=s.taper, axis=axis)
    return y


# --------------------------------------------------------------------------------------
# Welch estimates
# --------------------------------------------------------------------------------------


def hann(nperseg: int) -> np.ndarray:
    """SciPy's periodic Hann window, ``scipy.signal.get_window("hann", nperseg)``."""
    k = np.arange(nperseg)
    return 0.5 - 0.5 * np.cos(2.0 * np.pi * k / nperseg)


def _check_segments(n: int, nperseg: int, noverlap: int | None) -> tuple[int, int]:
    nperseg = int(nperseg)
    if nperseg < 1:
        raise ValueError(f"nperseg must be >= 1, got {nperseg}")
    if nperseg > n:
        raise ValueError(f"nperseg = {nperseg} is longer than the signal ({n} samples)")
    noverlap = nperseg // 2 if noverlap is None else int(noverlap)
    if not 0 <= noverlap < nperseg:
        raise ValueError(f"noverlap must satisfy 0 <= noverlap < nperseg, got {noverlap}")
    return nperseg, noverlap


def _segment_fft(
    x, fs_hz, nperseg, noverlap, *, window="hann", detrend="constant", scaling="density"
):
    """rFFT of windowed, detrended segments; x (..., n) -> (..., nseg, nf), and scale.

    The keyword options are [`welch`][]'s, with its defaults: [`csd`][] and
    [`cross_spectral_matrix`][] pass their ``**options`` on unchanged, so these defaults
    are theirs too.
    """
    n = x.shape[-1]
    nperseg, noverlap = _check_segments(n, nperseg, noverlap)
    step = nperseg - noverlap
    nseg = (n - noverlap) // step
    idx = np.arange(nseg)[:, None] * step + np.arange(nperseg)[None, :]
    seg = x[..., idx]  # (..., nseg, nperseg)
    if detrend == "constant":
        seg = seg - jnp.mean(seg, axis=-1, keepdims=True)
    elif detrend == "linear":
        seg = remove_polynomial(seg, 1, axis=-1)
    elif detrend not in (None, False, "none"):
        raise ValueError(f"detrend must be 'constant', 'linear' or None, got {detrend!r}")
    if isinstance(window, str):
        if window != "hann":
            raise ValueError(f"window must be 'hann' or an array, got {window!r}")
        win = hann(nperseg)
    else:
        win = np.asarray(window, dtype=float)
        if win.shape != (nperseg,):
            raise ValueError(f"window must have shape ({nperseg},), got {win.shape}")
    if scaling == "density":
        scale = 1.0 / (float(fs_hz) * np.sum(win**2))
    elif scaling == "spectrum":
        scale = 1.0 / np.sum(win) ** 2
    else:
        raise ValueError(f"scaling must be 'density' or 'spectrum', got {scaling!r}")
    xf = jnp.fft.rfft(seg * jnp.asarray(win, dtype=seg.dtype), axis=-1)
    one_sided = np.full(nperseg // 2 + 1, 2.0)
    one_sided[0] = 1.0
    if nperseg % 2 == 0:
        one_sided[-1] = 1.0
    f = np.fft.rfftfreq(nperseg, 1.0 / float(fs_hz))
    return f, xf, scale * one_sided


def welch(
    x,
    fs_hz: float,
    nperseg: int = 256,
    noverlap: int | None = None,
    *,
    window="hann",
    detrend="constant",
    scaling: str = "density",
    axis: int = -1,
):
    """Welch power spectral density, one-sided, equal to ``scipy.signal.welch``.

    **Arguments:**

    - `x`: real signal [u], time along `axis` (default -1, as in SciPy).
    - `fs_hz`: sample rate [Hz] (static).
    - `nperseg`: samples per segment; must not exceed the signal length.
    - `noverlap`: samples shared by consecutive segments (default ``nperseg // 2``).
    - `window`: ``"hann"`` (periodic) or an array of length `nperseg`.
    - `detrend`: ``"constant"`` (subtract each segment's mean), ``"linear"`` or None.
    - `scaling`: ``"density"`` [u^2/Hz] or ``"spectrum"`` [u^2].
    - `axis`: the time axis.

    **Returns:**

    ``(f_hz, pxx)``: NumPy frequencies (nperseg//2+1,) [Hz] and the PSD, the time axis
    `axis` replaced by frequency (as SciPy).
    """
    x = jnp.moveaxis(jnp.asarray(x), axis, -1)
    f, xf, scale = _segment_fft(
        x, fs_hz, nperseg, noverlap, window=window, detrend=detrend, scaling=scaling
    )
    p = jnp.mean(jnp.real(xf) ** 2 + jnp.imag(xf) ** 2, axis=-2)
    return f, jnp.moveaxis(p * jnp.asarray(scale, dtype=p.dtype), -1, axis)


def csd(
    x,
    y,
    fs_hz: float,
    nperseg: int = 256,
    noverlap: int | None = None,
    *,
    axis: int = -1,
    **options,
):
    """Welch cross-spectral density ``S_xy = E[conj(X) Y]``, equal to ``scipy.signal.csd``.

    **Arguments:**

    As [`welch`][], `options` being its keyword options `window`, `detrend` and `scaling`
    (same defaults); `x` and `y` must have the same shape.

    **Returns:**

    ``(f_hz, pxy)`` with ``pxy`` complex [u_x u_y / Hz].
    """
    x = jnp.moveaxis(jnp.asarray(x), axis, -1)
    y = jnp.moveaxis(jnp.asarray(y), axis, -1)
    if x.shape != y.shape:
        raise ValueError(f"csd: x and y must have the same shape, got {x.shape} and {y.shape}")
    f, xf, scale = _segment_fft(x, fs_hz, nperseg, noverlap, **options)
    _, yf, _ = _segment_fft(y, fs_hz, nperseg, noverlap, **options)
    p = jnp.mean(jnp.conj(xf) * yf, axis=-2)
    return f, jnp.moveaxis(p * jnp.asarray(scale, dtype=p.real.dtype), -1, axis)


def cross_spectral_matrix(
    x, fs_hz: float, nperseg: int = 256, noverlap: int | None = None, **options
):
    """Matrix of Welch cross-spectral densities of the columns of ``x``.

    **Arguments:**

    - `x`: (n, m) real signals, time along axis 0 (e.g. roll/pitch/yaw attitude).
    - the others: as [`welch`][], `options` being its keyword options `window`, `detrend`
      and `scaling` (same defaults); there is no `axis`.

    **Returns:**

    ``(f_hz, s)`` with ``s`` (nf, m, m) complex Hermitian,
    ``s[k, i, j] = csd(x[:, i], x[:, j])[1][k]``; the diagonal is the real PSD.
    """
    x = jnp.asarray(x)
    if x.ndim != 2:
        raise ValueError(f"cross_spectral_matrix: x must be (n, m), got shape {x.shape}")
    f, xf, scale = _segment_fft(x.T, fs_hz, nperseg, noverlap, **options)
    # xf: (m, nseg, nf) -> s[k, i, j] = mean_seg conj(X_i) X_j
    s = jnp.einsum("isk,jsk->kij", jnp.conj(xf), xf) / xf.shape[1]
    return f, s * jnp.asarray(scale, dtype=s.real.dtype)[:, None, None]
