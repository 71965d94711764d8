"""Reading TOML-shaped input against a schema: one reader for every file flexjax reads.

[`SchemaReader`][] checks the tables of a parsed TOML document (nested dicts and lists)
field by field and raises [`SchemaError`][] (a ``ValueError``) naming the file and the
field (``appendages[0].modes[3].h``) and saying what was expected. Every table is checked
for keys it does not know (``did you mean 'mass_kg'?``), so a misspelt key is an error
rather than silently ignored. [`load_toml`][] reads such a document from a file, with the
same errors for a missing file or invalid TOML. [`is_positive_definite`][] is the one
definiteness test used for inertias and mass matrices.
"""

from __future__ import annotations

import difflib
import math
import os
import tomllib
from collections.abc import Iterable, Mapping
from typing import Any, NoReturn

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["METADATA_KEYS", "SchemaError", "SchemaReader", "is_positive_definite", "load_toml"]

#: Free-form documentation keys accepted in every table (their values are not read).
METADATA_KEYS = frozenset({"description", "notes", "source"})

_REQUIRED: Any = ...


class SchemaError(ValueError):
    """Input that does not follow its schema.

    ``source`` is the file (or a label for a dict), ``field`` the dotted field
    (``bus.mass_kg``; ``None`` when the problem is the file as a whole) and
    ``message`` what was wrong; ``str(error)`` joins them:
    ``data/x.toml: field 'bus.mas_kg': unknown key; did you mean 'mass_kg'?``.
    """

    def __init__(self, source: str, field: str | None, message: str):
        self.source = str(source)
        self.field = field
        self.message = message
        where = f"field '{field}': " if field else ""
        super().__init__(f"{self.source}: {where}{message}")

    def __reduce__(self):
        return (type(self), (self.source, self.field, self.message))


def load_toml(
    path: str | os.PathLike, error: type[SchemaError] = SchemaError, *, what: str = "file"
) -> Any:
    """Read the TOML file `path`: nested dicts and lists, not yet checked against a schema.

    **Arguments:**

    - `path`: the file.
    - `error`: the [`SchemaError`][] (sub)class raised, naming the file and no field:
      ``no such {what}`` for a missing file, ``not valid TOML: ...`` otherwise.
    - `what`: what the file is, for that message (``"spacecraft file"``).

    **Returns:**

    The parsed document, as ``tomllib.load`` returns it.
    """
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise error(str(path), None, f"no such {what}") from None
    except tomllib.TOMLDecodeError as e:
        raise error(str(path), None, f"not valid TOML: {e}") from None
    except UnicodeDecodeError as e:
        raise error(str(path), None, f"not valid TOML: not UTF-8 text ({e})") from None
    except RecursionError:
        raise error(str(path), None, "not valid TOML: nested too deeply") from None
    except OSError as e:
        raise error(str(path), None, f"cannot read the {what} ({e.strerror or e})") from None


def is_positive_definite(M, rtol: float = 1e-9):
    """True where the symmetric matrix `M` is positive definite, relative to its size.

    The test is ``eigvalsh(M).min() > rtol * trace(M)`` (`M` symmetrised first), so a
    matrix that is singular to rounding counts as not positive definite. `M` has shape
    (..., n, n); the result has shape (...). JAX-traceable (`jit`, `vmap`; a boolean, so
    no gradient). NumPy arrays and nested lists are evaluated in NumPy (float64, whatever
    the JAX precision); anything else in JAX.
    """
    if isinstance(M, np.ndarray | list | tuple):
        a = np.asarray(M, dtype=float)
        a = 0.5 * (a + np.swapaxes(a, -1, -2))
        return np.linalg.eigvalsh(a)[..., 0] > rtol * np.trace(a, axis1=-2, axis2=-1)
    return _is_positive_definite_jax(jnp.asarray(M), rtol)


@jax.jit
def _is_positive_definite_jax(a, rtol):
    # One program, not a compilation per operation when called eagerly.
    a = 0.5 * (a + jnp.swapaxes(a, -1, -2))
    return jnp.linalg.eigvalsh(a)[..., 0] > rtol * jnp.trace(a, axis1=-2, axis2=-1)


def _numeric_leaves(v) -> bool:
    """Whether `v` is a (nested) list of ints and floats (no bools, no strings)."""
    if isinstance(v, np.ndarray | jax.Array):
        return np.issubdtype(np.asarray(v).dtype, np.number)
    if isinstance(v, list | tuple):
        return all(_numeric_leaves(x) for x in v)
    return isinstance(v, int | float) and not isinstance(v, bool)


def _quoted(options: Iterable[str]) -> str:
    opts = [repr(o) for o in options]
    return opts[0] if len(opts) == 1 else ", ".join(opts[:-1]) + " or " + opts[-1]


class SchemaReader:
    """Field-by-field checks of a parsed TOML document, raising `error` (a [`SchemaError`][]).

    `where` arguments are field prefixes such as ``""``, ``"bus."`` or
    ``"appendages[0].modes[3]."``; the field reported is ``where + key``. A `default`
    of ``...`` (the default) makes the key required.
    """

    def __init__(self, source: str, error: type[SchemaError] = SchemaError):
        self.source = str(source)
        self.error = error

    # -- errors -------------------------------------------------------------------------

    def fail(self, field: str | None, msg: str) -> NoReturn:
        raise self.error(self.source, field, msg)

    @staticmethod
    def suggest(name, valid: Iterable[str]) -> str:
        """``"; did you mean 'x'?"`` with the closest of `valid`, else the valid names."""
        valid = sorted({str(v) for v in valid})
        close = difflib.get_close_matches(str(name), valid, n=1)
        if close:
            return f"; did you mean {close[0]!r}?"
        if not valid:
            return "; none is expected here"
        return f"; expected one of {', '.join(map(repr, valid))}"

    def unknown(
        self, field: str, name, valid: Iterable[str], what: str = "unknown key"
    ) -> NoReturn:
        """Refuse `name` at `field` (``unknown key; did you mean 'mass_kg'?``)."""
        self.fail(field, what + self.suggest(name, valid))

    # -- tables -------------------------------------------------------------------------

    def keys(
        self,
        table: Mapping,
        where: str,
        allowed: Iterable[str],
        *,
        refused: Mapping[str, str] | None = None,
    ) -> None:
        """Refuse every key of `table` not in `allowed` (nor a metadata key).

        `refused`: keys that are refused with their own message (e.g. a value the
        program computes itself).
        """
        allowed = set(allowed)
        refused = refused or {}
        for k in table:
            if k in refused:
                self.fail(f"{where}{k}", refused[k])
            if k not in allowed and k not in METADATA_KEYS:
                self.unknown(f"{where}{k}", k, allowed)

    def table(
        self, parent, key, where, allowed=None, *, default: Any = _REQUIRED, refused=None
    ) -> Mapping:
        """The table ``parent[key]``, its keys checked against `allowed` (if given).

        `allowed` (key names; None: not checked) and `refused` (key name -> message) are
        as in [`SchemaReader.keys`][].
        """
        t = self.get(parent, key, where, default)
        if not isinstance(t, Mapping):
            self.fail(f"{where}{key}", f"expected a table [{where}{key}]")
        if allowed is not None:
            self.keys(t, f"{where}{key}.", allowed, refused=refused)
        return t

    def tables(
        self, parent, key, where, allowed=None, *, default: Any = _REQUIRED, nonempty=False
    ) -> list[Mapping]:
        """The array of tables ``parent[key]`` (``[[key]]``), each one's keys checked.

        `allowed` (key names; None: not checked) as in [`SchemaReader.keys`][];
        `nonempty=True` refuses an empty array.
        """
        v = self.get(parent, key, where, default)
        field = f"{where}{key}"
        if not isinstance(v, list | tuple) or not all(isinstance(x, Mapping) for x in v):
            self.fail(field, f"expected an array of tables [[{field}]]")
        if nonempty and not v:
            self.fail(field, f"expected at least one [[{field}]] table")
        if allowed is not None:
            allowed = set(allowed)
            for i, t in enumerate(v):
                self.keys(t, f"{field}[{i}].", allowed)
        return list(v)

    # -- values -------------------------------------------------------------------------

    def get(self, table: Mapping, key: str, where: str, default: Any = _REQUIRED):
        if key not in table:
            if default is _REQUIRED:
                self.fail(f"{where}{key}", "missing (required)")
            return default
        return table[key]

    def number(
        self,
        table,
        key,
        where,
        *,
        positive=False,
        nonneg=False,
        below: float | None = None,
        at_least: float | None = None,
        at_most: float | None = None,
        default: Any = _REQUIRED,
    ) -> float:
        """A finite number; with `positive`/`nonneg` > 0 / >= 0; below `below`, and in
        ``[at_least, at_most]`` where they are given."""
        v = self.get(table, key, where, default)
        field = f"{where}{key}"
        if isinstance(v, bool) or not isinstance(v, int | float):
            self.fail(field, f"expected a number, got {v!r}")
        v = float(v)
        if not math.isfinite(v):
            self.fail(field, f"expected a finite number, got {v!r}")
        if positive and v <= 0:
            self.fail(field, f"expected a positive number, got {v!r}")
        if nonneg and v < 0:
            self.fail(field, f"expected a non-negative number, got {v!r}")
        if below is not None and not v < below:
            self.fail(field, f"expected a number below {below:g}, got {v!r}")
        if at_least is not None and not v >= at_least:
            self.fail(field, f"expected a number of at least {at_least:g}, got {v!r}")
        if at_most is not None and not v <= at_most:
            self.fail(field, f"expected a number of at most {at_most:g}, got {v!r}")
        return v

    def integer(self, table, key, where, *, lo: int | None = None, default: Any = _REQUIRED):
        v = self.get(table, key, where, default)
        if isinstance(v, bool) or not isinstance(v, int) or (lo is not None and v < lo):
            bound = "" if lo is None else f" >= {lo}"
            self.fail(f"{where}{key}", f"expected an integer{bound}, got {v!r}")
        return v

    def string(self, table, key, where, *, default: Any = _REQUIRED) -> str:
        v = self.get(table, key, where, default)
        if not isinstance(v, str) or not v:
            self.fail(f"{where}{key}", f"expected a non-empty string, got {v!r}")
        return v

    def choice(self, table, key, where, options: Iterable[str], *, default: Any = _REQUIRED):
        options = tuple(options)
        v = self.get(table, key, where, default)
        if v not in options:
            self.fail(f"{where}{key}", f"expected {_quoted(options)}, got {v!r}")
        return v

    def array(self, table, key, where, shape: tuple[int, ...], *, default: Any = _REQUIRED):
        v = self.get(table, key, where, default)
        field = f"{where}{key}"
        if not _numeric_leaves(v):
            self.fail(field, f"expected numbers of shape {shape}, got {v!r}")
        try:
            a = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            self.fail(field, f"expected numbers of shape {shape}, got {v!r}")
        if a.shape != shape:
            self.fail(field, f"expected shape {shape}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            self.fail(field, "expected finite numbers")
        return a

    def inertia(self, table, key, where, *, what: str = "inertia") -> np.ndarray:
        """A symmetric positive definite 3x3 matrix ([`is_positive_definite`][]), symmetrised."""
        a = self.array(table, key, where, (3, 3))
        field = f"{where}{key}"
        if not np.allclose(a, a.T, rtol=0, atol=1e-9 * max(1.0, np.abs(a).max())):
            self.fail(field, "expected a symmetric 3x3 matrix")
        a = 0.5 * (a + a.T)
        if not is_positive_definite(a):
            ev = np.linalg.eigvalsh(a)
            self.fail(field, f"expected a positive definite {what}, eigenvalues {ev.tolist()}")
        # A body's principal moments obey the triangle inequality (I1 <= I2 + I3: the mass
        # distribution's second moments are non-negative), to the rounding of data given
        # to 6-7 digits (a thin plate lies on the bound).
        ev = np.linalg.eigvalsh(a)
        if ev[2] > (ev[0] + ev[1]) + 1e-6 * ev[2]:
            self.fail(
                field,
                f"principal moments {ev.tolist()} break the triangle inequality "
                f"({ev[2]:g} > {ev[0]:g} + {ev[1]:g}): no body has this {what}",
            )
        return a
