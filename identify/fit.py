"""``identify fit``: the identification loop, its checkpoints and its results.

Minimises the stacked residual of :mod:`identify.objective` (data misfit over the record's
noise level, plus the prior toward the finite-element values) with

- ``lm`` (default): Levenberg-Marquardt with forward-mode Jacobians through diffrax
  (13 tangents in one pass); converges in a few iterations on this small, smooth problem;
- ``lbfgs``: optax L-BFGS with a zoom line search on ``0.5 |r|^2`` (reverse-mode gradients);
- ``adam``: optax Adam (clipped), for comparison.

After every iteration the state is written atomically to ``checkpoint.json`` in the output
folder; ``resume=True`` continues from it. An interrupted fit still writes its best
parameters so far.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import flexjax as fj
from flexjax._spacecraft_file import write_text_atomic

from ._errors import UserError
from .lm import lm_init, lm_step
from .loss import LossSettings, precompute
from .objective import Objective, mass_matrix_ok, record_noise_scale, value_and_grad
from .parameters import NAMES, ParameterSpace, parameter_space, read_values, values_to_nested
from .records import Record

METHODS = ("lm", "lbfgs", "adam")


@dataclasses.dataclass
class FitOptions:
    theta_deg: float
    free: tuple[str, ...] = NAMES
    method: str = "lm"
    model: str = "nonlinear"
    max_iter: int = 25
    ftol: float = 1e-4
    """Stop when the relative decrease of the objective over an accepted step is below this."""
    gtol: float = 1e-6
    """Stop when the largest gradient component (u units) is below this."""
    prior_width: float = 1.0
    """Prior standard deviation in units of the parameter scale (see identify.parameters)."""
    sim_duration_s: float | None = None
    learning_rate: float = 0.05
    warm_start: str = "linear"
    """``linear``: first fit with the exact linear fast path (milliseconds a loss), then
    refine with ``model``; ``none``: fit with ``model`` from the start."""
    warm_max_iter: int = 60
    max_step: float = 1.0
    """LM step cap (max-norm, in scaled units)."""
    starts: int = 1
    seed: int = 0
    solver: fj.SolverConfig = dataclasses.field(default_factory=fj.SolverConfig)


@dataclasses.dataclass
class FitProblem:
    objective: Objective
    space: ParameterSpace
    record: Record
    initial_values: dict
    prior_values: dict


def build_problem(
    record: Record,
    base_nominal: fj.Spacecraft,
    opts: FitOptions,
    start_values: dict | None = None,
    settings: LossSettings | None = None,
) -> FitProblem:
    """Everything the loop needs: parameter space, record spectra, noise level, prior."""
    if abs(record.theta_deg - opts.theta_deg) > 1e-6:
        raise UserError(
            f"{record.name}: the record was taken at theta = {record.theta_deg:g} deg, the fit asks "
            f"for --theta {opts.theta_deg:g}"
        )
    fs = record.fs_hz
    if settings is None:
        settings = LossSettings(nperseg=int(round(2048 * fs / 100.0)))
    if record.n_samples < settings.nperseg:
        raise UserError(
            f"{record.name}: {record.n_samples} samples; the spectra need at least one Welch segment "
            f"of {settings.nperseg} samples ({settings.nperseg / fs:g} s)"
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


# ------------------------------------------------------------------------------------
# Checkpoints


def _ckpt_path(out_dir: Path) -> Path:
    return out_dir / "checkpoint.json"


def write_json_atomic(path: Path, obj) -> None:
    write_text_atomic(path, json.dumps(obj, indent=2) + "\n")


def _key(problem: FitProblem, opts: FitOptions) -> dict:
    return {
        "record": str(problem.record.path),
        "theta_deg": opts.theta_deg,
        "free": list(opts.free),
        "method": opts.method,
        "model": opts.model,
        "prior_width": opts.prior_width,
        "warm_start": opts.warm_start,
    }


# ------------------------------------------------------------------------------------
# The loop


class Progress:
    """One line per iteration on stderr: a bar, the data misfit and its reduction."""

    def __init__(self, total: int, stream=sys.stderr, enabled: bool = True):
        self.total, self.stream, self.enabled = total, stream, enabled
        self.t0 = time.perf_counter()

    def __call__(self, it: int, misfit: float, start: float, note: str = ""):
        if not self.enabled:
            return
        width = 20
        k = min(width, round(width * it / max(self.total, 1)))
        ratio = start / misfit if misfit > 0 else float("inf")
        print(
            f"[{'#' * k}{'.' * (width - k)}] iter {it:3d}/{self.total}  misfit {misfit:.4e}  "
            f"(/{ratio:.3g} of start)  {time.perf_counter() - self.t0:6.1f} s  {note}",
            file=self.stream,
            flush=True,
        )


def run_fit(
    problem: FitProblem,
    opts: FitOptions,
    out_dir: Path,
    *,
    resume: bool = False,
    progress: Callable | None = None,
) -> dict:
    """Run the fit; returns the ``fit.json`` dict (also written, with the checkpoint)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    obj = problem.objective
    n = problem.space.n_free
    t_start = time.perf_counter()
    ckpt = None
    if resume and _ckpt_path(out_dir).exists():
        try:
            ckpt = json.loads(_ckpt_path(out_dir).read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise UserError(f"{_ckpt_path(out_dir)}: unreadable checkpoint ({e})") from None
        if ckpt.get("key") != _key(problem, opts):
            raise UserError(
                f"{_ckpt_path(out_dir)}: the checkpoint is of another fit "
                f"({ckpt.get('key')}); use another --out or drop --resume"
            )
    u0 = jnp.zeros(n)
    misfit0 = ckpt["initial_loss"] if ckpt else float(obj.data_misfit(u0)[0])
    history = ckpt["history"] if ckpt else []
    it0 = ckpt["iteration"] if ckpt else 0
    u = jnp.asarray(ckpt["best_u"]) if ckpt else u0
    progress = progress or Progress(opts.max_iter)
    converged, reason = False, "iteration limit"
    state_extra: dict = {}
    best_u, best_cost = u, float("inf")
    try:
        if opts.method == "lm":
            stage = ckpt.get("stage", "main") if ckpt else None

            def stage_loop(o, u, it, n, name, ck, **kw):
                return _lm_loop(
                    o, u, it, n, opts, history, misfit0, progress, out_dir, problem, name, ck, **kw
                )

            if opts.starts > 1 and not ckpt:
                u, state_extra["multistart"] = multistart(obj, opts)
                progress(
                    0,
                    float(obj.data_misfit(u)[0]),
                    misfit0,
                    f"best of {opts.starts} starts: start {state_extra['multistart']['best']}",
                )
            if opts.warm_start == "linear" and opts.model != "linear" and stage != "main":
                lin = with_model(obj, "linear")
                warm_ck = ckpt if stage == "warm" else None
                u, _, s_warm, wreason = stage_loop(
                    lin, u, it0 if warm_ck else 0, opts.warm_max_iter, "warm", warm_ck
                )
                warm = {
                    "model": "linear",
                    "parameters": values_to_nested(problem.space.as_dict(u)),
                    "data_misfit_linear_model": float(lin.data_misfit(u)[0]),
                    "iterations": sum(1 for h in history if h.get("stage") == "warm") - 1,
                    "stop_reason": wreason,
                    "final_mu": float(s_warm.mu),
                }
                state_extra["warm_start"] = warm
                ckpt = None
                it0 = 0
            elif ckpt and "warm_start" in ckpt:
                state_extra["warm_start"] = ckpt["warm_start"]
            # Start the main stage with the damping the warm start ended with: it is already
            # near the optimum, and a large damping would crawl along the weak directions.
            mu0 = (
                10 * state_extra["warm_start"]["final_mu"] if "warm_start" in state_extra else 1e-3
            )
            best_u, best_cost, s_last, reason = stage_loop(
                obj,
                u,
                it0,
                opts.max_iter,
                "main",
                ckpt,
                warm=state_extra.get("warm_start"),
                mu0=mu0,
            )
            converged = reason.startswith(("relative", "gradient", "no further"))
            state_extra["J"] = np.asarray(s_last.J)
        else:
            best_u, best_cost, it, converged, reason = _optax_loop(
                problem, opts, out_dir, u, it0, history, misfit0, progress
            )
    except KeyboardInterrupt:
        reason = "interrupted"
        _save_ckpt(out_dir, problem, opts, len(history), best_u, best_u, best_cost, history)
        result = finish(
            problem,
            opts,
            out_dir,
            best_u,
            history,
            misfit0,
            False,
            reason,
            time.perf_counter() - t_start,
            J_stacked=None,
        )
        raise FitInterrupted(result) from None
    return finish(
        problem,
        opts,
        out_dir,
        best_u,
        history,
        misfit0,
        converged,
        reason,
        time.perf_counter() - t_start,
        J_stacked=state_extra.get("J"),
        warm_start=state_extra.get("warm_start"),
        multistart_report=state_extra.get("multistart"),
    )


def multistart(obj: Objective, opts: FitOptions):
    """``opts.starts`` LM fits of the linear fast path, vmapped over start points: the
    finite-element start and ``starts - 1`` draws from the prior. Returns the best valid
    end point (lowest objective) and a report."""
    lin = with_model(obj, "linear") if obj.model != "linear" else obj
    n = obj.space.n_free
    # Draws at half the prior width, keeping only physically valid ones (a positive definite
    # mass matrix): at the full width most draws of the large IP1 coefficients are invalid.
    key = jax.random.PRNGKey(opts.seed)
    cand = obj.u_prior + 0.5 * obj.prior_width * jax.random.normal(key, (50 * opts.starts, n))
    valid = jax.vmap(lambda u: mass_matrix_ok(obj.space.spacecraft(u), obj.theta0))(cand)
    draws = cand[np.flatnonzero(np.asarray(valid))[: opts.starts - 1]]
    if draws.shape[0] < opts.starts - 1:
        raise UserError(
            f"--starts {opts.starts}: found only {draws.shape[0] + 1} valid start points"
        )
    U0 = jnp.concatenate([jnp.zeros((1, n)), draws])
    S = jax.vmap(lambda u: lm_init(lin.stacked, u))(U0)
    step = jax.jit(jax.vmap(lambda st: lm_step(lin.stacked, st, opts.max_step)))
    for _ in range(opts.warm_max_iter):
        S = step(S)
    cost = np.where(np.asarray(S.ok), np.asarray(S.cost), np.inf)
    best = int(np.argmin(cost))
    report = {
        "starts": opts.starts,
        "model": "linear",
        "iterations": opts.warm_max_iter,
        "objective": [float(c) for c in cost],
        "valid": [bool(v) for v in np.asarray(S.ok)],
        "start_points_u": np.asarray(U0).tolist(),
        "best": best,
    }
    return S.u[best], report


def with_model(obj: Objective, model: str) -> Objective:
    """The same objective evaluated with another model (``linear`` or ``nonlinear``)."""
    fields = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
    return Objective(**{**fields, "model": model})


def _lm_loop(
    obj,
    u,
    it0,
    max_iter,
    opts,
    history,
    misfit0,
    progress,
    out_dir,
    problem,
    stage,
    ckpt,
    warm=None,
    mu0=1e-3,
):
    """Levenberg-Marquardt iterations on ``obj`` from ``u``; history entries tagged ``stage``."""
    # mu0 as a float64 array: a Python float would be static under filter_jit and recompile
    mu0 = jnp.asarray(ckpt.get("mu", mu0) if ckpt else mu0, dtype=jnp.float64)
    s = lm_init(obj.stacked, u, mu0)
    tag = f"{stage} ({obj.model} model)"
    if hasattr(progress, "total"):
        progress.total = max_iter
    if not ckpt:
        history.append(
            _hist(
                it0,
                obj,
                s.u,
                float(s.cost),
                True,
                f"start {tag}",
                r=s.r,
                stage=stage,
                model=obj.model,
            )
        )
        progress(it0, history[-1]["data_misfit"], misfit0, f"start {tag}")
    it, reason = it0, "iteration limit"
    while it < max_iter:
        it += 1
        prev = float(s.cost)
        s = lm_step(obj.stacked, s, opts.max_step)
        acc = bool(s.accepted)
        note = (
            "step accepted"
            if acc
            else "step rejected: invalid model (mass matrix not positive definite or solver failure)"
            if bool(s.invalid_proposal)
            else "step rejected: no decrease"
        )
        history.append(
            _hist(
                it,
                obj,
                s.u,
                float(s.cost),
                acc,
                note,
                r=s.r,
                prev=history[-1]["data_misfit"],
                mu=float(s.mu),
                stage=stage,
                model=obj.model,
            )
        )
        progress(it, history[-1]["data_misfit"], misfit0, f"{tag}: mu {float(s.mu):.1e}; {note}")
        _save_ckpt(
            out_dir,
            problem,
            opts,
            it,
            s.u,
            s.u,
            float(s.cost),
            history,
            mu=float(s.mu),
            stage=stage,
            **({"warm_start": warm} if warm else {}),
        )
        if acc and (prev - float(s.cost)) <= opts.ftol * prev:
            reason = f"relative decrease {(prev - float(s.cost)) / prev:.2e} <= ftol {opts.ftol:g}"
            break
        if float(s.grad_norm) <= opts.gtol:
            reason = f"gradient {float(s.grad_norm):.2e} <= gtol {opts.gtol:g}"
            break
        if float(s.mu) > 1e8:
            reason = "no further decrease possible (damping limit)"
            break
    return s.u, float(s.cost), s, reason


class FitInterrupted(Exception):
    def __init__(self, result):
        super().__init__("interrupted")
        self.result = result


def _hist(it, obj, u, cost, accepted, note, *, r=None, prev=None, **kw):
    """History entry; the data misfit comes from the stacked residual ``r`` when given."""
    n = obj.space.n_free
    if not accepted and prev is not None:
        misfit = prev
    elif r is not None:
        rd = np.asarray(r)[:-n] * float(obj.noise_scale)
        misfit = 0.5 * float(rd @ rd)
    else:
        misfit = float(obj.data_misfit(u)[0])
    return {
        "iteration": it,
        "objective": cost,
        "data_misfit": misfit,
        "accepted": bool(accepted),
        "note": note,
        **kw,
    }


def _save_ckpt(out_dir, problem, opts, it, u, best_u, best_cost, history, **extra):
    write_json_atomic(
        _ckpt_path(out_dir),
        {
            "key": _key(problem, opts),
            "iteration": it,
            "u": np.asarray(u).tolist(),
            "best_u": np.asarray(best_u).tolist(),
            "best_objective": best_cost,
            "best_parameters": values_to_nested(problem.space.as_dict(best_u)),
            "initial_loss": history[0]["data_misfit"] if history else None,
            "history": history,
            **extra,
        },
    )


def _optax_loop(problem, opts, out_dir, u, it0, history, misfit0, progress):
    import optax

    obj = problem.objective

    def make_value(forward_mode):
        def value(x):
            r, ok = obj.stacked(x, forward_mode=forward_mode)
            return jnp.where(ok, 0.5 * jnp.sum(r**2), jnp.inf)

        return value

    value = make_value(False)

    if opts.method == "adam":
        opt = optax.chain(optax.clip_by_global_norm(10.0), optax.adam(opts.learning_rate))
    else:
        opt = optax.lbfgs()
    vg = jax.jit(value_and_grad(obj, make_value))
    state = opt.init(u)

    @jax.jit
    def step(x, st):
        v, g = vg(x)
        if opts.method == "adam":
            upd, st = opt.update(g, st, x)
        else:
            upd, st = opt.update(g, st, x, value=v, grad=g, value_fn=value)
        return optax.apply_updates(x, upd), st, v, g

    best_u, best = u, float(vg(u)[0])
    if not history:
        history.append(_hist(0, obj, u, best, True, "start"))
        progress(0, history[-1]["data_misfit"], misfit0, "start")
    converged, reason, it = False, "iteration limit", it0
    prev = best
    while it < opts.max_iter:
        it += 1
        x_new, st_new, v, g = step(u, state)
        v_new = float(vg(x_new)[0])
        if not math.isfinite(v_new):
            note = (
                "step rejected: invalid model (mass matrix not positive definite or solver failure)"
            )
            state = opt.init(u)
            acc = False
        else:
            u, state, acc, note = x_new, st_new, True, "step"
            if v_new < best:
                best_u, best = u, v_new
        history.append(
            _hist(it, obj, u, v_new if acc else prev, acc, note, prev=history[-1]["data_misfit"])
        )
        progress(it, history[-1]["data_misfit"] or float("nan"), misfit0, note)
        _save_ckpt(out_dir, problem, opts, it, u, best_u, best, history)
        if acc and abs(prev - v_new) <= opts.ftol * abs(prev) and opts.method == "lbfgs":
            converged, reason = True, f"relative change <= ftol {opts.ftol:g}"
            break
        if float(jnp.max(jnp.abs(g))) <= opts.gtol:
            converged, reason = True, "gradient <= gtol"
            break
        prev = v_new if acc else prev
    return best_u, best, it, converged, reason


# ------------------------------------------------------------------------------------
# Results: standard errors, identifiability, files


def uncertainty(problem: FitProblem, u, J_stacked=None, *, n_draws: int = 200) -> dict:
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
    (:func:`identify.objective.white_noise_rms`: the record's spectrum above the structural
    modes minus the model's), compared with the model through the same loss. If the residual
    at the optimum is larger than those draws say noise makes it (a model error), ``Cov(r)``
    is scaled up by the ratio. On 40 noise seeds at theta = 0 and 20 at 90 deg the spread of
    the fitted values matches these errors, where ``sigma^2 (J^T J)^-1`` was off by up to
    2.8x (benchmarks/README.md); that Fisher estimate is kept as
    ``standard_errors_fisher``. The singular vectors of ``J / sigma`` are the parameter
    combinations the record determines (standard deviation ``1/s`` in u units).
    """
    from .objective import noise_residuals, white_noise_rms

    obj = problem.objective
    space = problem.space
    n = space.n_free
    if J_stacked is None:
        from .lm import _jac

        J_stacked = np.asarray(_jac(obj.stacked, u))
    s0 = float(obj.noise_scale)
    Jd = np.asarray(J_stacked)[:-n] * s0  # d r_data / du
    r, _ = obj.data_residuals(u)
    r = np.asarray(r)
    m = r.size
    w2 = np.asarray(obj.prior_width) ** 2
    H = Jd.T @ Jd / s0**2 + np.diag(1.0 / w2)
    Hinv = np.linalg.inv(H)

    # Fisher (the earlier estimate), for comparison: sigma from the residual at the
    # optimum or the record's half-vs-half estimate, independent residuals.
    sigma2_fit = float(r @ r) / max(m - n, 1)
    sigma2 = max(sigma2_fit, s0**2, 1e-30)
    cov_fisher = np.linalg.inv(Jd.T @ Jd / sigma2 + np.diag(1.0 / w2))

    rec = problem.record
    model = np.asarray(obj.attitude_urad(u)[0])
    noise = white_noise_rms(rec.attitude_urad, obj.fs_hz, model)
    draws = noise_residuals(model, noise, obj.fs_hz, obj.settings, rec.sensor, n_draws)
    rss_noise = float(np.mean(np.sum(draws**2, axis=1)))
    if rss_noise > 1e-30:
        inflation = max(1.0, float(r @ r) / rss_noise)
        g = (draws - draws.mean(axis=0)) @ Jd / s0**2  # gradient noise, (n_draws, n)
        cov_g = inflation * (g.T @ g) / (n_draws - 1)
        cov_u = Hinv @ (cov_g + np.diag(1.0 / w2)) @ Hinv
        method = "sandwich"
    else:  # a noise-free record: nothing to draw from
        inflation, cov_u, method = float("nan"), cov_fisher, "fisher (noise-free record)"
    vals = np.asarray(space.values(u))
    x_free = vals[list(space.free_index)]
    dxdu = np.abs(
        np.array(
            [
                x * 0.05 if nm == "f_T1_hz" else float(space.scale[i])
                for nm, i, x in zip(space.free, space.free_index, x_free)
            ]
        )
    )
    se = np.sqrt(np.diag(cov_u)) * dxdu
    se_f = np.sqrt(np.diag(cov_fisher)) * dxdu
    se_all = {nm: float("nan") for nm in NAMES}
    se_fisher = dict(se_all)
    for nm, e, ef in zip(space.free, se, se_f):
        se_all[nm], se_fisher[nm] = float(e), float(ef)
    U, sv, Vt = np.linalg.svd(Jd / math.sqrt(sigma2), full_matrices=False)
    combos = []
    for k in range(len(sv)):
        v = Vt[k]
        order = np.argsort(-np.abs(v))
        combos.append(
            {
                "singular_value": float(sv[k]),
                "std_u": float(1.0 / sv[k]) if sv[k] > 0 else float("inf"),
                "determined": bool(sv[k] > 0 and 1.0 / sv[k] < 0.1),
                "loadings": {space.free[i]: float(v[i]) for i in order[:4] if abs(v[i]) > 0.05},
            }
        )
    rel = {nm: (se_all[nm] / abs(v) if v != 0 else float("inf")) for nm, v in zip(NAMES, vals)}
    identifiable = [nm for nm in space.free if rel[nm] < 0.1]
    return {
        "standard_errors": se_all,
        "standard_errors_fisher": se_fisher,
        "relative_standard_errors": rel,
        "identifiable": identifiable,
        "not_identifiable": [nm for nm in space.free if nm not in identifiable],
        "residual_rms": math.sqrt(sigma2_fit),
        "noise_scale_prefit": s0,
        "noise_level_used": math.sqrt(sigma2),
        "covariance": {
            "method": method,
            "white_noise_rms_urad": [float(x) for x in noise],
            "draws": n_draws,
            "inflation": inflation,
        },
        "combinations": combos,
    }


def finish(
    problem,
    opts,
    out_dir,
    u,
    history,
    misfit0,
    converged,
    reason,
    wall,
    J_stacked=None,
    warm_start=None,
    multistart_report=None,
) -> dict:
    obj = problem.objective
    final = float(obj.data_misfit(u)[0])
    values = problem.space.as_dict(u)
    unc = uncertainty(problem, u, J_stacked)
    result = {
        "theta_deg": opts.theta_deg,
        "record": str(problem.record.path) if problem.record.path else None,
        "model": opts.model,
        "method": opts.method,
        "free": list(problem.space.free),
        "parameters": values_to_nested(values),
        "initial_parameters": values_to_nested(problem.initial_values),
        "prior_parameters": values_to_nested(problem.prior_values),
        "standard_errors": _nested_se(unc["standard_errors"]),
        "standard_errors_fisher": _nested_se(unc["standard_errors_fisher"]),
        "standard_errors_method": unc["covariance"],
        "relative_standard_errors": unc["relative_standard_errors"],
        "identifiable": unc["identifiable"],
        "not_identifiable": unc["not_identifiable"],
        "identifiability": {
            "combinations": unc["combinations"],
            "residual_rms": unc["residual_rms"],
            "noise_scale_prefit": unc["noise_scale_prefit"],
            "noise_level_used": unc["noise_level_used"],
        },
        "initial_loss": misfit0,
        "final_loss": final,
        "loss_reduction": misfit0 / final if final > 0 else float("inf"),
        "iterations": sum(1 for h in history if h["iteration"] > 0),
        "iterations_by_stage": {
            st: sum(1 for h in history if h.get("stage", "main") == st and h["iteration"] > 0)
            for st in sorted({h.get("stage", "main") for h in history})
        },
        "wall_s": wall,
        "converged": bool(converged),
        "stop_reason": reason,
        "prior_width": opts.prior_width,
        "warm_start": warm_start,
        "multistart": multistart_report,
        "models": (
            "parameters, final_loss, standard_errors: the "
            f"{opts.model} model; warm_start: the linear fast path"
            if warm_start
            else f"all numbers from the {opts.model} model"
        ),
        "sim_duration_s": obj.duration_s,
        "history": history,
    }
    write_json_atomic(out_dir / "fit.json", result)
    sc = problem.space.spacecraft(u)
    fj.save_spacecraft(
        out_dir / "fitted_spacecraft.toml",
        sc,
        header=(
            f"Spacecraft fitted by identify fit ({opts.method}, {opts.model}) at theta = {opts.theta_deg:g} deg\n"
            f"to {problem.record.path}; data misfit {misfit0:.4g} -> {final:.4g}.\n"
            "Use with: identify simulate --params THIS_FILE"
        ),
    )
    return result


def _nested_se(se: dict) -> dict:
    out = {
        g: [se[f"{g}.{a}"] for a in ("x", "y", "z")]
        for g in ("alpha_IP1", "alpha_T1", "h_IP1", "h_T1")
    }
    out["f_T1_hz"] = se["f_T1_hz"]
    return out
