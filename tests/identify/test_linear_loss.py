"""The exact linear fast path (flexjax/_linear_response.py) through identify's PSD loss:
its gradients against central differences, and at flight amplitudes over 80 s against
the nonlinear simulation; the ``frequencies --bode`` command."""

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import few_parameters, goes8

import flexjax as fj
from flexjax._linear_response import linear_steady_response
from flexjax.spectra import remove_polynomial
from identify import loss as L
from identify.cli import main


def _rel(a, b, degree=1):
    """max |a - b| / max |b| after removing a degree-``degree`` trend from both."""
    a = np.asarray(remove_polynomial(jnp.asarray(a), degree))
    b = np.asarray(remove_polynomial(jnp.asarray(b), degree))
    return float(np.abs(a - b).max() / np.abs(b).max())


def _loss_setup():
    truth = goes8(variant="table5", theta_deg=0.0)
    rec = linear_steady_response(truth, 0.0, duration_s=10.24, fs_hz=50.0, phase_s=0.5)
    s = L.LossSettings(nperseg=256)
    return s, L.precompute(rec.attitude_urad, 50.0, s)


@pytest.mark.slow
def test_gradients_match_finite_differences():
    """Loss (PSD matching) of the nominal model against a Table 5 record: autodiff
    (reverse and forward mode) against central differences, every parameter and the phase."""
    settings, rs = _loss_setup()
    sc = goes8(theta_deg=0.0)
    get, put = few_parameters(sc)

    @jax.jit
    def f(p, phase):
        r = linear_steady_response(put(sc, p), 0.0, duration_s=10.24, fs_hz=50.0, phase_s=phase)
        return L.loss(r.attitude_urad, rs, 50.0, settings)

    p0, ph0 = get(sc), jnp.asarray(0.913)  # no sample on a step (a kink in phase)
    g, gph = jax.grad(f, argnums=(0, 1))(p0, ph0)
    jv = jax.jvp(lambda p: f(p, ph0), (p0,), (p0,))[1]  # forward mode (fits use it)
    assert float(jv) == pytest.approx(float(g @ p0), rel=1e-9)
    for i in range(p0.size):
        h = 1e-5 * abs(float(p0[i]))
        e = jnp.zeros_like(p0).at[i].set(h)
        fd = (float(f(p0 + e, ph0)) - float(f(p0 - e, ph0))) / (2 * h)
        assert float(g[i]) == pytest.approx(
            fd, rel=1e-5, abs=1e-6 * abs(float(g @ p0)) / abs(float(p0[i]))
        ), i
    h = 1e-5
    fd = (float(f(p0, ph0 + h)) - float(f(p0, ph0 - h))) / (2 * h)
    # The PSD loss hardly depends on the phase (cancellation), and its rounding noise (~1e-12)
    # limits the central difference to ~1e-5 of this derivative.
    assert float(gph) == pytest.approx(fd, rel=1e-4)


ANGLES = [-90.0, 0.0, 45.0, 90.0]
KW80 = dict(duration_s=80.0, fs_hz=100.0, phase_s=0.37)


@pytest.mark.slow
@pytest.mark.parametrize("theta_deg", ANGLES)
def test_acceptance_80s(theta_deg):
    """Issue 6 at each angle, 80 s at 100 Hz, Table 5 (benchmarks/README.md has the numbers):
    the angle-tracking linear path within 1e-4 of the nonlinear implicit simulation after
    drift removal, and its PSD loss against it below 1e-6 of the nominal-vs-Table-5 loss.
    The frozen model misses both (the array turns 0.33 deg in 80 s)."""
    th = math.radians(theta_deg)
    sc = goes8(variant="table5", theta_deg=theta_deg)
    nl = fj.simulate(sc, th, **KW80).attitude_urad
    lin = linear_steady_response(sc, th, **KW80).attitude_urad
    frozen = linear_steady_response(sc, th, track_angle=False, **KW80).attitude_urad
    nom = fj.simulate(goes8(theta_deg=theta_deg), th, **KW80).attitude_urad
    rs = L.precompute(nl, 100.0)
    ref = float(L.loss(nom, rs, 100.0))
    assert _rel(lin, nl) < 1e-4
    assert float(L.loss(lin, rs, 100.0)) < 1e-6 * ref
    assert _rel(frozen, nl) > 10 * _rel(lin, nl)


@pytest.mark.slow
def test_cli_frequencies_bode(tmp_path, capsys):

    out = tmp_path / "bode.png"
    rc = main(["frequencies", "--theta", "45", "--params", "table5", "--bode", str(out), "--json"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["bode"] == str(out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in tmp_path.iterdir()] == ["bode.png"]  # no temporary left behind
