"""Execute the notebooks and store them with their outputs (`make notebooks`).

Each notebook of this folder runs top to bottom in a scratch folder (nbclient, the
virtual environment's kernel) with its default settings; its figures and printed results
are stored in the notebook, so that a reader sees them without running it. What varies
from run to run (wall times, the scratch folder, the execution timestamps) is removed.
The notebook's metadata keeps the SHA-256 of its code cells (``identify.code_sha256``):
``tests/identify/test_notebooks.py`` checks that the stored outputs belong to the code
beside them and hold the figures and results the notebook promises;
``tests/e2e/test_notebook.py`` executes the notebooks afresh.

    python notebooks/execute.py                        # every notebook
    python notebooks/execute.py loss_landscape.ipynb   # one
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.util
import os
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def code_digest(nb) -> str:
    """SHA-256 of the notebook's code cells, in order (what its outputs come from)."""
    h = hashlib.sha256()
    for cell in nb.cells:
        if cell.cell_type == "code":
            h.update(cell.source.encode())
            h.update(b"\0")
    return h.hexdigest()


def _normalise():
    """``docs/make_docs.py``'s normalisation of a transcript (wall times, paths)."""
    spec = importlib.util.spec_from_file_location("make_docs", ROOT / "docs" / "make_docs.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # its dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod.normalise


def execute(path: Path) -> None:
    import nbclient
    import nbformat

    from identify._io import write_text_atomic

    nb = nbformat.read(path, as_version=4)
    normalise = _normalise()
    with tempfile.TemporaryDirectory() as tmp:
        client = nbclient.NotebookClient(
            nb, timeout=1800, kernel_name="python3", resources={"metadata": {"path": tmp}}
        )
        client.execute()
        for cell in nb.cells:
            cell.metadata.pop("execution", None)
            for out in cell.get("outputs", []):
                if out.get("output_type") == "stream":
                    out["text"] = normalise(out["text"].replace(tmp, "."))
    nb.metadata.setdefault("identify", {})["code_sha256"] = code_digest(nb)
    write_text_atomic(path, nbformat.writes(nb) + "\n")
    print(f"wrote {path.relative_to(ROOT)}", file=sys.stderr)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("notebooks", nargs="*", help="notebook names (default: all)")
    args = ap.parse_args(argv)
    names = args.notebooks or sorted(p.name for p in HERE.glob("*.ipynb"))
    os.environ.setdefault("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    for name in names:
        execute(HERE / name)
    return 0


if __name__ == "__main__":
    sys.exit(main())
