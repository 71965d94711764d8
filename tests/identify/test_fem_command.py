"""``identify fem``: a CTS-like input to a spacecraft file, a plot and a summary, in
process; bad input names the file and the field."""

import argparse
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from identify.commands import fem as fem_cmd

CTS_INPUT = Path(__file__).parents[2] / "identify" / "data" / "cts_like_array.toml"


def test_identify_fem_end_to_end(tmp_path, capsys):
    out, png = tmp_path / "cts.toml", tmp_path / "modes.png"
    ap = argparse.ArgumentParser()
    fem_cmd.register(ap.add_subparsers())
    src = tmp_path / "in.toml"
    text = CTS_INPUT.read_text()
    src.write_text(
        text.replace("n_along = 20", "n_along = 8").replace("n_across = 4", "n_across = 2")
    )
    argv = ["fem", str(src), "--modes", "4", "--out", str(out), "--plot", str(png)]
    args = ap.parse_args(argv)
    assert args.func(args) == 0
    printed = capsys.readouterr().out
    assert f"wrote {out}\nwrote {png}\n" in printed and "{" not in printed
    args = ap.parse_args(argv + ["--json"])
    assert args.func(args) == 0
    summary = json.loads(capsys.readouterr().out)
    craft = tomllib.loads(out.read_text())
    assert png.stat().st_size > 1000
    assert [a["name"] for a in craft["appendages"]] == ["array_north", "array_south"]
    n, s = craft["appendages"]
    assert n["joint"] == s["joint"] == "revolute" and n["axis"] == [0.0, 1.0, 0.0]
    assert (
        len(n["modes"]) == 4
        and n["modes"][0]["frequency_hz"] == summary["component"]["frequency_hz"][0]
    )
    # the south array is the north one turned about x: y and z components change sign
    np.testing.assert_allclose(s["r_c_m"], np.array(n["r_c_m"]) * [1, -1, -1])
    np.testing.assert_allclose(s["modes"][1]["h"], np.array(n["modes"][1]["h"]) * [1, -1, -1])
    # Bad input names the file and the field.
    src.write_text(text.replace("tension_n = 20.0", "tension_n = -1.0"))
    args = ap.parse_args(["fem", str(src), "--out", str(out)])
    with pytest.raises(fem_cmd.UserError, match="array.tension_n"):
        args.func(args)


def test_the_command_reports_schema_errors(tmp_path):
    src = tmp_path / "in.toml"
    src.write_text(CTS_INPUT.read_text().replace("[bus]", "[buss]"))
    ap = argparse.ArgumentParser()
    fem_cmd.register(ap.add_subparsers())
    args = ap.parse_args(["fem", str(src), "--out", str(tmp_path / "out.toml")])
    with pytest.raises(fem_cmd.UserError, match=r"field 'buss': unknown key; did you mean 'bus'\?"):
        args.func(args)
    assert not (tmp_path / "out.toml").exists()
