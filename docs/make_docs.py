"""Regenerate the transcripts and quoted results of README.md and docs/*.md (`make docs`).

Every transcript in the documents sits between explicit markers,

    <!-- transcript: NAME -->
    ```
    $ identify ...
    (its output)
    ```
    <!-- /transcript -->

and every number quoted from a run in prose between ``<!-- value: NAME -->`` and
``<!-- /value -->``. This script runs the commands of :data:`TRANSCRIPTS` (the
installed ``identify`` of the virtual environment, through ``bash``, in a scratch folder
where ``identify/`` points to the repository's, so that the paths shown are the
repository's), normalises what varies from run to run (:func:`normalise`: wall times
become ``… s``) and rewrites the marked blocks; then it reads the quoted values
(:data:`VALUES`) from the runs' ``fit.json`` files. Text outside the markers is never
touched.

    python docs/make_docs.py                 # every transcript and value
    python docs/make_docs.py --only psd,fem  # some transcripts (and the values they give)
    python docs/make_docs.py --cheap         # only the cheap ones (seconds each)
    python docs/make_docs.py --check         # compare instead of writing; exit 1 on a difference

``tests/identify/test_docs_numbers.py`` reruns the cheap transcripts in process and
compares them with the documents; ``tests/e2e/test_docs_transcripts.py`` the expensive
ones (full fits).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import re
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = ("README.md", "docs/flight-records.md", "docs/fit.md", "docs/model.md", "docs/survey.md")

FLIGHT = "identify/data/records/flight_theta0_800hz.csv"


@dataclasses.dataclass(frozen=True)
class Step:
    """One command of a transcript, shown as ``$ cmd`` followed by its output (stdout and
    stderr as the terminal interleaves them)."""

    cmd: str
    cheap: bool = True
    """Seconds, not minutes: rerun by the default test tier."""
    show: bool = True
    """Show the output (``False``: the command line only, e.g. a command that prints
    nothing of interest or whose output another step shows)."""


@dataclasses.dataclass(frozen=True)
class Transcript:
    steps: tuple[Step, ...]
    rel_tol: float = 1e-6
    """Relative tolerance on the numbers when a test compares a rerun with the document:
    a fit's path differs in the last digits from one machine to another."""
    shown: bool = True
    """In a document; ``False``: run only for the values it gives (:data:`VALUES`)."""

    @property
    def cheap(self) -> bool:
        return all(s.cheap for s in self.steps)


TRANSCRIPTS: dict[str, Transcript] = {
    "frequencies": Transcript(
        (Step("identify frequencies --theta 0 --array-modes 5 --sail-modes 5"),)
    ),
    "simulate": Transcript(
        (
            Step(
                "identify simulate --theta 0 --duration 20 --out sim.csv --plot sim.png",
                cheap=False,
            ),
            Step("head -3 sim.csv", cheap=False),  # the file the step before writes
        )
    ),
    "psd": Transcript(
        (
            Step(
                "identify synth --theta 0 --params table5 --duration 80 --fs 100 --noise-urad 0.02"
                " \\\n      --sensor corrected --seed 1 --out rec.csv",
                cheap=False,
            ),
            Step(
                "identify psd identify/data/records/goes8_theta0_table5.csv "
                "identify/data/records/goes8_theta0_nominal.csv --plot psd.png"
            ),
        )
    ),
    "fem": Transcript(
        (
            Step(
                "identify fem identify/data/cts_like_array.toml --modes 6 --out cts_like.toml "
                "--plot modes.png"
            ),
        )
    ),
    "fit": Transcript(
        (Step("identify fit --theta 0 --out runs/fit_theta0", cheap=False),), rel_tol=0.05
    ),
    "fit-f": Transcript(
        (
            Step(
                "identify fit --theta 0 --free f_T1_hz --no-plots --out runs/fit_theta0_f",
                cheap=False,
            ),
        ),
        rel_tol=0.05,
        shown=False,
    ),
    "fit-90": Transcript(
        (
            Step(
                "identify fit --theta 90 --record identify/data/records/goes8_theta90_table5.csv "
                "--model linear --max-iter 60 --no-plots --out runs/fit_theta90_linear",
                cheap=False,
            ),
        ),
        rel_tol=0.05,
        shown=False,
    ),
    "flight-header": Transcript((Step("identify --version"), Step(f"head -23 {FLIGHT}"))),
    "flight-psd": Transcript((Step(f"identify psd {FLIGHT} --plot flight_psd.png"),)),
    "sweep": Transcript(
        (Step("identify sweep --theta 0 --param h_T1.x --values -3:0:31 --out runs/sweep_h_T1x"),)
    ),
    "flight-fit": Transcript(
        (Step(f"identify fit --theta 0 --record {FLIGHT} --out runs/flight_theta0", cheap=False),),
        rel_tol=0.05,
    ),
}


def _fit_json(run: str) -> Callable[[Path], dict]:
    def read(work: Path) -> dict:
        return json.loads((work / "runs" / run / "fit.json").read_text())

    return read


@dataclasses.dataclass(frozen=True)
class Value:
    """A number quoted in prose: ``transcript`` makes it, ``get`` reads it from the
    result (the parsed ``fit.json``), ``fmt`` formats it (``None``: ``get`` gives the
    text)."""

    transcript: str
    get: Callable[[dict], float | str]
    run: str
    fmt: str | None = ".2g"


def _latex_g(x: float) -> str:
    """``x`` to 3 significant digits, as ``$1.32\\times10^{7}$`` where it needs an exponent."""
    text = format(x, ".3g")
    if "e" not in text:
        return text
    mant, exp = text.split("e")
    return f"${mant}\\times10^{{{int(exp)}}}$"


def _misfits(j: dict) -> str:
    return f"{_latex_g(j['initial_loss'])} → {_latex_g(j['final_loss'])}"


def _main_iterations(j: dict) -> str:
    return str(j["iterations_by_stage"].get("main", j["iterations"]))


def _se(name: str) -> Callable[[dict], float]:
    return lambda j: _flat(j["standard_errors"])[name]


def _se_percent(name: str) -> Callable[[dict], float]:
    """The standard error of `name` in percent of its fitted value."""
    return lambda j: 100 * _flat(j["standard_errors"])[name] / abs(_flat(j["parameters"])[name])


def _se_over_start(name: str) -> Callable[[dict], float]:
    """The standard error of `name` over the magnitude of its start (finite-element) value."""
    return lambda j: _flat(j["standard_errors"])[name] / abs(_flat(j["initial_parameters"])[name])


def _off_table5(name: str, theta_deg: float) -> Callable[[dict], float]:
    """The fitted `name` minus its Table 5 value at `theta_deg`."""
    return lambda j: _flat(j["parameters"])[name] - _table5(theta_deg)[name]


def _weak_std_u(name: str) -> Callable[[dict], float]:
    """The standard deviation [u units] of the singular combination in which `name` loads
    most (``identifiability.combinations`` of fit.json)."""

    def get(j: dict) -> float:
        combos = j["identifiability"]["combinations"]
        return max(combos, key=lambda c: abs(c["loadings"].get(name, 0.0)))["std_u"]

    return get


VALUES: dict[str, Value] = {
    "fit-ratio": Value("fit", lambda j: j["fit_quality"]["ratio"], "fit_theta0"),
    "fit-f-ratio": Value("fit-f", lambda j: j["fit_quality"]["ratio"], "fit_theta0_f"),
    "flight-ratio": Value("flight-fit", lambda j: j["fit_quality"]["ratio"], "flight_theta0"),
    "flight-identifiable": Value(
        "flight-fit",
        lambda j: ", ".join(f"`{n}`" for n in j["identifiable"]),
        "flight_theta0",
        None,
    ),
    "fit-misfits": Value("fit", _misfits, "fit_theta0", None),
    "fit-90-misfits": Value("fit-90", _misfits, "fit_theta90_linear", None),
    "fit-90-iterations": Value("fit-90", _main_iterations, "fit_theta90_linear", None),
    "se-pct-h_T1.y-0": Value("fit", _se_percent("h_T1.y"), "fit_theta0", ".2g"),
    "se-pct-f_T1_hz-0": Value("fit", _se_percent("f_T1_hz"), "fit_theta0", ".2g"),
    "se-pct-h_IP1.z-0": Value("fit", _se_percent("h_IP1.z"), "fit_theta0", ".2g"),
    "se-alpha_IP1.y-0": Value("fit", _se("alpha_IP1.y"), "fit_theta0", ".2g"),
    "se-alpha_T1.z-0": Value("fit", _se("alpha_T1.z"), "fit_theta0", ".2f"),
    "se-alpha_IP1.z-0": Value("fit", _se("alpha_IP1.z"), "fit_theta0", ".2g"),
    "se-h_IP1.x-0": Value("fit", _se("h_IP1.x"), "fit_theta0", ".2g"),
    "se-pct-h_T1.y-90": Value("fit-90", _se_percent("h_T1.y"), "fit_theta90_linear", ".2g"),
    "se-pct-f_T1_hz-90": Value("fit-90", _se_percent("f_T1_hz"), "fit_theta90_linear", ".2g"),
    "se-pct-h_IP1.z-90": Value("fit-90", _se_percent("h_IP1.z"), "fit_theta90_linear", ".2g"),
    "se-alpha_IP1.y-90": Value("fit-90", _se("alpha_IP1.y"), "fit_theta90_linear", ".2g"),
    "se-alpha_T1.z-90": Value("fit-90", _se("alpha_T1.z"), "fit_theta90_linear", ".2f"),
    "se-alpha_IP1.z-90": Value("fit-90", _se("alpha_IP1.z"), "fit_theta90_linear", ".2g"),
    "se-h_IP1.x-90": Value("fit-90", _se("h_IP1.x"), "fit_theta90_linear", ".2g"),
    "se-alpha_IP1.x-0": Value("fit", _se("alpha_IP1.x"), "fit_theta0", ".2f"),
    "se-over-start-alpha_IP1.x-0": Value("fit", _se_over_start("alpha_IP1.x"), "fit_theta0", ".3g"),
    "se-over-start-alpha_IP1.y-0": Value("fit", _se_over_start("alpha_IP1.y"), "fit_theta0", ".2g"),
    "off-alpha_T1.z-0": Value("fit", _off_table5("alpha_T1.z", 0.0), "fit_theta0", "+.2f"),
    "off-h_T1.x-0": Value("fit", _off_table5("h_T1.x", 0.0), "fit_theta0", "+.2f"),
    "weak-std-u-0": Value("fit", _weak_std_u("alpha_T1.z"), "fit_theta0", ".2g"),
    "weak-std-u-90": Value("fit-90", _weak_std_u("alpha_T1.z"), "fit_theta90_linear", ".2g"),
}


def _flat(nested: dict) -> dict[str, float | None]:
    from identify.parameters import NAMES

    out = {}
    for n in NAMES:
        group, _, axis = n.partition(".")
        out[n] = nested[group]["xyz".index(axis)] if axis else nested[group]
    return out


def _table5(theta_deg: float) -> dict[str, float]:
    import flexjax as fj
    from identify.parameters import read_values

    sc = fj.load_spacecraft(
        ROOT / "identify" / "data" / "goes8.toml", variant="table5", theta_deg=theta_deg
    )
    return read_values(sc)


def fit_table(work: Path) -> str:
    """docs/fit.md, "What a record determines": the fits at 0 and 90 deg against Table 5,
    and the largest distance of a fitted value from the truth in standard errors."""
    from identify.parameters import NAMES

    runs = [(0.0, "fit_theta0"), (90.0, "fit_theta90_linear")]
    cols = []
    for theta, run in runs:
        j = _fit_json(run)(work)
        cols.append(
            (_table5(theta), _flat(j["parameters"]), _flat(j["standard_errors"]), j["identifiable"])
        )
    head = "| parameter | Table 5, 0 deg | fitted | std err | id. | Table 5, 90 deg | fitted | std err | id. |"
    rows = [head, "|---|---:|---:|---:|:--:|---:|---:|---:|:--:|"]
    zmax = 0.0
    for n in NAMES:
        cells = [f"`{n}`"]
        for truth, fitted, se, ident in cols:
            cells += [f"{truth[n]:.4f}", f"{fitted[n]:.4f}", f"{se[n]:.3g}"]
            cells.append("yes" if n in ident else "no")
            zmax = max(zmax, abs(fitted[n] - truth[n]) / se[n])
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n", f"{zmax:.2g}"


@dataclasses.dataclass(frozen=True)
class Generated:
    """A part of a document (a table) made from the results of ``transcripts``; ``make``
    returns the text and, if ``value`` is set, that value's text."""

    transcripts: tuple[str, ...]
    make: Callable[[Path], tuple[str, str]]
    value: str | None = None


GENERATED: dict[str, Generated] = {
    "fit-table": Generated(("fit", "fit-90"), fit_table, value="fit-table-zmax"),
}


def format_value(x: float, fmt: str) -> str:
    """``x`` as the documents print it: ``6.4e+05`` becomes ``6.4e5``."""
    text = format(x, fmt)
    m = re.fullmatch(r"(-?[\d.]+)e([+-])0*(\d+)", text)
    if m:
        text = f"{m[1]}e{'-' if m[2] == '-' else ''}{m[3]}"
    return text


# ---- normalisation: what changes from run to run becomes "…"

_TIME = r"\d+(?:\.\d+)?"
_NORMALISE = (
    # the elapsed time of a progress bar's line: "[##....] iter ... 27.1 s  note"
    (re.compile(rf"^(\[[#.]+\][^\n]*?/\d+) +{_TIME}( s\b)", re.M), r"\1  …\2"),
    # the time a progress line expects the stage still to take
    (re.compile(rf"\(about {_TIME} s left\)"), "(about … s left)"),
    # and of a stage message: "... 27.1 s  note"
    (re.compile(rf"(of start\)\s+){_TIME} s\b"), r"\1… s"),
    (re.compile(rf"\({_TIME} s\)$", re.M), "(… s)"),
    (re.compile(rf"(iterations, ){_TIME} s;"), r"\1… s;"),
    (re.compile(rf"(points in ){_TIME} s"), r"\1… s"),
    (re.compile(rf"(points, ){_TIME} s$", re.M), r"\1… s"),
    (re.compile(r", \d+\.\d+ s\)"), ", … s)"),  # "wrote rec.csv (8000 samples at 100 Hz, 87.7 s)"
    # the repository's own path (the bundled records are found through the package)
    (re.compile(re.escape(f"{ROOT}/")), ""),
    # XLA's warnings about slow compilations (stderr, machine-dependent)
    (
        re.compile(
            r"^E\d{4} [^\n]*slow_operation_alarm[^\n]*\n(?:(?:\*+|\[Compiling[^\n]*|)\n)*", re.M
        ),
        "",
    ),
)


def normalise(text: str) -> str:
    """The run-to-run differences of a transcript removed: wall times, the repository's
    location, XLA's warnings about slow compilations."""
    for pat, rep in _NORMALISE:
        text = pat.sub(rep, text)
    return "\n".join(line.rstrip() for line in text.split("\n"))


# ---- running


def prepare(work: Path) -> Path:
    """``work`` as a scratch folder where ``identify/`` is the repository's (paths print
    as in the repository, outputs stay out of it)."""
    work.mkdir(parents=True, exist_ok=True)
    link = work / "identify"
    if not link.exists():
        os.symlink(ROOT / "identify", link)
    return work


def run_step(step: Step, work: Path) -> str:
    """``$ cmd`` and the command's output, normalised."""
    env = dict(os.environ, PYTHONUNBUFFERED="1", COLUMNS="100")
    env["PATH"] = f"{ROOT / '.venv' / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    p = subprocess.run(
        ["bash", "-c", step.cmd],
        cwd=work,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        timeout=3600,
    )
    if p.returncode != 0:
        raise RuntimeError(f"{step.cmd!r} exited with {p.returncode}:\n{p.stdout}")
    out = normalise(p.stdout) if step.show else ""
    return f"$ {step.cmd}\n{out}"


def run_transcript(t: Transcript, work: Path) -> str:
    return "".join(run_step(s, work) for s in t.steps)


# ---- the documents

BLOCK = re.compile(
    r"(<!-- transcript: (?P<name>[\w-]+) -->\n```[^\n]*\n)(?P<body>.*?)(```\n<!-- /transcript -->)",
    re.S,
)
VALUE = re.compile(r"(<!-- value: (?P<name>[\w-]+) -->)(?P<body>.*?)(<!-- /value -->)", re.S)
GENERATED_BLOCK = re.compile(
    r"(<!-- generated: (?P<name>[\w-]+) -->\n)(?P<body>.*?)(<!-- /generated -->)", re.S
)


def blocks(text: str) -> dict[str, str]:
    """The marked transcripts of a document: name -> body."""
    return {m["name"]: m["body"] for m in BLOCK.finditer(text)}


def values(text: str) -> dict[str, str]:
    """The marked values of a document: name -> text."""
    return {m["name"]: m["body"] for m in VALUE.finditer(text)}


def generated(text: str) -> dict[str, str]:
    """The marked generated parts (tables) of a document: name -> text."""
    return {m["name"]: m["body"] for m in GENERATED_BLOCK.finditer(text)}


def replace_marked(
    text: str, bodies: dict[str, str], quoted: dict[str, str], made: dict[str, str] | None = None
) -> str:
    def sub(table):
        def one(m):
            body = table.get(m["name"])
            return m.group(0) if body is None else m.group(1) + body + m.group(4)

        return one

    text = BLOCK.sub(sub(bodies), text)
    text = GENERATED_BLOCK.sub(sub(made or {}), text)
    return VALUE.sub(sub(quoted), text)


# ---- comparison (tests and --check)

_NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")


def tokens(text: str) -> list[str | float]:
    """Numbers as floats, the rest as whitespace-separated words."""
    out: list[str | float] = []
    for word in text.split():
        pos = 0
        for m in _NUMBER.finditer(word):
            if m.start() > pos:
                out.append(word[pos : m.start()])
            out.append(float(m.group(0)))
            pos = m.end()
        if pos < len(word):
            out.append(word[pos:])
    return out


def differences(doc: str, run: str, rel_tol: float) -> list[str]:
    """Where ``run`` differs from ``doc``: words exactly, numbers within ``rel_tol``
    (relative to the larger, or absolutely below 1e-12)."""
    a, b = tokens(doc), tokens(run)
    if len(a) != len(b):
        return [f"{len(a)} tokens in the document, {len(b)} in the run"]
    bad = []
    for x, y in zip(a, b, strict=True):
        if isinstance(x, float) and isinstance(y, float):
            if not math.isclose(x, y, rel_tol=rel_tol, abs_tol=1e-12):
                bad.append(f"{x!r} in the document, {y!r} in the run")
        elif x != y:
            bad.append(f"{x!r} in the document, {y!r} in the run")
    return bad


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", help="comma list of transcripts (default: all)")
    ap.add_argument("--cheap", action="store_true", help="only the cheap transcripts")
    ap.add_argument("--check", action="store_true", help="compare, do not write")
    ap.add_argument(
        "--work",
        metavar="DIR",
        help="run in DIR and keep its outputs (default: a temporary folder); each "
        "transcript is also saved as DIR/transcripts/NAME.txt",
    )
    ap.add_argument(
        "--reuse",
        action="store_true",
        help="take the transcripts saved in --work DIR instead of running them again",
    )
    args = ap.parse_args(argv)
    names = list(TRANSCRIPTS)
    if args.only:
        names = args.only.split(",")
        unknown = [n for n in names if n not in TRANSCRIPTS]
        if unknown:
            ap.error(f"unknown transcripts {unknown}; expected some of {list(TRANSCRIPTS)}")
    if args.cheap:
        names = [n for n in names if TRANSCRIPTS[n].cheap]
    if args.reuse and not args.work:
        ap.error("--reuse needs --work DIR")
    bodies, quoted = {}, {}
    failed = False
    with tempfile.TemporaryDirectory(prefix="flexjax-docs-") as tmp:
        work = prepare(Path(args.work).resolve() if args.work else Path(tmp))
        saved = work / "transcripts"
        saved.mkdir(exist_ok=True)
        for name in names:
            cache = saved / f"{name}.txt"
            if args.reuse and cache.exists():
                bodies[name] = normalise(cache.read_text())
                continue
            print(f"make_docs: {name}", file=sys.stderr)
            try:
                bodies[name] = run_transcript(TRANSCRIPTS[name], work)
            except RuntimeError as e:  # the others still run; this block stays as it is
                print(f"make_docs: {name} failed: {e}", file=sys.stderr)
                failed = True
                continue
            cache.write_text(bodies[name])
        for key, v in VALUES.items():
            if v.transcript in bodies and (work / "runs" / v.run / "fit.json").exists():
                x = v.get(_fit_json(v.run)(work))
                quoted[key] = x if v.fmt is None else format_value(x, v.fmt)
        made = {}
        for key, g in GENERATED.items():
            if all(t in bodies for t in g.transcripts):
                made[key], value = g.make(work)
                if g.value:
                    quoted[g.value] = value
    for rel in DOCS:
        path = ROOT / rel
        text = path.read_text()
        if args.check:
            for name, body in blocks(text).items():
                if name in bodies:
                    diff = differences(body, bodies[name], TRANSCRIPTS[name].rel_tol)
                    if diff:
                        failed = True
                        print(f"{rel}: transcript {name}: {diff[:5]}", file=sys.stderr)
            for name, body in generated(text).items():
                if name in made and differences(body, made[name], 0.05):
                    failed = True
                    print(f"{rel}: table {name} differs from the run", file=sys.stderr)
            for name, body in values(text).items():
                if name in quoted and body != quoted[name]:
                    failed = True
                    print(f"{rel}: value {name}: {body} against {quoted[name]}", file=sys.stderr)
            continue
        new = replace_marked(text, bodies, quoted, made)
        if new != text:
            path.write_text(new)
            print(f"make_docs: wrote {rel}", file=sys.stderr)
    missing = {n for n in names if TRANSCRIPTS[n].shown} - {
        n for rel in DOCS for n in blocks((ROOT / rel).read_text())
    }
    if missing:
        print(f"make_docs: no marked block for {sorted(missing)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
