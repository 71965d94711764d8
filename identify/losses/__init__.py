"""The data losses of a fit: the record side, computed once, and the residuals of a model's
output against it.

- :class:`LineLoss` (:mod:`identify.losses._lines`): the record's lines at the step
  harmonics against the model's, in units of their noise;
- :class:`WelchLoss` (:mod:`identify.losses._welch`): log-PSD and coherency differences
  over every bin of the band, with the record's noise level of one residual.

Each loss owns its residuals (``residuals(output)``), the model output they compare
(``output``: ``lines`` or ``attitude``, :meth:`model_output`), the noise level of one
residual (``noise_scale``) and the draws of its residuals under the record's noise at the
fitted model (``noise_draws``, :class:`NoiseDraws`). ``name`` is its name at the edges
(``fit.json``, checkpoints, the command line; :func:`identify.fit.build_problem`
turns ``FitOptions.loss`` into the loss).
"""

from __future__ import annotations

from ._base import Loss, NoiseDraws
from ._lines import *  # noqa: F403
from ._lines import __all__ as _lines_all
from ._welch import *  # noqa: F403
from ._welch import __all__ as _welch_all

__all__ = ["Loss", "NoiseDraws", *_lines_all, *_welch_all]
