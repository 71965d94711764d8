"""The 13-column Jacobian of the 20-s stepping response through kvaerno5chord, per adjoint:
its error against the exact one (forward mode through dopri8 at rtol 1e-11) and its cost in
simulations (second calls of the compiled functions, one process).

    python benchmarks/tangent_iterations.py [DURATION_S]

The results go to ``benchmarks/results/tangent_iterations.json``.
"""

import sys
import time

from _common import default_result, setup_jax, write_result

setup_jax()

import diffrax  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import flexjax as fj  # noqa: E402
from identify.parameters import NAMES, parameter_space  # noqa: E402
from identify.spacecraft import load_model  # noqa: E402


def main(duration: float = 20.0) -> None:
    sc = load_model("nominal", 0.0)
    space = parameter_space(sc, NAMES)
    u0 = jnp.zeros(space.n_free)

    def att(u, config=None, adjoint=None):
        return fj.simulate(
            space.spacecraft(u),
            0.0,
            duration_s=duration,
            fs_hz=100.0,
            config=config,
            adjoint=adjoint,
            throw=False,
        ).attitude_urad

    tight = fj.SolverConfig(solver="dopri8", rtol=1e-11, atol=1e-17)
    exact = np.asarray(jax.jit(jax.jacfwd(lambda u: att(u, tight, diffrax.ForwardMode())))(u0))
    sim = jax.jit(att)
    sim(u0).block_until_ready()
    t0 = time.perf_counter()
    sim(u0).block_until_ready()
    t_sim = time.perf_counter() - t0
    adjoints = [("diffrax.ForwardMode", diffrax.ForwardMode())] + [
        (f"StageSensitivities({k})", fj.StageSensitivities(tangent_iterations=k)) for k in (1, 2, 3)
    ]
    print(f"one simulation of {duration:g} s: {t_sim:.3f} s")
    rows = []
    for name, adj in adjoints:
        jac = jax.jit(jax.jacfwd(lambda u, adj=adj: att(u, adjoint=adj)))
        jac(u0).block_until_ready()
        t0 = time.perf_counter()
        J = np.asarray(jac(u0))
        cost = (time.perf_counter() - t0) / t_sim
        col = np.abs(J - exact).max(axis=(0, 1)) / np.abs(exact).max(axis=(0, 1))
        whole = np.abs(J - exact).max() / np.abs(exact).max()
        print(f"{name}: error {whole:.2e} (worst column {col.max():.2e}), {cost:.2f} simulations")
        rows.append(
            {
                "adjoint": name,
                "error_rel": float(whole),
                "worst_column_rel": float(col.max()),
                "simulations": cost,
            }
        )
    doc = {"duration_s": duration, "simulation_s": t_sim, "jacobians": rows}
    write_result(doc, default_result(__file__))


if __name__ == "__main__":
    main(float(sys.argv[1]) if len(sys.argv) > 1 else 20.0)
