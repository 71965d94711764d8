"""Spacecraft files: validation messages name the file and the field; round trips."""

import tomllib

import numpy as np
import pytest
from helpers import GOES8

import flexjax as fj
from flexjax._toml import dumps


def _doc():
    with open(GOES8, "rb") as f:
        return tomllib.load(f)


def _write(tmp_path, doc, name="sc.toml"):
    p = tmp_path / name
    p.write_text(dumps(doc))
    return p


def _expect(tmp_path, doc, *fragments):
    p = _write(tmp_path, doc)
    with pytest.raises(fj.SpacecraftFileError) as e:
        fj.load_spacecraft(p)
    msg = str(e.value)
    assert str(p) in msg
    for f in fragments:
        assert f in msg, msg


def test_missing_field(tmp_path):
    doc = _doc()
    del doc["appendages"][0]["modes"][1]["h"]
    _expect(tmp_path, doc, "appendages[0].modes[1].h", "missing")


def test_wrong_shape(tmp_path):
    doc = _doc()
    doc["bus"]["r_c_m"] = [0.0, 1.0]
    _expect(tmp_path, doc, "bus.r_c_m", "shape (3,)")


def test_nonpositive_mass(tmp_path):
    doc = _doc()
    doc["appendages"][1]["mass_kg"] = -9.0
    _expect(tmp_path, doc, "appendages[1].mass_kg", "positive")


def test_inertia_not_positive_definite(tmp_path):
    doc = _doc()
    doc["bus"]["inertia_kg_m2"][2][2] = -5.0
    _expect(tmp_path, doc, "bus.inertia_kg_m2", "positive definite")


def test_non_numeric(tmp_path):
    doc = _doc()
    doc["appendages"][0]["motor"]["omega_rad_s"] = "fast"
    _expect(tmp_path, doc, "appendages[0].motor.omega_rad_s", "number")


def test_too_many_modes_requested():
    with pytest.raises(fj.SpacecraftFileError, match="6 modes requested"):
        fj.load_spacecraft(GOES8, modes={"array": 6})


def test_not_toml(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("bus = [")
    with pytest.raises(fj.SpacecraftFileError, match="not valid TOML"):
        fj.load_spacecraft(p)


def test_table5_variant_rows():
    for theta, ip1_hx, t1_f in (
        (-90.0, 30.2520, 1.8325),
        (0.0, 30.2520, 1.8325),
        (45.0, 26.8907, 1.79),
        (90.0, 26.8907, 1.79),
    ):
        a = fj.load_spacecraft(GOES8, variant="table5", theta_deg=theta).appendage("array")
        assert a.h[0, 1] == pytest.approx(ip1_hx)
        assert a.frequency_hz[3] == pytest.approx(t1_f)
        assert a.h[1, 0] == pytest.approx(-0.009509)  # OP1 untouched (Table 2)
    with pytest.raises(fj.SpacecraftFileError, match=r"no row for theta = 30 deg"):
        fj.load_spacecraft(GOES8, variant="table5", theta_deg=30.0)


def test_defaults_and_round_trip(tmp_path):
    sc = fj.load_spacecraft(GOES8)
    assert [a.n_modes for a in sc.appendages] == [5, 2]
    arr = sc.appendage("array")
    assert float(arr.motor.omega) == 80.0 and float(arr.motor.zeta) == 0.1
    assert float(arr.motor.period) == 1.69
    assert float(arr.motor.step) == pytest.approx(np.radians(0.007))
    assert float(arr.motor.inertia) == 28.7784
    np.testing.assert_allclose(arr.damping_ratio, 0.005)
    p = tmp_path / "out.toml"
    fj.save_spacecraft(p, sc, header="round trip")
    sc2 = fj.load_spacecraft(p)
    for a, b in zip(sc.appendages, sc2.appendages):
        np.testing.assert_array_equal(a.h, b.h)
        np.testing.assert_array_equal(a.frequency_hz, b.frequency_hz)
        assert a.mode_names == b.mode_names
    np.testing.assert_array_equal(sc.bus.inertia, sc2.bus.inertia)
