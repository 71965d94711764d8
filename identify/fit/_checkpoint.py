"""Checkpoints: the state of a fit after its last completed iteration, in
``checkpoint.json``, written atomically after every iteration, after every chunk of the
global stage's fits (stage ``global``: the end points of its finished chunks), and once
before the local stages begin (stage ``start``: the start misfit and the global stage
done).

A checkpoint names the fit it belongs to (:func:`identity`: the record's contents by their
SHA-256, wherever the file lies and however its path is spelled, the angle, the free
parameters, the models, the simulated length, ...), so that ``--resume`` refuses to
continue another fit. Resuming from it restores the optimiser's state exactly
(Levenberg-Marquardt: the point, the damping ``mu`` and its growth factor ``nu``, the last
residual and Jacobian), so a resumed fit ends where an uninterrupted one does. The optax
methods restart their inner state (L-BFGS memory, Adam moments) from the checkpoint's
point.

A checkpoint is input that a person or a crash may have damaged, so :meth:`Checkpoint.read`
trusts none of it: every field's type, shape and range is checked, the saved optimiser
state must agree with itself (the cost is ``0.5 |r|^2`` of the saved residual, the
gradient norm ``max |J^T r|``), and the file carries the SHA-256 of its own content
(field ``sha256``), so that an edited or truncated value is refused rather than obeyed.
The digest is no signature (whoever can compute SHA-256 can forge one), so the fit does not
take the checkpoint's word for whether a stage has stopped either: the driver derives the
stop again from the saved state with the stage's own stopping rule
(:meth:`Checkpoint.stop_inputs`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np

from .._errors import UserError
from .._io import Fields, read_json, strict, write_json_atomic
from ..parameters import AXES, GOES8, ParameterSet
from ._global import ChunkEnds, GlobalReport
from ._options import FitOptions
from ._problem import FitProblem

FILENAME = "checkpoint.json"
SCHEMA = "identify.checkpoint/6"
STAGES = ("global", "start", "warm", "main")
"""``global``: ``iteration`` chunks of the global stage's fits done (their end points in
``global_chunks``); ``start``: the start misfit and the global stage done, ``u`` is where
the local stages begin; ``warm``, ``main``: an iteration of that stage."""
MAX_U = 1e6
"""The largest magnitude of a scaled free parameter a checkpoint may hold (the prior's
width is one unit)."""
MAX_HISTORY = 1_000_000
"""The most history entries a checkpoint may hold."""


def record_digest(problem: FitProblem) -> str:
    """SHA-256 of the record's samples and rate (the record itself, wherever it lies)."""
    rec = problem.record
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(rec.attitude_urad, dtype=np.float64).tobytes())
    h.update(repr((float(rec.fs_hz), rec.sensor)).encode())
    return h.hexdigest()


def identity(problem: FitProblem, opts: FitOptions) -> dict[str, Any]:
    """What makes two fits the same fit (all of it must match to resume)."""
    obj = problem.objective
    return {
        # The record by its content: the same samples named by another path (absolute,
        # from another folder, a copy) are the same fit.
        "record_sha256": record_digest(problem),
        "theta_deg": float(opts.theta_deg),
        "free": list(problem.space.free),
        "start": [float(problem.initial_values[n]) for n in sorted(problem.initial_values)],
        "method": opts.method,
        "model": opts.model,
        "prior_width": float(opts.prior_width),
        "warm_start": bool(opts.uses_warm_start),
        "warm_max_iter": int(opts.warm_start.max_iter),
        "loss": opts.loss,
        "global_search": [
            bool(opts.global_search.enabled),
            int(opts.global_search.starts),
            int(opts.global_search.seed),
            int(opts.global_search.grid),
            float(opts.global_search.span),
            int(opts.global_search.iterations),
        ],
        "sim_duration_s": float(obj.duration_s),
        "fs_hz": float(obj.fs_hz),
        "nperseg": int(obj.settings.nperseg),
        "solver": [obj.config.solver, float(obj.config.rtol), float(obj.config.atol)],
        # Only where it acts, so that a checkpoint of a short record stays valid.
        **({"nonlinear_window_s": float(obj.nonlinear_window_s)} if obj.extended else {}),
    }


@dataclasses.dataclass
class Checkpoint:
    """The state after the last completed iteration."""

    identity: dict[str, Any]
    """:func:`identity` of the fit."""
    stage: str
    """One of :data:`STAGES`: the stage the iteration belongs to."""
    iteration: int
    """Iterations completed in that stage."""
    u: list[float]
    """The optimiser's current point (scaled units)."""
    best_u: list[float]
    """The best valid point so far."""
    best_objective: float | None
    """Objective at ``best_u`` (``None`` while no point was valid)."""
    best_parameters: dict[str, Any]
    """The 13 values at ``best_u``, nested as in ``fit.json``."""
    initial_misfit: float
    """Data misfit at the start of the fit."""
    history: list[dict[str, Any]]
    """One entry per iteration, both stages."""
    optimiser: dict[str, Any] = dataclasses.field(default_factory=dict)
    """The optimiser's state (LM: ``mu``, ``nu`` and, after a step, ``state``: the
    residual ``r``, the Jacobian ``J``, ``cost``, ``ok``, ``grad_norm``)."""
    warm_start: dict[str, Any] | None = None
    """The warm stage's report, once it has ended."""
    global_search: GlobalReport | None = None
    """The global stage's report, once it has run."""
    stop_reason: str | None = None
    """Why the stage stopped at this iteration (``None`` while it goes on); a record of
    what happened, not obeyed on a resume (:meth:`stop_inputs`)."""
    global_chunks: ChunkEnds | None = None
    """At stage ``global``: the end points of the global stage's finished chunks (the
    profile's fits, then the release's); ``None`` at the other stages."""

    def to_json(self) -> dict[str, Any]:
        """The file's content: the fields, the schema and ``sha256`` (:func:`content_digest`)."""
        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        for k in ("global_search", "global_chunks"):
            if fields[k] is not None:
                fields[k] = fields[k].to_json()
        doc = strict({"schema": SCHEMA, **fields})
        return {**doc, "sha256": content_digest(doc)}

    def write(self, out_dir: Path) -> None:
        write_json_atomic(Path(out_dir) / FILENAME, self.to_json())

    def stop_inputs(self) -> tuple[dict[str, Any], float | None] | None:
        """What the stage's stopping rule needs at this checkpoint: the last history entry
        of its stage (``accepted``, ``note``) and the objective before it (``None`` at the
        stage's first iteration), or ``None`` where the checkpoint is no iteration."""
        mine = [h for h in self.history if h.get("stage") == self.stage]
        if self.stage == "start" or not mine or self.iteration == 0:
            return None
        previous = mine[-2]["objective"] if len(mine) > 1 else None
        return mine[-1], previous

    @classmethod
    def read(
        cls, out_dir: Path, expected_identity: dict[str, Any], pset: ParameterSet = GOES8
    ) -> Checkpoint | None:
        """The checkpoint in ``out_dir``, or ``None`` if there is none.

        **Raises:** [`identify.UserError`][] naming the file and the field for a
        checkpoint of another fit, one whose content does not match its digest (edited
        or damaged), and one with any field of the wrong type, shape or range.
        """
        path = Path(out_dir) / FILENAME
        if not path.exists():
            return None
        data = read_json(path, "checkpoint")
        return cls.from_json(data, expected_identity, source=path, pset=pset)

    @classmethod
    def from_json(
        cls,
        data: Any,
        expected_identity: dict[str, Any],
        *,
        source,
        pset: ParameterSet = GOES8,
    ) -> Checkpoint:
        """The checkpoint of the parsed JSON `data` (from the file `source`), checked as
        :meth:`read` says."""
        F = Fields(source, "checkpoint")
        hint = "drop `resume` to start afresh, or use another `out_dir`"
        if not isinstance(data, dict):
            raise F.fail("schema", f"a JSON object with 'schema': {SCHEMA!r}", data, hint)
        if data.get("schema") != SCHEMA:
            raise F.fail("schema", repr(SCHEMA), data.get("schema"), hint)
        found = data.get("identity")
        if found != expected_identity:
            diff = (
                sorted(
                    k
                    for k in {*expected_identity, *found}
                    if found.get(k) != expected_identity.get(k)
                )
                if isinstance(found, dict)
                else ["identity"]
            )
            raise UserError(
                f"{source}: the checkpoint is of another fit (differs in {', '.join(diff)}); "
                f"{hint}",
                source=str(source),
                field="identity",
            )
        digest = F.string(data, "sha256")
        try:
            expected = content_digest({k: v for k, v in data.items() if k != "sha256"})
        except (TypeError, ValueError):  # not JSON (a document built in memory)
            expected = None
        if digest != expected:
            raise F.fail(
                "sha256",
                "the SHA-256 of the checkpoint's content",
                hint="the file was edited or damaged after it was written; " + hint,
            )
        fields = {f.name for f in dataclasses.fields(cls)}
        extra = sorted(set(data) - fields - {"schema", "sha256"})
        if extra:
            raise F.fail(extra[0], "no such field in a checkpoint", hint=hint)
        ckpt = cls(**_checked(F, data, expected_identity, pset))
        ckpt.source = str(source)  # for the messages of check_point; not a field
        return ckpt


def content_digest(doc: dict[str, Any]) -> str:
    """SHA-256 of `doc` as canonical JSON (sorted keys, no spaces): the checkpoint's
    ``sha256`` over all its other fields."""
    text = json.dumps(doc, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def _checked(
    F: Fields, data: dict[str, Any], ident: dict[str, Any], pset: ParameterSet = GOES8
) -> dict[str, Any]:
    """The fields of a checkpoint, each checked against what the fit of `ident` (with the
    parameter set `pset`) can have written (types, shapes, ranges, and the saved state's
    agreement with itself)."""
    n = len(ident["free"])
    global_enabled = bool(ident.get("global_search", [False])[0])
    local = (["warm"] if ident.get("warm_start") else []) + ["main"]
    stages = (["global"] if global_enabled else []) + ["start"] + local
    stage = F.string(data, "stage", choices=stages)
    iteration = F.number(data, "iteration", integer=True, lo=0, hi=10**9)
    if stage == "start" and iteration != 0:
        raise F.fail("iteration", "0 at stage 'start'", iteration)
    chunks = _global_chunks(F, data, stage, iteration, n, ident)
    u = F.array(data, "u", shape=(n,), lo=-MAX_U, hi=MAX_U)
    best_u = F.array(data, "best_u", shape=(n,), lo=-MAX_U, hi=MAX_U)
    best_objective = F.number(data, "best_objective", lo=0, nullable=True)
    initial_misfit = F.number(data, "initial_misfit", lo=0)
    best_parameters = _nested(F, F.mapping(data, "best_parameters"), "best_parameters", pset)
    history = _history(F, data, local, ident)
    glob = _global_report(F, data, ident, required=global_enabled and stage != "global")
    if stage == "global":
        # Nothing but the global stage's chunks has happened yet.
        if history:
            raise F.fail("history", "an empty list at stage 'global'", history)
        if glob is not None:
            raise F.fail("global_search", "null at stage 'global' (it has not ended)", "object")
    warm = F.mapping(data, "warm_start", nullable=True)
    if warm is not None:
        F.number(warm, "final_mu", "warm_start.final_mu", lo=0, lo_open=True)
        F.number(warm, "iterations", "warm_start.iterations", integer=True, lo=-1)
        F.string(warm, "stop_reason", "warm_start.stop_reason")
        F.number(
            warm,
            "data_misfit_linear_model",
            "warm_start.data_misfit_linear_model",
            lo=0,
            nullable=True,
        )
        _nested(
            F, F.mapping(warm, "parameters", "warm_start.parameters"), "warm_start.parameters", pset
        )
    if stage == "main" and "warm" in stages and warm is None:
        raise F.fail("warm_start", "the warm stage's report (the main stage follows it)", None)
    optimiser = _optimiser(F, data, stage, n, ident.get("method"))
    if ident.get("method") == "lm":
        nu = _damping_path(F, history)
        if nu is not None and "nu" in optimiser and stage != "start" and iteration > 0:
            if abs(optimiser["nu"] - nu) > 1e-9 * nu:
                raise F.fail(
                    "optimiser.nu", f"{nu:g}, as the history's steps give", optimiser["nu"]
                )
    stop_reason = F.string(data, "stop_reason", nullable=True)
    if stop_reason is not None and (stage in ("global", "start") or len(stop_reason) > 500):
        raise F.fail(
            "stop_reason", "null at stage 'global' and 'start', else a short text", stop_reason
        )
    mine = [h for h in history if h["stage"] == stage]
    if stage in local:
        # (The main stage's first checkpoint after the warm stage has no entry of its own.)
        handover = not mine and iteration == 0
        if not handover and (not mine or mine[-1]["iteration"] != iteration):
            raise F.fail(
                "history",
                f"a last entry of stage {stage!r} at iteration {iteration} (field 'iteration')",
                mine[-1]["iteration"] if mine else None,
            )
        if "mu" in optimiser and iteration > 0 and mine[-1].get("mu") != optimiser["mu"]:
            raise F.fail("optimiser.mu", "the damping of the last history entry", optimiser["mu"])
    return dict(
        identity=data["identity"],
        stage=stage,
        iteration=iteration,
        u=u.tolist(),
        best_u=best_u.tolist(),
        best_objective=best_objective,
        best_parameters=best_parameters,
        initial_misfit=initial_misfit,
        history=history,
        optimiser=optimiser,
        warm_start=warm,
        global_search=None if glob is None else GlobalReport.from_json(glob),
        stop_reason=stop_reason,
        global_chunks=None if chunks is None else ChunkEnds.from_json(chunks, n),
    )


def _nested(F: Fields, d: dict, field: str, pset: ParameterSet = GOES8) -> dict:
    for g in pset.coefficient_groups:
        F.array(d, g, f"{field}.{g}", shape=(len(AXES),))
    for g in pset.frequencies:
        F.number(d, g, f"{field}.{g}", lo=0, lo_open=True)
    return d


def _history(F: Fields, data: dict, stages: list[str], ident: dict[str, Any]) -> list[dict]:
    history = F.get(data, "history", "history")
    if not isinstance(history, list) or len(history) > MAX_HISTORY:
        raise F.fail("history", f"a list of at most {MAX_HISTORY} entries", history)
    for k, h in enumerate(history):
        where = f"history[{k}]"
        if not isinstance(h, dict):
            raise F.fail(where, "an object", h)
        F.number(h, "iteration", f"{where}.iteration", integer=True, lo=0, hi=10**9)
        F.number(h, "objective", f"{where}.objective", lo=0, nullable=True)
        F.number(h, "data_misfit", f"{where}.data_misfit", lo=0, nullable=True)
        F.boolean(h, "accepted", f"{where}.accepted")
        F.string(h, "note", f"{where}.note")
        F.string(h, "stage", f"{where}.stage", choices=stages)
        F.string(h, "model", f"{where}.model", choices=("nonlinear", "linear", "frozen"))
        model = {"warm": "linear", "main": ident.get("model")}[h["stage"]]
        if h["model"] != model:
            raise F.fail(f"{where}.model", f"{model!r} in the {h['stage']} stage", h["model"])
        if "mu" in h:
            F.number(h, "mu", f"{where}.mu", lo=0, lo_open=True, hi=1e300)
    return history


def _damping_path(F: Fields, history: list[dict]) -> float | None:
    """Check that the damping of a stage's LM iterations follows the update rule of
    :func:`identify.fit._lm.lm_update`: an accepted step scales ``mu`` by a factor in
    [1/3, 2) and resets ``nu`` to 2; a rejected one scales ``mu`` by ``nu`` and doubles
    it. So no checkpoint reaches the damping limit (a stop) without the rejections that
    lead there. Returns the ``nu`` the rule gives after the last entry (``None``: no
    entry with a damping)."""
    nu, prev = None, None
    for k, h in enumerate(history):
        if h["iteration"] == 0 or "mu" not in h:
            nu, prev = 2.0, None  # a stage starts with nu = 2
            continue
        if nu is None:
            continue
        if prev is not None and prev["stage"] == h["stage"]:
            ratio = h["mu"] / prev["mu"]
            if h["accepted"]:
                ok = (1 / 3) * (1 - 1e-9) <= ratio <= 2 * (1 + 1e-9)
            else:
                ok = abs(ratio - nu) <= 1e-9 * nu
            if not ok:
                raise F.fail(
                    f"history[{k}].mu",
                    "the previous damping times a factor in [1/3, 2] after an accepted "
                    f"step, or times nu = {nu:g} after a rejected one",
                    h["mu"],
                )
        nu = 2.0 if h["accepted"] else 2.0 * nu
        prev = h
    return nu


def _global_report(F: Fields, data: dict, ident: dict, *, required: bool) -> dict | None:
    """The ``global_search`` block, every field of :meth:`GlobalReport.to_json`'s layout
    checked (no field missing, none extra)."""
    g = F.mapping(data, "global_search", nullable=True)
    if g is None:
        if required:
            raise F.fail("global_search", "the global stage's report (it ran before)", None)
        return None
    where = "global_search"
    _keys(F, g, where, GLOBAL_KEYS)
    F.string(g, "model", f"{where}.model", choices=(GlobalReport.model,))
    F.number(g, "theta_mean_deg", f"{where}.theta_mean_deg", lo=-1e6, hi=1e6)
    for key in ("grid_points", "starts_per_point", "fits", "reached_best", "iterations"):
        F.number(g, key, f"{where}.{key}", integer=True, lo=0, hi=10**7)
    F.number(g, "seed", f"{where}.seed", integer=True, lo=-(2**63), hi=2**64)
    F.number(g, "best_mu", f"{where}.best_mu", lo=0, lo_open=True, hi=1e300)
    for key in ("best_objective", "runner_up_objective"):
        F.number(g, key, f"{where}.{key}", lo=0, nullable=key == "runner_up_objective")
    profile = F.mapping(g, "profile", f"{where}.profile")
    names = [k for k in profile if k != "objective"]
    if len(names) != 1 or "objective" not in profile:
        raise F.fail(f"{where}.profile", "an object of two lists: a frequency's, 'objective'")
    key = names[0]
    for k in (key, "objective"):
        v = F.get(profile, k, f"{where}.profile.{k}")
        if not isinstance(v, list) or len(v) != g["grid_points"]:
            raise F.fail(f"{where}.profile.{k}", "a list of 'grid_points' numbers", v)
        for i, x in enumerate(v):
            F.check_number(x, f"{where}.profile.{k}[{i}]", lo=0, nullable=True)
    basins = F.get(g, "basins", f"{where}.basins")
    if not isinstance(basins, list) or not 1 <= len(basins) <= 10:
        raise F.fail(f"{where}.basins", "a list of 1 to 10 basins", basins)
    for i, b in enumerate(basins):
        w = f"{where}.basins[{i}]"
        if not isinstance(b, dict):
            raise F.fail(w, "an object", b)
        _keys(F, b, w, ("objective", "fits", key))
        F.number(b, "objective", f"{w}.objective", lo=0)
        F.number(b, "fits", f"{w}.fits", integer=True, lo=1, hi=10**7)
        F.number(b, key, f"{w}.{key}", lo=0, nullable=True)
    free = list(ident["free"])
    _values(F, F.mapping(g, "best_values", f"{where}.best_values"), f"{where}.best_values", free)
    eq = F.mapping(g, "equivalent", f"{where}.equivalent")
    _keys(F, eq, f"{where}.equivalent", ("delta", "fits", "spread"))
    F.number(eq, "delta", f"{where}.equivalent.delta", lo=0)
    F.number(eq, "fits", f"{where}.equivalent.fits", integer=True, lo=1, hi=10**7)
    spread = F.mapping(eq, "spread", f"{where}.equivalent.spread")
    _values(F, spread, f"{where}.equivalent.spread", free, lo=0)
    modes = F.mapping(g, "negated_modes", f"{where}.negated_modes")
    for k in modes:
        F.number(modes, k, f"{where}.negated_modes.{k}", integer=True, lo=0, hi=10**7)
    return g


GLOBAL_KEYS = tuple(
    "model theta_mean_deg grid_points starts_per_point seed fits iterations profile basins "
    "best_objective runner_up_objective reached_best best_values best_mu equivalent "
    "negated_modes".split()
)
"""The fields of the ``global_search`` block (:meth:`GlobalReport.to_json`)."""


def _keys(F: Fields, d: dict, where: str, keys) -> None:
    """`d` has the fields `keys`, no other."""
    for k in keys:
        F.get(d, k, f"{where}.{k}")
    extra = sorted(set(d) - set(keys))
    if extra:
        raise F.fail(f"{where}.{extra[0]}", "no such field")


def _values(F: Fields, d: dict, where: str, free: list[str], lo=None) -> None:
    """`d` maps exactly the free parameters to numbers."""
    if sorted(d) != sorted(free):
        raise F.fail(where, "an object of the free parameters' values", d)
    for k in free:
        F.number(d, k, f"{where}.{k}", lo=lo)


def _global_chunks(
    F: Fields, data: dict, stage: str, iteration: int, n: int, ident: dict
) -> dict | None:
    """The ``global_chunks`` block: the end points of the global stage's finished chunks,
    at stage ``global`` only, as many rows as the stage's fits at most (the driver checks
    that they are whole chunks: ``_Fit``)."""
    where = "global_chunks"
    c = F.mapping(data, where, nullable=True)
    if stage != "global":
        if c is not None:
            raise F.fail(where, f"null at stage {stage!r}", "object")
        return None
    if c is None:
        raise F.fail(where, "the end points of the global stage's finished chunks", None)
    if iteration < 1:
        raise F.fail("iteration", "at least 1 (the global stage's chunks done)", iteration)
    _keys(F, c, where, ("u", "cost", "ok", "mu"))
    g = ident.get("global_search") or [False, 0, 0, 0]
    most = 2 * int(g[1]) * int(g[3])  # two phases of grid points times starts
    u = F.array(c, "u", f"{where}.u", shape=(None, n), lo=-MAX_U, hi=MAX_U)
    rows = u.shape[0]
    if not 1 <= rows <= most:
        raise F.fail(f"{where}.u", f"1 to {most} rows (the global stage's fits)", f"{rows}")
    for key in ("cost", "ok", "mu"):
        v = F.get(c, key, f"{where}.{key}")
        if not isinstance(v, list) or len(v) != rows:
            raise F.fail(f"{where}.{key}", f"a list of {rows} entries (one per row of 'u')", v)
    for i in range(rows):
        F.check_number(c["cost"][i], f"{where}.cost[{i}]", lo=0, nullable=True)
        F.check_number(c["mu"][i], f"{where}.mu[{i}]", lo=0, lo_open=True, nullable=True)
        if not isinstance(c["ok"][i], bool):
            raise F.fail(f"{where}.ok[{i}]", "true or false", c["ok"][i])
        if c["ok"][i] and c["cost"][i] is None:
            raise F.fail(f"{where}.cost[{i}]", "a number where 'ok' is true", None)
    return c


def _optimiser(F: Fields, data: dict, stage: str, n: int, method) -> dict:
    opt = F.mapping(data, "optimiser")
    if stage in ("global", "start") or method != "lm" or not opt:
        if stage in ("global", "start") and opt:
            raise F.fail("optimiser", f"an empty object at stage {stage!r}", opt)
        return opt
    extra = sorted(set(opt) - {"mu", "nu", "state"})
    if extra:
        raise F.fail(f"optimiser.{extra[0]}", "no such field (mu, nu, state)")
    F.number(opt, "mu", "optimiser.mu", lo=0, lo_open=True, hi=1e300)
    if "nu" in opt:
        F.number(opt, "nu", "optimiser.nu", lo=1, hi=1e300)
    if "state" not in opt:
        return opt
    s = F.mapping(opt, "state", "optimiser.state")
    r = F.array(s, "r", "optimiser.state.r", shape=(None,))
    if r.size < n:
        raise F.fail("optimiser.state.r", f"at least {n} residuals", f"{r.size}")
    J = F.array(s, "J", "optimiser.state.J", shape=(r.size, n))
    cost = F.number(s, "cost", "optimiser.state.cost", lo=0)
    F.boolean(s, "ok", "optimiser.state.ok")
    grad = F.number(s, "grad_norm", "optimiser.state.grad_norm", lo=0)
    # The state's parts agree with each other as the step computed them (to rounding). A
    # residual or Jacobian so large that these overflow float64 agrees with no finite cost.
    with np.errstate(over="ignore", invalid="ignore"):
        half_rr = 0.5 * float(r @ r)
        g = float(np.max(np.abs(J.T @ r))) if n else 0.0
    if not np.isclose(cost, half_rr, rtol=1e-9, atol=1e-300):
        raise F.fail("optimiser.state.cost", "0.5 |r|^2 of the saved residual", cost)
    if not np.isclose(grad, g, rtol=1e-6, atol=1e-12 * max(1.0, cost)):
        raise F.fail("optimiser.state.grad_norm", "max |J^T r| of the saved state", grad)
    return opt


def check_point(obj, ckpt: Checkpoint, source: str | None = None) -> None:
    """The saved residual of an LM checkpoint must be the model's at the checkpoint's
    point: the data misfit of ``optimiser.state.r`` against ``obj.data_misfit(u)`` (one
    model evaluation, of the function the end of the fit compiles anyway). A checkpoint
    whose point, residual or stage was forged (its digest forged to match) is refused.

    **Raises:** [`identify.UserError`][] naming `source` (default: the file the
    checkpoint was read from) and the field.
    """
    import jax.numpy as jnp

    source = source or getattr(ckpt, "source", FILENAME)

    from ._steppers import data_misfit_of

    state = ckpt.optimiser.get("state")
    if state is None:
        return
    saved = data_misfit_of(obj, np.asarray(state["r"]))
    m, ok = obj.data_misfit(jnp.asarray(ckpt.u))
    model = float(m)
    if not bool(ok) or not np.isclose(model, saved, rtol=1e-6, atol=1e-12 * max(saved, 1.0)):
        raise UserError(
            f"{source}: field 'optimiser.state.r': its data misfit {saved:.9g} is not the "
            f"{obj.model.name} model's at 'u' ({model:.9g}): the checkpoint is not of its own "
            "point; drop `resume` to start afresh, or use another `out_dir`",
            source=source,
            field="optimiser.state.r",
        )
