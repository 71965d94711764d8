"""The Welch loss: :mod:`identify.losses` (``WelchLoss``, ``LossSettings``, ``precompute``,
``residuals``, ``attitude_psd``, ...), under its module name of the notebooks and benchmarks."""

from __future__ import annotations

from .losses._welch import *  # noqa: F403
from .losses._welch import __all__ as __all__
