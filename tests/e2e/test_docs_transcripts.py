"""The expensive transcripts of README.md and docs/ (full fits, simulations) and the values
quoted from them match a run of ``docs/make_docs.py``'s commands.

Each marked transcript with an expensive step is rerun as the generator runs it (the
installed ``identify``, a scratch folder); its numbers must match the document's within
the transcript's tolerance (a fit's path differs in the last digits from one machine to
another), its words exactly. The values quoted in prose and the generated tables are
then made from the same runs and compared. Minutes per transcript.
"""

import importlib.util
import sys

import pytest
from helpers import ROOT

spec = importlib.util.spec_from_file_location("make_docs", ROOT / "docs" / "make_docs.py")
make_docs = importlib.util.module_from_spec(spec)
sys.modules["make_docs"] = make_docs  # its dataclasses look their module up
spec.loader.exec_module(make_docs)

DOCS = {rel: (ROOT / rel).read_text() for rel in make_docs.DOCS}
EXPENSIVE = [n for n, t in make_docs.TRANSCRIPTS.items() if not t.cheap]


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return make_docs.prepare(tmp_path_factory.mktemp("docs"))


@pytest.fixture(scope="module")
def runs(work):
    return {}


def _run(name, work, runs):
    if name not in runs:
        runs[name] = make_docs.run_transcript(make_docs.TRANSCRIPTS[name], work)
    return runs[name]


@pytest.mark.slow
@pytest.mark.parametrize("name", EXPENSIVE)
def test_expensive_transcript_matches_a_run(name, work, runs):
    t = make_docs.TRANSCRIPTS[name]
    run = _run(name, work, runs)
    for rel, text in DOCS.items():
        body = make_docs.blocks(text).get(name)
        if body is None:
            continue
        diff = make_docs.differences(body, run, t.rel_tol)
        assert not diff, f"{rel}, transcript {name}: {diff[:5]}\n--- run:\n{run}"
    for key, v in make_docs.VALUES.items():
        if v.transcript != name:
            continue
        x = v.get(make_docs._fit_json(v.run)(work))
        for rel, text in DOCS.items():
            quoted = make_docs.values(text).get(key)
            if quoted is None:
                continue
            if v.fmt is None:
                diff = make_docs.differences(quoted, x, 0.05)
                assert not diff, f"{rel}, value {key}: {quoted} in the document, {x} in the run"
            else:
                assert float(quoted) == pytest.approx(x, rel=0.1), (rel, key, quoted, x)


@pytest.mark.slow
@pytest.mark.parametrize("name", list(make_docs.GENERATED))
def test_generated_tables_match_a_run(name, work, runs):
    g = make_docs.GENERATED[name]
    for t in g.transcripts:
        _run(t, work, runs)
    table, value = g.make(work)
    for rel, text in DOCS.items():
        body = make_docs.generated(text).get(name)
        if body is not None:
            diff = make_docs.differences(body, table, 0.05)
            assert not diff, f"{rel}, table {name}: {diff[:5]}"
        quoted = make_docs.values(text).get(g.value) if g.value else None
        if quoted is not None:
            assert float(quoted) == pytest.approx(float(value), rel=0.2), (rel, g.value)
