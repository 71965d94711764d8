"""Files that other tools read: strict JSON (no ``NaN``/``Infinity``), written atomically."""

from __future__ import annotations

import json
import math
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
