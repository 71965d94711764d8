"""identify: the Table 5 coefficients of Tadikonda (1997) from attitude records.

The public API, by module (each one concept):

- :mod:`identify.records`: read, validate, write, window and resample attitude records
  (``read_record``, ``write_record``, ``Record``);
- :mod:`identify.losses`: the data losses, each with its record data, residuals, noise
  scale and noise draws (``LineLoss``, the step harmonics' lines; ``WelchLoss``, the
  PSD/CSD matching; ``LineSettings``, ``LossSettings``, ``precompute``, ``residuals``);
  :mod:`identify.lines` and :mod:`identify.loss` hold the same under their own names;
- :mod:`identify.models`: the response models (``NonlinearModel``, ``LinearModel``,
  ``FrozenModel``; ``response_model`` of a name);
- :mod:`identify.parameters`: the fitted parameters, declared per spacecraft
  (``ParameterSet``; GOES-8's 13 by default, ``NAMES``), and their scaling
  (``ParameterSpace``, ``parameter_space``);
- :mod:`identify.objective`: the stacked residual a fit minimises (``Objective``);
- :mod:`identify.fit`: the fit (``FitOptions``, ``build_problem``, ``run_fit``,
  ``FitResult``, ``uncertainty``);
- :mod:`identify.sweep`: loss landscapes over a parameter grid (``landscape``);
- :mod:`identify.synthesis`: records from the model (``simulate_record``, ``synthesize``);
- :mod:`identify.spacecraft`: choosing the model (``load_model``, ``check_physical``);
- :mod:`identify.resources`: memory estimates made before a run;
- :mod:`identify.plots`, :mod:`identify.plot_fit`, :mod:`identify.plot_bode`: figures;
- :mod:`identify.cli` and :mod:`identify.commands`: the ``identify`` command line;
- ``ProgressMeter`` and ``TextProgress``: the one progress protocol of every long loop
  (``update(done, total, text)``, ``message(text)``);
- ``setup_jax``: what the CLI sets up in a process, for notebooks and scripts (float64
  and JAX's persistent compilation cache in ``~/.cache/flexjax/jax``, or the folder
  ``FLEXJAX_CACHE_DIR`` names).

Errors: the library raises :class:`UserError` (a ``ValueError`` naming the file, field or
flag; :class:`ResourceError` for a run too large for the machine) and :class:`FitFailed`;
the CLI turns them into one-line messages and exit codes.
"""

from ._errors import FitFailed as FitFailed
from ._errors import ResourceError as ResourceError
from ._errors import Terminated as Terminated
from ._errors import UserError as UserError
from ._progress import ProgressMeter as ProgressMeter
from ._progress import TextProgress as TextProgress
from ._runtime import setup_jax as setup_jax
