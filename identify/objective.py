"""The fit objective: the residuals of a response model against a record, plus a prior.

Stacked residual (what Levenberg-Marquardt minimises as ``0.5 |r|^2``):

    r(u) = [ r_data(u) / noise_scale ;  (u - u0) / prior_width ]

``r_data`` are the residuals of the objective's loss (:mod:`identify.losses`): of the
line-spectrum loss (:class:`identify.losses.LineLoss`: the lines at the step harmonics,
already in units of their noise, ``noise_scale = 1``) or of the Welch loss
(:class:`identify.losses.WelchLoss`: log-PSD and coherency differences over the band,
``noise_scale`` their noise level estimated from the record before the fit,
:func:`identify.losses.record_noise_scale`), of the output of its response model
(:mod:`identify.models`: nonlinear, linear or frozen). Either way the data term counts as
a chi-square and the prior (Gaussian, centred on the start, i.e. the finite-element
values) only decides the directions the record does not determine. The *data misfit*
reported everywhere is ``0.5 |r_data|^2`` (the loss of the records issue), without the
prior.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

import flexjax as fj

from .losses import LineLoss, Loss, LossSettings, RecordLines, step_rate_of
from .models import MODELS, NonlinearModel, ResponseModel, mass_matrix_ok
from .parameters import ParameterSpace

__all__ = ["Objective", "MODELS", "value_and_grad", "mass_matrix_ok"]


class Objective(eqx.Module):
    """Residuals of the response ``model`` of ``space.spacecraft(u)`` against the record,
    through ``loss``."""

    space: ParameterSpace
    loss: Loss
    """The data loss fitted (:class:`identify.losses.LineLoss` or
    :class:`identify.losses.WelchLoss`): the record side, the residuals and their noise."""
    theta0: jnp.ndarray
    """Array angle [rad] (shape (1,))."""
    prior_width: jnp.ndarray
    """(n_free,) prior standard deviations in ``u`` units."""
    u_prior: jnp.ndarray
    """(n_free,) prior centre (the finite-element values) in ``u`` units."""
    settings: LossSettings
    """The record's Welch settings (the segment length of the figures' spectra and of the
    checkpoint's identity; the Welch loss's own)."""
    duration_s: float = eqx.field(static=True)
    """Simulated duration [s]."""
    fs_hz: float = eqx.field(static=True)
    model: ResponseModel = eqx.field(default_factory=NonlinearModel)
    """The response model (:mod:`identify.models`)."""
    config: fj.SolverConfig = eqx.field(static=True, default_factory=fj.SolverConfig)
    nonlinear_window_s: float | None = eqx.field(static=True, default=None)
    """Integrate the nonlinear model over this window [s] only and extend it over a longer
    ``duration_s`` (:func:`flexjax.extended_response`); ``None``: the whole duration."""
    line_loss: LineLoss | None = None
    """The record's line-spectrum loss: the data of the global search and of the profile
    check whichever loss is fitted (``loss`` itself when that is the line loss)."""

    @property
    def noise_scale(self) -> jnp.ndarray:
        """Noise level of one data residual [-] (the loss's)."""
        return self.loss.noise_scale

    @property
    def lines(self) -> RecordLines | None:
        """The record's lines at the step harmonics (``line_loss``'s), if computed."""
        return None if self.line_loss is None else self.line_loss.lines

    def attitude_urad(self, u, *, forward_mode: bool = False):
        """Model attitude [microrad] (n, 3) and whether the model was valid and solved."""
        return self.model.attitude_urad(self, u, forward_mode=forward_mode)

    @property
    def extended(self) -> bool:
        """Whether the model is integrated over a window and extended."""
        return self.model.extends(self)

    @property
    def theta_mean(self) -> jnp.ndarray:
        """The commanded array angle at the middle of the simulated record [rad], (1,)."""
        sc = self.space.base
        step = sum(a.motor.step for a in sc.articulated) / max(sc.n_joints, 1)
        return self.theta0 + 0.5 * self.duration_s * step_rate_of(sc) * step

    def model_output(self, u, *, forward_mode: bool = False):
        """``(output, attitude, ok)``: the model's output that the loss compares (its lines
        (K, 3) [microrad, complex] with the line loss, its attitude with the Welch loss), its
        attitude (N, 3) [microrad] (``None`` for the frozen model's lines, which need none)
        and whether the model was valid and solved."""
        return self.loss.model_output(self.model, self, u, forward_mode=forward_mode)

    def data_residuals(self, u, *, forward_mode: bool = False):
        out, _, ok = self.model_output(u, forward_mode=forward_mode)
        return self.loss.residuals(out), ok

    def stacked(self, u, *, forward_mode: bool = False):
        r, ok = self.data_residuals(u, forward_mode=forward_mode)
        prior = (u - self.u_prior) / self.prior_width
        return jnp.concatenate([r / self.noise_scale, prior]), ok

    @eqx.filter_jit
    def outputs(self, u):
        """``(r_data, output, attitude, ok)`` at ``u`` in one compiled call: the data
        residuals and :meth:`model_output`.

        Compiled whole, not run op by op: around the simulation the loss is hundreds of
        small operations (the lines' regression, the alignment), each compiled on its own
        the first time (dozens of compilations; ``benchmarks/compile.py`` lists them). The figures
        of a fit take the attitude from here too, so that the simulation is compiled once."""
        out, att, ok = self.model_output(u)
        return self.loss.residuals(out), out, att, ok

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
