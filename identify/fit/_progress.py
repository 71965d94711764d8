"""Terminal progress of a fit: one line per iteration on stderr."""

from __future__ import annotations

import sys
import time


class Progress:
    """One line per iteration: a bar, the data misfit, its reduction from the start and
    the elapsed time. Called as ``progress(iteration, misfit, start_misfit, note)``; the
    fit sets ``total`` to the iteration limit of the stage that runs."""

    def __init__(self, total: int, stream=None, enabled: bool = True):
        self.total, self.enabled = total, enabled
        self.stream = stream if stream is not None else sys.stderr
        self.t0 = time.perf_counter()

    def __call__(self, it: int, misfit: float, start: float, note: str = ""):
        if not self.enabled:
            return
        width = 20
        k = min(width, round(width * it / max(self.total, 1)))
        ratio = start / misfit if misfit > 0 else float("inf")
        print(
            f"[{'#' * k}{'.' * (width - k)}] iter {it:3d}/{self.total}  misfit {misfit:.4e}  "
            f"(/{ratio:.3g} of start)  {time.perf_counter() - self.t0:6.1f} s  {note}",
            file=self.stream,
            flush=True,
        )

    def message(self, text: str) -> None:
        """A line about work between iterations (e.g. the standard errors)."""
        if self.enabled:
            print(f"{text} ({time.perf_counter() - self.t0:.1f} s)", file=self.stream, flush=True)


def silent(*args, **kwargs) -> None:
    """A progress callback that prints nothing."""
