"""A joint fit across the records of a survey.

The records' residuals are fitted in one objective whose unknowns are, per free parameter,

- ``record``: one value per record (as the per-record fits);
- ``shared``: one value for every record (e.g. ``f_T1_hz``, if the T1 frequency does not
  move with the angle);
- ``fourier``: a Fourier series of order K in the array angle,
  ``c0 + sum_k (a_k cos k theta + b_k sin k theta)``, theta the record's angle.

With ``u_i`` the scaled unknowns of record ``i`` (:mod:`identify.parameters`) and ``g`` the
joint unknowns, ``u_i = A_i g`` is linear, so the joint Jacobian is ``J_i A_i`` for each
record's own 13-column Jacobian ``J_i``: the cost of an iteration is one Jacobian per record,
whatever the number of joint unknowns. The objective is

    0.5 sum_i |r_i(A_i g)|^2 + 0.5 |(g - g_prior) / w|^2

with each record's data residuals in units of their noise (:mod:`identify.objective`) and
the finite-element prior taken once per joint unknown (a series' constant term is centred on
the finite-element value, its harmonics on zero, each with the prior width of the
parameter). Levenberg-Marquardt minimises it, from the per-record fits (a shared value
starts at their inverse-variance mean, a series at their weighted least-squares series).

Standard errors are Gauss-Newton, ``(J^T J)^-1`` of the whole stacked residual, inflated by
the square root of the data misfit per degree of freedom where that exceeds one. Whether the
records accept the sharing is a likelihood-ratio test: twice the rise of the objective from
the per-record optima to the joint optimum is chi-square with as many degrees of freedom
as the sharing removed unknowns, if the shared model is right.

``f_T1_hz`` is scaled logarithmically (:mod:`identify.parameters`), so its series is one in
``ln f_T1``; it is reported as the series of ``ln(f_T1_hz / 1 Hz)``.
"""

from __future__ import annotations

import dataclasses
import math
import re
import time
from collections.abc import Mapping, Sequence
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._errors import FitFailed, UserError
from .._progress import ProgressMeter, silent
from ..fit._lm import LMState, lm_propose, lm_update
from ..fit._options import LMSettings, Stopping
from ..fit._steppers import LMStepper, StepInfo, gauss_newton_decrease, lm_note, lm_stop_reason
from ..parameters import F_SCALE, ParameterValues

_PARAMETER_NAME = re.compile(r"([^.]+\.)?((alpha|h)_[^.]+\.[xyz]|f_[^.]+_hz)")

KINDS = ("record", "shared", "fourier")


@dataclasses.dataclass(frozen=True)
class JointSpec:
    """Which parameters the records share.

    **Arguments:**

    - `shared`: parameters with one value for all records.
    - `fourier`: parameters expanded in a Fourier series of the array angle.
    - `order`: the series' order K (``2K + 1`` coefficients each).
    - `max_iter`, `ftol`, `gtol`: Levenberg-Marquardt's iteration limit, relative-decrease
      and gradient stops (:class:`identify.fit.Stopping`).
    """

    shared: tuple[str, ...] = ("f_T1_hz",)
    fourier: tuple[str, ...] = ()
    order: int = 1
    max_iter: int = 100
    ftol: float = 1e-6
    gtol: float = 1e-9

    def __post_init__(self):
        both = set(self.shared) & set(self.fourier)
        if both:
            raise UserError(
                f"`shared` and `fourier` both name {', '.join(sorted(both))}; "
                "a parameter is either shared or expanded",
                field="fourier",
            )
        for n in (*self.shared, *self.fourier):
            # Names of a parameter set (the set's own are checked by the joint fit).
            if not (isinstance(n, str) and _PARAMETER_NAME.fullmatch(n)):
                raise UserError(
                    f"joint fit: unknown parameter {n!r}; expected names such as h_T1.x or "
                    "f_T1_hz (identify.parameters)"
                )
        if not (isinstance(self.order, int) and self.order >= 0):
            raise UserError(f"`order` {self.order!r}: expected an integer >= 0", field="order")

    def kind(self, name: str) -> str:
        return "shared" if name in self.shared else "fourier" if name in self.fourier else "record"

    def describe(self) -> dict[str, object]:
        """The spec as ``joint.json`` holds it."""
        return {"shared": list(self.shared), "fourier": list(self.fourier), "order": self.order}


def fourier_basis(theta_deg, order: int) -> np.ndarray:
    """(n, 2K + 1) ``[1, cos theta, sin theta, ..., cos K theta, sin K theta]``."""
    t = np.radians(np.atleast_1d(np.asarray(theta_deg, dtype=float)))
    cols = [np.ones_like(t)]
    for k in range(1, order + 1):
        cols += [np.cos(k * t), np.sin(k * t)]
    return np.stack(cols, axis=-1)


def coefficient_names(order: int) -> list[str]:
    return ["c0"] + [f"{ab}{k}" for k in range(1, order + 1) for ab in ("cos", "sin")]


@dataclasses.dataclass(frozen=True)
class Estimate:
    """A joint unknown: its value and standard error (in its parameter's unit, or of the
    series of ``ln f`` for a frequency's series)."""

    value: float
    se: float

    def to_json(self) -> dict[str, float]:
        return {"value": self.value, "se": self.se}


@dataclasses.dataclass(frozen=True)
class JointCoefficient:
    """A shared or expanded parameter of the joint fit: one :class:`Estimate` (``shared``)
    or its Fourier series' coefficients (``fourier``: ``c0``, ``cos1``, ``sin1``, ...)."""

    name: str
    """The parameter (``ln_<name>`` for the series of a frequency's logarithm)."""
    kind: str
    """``shared`` or ``fourier``."""
    shared: Estimate | None = None
    series: tuple[tuple[str, Estimate], ...] = ()
    unit: str | None = None
    """``Hz`` for a shared frequency."""
    series_of: str | None = None
    """What a frequency's series expands (``ln(f_T1_hz / 1 Hz)``)."""

    def to_json(self) -> dict[str, object]:
        out: dict[str, object] = {"kind": self.kind}
        if self.series_of is not None:
            out["series_of"] = self.series_of
        if self.shared is not None:
            out.update(self.shared.to_json())
        if self.unit is not None:
            out["unit"] = self.unit
        out.update({c: e.to_json() for c, e in self.series})
        return out


@dataclasses.dataclass(frozen=True)
class JointRecord:
    """One record's parameters under the joint model."""

    record: str
    theta_deg: float
    """Its array angle [deg]."""
    values: ParameterValues
    """Every parameter of the set [its unit]."""
    standard_errors: ParameterValues
    """Their standard errors (``None`` for the held ones)."""

    def to_json(self) -> dict[str, object]:
        out: dict[str, object] = {"record": self.record, "theta_deg": self.theta_deg}
        for n, v in self.values.items():
            out[n] = v
            out[f"{n}_se"] = self.standard_errors[n]
        return out


@dataclasses.dataclass(frozen=True)
class JointCurve:
    """A shared or expanded parameter against the array angle, for the figures."""

    name: str
    kind: str
    theta_deg: tuple[float, ...]
    """Angles [deg], over the records' range."""
    value: tuple[float, ...]
    """The parameter [its unit] at each angle."""
    se: tuple[float, ...]
    """Its standard error."""

    def to_json(self) -> dict[str, object]:
        return {
            "kind": self.kind,
            "theta_deg": list(self.theta_deg),
            "value": list(self.value),
            "se": list(self.se),
        }


@dataclasses.dataclass(frozen=True)
class LikelihoodRatio:
    """The test of the sharing: twice the rise of the objective from the per-record optima
    to the joint optimum, chi-square with ``dof`` degrees of freedom if the sharing is
    right."""

    statistic: float
    dof: int
    """Unknowns the sharing removed."""
    tail_probability: float | None
    """``P(chi2(dof) > statistic)`` (``None`` when nothing was shared)."""
    what: ClassVar[str] = (
        "2 (joint objective - sum of the per-record objectives at their own fits); "
        "chi-square with dof degrees of freedom when the sharing is right. A small tail "
        "probability says the records do not accept it (too low a series order, a "
        "parameter that does move with the angle)."
    )

    def to_json(self) -> dict[str, object]:
        return {
            "statistic": self.statistic,
            "dof": self.dof,
            "tail_probability": self.tail_probability,
            "what": self.what,
        }


@dataclasses.dataclass(frozen=True)
class JointIteration:
    iteration: int
    objective: float
    accepted: bool | None = None
    """``None`` at the start."""

    def to_json(self) -> dict[str, object]:
        out: dict[str, object] = {"iteration": self.iteration, "objective": self.objective}
        if self.accepted is not None:
            out["accepted"] = self.accepted
        return out


@dataclasses.dataclass(frozen=True)
class JointResult:
    """What :func:`joint_fit` returns; :meth:`to_json` is ``joint.json``."""

    spec: JointSpec
    model: str
    """The records' model (``nonlinear``, ``linear``, ``frozen``)."""
    records: tuple[str, ...]
    theta_deg: tuple[float, ...]
    unknowns: int
    """Joint unknowns."""
    iterations: int
    """Accepted Levenberg-Marquardt steps."""
    converged: bool
    stop_reason: str
    objective_start: float
    objective: float
    """Data misfit plus prior at the joint optimum [-]."""
    data_misfit: float
    data_misfit_by_record: tuple[float, ...]
    residuals: int
    """Data residuals of all records."""
    se_inflation: float
    """The standard errors' inflation, ``max(1, sqrt(2 misfit / dof))``."""
    likelihood_ratio: LikelihoodRatio
    coefficients: tuple[JointCoefficient, ...]
    per_record: tuple[JointRecord, ...]
    curves: tuple[JointCurve, ...]
    history: tuple[JointIteration, ...]
    wall_s: float
    """Wall time of the joint fit [s]."""
    record_paths: tuple[str, ...] = ()
    """The records' files (set by the caller that read them)."""

    SCHEMA: ClassVar[str] = "identify.survey.joint/1"

    def curve(self, name: str) -> JointCurve | None:
        return next((c for c in self.curves if c.name == name), None)

    def to_json(self) -> dict[str, object]:
        doc: dict[str, object] = {
            "schema": self.SCHEMA,
            "spec": self.spec.describe(),
            "model": self.model,
            "records": list(self.records),
            "theta_deg": list(self.theta_deg),
            "unknowns": self.unknowns,
            "iterations": self.iterations,
            "converged": self.converged,
            "stop_reason": self.stop_reason,
            "objective_start": self.objective_start,
            "objective": self.objective,
            "data_misfit": self.data_misfit,
            "data_misfit_by_record": list(self.data_misfit_by_record),
            "residuals": self.residuals,
            "se_inflation": self.se_inflation,
            "likelihood_ratio": self.likelihood_ratio.to_json(),
            "coefficients": {c.name: c.to_json() for c in self.coefficients},
            "per_record": [r.to_json() for r in self.per_record],
            "curves": {c.name: c.to_json() for c in self.curves},
            "history": [h.to_json() for h in self.history],
            "wall_s": self.wall_s,
        }
        if self.record_paths:
            doc["record_paths"] = list(self.record_paths)
        return doc


@dataclasses.dataclass
class _Layout:
    """Where each record's scaled unknowns sit in the joint vector ``g``."""

    free: tuple[str, ...]
    kinds: dict[str, str]
    slices: dict[str, slice]
    A: np.ndarray  # (n_rec, n_free, n_g)
    n_g: int
    labels: list[tuple[str, str]]  # (parameter, coefficient or record index) per entry of g


def _layout(free, spec: JointSpec, theta_deg: np.ndarray) -> _Layout:
    n_rec = len(theta_deg)
    B = fourier_basis(theta_deg, spec.order)
    slices, labels, at = {}, [], 0
    kinds = {n: spec.kind(n) for n in free}
    for n in free:
        k = kinds[n]
        size = 1 if k == "shared" else B.shape[1] if k == "fourier" else n_rec
        slices[n] = slice(at, at + size)
        if k == "shared":
            labels.append((n, "shared"))
        elif k == "fourier":
            labels += [(n, c) for c in coefficient_names(spec.order)]
        else:
            labels += [(n, f"record{i}") for i in range(n_rec)]
        at += size
    A = np.zeros((n_rec, len(free), at))
    for j, n in enumerate(free):
        s = slices[n]
        if kinds[n] == "shared":
            A[:, j, s.start] = 1.0
        elif kinds[n] == "fourier":
            A[:, j, s] = B
        else:
            A[np.arange(n_rec), j, s.start + np.arange(n_rec)] = 1.0
    return _Layout(tuple(free), kinds, slices, A, at, labels)


@eqx.filter_jit
def _residual(obj, u):
    r, ok = obj.data_residuals(u, forward_mode=True)
    return r / obj.noise_scale, ok


@eqx.filter_jit
def _residual_and_jacobian(obj, u):
    def f(x):
        r, ok = obj.data_residuals(x, forward_mode=True)
        r = r / obj.noise_scale
        return r, (r, ok)

    J, (r, ok) = jax.jacfwd(f, has_aux=True)(u)
    return r, J, ok


def joint_fit(
    problems: Sequence,
    rows: Sequence[Mapping[str, object]],
    spec: JointSpec,
    *,
    progress: ProgressMeter = silent,
) -> JointResult:
    """Fit `problems` (one :class:`identify.fit.FitProblem` per record, all with the same
    free parameters, start and scales) jointly, from their per-record fits `rows`
    (:data:`identify.survey.COLUMNS`).

    **Returns:** the :class:`JointResult` (``to_json()``: ``joint.json``): the joint
    unknowns with standard errors (in the parameters' units), every record's parameters
    under the joint model, curves against the angle for the figures, the misfits and the
    likelihood-ratio test.

    **Raises:** [`identify.UserError`][] when the records cannot be fitted jointly (too
    few for the series, different parameter spaces); [`identify.FitFailed`][] when the
    model is invalid at the start.
    """
    t0 = time.perf_counter()
    n_rec = len(problems)
    if n_rec < 2:
        raise UserError(f"joint fit: needs at least 2 fitted records, got {n_rec}")
    space = problems[0].space
    for p in problems[1:]:
        if p.space.free != space.free or not (
            np.allclose(p.space.start, space.start) and np.allclose(p.space.scale, space.scale)
        ):
            raise UserError(
                f"joint fit: {p.record.name} has other free parameters or start values than "
                f"{problems[0].record.name}; a joint fit needs the same for every record"
            )
    free = space.free
    unknown = [n for n in (*spec.shared, *spec.fourier) if n not in space.names]
    if unknown:
        raise UserError(f"joint fit: unknown parameters {unknown}; expected names of {space.names}")
    n_coef = 2 * spec.order + 1
    if spec.fourier and n_rec < n_coef:
        raise UserError(
            f"joint fit: a Fourier series of order {spec.order} has {n_coef} coefficients; "
            f"{n_rec} records cannot determine it (lower `order`)",
            field="order",
        )
    theta = np.array([float(p.record.theta_deg) for p in problems])
    lay = _layout(free, spec, theta)
    obj0 = problems[0].objective
    u_prior = np.asarray(obj0.u_prior)
    w = np.asarray(obj0.prior_width)

    # Start: each record's own fit, then the shared values and series through them.
    U = np.stack([np.asarray(p.space.u_of(_values(r, space))) for p, r in zip(problems, rows)])
    dU = np.stack([_u_se(p.space, r) for p, r in zip(problems, rows)])
    g0 = np.zeros(lay.n_g)
    gp = np.zeros(lay.n_g)  # prior centre
    gw = np.zeros(lay.n_g)  # prior width
    for j, n in enumerate(free):
        s = lay.slices[n]
        wt = 1.0 / np.maximum(dU[:, j], 1e-12) ** 2
        gw[s] = w[j]
        if lay.kinds[n] == "record":
            g0[s], gp[s] = U[:, j], u_prior[j]
        elif lay.kinds[n] == "shared":
            g0[s], gp[s] = np.sum(wt * U[:, j]) / np.sum(wt), u_prior[j]
        else:
            B = fourier_basis(theta, spec.order)
            sw = np.sqrt(wt)
            g0[s] = np.linalg.lstsq(B * sw[:, None], U[:, j] * sw, rcond=None)[0]
            gp[s.start] = u_prior[j]

    objs = [p.objective for p in problems]

    def residual(g):
        rs, oks = [], []
        for i, o in enumerate(objs):
            r, ok = _residual(o, jnp.asarray(lay.A[i] @ g))
            rs.append(np.asarray(r))
            oks.append(bool(ok))
        return rs, all(oks)

    def residual_and_jacobian(g):
        rs, Js, oks = [], [], []
        for i, o in enumerate(objs):
            r, J, ok = _residual_and_jacobian(o, jnp.asarray(lay.A[i] @ g))
            rs.append(np.asarray(r))
            Js.append(np.asarray(J) @ lay.A[i])
            oks.append(bool(ok))
        return rs, Js, all(oks)

    def stack(rs, g):
        return np.concatenate([*rs, (g - gp) / gw])

    # The per-record optima, for the likelihood-ratio test.
    sep = [residual_at(o, U[i]) for i, o in enumerate(objs)]
    separate_data = sum(0.5 * float(r @ r) for r in sep)
    separate_prior = 0.5 * float(np.sum(((U - u_prior) / w) ** 2))

    progress.message(f"joint fit: {n_rec} records, {lay.n_g} unknowns ({_kinds_text(lay)})")
    rs, Js, ok = residual_and_jacobian(g0)
    if not ok:
        raise FitFailed("joint fit: the model is invalid at the start (the per-record fits)")
    prior_J = np.diag(1.0 / gw)

    def jacobian_at(accept, g):
        nonlocal rs
        if not bool(accept):
            return s.J
        rs, Js, _ = residual_and_jacobian(np.asarray(g))
        return jnp.asarray(np.vstack([*Js, prior_J]))

    # The fit's own Levenberg-Marquardt (identify.fit._lm), driven on the host: each
    # record's residual and Jacobian are separate compiled calls.
    R = stack(rs, g0)
    J0 = np.vstack([*Js, prior_J])
    s = LMState(
        u=jnp.asarray(g0),
        r=jnp.asarray(R),
        cost=jnp.asarray(0.5 * float(R @ R)),
        J=jnp.asarray(J0),
        mu=jnp.asarray(LMSettings().mu0),
        nu=jnp.asarray(2.0),
        ok=jnp.asarray(True),
        accepted=jnp.asarray(True),
        invalid_proposal=jnp.asarray(False),
        grad_norm=jnp.asarray(float(np.max(np.abs(J0.T @ R)))),
    )
    stopping = Stopping(max_iter=spec.max_iter, ftol=spec.ftol, gtol=spec.gtol)
    max_step = LMSettings().max_step
    cost0 = float(s.cost)
    info = _step_info(s, None)
    history = [JointIteration(0, cost0)]
    stop = "iteration limit"
    for it in range(1, spec.max_iter + 1):
        previous = info
        delta, pred = lm_propose(s, max_step)
        g_new = np.asarray(s.u + delta)
        rs_new, ok_new = residual(g_new)
        R_new = stack(rs_new, g_new)
        s = lm_update(s, delta, pred, jnp.asarray(R_new), jnp.asarray(ok_new), jacobian_at)
        info = _step_info(s, previous)
        history.append(JointIteration(it, float(info.objective), bool(info.accepted)))
        progress.update(
            it,
            spec.max_iter,
            f"joint fit: objective {info.objective:.6g} (start {cost0:.6g}), "
            f"mu {info.optimiser['mu']:.2g}; {info.note}",
        )
        reason = lm_stop_reason(info, previous, stopping)
        if reason:
            stop = reason
            break
    converged = stop.startswith(LMStepper.converging) and info.valid
    g, cost = np.asarray(s.u), float(s.cost)
    Jg = np.asarray(s.J)
    H = Jg.T @ Jg

    m_data = sum(r.size for r in rs)
    data_misfit = sum(0.5 * float(r @ r) for r in rs)
    dof = max(m_data - lay.n_g, 1)
    inflation = max(1.0, math.sqrt(2.0 * data_misfit / dof))
    C = np.linalg.inv(H) * inflation**2
    removed = n_rec * len(free) - lay.n_g
    lr = 2.0 * (cost - (separate_data + separate_prior))
    return JointResult(
        spec=spec,
        model=obj0.model.name,
        records=tuple(p.record.name for p in problems),
        theta_deg=tuple(theta.tolist()),
        unknowns=lay.n_g,
        iterations=sum(1 for h in history if h.accepted),
        converged=bool(converged),
        stop_reason=stop,
        objective_start=cost0,
        objective=cost,
        data_misfit=data_misfit,
        data_misfit_by_record=tuple(0.5 * float(r @ r) for r in rs),
        residuals=m_data,
        se_inflation=inflation,
        likelihood_ratio=LikelihoodRatio(
            statistic=lr,
            dof=removed,
            tail_probability=_chi2_sf(lr, removed) if removed > 0 else None,
        ),
        coefficients=_coefficients(lay, space, g, C, spec),
        per_record=_per_record(lay, space, g, C, problems),
        curves=_curves(lay, space, g, C, spec, theta),
        history=tuple(history),
        wall_s=time.perf_counter() - t0,
    )


def _step_info(s, previous):
    acc = bool(s.accepted)
    J, r = np.asarray(s.J), np.asarray(s.r)
    return StepInfo(
        u=np.asarray(s.u),
        objective=float(s.cost),
        data_misfit=math.nan,
        accepted=acc,
        valid=bool(s.ok),
        note=lm_note(acc, bool(s.invalid_proposal), previous is None),
        grad_norm=float(s.grad_norm),
        optimiser={"mu": float(s.mu), "nu": float(s.nu)},
        gauss_newton_decrease=gauss_newton_decrease(J, r) if bool(s.ok) else None,
    )


def residual_at(obj, u) -> np.ndarray:
    r, _ = _residual(obj, jnp.asarray(u))
    return np.asarray(r)


def _values(row, space) -> dict[str, float]:
    return {n: float(row[n]) for n in space.names}


def _u_se(space, row) -> np.ndarray:
    """Each free parameter's standard error in ``u`` units (1e3, no weight, when missing)."""
    x = np.array([float(row[n]) for n in space.free])
    d = space.dx_du(x)
    se = np.array([row.get(f"{n}_se") for n in space.free], dtype=object)
    out = np.full(len(space.free), 1e3)
    for j, s in enumerate(se):
        if isinstance(s, int | float) and math.isfinite(s) and s > 0:
            out[j] = s / abs(d[j])
    return out


def _to_value(space, j, u):
    """Parameter ``j``'s value [its unit] at scaled ``u`` and ``d value / d u``."""
    x0 = float(np.asarray(space.start)[space.free_index[j]])
    s = float(np.asarray(space.scale)[space.free_index[j]])
    if space.free[j] in space.pset.frequencies:
        v = x0 * np.exp(F_SCALE * u)
        return v, F_SCALE * v
    return x0 + s * u, s + 0.0 * u


def _joint_parameters(lay):
    """``(j, name, kind, slice of g)`` of the shared and expanded parameters."""
    for j, n in enumerate(lay.free):
        if lay.kinds[n] != "record":
            yield j, n, lay.kinds[n], lay.slices[n]


def _coefficients(lay, space, g, C, spec) -> tuple[JointCoefficient, ...]:
    out = []
    names = coefficient_names(spec.order)
    for j, n, k, s in _joint_parameters(lay):
        gg, se = g[s], np.sqrt(np.diag(C)[s])
        x0 = float(np.asarray(space.start)[space.free_index[j]])
        scale = float(np.asarray(space.scale)[space.free_index[j]])
        if n in space.pset.frequencies:
            if k == "shared":
                v, dv = _to_value(space, j, gg[0])
                est = Estimate(float(v), float(abs(dv) * se[0]))
                out.append(JointCoefficient(n, k, shared=est, unit="Hz"))
            else:
                c = F_SCALE * gg
                c[0] += math.log(x0)
                terms = tuple(
                    (cn, Estimate(float(cv), float(F_SCALE * sv))) for cn, cv, sv in zip(names, c, se)
                )
                out.append(
                    JointCoefficient(f"ln_{n}", k, series=terms, series_of=f"ln({n} / 1 Hz)")
                )
            continue
        if k == "shared":
            est = Estimate(x0 + scale * float(gg[0]), scale * float(se[0]))
            out.append(JointCoefficient(n, k, shared=est))
        else:
            vals = scale * gg
            vals[0] += x0
            terms = tuple(
                (cn, Estimate(float(cv), scale * float(sv))) for cn, cv, sv in zip(names, vals, se)
            )
            out.append(JointCoefficient(n, k, series=terms))
    return tuple(out)


def _per_record(lay, space, g, C, problems) -> tuple[JointRecord, ...]:
    rows = []
    for i, p in enumerate(problems):
        A = lay.A[i]
        u = A @ g
        cu = A @ C @ A.T
        values = dict(zip(space.names, np.asarray(space.values(jnp.asarray(u))).tolist()))
        se: dict[str, float | None] = {n: None for n in space.names}
        for j, n in enumerate(lay.free):
            v, dv = _to_value(space, j, u[j])
            values[n] = float(v)
            se[n] = float(abs(dv) * math.sqrt(max(cu[j, j], 0.0)))
        rows.append(
            JointRecord(
                record=p.record.name,
                theta_deg=float(p.record.theta_deg),
                values=ParameterValues.of(values),
                standard_errors=ParameterValues.of(se),
            )
        )
    return tuple(rows)


def _curves(lay, space, g, C, spec, theta) -> tuple[JointCurve, ...]:
    lo, hi = float(theta.min()), float(theta.max())
    grid = np.linspace(lo, hi, 181) if hi > lo else np.array([lo])
    B = fourier_basis(grid, spec.order)
    out = []
    for j, n, k, s in _joint_parameters(lay):
        Bk = np.ones((grid.size, 1)) if k == "shared" else B
        u = Bk @ g[s]
        su = np.sqrt(np.einsum("ij,jk,ik->i", Bk, C[s, s], Bk))
        v, dv = _to_value(space, j, u)
        out.append(
            JointCurve(
                name=n,
                kind=k,
                theta_deg=tuple(grid.tolist()),
                value=tuple(np.broadcast_to(np.asarray(v, dtype=float), grid.shape).tolist()),
                se=tuple((np.abs(dv) * su).tolist()),
            )
        )
    return tuple(out)


def _kinds_text(lay) -> str:
    by = {k: [n for n in lay.free if lay.kinds[n] == k] for k in KINDS}
    return "; ".join(f"{k}: {', '.join(v)}" for k, v in by.items() if v)


def _chi2_sf(x: float, dof: int) -> float:
    from scipy.stats import chi2

    return float(chi2.sf(max(x, 0.0), dof))
