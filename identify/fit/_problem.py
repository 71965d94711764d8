"""A fit problem: the record's spectra, the parameter space, the prior and the objective."""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
import numpy as np

import flexjax as fj

from .._errors import ResourceError, UserError
from ..losses import LineLoss, LineSettings, Loss, LossSettings, WelchLoss, step_rate_of
from ..models import ResponseModel, response_model
from ..objective import Objective
from ..parameters import ParameterSpace, parameter_set_of, parameter_space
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
    """The values of the parameter set at the start point (``u = 0``)."""
    prior_values: dict[str, float]
    """The values of the parameter set at the prior centre (the finite-element model)."""


STEP_RATE_TOLERANCE = 2e-5
"""Relative difference between the record's estimated step rate and the model's above which
the model is made to step at the record's rate. The estimate scatters by about 1e-6 over
noise seeds on an 80-s record; a rate 2e-5 off moves the fifth harmonic's phase by 0.04 rad
over that record."""


def default_loss_settings(fs_hz: float) -> LossSettings:
    """The loss settings of a record at ``fs_hz``: Welch segments of 20.48 s."""
    return LossSettings(nperseg=int(round(2048 * fs_hz / 100.0)))


def prior_widths(space, prior_values, width: float) -> np.ndarray:
    """(n_free,) the prior's standard deviations in ``u`` units: ``width`` times
    :func:`identify.parameters.prior_scale` of the prior centre."""
    idx = list(space.free_index)
    unit = space.pset.prior_scale(prior_values)[idx]
    is_f = space.pset.is_frequency(space.free)
    return float(width) * np.where(is_f, 1.0, unit / np.asarray(space.scale)[idx])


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
    - `start_values`: start values of some of the set's parameters (default: the prior's).
    - `settings`: loss settings (default :func:`default_loss_settings`).

    **Raises:** [`identify.UserError`][] when the record does not match the settings.
    """
    if abs(record.theta_deg - opts.theta_deg) > 1e-6:
        raise UserError(
            f"{record.name}: the record was taken at theta = {record.theta_deg:g} deg, the fit asks "
            f"for `theta_deg` {opts.theta_deg:g}",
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
    lines = None
    if opts.loss == "lines" or opts.global_search.enabled:
        lines = LineLoss.of_record(
            record.attitude_urad,
            fs,
            step_rate_of(base_nominal),
            LineSettings(),
            sensor=record.sensor,
        )
        # The model steps at the record's rate where it differs measurably from the
        # model's (a flight motor's need not be the nominal).
        rate = float(lines.lines.step_rate_hz)
        if abs(rate / step_rate_of(base_nominal) - 1.0) > STEP_RATE_TOLERANCE:
            base_nominal = with_step_rate(base_nominal, rate)
    # FitOptions.loss names the loss; here it becomes the loss object.
    loss: Loss
    if opts.loss == "lines":
        loss = lines
    else:
        loss = WelchLoss.of_record(record.attitude_urad, fs, settings, record.sensor)
    pset = parameter_set_of(base_nominal)
    prior_values = pset.read_values(base_nominal)
    space = parameter_space(base_nominal, opts.free, start=start_values, pset=pset)
    duration = opts.sim_duration_s or record.duration_s
    duration = max(duration, settings.nperseg / fs)
    if opts.model == "nonlinear":
        _check_solver_steps(base_nominal, opts, float(duration))
    n = space.n_free
    obj = Objective(
        space=space,
        loss=loss,
        theta0=jnp.array([math.radians(opts.theta_deg)] * base_nominal.n_joints),
        prior_width=jnp.asarray(prior_widths(space, prior_values, opts.prior_width)),
        u_prior=space.u_of(prior_values),
        settings=settings,
        duration_s=float(duration),
        fs_hz=float(fs),
        model=response_model(opts.model),
        config=opts.solver,
        nonlinear_window_s=opts.nonlinear_window_s,
        line_loss=lines,
    )
    return FitProblem(
        objective=obj,
        space=space,
        record=record,
        initial_values=space.as_dict(jnp.zeros(n)),
        prior_values=prior_values,
    )


def _check_solver_steps(sc: fj.Spacecraft, opts: FitOptions, duration_s: float) -> None:
    """Refuse a nonlinear fit whose every simulation would take more solver steps than
    :data:`identify.resources.MAX_SOLVER_STEPS` (a spacecraft file whose fastest mode or
    motor is far beyond a spacecraft's): each iteration simulates the record once, so the
    fit would not end in any useful time.

    **Raises:** [`identify.ResourceError`][] with the estimate and what to change."""
    from ..resources import MAX_SOLVER_STEPS, fastest_motion_hz, solver_steps

    window = opts.nonlinear_window_s
    integrated = min(duration_s, window) if window else duration_s
    steps = solver_steps(sc, integrated, opts.solver.rtol)
    if not steps <= MAX_SOLVER_STEPS:
        raise ResourceError(
            f"one simulation of the nonlinear model ({integrated:g} s integrated) needs about "
            f"{steps:.3g} solver steps, more than the limit of {MAX_SOLVER_STEPS:.3g}: the "
            f"spacecraft's fastest motion is at {fastest_motion_hz(sc):.3g} Hz; check the "
            "spacecraft file's modes and motors, or fit with `model` linear",
            field="model",
        )


def with_step_rate(sc: fj.Spacecraft, rate_hz: float) -> fj.Spacecraft:
    """``sc`` with every motor stepping at ``rate_hz`` [Hz]."""
    apps = tuple(
        dataclasses.replace(a, motor=dataclasses.replace(a.motor, period=1.0 / rate_hz))
        if a.articulated
        else a
        for a in sc.appendages
    )
    return dataclasses.replace(sc, appendages=apps)


def with_model(obj: Objective, model: ResponseModel, *, loss: Loss | None = None) -> Objective:
    """The same objective evaluated with another response model (:mod:`identify.models`)
    and, if given, another loss (:mod:`identify.losses`; e.g. ``obj.line_loss``, for the
    global stage and the profile check). Each loss carries its own noise scale."""
    return dataclasses.replace(obj, model=model, **({} if loss is None else {"loss": loss}))
