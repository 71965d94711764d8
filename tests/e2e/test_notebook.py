"""The landscape notebook runs (on a small grid)."""

import os

import nbformat
import pytest
from helpers import ROOT

nbclient = pytest.importorskip("nbclient")


def test_loss_landscape_notebook_runs(tmp_path):
    nb = nbformat.read(ROOT / "notebooks" / "loss_landscape.ipynb", as_version=4)
    env = {
        "LANDSCAPE_N": "5",
        "LANDSCAPE_PROFILES": "2",
        "FLEXJAX_ROOT": str(ROOT),
        "FLEXJAX_CACHE_DIR": str(tmp_path / "cache"),
    }
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        client = nbclient.NotebookClient(
            nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
        )
        client.execute()
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    out = "".join(
        o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
    )
    assert "grid minimum at" in out
