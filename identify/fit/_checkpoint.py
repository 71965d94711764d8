"""Checkpoints: the state of a fit after its last completed iteration, in
``checkpoint.json``, written atomically after every iteration.

A checkpoint names the fit it belongs to (:func:`identity`: the record's contents, the
angle, the free parameters, the models, the simulated length, ...), so that ``--resume``
refuses to continue another fit. Resuming from it restores the optimiser's state exactly
(Levenberg-Marquardt: the point, the damping ``mu`` and its growth factor ``nu``), so a
resumed fit ends where an uninterrupted one does. The optax methods restart their inner
state (L-BFGS memory, Adam moments) from the checkpoint's point.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np

from .._errors import UserError
from .._io import write_json_atomic
from ._options import FitOptions
from ._problem import FitProblem

FILENAME = "checkpoint.json"
SCHEMA = "identify.checkpoint/4"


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
        "record": str(problem.record.path) if problem.record.path else None,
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
    """``warm`` or ``main``: the stage the iteration belongs to."""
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
    optimiser: dict[str, float] = dataclasses.field(default_factory=dict)
    """Scalars of the optimiser's state (LM: ``mu``, ``nu``)."""
    warm_start: dict[str, Any] | None = None
    """The warm stage's report, once it has ended."""
    global_search: dict[str, Any] | None = None
    """The global stage's report, once it has run."""
    stop_reason: str | None = None
    """Why the stage stopped at this iteration (``None`` while it goes on)."""

    def to_json(self) -> dict[str, Any]:
        return {"schema": SCHEMA, **dataclasses.asdict(self)}

    def write(self, out_dir: Path) -> None:
        write_json_atomic(Path(out_dir) / FILENAME, self.to_json())

    @classmethod
    def read(cls, out_dir: Path, expected_identity: dict[str, Any]) -> Checkpoint | None:
        """The checkpoint in ``out_dir``, or ``None`` if there is none.

        **Raises:** [`identify.UserError`][] for an unreadable checkpoint or one of another fit.
        """
        path = Path(out_dir) / FILENAME
        if not path.exists():
            return None
        try:
            data = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            raise UserError(f"{path}: unreadable checkpoint ({e})", source=str(path)) from None
        if not isinstance(data, dict) or data.get("schema") != SCHEMA:
            raise UserError(
                f"{path}: field 'schema': expected {SCHEMA!r}, got "
                f"{data.get('schema') if isinstance(data, dict) else type(data).__name__!r}",
                source=str(path),
                field="schema",
            )
        found = data.get("identity")
        if found != expected_identity:
            diff = (
                sorted(k for k in expected_identity if found.get(k) != expected_identity[k])
                if isinstance(found, dict)
                else ["identity"]
            )
            raise UserError(
                f"{path}: the checkpoint is of another fit (differs in {', '.join(diff)}); "
                "use another --out or drop --resume",
                source=str(path),
                field="identity",
            )
        fields = {f.name for f in dataclasses.fields(cls)}
        try:
            return cls(**{k: v for k, v in data.items() if k in fields})
        except TypeError as e:
            raise UserError(f"{path}: incomplete checkpoint ({e})", source=str(path)) from None
