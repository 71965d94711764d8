"""Declared parameter sets (identify.parameters.ParameterSet): GOES-8's default 13, the
``[identify]`` table of a spacecraft file, the names, the substitution into a model, and
the CTS-like two-array spacecraft identified (benchmarks/cts_recovery.py: a few seeds in
the default tier, 30 in the slow tier)."""

import importlib.util
import json
import math
import sys
import tomllib

import jax.numpy as jnp
import numpy as np
import pytest
from helpers import GOES8, ROOT

import flexjax as fj
from identify._errors import UserError
from identify.parameters import (
    F_SCALE,
    NAMES,
    ParameterSet,
    expand_names,
    parameter_set_of,
    parameter_space,
)

CTS = ROOT / "identify" / "data" / "cts_like.toml"

GOES8_NAMES = (
    "alpha_IP1.x", "alpha_IP1.y", "alpha_IP1.z", "alpha_T1.x", "alpha_T1.y", "alpha_T1.z",
    "h_IP1.x", "h_IP1.y", "h_IP1.z", "h_T1.x", "h_T1.y", "h_T1.z", "f_T1_hz",
)  # fmt: skip
"""Tadikonda's Table 5 parameters, in the order of every fit.json and checkpoint."""


def _cts_text(table: str) -> str:
    return CTS.read_text() + "\n" + table


def _cts(tmp_path, table: str, name="cts.toml") -> fj.Spacecraft:
    p = tmp_path / name
    p.write_text(_cts_text(table))
    return fj.load_spacecraft(p)


NORTH = '[identify]\nappendage = "array_north"\nmodes = ["T1", "OP1"]\nfrequencies = ["T1"]\n'


def _mode_data(path, appendage, mode):
    """The raw numbers of a mode in a TOML file (an independent reading)."""
    doc = tomllib.loads(path.read_text())
    app = next(a for a in doc["appendages"] if a["name"] == appendage)
    return next(m for m in app["modes"] if m["name"] == mode)


# -- GOES-8's default set -------------------------------------------------------------


def test_goes8_default_names_and_values():
    """Without an [identify] table GOES-8's file has the 13 Table 5 parameters, in the
    order of every existing fit, with the values of its TOML (read independently)."""
    sc = fj.load_spacecraft(GOES8)
    assert sc.identify == ()
    pset = parameter_set_of(sc)
    assert pset.names == GOES8_NAMES == NAMES
    assert pset.frequencies == ("f_T1_hz",)
    values = pset.read_values(sc)
    for mode in ("IP1", "T1"):
        m = _mode_data(GOES8, "array", mode)
        for i, a in enumerate("xyz"):
            assert values[f"alpha_{mode}.{a}"] == m["alpha"][i]
            assert values[f"h_{mode}.{a}"] == m["h"][i]
    assert values["f_T1_hz"] == _mode_data(GOES8, "array", "T1")["frequency_hz"]


def test_goes8_space_scales_unchanged():
    """The GOES-8 space: a coefficient's scale is max(|x|, 0.1 max|group|), the frequency's
    F_SCALE (5 %, logarithmic); the nested fit.json layout as before."""
    sc = fj.load_spacecraft(GOES8)
    space = parameter_space(sc)
    assert space.free == GOES8_NAMES and space.pset.names == GOES8_NAMES
    x = np.asarray(space.start)
    h_t1 = x[9:12]
    np.testing.assert_array_equal(
        np.asarray(space.scale)[9:12], np.maximum(np.abs(h_t1), 0.1 * np.abs(h_t1).max())
    )
    assert float(space.scale[12]) == F_SCALE
    u = np.zeros(13)
    u[12] = 1.0
    assert space.as_dict(jnp.asarray(u))["f_T1_hz"] == pytest.approx(x[12] * math.exp(0.05))
    nested = space.pset.values_to_nested(space.as_dict(jnp.zeros(13)))
    assert list(nested) == ["alpha_IP1", "alpha_T1", "h_IP1", "h_T1", "f_T1_hz"]
    assert space.pset.nested_to_values(nested) == space.as_dict(jnp.zeros(13))
    assert set(space.sign_modes()) == {"IP1", "T1"}


def test_expand_names_goes8():
    assert expand_names("h_T1,f_T1_hz") == ("h_T1.x", "h_T1.y", "h_T1.z", "f_T1_hz")
    assert expand_names(None) == GOES8_NAMES
    with pytest.raises(UserError, match="unknown parameter 'h_T2'"):
        expand_names("h_T2")
    with pytest.raises(UserError, match="at least one"):
        expand_names(",")


# -- the [identify] table ---------------------------------------------------------------


def test_identify_table_names_prefixed_where_modes_repeat(tmp_path):
    """The CTS-like arrays both have T1 and OP1: the names carry the appendage; the
    values are the file's (read independently); substituting changes exactly those
    entries of the north array and nothing of the south one."""
    sc = _cts(tmp_path, NORTH)
    assert sc.identify == (("array_north", ("T1", "OP1"), ("T1",)),)
    pset = parameter_set_of(sc)
    assert pset.coefficient_groups == (
        "array_north.alpha_T1",
        "array_north.alpha_OP1",
        "array_north.h_T1",
        "array_north.h_OP1",
    )
    assert pset.frequencies == ("array_north.f_T1_hz",)
    assert pset.size == 13 and pset.names[-1] == "array_north.f_T1_hz"
    v = pset.read_values(sc)
    m = _mode_data(CTS, "array_north", "OP1")
    assert [v[f"array_north.h_OP1.{a}"] for a in "xyz"] == m["h"]
    assert v["array_north.f_T1_hz"] == _mode_data(CTS, "array_north", "T1")["frequency_hz"]
    x = np.array([v[n] for n in pset.names]) + np.arange(1, 14) * 1e-3
    sc2 = pset.with_values(sc, x)
    n0, n2 = sc.appendage("array_north"), sc2.appendage("array_north")
    j_t1, j_op1 = n0.mode_names.index("T1"), n0.mode_names.index("OP1")
    np.testing.assert_allclose(
        np.asarray(n2.h)[:, j_op1] - np.asarray(n0.h)[:, j_op1], [10e-3, 11e-3, 12e-3]
    )
    np.testing.assert_allclose(
        np.asarray(n2.alpha)[:, j_t1] - np.asarray(n0.alpha)[:, j_t1], [1e-3, 2e-3, 3e-3]
    )
    changed = np.asarray(n2.frequency_hz) != np.asarray(n0.frequency_hz)
    assert changed.tolist() == [k == j_t1 for k in range(n0.n_modes)]
    for field in ("alpha", "h", "frequency_hz"):
        np.testing.assert_array_equal(
            getattr(sc2.appendage("array_south"), field),
            getattr(sc.appendage("array_south"), field),
        )
    assert pset.read_values(sc2) == dict(zip(pset.names, x.tolist()))


def test_unique_mode_names_are_not_prefixed(tmp_path):
    doc = tomllib.loads(CTS.read_text())
    for m in doc["appendages"][1]["modes"]:
        m["name"] = "S" + m["name"]
    doc["identify"] = {"appendage": "array_north", "modes": ["T1"], "frequencies": ["T1"]}
    sc = fj.spacecraft_from_dict(doc)
    pset = parameter_set_of(sc)
    assert pset.names == (
        "alpha_T1.x", "alpha_T1.y", "alpha_T1.z", "h_T1.x", "h_T1.y", "h_T1.z", "f_T1_hz",
    )  # fmt: skip
    assert expand_names("h_T1,f_T1_hz", pset=pset) == ("h_T1.x", "h_T1.y", "h_T1.z", "f_T1_hz")


def test_identify_tables_of_two_appendages_and_round_trip(tmp_path):
    table = (
        '[[identify]]\nappendage = "array_north"\nmodes = ["T1"]\n'
        '[[identify]]\nappendage = "array_south"\nfrequencies = ["T1", "OP1"]\n'
    )
    sc = _cts(tmp_path, table)
    pset = parameter_set_of(sc)
    assert pset.frequencies == ("array_south.f_T1_hz", "array_south.f_OP1_hz")
    assert pset.size == 8
    out = tmp_path / "back.toml"
    fj.save_spacecraft(out, sc)
    assert fj.load_spacecraft(out).identify == sc.identify


@pytest.mark.parametrize(
    "table, field, message",
    [
        ('[identify]\nappendage = "array_east"\nmodes = ["T1"]\n', "identify.appendage", "array_east"),
        ('[identify]\nappendage = "array_north"\nmodes = ["T9"]\n', "identify.modes", "T9"),
        ('[identify]\nappendage = "array_north"\nmodes = ["T1", "T1"]\n', "identify.modes", "more than once"),
        ('[identify]\nappendage = "array_north"\nfrequencies = "T1"\n', "identify.frequencies", "list"),
        ('[identify]\nappendage = "array_north"\nmode = ["T1"]\n', "identify.mode", "unknown"),
        ('[identify]\nappendage = "array_north"\n', "identify", "at least one mode"),
    ],
)  # fmt: skip
def test_identify_table_errors_name_the_field(tmp_path, table, field, message):
    p = tmp_path / "bad.toml"
    p.write_text(_cts_text(table))
    with pytest.raises(fj.SpacecraftFileError, match=message) as e:
        fj.load_spacecraft(p)
    assert field in str(e.value)


def test_a_mode_not_retained_and_a_spacecraft_without_a_set(tmp_path):
    """A declared mode beyond the retained ones, and a spacecraft with neither a table nor
    GOES-8's array, are user errors that say what to do."""
    p = tmp_path / "cts.toml"
    p.write_text(_cts_text('[identify]\nappendage = "array_north"\nmodes = ["OP3"]\n'))
    sc = fj.load_spacecraft(p)  # OP3 is the sixth mode; default_modes = 5
    with pytest.raises(UserError, match="no mode 'OP3'"):
        parameter_set_of(sc)
    with pytest.raises(UserError, match=r"\[identify\] table"):
        parameter_set_of(fj.load_spacecraft(CTS))


def test_prior_scale_and_space_of_a_declared_set(tmp_path):
    """Prior unit: max(|x|, norm of the mode vector) for a coefficient, F_SCALE for a
    frequency; the space's frequencies are logarithmic and held ones stay at the start."""
    sc = _cts(tmp_path, NORTH)
    pset = parameter_set_of(sc)
    v = pset.read_values(sc)
    unit = pset.prior_scale(v)
    h = np.array([v[f"array_north.h_OP1.{a}"] for a in "xyz"])
    k = pset.names.index("array_north.h_OP1.y")
    assert unit[k] == pytest.approx(np.linalg.norm(h))
    assert unit[-1] == F_SCALE
    space = parameter_space(sc, free=("array_north.h_T1.y", "array_north.f_T1_hz"))
    vals = space.as_dict(jnp.array([0.5, 2.0]))
    assert vals["array_north.f_T1_hz"] == pytest.approx(v["array_north.f_T1_hz"] * math.exp(0.1))
    assert vals["array_north.h_OP1.z"] == v["array_north.h_OP1.z"]
    assert space.sign_modes() == {}
    with pytest.raises(UserError, match="unknown parameters"):
        parameter_space(sc, free=("h_T1.y",))


def test_parameter_set_rejects_bad_entries():
    with pytest.raises(ValueError):
        ParameterSet((("array", "T1", "stiffness", "k_T1"),))
    with pytest.raises(ValueError):
        ParameterSet((("array", "T1", "h", "h_T1"), ("array", "IP1", "h", "h_T1")))


# -- the CTS-like spacecraft identified ---------------------------------------------------


def _study():
    sys.path.insert(0, str(ROOT / "benchmarks"))
    spec = importlib.util.spec_from_file_location(
        "cts_recovery", ROOT / "benchmarks" / "cts_recovery.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow
def test_cts_fit_record_end_to_end(tmp_path):
    """``identify fit --params FILE --record R`` in process (identify.fit.fit_record): the
    CTS-like spacecraft with its declared set, a record file of the frozen model; the
    fit.json, the fit table's names and the fitted spacecraft file carry the set."""
    from identify.fit import (
        FitOptions,
        GlobalSearch,
        RecordSource,
        Stopping,
        WarmStart,
        fit_record,
        silent,
    )
    from identify.records import write_record

    study = _study()
    sc_path = study.spacecraft_file(tmp_path)
    sc = fj.load_spacecraft(sc_path)
    pset = parameter_set_of(sc)
    truth = study.draw_truth(sc, pset, np.random.default_rng(3), 0.03, 0.02)
    rec = study.truth_record(pset.with_values(sc, [truth[n] for n in pset.names]), 80.0, 50.0,
                             0.02, 3)  # fmt: skip
    rec_path = write_record(tmp_path / "cts.csv", rec)
    opts = FitOptions(
        model="frozen",
        warm_start=WarmStart(enabled=False),
        global_search=GlobalSearch(enabled=False),
        stopping=Stopping(max_iter=40),
    )
    source = RecordSource(record=str(rec_path), params=str(sc_path), fs_model_hz=None)
    problem, result, files = fit_record(source, opts, tmp_path / "out", progress=silent,
                                        plots=False)  # fmt: skip
    assert problem.objective.theta0.shape == (2,)  # one angle per joint
    assert result.free == pset.names and result.converged
    doc = json.loads((tmp_path / "out" / "fit.json").read_text())
    assert list(doc["parameters"]) == list(pset.groups)
    assert len(doc["parameters"]["array_north.h_OP1"]) == 3
    back = fj.load_spacecraft(tmp_path / "out" / "fitted_spacecraft.toml")
    assert back.identify == sc.identify
    fitted = pset.read_values(back)
    for n in pset.names:
        assert fitted[n] == pytest.approx(result.parameters[n], rel=1e-12, abs=1e-15)
    unc = result.uncertainty
    for n in ("array_north.h_T1.y", "array_north.f_T1_hz"):
        assert abs(result.parameters[n] - truth[n]) <= 3 * unc.standard_errors[n], n


@pytest.mark.slow
def test_cts_recovery_smoke():
    """Two seeds of benchmarks/cts_recovery.py: every fit converges and explains its
    record, the records determine T1's frequency, and every parameter they determine lies
    within 3 standard errors of the truth. (Over two seeds the median prior share of
    T1's torsion coupling h_T1.y can lie above the threshold; the 30-seed study checks
    it.)"""
    study = _study()
    doc = study.study(2, log=lambda s: None)
    s = doc["summary"]
    assert s["converged"] == 2 and s["adequate"] == 2
    assert "array_north.f_T1_hz" in s["checked"], s
    names = doc["settings"]["names"]
    z = (np.array(doc["per_seed"]["est"]) - doc["per_seed"]["truth"]) / np.array(
        doc["per_seed"]["se"]
    )
    for n in s["checked"]:
        assert np.all(np.abs(z[:, names.index(n)]) <= 3.0), (n, z[:, names.index(n)])


@pytest.mark.study
def test_cts_recovery_30_seeds():
    """benchmarks/cts_recovery.py over 30 seeds: the coverage at 2 SE of every parameter
    the records determine within the binomial acceptance interval of 95.4 % (Bonferroni
    over them), every fit converged."""
    study = _study()
    doc = study.study(30, log=lambda s: None)
    assert study.verdict(doc["summary"]) == [], doc["summary"]


def test_frozen_lines_of_two_joints_explain_their_record(tmp_path):
    """The frozen model's lines from its transfer function (identify.lines.linear_lines)
    against a record of its own time series (flexjax.linear_steady_response,
    track_angle=False) plus white noise, for the two-joint CTS-like model: the data
    misfit is at the noise level (0.5 chi-square of the 30 line residuals: above 40 with
    probability 1e-6), each joint stepping by its own motor's step (counted twice, the
    misfit is thousands)."""
    from identify.fit import FitOptions, GlobalSearch, WarmStart, build_problem

    study = _study()
    sc = fj.load_spacecraft(study.spacecraft_file(tmp_path))
    rec = study.truth_record(sc, 80.0, 50.0, 0.02, 11)
    opts = FitOptions(
        theta_deg=0.0,
        model="frozen",
        warm_start=WarmStart(enabled=False),
        global_search=GlobalSearch(enabled=False),
    )
    obj = build_problem(rec, sc, opts).objective
    assert np.asarray(obj.lines.amplitudes).size == 15
    assert float(obj.data_misfit(jnp.zeros(obj.space.n_free))[0]) < 40.0
