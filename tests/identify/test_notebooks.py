"""The notebooks as stored in the repository: executed, with their figures, and with
outputs that belong to the code beside them (``notebooks/execute.py`` stores them;
``tests/e2e/test_notebook.py`` executes them afresh).

A notebook whose code cells changed after it was executed fails here: its outputs no
longer show what its code does (``make notebooks`` executes and stores it again).
"""

import importlib.util
import re

import nbformat
from helpers import NUMBER, ROOT, landscape_minimum


def _execute_module():
    spec = importlib.util.spec_from_file_location("nb_execute", ROOT / "notebooks" / "execute.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _stored(name):
    nb = nbformat.read(ROOT / "notebooks" / name, as_version=4)
    stored = nb.metadata.get("identify", {}).get("code_sha256")
    assert stored == _execute_module().code_digest(nb), (
        f"notebooks/{name}: its outputs were stored for other code; run `make notebooks`"
    )
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    errors = [o for o in outputs if o.get("output_type") == "error"]
    assert not errors, [e.get("ename") for e in errors]
    text = "".join(o.get("text", "") for o in outputs if o.get("output_type") == "stream")
    images = [o for o in outputs if "image/png" in o.get("data", {})]
    return text, images


def test_the_code_digest_changes_with_the_code():
    mod = _execute_module()
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("x = 1")])
    before = mod.code_digest(nb)
    nb.cells[0].source = "x = 2"
    assert mod.code_digest(nb) != before
    nb.cells.append(nbformat.v4.new_markdown_cell("prose"))
    assert mod.code_digest(nb) == mod.code_digest(
        nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("x = 2")])
    )


def test_the_stored_landscape_notebook_shows_the_landscape_at_the_fits_minimum():
    text, images = _stored("loss_landscape.ipynb")
    # the profile, the 1-D cuts, two slices, the spectra
    assert len(images) >= 4, text
    _, _, steps = landscape_minimum(text)
    # The global stage's profile has its minimum within a grid step of the fitted f_T1.
    assert steps <= 1, text


def test_the_stored_own_record_notebook_shows_its_figures_and_fit():
    text, images = _stored("fit_your_own_record.ipynb")
    # the time histories, the psd command's figure, the fit's figure
    assert len(images) >= 3, text
    assert "results: runs/own_record/fit.json" in text
    rows = re.findall(
        rf"^(\S+)\s+{NUMBER}\s+{NUMBER}\s+{NUMBER}\s+{NUMBER}\s+(yes|no)$", text, re.M
    )
    assert len(rows) == 13, text
    # The frozen model's fit of the independent model's record: every value within 4
    # standard errors of the header's truth (13 values; the frozen angle's model error).
    assert max(abs(float(r[4])) for r in rows) < 4, rows
