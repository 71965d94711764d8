"""The fit objective: PSD-matching residuals of a model against a record, plus a prior.

Stacked residual (what Levenberg-Marquardt minimises as ``0.5 |r|^2``):

    r(u) = [ r_data(u) / noise_scale ;  (u - u0) / prior_width ]

``r_data`` are the residuals of :func:`identify.loss.residuals` (log-PSD and coherency
differences over the band); ``noise_scale`` is their noise level estimated from the record
before the fit (:func:`record_noise_scale`), so the data term counts as a chi-square and the
prior (Gaussian, centred on the start, i.e. the finite-element values) only decides the
directions the record does not determine. The *data misfit* reported everywhere is
``0.5 |r_data|^2`` (the loss of the records issue), without the prior.
"""

from __future__ import annotations

import math

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import flexjax as fj

from .loss import LossSettings, RecordSpectra, precompute, residuals
from .parameters import ParameterSpace

MODELS = ("nonlinear", "linear")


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
    fs_hz: float = eqx.field(static=True)
    model: str = eqx.field(static=True, default="nonlinear")
    config: fj.SolverConfig = eqx.field(static=True, default_factory=fj.SolverConfig)

    def attitude_urad(self, u, *, forward_mode: bool = False):
        """Model attitude [microrad] (n, 3) and whether the model was valid and solved."""
        sc = self.space.spacecraft(u)
        valid = mass_matrix_ok(sc, self.theta0)
        if self.model == "linear":
            from flexjax import linear_steady_response

            att = linear_steady_response(
                sc, self.theta0, duration_s=self.duration_s, fs_hz=self.fs_hz
            ).attitude_urad
            ok = valid
        else:
            # None: the solver's default (forward mode for kvaerno5chord, reverse for others).
            adjoint = diffrax.ForwardMode() if forward_mode else None
            sim = fj.simulate(
                sc,
                self.theta0,
                duration_s=self.duration_s,
                fs_hz=self.fs_hz,
                config=self.config,
                adjoint=adjoint,
                throw=False,
            )
            att = sim.attitude_urad
            ok = valid & sim.ok
        ok = ok & jnp.all(jnp.isfinite(att))
        return jnp.where(ok, att, 0.0), ok

    @property
    def reverse_mode(self) -> bool:
        """Whether the model can be differentiated in reverse mode (the linear path and
        diffrax's solvers; the default nonlinear solver, kvaerno5chord, is forward only)."""
        return self.model == "linear" or not isinstance(
            fj.default_adjoint(self.config), diffrax.ForwardMode
        )

    def data_residuals(self, u, *, forward_mode: bool = False):
        att, ok = self.attitude_urad(u, forward_mode=forward_mode)
        r = residuals(att, self.spectra, self.fs_hz, self.settings)
        return r, ok

    def stacked(self, u, *, forward_mode: bool = False):
        r, ok = self.data_residuals(u, forward_mode=forward_mode)
        prior = (u - self.u_prior) / self.prior_width
        return jnp.concatenate([r / self.noise_scale, prior]), ok

    def data_misfit(self, u):
        r, ok = self.data_residuals(u)
        return 0.5 * jnp.sum(r**2), ok


def value_and_grad(obj: Objective, make_f, *, has_aux: bool = False):
    """``jax.value_and_grad`` of the scalar ``make_f(forward_mode)`` in reverse mode where
    ``obj``'s model allows it, else in forward mode (``jax.jacfwd``: one tangent per free
    parameter, at most 13, which costs about as much as reverse mode here)."""
    if obj.reverse_mode:
        return jax.value_and_grad(make_f(False), has_aux=has_aux)
    f = make_f(True)

    def vg(u):
        def with_value(u):
            out = f(u)
            return (out[0], out) if has_aux else (out, out)

        grad, out = jax.jacfwd(with_value, has_aux=True)(u)
        return out, grad

    return vg


def mass_matrix_ok(sc: fj.Spacecraft, theta0) -> jnp.ndarray:
    """True where the mass matrix is positive definite at ``theta0`` (physically valid)."""
    M = fj.mass_matrix(sc, theta0)
    return jnp.linalg.eigvalsh(M)[0] > 1e-9 * jnp.trace(M)


def record_noise_scale(
    rec_urad: np.ndarray, fs_hz: float, settings: LossSettings, sensor: str
) -> float:
    """RMS noise of one data residual, estimated from the record alone.

    The two halves of the record are compared through the same residuals: for a steady
    state they differ only by noise, disturbances and the stepping phase, the things the
    fit cannot explain either. Each half's spectra carry the noise of half the segments,
    so the RMS of the half-vs-half residual is divided by 2 (a difference of two estimates
    with twice the variance of the full record's). Returns at least 1e-6.
    """
    n = rec_urad.shape[0] // 2
    if n < settings.nperseg:
        return 1e-2
    a, b = rec_urad[:n], rec_urad[n : 2 * n]
    sb = precompute(b, fs_hz, settings, sensor=sensor)
    sa = precompute(a, fs_hz, settings, sensor=sensor)
    # compare a's spectra to b's: build a pseudo-"simulation" residual through the same code
    r = np.concatenate(
        [
            np.asarray(
                jnp.log(sa.psd + sb.floor[:, None]) - jnp.log(sb.psd + sb.floor[:, None])
            ).ravel()
            / math.sqrt(sa.psd.shape[1]),
        ]
    )
    if settings.cross_terms:
        d = np.asarray(sa.coherency - sb.coherency) * (
            settings.cross_weight / math.sqrt(sa.psd.shape[1])
        )
        r = np.concatenate([r, d.real.ravel(), d.imag.ravel()])
    return max(float(np.sqrt(np.mean(r**2))) / 2.0, 1e-6)
