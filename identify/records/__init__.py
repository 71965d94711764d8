"""Attitude records: reading, validating, writing, resampling and windowing.

Modules: ``_record`` (the :class:`Record`), ``_read``, ``_write``, ``_windows``.

Record format (project-wide). CSV::

    # theta_deg: 0.0
    # fs_hz: 100.0
    # sensor: corrected
    # seed: 3                      (any further ``# key: value`` lines go to ``meta``)
    t_s,roll_urad,pitch_urad,yaw_urad
    0.000000000,0.1234567891,-0.5,0.25
    ...

Comment lines before the header of the form ``# key: value`` (key: letters, digits, ``_``,
``.``, ``-``) are metadata; other comment lines and blank lines are ignored. Required keys:
``theta_deg`` (solar-array angle [deg]), ``fs_hz`` (sample rate [Hz]) and ``sensor``
(``corrected``: attitude corrected by the inverse ADS transfer function, as the paper's
flight data; ``raw-ads``: raw ADS output). ``.npz``: arrays ``t_s, roll_urad, pitch_urad,
yaw_urad`` (1-D, equal length) and 0-d entries for the metadata keys.

Validation on read (each failure a :class:`identify._errors.UserError` naming the file, the
line or field, and what was expected): the header names exactly the four columns; every
cell is a number, finite except for NaN attitude values; time is strictly increasing and
uniformly sampled, meaning ``|dt - k median(dt)| <= k (1e-6 * median(dt) + 1e-9 s)`` for
every step with ``k = 1``, or a whole number ``k >= 2`` for a gap in the time stamps (the
1e-9 s absolute part allows for time written with 9 decimals); ``fs_hz`` agrees with the
time column, ``|fs_hz * mean(dt) - 1| <= 1e-6`` (``mean(dt)`` over the grid, gaps
included); at least ``min_samples`` samples (and at least 2), not all of them missing.

Gaps (telemetry dropouts): a NaN in a row, or time stamps that skip samples, make the
sample missing: the record holds the whole uniform grid, the missing samples' rows NaN
(:attr:`Record.valid`). The line loss regresses on the samples present
(:mod:`identify.lines`); the Welch loss uses the segments that fit between the gaps
(:mod:`identify.loss`); :func:`require_step_resolution` refuses a record whose samples
present cover fewer than three step periods, naming its gaps.

Units: time in seconds, attitude in microradians (records are an edge of the project).
"""

from ._read import read_record as read_record
from ._record import COLUMNS as COLUMNS
from ._record import SENSORS as SENSORS
from ._record import Record as Record
from ._record import describe_gaps as describe_gaps
from ._record import gap_free_runs as gap_free_runs
from ._windows import MIN_STEP_PERIODS as MIN_STEP_PERIODS
from ._windows import STEP_PERIOD_S as STEP_PERIOD_S
from ._windows import parse_window as parse_window
from ._windows import record_for_fit as record_for_fit
from ._windows import require_physical as require_physical
from ._windows import require_step_resolution as require_step_resolution
from ._windows import resample as resample
from ._windows import window as window
from ._write import check_writable as check_writable
from ._write import write_record as write_record
