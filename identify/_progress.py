"""Progress of long work: one protocol for every loop of the application (the fit's
iterations, a survey's records, a sweep's grid points), in the manner of diffrax's
progress meters.

A loop calls ``update(done, total, text)`` after each unit of work and ``message(text)``
for a line between units (a stage starting, the standard errors being computed). The base
class prints nothing; :class:`TextProgress` writes one line per call on stderr, with the
time elapsed and, once a unit has finished, an estimate of the time left.
"""

from __future__ import annotations

import sys
import time


class ProgressMeter:
    """Progress of a loop; the base prints nothing (subclass and override)."""

    def update(self, done: int, total: int, text: str = "") -> None:
        """`done` of `total` units of work finished; `text` says what the last one gave."""

    def message(self, text: str) -> None:
        """A line about work between units."""


silent = ProgressMeter()
"""A meter that prints nothing."""


class TextProgress(ProgressMeter):
    """One line per update on `stream` (default stderr): a bar over `done` of `total`,
    the time since the meter was made and the time left at the rate so far.

    **Arguments:**

    - `unit`: what a unit of work is called (``iter``, ``records``, ``points``).
    - `stream`: where the lines go.
    - `enabled`: ``False`` prints nothing (``--quiet``).
    """

    width = 20

    def __init__(self, unit: str = "", stream=None, enabled: bool = True):
        self.unit, self.enabled = unit, enabled
        self.stream = stream if stream is not None else sys.stderr
        self.t0 = time.perf_counter()
        self._first: tuple[int, float] | None = None

    def update(self, done: int, total: int, text: str = "") -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        k = min(self.width, round(self.width * done / max(total, 1)))
        bar = f"[{'#' * k}{'.' * (self.width - k)}]"
        count = f"{self.unit} {done:3d}/{total}" if self.unit else f"{done}/{total}"
        print(
            f"{bar} {count}  {now - self.t0:6.1f} s{self._left(done, total, now)}  {text}",
            file=self.stream,
            flush=True,
        )

    def _left(self, done: int, total: int, now: float) -> str:
        # The rate from the first update on: the first unit carries the compilation.
        if self._first is None:
            self._first = (done, now)
            return ""
        d0, t0 = self._first
        if done <= d0 or done >= total:
            return ""
        left = (now - t0) / (done - d0) * (total - done)
        return f" (about {left:.0f} s left)"

    def message(self, text: str) -> None:
        if self.enabled:
            print(f"{text} ({time.perf_counter() - self.t0:.1f} s)", file=self.stream, flush=True)
