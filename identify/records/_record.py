"""The record: an attitude time history with its angle, rate and sensor.

Gaps (telemetry dropouts) are samples missing from the uniform time grid: a record's
``t_s`` is always the whole grid, and a missing sample's row of ``attitude_urad`` is NaN
(all three axes: a row with any NaN is missing as a whole). :attr:`Record.valid` is the
mask of the samples present; :func:`gap_free_runs` and :attr:`Record.gaps` describe the
rest."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

COLUMNS = ("t_s", "roll_urad", "pitch_urad", "yaw_urad")
"""CSV header / .npz array names, in order."""
SENSORS = ("corrected", "raw-ads")
"""Allowed values of the ``sensor`` metadata key."""
_REQUIRED = ("theta_deg", "fs_hz", "sensor")
_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_.\-]*$")
_UNIFORM_REL = 1e-6
_UNIFORM_ABS_S = 1e-9
_FS_REL = 1e-6


@dataclass(frozen=True, eq=False)
class Record:
    """One attitude record (arrays are NumPy float64)."""

    t_s: np.ndarray
    """(n,) sample times [s], strictly increasing, uniform (the whole grid, gaps included)."""
    attitude_urad: np.ndarray
    """(n, 3) roll, pitch, yaw [microrad]; a NaN row is a missing sample (module docstring)."""
    fs_hz: float
    """Sample rate [Hz]."""
    theta_deg: float
    """Solar-array angle the record was taken at [deg]."""
    sensor: str
    """``"corrected"`` or ``"raw-ads"`` (see the module docstring)."""
    meta: dict = field(default_factory=dict)
    """Further metadata, ``str -> str`` (e.g. params, start, phase_s, noise_urad, seed)."""
    path: Path | None = None
    """File it was read from, if any."""

    def __post_init__(self):
        t = np.asarray(self.t_s, dtype=float)
        a = np.asarray(self.attitude_urad, dtype=float)
        if t.ndim != 1:
            raise ValueError(f"Record.t_s must be 1-D, got shape {t.shape}")
        if a.shape != (t.size, 3):
            raise ValueError(f"Record.attitude_urad must be ({t.size}, 3), got {a.shape}")
        if self.sensor not in SENSORS:
            raise ValueError(f"Record.sensor must be one of {SENSORS}, got {self.sensor!r}")
        fs = float(self.fs_hz)
        if not (math.isfinite(fs) and fs > 0):
            raise ValueError(f"Record.fs_hz must be a positive number [Hz], got {self.fs_hz!r}")
        theta = float(self.theta_deg)
        if not math.isfinite(theta):
            raise ValueError(f"Record.theta_deg must be finite [deg], got {self.theta_deg!r}")
        missing = np.isnan(a).any(axis=1)
        if missing.any():
            a = a.copy()
            a[missing] = np.nan
        meta = {}
        for k, v in dict(self.meta).items():
            k = str(k)
            v = str(v)
            if not _KEY.match(k) or k in _REQUIRED or k in COLUMNS:
                raise ValueError(f"Record.meta: invalid or reserved key {k!r}")
            if "\n" in v or "\r" in v:
                raise ValueError(f"Record.meta[{k!r}] must be a single line")
            meta[k] = v.strip()
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "attitude_urad", a)
        object.__setattr__(self, "fs_hz", fs)
        object.__setattr__(self, "theta_deg", theta)
        object.__setattr__(self, "meta", meta)
        if self.path is not None:
            object.__setattr__(self, "path", Path(self.path))

    @property
    def n_samples(self) -> int:
        return int(self.t_s.size)

    @property
    def duration_s(self) -> float:
        """n / fs [s]."""
        return self.n_samples / self.fs_hz

    @property
    def valid(self) -> np.ndarray:
        """(n,) bool: the samples present (not in a gap)."""
        return ~np.isnan(self.attitude_urad[:, 0])

    @property
    def n_valid(self) -> int:
        """Number of samples present."""
        return int(np.count_nonzero(self.valid))

    @property
    def has_gaps(self) -> bool:
        return self.n_valid < self.n_samples

    @property
    def longest_run(self) -> int:
        """Samples in the longest gap-free run (``n_samples`` without gaps)."""
        return max((b - a for a, b in gap_free_runs(self.valid)), default=0)

    @property
    def gaps(self) -> tuple[tuple[float, float], ...]:
        """The gaps as ``(start_s, end_s)`` [s]: from the first missing sample's time to the
        next present sample's (or to one step past the last missing one at the end)."""
        return tuple(
            (float(self.t_s[0] + a / self.fs_hz), float(self.t_s[0] + b / self.fs_hz))
            for a, b in gap_free_runs(~self.valid)
        )

    def describe_gaps(self, limit: int = 5) -> str:
        """The gaps in words (:func:`describe_gaps`)."""
        return describe_gaps(self.valid, self.fs_hz, float(self.t_s[0]), limit)

    @property
    def name(self) -> str:
        """The file's path as given, or ``"<record>"`` for one built in memory."""
        return str(self.path) if self.path is not None else "<record>"

    @property
    def label(self) -> str:
        """A short label for figures: the file's name, or ``"<record>"``."""
        return self.path.name if self.path is not None else "<record>"


def gap_free_runs(valid) -> list[tuple[int, int]]:
    """The runs of consecutive True in the bool mask `valid` (n,), as index ranges
    ``[(start, stop), ...]`` (stop exclusive), in order."""
    v = np.asarray(valid, dtype=bool)
    d = np.diff(np.concatenate([[False], v, [False]]).astype(np.int8))
    starts = np.flatnonzero(d == 1)
    stops = np.flatnonzero(d == -1)
    return [(int(a), int(b)) for a, b in zip(starts, stops, strict=True)]


def describe_gaps(valid, fs_hz: float, t0_s: float = 0.0, limit: int = 5) -> str:
    """The gaps of the mask `valid` (n,) of a record at `fs_hz` [Hz] starting at `t0_s`
    [s], in words: how many, how much is missing and the first `limit` of them
    (``start-end s``, from the first missing sample to the next present one)."""
    v = np.asarray(valid, dtype=bool)
    gaps = gap_free_runs(~v)
    if not gaps:
        return "no gaps"
    listed = ", ".join(f"{t0_s + a / fs_hz:.6g}-{t0_s + b / fs_hz:.6g} s" for a, b in gaps[:limit])
    more = f" and {len(gaps) - limit} more" if len(gaps) > limit else ""
    missing = np.count_nonzero(~v) / fs_hz
    return f"{len(gaps)} gap(s) ({missing:.4g} s of {v.size / fs_hz:.4g} s missing): {listed}{more}"
