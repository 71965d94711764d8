"""Benchmark: assembly + generalised eigensolution of a ~2000-DOF CTS-like array mesh.

flexjax.fem (jitted: assemble, constrain, Cholesky + eigh, alpha/h) against
scipy.linalg.eigh(K_c, M_c) on the same reduced matrices, in the same run. Compile
first, then time (best of --repeat). Reports the eigenvalue agreement.

    python benchmarks/fem.py [--along 44 --across 44 --repeat 5] [--json OUT.json]
"""

from __future__ import annotations

import argparse
import time

from _common import default_result, machine, setup_jax, timed, write_result

setup_jax()

import equinox as eqx  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import scipy.linalg  # noqa: E402

from flexjax import fem  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--along", type=int, default=44)
    ap.add_argument("--across", type=int, default=44)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", metavar="OUT.json", default=default_result(__file__))
    a = ap.parse_args()
    W = 1.2954
    params = fem.CTSArray(
        length=6.5532,
        width=W,
        sigma=0.6,
        tension=20.0,
        boom_EI=1500.0,
        boom_rho=0.2,
        tip_mass=2.0,
        tip_inertia=jnp.diag(jnp.array([2 * W**2 / 12, 2 * W**2 / 12, 2e-3])),
        transverse_stress=2.0,
    )
    mesh = fem.cts_mesh(a.along, a.across, across="free", boom=True)
    C = np.asarray(fem.cts_constraint(mesh, W))

    @eqx.filter_jit
    def solve(p):
        s = fem.cts_structure(p, mesh)
        return fem.component_modes(s, fem.cts_constraint(mesh, p.width))

    @eqx.filter_jit
    def reduced(p):
        s = fem.cts_structure(p, mesh)
        Cj = fem.cts_constraint(mesh, p.width)
        return Cj.T @ s.K @ Cj, Cj.T @ s.M @ Cj

    t0 = time.perf_counter()
    jax.block_until_ready(solve(params))
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(reduced(params))
    _, t_jax, modes = timed(lambda: solve(params), repeats=a.repeat)
    _, t_asm, (Kc, Mc) = timed(lambda: reduced(params), repeats=a.repeat)
    Kc, Mc = np.asarray(Kc), np.asarray(Mc)
    _, t_sp, (lam_sp, _) = timed(lambda: scipy.linalg.eigh(Kc, Mc), repeats=a.repeat)
    lam = np.asarray(modes.omega2)
    rel = np.abs(lam - lam_sp) / np.abs(lam_sp)
    f = np.asarray(modes.frequency_hz)
    info = machine()
    print(f"machine: {info['cpu']}, {info['cores']} cores; jax {jax.__version__} {jax.devices()}")
    print(
        f"mesh: {a.along} x {a.across} plate elements + {a.along} beam elements; "
        f"nodal DOFs {mesh.n_dof}, reduced DOFs {C.shape[1]}"
    )
    print(f"flexjax first call (compile + run): {compile_s:.2f} s")
    print(f"flexjax assembly + constraints (jit):             {t_asm * 1e3:9.1f} ms")
    print(f"flexjax assembly + eigensolution + alpha, h (jit): {t_jax * 1e3:9.1f} ms")
    print(f"scipy.linalg.eigh(K_c, M_c), same matrices:        {t_sp * 1e3:9.1f} ms")
    print(
        f"eigenvalues: max rel. difference (lowest 20) {rel[:20].max():.2e}, (all) {rel.max():.2e}"
    )
    print(f"lowest frequencies [Hz]: {np.array2string(f[:6], precision=5)}")
    doc = {
        "mesh": {"along": a.along, "across": a.across, "nodal_dof": int(mesh.n_dof)},
        "reduced_dof": int(C.shape[1]),
        "repeats": a.repeat,
        "first_call_s": compile_s,
        "assembly_s": t_asm,
        "assembly_eigensolution_s": t_jax,
        "scipy_eigh_s": t_sp,
        "eigenvalue_rel_diff_lowest20": float(rel[:20].max()),
        "eigenvalue_rel_diff_all": float(rel.max()),
        "lowest_frequencies_hz": [float(x) for x in f[:6]],
    }
    write_result(doc, a.json, machine_record=info)


if __name__ == "__main__":
    main()
