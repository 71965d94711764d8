"""System level (Section 2): unconstrained modes, inertance and modal gains, stored
angular momentum."""

import dataclasses
import tomllib
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

import flexjax as fj
from flexjax import fem

CTS_INPUT = Path(__file__).parents[2] / "identify" / "data" / "cts_like_array.toml"


@pytest.fixture(scope="module")
def result():
    inp = fem.load_cts_input(CTS_INPUT)
    inp = dataclasses.replace(inp, mesh={**inp.mesh, "n_along": 10, "n_across": 2})
    return inp, fem.analyse_cts(inp, 6)


def _system(cfg, craft):
    b = cfg.bus
    apps = [fem.appendage_from_record(a) for a in craft["appendages"]]
    return fem.hybrid_system(b["mass"], b["r_c"], b["inertia"], apps), apps


def test_constrained_frequencies_lie_below_unconstrained(result):
    # Appendix C: the constrained (bus held) frequencies interlace below the free ones.
    cfg, res = result
    system, apps = _system(cfg, res.craft)
    fu, _ = fem.unconstrained_modes(system)
    fu = np.asarray(fu)
    assert np.all(np.abs(fu[:6]) < 1e-6)  # six rigid-body modes
    fc = np.sort(np.concatenate([np.sqrt(a.omega2) / (2 * np.pi) for a in apps]))
    assert np.all(fc <= fu[6:] * (1 + 1e-12))
    assert np.all(fu[6:-6] <= fc[6:] * (1 + 1e-12))  # Cauchy interlacing (6 constraints)
    assert np.max(fu[6:] / fc - 1) > 1e-3  # and the coupling is not trivially zero


def test_inertance_from_constrained_modes_equals_unconstrained_modal_gains(result):
    # Eq. (94): the inertance does not depend on the modal expansion.
    cfg, res = result
    system, _ = _system(cfg, res.craft)
    f, gains = fem.modal_gains(system)
    Om2 = (2 * np.pi * np.asarray(f)) ** 2
    Minv = np.linalg.inv(np.asarray(system.M[:6, :6]))
    for s in (0.3, 1.7j, 2.0 + 0.5j):
        lhs = np.linalg.inv(s**2 * np.asarray(fem.inertance(system, s)))
        rhs = Minv / s**2 + np.einsum("k,kij->ij", 1 / (s**2 + Om2), np.asarray(gains))
        np.testing.assert_allclose(lhs, rhs, rtol=1e-8, atol=1e-12 * np.abs(lhs).max())


def test_stored_angular_momentum_limits(result):
    cfg, res = result
    system, apps = _system(cfg, res.craft)
    fu = np.asarray(fem.unconstrained_modes(system)[0])[6:]
    # h_s = 0: the unconstrained frequencies.
    f0 = np.asarray(fem.gyroscopic_frequencies(system, jnp.zeros(3)))
    np.testing.assert_allclose(f0[f0 > 1e-4], fu, rtol=1e-8)
    # Rigid spacecraft (no modes): nutation at h_s / sqrt(I_x I_z) about the centre of mass
    # (Eq. 47; the CTS-like craft is symmetric so the CM is the bus origin).
    rigid = fem.HybridSystem(M=system.M[:6, :6], K=jnp.zeros((6, 6)))
    hs = 50.0
    I = np.asarray(system.M[3:6, 3:6])
    fn = np.asarray(fem.gyroscopic_frequencies(rigid, jnp.array([0.0, hs, 0.0])))
    assert fn.max() == pytest.approx(hs / np.sqrt(I[0, 0] * I[2, 2]) / (2 * np.pi), rel=1e-9)
    # Very large h_s: the bus attitude is held, so the flexible frequencies tend to those
    # with the bus roll and yaw locked (Section 2.5, w_N >> w_1; the wheel is along pitch).
    keep = np.r_[0:3, 4, 6 : system.M.shape[0]]  # roll and yaw held; pitch (along h_s) free
    lam, _ = fem.generalized_eigh(system.K[np.ix_(keep, keep)], system.M[np.ix_(keep, keep)])
    f_lock = np.asarray(fem.frequencies_hz(lam))[4:]
    fb = np.asarray(fem.gyroscopic_frequencies(system, jnp.array([0.0, 1e6, 0.0])))
    flex = fb[(fb > 1e-3) & (fb < 100.0)]
    np.testing.assert_allclose(flex, f_lock, rtol=1e-4)
    # and a moderate wheel moves them between the two limits
    fm = np.asarray(fem.gyroscopic_frequencies(system, jnp.array([0.0, 200.0, 0.0])))
    assert np.any(np.abs(fm[(fm > 1e-2) & (fm < 100)][: len(fu)] - fu) > 1e-6)


def _fem_error(tmp_path, text, *fragments):
    src = tmp_path / "in.toml"
    src.write_text(text)
    with pytest.raises(fj.SchemaError) as e:
        fem.load_cts_input(src)
    msg = str(e.value)
    assert e.value.source == str(src) and msg.startswith(f"{src}: "), msg
    for f in fragments:
        assert f in msg, msg
    return e.value


def test_fem_input_refuses_unknown_keys_with_the_nearest_name(tmp_path):
    text = CTS_INPUT.read_text()
    e = _fem_error(
        tmp_path,
        text.replace("tension_n = 20.0", "tension_N = 20.0"),
        "field 'array.tension_N': unknown key; did you mean 'tension_n'?",
    )
    assert e.field == "array.tension_N"
    _fem_error(
        tmp_path,
        text.replace("n_across = 4 ", "n_acros = 4  "),
        "field 'mesh.n_acros'",
        "did you mean 'n_across'?",
    )
    _fem_error(tmp_path, text.replace("[modal]", "[modals]"), "field 'modals'", "'modal'?")
    _fem_error(
        tmp_path,
        text.replace('direction = "-y"', 'direction = "-y"\nmount = 1'),
        "field 'arrays[1].mount': unknown key; expected one of 'direction', 'interface_m', 'name'",
    )
    # the motor inertia is computed, so a value in the file would be silently replaced
    _fem_error(
        tmp_path,
        text.replace("period_s = 1.69", "period_s = 1.69\ninertia_kg_m2 = 1.0"),
        "field 'motor.inertia_kg_m2': not read",
    )


def test_fem_input_bundled_file():
    inp = fem.load_cts_input(CTS_INPUT)
    assert inp.name == "CTS-like" and [a["name"] for a in inp.arrays] == [
        "array_north",
        "array_south",
    ]
    assert inp.array["tension"] == 20.0 and inp.mesh["across"] == "chord"
    np.testing.assert_array_equal(inp.bus["wheel"], [0.0, -20.0, 0.0])
    from_dict = fem.cts_input_from_dict(tomllib.loads(CTS_INPUT.read_text()))
    assert from_dict.source == "<fem input>" and from_dict.array == inp.array
