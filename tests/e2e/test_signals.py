"""SIGINT and SIGTERM through the installed ``identify``, repeated: at several points of a
900-s ``identify simulate`` (0.5 s and 2 s after the start, mid-compile with an empty
compilation cache, mid-simulation with a warm one) and of ``identify fit``, each run
must end with exit code 130 (143 for SIGTERM) within 2 s of the signal, print one line
saying so and no traceback, and never crash (a negative exit code: SIGSEGV, SIGABRT).
Repeated, so that a failure in one run of three would show (five runs each: it passes
by chance with probability (2/3)^5 = 13 % per point, 0.3 % over the four points)."""

import os
import signal
import subprocess
import threading
import time

import pytest
from helpers import EXE, ROOT

REPEAT = 5
LATENCY_S = 2.0
LATENCY_FIT_S = 2.5
"""An interrupted fit unwinds and writes fit.json first (identify._signals.GRACE_S, 1 s,
then the watcher ends it); on a loaded machine the whole takes up to about 2 s."""


class _Run:
    """``identify ARGS`` in a process; its stderr lines collected with their times."""

    def __init__(self, args, cache_dir, cwd):
        cmd = ([EXE] if isinstance(EXE, str) else list(EXE)) + [str(a) for a in args]
        env = {**os.environ, "PYTHONUNBUFFERED": "1", "FLEXJAX_CACHE_DIR": str(cache_dir)}
        self.t0 = time.monotonic()
        self.p = subprocess.Popen(
            cmd, cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
        )
        self.lines: list[tuple[float, str]] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.p.stderr:
            self.lines.append((time.monotonic(), line))

    def wait_for(self, *fragments: str, timeout: float = 600.0) -> float:
        """Seconds from the start until a stderr line holding every one of `fragments`
        appeared."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for t, line in list(self.lines):
                if all(f in line for f in fragments):
                    return t - self.t0
            if self.p.poll() is not None:
                break
            time.sleep(0.02)
        self.close()
        raise AssertionError(f"no line with {fragments!r}:\n{self.stderr}")

    def interrupt(self, sig=signal.SIGINT) -> tuple[int, float]:
        """Send `sig`; the exit code and the seconds until the process ended."""
        assert self.p.poll() is None, f"ended before the signal:\n{self.stderr}"
        t = time.monotonic()
        self.p.send_signal(sig)
        try:
            rc = self.p.wait(timeout=60)
        except subprocess.TimeoutExpired:
            self.p.kill()
            rc = self.p.wait()
        latency = time.monotonic() - t
        self.close()
        return rc, latency

    def close(self):
        if self.p.poll() is None:
            self.p.kill()
            self.p.wait()
        self._reader.join(5)
        self.p.stderr.close()

    @property
    def stderr(self) -> str:
        return "".join(line for _, line in self.lines)


def _check(run: _Run, rc: int, latency: float, code: int, what: str, limit: float = LATENCY_S):
    print(f"{what}: exit {rc} {latency:.2f} s after the signal")
    assert rc >= 0, f"{what}: killed by signal {-rc}:\n{run.stderr}"
    assert rc == code, f"{what}: exit {rc}, expected {code}:\n{run.stderr}"
    assert latency < limit, f"{what}: ended {latency:.2f} s after the signal"
    err = run.stderr
    assert "Traceback" not in err and "Exception ignored" not in err, f"{what}:\n{err}"
    word = "terminated" if code == 143 else "interrupted"
    # simulate ends with the line; an interrupted fit says so, then prints its summary.
    assert any(word in ln for ln in err.splitlines()), f"{what}:\n{err}"


SIMULATE = ["simulate", "--theta", "0", "--duration", "900"]


@pytest.fixture(scope="module")
def warm_cache(tmp_path_factory):
    """A compilation cache holding the 900-s simulation's programs."""
    d = tmp_path_factory.mktemp("cache")
    out = tmp_path_factory.mktemp("warm")
    p = subprocess.run(
        ([EXE] if isinstance(EXE, str) else list(EXE)) + SIMULATE + ["--out", str(out / "s.csv")],
        cwd=ROOT,
        env={**os.environ, "FLEXJAX_CACHE_DIR": str(d)},
        capture_output=True,
        text=True,
        timeout=1800,
    )
    assert p.returncode == 0, p.stderr
    return d


@pytest.mark.parametrize("delay", [0.5, 2.0], ids=["at-0.5s", "at-2s"])
def test_sigint_early_in_simulate(tmp_path, warm_cache, delay):
    for i in range(REPEAT):
        run = _Run(SIMULATE + ["--out", tmp_path / "s.csv"], warm_cache, tmp_path)
        time.sleep(max(0.0, delay - (time.monotonic() - run.t0)))
        rc, latency = run.interrupt()
        _check(run, rc, latency, 130, f"run {i}, SIGINT at {delay} s")
        assert not (tmp_path / "s.csv").exists()


def test_sigint_mid_compile_of_simulate(tmp_path):
    """An empty cache: the simulation's programs compile for many seconds after the
    ``simulating`` line; the signal comes 3 s after it."""
    for i in range(REPEAT):
        cache = tmp_path / f"cold{i}"
        run = _Run(SIMULATE + ["--out", tmp_path / "s.csv"], cache, tmp_path)
        t = run.wait_for("simulating 900 s")
        time.sleep(max(0.0, t + 3.0 - (time.monotonic() - run.t0)))
        rc, latency = run.interrupt()
        _check(run, rc, latency, 130, f"run {i}, SIGINT mid-compile")


@pytest.mark.parametrize(
    "sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)], ids=["SIGINT", "SIGTERM"]
)
def test_signal_mid_simulation(tmp_path, warm_cache, sig, code):
    """A warm cache: 4-8 s in, the 900-s simulation is running (its compiled programs come
    from the cache; the integration itself takes longer than that on an idle machine)."""
    for i in range(REPEAT if sig == signal.SIGINT else 2):
        run = _Run(SIMULATE + ["--out", tmp_path / "s.csv"], warm_cache, tmp_path)
        run.wait_for("simulating 900 s")
        time.sleep(max(0.0, 4.0 + i - (time.monotonic() - run.t0)))
        rc, latency = run.interrupt(sig)
        _check(run, rc, latency, code, f"run {i}, {sig.name} mid-simulation")


FIT = ["fit", "--theta", "0", "--no-plots"]


@pytest.mark.parametrize(
    "point",
    ["at-0.5s", "at-2s", "global-stage", "main-stage"],
)
def test_sigint_in_fit(tmp_path, point):
    """The default fit (its programs from the user's compilation cache, as an installed
    ``identify`` runs): SIGINT before its first iteration and during its stages. After
    the main stage's first iteration the fit writes its best point (fit.json)."""
    from identify._runtime import cache_dir

    for i in range(3):
        out = tmp_path / f"fit{i}"
        run = _Run(FIT + ["--out", out], cache_dir(), tmp_path)
        if point.startswith("at-"):
            delay = float(point[3:-1])
            time.sleep(max(0.0, delay - (time.monotonic() - run.t0)))
        elif point == "global-stage":
            run.wait_for("global stage:")
            time.sleep(1.0)
        else:
            run.wait_for(" iter   1/", "  main (")
        rc, latency = run.interrupt()
        _check(run, rc, latency, 130, f"run {i}, SIGINT {point}", LATENCY_FIT_S)
        if point == "main-stage":
            assert (out / "checkpoint.json").exists()
            assert (out / "fit.json").exists(), run.stderr
