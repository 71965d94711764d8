"""The library's tests stand without the application: no file in tests/flexjax imports
``identify``, and neither does the module-level code of tests/helpers.py."""

import ast
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _imports(tree):
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            yield node.module or ""


def _imports_identify(names):
    return sorted({n for n in names if n == "identify" or n.startswith("identify.")})


def test_no_library_test_imports_identify():
    files = sorted(HERE.glob("*.py"))
    assert len(files) > 10
    found = {f.name: _imports_identify(_imports(ast.parse(f.read_text()))) for f in files}
    assert {k: v for k, v in found.items() if v} == {}


def test_the_helpers_import_identify_only_inside_functions():
    tree = ast.parse((HERE.parent / "helpers.py").read_text())
    top = [n for n in tree.body if isinstance(n, ast.Import | ast.ImportFrom)]
    assert _imports_identify(_imports(ast.Module(body=top, type_ignores=[]))) == []
    # the check sees an import where there is one
    assert _imports_identify(_imports(ast.parse("from identify.cli import main"))) == [
        "identify.cli"
    ]
