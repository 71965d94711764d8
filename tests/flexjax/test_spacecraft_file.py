"""Spacecraft files: validation messages name the file and the field; round trips."""

import os
import pickle
import tomllib
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import GOES8

import flexjax as fj
from flexjax._toml import dumps

DATA = Path(__file__).parents[2] / "identify" / "data"


def _doc():
    with open(GOES8, "rb") as f:
        return tomllib.load(f)


def _write(tmp_path, doc, name="sc.toml"):
    p = tmp_path / name
    p.write_text(dumps(doc))
    return p


def _expect(tmp_path, doc, *fragments, **kwargs):
    p = _write(tmp_path, doc)
    with pytest.raises(fj.SpacecraftFileError) as e:
        fj.load_spacecraft(p, **kwargs)
    msg = str(e.value)
    assert str(p) in msg
    for f in fragments:
        assert f in msg, msg
    return e.value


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


def test_unknown_key_in_bus(tmp_path):
    doc = _doc()
    doc["bus"]["mas_kg"] = doc["bus"].pop("mass_kg")
    e = _expect(tmp_path, doc, "field 'bus.mas_kg': unknown key; did you mean 'mass_kg'?")
    assert isinstance(e, fj.SchemaError) and e.field == "bus.mas_kg"
    assert e.source == str(tmp_path / "sc.toml")


def test_unknown_key_in_mode(tmp_path):
    doc = _doc()
    md = doc["appendages"][0]["modes"][2]
    md["freqency_hz"] = md.pop("frequency_hz")
    _expect(
        tmp_path,
        doc,
        "field 'appendages[0].modes[2].freqency_hz': unknown key; did you mean 'frequency_hz'?",
    )
    # also in a mode beyond default_modes (not kept, but selectable with modes=)
    doc = _doc()
    doc["appendages"][1]["modes"][4]["alfa"] = [0.0, 0.0, 0.0]
    _expect(tmp_path, doc, "field 'appendages[1].modes[4].alfa'", "did you mean 'alpha'?")


def test_unknown_section(tmp_path):
    doc = _doc()
    doc["buss"] = doc.pop("bus")
    _expect(tmp_path, doc, "field 'buss': unknown key; did you mean 'bus'?")


def test_unknown_keys_elsewhere(tmp_path):
    doc = _doc()
    doc["appendages"][0]["motor"]["omega_rad"] = 80.0
    _expect(tmp_path, doc, "'appendages[0].motor.omega_rad'", "did you mean 'omega_rad_s'?")
    doc = _doc()
    doc["appendages"][1]["colour"] = "gold"
    _expect(tmp_path, doc, "field 'appendages[1].colour': unknown key; expected one of 'axis',")
    doc = _doc()
    doc["variants"][1]["angle_deg"] = doc["variants"][1].pop("angles_deg")
    _expect(tmp_path, doc, "field 'variants[1].angle_deg'", "did you mean 'angles_deg'?")
    doc = _doc()  # a variant's mode name and data keys, checked whichever variant is used
    doc["variants"][0]["modes"]["IPl"] = doc["variants"][0]["modes"].pop("IP1")
    _expect(tmp_path, doc, "field 'variants[0].modes.IPl'", "did you mean 'IP1'?")
    doc = _doc()
    doc["variants"][2]["modes"]["T1"]["frequency"] = 1.8
    _expect(tmp_path, doc, "'variants[2].modes.T1.frequency'", "did you mean 'frequency_hz'?")
    doc = _doc()  # read only with a revolute joint: refused rather than ignored
    doc["appendages"][1]["axis"] = [0.0, 1.0, 0.0]
    _expect(tmp_path, doc, "field 'appendages[1].axis'", "joint = 'revolute'")


def test_metadata_keys_accepted_and_bundled_files_load(tmp_path):
    doc = _doc()
    doc["description"] = "GOES-8 with notes"
    doc["bus"]["source"] = "Table 1"
    doc["appendages"][0]["notes"] = "solar array"
    doc["appendages"][0]["modes"][0]["source"] = "Table 2"
    sc = fj.load_spacecraft(_write(tmp_path, doc))
    np.testing.assert_array_equal(sc.bus.inertia, fj.load_spacecraft(GOES8).bus.inertia)
    for theta in (-90.0, 0.0, 45.0, 90.0):
        fj.load_spacecraft(GOES8, variant="table5", theta_deg=theta)
    fj.load_spacecraft(GOES8, modes={"array": 5, "sail": 5})
    assert [a.n_modes for a in fj.load_spacecraft(DATA / "cts_like.toml").appendages] == [5, 5]


def test_non_positive_definite_inertia_names_the_appendage(tmp_path):
    doc = _doc()
    doc["appendages"][1]["inertia_kg_m2"] = np.diag([1.0, 1.0, 1e-12]).tolist()
    _expect(tmp_path, doc, "field 'appendages[1].inertia_kg_m2'", "positive definite inertia")


def test_public_names():
    from flexjax import fem

    # Physics and solvers only: generic file helpers stay private.
    for private in ("write_text_atomic", "write_bytes_atomic", "dumps_toml", "SchemaReader"):
        assert not hasattr(fj, private), private
    assert issubclass(fj.SpacecraftFileError, fj.SchemaError)
    assert issubclass(fj.SchemaError, ValueError)
    assert callable(fj.is_positive_definite)
    assert fem.CTS_SCHEMA == "flexjax.fem.cts/1"
    for name in ("load_cts_input", "cts_input_from_dict", "analyse_cts"):
        assert callable(getattr(fem, name))
    e = pickle.loads(pickle.dumps(fj.SpacecraftFileError("a.toml", "bus.x", "bad")))
    assert (type(e), e.source, e.field, str(e)) == (
        fj.SpacecraftFileError,
        "a.toml",
        "bus.x",
        "a.toml: field 'bus.x': bad",
    )


def test_is_positive_definite():
    A = np.diag([3.0, 2.0, 1.0])
    assert fj.is_positive_definite(A) and fj.is_positive_definite(A.tolist())
    assert not fj.is_positive_definite(np.diag([3.0, 2.0, 1e-10]))  # relative to the trace
    assert fj.is_positive_definite(np.diag([3.0, 2.0, 1e-10]), rtol=1e-12)
    assert not fj.is_positive_definite(np.diag([3.0, 2.0, -1.0]))
    assert not fj.is_positive_definite(np.zeros((3, 3)))
    batch = jnp.stack([jnp.asarray(A), -jnp.asarray(A), jnp.diag(jnp.array([1.0, 1.0, 1e-12]))])
    np.testing.assert_array_equal(
        jax.jit(jax.vmap(fj.is_positive_definite))(batch), [True, False, False]
    )
    np.testing.assert_array_equal(fj.is_positive_definite(batch), [True, False, False])


def test_write_text_atomic(tmp_path):
    from flexjax._spacecraft_file import write_text_atomic

    p = tmp_path / "sub" / "out.txt"
    old = os.umask(0o027)
    try:
        write_text_atomic(p, "one\n")
    finally:
        os.umask(old)
    assert p.read_text() == "one\n" and (p.stat().st_mode & 0o777) == 0o640
    write_text_atomic(p, "two \u00b5\n")
    assert p.read_text(encoding="utf-8") == "two \u00b5\n"
    assert (p.stat().st_mode & 0o777) == 0o644 & ~old
    # a failure (the target is a folder) names the path and leaves no temporary file
    d = tmp_path / "sub" / "folder"
    d.mkdir()
    with pytest.raises(OSError) as e:
        write_text_atomic(d, "x")
    assert str(d) in str(e.value) and e.value.filename == str(d)
    assert sorted(x.name for x in (tmp_path / "sub").iterdir()) == ["folder", "out.txt"]
