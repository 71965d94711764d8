"""The identified parameters: a declared set of appendage modes and their scaling.

A :class:`ParameterSet` lists ``(appendage, mode, kind)`` entries, ``kind`` one of
``alpha`` (the mode's modal linear-momentum coefficients, 3 components), ``h`` (its modal
angular-momentum coefficients, 3) and ``frequency`` (its component frequency). The set of
a spacecraft comes from its file's ``[identify]`` table::

    [identify]
    appendage = "array_north"
    modes = ["T1", "OP1"]        # alpha and h of these modes
    frequencies = ["T1"]         # and the frequencies of these

(or ``[[identify]]`` tables, one per appendage); a spacecraft without one is GOES-8's
array, whose default set is the 13 parameters of Tadikonda's Table 5: ``alpha_IP1`` (3),
``alpha_T1`` (3), ``h_IP1`` (3), ``h_T1`` (3) and ``f_T1_hz``.

Scalar names are ``group.axis`` (``h_T1.x``) for a coefficient and ``f_<mode>_hz`` for a
frequency; a mode whose name another appendage of the spacecraft also has is prefixed by
its appendage (``array_north.h_T1.y``, ``array_north.f_T1_hz``). Per appendage the order
is the ``alpha`` groups, the ``h`` groups (modes in declared order), then the frequencies.

The optimiser works on a dimensionless vector ``u`` of the free parameters:

    coefficient = start + scale * u          scale = max(|start|, 0.1 * max|start group|)
    frequency   = start * exp(F_SCALE * u)   (positive by construction)

so ``u = 1`` is a change as large as the finite-element value itself (or a tenth of the
mode's largest coefficient, for near-zero entries), and one optimiser setting serves all.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping, Sequence

import equinox as eqx
import jax.numpy as jnp
import numpy as np

import flexjax as fj

from ._errors import UserError

AXES = ("x", "y", "z")
KINDS = ("alpha", "h", "frequency")
F_SCALE = 0.05
"""Relative size of one unit of ``u`` for a frequency (5 %)."""


@dataclasses.dataclass(frozen=True)
class ParameterSet:
    """The identified parameters of a spacecraft (module docstring).

    **Attributes:**

    - `entries`: ``(appendage, mode, kind, group)`` per group: ``kind`` one of
      :data:`KINDS`, ``group`` its name (``alpha_T1``, ``f_T1_hz``,
      ``array_north.h_OP1``). A coefficient group holds three scalars
      (``group.x``, ...), a frequency group one (``group`` itself).
    """

    entries: tuple[tuple[str, str, str, str], ...]

    def __post_init__(self):
        for e in self.entries:
            if len(e) != 4 or e[2] not in KINDS:
                raise ValueError(f"ParameterSet: bad entry {e!r}")
        groups = [e[3] for e in self.entries]
        if len(set(groups)) != len(groups):
            raise ValueError(f"ParameterSet: group names must be unique, got {groups}")

    # -- construction ------------------------------------------------------------------

    @classmethod
    def declare(
        cls,
        sc: fj.Spacecraft,
        tables: Sequence[tuple[str, Sequence[str], Sequence[str]]],
    ) -> ParameterSet:
        """The set of ``(appendage, modes, frequencies)`` tables for `sc` (the form of
        ``Spacecraft.identify``), named as in the module docstring.

        **Raises:** [`identify.UserError`][] for an appendage or mode `sc` lacks (a mode
        the model does not retain, e.g. beyond ``default_modes``)."""
        if not tables:
            raise UserError("the parameter set declares no modes", field="identify")
        entries = []
        for app_name, modes, freqs in tables:
            try:
                app = sc.appendage(app_name)
            except KeyError:
                names = [a.name for a in sc.appendages]
                raise UserError(
                    f"[identify]: the spacecraft has no appendage {app_name!r} (appendages "
                    f"{names})",
                    field="identify.appendage",
                ) from None
            for m in (*modes, *freqs):
                _mode_index(app, m)
            others = {m for a in sc.appendages if a.name != app_name for m in a.mode_names}

            def group(stem, mode, others=others, app_name=app_name):
                return f"{app_name}.{stem}" if mode in others else stem

            for kind in ("alpha", "h"):
                entries += [(app_name, m, kind, group(f"{kind}_{m}", m)) for m in modes]
            entries += [(app_name, m, "frequency", group(f"f_{m}_hz", m)) for m in freqs]
        return cls(tuple(entries))

    # -- names -------------------------------------------------------------------------

    @functools.cached_property
    def groups(self) -> tuple[str, ...]:
        """Group names, in order (``alpha_IP1``, ..., ``f_T1_hz``)."""
        return tuple(e[3] for e in self.entries)

    @functools.cached_property
    def coefficient_groups(self) -> tuple[str, ...]:
        """The three-component groups (``alpha_...``, ``h_...``)."""
        return tuple(e[3] for e in self.entries if e[2] != "frequency")

    @functools.cached_property
    def frequencies(self) -> tuple[str, ...]:
        """The frequency parameters' names [Hz] (``f_T1_hz``)."""
        return tuple(e[3] for e in self.entries if e[2] == "frequency")

    @functools.cached_property
    def names(self) -> tuple[str, ...]:
        """Every scalar name, in canonical order."""
        out = []
        for _, _, kind, g in self.entries:
            out += [g] if kind == "frequency" else [f"{g}.{a}" for a in AXES]
        return tuple(out)

    @functools.cached_property
    def slots(self) -> tuple[tuple[str, str, str, int | None], ...]:
        """Per scalar of :attr:`names`: ``(appendage, mode, kind, axis index or None)``."""
        out = []
        for app, mode, kind, _ in self.entries:
            if kind == "frequency":
                out.append((app, mode, kind, None))
            else:
                out += [(app, mode, kind, i) for i in range(3)]
        return tuple(out)

    @property
    def size(self) -> int:
        return len(self.names)

    def is_frequency(self, names: Sequence[str] | None = None) -> np.ndarray:
        """(len(names),) bool: which of `names` (default :attr:`names`) are frequencies."""
        f = set(self.frequencies)
        return np.array([n in f for n in (self.names if names is None else names)], dtype=bool)

    def unit(self, name: str) -> str:
        """The unit of a scalar: ``sqrt(kg)``, ``sqrt(kg) m`` or ``Hz``."""
        kind = self.slots[self.names.index(name)][2]
        return {"alpha": "sqrt(kg)", "h": "sqrt(kg) m", "frequency": "Hz"}[kind]

    def group_of(self, name: str) -> str:
        """The group a scalar belongs to (``h_T1.x`` -> ``h_T1``)."""
        return name if name in self.frequencies else name.rsplit(".", 1)[0]

    def expand_names(
        self, spec: str | Sequence[str] | None, field: str = "free"
    ) -> tuple[str, ...]:
        """``"h_T1,f_T1_hz"`` -> the scalar names, in canonical order. ``None``/"all": all.

        **Raises:** [`identify.UserError`][] for an unknown name or an empty list (`field`
        names the setting in the message)."""
        if spec is None or spec == "all":
            return self.names
        items = [
            s.strip() for s in (spec.split(",") if isinstance(spec, str) else spec) if s.strip()
        ]
        out = set()
        for it in items:
            if it in self.coefficient_groups:
                out.update(f"{it}.{a}" for a in AXES)
            elif it in self.names:
                out.add(it)
            else:
                example = self.coefficient_groups[-1] + ".x" if self.coefficient_groups else ""
                raise UserError(
                    f"`{field}`: unknown parameter {it!r}; expected one of "
                    f"{', '.join(self.groups)}"
                    + (f", or a component such as {example}" if example else ""),
                    field=field,
                )
        if not out:
            raise UserError(
                f"`{field}` {spec!r}: expected at least one parameter, e.g. "
                f"{','.join(self.groups[-2:])} or all",
                field=field,
            )
        return tuple(n for n in self.names if n in out)

    # -- values ------------------------------------------------------------------------

    def read_values(self, sc: fj.Spacecraft) -> dict[str, float]:
        """The values of the set's parameters in `sc` [their units]."""
        out = {}
        for n, (app, mode, kind, i) in zip(self.names, self.slots):
            a = sc.appendage(app)
            j = _mode_index(a, mode)
            if kind == "frequency":
                out[n] = float(a.frequency_hz[j])
            else:
                out[n] = float(np.asarray(a.alpha if kind == "alpha" else a.h)[i, j])
        return out

    def with_values(self, sc: fj.Spacecraft, x) -> fj.Spacecraft:
        """``sc`` with the values ``x`` (:attr:`names` order) substituted (differentiable)."""
        x = jnp.asarray(x)
        by_app: dict[str, list] = {}
        for k, (app, mode, kind, i) in enumerate(self.slots):
            by_app.setdefault(app, []).append((k, mode, kind, i))
        for app, items in by_app.items():
            ks = [k for k, a in enumerate(sc.appendages) if a.name == app]
            if not ks:
                raise UserError(f"the spacecraft has no appendage named {app!r}")
            a = sc.appendages[ks[0]]
            alpha, h, f = a.alpha, a.h, a.frequency_hz
            for k, mode, kind, i in items:
                j = _mode_index(a, mode)
                if kind == "alpha":
                    alpha = alpha.at[i, j].set(x[k])
                elif kind == "h":
                    h = h.at[i, j].set(x[k])
                else:
                    f = f.at[j].set(x[k])
            a = eqx.tree_at(lambda m: (m.alpha, m.h, m.frequency_hz), a, (alpha, h, f))
            sc = eqx.tree_at(lambda s, k=ks[0]: s.appendages[k], sc, a)
        return sc

    def group_slices(self):
        """``(group, kind, slice)`` per group into the :attr:`names` vector."""
        out, k = [], 0
        for _, _, kind, g in self.entries:
            n = 1 if kind == "frequency" else 3
            out.append((g, kind, slice(k, k + n)))
            k += n
        return out

    def prior_scale(self, values: Mapping[str, float]) -> np.ndarray:
        """(size,) the unit of the prior's standard deviation for each parameter, in
        :attr:`names` order: for a coefficient, the larger of its own magnitude and the
        norm of its vector (the mode's ``alpha`` or ``h``) [its unit]; for a frequency,
        ``F_SCALE`` [-, relative].

        Why the vector norm: an error in a finite-element mode shape turns the mode's
        momentum vectors as well as stretching them, so a component that is small in the
        model can be off by a fraction of the whole vector. Tadikonda's flight values (his
        Table 5 against Table 2) are such changes: ``alpha_T1.z`` at 45 deg and
        ``alpha_T1.x`` at 90 deg move by 3.5 and 2.7 times the norm of ``alpha_T1`` (5.4
        and 5.7 times their own values), ``h_T1.x`` and ``h_T1.z`` by 0.3 times the norm
        of ``h_T1`` (5 and 13 times their own values); ``docs/fit.md``."""
        x = np.array([float(values[n]) for n in self.names])
        out = np.empty(self.size)
        for _, kind, s in self.group_slices():
            if kind == "frequency":
                out[s] = F_SCALE
            else:
                blk = x[s]
                out[s] = np.maximum(np.abs(blk), np.linalg.norm(blk))
        return out

    def start_scale(self, x0) -> np.ndarray:
        """(size,) the scales of ``u`` at the start values ``x0`` (module docstring)."""
        x0 = np.asarray(x0, dtype=float)
        out = np.empty(self.size)
        for _, kind, s in self.group_slices():
            if kind == "frequency":
                out[s] = F_SCALE
            else:
                blk = x0[s]
                out[s] = np.maximum(np.abs(blk), 0.1 * np.abs(blk).max())
        return out

    def values_to_nested(self, values: Mapping[str, float | None]) -> dict:
        """``{"alpha_IP1": [x, y, z], ..., "f_T1_hz": f}`` (the fit.json layout); ``None``
        values (e.g. the standard error of a fixed parameter) stay ``None``."""

        def num(x):
            return None if x is None else float(x)

        out: dict = {}
        for _, kind, g in ((e[0], e[2], e[3]) for e in self.entries):
            if kind == "frequency":
                out[g] = num(values[g])
            else:
                out[g] = [num(values[f"{g}.{a}"]) for a in AXES]
        return out

    def nested_to_values(self, d: Mapping, where: str = "parameters") -> dict[str, float]:
        """The inverse of :meth:`values_to_nested` (every value a number).

        **Raises:** [`identify.UserError`][] naming the field."""
        out = {}
        for g in self.coefficient_groups:
            v = d.get(g)
            if not (isinstance(v, Sequence) and len(v) == 3):
                raise UserError(f"{where}: field {g!r}: expected a list [x, y, z]")
            for a, x in zip(AXES, v):
                out[f"{g}.{a}"] = float(x)
        for g in self.frequencies:
            f = d.get(g)
            if not isinstance(f, int | float) or isinstance(f, bool) or not f > 0:
                raise UserError(f"{where}: field {g!r}: expected a positive number [Hz]")
            out[g] = float(f)
        return {n: out[n] for n in self.names}

    def mode_groups(self) -> dict[str, tuple[str, str]]:
        """Per mode whose ``alpha`` and ``h`` are both in the set, its label (the group
        name without ``alpha_``: ``T1``, ``array_north.T1``) -> its two group names."""
        out = {}
        by = {(e[0], e[1], e[2]): e[3] for e in self.entries}
        for app, mode, kind, g in self.entries:
            if kind == "alpha" and (app, mode, "h") in by:
                out[g.replace("alpha_", "", 1)] = (g, by[(app, mode, "h")])
        return out


@dataclasses.dataclass(frozen=True, eq=False)
class ParameterValues(Mapping[str, float | None]):
    """Numbers keyed by parameter name, in the parameter set's order: the values, the
    standard errors or the prior shares of a fit (a parameter without one maps to
    ``None``). An immutable, typed mapping: ``values["h_T1.x"]``, ``values.items()``,
    ``dict(values)``; :meth:`to_json` is the flat JSON object and
    :meth:`ParameterSet.values_to_nested` the nested one of ``fit.json``."""

    names: tuple[str, ...]
    numbers: tuple[float | None, ...]

    def __post_init__(self):
        if len(self.names) != len(self.numbers):
            raise ValueError(
                f"ParameterValues: {len(self.names)} names, {len(self.numbers)} numbers"
            )

    @classmethod
    def of(cls, mapping: Mapping[str, object] | None) -> ParameterValues:
        """From any mapping of name to number or ``None`` (its order kept); ``None`` or an
        empty mapping gives the empty set."""
        items = list((mapping or {}).items())
        return cls(
            tuple(str(k) for k, _ in items),
            tuple(None if v is None else float(v) for _, v in items),
        )

    @classmethod
    def filled(cls, names: Sequence[str], value: float | None = None) -> ParameterValues:
        """Every name of `names` mapped to `value`."""
        return cls(tuple(names), (value,) * len(names))

    def __getitem__(self, name: str) -> float | None:
        try:
            return self.numbers[self.names.index(name)]
        except ValueError:
            raise KeyError(name) from None

    def __iter__(self):
        return iter(self.names)

    def __len__(self) -> int:
        return len(self.names)

    def replace(self, **changes: float | None) -> ParameterValues:
        """A copy with some values changed (by name; a new name is appended)."""
        d = dict(zip(self.names, self.numbers))
        d.update(changes)
        return ParameterValues.of(d)

    def to_json(self) -> dict[str, float | None]:
        return dict(zip(self.names, self.numbers))


def _default_set() -> ParameterSet:
    return ParameterSet(
        (
            ("array", "IP1", "alpha", "alpha_IP1"),
            ("array", "T1", "alpha", "alpha_T1"),
            ("array", "IP1", "h", "h_IP1"),
            ("array", "T1", "h", "h_T1"),
            ("array", "T1", "frequency", "f_T1_hz"),
        )
    )


GOES8 = _default_set()
"""GOES-8's 13 parameters (Tadikonda Table 5): the set of a spacecraft file without an
``[identify]`` table."""
NAMES = GOES8.names
"""GOES-8's 13 scalar names (``alpha_IP1.x``, ..., ``h_T1.z``, ``f_T1_hz``)."""
GROUPS = GOES8.coefficient_groups
"""GOES-8's coefficient groups (``alpha_IP1``, ``alpha_T1``, ``h_IP1``, ``h_T1``)."""
MODES = ("IP1", "T1")
"""The GOES-8 array modes whose coefficients are identified."""
APPENDAGE = "array"


def parameter_set_of(sc: fj.Spacecraft) -> ParameterSet:
    """The set of `sc`: its ``[identify]`` tables (``Spacecraft.identify``), else
    :data:`GOES8`'s.

    **Raises:** [`identify.UserError`][] for a spacecraft with neither (no ``array``
    appendage with modes IP1 and T1), naming the table to add."""
    tables = getattr(sc, "identify", ())
    if tables:
        return ParameterSet.declare(sc, tables)
    try:
        a = sc.appendage(APPENDAGE)
    except KeyError:
        a = None
    if a is None or not all(m in a.mode_names for m in MODES):
        names = {b.name: list(b.mode_names) for b in sc.appendages}
        raise UserError(
            f"spacecraft {sc.name!r}: which modes to identify? Add an [identify] table to its "
            f'file, e.g. [identify] appendage = "..." modes = ["..."] frequencies = ["..."] '
            f"(appendages and modes: {names})",
            field="identify",
        )
    return GOES8


def _mode_index(app: fj.Appendage, mode: str) -> int:
    try:
        return app.mode_names.index(mode)
    except ValueError:
        raise UserError(
            f"the {app.name!r} model has no mode {mode!r} (modes {app.mode_names})"
        ) from None


def expand_names(
    spec: str | Sequence[str] | None, field: str = "free", pset: ParameterSet | None = None
) -> tuple[str, ...]:
    """:meth:`ParameterSet.expand_names` of `pset` (default :data:`GOES8`)."""
    return (pset or GOES8).expand_names(spec, field)


def read_values(sc: fj.Spacecraft, pset: ParameterSet | None = None) -> dict[str, float]:
    """The values of the parameters of `pset` (default: :func:`parameter_set_of` `sc`)."""
    return (pset or parameter_set_of(sc)).read_values(sc)


def with_values(sc: fj.Spacecraft, x, pset: ParameterSet | None = None) -> fj.Spacecraft:
    """``sc`` with the values ``x`` of `pset` (default: :func:`parameter_set_of` `sc`)
    substituted, in its :attr:`ParameterSet.names` order (differentiable)."""
    return (pset or parameter_set_of(sc)).with_values(sc, x)


def values_to_nested(values: Mapping[str, float | None], pset: ParameterSet | None = None) -> dict:
    """:meth:`ParameterSet.values_to_nested` of `pset` (default: the set whose names
    `values` holds, :func:`set_of_names`)."""
    return (pset or set_of_names(values)).values_to_nested(values)


def nested_to_values(
    d: Mapping, where: str = "parameters", pset: ParameterSet | None = None
) -> dict[str, float]:
    """:meth:`ParameterSet.nested_to_values` of `pset` (default :data:`GOES8`)."""
    return (pset or GOES8).nested_to_values(d, where)


def prior_scale(values: Mapping[str, float], pset: ParameterSet | None = None) -> np.ndarray:
    """:meth:`ParameterSet.prior_scale` of `pset` (default :func:`set_of_names`)."""
    return (pset or set_of_names(values)).prior_scale(values)


_KNOWN: dict[tuple[str, ...], ParameterSet] = {GOES8.names: GOES8}


def set_of_names(values: Mapping[str, object]) -> ParameterSet:
    """The set whose scalar names are the keys of `values` (a set a
    :class:`ParameterSpace` was built with, or :data:`GOES8`).

    **Raises:** ``KeyError`` when no such set is known."""
    key = tuple(values)
    if key in _KNOWN:
        return _KNOWN[key]
    for s in _KNOWN.values():
        if set(key) == set(s.names):
            return s
    raise KeyError(f"no parameter set with the names {key}")


class ParameterSpace(eqx.Module):
    """Maps the free-parameter vector ``u`` to spacecraft models (module docstring)."""

    base: fj.Spacecraft
    """The model whose other values stay fixed (and the start of the fit)."""
    start: jnp.ndarray
    """(pset.size,) start values, in ``pset.names`` order."""
    scale: jnp.ndarray
    """(pset.size,) scales (coefficients: absolute units; frequencies: relative, F_SCALE)."""
    free: tuple[str, ...] = eqx.field(static=True)
    free_index: tuple[int, ...] = eqx.field(static=True)
    pset: ParameterSet = eqx.field(static=True, default=GOES8)
    """The identified parameters (their names, order and kinds)."""

    @property
    def names(self) -> tuple[str, ...]:
        """Every parameter's name (free or held), in order."""
        return self.pset.names

    @property
    def n_free(self) -> int:
        return len(self.free)

    def values(self, u) -> jnp.ndarray:
        """All values of the set for the free vector ``u``."""
        x = self.start
        idx = jnp.asarray(self.free_index, dtype=int)
        s = self.scale[idx]
        is_f = jnp.asarray(self.pset.is_frequency(self.free))
        new = jnp.where(is_f, self.start[idx] * jnp.exp(F_SCALE * u), self.start[idx] + s * u)
        return x.at[idx].set(new)

    def u_of(self, values: Mapping[str, float]) -> jnp.ndarray:
        """The free vector that gives ``values`` (the inverse of :meth:`values`)."""
        return jnp.asarray(self.u_of_free(np.array([float(values[n]) for n in self.free])))

    def u_of_free(self, x) -> np.ndarray:
        """(..., n_free) free values [their units] -> (..., n_free) ``u`` (NumPy)."""
        x = np.asarray(x, dtype=float)
        x0, s, is_f = self._free_arrays()
        bad = is_f & ~(x > 0)
        if np.any(bad):
            name = self.free[int(np.flatnonzero(np.any(bad.reshape(-1, is_f.size), axis=0))[0])]
            raise UserError(f"{name}: expected a positive frequency [Hz]", field=name)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(is_f, np.log(np.where(is_f, x, 1.0) / x0) / F_SCALE, (x - x0) / s)

    def free_of_u(self, u) -> np.ndarray:
        """(..., n_free) ``u`` -> (..., n_free) free values [their units] (NumPy; the
        inverse of :meth:`u_of_free`, :meth:`free_values` for a batch)."""
        u = np.asarray(u, dtype=float)
        x0, s, is_f = self._free_arrays()
        return np.where(is_f, x0 * np.exp(F_SCALE * u), x0 + s * u)

    def dx_du(self, x) -> np.ndarray:
        """(..., n_free) derivative of each free value [its unit] with respect to its ``u``,
        at the free values ``x``."""
        x = np.asarray(x, dtype=float)
        _, s, is_f = self._free_arrays()
        return np.where(is_f, F_SCALE * x, s)

    def _free_arrays(self):
        idx = list(self.free_index)
        x0 = np.asarray(self.start)[idx]
        s = np.asarray(self.scale)[idx]
        is_f = self.pset.is_frequency(self.free)
        return x0, s, is_f

    def sign_modes(self) -> dict[str, np.ndarray]:
        """Per mode of the set whose six coefficients (its ``alpha`` and ``h`` columns)
        are all free, its label (:meth:`ParameterSet.mode_groups`: ``IP1``, ``T1``) ->
        their positions in the free vector.

        A mode shape is defined up to its sign: negating the mode's ``alpha`` and ``h``
        together negates its modal coordinate and leaves every attitude record unchanged
        (the equations of motion, Eq. 13, hold each coefficient once per modal
        coordinate; ``docs/fit.md``). Where only some of the six are free, negating them
        is no symmetry."""
        out = {}
        for label, (ga, gh) in self.pset.mode_groups().items():
            names = [f"{g}.{a}" for g in (ga, gh) for a in AXES]
            if all(n in self.free for n in names):
                out[label] = np.array([self.free.index(n) for n in names])
        return out

    def negate_mode(self, u, mode: str) -> np.ndarray:
        """(..., n_free) ``u`` with the coefficients of ``mode`` negated (NumPy; ``mode``
        one of :meth:`sign_modes`): the same record, the other sign of the mode shape."""
        u = np.array(u, dtype=float)
        j = self.sign_modes()[mode]
        x0, s, _ = self._free_arrays()
        u[..., j] = -u[..., j] - 2.0 * x0[j] / s[j]
        return u

    def free_values(self, u) -> np.ndarray:
        """(n_free,) values of the free parameters at ``u`` [their units]."""
        return np.asarray(self.values(u))[list(self.free_index)]

    def spacecraft(self, u) -> fj.Spacecraft:
        return self.pset.with_values(self.base, self.values(u))

    def as_dict(self, u) -> dict[str, float]:
        v = np.asarray(self.values(u))
        return {n: float(x) for n, x in zip(self.pset.names, v)}

    def named(self, u) -> ParameterValues:
        """The values at ``u`` of every parameter of the set (:meth:`as_dict`, typed)."""
        return ParameterValues(self.pset.names, tuple(float(x) for x in np.asarray(self.values(u))))


def parameter_space(
    base: fj.Spacecraft,
    free: Sequence[str] | None = None,
    start: Mapping[str, float] | None = None,
    pset: ParameterSet | None = None,
) -> ParameterSpace:
    """The space of the ``free`` parameters (default: all of the set) around ``start``
    (default: ``base``'s values); the set `pset` defaults to :func:`parameter_set_of`
    ``base``.

    **Raises:** [`identify.UserError`][] for a name the set lacks or a frequency that is
    not positive."""
    pset = pset or parameter_set_of(base)
    _KNOWN.setdefault(pset.names, pset)
    names = pset.names
    v0 = pset.read_values(base)
    if start is not None:
        unknown = [k for k in start if k not in names]
        if unknown:
            raise UserError(
                f"start values for parameters the set lacks: {unknown}; expected names from "
                f"{names}",
                field="start",
            )
        v0.update({k: float(v) for k, v in start.items()})
    x0 = np.array([v0[n] for n in names])
    for n in pset.frequencies:
        if not v0[n] > 0:
            raise UserError(f"{n} must be positive, got {v0[n]}", field=n)
    free = names if free is None else free
    unknown = [n for n in free if n not in names]
    if unknown:
        raise UserError(f"unknown parameters {unknown}; expected names from {names}")
    free = tuple(dict.fromkeys(free))  # the caller's order, without repeats
    return ParameterSpace(
        base=pset.with_values(base, x0),
        start=jnp.asarray(x0),
        scale=jnp.asarray(pset.start_scale(x0)),
        free=free,
        free_index=tuple(names.index(n) for n in free),
        pset=pset,
    )
