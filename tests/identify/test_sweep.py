"""Loss landscapes: the grid's values, and an interrupted sweep keeps what it computed."""

import numpy as np
import pytest
from helpers import goes8
from helpers import linear_record as _linear_record

from identify import ProgressMeter
from identify.fit import FitOptions, build_problem
from identify.loss import LossSettings
from identify.sweep import SweepInterrupted, landscape, parse_values


def _objective():
    sc = goes8(variant="table5", theta_deg=0.0)
    _, rec = _linear_record(sc, 0.0, 20.48, 50.0, 0.0, seed=0)
    opts = FitOptions(theta_deg=0.0, free=("f_T1_hz",), model="linear")
    return build_problem(rec, sc, opts, settings=LossSettings(nperseg=1024)).objective


@pytest.mark.slow
def test_interrupted_sweep_keeps_the_computed_points():
    obj = _objective()
    grid = np.linspace(1.80, 1.86, 6)
    full = landscape(obj, [grid], chunk=2)

    class StopAfterFirst(ProgressMeter):
        def update(self, done, total, text=""):
            if done >= 2:
                raise KeyboardInterrupt

    with pytest.raises(SweepInterrupted) as e:
        landscape(obj, [grid], chunk=2, progress=StopAfterFirst())
    _, misfit, _, _ = e.value.partial
    assert e.value.computed.tolist() == [True, True, False, False, False, False]
    np.testing.assert_array_equal(misfit[:2], full[1][:2])
    assert np.all(np.isnan(misfit[2:]))
    # the record's truth, f_T1 = 1.8325 Hz, is nearest to the grid point 1.836 Hz
    assert int(np.nanargmin(full[1])) == 3


@pytest.mark.parametrize("text", ["nan:1:3", "1:1:3", "0:1:1", "1,,2", "1,1", "a:b:c", ""])
def test_bad_values_are_refused(text):
    from identify import UserError

    with pytest.raises(UserError, match="`values`"):
        parse_values(text)


def test_values_accept_negative_ranges():
    np.testing.assert_allclose(parse_values("-3:0:4"), [-3, -2, -1, 0])
    np.testing.assert_allclose(parse_values("-1,2.5"), [-1, 2.5])


def test_grid_size_counts_without_building():
    """The memory guard sizes ``--values`` before the grid exists: a billion-point spec is
    counted, not allocated (8 GB), and every valid spec counts what parse_values makes."""
    from identify.sweep import grid_size, parse_values

    assert grid_size("1:2:1000000000") == 1_000_000_000
    for spec in ("1:2:7", "-3:3:2", "0.5,1.5,2.5", "4"):
        assert grid_size(spec) == len(parse_values(spec))
