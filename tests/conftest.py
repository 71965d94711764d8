"""Test configuration: float64 everywhere, before any array exists.

Tiers: ``tests/flexjax/`` (the library, without ``identify``), ``tests/identify/`` (the
application, in process) and ``tests/e2e/`` (whole processes: CLI fits, the Dask survey,
notebooks, the installed wheel), marked ``e2e`` here and left out of the default run.
"""

import sys
from pathlib import Path

import pytest

from flexjax.xla import apply_xla_workarounds

apply_xla_workarounds()  # before the first computation

_TESTS = Path(__file__).resolve().parent
for p in (_TESTS, _TESTS.parent):  # ``helpers`` and ``tests.reference``
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)


def pytest_collection_modifyitems(config, items):
    e2e = _TESTS / "e2e"
    for item in items:
        if e2e in Path(str(item.fspath)).resolve().parents:
            item.add_marker(pytest.mark.e2e)
