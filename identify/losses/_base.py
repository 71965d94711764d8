"""What every loss of :mod:`identify.losses` has in common."""

from __future__ import annotations

import dataclasses
from typing import ClassVar, Protocol

import numpy as np


@dataclasses.dataclass(frozen=True)
class NoiseDraws:
    """Draws of a loss's residual vector under the record's noise at the fitted model, for
    the standard errors and the fit-quality test (:func:`identify.fit.uncertainty`)."""

    white_noise_rms_urad: np.ndarray
    """(3,) the noise level per axis the draws were made with [microrad]."""
    residuals: np.ndarray
    """(n_draws, m) the residual vectors of the draws [-]."""


class Loss(Protocol):
    """A data loss: the record side, computed once, and the residuals of a model's output
    against it (:class:`identify.losses.LineLoss`, :class:`identify.losses.WelchLoss`)."""

    name: ClassVar[str]
    """The loss's name at the edges (``fit.json``, checkpoints, the command line)."""
    output: ClassVar[str]
    """The model output the residuals compare: ``lines`` or ``attitude``."""
    profiled: ClassVar[bool]
    """Whether the profile check of the standard errors applies (its surrogate fits the
    line loss)."""

    @property
    def noise_scale(self): ...

    def model_output(self, model, obj, u, *, forward_mode: bool = False): ...

    def residuals(self, output): ...

    def noise_draws(self, output, rec_urad, n_draws: int, seed: int = 0) -> NoiseDraws: ...
