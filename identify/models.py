"""The response models of a fit: the attitude (and the step-harmonic lines) of the
spacecraft ``obj.space.spacecraft(u)`` over the record, for an
:class:`identify.objective.Objective` ``obj``.

- :class:`NonlinearModel`: the stiff simulation (:func:`flexjax.simulate`, or over a
  window and extended, :func:`flexjax.extended_response`);
- :class:`LinearModel`: the exact linear fast path, following the array's turn
  (:func:`flexjax.linear_steady_response`);
- :class:`FrozenModel`: the linear model held at the record's mean array angle, whose
  lines come straight from its transfer function (:func:`identify.losses.linear_lines`):
  the global stage's and the profile check's model.

A model holds no data (the objective does); ``name`` is its name at the edges
(``FitOptions.model``, ``fit.json``, checkpoints; :func:`response_model` maps it back).
"""

from __future__ import annotations

from typing import ClassVar

import diffrax
import equinox as eqx
import jax.numpy as jnp

import flexjax as fj

from .losses import linear_lines, step_rate_of

__all__ = [
    "ResponseModel",
    "NonlinearModel",
    "LinearModel",
    "FrozenModel",
    "MODELS",
    "response_model",
    "mass_matrix_ok",
]


def mass_matrix_ok(sc: fj.Spacecraft, theta0) -> jnp.ndarray:
    """True where the mass matrix is positive definite at ``theta0`` (physically valid)."""
    return fj.is_positive_definite(fj.mass_matrix(sc, theta0))


class ResponseModel(eqx.Module):
    """A response model (module docstring). Subclasses define :meth:`response_urad`; the
    frozen model also its lines."""

    name: ClassVar[str]

    def response_urad(self, obj, sc: fj.Spacecraft, *, forward_mode: bool = False):
        """``(attitude (n, 3) [microrad], solved)`` of ``sc`` over ``obj``'s record."""
        raise NotImplementedError

    def attitude_urad(self, obj, u, *, forward_mode: bool = False):
        """Model attitude [microrad] (n, 3) at ``u`` and whether the model was valid (its
        mass matrix positive definite at ``obj.theta0``) and solved; zero where not."""
        sc = obj.space.spacecraft(u)
        valid = mass_matrix_ok(sc, obj.theta0)
        att, solved = self.response_urad(obj, sc, forward_mode=forward_mode)
        ok = valid if solved is None else valid & solved
        ok = ok & jnp.all(jnp.isfinite(att))
        return jnp.where(ok, att, 0.0), ok

    def lines_urad(self, obj, u, loss, *, forward_mode: bool = False):
        """``(lines (K, 3) [microrad, complex], attitude (n, 3) or None, ok)``: the model's
        lines at the harmonics of the line loss ``loss``
        (:class:`identify.losses.LineLoss`), from its attitude."""
        att, ok = self.attitude_urad(obj, u, forward_mode=forward_mode)
        m = loss.lines_of_attitude(att, step_rate_of(obj.space.base))
        return m, att, ok

    def extends(self, obj) -> bool:
        """Whether the model is integrated over a window and extended over the record."""
        return False


class NonlinearModel(ResponseModel):
    """The stiff simulation of the spacecraft, with ``obj.config`` (solver, tolerances)
    and, over a record longer than ``obj.nonlinear_window_s``, integrated over that window
    and extended (:func:`flexjax.extended_response`)."""

    name: ClassVar[str] = "nonlinear"

    def extends(self, obj) -> bool:
        w = obj.nonlinear_window_s
        return w is not None and obj.duration_s > w

    def response_urad(self, obj, sc, *, forward_mode: bool = False):
        # Forward mode: the solver's forward adjoint (the stage sensitivities for
        # kvaerno5chord). Reverse mode: the replaying adjoint for kvaerno5chord,
        # diffrax's checkpointed one for the others.
        adjoint = fj.default_adjoint(obj.config)
        if forward_mode and not isinstance(adjoint, diffrax.ForwardMode):
            adjoint = diffrax.ForwardMode()
        elif not forward_mode and isinstance(adjoint, diffrax.ForwardMode):
            adjoint = fj.ReplayAdjoint()
        kw = dict(fs_hz=obj.fs_hz, config=obj.config, adjoint=adjoint, throw=False)
        if self.extends(obj):
            sim = fj.extended_response(
                sc,
                obj.theta0,
                duration_s=obj.duration_s,
                window_s=obj.nonlinear_window_s,
                **kw,
            )
        else:
            sim = fj.simulate(sc, obj.theta0, duration_s=obj.duration_s, **kw)
        return sim.attitude_urad, sim.ok


def _linear_attitude(obj, sc, theta0, *, track_angle: bool):
    """The linear steady response's attitude [microrad] (n, 3) over ``obj``'s record."""
    return fj.linear_steady_response(
        sc, theta0, duration_s=obj.duration_s, fs_hz=obj.fs_hz, track_angle=track_angle
    ).attitude_urad


class LinearModel(ResponseModel):
    """The exact linear steady response, following the array's turn over the record
    (:func:`flexjax.linear_steady_response`, ``track_angle=True``)."""

    name: ClassVar[str] = "linear"

    def response_urad(self, obj, sc, *, forward_mode: bool = False):
        return _linear_attitude(obj, sc, obj.theta0, track_angle=True), None


class FrozenModel(ResponseModel):
    """The linear model held at the record's mean array angle (``obj.theta_mean``): its
    attitude from :func:`flexjax.linear_steady_response` (``track_angle=False``), its lines
    straight from its transfer function (:func:`identify.losses.linear_lines`, no time
    series)."""

    name: ClassVar[str] = "frozen"

    def response_urad(self, obj, sc, *, forward_mode: bool = False):
        return _linear_attitude(obj, sc, obj.theta_mean, track_angle=False), None

    def lines_urad(self, obj, u, loss, *, forward_mode: bool = False):
        sc = obj.space.spacecraft(u)
        m = linear_lines(sc, obj.theta_mean, loss.lines, loss.settings)
        ok = mass_matrix_ok(sc, obj.theta0) & jnp.all(jnp.isfinite(m))
        return jnp.where(ok, m, 0.0), None, ok


_BY_NAME: dict[str, type[ResponseModel]] = {
    c.name: c for c in (NonlinearModel, LinearModel, FrozenModel)
}
MODELS = tuple(_BY_NAME)
"""The response models' names at the edges (``FitOptions.model``): ``nonlinear``,
the stiff simulation; ``linear``, the exact linear fast path, following the array's turn;
``frozen``, the linear model held at the record's mean array angle, whose lines come
straight from its transfer function (the global stage's model; for studies of the fit
itself, the cheapest model)."""


def response_model(name: str) -> ResponseModel:
    """The response model of ``name`` (one of :data:`MODELS`).

    **Raises:** ValueError for another name."""
    try:
        return _BY_NAME[name]()
    except KeyError:
        raise ValueError(f"unknown model {name!r}; expected one of {tuple(MODELS)}") from None
