"""Standard errors and identifiability at the end of a fit."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from ..parameters import NAMES, ParameterValues
from ._lm import jacobian
from ._problem import FitProblem
from ._profile import ProfileCheck, ProfileReport, ProfileRound, profile_factors

__all__ = [
    "Uncertainty",
    "CovarianceReport",
    "Combination",
    "FitQuality",
    "ProfileReport",
    "ProfileCheck",
    "ProfileRound",
    "uncertainty",
    "sandwich",
    "tail_probability_text",
]

RELATIVE_SE_IDENTIFIABLE = 0.1
"""A parameter is reported identifiable when its standard error (after the profile check)
is below 10 % of its value."""

ADEQUATE_TAIL_PROBABILITY = 0.01
"""A fit is adequate when at least 1 % of the noise draws give a misfit as large as its own."""


def tail_probability_text(quality: FitQuality) -> str:
    """The tail probability of a :class:`FitQuality`, ``"< 0.005"`` where no noise draw
    was as large as the misfit (the draws resolve it no further), else ``"0.03"``."""
    p = quality.tail_probability
    return f"< {p:.2g}" if quality.tail_probability_is_bound else f"{p:.2g}"


@dataclasses.dataclass(frozen=True)
class CovarianceReport:
    """How the covariance was estimated (``fit.json``'s ``standard_errors_method``)."""

    method: str | None
    """``sandwich``, ``fisher (noise-free record)``, or ``None`` where none was computed."""
    white_noise_rms_urad: tuple[float, ...] | None = None
    """The noise level per axis of the noise draws [microrad] (the loss's,
    :meth:`identify.losses.LineLoss.noise_draws`); ``None`` where none was computed."""
    draws: int | None = None
    """How many noise draws."""
    inflation: float | None = None
    """The factor the draws' covariance was scaled up by (the misfit over what noise gives,
    at least 1); ``None`` for a noise-free record."""
    equivalent_spread: ParameterValues | None = None
    """The global stage's spread of equally good end points per parameter [its unit]."""

    def to_json(self) -> dict[str, Any]:
        if self.white_noise_rms_urad is None:
            return {"method": self.method}
        return {
            "method": self.method,
            "white_noise_rms_urad": list(self.white_noise_rms_urad),
            "draws": self.draws,
            "inflation": self.inflation,
            "equivalent_spread": None
            if self.equivalent_spread is None
            else self.equivalent_spread.to_json(),
        }


@dataclasses.dataclass(frozen=True)
class Combination:
    """A singular direction of the scaled Jacobian: a parameter combination and how well
    the record determines it."""

    singular_value: float
    """Singular value of ``J / sigma`` [1/u unit]."""
    std_u: float | None
    """Standard deviation along the direction, ``1 / singular_value`` [u units] (``None``
    for a zero singular value)."""
    determined: bool
    """The record determines it to better than 0.1 u units."""
    loadings: ParameterValues
    """The largest components of the direction (at most four, above 0.05) by parameter."""

    def to_json(self) -> dict[str, Any]:
        return {
            "singular_value": self.singular_value,
            "std_u": self.std_u,
            "determined": self.determined,
            "loadings": self.loadings.to_json(),
        }


@dataclasses.dataclass(frozen=True)
class FitQuality:
    """The misfit against what noise alone gives at the fitted model."""

    misfit: float
    """The data misfit ``0.5 |r|^2`` [-]."""
    expected_misfit_from_noise: float
    """Its mean over the noise draws [-]."""
    ratio: float
    """``misfit / expected_misfit_from_noise`` [-]."""
    tail_probability: float
    """The share of draws at least as large, ``(k + 1) / (n + 1)``."""
    tail_probability_is_bound: bool
    """No draw was as large: the probability is at most ``1 / (n + 1)``, printed as ``<
    1/(n + 1)`` (:func:`tail_probability_text`)."""
    draws: int
    """How many noise draws."""

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class Uncertainty:
    """What :func:`uncertainty` returns. Parameters are named as in
    :data:`identify.parameters.NAMES`; a held (not free) parameter has no standard error
    (``None``) and is listed in ``fixed``."""

    standard_errors: ParameterValues
    """Standard error of each parameter [its unit] (Gauss-Newton sandwich)."""
    standard_errors_fisher: ParameterValues
    """``sigma^2 (J^T J + prior)^-1`` with independent residuals, for comparison."""
    relative_standard_errors: ParameterValues
    """Standard error over the fitted value's magnitude [-]."""
    identifiable: tuple[str, ...]
    """Free parameters whose relative standard error is below 10 %."""
    not_identifiable: tuple[str, ...]
    """Free parameters that are not."""
    fixed: tuple[str, ...]
    """Parameters held at their start values."""
    residual_rms: float
    """RMS of the data residuals at the optimum [-]."""
    noise_scale_prefit: float
    """The record's noise scale of one residual, from its two halves [-]."""
    noise_level_used: float
    """The residual noise level of the Fisher estimate [-]."""
    covariance: CovarianceReport
    """How the covariance was estimated (method, white-noise level per axis, draws, inflation)."""
    combinations: tuple[Combination, ...]
    """The singular directions of the scaled Jacobian: what the record determines."""
    standard_errors_linearised: ParameterValues = dataclasses.field(
        default_factory=lambda: ParameterValues.of({})
    )
    """The sandwich's standard errors before the profile check (:mod:`identify.fit._profile`)."""
    profile: ProfileReport = dataclasses.field(default_factory=ProfileReport)
    """The profile check per parameter tested: the factor its standard error was scaled by,
    and the rise of the objective at each offset against its quadratic approximation."""
    prior_share: ParameterValues = dataclasses.field(
        default_factory=lambda: ParameterValues.of({})
    )
    """The part of each free parameter's variance that comes from the prior, ``(H^-1 P
    H^-1)_ii / Cov(u)_ii`` (``P`` the prior's precision) [-]: 0 for a parameter the record
    determines alone, 1 for one it does not inform."""
    fit_quality: FitQuality | None = None
    """The misfit against what noise alone gives at the fitted model; ``None`` where there
    were no draws."""
    error: str | None = None
    """Why some of the above could not be computed (``None`` when all was)."""

    @property
    def adequate(self) -> bool | None:
        """The record is explained: its misfit is not above what noise gives in more than
        99 % of the draws (``None`` when that could not be computed)."""
        if not self.fit_quality:
            return None
        return bool(self.fit_quality.tail_probability >= ADEQUATE_TAIL_PROBABILITY)

    @classmethod
    def unavailable(cls, free, reason: str, names: tuple[str, ...] = NAMES) -> Uncertainty:
        none = ParameterValues.filled(names)
        return cls(
            standard_errors=none,
            standard_errors_fisher=none,
            relative_standard_errors=none,
            identifiable=(),
            not_identifiable=tuple(free),
            fixed=tuple(n for n in names if n not in free),
            residual_rms=math.nan,
            noise_scale_prefit=math.nan,
            noise_level_used=math.nan,
            covariance=CovarianceReport(method=None),
            combinations=(),
            error=reason,
        )


def sandwich(Hinv, cov_g, w2):
    """``(Cov(u), its prior part)`` from the inverse Gauss-Newton Hessian ``Hinv`` (n, n),
    the covariance of the data gradient under noise ``cov_g`` (n, n) and the prior
    variances ``w2`` (n,): ``Hinv (cov_g + P) Hinv`` and ``Hinv P Hinv``, ``P =
    diag(1 / w2)`` (:func:`uncertainty`)."""
    cov_prior = Hinv @ np.diag(1.0 / np.asarray(w2)) @ Hinv
    return Hinv @ cov_g @ Hinv + cov_prior, cov_prior


def uncertainty(
    problem: FitProblem,
    u,
    J_stacked=None,
    *,
    n_draws: int = 200,
    profile: bool = True,
    equivalent_spread: dict[str, float] | None = None,
    profile_batch: int = 1,
) -> Uncertainty:
    """Standard errors and the identifiability report at ``u``.

    The fit minimises ``Phi(u) = |r(u)|^2 / (2 s0^2) + |u - u0|^2 / (2 w^2)`` (data
    residuals ``r``, their pre-fit noise scale ``s0``, prior width ``w``, u units). To first
    order a noise perturbation ``dr`` of the residuals moves the optimum by
    ``-H^-1 J^T dr / s0^2``, ``H = J^T J / s0^2 + I / w^2`` (Gauss-Newton), and the prior
    pulls it by ``-H^-1 (u_true - u0) / w^2``; with ``u_true - u0`` drawn from the prior, the
    expected squared error of the estimate is

        Cov(u) = H^-1 (J^T Cov(r) J / s0^4 + I / w^2) H^-1,

    which is the posterior covariance ``H^-1`` when ``Cov(r) = s0^2 I``. A direction the
    record does not determine keeps the prior's width, one it does gets the spread that
    noise gives it.

    ``Cov(r)`` is the covariance of the residual vector under the record's noise, which is
    far from ``sigma^2 I``: the residuals of nine spectral blocks are correlated through the
    Hann window, the overlapping segments and the shared signals, and differ in level by
    orders of magnitude between peaks and the gaps between them. It is estimated by
    ``n_draws`` draws: the fitted model's output plus white noise of the record's level
    (:func:`identify.losses.white_noise_rms`: the record's spectrum above the structural
    modes minus the model's), compared with the model through the same loss. If the residual
    at the optimum is larger than those draws say noise makes it (a model error), ``Cov(r)``
    is scaled up by the ratio. Over noise seeds the spread of the fitted values matches these
    errors, where ``sigma^2 (J^T J)^-1`` is off by up to a few times
    (``benchmarks/recovery.py`` measures the coverage); that
    Fisher estimate is kept as ``standard_errors_fisher``. The singular vectors of
    ``J / sigma`` are the parameter combinations the record determines (standard deviation
    ``1/s`` in u units).

    With the line loss and ``profile``, every parameter that passes the 10 % test is then
    profiled (:mod:`identify.fit._profile`): where the objective rises more slowly or
    faster than this quadratic approximation says, its standard error is scaled to match.
    ``equivalent_spread`` (per free parameter, its unit: how far the global stage's end
    points that explain the record as well as the best lie from it) then sets a floor of
    half that distance. The errors before both are kept as ``standard_errors_linearised``.
    ``profile_batch``: rows of the profile's refit batches (the global stage's, to reuse
    its compilation).

    A numerical failure (a singular matrix, an SVD that does not converge) does not raise:
    the result says what could not be computed in ``error``.
    """
    try:
        with np.errstate(all="ignore"):
            return _uncertainty(
                problem, u, J_stacked, n_draws, profile, equivalent_spread, profile_batch
            )
    except (np.linalg.LinAlgError, FloatingPointError, ValueError) as e:
        return Uncertainty.unavailable(
            problem.space.free,
            f"standard errors not computed: {type(e).__name__}: {e}",
            problem.space.names,
        )


def _uncertainty(
    problem: FitProblem, u, J_stacked, n_draws, profile, equivalent_spread, profile_batch
) -> Uncertainty:
    obj = problem.objective
    space = problem.space
    n = space.n_free
    if J_stacked is None:
        J_stacked = np.asarray(jacobian(obj.stacked, u))
    if not np.all(np.isfinite(J_stacked)):
        raise FloatingPointError("the Jacobian at the optimum is not finite")
    s0 = float(obj.noise_scale)
    Jd = np.asarray(J_stacked)[:-n] * s0  # d r_data / du
    r, output, _, _ = obj.outputs(u)
    r = np.asarray(r)
    m = r.size
    w2 = np.asarray(obj.prior_width) ** 2
    H = Jd.T @ Jd / s0**2 + np.diag(1.0 / w2)
    Hinv = np.linalg.inv(H)

    # Fisher: sigma from the residual at the optimum or the record's half-vs-half
    # estimate, independent residuals.
    sigma2_fit = float(r @ r) / max(m - n, 1)
    sigma2 = max(sigma2_fit, s0**2, 1e-30)
    cov_fisher = np.linalg.inv(Jd.T @ Jd / sigma2 + np.diag(1.0 / w2))

    # The loss's own noise: the line loss's beside each harmonic, the Welch loss's white
    # noise above the structural modes.
    nd = obj.loss.noise_draws(output, problem.record.attitude_urad, n_draws)
    noise, draws = nd.white_noise_rms_urad, nd.residuals
    rss_noise = float(np.mean(np.sum(draws**2, axis=1)))
    quality = None
    if rss_noise > 1e-30:
        rss = np.sum(draws**2, axis=1)
        k = int(np.sum(rss >= float(r @ r)))
        quality = FitQuality(
            misfit=0.5 * float(r @ r),
            expected_misfit_from_noise=0.5 * rss_noise,
            ratio=float(r @ r) / rss_noise,
            tail_probability=float((k + 1) / (n_draws + 1)),
            # No draw as large: the draws resolve the probability no further than this.
            tail_probability_is_bound=k == 0,
            draws=n_draws,
        )
        inflation = max(1.0, float(r @ r) / rss_noise)
        g = (draws - draws.mean(axis=0)) @ Jd / s0**2  # gradient noise, (n_draws, n)
        cov_g = inflation * (g.T @ g) / (n_draws - 1)
        cov_u, cov_prior = sandwich(Hinv, cov_g, w2)
        method = "sandwich"
    else:  # a noise-free record: nothing to draw from
        inflation, cov_u, method = None, cov_fisher, "fisher (noise-free record)"
        cov_prior = cov_fisher @ np.diag(1.0 / w2) @ cov_fisher
    x_free = space.free_values(u)
    dxdu = np.abs(space.dx_du(x_free))
    se_u = np.sqrt(np.diag(cov_u))
    se_lin = se_u * dxdu
    profile_report = ProfileReport()
    factor = np.ones(n)
    if profile and obj.loss.profiled:
        cand = {
            nm: float(e_u)
            for nm, e_u, e, x in zip(space.free, se_u, se_lin, x_free)
            if x != 0 and e / abs(float(x)) < RELATIVE_SE_IDENTIFIABLE
        }
        pv = {nm: float(v) for nm, v in zip(space.free, np.diag(Hinv))}
        try:
            profile_report = profile_factors(problem, u, cand, pv, batch=profile_batch)
        except (np.linalg.LinAlgError, FloatingPointError, ValueError) as e:
            profile_report = ProfileReport(error=f"{type(e).__name__}: {e}")
        for i, nm in enumerate(space.free):
            check = profile_report.parameters.get(nm)
            if check is not None:
                factor[i] = check.factor
    se = se_lin * factor
    # Another end point of the global stage that explains the record as well (within two
    # units of chi-square) is within two standard errors.
    spread = equivalent_spread or {}
    se = np.maximum(se, 0.5 * np.array([float(spread.get(nm, 0.0)) for nm in space.free]))
    se_f = np.sqrt(np.diag(cov_fisher)) * dxdu
    se_all: dict[str, float | None] = {nm: None for nm in space.names}
    se_fisher = dict(se_all)
    se_linear = dict(se_all)
    rel = dict(se_all)
    for nm, e, el, ef, x in zip(space.free, se, se_lin, se_f, x_free):
        se_all[nm], se_linear[nm], se_fisher[nm] = float(e), float(el), float(ef)
        rel[nm] = float(e) / abs(float(x)) if x != 0 else math.inf
    _, sv, Vt = np.linalg.svd(Jd / math.sqrt(sigma2), full_matrices=False)
    combos = []
    for k in range(len(sv)):
        v = Vt[k]
        order = np.argsort(-np.abs(v))
        combos.append(
            Combination(
                singular_value=float(sv[k]),
                std_u=float(1.0 / sv[k]) if sv[k] > 0 else None,
                determined=bool(sv[k] > 0 and 1.0 / sv[k] < 0.1),
                loadings=ParameterValues.of(
                    {space.free[i]: float(v[i]) for i in order[:4] if abs(v[i]) > 0.05}
                ),
            )
        )
    share = np.diag(cov_prior) / np.maximum(np.diag(cov_u), 1e-300)
    prior_share = {nm: float(v) for nm, v in zip(space.free, share)}
    identifiable = tuple(nm for nm in space.free if rel[nm] < RELATIVE_SE_IDENTIFIABLE)
    return Uncertainty(
        standard_errors=ParameterValues.of(se_all),
        standard_errors_fisher=ParameterValues.of(se_fisher),
        relative_standard_errors=ParameterValues.of(rel),
        identifiable=identifiable,
        not_identifiable=tuple(nm for nm in space.free if nm not in identifiable),
        fixed=tuple(nm for nm in space.names if nm not in space.free),
        residual_rms=math.sqrt(sigma2_fit),
        noise_scale_prefit=s0,
        noise_level_used=math.sqrt(sigma2),
        covariance=CovarianceReport(
            method=method,
            white_noise_rms_urad=tuple(float(x) for x in noise),
            draws=n_draws,
            inflation=inflation,
            equivalent_spread=ParameterValues.of(spread) if spread else None,
        ),
        combinations=tuple(combos),
        prior_share=ParameterValues.of(prior_share),
        standard_errors_linearised=ParameterValues.of(se_linear),
        profile=profile_report,
        fit_quality=quality,
    )
