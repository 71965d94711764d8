"""The global stage's equivalent end points (those within two units of the best objective)
are compared with the best one modulo the sign of each mode shape: a twin explains the
record as well and is no other estimate."""

import numpy as np
from helpers import goes8

from identify.fit._global import EQUIVALENT_DELTA, _equivalent
from identify.parameters import parameter_space


def test_the_sign_twin_of_a_nearby_end_point_adds_no_spread():
    """Three end points within the delta: the best, the sign twin (both modes) of a point
    near it, and another estimate of one coefficient. The spread is that of the point near
    the best and of the other estimate, not the distance to the twin."""
    space = parameter_space(goes8())
    n = space.n_free
    rng = np.random.default_rng(0)
    best = rng.normal(0.0, 0.3, n)
    near = best + rng.normal(0.0, 1e-3, n)
    # An undetermined coefficient of a small scale far off (as the record leaves
    # alpha_T1.y): many u units, which must not decide which twin is compared.
    near[space.free.index("alpha_T1.y")] += 40.0
    twin = near.copy()
    for mode in space.sign_modes():
        twin = space.negate_mode(twin, mode)
    far = best.copy()
    far[0] += 0.5  # another estimate of alpha_IP1.x, as good as the best
    u = np.stack([best, twin, far])
    cost = np.array([10.0, 10.0 + 0.5 * EQUIVALENT_DELTA, 10.0 + 0.9 * EQUIVALENT_DELTA])
    report = _equivalent(space, u, cost, {"index": 0, "objective": 10.0})
    assert report.fits == 3
    x_best, x_near, x_far = space.free_of_u(np.stack([best, near, far]))
    want = np.maximum(np.abs(x_near - x_best), np.abs(x_far - x_best))
    got = np.array([report.spread[name] for name in space.free])
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
    # the twin itself lies far from the best in the coefficients the sign flips
    assert np.max(np.abs(space.free_of_u(twin) - x_best)) > 100 * np.max(want[1:])
