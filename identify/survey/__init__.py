"""``identify.survey``: many records fitted at their own array angles, and jointly.

A survey fits every record at the angle in its header with the same settings as
``identify fit``, in parallel on Dask workers (a local cluster of spawned processes by
default, or an existing cluster), and gathers one row per record; a joint fit then shares
chosen parameters across the records, or expands them in the array angle. The modules:

- ``_task``: :class:`RecordTask` and :func:`fit_record`, one record's fit on a worker;
- ``_run``: :func:`run_survey`, the Dask cluster, the records' futures, resumption;
- ``_table``: ``survey.csv`` and ``survey.json`` (:data:`COLUMNS`);
- ``_joint``: :class:`JointSpec`, :func:`joint_fit` and its :class:`JointResult`;
- ``_plot``: :func:`plot_survey`, each coefficient against the angle.
"""

from ._joint import JointResult as JointResult
from ._joint import JointSpec as JointSpec
from ._joint import fourier_basis as fourier_basis
from ._joint import joint_fit as joint_fit
from ._plot import plot_survey as plot_survey
from ._plot import reference_values as reference_values
from ._run import SurveyInterrupted as SurveyInterrupted
from ._run import SurveyRun as SurveyRun
from ._run import run_survey as run_survey
from ._table import COLUMNS as COLUMNS
from ._table import load_table as load_table
from ._table import write_table as write_table
from ._task import RecordTask as RecordTask
from ._task import fit_record as fit_record
from ._task import row_of as row_of
