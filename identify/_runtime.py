"""Process-level JAX set-up for the CLI: float64 and the persistent compilation cache."""

from __future__ import annotations

import os
from pathlib import Path


def cache_dir() -> Path:
    d = os.environ.get("FLEXJAX_CACHE_DIR")
    if d:
        return Path(d)
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "flexjax" / "jax"


def setup_jax() -> None:
    """Enable float64 and JAX's persistent compilation cache (compiled code reused across runs)."""
    import jax

    jax.config.update("jax_enable_x64", True)
    d = cache_dir()
    try:
        d.mkdir(parents=True, exist_ok=True)
        jax.config.update("jax_compilation_cache_dir", str(d))
        # Every program, however small: a warm run then compiles nothing (with JAX's
        # default threshold the dozens of small eager programs around a simulation would
        # be compiled again in every run).
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    except OSError:
        pass  # a read-only home: run without the cache


def data_dir() -> Path:
    """The package's bundled data (spacecraft files and records, ``identify/data/``), found
    through :mod:`importlib.resources`, so that an editable and a wheel install, run from
    any folder, read the same files."""
    from importlib.resources import files

    return Path(str(files("identify") / "data"))
