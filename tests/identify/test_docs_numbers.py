"""The transcripts and quoted results of README.md and docs/ are the generator's.

Every transcript in the documents sits in a block marked for ``docs/make_docs.py`` (the
one exception named in :data:`NOT_GENERATED`), with the commands the generator runs; the
cheap commands are rerun here, in process, and their output must match the document
number by number. The expensive ones (full fits) and the values quoted from them are
compared with a run in ``tests/e2e/test_docs_transcripts.py``.
"""

import contextlib
import importlib.util
import io
import os
import re
import shlex
import sys

import pytest
from helpers import ROOT

spec = importlib.util.spec_from_file_location("make_docs", ROOT / "docs" / "make_docs.py")
make_docs = importlib.util.module_from_spec(spec)
sys.modules["make_docs"] = make_docs  # its dataclasses look their module up
spec.loader.exec_module(make_docs)

DOCS = {rel: (ROOT / rel).read_text() for rel in make_docs.DOCS}

NOT_GENERATED = {
    # README.md, `identify survey`: twelve fits on two workers and a joint fit (about 11
    # minutes on two cores), shown with lines left out.
    "$ identify survey identify/data/records/survey/fourier_theta*.csv --model linear --workers 2 --out runs/survey_fullturn",
}

FENCE = re.compile(r"^```[^\n]*\n(.*?)^```\n", re.S | re.M)


def _marked_spans(text):
    spans = [m.span() for m in make_docs.BLOCK.finditer(text)]
    return lambda pos: any(a <= pos < b for a, b in spans)


def test_every_transcript_is_in_a_marked_block_with_the_generators_commands():
    seen = set()
    for rel, text in DOCS.items():
        inside = _marked_spans(text)
        for m in FENCE.finditer(text):
            body = m.group(1)
            first = body.split("\n", 1)[0]
            if not first.startswith("$ "):
                continue  # usage lines and code, not a transcript
            if first in NOT_GENERATED:
                assert not inside(m.start())
                continue
            assert inside(m.start()), f"{rel}: a transcript outside a marked block: {first}"
        for name, body in make_docs.blocks(text).items():
            assert name in make_docs.TRANSCRIPTS, f"{rel}: unknown transcript {name}"
            t = make_docs.TRANSCRIPTS[name]
            assert t.shown
            shown = [ln[2:] for ln in body.split("\n") if ln.startswith("$ ")]
            cmds = [s.cmd.split("\n")[0] for s in t.steps]
            assert shown == cmds, (rel, name)
            seen.add(name)
        for name in make_docs.values(text):
            known = set(make_docs.VALUES) | {g.value for g in make_docs.GENERATED.values()}
            assert name in known, f"{rel}: unknown value {name}"
        for name in make_docs.generated(text):
            assert name in make_docs.GENERATED, f"{rel}: unknown generated part {name}"
    shown = {n for n, t in make_docs.TRANSCRIPTS.items() if t.shown}
    assert seen == shown, f"transcripts in no document: {shown - seen}"


def test_transcripts_print_no_wall_times():
    # What varies from run to run is normalised (wall times: "… s").
    elapsed = re.compile(
        r"^\[[#.]+\][^\n]*\d+\.\d+ s\b|\(\d+\.\d+ s\)$|iterations, \d+\.\d+ s;|about \d+ s left",
        re.M,
    )
    for rel, text in DOCS.items():
        for name, body in make_docs.blocks(text).items():
            assert not elapsed.search(body), (rel, name, elapsed.search(body))


def _split_steps(body, transcript):
    """The output of each step of a marked block."""
    out, current = {}, None
    cmds = {s.cmd.split("\n")[0]: s for s in transcript.steps}
    lines = body.split("\n")
    k = 0
    while k < len(lines):
        ln = lines[k]
        if ln.startswith("$ ") and ln[2:] in cmds:
            current = cmds[ln[2:]]
            out[current.cmd] = []
            k += current.cmd.count("\n") + 1
            continue
        if current is not None:
            out[current.cmd].append(ln)
        k += 1
    return {c: "\n".join(v) for c, v in out.items()}


def _run_in_process(cmd, work):
    """``identify ...`` through ``identify.cli.main``, ``head -N FILE`` in Python: what
    they print (stdout, then stderr), normalised as the generator does."""
    from identify.cli import main

    argv = shlex.split(cmd)
    buf_out, buf_err = io.StringIO(), io.StringIO()
    if argv[0] == "head":
        n = int(argv[1].lstrip("-"))
        with open(work / argv[2]) as f:
            text = "".join(f.readline() for _ in range(n))
        return text
    assert argv[0] == "identify", cmd
    cwd = os.getcwd()
    os.chdir(work)
    try:
        with contextlib.redirect_stdout(buf_out), contextlib.redirect_stderr(buf_err):
            try:
                rc = main(argv[1:])
            except SystemExit as e:  # --version, as argparse ends it
                rc = e.code
    finally:
        os.chdir(cwd)
    assert rc == 0, buf_err.getvalue()
    return make_docs.normalise(buf_out.getvalue() + buf_err.getvalue())


CHEAP = [
    (rel, name, step.cmd)
    for rel, text in DOCS.items()
    for name in make_docs.blocks(text)
    for step in make_docs.TRANSCRIPTS[name].steps
    if step.cheap and step.show
]


@pytest.mark.parametrize(("rel", "name", "cmd"), CHEAP, ids=[f"{n}:{c[:40]}" for _, n, c in CHEAP])
def test_cheap_transcripts_match_a_run(rel, name, cmd, tmp_path):
    work = make_docs.prepare(tmp_path)
    t = make_docs.TRANSCRIPTS[name]
    doc = _split_steps(make_docs.blocks(DOCS[rel])[name], t)[cmd]
    run = _run_in_process(cmd, work)
    diff = make_docs.differences(doc, run, t.rel_tol)
    assert not diff, f"{rel}, transcript {name}, `{cmd}`: {diff[:5]}\n--- run:\n{run}"


def test_differences_finds_a_changed_number_and_word():
    doc = "roll 0.5917 Hz: 1.32, misfit 6.1610e+00"
    assert not make_docs.differences(doc, "roll 0.5917 Hz: 1.32, misfit 6.1610e+00", 1e-6)
    assert make_docs.differences(doc, "roll 0.586 Hz: 1.32, misfit 6.1610e+00", 1e-6)
    assert make_docs.differences(doc, "yaw 0.5917 Hz: 1.32, misfit 6.1610e+00", 1e-6)
    assert not make_docs.differences(doc, "roll 0.5917 Hz: 1.33, misfit 6.1610e+00", 0.05)
    assert make_docs.format_value(6.43e5, ".2g") == "6.4e5"
    assert make_docs.format_value(0.4312, ".2g") == "0.43"
