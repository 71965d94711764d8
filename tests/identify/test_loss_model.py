"""The PSD loss on spacecraft responses (not only synthetic sinusoids): insensitive to the
stepping phase and the record's start, zero at the truth, sharp against the nominal model.

Uses the exact linear steady-state response (milliseconds); the nonlinear simulation
agrees with it (tests/test_linear.py)."""

import jax.numpy as jnp
import pytest
from helpers import goes8

import flexjax as fj
from identify.loss import LossSettings, loss, precompute

FS = 100.0
DUR = 80.0


def _att(sc, phase=0.0, duration=DUR):
    return fj.linear_steady_response(
        sc, jnp.zeros(1), duration_s=duration, fs_hz=FS, phase_s=phase
    ).attitude_urad


@pytest.fixture(scope="module")
def models():
    return goes8(variant="table5", theta_deg=0.0), goes8()


def test_phase_and_start_insensitive(models):
    truth, nominal = models
    s = LossSettings()
    rec = precompute(_att(truth, phase=0.0), FS, s)
    ref_loss = float(loss(_att(nominal), rec, FS, s))  # nominal vs Table 5
    assert ref_loss > 0.1
    assert float(loss(_att(truth), rec, FS, s)) < 1e-20  # same phase: zero
    worst = 0.0
    for phase in (0.31, 0.77, 1.23, 1.6):
        worst = max(worst, float(loss(_att(truth, phase=phase), rec, FS, s)))
    # stated tolerance: a stepping phase costs less than 1e-3 of the nominal-vs-Table-5 loss
    assert worst < 1e-3 * ref_loss, worst / ref_loss
    # a record that starts later (a window of a longer record) is as good
    longer = _att(truth, duration=DUR + 7.3)[730:]
    assert float(loss(longer, rec, FS, s)) < 1e-3 * ref_loss
