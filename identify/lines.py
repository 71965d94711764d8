"""The line-spectrum loss: :mod:`identify.losses` (``LineLoss``, ``LineSettings``,
``precompute_lines``, ``line_residuals``, ...), under its module name of the notebooks and
benchmarks."""

from __future__ import annotations

from .losses._lines import *  # noqa: F403
from .losses._lines import __all__ as __all__
