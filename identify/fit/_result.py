"""The result of a fit and its files: ``fit.json`` and ``fitted_spacecraft.toml``."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import flexjax as fj

from .._io import write_json_atomic
from ..parameters import GOES8, ParameterSet, ParameterValues
from ._global import GlobalReport
from ._reports import Interruption, Iteration, WarmStartReport
from ._uncertainty import Uncertainty

SCHEMA = "identify.fit/4"

NULLS = (
    "fit.json is strict JSON (RFC 8259): a number that does not exist is null, never NaN or "
    "Infinity. standard_errors and relative_standard_errors are null for parameters held "
    "fixed (listed in 'fixed') and for every parameter when 'identifiability.error' says they "
    "could not be computed; a relative standard error is null when the fitted value is 0."
)


@dataclasses.dataclass
class FitResult:
    """What [`identify.fit.run_fit`][] returns. Parameter values are keyed by the names of
    ``parameter_set`` (GOES-8's :data:`identify.parameters.NAMES`: ``h_T1.x``,
    ``f_T1_hz``) in their units (modal coefficients [sqrt(kg) or sqrt(kg) m], frequency
    [Hz])."""

    theta_deg: float
    """Array angle [deg]."""
    record: str | None
    """The record's path."""
    model: str
    """Model of the main stage (``nonlinear`` or ``linear``)."""
    method: str
    """Optimiser of the main stage."""
    free: tuple[str, ...]
    """The free parameters."""
    parameters: ParameterValues
    """Fitted values (the best point found, when interrupted)."""
    initial_parameters: ParameterValues
    """Values at the start point."""
    prior_parameters: ParameterValues
    """Values of the prior centre (the finite-element model)."""
    uncertainty: Uncertainty
    """Standard errors and identifiability."""
    initial_misfit: float
    """Data misfit ``0.5 |r_data|^2`` at the start [-]."""
    final_misfit: float
    """Data misfit at ``parameters`` [-]."""
    converged: bool
    """A stopping criterion of convergence was met at a valid model."""
    stop_reason: str
    """Why the fit stopped."""
    interrupted: Interruption | None
    """How the fit was interrupted, ``None`` when it was not."""
    wall_s: float
    """Wall time of this run of the fit [s]."""
    prior_width: float
    """Prior standard deviation, in units of each parameter's scale."""
    sim_duration_s: float
    """Simulated length [s]."""
    history: tuple[Iteration, ...]
    """One entry per iteration of both stages."""
    warm_start: WarmStartReport | None = None
    """The linear warm stage's report."""
    global_search: GlobalReport | None = None
    """The global stage's report (:func:`identify.fit.global_search`)."""
    loss: str = "lines"
    """The data loss fitted: ``lines`` or ``welch``."""
    step_rate_hz: float | None = None
    """The record's step rate estimated from its lines [Hz]."""
    model_step_rate_hz: float | None = None
    """The rate the model stepped at [Hz] (the record's where they differ measurably)."""
    resumed: bool = False
    """This run continued from a checkpoint."""
    nonlinear_window_s: float | None = None
    """The window [s] over which the nonlinear model was integrated and then extended over
    ``sim_duration_s`` (:func:`flexjax.extended_response`); ``None``: integrated whole."""
    parameter_set: ParameterSet = GOES8
    """The identified parameters (:class:`identify.parameters.ParameterSet`): the names
    and order of ``parameters`` and of every nested block of ``fit.json``."""

    @property
    def loss_reduction(self) -> float:
        return self.initial_misfit / self.final_misfit if self.final_misfit > 0 else float("inf")

    @property
    def iterations(self) -> int:
        return sum(1 for h in self.history if h.iteration > 0)

    @property
    def iterations_by_stage(self) -> dict[str, int]:
        stages = sorted({h.stage for h in self.history})
        return {
            st: sum(1 for h in self.history if h.stage == st and h.iteration > 0) for st in stages
        }

    def to_json(self) -> dict[str, Any]:
        """The ``fit.json`` layout: nested parameters (``{"h_T1": [x, y, z], "f_T1_hz": f}``)."""
        unc = self.uncertainty
        models = (
            f"parameters, final_loss, standard_errors: the {self.model} model; warm_start: "
            "the linear fast path"
            if self.warm_start
            else f"all numbers from the {self.model} model"
        )
        values_to_nested = self.parameter_set.values_to_nested
        return {
            "schema": SCHEMA,
            "theta_deg": self.theta_deg,
            "record": self.record,
            "model": self.model,
            "method": self.method,
            "free": list(self.free),
            "fixed": list(unc.fixed),
            "parameters": values_to_nested(self.parameters),
            "initial_parameters": values_to_nested(self.initial_parameters),
            "prior_parameters": values_to_nested(self.prior_parameters),
            "standard_errors": values_to_nested(unc.standard_errors),
            "standard_errors_fisher": values_to_nested(unc.standard_errors_fisher),
            "standard_errors_method": unc.covariance.to_json(),
            "relative_standard_errors": unc.relative_standard_errors.to_json(),
            "identifiable": list(unc.identifiable),
            "not_identifiable": list(unc.not_identifiable),
            "prior_share": unc.prior_share.to_json(),
            "standard_errors_linearised": values_to_nested(unc.standard_errors_linearised)
            if unc.standard_errors_linearised
            else None,
            "profile_check": unc.profile.to_json(),
            "identifiability": {
                "combinations": [c.to_json() for c in unc.combinations],
                "residual_rms": unc.residual_rms,
                "noise_scale_prefit": unc.noise_scale_prefit,
                "noise_level_used": unc.noise_level_used,
                "error": unc.error,
            },
            "initial_loss": self.initial_misfit,
            "final_loss": self.final_misfit,
            "loss_reduction": self.loss_reduction,
            "iterations": self.iterations,
            "iterations_by_stage": self.iterations_by_stage,
            "wall_s": self.wall_s,
            "converged": self.converged,
            "stop_reason": self.stop_reason,
            "fit_quality": unc.fit_quality.to_json() if unc.fit_quality else None,
            "adequate": unc.adequate,
            "interrupted": self.interrupted.to_json() if self.interrupted else None,
            "resumed": self.resumed,
            "prior_width": self.prior_width,
            "warm_start": self.warm_start.to_json(self.parameter_set) if self.warm_start else None,
            "global_search": self.global_search.to_json() if self.global_search else None,
            "loss": self.loss,
            "step_rate_hz": self.step_rate_hz,
            "model_step_rate_hz": self.model_step_rate_hz,
            "models": models,
            "sim_duration_s": self.sim_duration_s,
            "nonlinear_window_s": self.nonlinear_window_s,
            "nulls": NULLS,
            "history": [h.to_json() for h in self.history],
        }

    def write(self, out_dir: Path, spacecraft: fj.Spacecraft) -> list[Path]:
        """Write ``fit.json`` and ``fitted_spacecraft.toml`` (the fitted model, loadable by
        ``identify simulate --params``) atomically into `out_dir`."""
        out_dir = Path(out_dir)
        write_json_atomic(out_dir / "fit.json", self.to_json())
        what = (
            "interrupted fit, best so far" if self.interrupted else f"{self.method}, {self.model}"
        )
        fj.save_spacecraft(
            out_dir / "fitted_spacecraft.toml",
            spacecraft,
            header=(
                f"Spacecraft fitted by identify fit ({what}) at theta = {self.theta_deg:g} deg\n"
                f"to {self.record}; data misfit {self.initial_misfit:.4g} -> "
                f"{self.final_misfit:.4g}.\nA spacecraft file: identify simulate and "
                "identify.spacecraft.load_model read it."
            ),
        )
        return [out_dir / "fit.json", out_dir / "fitted_spacecraft.toml"]
