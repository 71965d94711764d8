"""The library speaks in its own terms; the command line speaks in flags.

A library message (exception, progress line, report text) names a setting by the
library's name for it, in backticks (`` `theta_deg` ``: :mod:`identify._errors`); the
command line shows it as its flag (:data:`identify.commands._args.FLAGS`). These tests
fail on a command-line flag in a string of a library module, on a setting a library
message names that the command line cannot render, and on a library refusal that reaches
the user without its flag.
"""

from __future__ import annotations

import argparse
import ast
import re
from pathlib import Path

import pytest
from helpers import ROOT, cli

from identify._errors import UserError, render_fields
from identify.cli import build_parser
from identify.commands._args import FLAGS, flag_text

LIBRARY = ("flexjax", "identify")
CLI = ("identify/cli.py", "identify/commands")
TABLE5_THETA0 = ROOT / "identify" / "data" / "records" / "goes8_theta0_table5.csv"


def _flags(parser: argparse.ArgumentParser) -> set[str]:
    """Every long option of `parser` and of its sub-commands' parsers."""
    out: set[str] = set()
    for action in parser._actions:
        out.update(s for s in action.option_strings if s.startswith("--"))
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                out |= _flags(sub)
    return out


# --help and --version are argparse's own, never a setting of the library.
CLI_FLAGS = _flags(build_parser()) - {"--help", "--version"}


def _library_files():
    for root in LIBRARY:
        for p in sorted((ROOT / root).rglob("*.py")):
            rel = p.relative_to(ROOT).as_posix()
            if "__pycache__" in p.parts or any(rel == c or rel.startswith(c + "/") for c in CLI):
                continue
            yield p, rel


def _strings(path: Path):
    """``(line, text)`` of every string literal of `path` that is not a docstring
    (a string expression statement: module, class, function and attribute docstrings),
    the literal parts of f-strings included."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    docs = set()
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list):
            for st in body:
                if isinstance(st, ast.Expr) and isinstance(st.value, ast.Constant):
                    docs.add(id(st.value))
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs:
            yield node.lineno, node.value


def test_the_flag_list_is_the_parsers():
    # The scan below is only as good as its list: the parsers give it, and it holds the
    # flags the library used to name.
    assert {"--theta", "--params", "--resume", "--free", "--nonlinear-window", "--out"} <= CLI_FLAGS
    assert len(CLI_FLAGS) > 40


def test_no_library_string_names_a_cli_flag():
    flag = re.compile(
        r"(?<![\w-])("
        + "|".join(re.escape(f) for f in sorted(CLI_FLAGS, key=len, reverse=True))
        + r")(?![\w-])"
    )
    found = [
        f"{rel}:{line}: {m.group(1)} in {text[:80]!r}"
        for path, rel in _library_files()
        for line, text in _strings(path)
        for m in flag.finditer(text)
    ]
    assert not found, (
        "library messages name command-line flags; name the setting in backticks "
        "(`theta_deg`) and map it in identify/commands/_args.py FLAGS:\n" + "\n".join(found)
    )


def test_every_setting_a_library_message_names_has_a_flag():
    # A name in backticks that FLAGS lacks would reach the command line's user as the
    # library's name, backticks and all.
    ref = re.compile(r"(?<!`)`([A-Za-z_]\w*)`(?!`)")
    missing = [
        f"{rel}:{line}: `{m.group(1)}`"
        for path, rel in _library_files()
        for line, text in _strings(path)
        for m in ref.finditer(text)
        if m.group(1) not in FLAGS
    ]
    assert not missing, "settings without a flag in FLAGS:\n" + "\n".join(missing)


def test_the_table_maps_to_flags_the_parsers_have():
    assert set(FLAGS.values()) <= CLI_FLAGS, set(FLAGS.values()) - CLI_FLAGS


def test_rendering_replaces_known_settings_only():
    text = "`theta_deg` 45 differs; continue with `resume`; `not_a_setting` and ``code``"
    assert (
        flag_text(text)
        == "--theta 45 differs; continue with --resume; `not_a_setting` and ``code``"
    )
    assert render_fields("`a` and `b`", {"a": "A"}) == "A and `b`"


def test_a_library_refusal_names_the_setting_and_the_cli_its_flag():
    from identify.fit import fit_angle

    with pytest.raises(UserError) as info:
        fit_angle(0.0, 45.0, "rec.csv")
    assert info.value.field == "theta_deg"
    assert "`theta_deg` 45" in str(info.value)
    assert "--theta" not in str(info.value)

    p = cli("fit", "--record", TABLE5_THETA0, "--theta", "45", check=False)
    assert p.returncode == 2, p.stderr
    last = p.stderr.strip().splitlines()[-1]
    assert last.startswith("identify fit: error: "), last
    assert "the record was taken at theta = 0 deg, the fit asks for --theta 45" in last, last
    assert "`" not in last, last
