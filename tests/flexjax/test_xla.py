"""The XLA flags the entry points set (flexjax/xla.py)."""

import os
import subprocess
import sys
from pathlib import Path

from flexjax import xla

ROOT = Path(__file__).resolve().parents[2]
FUSION = "--xla_cpu_use_fusion_emitters=false"


def test_compile_flags_only_for_the_jaxlib_versions_they_were_measured_on():
    assert FUSION in xla.xla_flags("0.10.2")
    for version in ("0.4.30", "0.9.1", "0.11.0", "1.0"):
        flags = xla.xla_flags(version)
        assert FUSION not in flags, version
        assert set(xla.XLA_CPU_FLAGS) <= set(flags), version


def test_a_flag_the_user_set_is_kept(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_use_fusion_emitters=true")
    xla.apply_xla_workarounds()
    flags = os.environ["XLA_FLAGS"].split()
    assert "--xla_cpu_use_fusion_emitters=true" in flags
    assert FUSION not in flags
    assert set(xla.XLA_CPU_FLAGS) <= set(flags)


def test_the_installed_xla_accepts_every_flag_set_for_it():
    # XLA aborts the process at the first computation on a flag of XLA_FLAGS it does not
    # know: a version range in COMPILE_FLAGS that is wrong fails here.
    code = (
        "from flexjax.xla import apply_xla_workarounds, xla_flags\n"
        "apply_xla_workarounds()\n"
        "import jax.numpy as jnp\n"
        "print(float(jnp.ones(3).sum()), len(xla_flags()))\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    r = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.split()[0] == "3.0"
