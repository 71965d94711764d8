"""identify's objective in reverse mode (flexjax's ReplayAdjoint through the nonlinear
model) against its forward tangents."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import goes8, linear_record

from identify.fit import FitOptions, GlobalSearch, build_problem
from identify.loss import LossSettings
from identify.objective import value_and_grad

FREE = ("alpha_T1.y", "h_T1.y", "f_T1_hz")


@pytest.mark.slow
def test_objective_gradient_in_reverse_mode_matches_forward_mode():
    # identify's optax steppers and sweeps take the nonlinear model's gradient in reverse
    # mode (ReplayAdjoint); the forward tangents are the reference.
    sc = goes8(variant="table5", theta_deg=0.0)
    _, rec = linear_record(sc, 0.0, 10.24, 50.0, 0.0, seed=1)
    opts = FitOptions(
        theta_deg=0.0,
        free=FREE,
        model="nonlinear",
        loss="welch",
        global_search=GlobalSearch(enabled=False),
    )
    obj = build_problem(rec, sc, opts, settings=LossSettings(nperseg=256)).objective

    def make_f(forward_mode):
        def f(u):
            r, ok = obj.data_residuals(u, forward_mode=forward_mode)
            return 0.5 * jnp.sum(r**2)

        return f

    u = jnp.asarray([0.05, -0.05, 0.02])
    value, reverse = jax.jit(value_and_grad(obj, make_f))(u)
    forward = jax.jit(jax.jacfwd(make_f(True)))(u)
    err = float(jnp.abs(reverse - forward).max() / jnp.abs(forward).max())
    print("objective gradient, reverse against forward:", err, np.asarray(reverse))
    assert np.isfinite(float(value))
    assert err < 1e-6, err
