"""The long-record response in identify: where the objective extends the simulation
(flexjax/_extended.py) and where ``simulate_record`` refuses it."""

import dataclasses

import pytest
from helpers import goes8

from identify import UserError
from identify.fit import FitOptions
from identify.models import LinearModel, NonlinearModel
from identify.objective import Objective
from identify.synthesis import simulate_record

FS = 100.0


def test_fit_uses_the_extension_only_beyond_its_window():
    """``FitOptions.nonlinear_window_s`` reaches the objective, which extends only a
    nonlinear model longer than the window; a window too short for the correction is
    refused with the field's name."""
    with pytest.raises(UserError, match="nonlinear_window_s"):
        FitOptions(theta_deg=0.0, nonlinear_window_s=5.0)
    assert FitOptions(theta_deg=0.0).nonlinear_window_s == 20.0
    fields = {f.name: None for f in dataclasses.fields(Objective)}
    fields.update(model=NonlinearModel(), duration_s=600.0, fs_hz=100.0, nonlinear_window_s=90.0)
    assert Objective(**fields).extended
    assert not Objective(**{**fields, "duration_s": 80.0}).extended
    assert not Objective(**{**fields, "nonlinear_window_s": None}).extended
    assert not Objective(**{**fields, "model": LinearModel()}).extended


def test_simulate_record_refuses_the_extension_from_rest():
    sc = goes8()
    with pytest.raises(UserError, match="`start` steady"):
        simulate_record(sc, 0.0, duration_s=600.0, fs_hz=FS, start="rest", nonlinear_window_s=90.0)
