"""Property-based tests of every reader of hostile input: CSV and ``.npz`` records,
spacecraft TOML files, checkpoints and start values. Whatever the bytes, a reader returns
a value or raises one of the project's typed errors (:class:`identify.UserError`, with
its subclass :class:`identify.ResourceError`); nothing else may escape.

The examples per reader come from the Hypothesis profile: ``readers`` (a few hundred) in
the default suite, ``readers-e2e`` (2,000) in the copy of these tests under
``tests/e2e/test_fuzz_readers.py``, which builds them with :func:`build`.
"""

from __future__ import annotations

import io
import json
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from identify._errors import UserError

ROOT = Path(__file__).resolve().parents[2]
GOES8_TEXT = (ROOT / "identify" / "data" / "goes8.toml").read_text()

# The default tier's examples are the same on every run (a red CI is the code's, not the
# draw's); the e2e tier's 2000 are new each run and look further.
settings.register_profile(
    "readers",
    max_examples=300,
    derandomize=True,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    database=None,
)
settings.register_profile(
    "readers-e2e",
    max_examples=2000,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    database=None,
)

COLUMNS = ("t_s", "roll_urad", "pitch_urad", "yaw_urad")

# ---- strategies

json_scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.floats(allow_nan=False, allow_infinity=False),
    st.text(max_size=12),
)
json_values = st.recursive(
    json_scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=5), st.dictionaries(st.text(max_size=8), inner, max_size=5)
    ),
    max_leaves=12,
)
numbers_text = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(10**6), 10**6).map(str),
    st.sampled_from(["", " ", "nan", "inf", "-inf", "1e999", "0x10", "1_0", "1,2", "abc", "\x00"]),
)


@st.composite
def csv_texts(draw) -> bytes:
    """A CSV record: metadata comments, a header, rows, each part possibly broken."""
    lines = []
    meta = {"theta_deg": "0", "fs_hz": "10", "sensor": "corrected"}
    for key in draw(st.permutations(list(meta))):
        if draw(st.integers(0, 9)):
            value = meta[key] if draw(st.integers(0, 4)) else draw(numbers_text)
            lines.append(f"# {key}: {value}")
    for _ in range(draw(st.integers(0, 2))):
        lines.append("# " + draw(st.text(max_size=20)).replace("\n", " "))
    header = list(COLUMNS)
    if not draw(st.integers(0, 5)):
        header = draw(st.lists(st.sampled_from([*COLUMNS, "x", ""]), max_size=5))
    lines.append(",".join(header))
    n = draw(st.integers(0, 40))
    fs = 10.0
    for i in range(n):
        cells = [repr(i / fs)] + [repr(draw(st.floats(-1e3, 1e3))) for _ in range(3)]
        if not draw(st.integers(0, 15)):
            k = draw(st.integers(0, 3))
            cells[k] = draw(numbers_text)
        if not draw(st.integers(0, 30)):
            cells = cells[: draw(st.integers(0, 5))]
        lines.append(",".join(cells))
        if not draw(st.integers(0, 30)):
            lines.append(draw(st.sampled_from(["", "# c", "   ", "\t"])))
    text = "\n".join(lines) + draw(st.sampled_from(["", "\n", "\r\n"]))
    data = text.encode("utf-8", "surrogatepass")
    if draw(st.booleans()) and data:
        data = _mutate(draw, data)
    return data


def _mutate(draw, data: bytes) -> bytes:
    """`data` with a few bytes flipped, cut, or inserted."""
    b = bytearray(data)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["flip", "cut", "insert", "truncate"]))
        i = draw(st.integers(0, max(len(b) - 1, 0)))
        if op == "flip" and b:
            b[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "cut" and b:
            del b[i : i + draw(st.integers(1, 16))]
        elif op == "insert":
            b[i:i] = draw(st.binary(min_size=1, max_size=8))
        elif op == "truncate":
            del b[i:]
    return bytes(b)


dtypes = st.sampled_from(["<f8", ">f8", "<f4", "<f2", "<i4", "<u8", "|b1", "<c16", "|u1", "<U3"])


@st.composite
def npz_bytes(draw) -> bytes:
    """An ``.npz`` record from numpy.savez of arrays of any dtype and shape, with metadata,
    possibly with bytes of the archive damaged."""
    n = draw(st.integers(0, 30))
    arrays = {}
    for col in COLUMNS:
        if not draw(st.integers(0, 12)):
            continue
        dt = "<f8" if draw(st.integers(0, 3)) else draw(dtypes)
        shape = (n,) if draw(st.integers(0, 8)) else draw(st.sampled_from([(), (n, 2), (n + 1,)]))
        base = np.arange(int(np.prod(shape))) / 10.0 if col == "t_s" else np.ones(shape)
        arrays[col] = np.asarray(base).reshape(shape).astype(dt)
    meta = {"theta_deg": np.float64(0.0), "fs_hz": np.float64(10.0), "sensor": np.str_("corrected")}
    for k, v in meta.items():
        if draw(st.integers(0, 8)):
            arrays[k] = (
                v
                if draw(st.integers(0, 4))
                else np.asarray(draw(st.sampled_from([np.nan, "x", 1.0, [1.0, 2.0], True])))
            )
    buf = io.BytesIO()
    if draw(st.booleans()):
        np.savez_compressed(buf, **arrays)
    else:
        np.savez(buf, **arrays)
    data = buf.getvalue()
    if draw(st.integers(0, 2)) == 0:
        data = _mutate(draw, data)
    return data


@st.composite
def toml_texts(draw) -> bytes:
    """The bundled spacecraft file with a few values replaced by others, or lines cut."""
    lines = GOES8_TEXT.splitlines()
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(lines) - 1))
        line = lines[i]
        op = draw(st.sampled_from(["value", "drop", "dup", "junk"]))
        if op == "value" and "=" in line and not line.lstrip().startswith("#"):
            key = line.split("=", 1)[0]
            value = draw(
                st.sampled_from(
                    ["-1", "0", "1e400", "nan", "inf", '"x"', "true", "[]", "[1, 2]",
                     "[[1, 2], [3]]", "{}", "[1e308, 1e308, 1e308]", "-0.0", "[nan, 1, 2]"]
                )
            )  # fmt: skip
            lines[i] = f"{key}= {value}"
        elif op == "drop":
            del lines[i]
        elif op == "dup":
            lines.insert(i, line)
        else:
            lines[i] = draw(st.text(max_size=20)).replace("\n", " ")
    data = ("\n".join(lines) + "\n").encode("utf-8", "surrogatepass")
    if not draw(st.integers(0, 4)):
        data = _mutate(draw, data)
    return data


def _nested(x=0.1):
    return {
        "alpha_IP1": [x, x, x],
        "alpha_T1": [x, x, x],
        "h_IP1": [x, x, x],
        "h_T1": [x, x, x],
        "f_T1_hz": 1.8,
    }


def _set_path(doc, path, value):
    """`doc` with the value at `path` (keys and indices of an existing value) replaced."""
    cur = doc
    for k in path[:-1]:
        cur = cur[k]
    cur[path[-1]] = value
    return doc


def _paths(doc, prefix=()):
    yield prefix
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from _paths(v, (*prefix, i))


@st.composite
def start_documents(draw) -> bytes:
    """A fit.json-like start file with one value anywhere replaced by any JSON value."""
    doc = {"schema": "identify.fit/1", "parameters": _nested()}
    if not draw(st.integers(0, 4)):
        doc = doc["parameters"]
    for _ in range(draw(st.integers(0, 2))):
        paths = [p for p in _paths(doc) if p]
        if paths:
            _set_path(doc, draw(st.sampled_from(paths)), draw(json_values))
    text = json.dumps(doc)
    if not draw(st.integers(0, 5)):
        text = draw(
            st.sampled_from(["NaN", "[", '{"parameters": Infinity}', "1" * 5000, "[" * 5000])
        )
    return text.encode()


def _identity():
    return {
        "record_sha256": "0" * 64,
        "theta_deg": 0.0,
        "free": ["h_T1.y", "f_T1_hz"],
        "method": "lm",
        "model": "frozen",
        "warm_start": True,
        "global_search": [False, 8, 0, 11, 0.15, 30],
    }


def _honest_checkpoint() -> dict:
    """A checkpoint of the main stage after two iterations, as the driver writes one."""
    from identify.fit import Checkpoint

    rng = np.random.default_rng(0)
    r = rng.normal(size=6)
    J = rng.normal(size=(6, 2))
    hist = [
        {"iteration": 0, "objective": 5.0, "data_misfit": 4.0, "accepted": False,
         "note": "start warm (linear model)", "stage": "warm", "model": "linear"},
        {"iteration": 1, "objective": 4.0, "data_misfit": 3.5, "accepted": True,
         "note": "step accepted", "mu": 1e-3, "stage": "warm", "model": "linear"},
        {"iteration": 0, "objective": 4.0, "data_misfit": 3.5, "accepted": False,
         "note": "start main (frozen model)", "stage": "main", "model": "frozen"},
        {"iteration": 1, "objective": float(0.5 * r @ r), "data_misfit": 2.0, "accepted": True,
         "note": "step accepted", "mu": 2e-3, "stage": "main", "model": "frozen"},
    ]  # fmt: skip
    ck = Checkpoint(
        identity=_identity(),
        stage="main",
        iteration=1,
        u=[0.1, -0.2],
        best_u=[0.1, -0.2],
        best_objective=float(0.5 * r @ r),
        best_parameters=_nested(),
        initial_misfit=4.0,
        history=hist,
        optimiser={
            "mu": 2e-3,
            "nu": 2.0,
            "state": {
                "r": r.tolist(),
                "J": J.tolist(),
                "cost": float(0.5 * r @ r),
                "ok": True,
                "grad_norm": float(np.max(np.abs(J.T @ r))),
            },
        },
        warm_start={
            "model": "linear",
            "parameters": _nested(),
            "data_misfit_linear_model": 3.5,
            "iterations": 1,
            "stop_reason": "relative decrease",
            "final_mu": 1e-4,
        },
    )
    return ck.to_json()


HONEST = _honest_checkpoint()


@st.composite
def checkpoint_documents(draw) -> tuple[dict | str, bool]:
    """A checkpoint with values anywhere replaced (its digest recomputed or not), or text."""
    from identify.fit._checkpoint import content_digest

    doc = json.loads(json.dumps(HONEST))
    paths = [p for p in _paths(doc) if p and p[0] not in ("schema", "identity", "sha256")]
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(paths))
        value = draw(st.one_of(json_values, st.floats(-1e30, 1e30), st.sampled_from([-1, 0, 1e9])))
        _set_path(doc, path, value)
        paths = [p for p in _paths(doc) if p and p[0] not in ("schema", "identity", "sha256")]
    resealed = draw(st.booleans())
    if resealed:
        doc["sha256"] = content_digest({k: v for k, v in doc.items() if k != "sha256"})
    return doc, resealed


# ---- the properties


def _write(data: bytes, suffix: str) -> Path:
    d = Path(tempfile.mkdtemp(prefix="fuzz-"))
    p = d / f"input{suffix}"
    p.write_bytes(data)
    return p


def _only_typed_errors(fn, *args):
    try:
        return fn(*args)
    except UserError:
        return None


def build(profile: str) -> dict:
    """The property tests, run with the Hypothesis `profile` (``readers`` or
    ``readers-e2e``), by name."""
    from identify.fit import Checkpoint
    from identify.records import read_record
    from identify.spacecraft import load_model, read_start_values

    cfg = settings.get_profile(profile)

    @settings(cfg)
    @given(csv_texts())
    def test_csv_record_reader(data):
        rec = _only_typed_errors(read_record, _write(data, ".csv"))
        if rec is not None:
            assert rec.t_s.size >= 2 and np.all(np.diff(rec.t_s) > 0)

    @settings(cfg)
    @given(npz_bytes())
    def test_npz_record_reader(data):
        rec = _only_typed_errors(read_record, _write(data, ".npz"))
        if rec is not None:
            assert rec.attitude_urad.dtype == np.float64 and rec.attitude_urad.shape[1] == 3

    @settings(cfg)
    @given(toml_texts())
    def test_spacecraft_toml_reader(data):
        p = _write(data, ".toml")
        _only_typed_errors(read_start_values, p)
        _only_typed_errors(load_model, str(p), 0.0)

    @settings(cfg)
    @given(start_documents())
    def test_start_values_reader(data):
        values = _only_typed_errors(read_start_values, _write(data, ".json"))
        if values is not None:
            assert len(values) == 13 and all(
                isinstance(v, float) and np.isfinite(v) for v in values.values()
            )
            assert values["f_T1_hz"] > 0

    @settings(cfg)
    @given(checkpoint_documents())
    def test_checkpoint_reader(case):
        doc, resealed = case
        try:
            ck = Checkpoint.from_json(doc, _identity(), source="checkpoint.json")
        except UserError as e:
            assert e.field, e  # names the field
            if not resealed:
                assert e.field == "sha256" or e.field in ("schema", "identity") or doc == HONEST
            return
        assert resealed or doc == HONEST, "an edited checkpoint was accepted without its digest"
        assert ck.stage in ("start", "warm", "main")
        assert all(np.isfinite(ck.u)) and len(ck.u) == 2

    @settings(cfg)
    @given(
        st.one_of(
            st.binary(max_size=300), checkpoint_documents().map(lambda c: json.dumps(c[0]).encode())
        )
    )
    def test_checkpoint_file_reader(data):
        d = _write(data, ".json").parent
        (d / "checkpoint.json").write_bytes(data)
        _only_typed_errors(Checkpoint.read, d, _identity())

    return {
        f.__name__: f
        for f in (
            test_csv_record_reader,
            test_npz_record_reader,
            test_spacecraft_toml_reader,
            test_start_values_reader,
            test_checkpoint_reader,
            test_checkpoint_file_reader,
        )
    }


def test_the_honest_checkpoint_is_read():
    from identify.fit import Checkpoint

    ck = Checkpoint.from_json(json.loads(json.dumps(HONEST)), _identity(), source="c.json")
    assert ck.iteration == 1 and ck.optimiser["mu"] == 2e-3


def test_a_resealed_checkpoint_whose_residual_overflows_is_refused():
    """A residual of 1e200 (finite, but its square overflows float64), digest resealed:
    refused as disagreeing with the saved cost, not a warning or a traceback."""
    import copy

    import pytest

    from identify.fit import Checkpoint
    from identify.fit._checkpoint import content_digest

    doc = copy.deepcopy(HONEST)
    state = doc["optimiser"]["state"]
    state["r"] = [1e200] * len(state["r"])
    doc["sha256"] = content_digest({k: v for k, v in doc.items() if k != "sha256"})
    with pytest.raises(UserError) as e:
        Checkpoint.from_json(doc, _identity(), source="c.json")
    assert e.value.field == "optimiser.state.cost", e.value


globals().update(build("readers"))
