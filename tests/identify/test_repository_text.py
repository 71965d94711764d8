"""The repository's text describes the code as it is.

Docstrings, comments and command-line help say what the code does and why; a measured
time belongs to the benchmark that produces it (``benchmarks/results/<script>.json``,
rendered into ``benchmarks/README.md``), where it is regenerated with the machine that
ran it. These tests fail on a measured time quoted in the code's text, on the project's
history in its prose, and on a ``benchmarks/README.md`` that is not what
``benchmarks/make_readme.py`` generates.
"""

from __future__ import annotations

import ast
import importlib.util
import io
import re
import tokenize
from pathlib import Path

from helpers import ROOT

CODE = ("flexjax", "identify")
# Every string literal of these modules is command-line text (help, descriptions, messages).
CLI = ("identify/cli.py", "identify/commands")

# A number followed by a unit of time, a cost in simulations, or a speed ratio. Numbers in
# e-notation (1e-9 s, 1e308 s) are tolerances and limits, not measurements.
_NUM = r"(?<![\w.])(?<!e-)(?<!e\+)\d+(?:\.\d+)?"
TIMING = re.compile(
    rf"{_NUM}\s?(?:s|ms|us|µs|secs?|seconds?)(?![\w^*/])"
    rf"|{_NUM}-(?:ms|us|µs)\b"
    rf"|{_NUM}\s?(?:x|times)\s+(?:faster|slower|cheaper|costlier|the speed)\b"
    rf"|{_NUM}\s+(?:forward\s+)?simulations?\b"
    r"|speed-?ups?\s+of\s+\d",
    re.IGNORECASE,
)

# Physical quantities and settings (a timeout) that are durations, not measured run times,
# each allowed only in the file that states it (None: anywhere).
ALLOWED = {
    (None, "1.69 s"),  # the step period (Tadikonda 1997), anywhere
    ("identify/commands/psd.py", "20.48 s"),  # the Welch segment: 2048 samples at 100 Hz
    ("identify/losses/_welch.py", "20.48 s"),
    ("identify/fit/_problem.py", "20.48 s"),
    ("flexjax/_steady.py", "160 s"),  # the OP1 system mode's time constant
    ("flexjax/_sensitivity.py", "10 ms"),  # how fast the gyroscopic terms change
    ("flexjax/_replay.py", "10 ms"),
    ("identify/_signals.py", "0.5 s"),  # a timeout the code sets
}

HISTORY = re.compile(r"session|\bVM\b|load average", re.IGNORECASE)
PROSE = ("README.md", "docs", "flexjax", "identify", "benchmarks/README.md")
PROSE_SUFFIXES = {".md", ".py", ".toml", ".txt", ".sh", ".cfg", ".ini", ".yaml", ".yml"}


def _python_files(roots=CODE, base: Path = ROOT):
    for r in roots:
        yield from sorted(p for p in (base / r).rglob("*.py") if "__pycache__" not in p.parts)


def _is_cli(rel: str) -> bool:
    return any(rel == c or rel.startswith(c + "/") for c in CLI)


def code_texts(path: Path, rel: str):
    """``(line, kind, text)`` for every docstring (and attribute docstring: a string
    expression statement), comment and help text of one file; every string literal of the
    command-line modules."""
    src = path.read_text(encoding="utf-8")
    tree = ast.parse(src, filename=str(path))
    cli = _is_cli(rel)
    # Format specs of f-strings ("{x:5s}") are not text.
    specs = {
        id(c)
        for n in ast.walk(tree)
        if isinstance(n, ast.FormattedValue) and n.format_spec is not None
        for c in ast.walk(n.format_spec)
    }
    docs = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant):
            if isinstance(node.value.value, str):
                docs.add(id(node.value))
                yield node.value.lineno, "docstring", node.value.value
        elif isinstance(node, ast.Call):
            for kw in node.keywords:
                if kw.arg in ("help", "description", "epilog", "usage") and not cli:
                    for c in ast.walk(kw.value):
                        if isinstance(c, ast.Constant) and isinstance(c.value, str):
                            yield c.lineno, "help text", c.value
        elif cli and isinstance(node, ast.Constant) and isinstance(node.value, str):
            if id(node) in specs or id(node) in docs:
                continue
            yield node.lineno, "CLI text", node.value
    for tok in tokenize.generate_tokens(io.StringIO(src).readline):
        if tok.type == tokenize.COMMENT:
            yield tok.start[0], "comment", tok.string


def timing_violations(roots=CODE, base: Path = ROOT) -> list[str]:
    found = []
    for path in _python_files(roots, base):
        rel = path.relative_to(base).as_posix()
        for line, kind, text in code_texts(path, rel):
            for m in TIMING.finditer(text):
                if (rel, m.group(0)) in ALLOWED or (None, m.group(0)) in ALLOWED:
                    continue
                at = line + text.count("\n", 0, m.start()) if kind != "comment" else line
                context = " ".join(text[max(0, m.start() - 50) : m.end() + 20].split())
                found.append(f"{rel}:{at}: {kind} quotes {m.group(0)!r}: ...{context}...")
    return found


def _prose_files(base: Path = ROOT):
    for r in PROSE:
        p = base / r
        if p.is_file():
            yield p
        elif p.is_dir():
            for f in sorted(p.rglob("*")):
                if f.is_file() and f.suffix in PROSE_SUFFIXES and "__pycache__" not in f.parts:
                    yield f


def history_violations(base: Path = ROOT) -> list[str]:
    found = []
    for path in _prose_files(base):
        for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            if HISTORY.search(line):
                found.append(f"{path.relative_to(base).as_posix()}:{i}: {line.strip()[:120]}")
    return found


def _make_readme():
    spec = importlib.util.spec_from_file_location(
        "bench_make_readme", ROOT / "benchmarks" / "make_readme.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_no_measured_time_in_code_text():
    found = timing_violations()
    assert not found, (
        "measured times in docstrings, comments or help (name the benchmark instead):\n"
        + "\n".join(found)
    )


def test_no_project_history_in_prose():
    found = history_violations()
    assert not found, "the project's history in its prose (git keeps it):\n" + "\n".join(found)


def test_benchmarks_readme_is_generated():
    text = (ROOT / "benchmarks" / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 250
    assert text == _make_readme().render(), (
        "benchmarks/README.md differs from what benchmarks/make_readme.py generates: "
        "run `make bench-readme`"
    )


def test_the_scans_find_a_planted_violation(tmp_path):
    """The scans can fail: a planted timing in each kind of text, and a planted history
    line, are all found (and an allowed physical quantity is not)."""
    pkg = tmp_path / "identify" / "commands"
    pkg.mkdir(parents=True)
    (tmp_path / "flexjax").mkdir()
    (tmp_path / "flexjax" / "m.py").write_text(
        '"""Simulates 60 s of stepping in 0.80 s."""\n'
        "x = 1  # compiles in 15 s instead of 10 s\n"
        "def f():\n"
        '    """The Jacobian costs 6.2 simulations, 5x faster, 1.2 times slower."""\n'
        "# the solve takes 3.4 us of a 4.5-us field evaluation\n"
        'ap.add_argument("--n", help="about 350 us a step")\n'
    )
    (pkg / "psd.py").write_text('p.add_argument("--rate", help="step rate (1/1.69 s)")\n')
    (pkg / "fit.py").write_text('CHOICES = "kvaerno5 (about 7x slower, 2.5 ms a step)"\n')
    found = timing_violations(base=tmp_path)
    quoted = {f.split(" quotes ")[1].split(":")[0] for f in found}
    assert quoted >= {"'60 s'", "'0.80 s'", "'15 s'", "'10 s'", "'6.2 simulations'"}
    assert {"'5x faster'", "'1.2 times slower'", "'350 us'", "'7x slower'", "'2.5 ms'"} <= quoted
    assert {"'3.4 us'", "'4.5-us'"} <= quoted
    assert not any("1.69" in f for f in found)
    assert any(f.startswith("flexjax/m.py:2: comment") for f in found)
    assert any(f.startswith("flexjax/m.py:4: docstring") for f in found)

    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "x.md").write_text("Measured in session 17 on the VM at load average 2.\n")
    assert len(history_violations(base=tmp_path)) == 1
