"""The angular displacement sensor (ADS): a high-pass filter, forward and inverse.

Tadikonda (1997), Comparison with Flight Data: "The ADS is a high-pass filter with a 2-Hz
cutoff. Hence, the flight data are corrected for the low-frequency attenuation by using the
inverse of the known ADS transfer function." The paper gives neither the order nor the
shape, so this module models the ADS as an ``order``-th order Butterworth high-pass,

    H(s) = s'^n / prod_k (s' - p_k),   s' = j f / f_c,   p_k = exp(j pi (2k + n - 1) / (2n)),

with ``|H(f)|^2 = (f/f_c)^(2n) / (1 + (f/f_c)^(2n))`` (so ``|H(f_c)| = 1/sqrt(2)``, -3 dB).

Why order 2 by default: an ADS senses the case's rotation relative to an inertial proof
mass (a fluid ring in the magnetohydrodynamic sensors of this class) held by a weak
restoring spring and damper, exactly as a seismometer senses ground displacement. The
relative displacement of such a mass-spring-damper obeys
``y/x = s^2 / (s^2 + 2 zeta w_c s + w_c^2)``: a second-order high-pass, flat (unit gain)
above the suspension frequency and falling as f^2 below it. With zeta = 1/sqrt(2) (the
maximally flat choice, and the one for which "cutoff" means the -3 dB point) that is the
2nd-order Butterworth. Other orders are available for sensitivity studies.

Filtering is done in the frequency domain with the rFFT: the record is treated as one
period of a periodic signal, which is exact for the periodic steady-state response to the
stepping (the case this project compares) and otherwise only affects the ends of a record.
The Nyquist bin of a real signal is real, so it gets the real part of the transfer function.

Inverse (the flight-data correction): ``1/H`` grows like ``(f_c/f)^n`` at low frequency and
is infinite at DC, so it is regularised below a floor frequency ``f_floor``:

    H_inv(f) = min(1, f/f_floor)^n / H(max(f, f_floor)),

exactly ``1/H(f)`` at and above the floor, continuous at the floor, and rolling off like
``f^n`` to 0 at DC below it. The gain never exceeds ``1/|H(f_floor)|`` (400 for order 2,
f_c = 2 Hz, f_floor = 0.1 Hz), so noise below the floor is not blown up, and the mean (which
the sensor removed anyway) stays removed.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "ADSModel",
    "ads_transfer",
    "ads_inverse_transfer",
    "ads_forward",
    "ads_inverse",
    "add_white_noise",
]


def _is_concrete_number(v) -> bool:
    return isinstance(v, int | float | np.floating | np.integer)


class ADSModel(eqx.Module):
    """Parameters of the ADS high-pass model (see the module docstring)."""

    cutoff_hz: float = 2.0
    """-3 dB cutoff frequency f_c [Hz] (paper: 2 Hz)."""
    order: int = eqx.field(static=True, default=2)
    """Butterworth order n [-] (default 2: inertial displacement sensor)."""
    floor_hz: float = 0.1
    """Below this frequency [Hz] the inverse is regularised (not inverted)."""

    def __check_init__(self):
        if not (isinstance(self.order, int) and self.order >= 1):
            raise ValueError(f"ADSModel.order must be an int >= 1, got {self.order!r}")
        for name in ("cutoff_hz", "floor_hz"):
            v = getattr(self, name)
            if _is_concrete_number(v) and not v > 0:
                raise ValueError(f"ADSModel.{name} must be > 0 [Hz], got {v!r}")

    def transfer(self, f_hz):
        """Complex transfer function H(f) [-] at frequencies ``f_hz`` [Hz]."""
        return ads_transfer(f_hz, self.cutoff_hz, self.order)

    def inverse_transfer(self, f_hz):
        """Regularised inverse H_inv(f) [-] at ``f_hz`` [Hz] (module docstring)."""
        return ads_inverse_transfer(f_hz, self.cutoff_hz, self.order, self.floor_hz)

    def forward(self, x, fs_hz: float, *, axis: int = 0):
        """True attitude -> raw ADS output; see [`ads_forward`][]."""
        return ads_forward(x, fs_hz, self, axis=axis)

    def inverse(self, y, fs_hz: float, *, axis: int = 0):
        """Raw ADS output -> corrected attitude; see [`ads_inverse`][]."""
        return ads_inverse(y, fs_hz, self, axis=axis)


def _butterworth_poles(order: int) -> np.ndarray:
    k = np.arange(1, order + 1)
    return np.exp(1j * np.pi * (2 * k + order - 1) / (2 * order))


def ads_transfer(f_hz, cutoff_hz=2.0, order: int = 2):
    """Butterworth high-pass transfer function H(f) [-] (complex).

    **Arguments:**

    - `f_hz`: frequencies [Hz], any shape (negative ones give ``conj(H(|f|))``).
    - `cutoff_hz`: -3 dB cutoff [Hz]; may be traced (differentiable).
    - `order`: filter order n (static).

    **Returns:**

    ``H(f)``, complex, with the shape of `f_hz`.
    """
    f = jnp.asarray(f_hz)
    s = 1j * f / cutoff_hz
    den = jnp.ones_like(s)
    for p in _butterworth_poles(int(order)):
        den = den * (s - p)
    return s**order / den


def ads_inverse_transfer(f_hz, cutoff_hz=2.0, order: int = 2, floor_hz=0.1):
    """Regularised inverse ``min(1, f/f_floor)^n / H(max(f, f_floor))`` [-] for f >= 0 [Hz]."""
    f = jnp.abs(jnp.asarray(f_hz))
    f_safe = jnp.maximum(f, floor_hz)  # no division by H(0) = 0, even in unused branches
    roll = jnp.minimum(1.0, f / floor_hz) ** order
    return roll / ads_transfer(f_safe, cutoff_hz, order)


def _apply_gain(x, fs_hz, gain_fn, axis):
    x = jnp.asarray(x)
    n = x.shape[axis]
    f = np.fft.rfftfreq(n, 1.0 / float(fs_hz))
    g = gain_fn(f)
    if n % 2 == 0:  # the Nyquist bin of a real signal is real
        g = g.at[-1].set(jnp.real(g[-1]))
    shape = [1] * x.ndim
    shape[axis] = f.size
    xf = jnp.fft.rfft(x, axis=axis) * g.reshape(shape)
    return jnp.fft.irfft(xf, n=n, axis=axis)


def ads_forward(x, fs_hz: float, model: ADSModel | None = None, *, axis: int = 0):
    """Apply the ADS to a true attitude history: the raw sensor output.

    **Arguments:**

    - `x`: true attitude, any units (microrad at the project's edges), uniformly sampled,
      time along `axis` (default 0: (n, 3) roll/pitch/yaw).
    - `fs_hz`: sample rate [Hz] (static).
    - `model`: [`ADSModel`][] (default 2 Hz, order 2).
    - `axis`: the time axis of `x`.

    **Returns:**

    The raw ADS output, same shape and units (periodic extension, module docstring).
    """
    m = ADSModel() if model is None else model
    return _apply_gain(x, fs_hz, m.transfer, axis)


def ads_inverse(y, fs_hz: float, model: ADSModel | None = None, *, axis: int = 0):
    """Correct raw ADS output with the regularised inverse transfer function.

    Exact inverse of [`ads_forward`][] at frequencies at or above ``model.floor_hz``;
    bounded (gain <= 1/|H(floor_hz)|) and rolling off to 0 at DC below it.

    **Arguments:**

    As [`ads_forward`][], with `y` the raw ADS output.

    **Returns:**

    The corrected attitude, same shape and units.
    """
    m = ADSModel() if model is None else model
    return _apply_gain(y, fs_hz, m.inverse_transfer, axis)


def add_white_noise(key_or_rng, x, sigma_urad):
    """Add zero-mean white Gaussian measurement noise of standard deviation `sigma_urad`.

    **Arguments:**

    - `key_or_rng`: a ``jax.random`` key (pure, differentiable in `x` and `sigma_urad`),
      or a ``numpy.random.Generator``, or an int seed for one.
    - `x`: signal [microrad] (any units, consistent with `sigma_urad`).
    - `sigma_urad`: noise standard deviation per sample [microrad].

    **Returns:**

    ``x + sigma_urad * n`` with ``n`` standard normal, the shape of `x` (a JAX array).
    """
    x = jnp.asarray(x)
    if isinstance(key_or_rng, int | np.integer):
        key_or_rng = np.random.default_rng(int(key_or_rng))
    if isinstance(key_or_rng, np.random.Generator):
        noise = jnp.asarray(key_or_rng.standard_normal(x.shape), dtype=x.dtype)
    else:
        noise = jax.random.normal(key_or_rng, x.shape, dtype=x.dtype)
    return x + sigma_urad * noise
