"""Typed reports of a fit's stages: its iterations, the linear warm stage and an
interruption. Each converts to its ``fit.json`` block with ``to_json`` and back with
``from_json`` (the checkpoint holds the same blocks)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import ClassVar

from ..parameters import ParameterSet, ParameterValues


@dataclasses.dataclass(frozen=True)
class Iteration:
    """One entry of a fit's history: the state after an iteration of a stage (iteration
    0: the stage's start)."""

    iteration: int
    """Iterations completed in the stage."""
    objective: float
    """Data misfit plus the prior's term [-]."""
    data_misfit: float
    """``0.5 |r_data|^2`` [-]."""
    accepted: bool
    """The iteration's step was taken."""
    note: str
    """What the step did."""
    stage: str
    """``warm`` or ``main``."""
    model: str
    """The stage's model (``nonlinear``, ``linear``, ``frozen``)."""
    mu: float | None = None
    """Levenberg-Marquardt's damping after the step (``None`` at a start, and for the
    optax methods)."""

    def to_json(self) -> dict[str, object]:
        out: dict[str, object] = {
            "iteration": self.iteration,
            "objective": self.objective,
            "data_misfit": self.data_misfit,
            "accepted": self.accepted,
            "note": self.note,
        }
        if self.mu is not None:
            out["mu"] = self.mu
        out["stage"] = self.stage
        out["model"] = self.model
        return out

    @classmethod
    def from_json(cls, d: Mapping) -> Iteration:
        mu = d.get("mu")
        return cls(
            iteration=int(d["iteration"]),
            objective=_number(d["objective"]),
            data_misfit=_number(d["data_misfit"]),
            accepted=bool(d["accepted"]),
            note=str(d["note"]),
            stage=str(d.get("stage", "main")),
            model=str(d.get("model", "nonlinear")),
            mu=None if mu is None else float(mu),
        )


@dataclasses.dataclass(frozen=True)
class WarmStartReport:
    """The linear warm stage: where it ended and why."""

    parameters: ParameterValues
    """Its end point (every parameter of the set, in their units)."""
    data_misfit_linear_model: float
    """The data misfit of the linear model at its end point [-]."""
    iterations: int
    """Iterations it took."""
    stop_reason: str
    """Why it stopped."""
    final_mu: float
    """Levenberg-Marquardt's damping at its end (the main stage starts from 10 times it)."""
    model: ClassVar[str] = "linear"

    def to_json(self, pset: ParameterSet) -> dict[str, object]:
        return {
            "model": self.model,
            "parameters": pset.values_to_nested(self.parameters),
            "data_misfit_linear_model": self.data_misfit_linear_model,
            "iterations": self.iterations,
            "stop_reason": self.stop_reason,
            "final_mu": self.final_mu,
        }

    @classmethod
    def from_json(cls, d: Mapping, pset: ParameterSet) -> WarmStartReport:
        return cls(
            parameters=ParameterValues.of(pset.nested_to_values(d["parameters"], "warm_start")),
            data_misfit_linear_model=_number(d["data_misfit_linear_model"]),
            iterations=int(d["iterations"]),
            stop_reason=str(d["stop_reason"]),
            final_mu=float(d["final_mu"]),
        )


@dataclasses.dataclass(frozen=True)
class Interruption:
    """How a fit was interrupted."""

    signal: str
    """``SIGINT`` or ``SIGTERM``."""
    stage: str
    """The stage it was in: ``start`` (the start misfit), ``global``, ``warm``, ``main``."""
    model: str
    """That stage's model."""
    resumable: bool
    """A checkpoint was handed to ``on_checkpoint`` to continue from."""

    def to_json(self) -> dict[str, object]:
        return dataclasses.asdict(self)


def _number(x) -> float:
    """A JSON number, or ``null`` for a misfit that does not exist (NaN)."""
    return math.nan if x is None else float(x)
