"""Loss landscapes: the data misfit and its gradient over a 1-D or 2-D parameter grid.

The grid is evaluated in one compiled ``jax.lax.map`` per chunk (a batched ``vmap`` over
spacecraft parameters is far slower per point on the CPU: the batched matrix exponentials
and small solves vectorise badly), through the exact linear fast path by default
(``benchmarks/linear.py`` times a landscape) or the nonlinear simulation.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._errors import UserError
from ._progress import ProgressMeter, silent
from ._signals import call_interruptibly
from .objective import Objective, value_and_grad


def parse_values(text: str, field: str = "values") -> np.ndarray:
    """``"A:B:N"`` -> N >= 2 values from A to B inclusive (A != B); ``"v1,v2,..."`` -> those
    values (distinct). Every value finite.

    **Raises:** [`identify.UserError`][] naming the setting `field` and what was expected.
    """
    msg = (
        f"`{field}` {text!r}: expected A:B:N (N >= 2 points from A to B, A != B, all finite) or "
        "a comma list of distinct finite numbers"
    )
    try:
        if ":" in text:
            a, b, n = text.split(":")
            a, b, n = float(a), float(b), int(n)
            if n < 2 or a == b:
                raise ValueError
            vals = np.linspace(a, b, n)
        else:
            items = text.split(",")
            if any(not x.strip() for x in items):
                raise ValueError
            vals = np.array([float(x) for x in items])
            if vals.size == 0 or np.unique(vals).size != vals.size:
                raise ValueError
        if not np.all(np.isfinite(vals)):
            raise ValueError
        return vals
    except ValueError:
        raise UserError(msg, field=field) from None


def grid_size(text: str) -> int:
    """How many values :func:`parse_values` makes of ``text``, without making them, so that
    the memory guard refuses ``1:2:1000000000`` before 8 GB are allocated for it (a
    malformed ``text`` counts as given; :func:`parse_values` then refuses it)."""
    parts = text.split(":")
    if len(parts) == 3:
        try:
            return max(int(parts[2]), 0)
        except ValueError:
            return 1
    return len(text.split(","))


class SweepInterrupted(Exception):
    """Ctrl-C or SIGTERM during a sweep; ``partial`` is :func:`landscape`'s result with the
    points not yet computed as NaN, ``computed`` which points were."""

    def __init__(self, partial, computed):
        super().__init__("interrupted")
        self.partial, self.computed = partial, computed


@eqx.filter_jit
def _batch_value_and_grad(obj: Objective, U):
    def make_f(forward_mode):
        def f(u):
            r, ok = obj.data_residuals(u, forward_mode=forward_mode)
            return 0.5 * jnp.sum(r**2), ok

        return f

    vg = value_and_grad(obj, make_f, has_aux=True)

    def one(u):
        (m, ok), g = vg(u)
        return m, g, ok

    return jax.lax.map(one, U)


def landscape(
    obj: Objective,
    grids: Sequence[np.ndarray],
    chunk: int = 256,
    progress: ProgressMeter = silent,
):
    """The data misfit over a tensor grid of the free parameters.

    **Arguments:**

    - `obj`: the objective; its free parameters are the swept ones.
    - `grids`: one array of values [their units] per free parameter of ``obj.space``, in
      the order of ``obj.space.free``.
    - `chunk`: grid points per compiled batch.
    - `progress`: a :class:`identify.ProgressMeter`, updated after every batch.

    **Returns:** ``(mesh, misfit, grad, ok)``: the meshgrid, the misfit [-] (NaN where the
    model is invalid), its gradient with respect to the swept parameters [1/unit] and
    validity; arrays of shape ``[len(g) for g in grids]`` (``grad`` with a trailing axis).

    **Raises:** :class:`SweepInterrupted` on Ctrl-C, with the points computed so far.
    """
    space = obj.space
    if len(grids) != space.n_free:
        raise ValueError("one grid per free parameter")
    mesh = np.meshgrid(*grids, indexing="ij")
    pts = np.stack([m.ravel() for m in mesh], axis=1)  # physical values
    U = space.u_of_free(pts)
    dudx = 1.0 / space.dx_du(pts)
    n = U.shape[0]
    size = min(chunk, n)
    shape = tuple(len(g) for g in grids)
    misfit = np.full(n, math.nan)
    grad = np.full((n, space.n_free), math.nan)
    ok = np.zeros(n, dtype=bool)
    computed = np.zeros(n, dtype=bool)

    def result():
        m = np.where(ok, misfit, math.nan)
        return (
            mesh,
            m.reshape(shape),
            (grad * dudx).reshape(shape + (space.n_free,)),
            ok.reshape(shape),
        )

    try:
        for a in range(0, n, size):
            blk = U[a : a + size]
            k = blk.shape[0]
            if k < size:
                blk = np.concatenate([blk, np.repeat(blk[-1:], size - k, axis=0)])
            m, g, v = call_interruptibly(_batch_value_and_grad, obj, jnp.asarray(blk))
            misfit[a : a + k] = np.asarray(m)[:k]
            grad[a : a + k] = np.asarray(g)[:k]
            ok[a : a + k] = np.asarray(v)[:k]
            computed[a : a + k] = True
            progress.update(a + k, n)
    except KeyboardInterrupt:
        raise SweepInterrupted(result(), computed.reshape(shape)) from None
    return result()


def plot_landscape(names, grids, misfit, out_png, marks: dict | None = None):
    """1-D: misfit against the value (log scale); 2-D: contours of log10 misfit."""
    from matplotlib.figure import Figure

    from .plots import save_figure

    fig = Figure(figsize=(6.4, 4.8))
    ax = fig.add_subplot(1, 1, 1)
    if len(names) == 1:
        ax.semilogy(grids[0], misfit, "-", lw=1.5)
        ax.set_xlabel(names[0])
        ax.set_ylabel("data misfit [-]")
        for label, v in (marks or {}).items():
            ax.axvline(v[0], ls="--", lw=1, color="k" if label == "start" else "C3")
            ax.text(v[0], ax.get_ylim()[1], f" {label}", va="top", fontsize=8)
        ax.grid(True, which="both", alpha=0.3)
    else:
        X, Y = np.meshgrid(grids[0], grids[1], indexing="ij")
        z = np.log10(np.where(np.isfinite(misfit), misfit, np.nan))
        cs = ax.contourf(X, Y, z, levels=30, cmap="viridis")
        fig.colorbar(cs, ax=ax, label="log10 data misfit")
        ax.contour(X, Y, z, levels=10, colors="k", linewidths=0.4)
        bad = ~np.isfinite(misfit)
        if bad.any():
            ax.plot(X[bad], Y[bad], "x", color="r", ms=3, label="invalid model")
        for label, v in (marks or {}).items():
            ax.plot(
                v[0],
                v[1],
                "o" if label == "start" else "*",
                ms=9,
                label=label,
                color="w" if label == "start" else "C3",
                mec="k",
            )
        ax.set_xlabel(names[0])
        ax.set_ylabel(names[1])
        ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    return save_figure(fig, out_png)
