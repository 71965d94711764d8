"""The installed wheel: built from this tree, installed into a fresh virtual environment,
run from an empty folder. Its bundled data (spacecraft files, records) must come from the
wheel, and its fit must be the editable install's.

The fresh environment gets the wheel alone (``--no-deps``); its dependencies (JAX,
diffrax, ...) are made importable from the test's own environment by a path file, which
adds that folder to ``sys.path`` without running its path files: the editable install
there is not activated, so ``flexjax`` and ``identify`` are imported from the wheel.
"""

import json
import os
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest
from helpers import EXE, ROOT

pytestmark = pytest.mark.e2e


def _run(cmd, cwd, env=None, timeout=1800):
    p = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert p.returncode == 0, f"{cmd} failed ({p.returncode}):\n{p.stdout}\n{p.stderr}"
    return p


@pytest.fixture(scope="module")
def wheel_env(tmp_path_factory):
    base = tmp_path_factory.mktemp("wheel")
    dist = base / "dist"
    _run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(dist), str(ROOT)], base
    )
    (wheel,) = dist.glob("flexjax-*.whl")
    env_dir = base / "venv"
    venv.create(env_dir, with_pip=True)
    py = env_dir / "bin" / "python"
    _run([str(py), "-m", "pip", "install", "-q", "--no-deps", str(wheel)], base)
    site = _run(
        [str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], base
    ).stdout.strip()
    (Path(site) / "_deps_of_the_test.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    return env_dir, base


def test_the_wheel_holds_and_finds_its_data(wheel_env):
    env_dir, base = wheel_env
    empty = base / "empty"
    empty.mkdir()
    py = env_dir / "bin" / "python"
    where = _run(
        [
            str(py),
            "-c",
            "import identify, identify._runtime as r; print(identify.__file__); "
            "print(r.data_dir())",
        ],
        empty,
    ).stdout.split()
    assert str(env_dir) in where[0] and str(env_dir) in where[1], where
    assert (Path(where[1]) / "goes8.toml").exists()
    assert (Path(where[1]) / "records" / "goes8_theta0_table5.csv").exists()
    exe = str(env_dir / "bin" / "identify")
    version = _run([exe, "--version"], empty).stdout.strip()
    installed = _run(
        [str(py), "-c", "from importlib.metadata import version; print(version('flexjax'))"],
        empty,
    ).stdout.strip()
    assert version == f"identify {installed}", version
    out = json.loads(_run([exe, "frequencies", "--theta", "0", "--json"], empty).stdout)
    assert len(out["system_frequencies_hz"]) > 5
    assert sorted(os.listdir(empty)) == []


def test_the_wheels_fit_is_the_editable_installs(wheel_env, tmp_path):
    env_dir, base = wheel_env
    empty = base / "fit_here"
    empty.mkdir()
    cmd = ["fit", "--theta", "0", "--no-plots", "--quiet", "--out", "out"]
    _run([str(env_dir / "bin" / "identify"), *cmd], empty)
    editable = [EXE] if isinstance(EXE, str) else list(EXE)
    _run([*editable, *cmd], tmp_path)
    wheel_fit = json.loads((empty / "out" / "fit.json").read_text())
    editable_fit = json.loads((tmp_path / "out" / "fit.json").read_text())
    assert wheel_fit["parameters"].keys() == editable_fit["parameters"].keys()
    for group, value in editable_fit["parameters"].items():
        assert wheel_fit["parameters"][group] == pytest.approx(value, rel=1e-9), group
    assert Path(wheel_fit["record"]).name == "goes8_theta0_table5.csv"
