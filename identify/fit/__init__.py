"""``identify.fit``: fitting the Table 5 parameters to a record.

Minimises the stacked residual of :mod:`identify.objective` (data misfit over the record's
noise level, plus the prior toward the finite-element values) with

- ``lm`` (default): Levenberg-Marquardt with forward-mode Jacobians (:mod:`._lm`);
- ``lbfgs``: optax L-BFGS with a zoom line search on ``0.5 |r|^2``;
- ``adam``: optax Adam (clipped).

By default the global stage comes first (:mod:`._global`: the basin of the global minimum,
found with the frozen linear model's line spectrum), then the main stage with the chosen
method and model. Without the global stage a Levenberg-Marquardt stage on the exact
linear fast path (the warm start) comes first. The modules:

- ``_options``: :class:`FitOptions` and its parts;
- ``_problem``: :func:`build_problem`, :class:`FitProblem`;
- ``_lm``: the Levenberg-Marquardt step;
- ``_steppers``: the optimisers behind one ``init``/``step``/``terminate`` protocol;
- ``_driver``: :func:`run_fit`, the one loop (history, progress, checkpoints and
  interruption as callbacks; no files);
- ``_record_fit``: :func:`fit_record`, one record file fitted with its files at the edge
  (``identify fit``, the survey's workers, the joint fit);
- ``_global``: the global stage (a profile along f_T1 and many starts, under ``lax.map``);
- ``_checkpoint``: :class:`Checkpoint` and the identity of a fit;
- ``_uncertainty``: standard errors and identifiability;
- ``_reports``: the typed reports of the stages (:class:`Iteration`,
  :class:`WarmStartReport`, :class:`Interruption`; the global stage's
  :class:`GlobalReport` is ``_global``'s);
- ``_result``: :class:`FitResult` and its files;
"""

from .._progress import ProgressMeter as ProgressMeter
from .._progress import TextProgress as TextProgress
from .._progress import silent as silent
from ._checkpoint import Checkpoint as Checkpoint
from ._checkpoint import identity as identity
from ._driver import FitInterrupted as FitInterrupted
from ._driver import run_fit as run_fit
from ._global import Basin as Basin
from ._global import EquivalentReport as EquivalentReport
from ._global import GlobalReport as GlobalReport
from ._global import global_search as global_search
from ._lm import LMState as LMState
from ._lm import jacobian as jacobian
from ._lm import lm_init as lm_init
from ._lm import lm_step as lm_step
from ._options import LOSSES as LOSSES
from ._options import METHODS as METHODS
from ._options import FitOptions as FitOptions
from ._options import GlobalSearch as GlobalSearch
from ._options import LMSettings as LMSettings
from ._options import OptaxSettings as OptaxSettings
from ._options import Stopping as Stopping
from ._options import WarmStart as WarmStart
from ._problem import FitProblem as FitProblem
from ._problem import build_problem as build_problem
from ._problem import default_loss_settings as default_loss_settings
from ._problem import with_model as with_model
from ._record_fit import RecordSource as RecordSource
from ._record_fit import fit_angle as fit_angle
from ._record_fit import fit_in_folder as fit_in_folder
from ._record_fit import fit_record as fit_record
from ._record_fit import prepare_output_dir as prepare_output_dir
from ._record_fit import problem_for as problem_for
from ._record_fit import write_result as write_result
from ._reports import Interruption as Interruption
from ._reports import Iteration as Iteration
from ._reports import WarmStartReport as WarmStartReport
from ._result import FitResult as FitResult
from ._uncertainty import Uncertainty as Uncertainty
from ._uncertainty import uncertainty as uncertainty
