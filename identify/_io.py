"""Files that other tools read: strict JSON (no ``NaN``/``Infinity``), written atomically."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from flexjax import write_text_atomic


def strict(obj: Any) -> Any:
    """``obj`` with every non-finite float replaced by ``None`` (JSON ``null``) and NumPy
    scalars and arrays turned into Python numbers and lists."""
    if isinstance(obj, dict):
        return {str(k): strict(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [strict(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return strict(obj.tolist())
    if isinstance(obj, np.generic):
        return strict(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def write_json_atomic(path: Path, obj: Any) -> None:
    """Write ``obj`` as strict JSON (RFC 8259: non-finite numbers become ``null``)."""
    write_text_atomic(Path(path), json.dumps(strict(obj), indent=2, allow_nan=False) + "\n")


def check_output_file(path, suffixes: tuple[str, ...], what: str) -> Path:
    """Refuse, before any work, an output file that cannot be written: a folder, an
    unknown suffix, a missing or read-only folder.

    **Raises:** [`identify.UserError`][] naming the path and what was expected.
    """
    from ._errors import UserError

    path = Path(path)
    expected = " or ".join(suffixes)
    if path.is_dir():
        raise UserError(f"{path}: is a folder; expected a {what} file name ({expected})")
    if path.suffix.lower() not in suffixes:
        raise UserError(f"{path}: unknown {what} format {path.suffix!r}; expected {expected}")
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise UserError(f"{path}: folder {str(folder)!r} does not exist")
    if not os.access(folder, os.W_OK):
        raise UserError(f"{path}: folder {str(folder)!r} is not writable")
    return path
