"""The notebooks run, show their figures inline, and report what the fit found.

Each notebook is executed with nbclient in a scratch folder with its quick settings (the
frozen linear model, few starts, small grids). The landscape notebook must report as the
minimum of its slices the fitted point itself, with the data misfit that the fit wrote to
its ``fit.json``, and a global-stage profile whose minimum lies within a grid step of the
fitted f_T1.
"""

import json
import os
import re

import nbformat
import pytest
from helpers import NUMBER, ROOT, landscape_minimum

nbclient = pytest.importorskip("nbclient")

def _execute(name, tmp_path, env):
    nb = nbformat.read(ROOT / "notebooks" / name, as_version=4)
    env = dict(env, FLEXJAX_CACHE_DIR=os.environ.get("FLEXJAX_CACHE_DIR", str(tmp_path / "cache")))
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        client = nbclient.NotebookClient(
            nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
        )
        client.execute()
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    text = "".join(o.get("text", "") for o in outputs if o.get("output_type") == "stream")
    images = [o for o in outputs if "image/png" in o.get("data", {})]
    return text, images


def test_loss_landscape_notebook_shows_the_landscape_and_the_fits_minimum(tmp_path):
    text, images = _execute("loss_landscape.ipynb", tmp_path, {"LANDSCAPE_N": "9"})
    # profile, 1-D cuts, two slices, spectra
    assert len(images) >= 4, text
    fit = json.loads((tmp_path / "runs" / "landscape" / "fit.json").read_text())
    _, m_fit, steps = landscape_minimum(text)
    assert m_fit == pytest.approx(fit["final_loss"], rel=1e-5)
    m = re.search(rf"profile minimum at f_T1 = {NUMBER} Hz \(grid step {NUMBER} Hz\)", text)
    assert abs(float(m[1]) - fit["parameters"]["f_T1_hz"]) <= float(m[2])
    assert steps <= 1, text


def test_fit_your_own_record_notebook_fits_the_flight_like_record(tmp_path):
    text, images = _execute("fit_your_own_record.ipynb", tmp_path, {})
    # the time histories, the psd command's figure, the fit's figure
    assert len(images) >= 3, text
    assert "wrote own_psd.png" in text and "results: runs/own_record/fit.json" in text
    fit = json.loads((tmp_path / "runs" / "own_record" / "fit.json").read_text())
    # The table the notebook prints: fitted values against the header's truth.
    rows = re.findall(
        rf"^(\S+)\s+{NUMBER}\s+{NUMBER}\s+{NUMBER}\s+{NUMBER}\s+(yes|no)$", text, re.M
    )
    assert len(rows) == 13, text
    z = {name: float(zz) for name, _, _, _, zz, _ in rows}
    assert fit["parameters"]["f_T1_hz"] == pytest.approx(float(rows[-1][1]), abs=1e-4)
    # The frozen model's fit of the independent model's record lies near the truth: every
    # value within 4 standard errors (13 values; the model error of the frozen angle).
    assert max(abs(v) for v in z.values()) < 4, z
