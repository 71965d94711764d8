"""A fit problem: the record's spectra, the parameter space, the prior and the objective."""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp

import flexjax as fj

from .._errors import UserError
from ..loss import LossSettings, precompute
from ..objective import Objective, record_noise_scale
from ..parameters import ParameterSpace, parameter_space, read_values
from ..records import Record
from ._options import FitOptions


@dataclasses.dataclass
class FitProblem:
    """Everything a fit needs that does not change while it runs."""

    objective: Objective
    """The stacked residual (data over its noise scale, then the prior)."""
    space: ParameterSpace
    """The free parameters and their scaling."""
    record: Record
    """The record being fitted."""
    initial_values: dict[str, float]
    """The 13 values at the start point (``u = 0``)."""
    prior_values: dict[str, float]
    """The 13 values of the prior centre (the finite-element model)."""


def default_loss_settings(fs_hz: float) -> LossSettings:
    """The loss settings of a record at ``fs_hz``: Welch segments of 20.48 s."""
    return LossSettings(nperseg=int(round(2048 * fs_hz / 100.0)))


def build_problem(
    record: Record,
    base_nominal: fj.Spacecraft,
    opts: FitOptions,
    start_values: dict | None = None,
    settings: LossSettings | None = None,
) -> FitProblem:
    """The problem of fitting `record` with the model `base_nominal`.

    **Arguments:**

    - `record`: the attitude record; its angle must be `opts.theta_deg`.
    - `base_nominal`: the finite-element model, the prior centre.
    - `opts`: the fit's settings.
    - `start_values`: start values of some of the 13 parameters (default: the prior's).
    - `settings`: loss settings (default :func:`default_loss_settings`).

    **Raises:** [`identify.UserError`][] when the record does not match the settings.
    """
    if abs(record.theta_deg - opts.theta_deg) > 1e-6:
        raise UserError(
            f"{record.name}: the record was taken at theta = {record.theta_deg:g} deg, the fit asks "
            f"for --theta {opts.theta_deg:g}",
            source=record.name,
            field="theta_deg",
        )
    fs = record.fs_hz
    if settings is None:
        settings = default_loss_settings(fs)
    if record.n_samples < settings.nperseg:
        raise UserError(
            f"{record.name}: {record.n_samples} samples; the spectra need at least one Welch segment "
            f"of {settings.nperseg} samples ({settings.nperseg / fs:g} s)",
            source=record.name,
        )
    prior_values = read_values(base_nominal)
    space = parameter_space(base_nominal, opts.free, start=start_values)
    spectra = precompute(record.attitude_urad, fs, settings, sensor=record.sensor)
    s0 = record_noise_scale(record.attitude_urad, fs, settings, record.sensor)
    duration = opts.sim_duration_s or record.duration_s
    duration = max(duration, settings.nperseg / fs)
    n = space.n_free
    obj = Objective(
        space=space,
        spectra=spectra,
        theta0=jnp.array([math.radians(opts.theta_deg)]),
        prior_width=jnp.full(n, float(opts.prior_width)),
        u_prior=space.u_of(prior_values),
        noise_scale=jnp.asarray(s0),
        settings=settings,
        duration_s=float(duration),
        fs_hz=float(fs),
        model=opts.model,
        config=opts.solver,
    )
    return FitProblem(
        objective=obj,
        space=space,
        record=record,
        initial_values=space.as_dict(jnp.zeros(n)),
        prior_values=prior_values,
    )


def with_model(obj: Objective, model: str) -> Objective:
    """The same objective evaluated with another model (``linear`` or ``nonlinear``)."""
    fields = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
    return Objective(**{**fields, "model": model})
