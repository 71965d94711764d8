"""Loss landscapes: the data misfit and its gradient over a 1-D or 2-D parameter grid.

The grid is evaluated in one compiled ``jax.lax.map`` per chunk (a batched ``vmap`` over
spacecraft parameters measured 16x slower per point on the CPU: the batched matrix
exponentials and small solves vectorise badly), through the exact linear fast path by
default (milliseconds a point) or the nonlinear simulation.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._errors import UserError
from .objective import Objective, value_and_grad
from .parameters import F_SCALE


def parse_values(text: str) -> np.ndarray:
    """``"A:B:N"`` -> N values from A to B inclusive; ``"v1,v2,..."`` -> those values."""
    msg = f"--values {text!r}: expected A:B:N (N >= 2 points from A to B) or a comma list"
    try:
        if ":" in text:
            a, b, n = text.split(":")
            n = int(n)
            if n < 1:
                raise ValueError
            return np.linspace(float(a), float(b), n)
        vals = np.array([float(x) for x in text.split(",") if x.strip()])
        if vals.size == 0:
            raise ValueError
        return vals
    except ValueError:
        raise UserError(msg) from None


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


def landscape(obj: Objective, grids: Sequence[np.ndarray], chunk: int = 256):
    """Misfit [-], its gradient with respect to the swept parameters [1/unit] and validity
    on the tensor grid of ``grids`` (one array per free parameter of ``obj.space``, in the
    order of ``obj.space.free``). Returns arrays of shape ``[len(g) for g in grids]``."""
    space = obj.space
    if len(grids) != space.n_free:
        raise ValueError("one grid per free parameter")
    mesh = np.meshgrid(*grids, indexing="ij")
    pts = np.stack([m.ravel() for m in mesh], axis=1)  # physical values
    U = np.empty_like(pts)
    dudx = np.empty_like(pts)
    for k, (name, i) in enumerate(zip(space.free, space.free_index)):
        x0 = float(space.start[i])
        if name == "f_T1_hz":
            if np.any(pts[:, k] <= 0):
                raise UserError("f_T1_hz values must be positive")
            U[:, k] = np.log(pts[:, k] / x0) / F_SCALE
            dudx[:, k] = 1.0 / (F_SCALE * pts[:, k])
        else:
            s = float(space.scale[i])
            U[:, k] = (pts[:, k] - x0) / s
            dudx[:, k] = 1.0 / s
    n = U.shape[0]
    size = min(chunk, n)
    outs_m, outs_g, outs_ok = [], [], []
    for a in range(0, n, size):
        blk = U[a : a + size]
        pad = size - blk.shape[0]
        if pad:
            blk = np.concatenate([blk, np.repeat(blk[-1:], pad, axis=0)])
        m, g, ok = _batch_value_and_grad(obj, jnp.asarray(blk))
        outs_m.append(np.asarray(m)[: size - pad])
        outs_g.append(np.asarray(g)[: size - pad])
        outs_ok.append(np.asarray(ok)[: size - pad])
    shape = tuple(len(g) for g in grids)
    misfit = np.concatenate(outs_m).reshape(shape)
    grad = (np.concatenate(outs_g) * dudx).reshape(shape + (space.n_free,))
    ok = np.concatenate(outs_ok).reshape(shape)
    misfit = np.where(ok, misfit, math.nan)
    return mesh, misfit, grad, ok


def plot_landscape(names, grids, misfit, out_png, marks: dict | None = None):
    """1-D: misfit against the value (log scale); 2-D: contours of log10 misfit."""
    from matplotlib.figure import Figure

    from .plots import _save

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
    return _save(fig, out_png)
