"""What the benchmark scripts share: the repository root, the JAX set-up, a timer, the
machine record and the result files.

Every script writes ``benchmarks/results/<script>.json`` by default (``--json`` elsewhere),
with a ``machine`` record (:func:`machine`); ``benchmarks/make_readme.py`` renders the
latest of each into ``benchmarks/README.md``. Import this module before JAX:

    from _common import ROOT, setup_jax, timed, write_result

    setup_jax()
    import jax
"""

from __future__ import annotations

import importlib.metadata
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

PACKAGES = ("jax", "jaxlib", "diffrax", "equinox", "lineax", "optimistix", "numpy", "scipy")


def setup_jax(x64: bool = True) -> None:
    """The entry points' XLA flags (:func:`flexjax.xla.apply_xla_workarounds`), then float64.
    Call before the first JAX computation; NaN instead of an error for a failed
    ``eqx.error_if`` unless the environment says otherwise."""
    os.environ.setdefault("EQX_ON_ERROR", "nan")
    from flexjax.xla import apply_xla_workarounds

    apply_xla_workarounds()
    import jax

    jax.config.update("jax_enable_x64", x64)


def _cpu_model() -> str | None:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or None


def _memory_gib() -> float | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return round(int(line.split()[1]) / 2**20, 1)
    except (OSError, ValueError, IndexError):
        pass
    return None


def machine(extra_packages: tuple[str, ...] = ()) -> dict:
    """The machine a result was measured on: CPU model (``/proc/cpuinfo``), cores, memory
    [GiB], operating system, Python and package versions, ``XLA_FLAGS``."""
    versions = {"python": platform.python_version()}
    for pkg in PACKAGES + tuple(extra_packages):
        try:
            versions[pkg] = importlib.metadata.version(pkg)
        except importlib.metadata.PackageNotFoundError:
            versions[pkg] = None
    return {
        "cpu": _cpu_model(),
        "cores": os.cpu_count(),
        "memory_gib": _memory_gib(),
        "system": f"{platform.system()} {platform.release()} {platform.machine()}",
        "versions": versions,
        "XLA_FLAGS": os.environ.get("XLA_FLAGS", ""),
    }


def load_average() -> str:
    """The 1-, 5- and 15-minute load of the machine, for the log of a run."""
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "unknown"


def timed_runs(fn, *args, repeats: int = 2):
    """``(first, runs, out)``: the first call's wall time [s] (compilation included), the
    wall times [s] of ``repeats`` later calls and the last result, each call waited for
    with ``jax.block_until_ready``."""
    import jax

    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    runs = []
    for _ in range(max(repeats, 1)):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(*args))
        runs.append(time.perf_counter() - t0)
    return first, runs, out


def timed(fn, *args, repeats: int = 2):
    """``(first, best, out)``: as :func:`timed_runs`, with the best of the later calls."""
    first, runs, out = timed_runs(fn, *args, repeats=repeats)
    return first, min(runs), out


def default_result(script: str) -> Path:
    """``benchmarks/results/<script>.json``, ``script`` a file name or path."""
    return RESULTS / f"{Path(script).stem}.json"


def _plain(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return float(x) if hasattr(x, "__float__") and not isinstance(x, (int, bool)) else str(x)


def write_result(doc: dict, path: str | Path, *, machine_record: dict | None = None) -> Path:
    """Write ``doc`` as JSON to ``path`` (atomically, folders made), with a ``machine``
    record first (:func:`machine` unless given or already in ``doc``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = machine_record or doc.get("machine") or machine()
    out = {"machine": rec, **{k: v for k, v in doc.items() if k != "machine"}}
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(out, indent=1, default=_plain) + "\n")
    tmp.replace(path)
    print(f"wrote {path}", file=sys.stderr)
    return path
