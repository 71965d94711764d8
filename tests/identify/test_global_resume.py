"""The global stage's checkpoints: an interruption in it resumes after its last finished
chunk of fits, without fitting those again, and ends where the uninterrupted fit ends;
its report (identify.fit._global.GlobalReport) reads back from a checkpoint as it was."""

import json

import pytest
from helpers import ROOT

from identify import UserError
from identify.fit import (
    Checkpoint,
    FitInterrupted,
    FitOptions,
    GlobalSearch,
    RecordSource,
    Stopping,
    WarmStart,
    _global,
    problem_for,
    run_fit,
)
from identify.fit._checkpoint import GLOBAL_KEYS, content_digest, identity
from identify.fit._global import GlobalPlan, GlobalReport

# Whole fits through the checkpoints, tens of seconds: the slow tier (CI's second), beside
# the e2e case that interrupts the installed command.
pytestmark = pytest.mark.slow

RECORD = ROOT / "identify" / "data" / "records" / "goes8_theta45_table5.csv"
# Two free parameters, a 5-point profile of 2 starts: 10 fits a phase in chunks of 5, so
# the stage is 4 chunks (2 of the profile, 2 of the release).
OPTS = FitOptions(
    free=("f_T1_hz", "h_T1.y"),
    model="frozen",
    global_search=GlobalSearch(grid=5, starts=2, iterations=10),
    warm_start=WarmStart(enabled=False),
    stopping=Stopping(max_iter=3),
)
CHUNKS = 4
F_COLUMN = 0
"""f_T1's column in the free vector (the order of ``free``)."""


@pytest.fixture(scope="module")
def problem():
    return problem_for(RecordSource(record=str(RECORD)), OPTS)


@pytest.fixture(scope="module")
def uninterrupted(problem):
    prob, opts = problem
    seen: list[Checkpoint] = []
    result = run_fit(prob, opts, on_checkpoint=seen.append)
    return result, seen


def _read_back(ckpt: Checkpoint, problem) -> Checkpoint:
    """`ckpt` through its file's JSON and the checks of Checkpoint.read."""
    prob, opts = problem
    doc = json.loads(json.dumps(ckpt.to_json(), allow_nan=False))
    return Checkpoint.from_json(doc, identity(prob, opts), source="checkpoint.json")


def _counting(monkeypatch) -> list:
    """Count the global stage's chunks as they run (each one compiled call)."""
    calls = []
    real = _global._run_chunk

    def counted(*args):
        calls.append(1)
        return real(*args)

    monkeypatch.setattr(_global, "_run_chunk", counted)
    return calls


def test_the_global_stage_is_checkpointed_after_every_chunk(problem, uninterrupted):
    prob, opts = problem
    _, seen = uninterrupted
    plan = GlobalPlan(prob.objective, opts)
    assert (plan.rows, plan.chunk, 2 * plan.chunks) == (10, 5, CHUNKS)
    assert plan.jf == F_COLUMN
    glob = [c for c in seen if c.stage == "global"]
    assert [c.iteration for c in glob] == list(range(1, CHUNKS + 1))
    assert [c.global_chunks.rows for c in glob] == [5, 10, 15, 20]
    # Each checkpoint holds the one before it, unchanged, and reads back bit for bit.
    for a, b in zip(glob, glob[1:]):
        assert b.global_chunks.head(a.global_chunks.rows).to_json() == a.global_chunks.to_json()
    back = _read_back(glob[1], problem)
    assert back.global_chunks.to_json() == glob[1].global_chunks.to_json()
    assert back.global_search is None and back.history == []
    # The later stages' checkpoints hold the report, not the chunks.
    later = [c for c in seen if c.stage != "global"]
    assert later and all(c.global_chunks is None for c in later)
    assert all(c.global_search is not None for c in later)


def test_an_interrupted_global_stage_resumes_without_refitting_its_finished_chunks(
    problem, uninterrupted, monkeypatch
):
    prob, opts = problem
    full, _ = uninterrupted
    saved: list[Checkpoint] = []

    def interrupt_after_first(ckpt):
        saved.append(ckpt)
        if ckpt.stage == "global":
            raise KeyboardInterrupt

    with pytest.raises(FitInterrupted) as e:
        run_fit(prob, opts, on_checkpoint=interrupt_after_first)
    r = e.value.result
    assert r.interrupted.stage == "global" and r.interrupted.resumable
    assert "continue with" in r.stop_reason
    assert [(c.stage, c.iteration) for c in saved] == [("global", 1)]

    ckpt = _read_back(saved[0], problem)
    calls = _counting(monkeypatch)
    later: list[Checkpoint] = []
    in_global: list[int] = []  # chunks run when the global stage ended

    def keep(c):
        later.append(c)
        if c.stage == "start":
            in_global.append(len(calls))

    resumed = run_fit(prob, opts, checkpoint=ckpt, on_checkpoint=keep)
    assert resumed.resumed
    assert in_global == [CHUNKS - 1]  # the finished chunk was not fitted again
    assert [c.iteration for c in later if c.stage == "global"] == list(range(2, CHUNKS + 1))
    # The same end as without the interruption: the report, the fitted parameters.
    a, b = resumed.to_json(), full.to_json()
    assert a["global_search"] == b["global_search"]
    for name in opts.free:
        assert resumed.parameters[name] == pytest.approx(full.parameters[name], rel=1e-12)
    assert [h.to_json() for h in resumed.history] == [h.to_json() for h in full.history]


def test_an_interruption_before_the_first_chunk_ends_has_no_checkpoint(problem, monkeypatch):
    prob, opts = problem

    def interrupted(*args):
        raise KeyboardInterrupt

    monkeypatch.setattr(_global, "_run_chunk", interrupted)
    saved: list[Checkpoint] = []
    with pytest.raises(FitInterrupted) as e:
        run_fit(prob, opts, on_checkpoint=saved.append)
    r = e.value.result
    assert not saved
    assert r.interrupted.stage == "global" and not r.interrupted.resumable
    assert "continue with" not in r.stop_reason and "no checkpoint yet" in r.stop_reason
    assert "continue with" not in (r.uncertainty.error or "")


def _forged(ckpt: Checkpoint, change) -> dict:
    """`ckpt`'s JSON changed by `change` (a function of the document), its digest made to
    match: only the field checks stand between it and the fit."""
    doc = json.loads(json.dumps(ckpt.to_json()))
    change(doc)
    doc.pop("sha256")
    return {**doc, "sha256": content_digest(doc)}


def _set(path, value):
    def change(doc):
        d = doc
        for k in path[:-1]:
            d = d[k]
        d[path[-1]] = value

    return change


@pytest.mark.parametrize(
    "change, field",
    [
        (_set(["global_chunks", "ok", 0], 1), "global_chunks.ok[0]"),
        (_set(["global_chunks", "cost", 0], -1.0), "global_chunks.cost[0]"),
        (_set(["global_chunks", "mu"], [1.0]), "global_chunks.mu"),
        (_set(["global_chunks", "u", 0], [0.0]), "global_chunks.u"),
        (_set(["global_chunks", "extra"], []), "global_chunks.extra"),
        (_set(["global_chunks"], None), "global_chunks"),
        (_set(["iteration"], 0), "iteration"),
        (_set(["history"], [{"stage": "main"}]), "history"),
        (_set(["optimiser"], {"mu": 1.0}), "optimiser"),
        (_set(["stop_reason"], "done"), "stop_reason"),
    ],
)
def test_a_forged_global_checkpoint_is_refused(problem, uninterrupted, change, field):
    prob, opts = problem
    _, seen = uninterrupted
    doc = _forged(seen[0], change)
    with pytest.raises(UserError) as e:
        Checkpoint.from_json(doc, identity(prob, opts), source="checkpoint.json")
    assert e.value.field.startswith(field), (e.value.field, str(e.value))


def test_a_global_checkpoint_of_partial_chunks_is_refused_by_the_fit(problem, uninterrupted):
    """Rows that are not the whole chunks its iteration count says: the fit refuses it
    before fitting anything."""
    prob, opts = problem
    _, seen = uninterrupted

    def drop_a_row(doc):
        for k in ("u", "cost", "ok", "mu"):
            doc["global_chunks"][k] = doc["global_chunks"][k][:-1]

    doc = _forged(seen[1], drop_a_row)
    ckpt = Checkpoint.from_json(doc, identity(prob, opts), source="checkpoint.json")
    with pytest.raises(UserError, match="whole chunks") as e:
        run_fit(prob, opts, checkpoint=ckpt)
    assert e.value.field == "global_chunks"


def _scale(key, row, factor, col=None):
    def change(doc):
        v = doc["global_chunks"][key]
        if col is None:
            v[row] *= factor
        else:
            v[row][col] *= factor

    return change


@pytest.mark.parametrize(
    "change, field",
    [
        (_scale("cost", 1, 0.5), "global_chunks.cost[1]"),
        (_scale("u", 2, 1.01, col=F_COLUMN), "global_chunks.u[2]"),  # f_T1 off its grid
        (_set(["global_chunks", "ok", 3], False), "global_chunks.ok[3]"),
    ],
)
def test_a_global_checkpoint_of_forged_end_points_is_refused_by_the_fit(
    problem, uninterrupted, change, field
):
    """End points or costs that are not the frozen model's (the digest forged to match):
    the fit evaluates the model at every saved point and refuses them."""
    prob, opts = problem
    _, seen = uninterrupted
    doc = _forged(seen[0], change)
    ckpt = Checkpoint.from_json(doc, identity(prob, opts), source="checkpoint.json")
    with pytest.raises(UserError, match="not of its own end points") as e:
        run_fit(prob, opts, checkpoint=ckpt)
    assert e.value.field == field


@pytest.mark.parametrize(
    "change, field",
    [
        (_set(["global_search", "best_values", "h_T1.y"], "x"), "global_search.best_values.h_T1.y"),
        (_set(["global_search", "basins"], []), "global_search.basins"),
        (_set(["global_search", "basins", 0, "fits"], 0), "global_search.basins[0].fits"),
        (_set(["global_search", "profile", "objective"], [1.0]), "global_search.profile"),
        (_set(["global_search", "equivalent", "spread", "h_T1.y"], -1.0), "global_search.equ"),
        (_set(["global_search", "extra"], 1), "global_search.extra"),
        (_set(["global_search", "best_mu"], 0.0), "global_search.best_mu"),
        (_set(["global_search", "model"], "other"), "global_search.model"),
    ],
)
def test_a_forged_global_report_is_refused(problem, uninterrupted, change, field):
    prob, opts = problem
    _, seen = uninterrupted
    start = next(c for c in seen if c.stage == "start")
    doc = _forged(start, change)
    with pytest.raises(UserError) as e:
        Checkpoint.from_json(doc, identity(prob, opts), source="checkpoint.json")
    assert e.value.field.startswith(field), (e.value.field, str(e.value))


def test_the_report_is_typed_and_its_json_is_the_fit_json_block(problem, uninterrupted):
    prob, opts = problem
    full, seen = uninterrupted
    g = full.global_search
    assert isinstance(g, GlobalReport)
    assert (g.grid_points, g.starts_per_point, g.fits) == (5, 2, 10)
    assert g.basins[0].objective == g.best_objective and g.reached_best == g.basins[0].fits
    assert set(g.best_values) == set(opts.free) and set(g.equivalent.spread) == set(opts.free)
    assert g.best_values["f_T1_hz"] == g.basins[0].frequency_hz
    doc = full.to_json()["global_search"]
    assert tuple(doc) == GLOBAL_KEYS
    assert list(doc["profile"]) == ["f_T1_hz", "objective"]
    assert list(doc["basins"][0]) == ["objective", "fits", "f_T1_hz"]
    assert list(doc["equivalent"]) == ["delta", "fits", "spread"]
    json.dumps(doc, allow_nan=False)
    # Read back from the checkpoint's JSON: the same report.
    start = _read_back(next(c for c in seen if c.stage == "start"), problem)
    assert start.global_search == g
    assert GlobalReport.from_json(doc).to_json() == doc
