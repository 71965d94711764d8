"""Attitude kinematics with unit quaternions (scalar first), free of singularities.

Tadikonda Eq. (12) propagates the direction-cosine matrix; a quaternion carries the same
information in four numbers. ``q`` rotates bus-frame components into inertial ones.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float


def quat_multiply(p: Float[Array, 4], q: Float[Array, 4]) -> Float[Array, 4]:
    """Hamilton product ``p * q``."""
    ps, pv = p[0], p[1:]
    qs, qv = q[0], q[1:]
    return jnp.concatenate([jnp.array([ps * qs - pv @ qv]), ps * qv + qs * pv + jnp.cross(pv, qv)])


def quat_conjugate(q: Float[Array, 4]) -> Float[Array, 4]:
    return q * jnp.array([1.0, -1.0, -1.0, -1.0])


def quat_to_matrix(q: Float[Array, 4]) -> Float[Array, "3 3"]:
    """Rotation matrix of a unit quaternion (bus components -> inertial components)."""
    s, x, y, z = q
    return jnp.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - s * z), 2 * (x * z + s * y)],
            [2 * (x * y + s * z), 1 - 2 * (x * x + z * z), 2 * (y * z - s * x)],
            [2 * (x * z - s * y), 2 * (y * z + s * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def quat_rate(q: Float[Array, 4], w: Float[Array, 3]) -> Float[Array, 4]:
    """``dq/dt = q * (0, w) / 2`` with ``w`` the body-frame angular velocity [rad/s]."""
    return 0.5 * quat_multiply(q, jnp.concatenate([jnp.zeros(1, w.dtype), w]))


def rotation_vector(q: Float[Array, 4]) -> Float[Array, 3]:
    """Rotation vector (axis times angle) [rad] of a unit quaternion; roll, pitch, yaw for
    the small rotations of the bus. Smooth (and differentiable) at zero rotation."""
    s, qv = q[0], q[1:]
    sign = jnp.where(s < 0, -1.0, 1.0)  # the shorter of the two equivalent rotations
    s, qv = sign * s, sign * qv
    n2 = qv @ qv
    small = n2 < 1e-16
    n = jnp.sqrt(jnp.where(small, 1.0, n2))
    factor = jnp.where(small, 2.0 / s * (1 - n2 / (3 * s * s)), 2 * jnp.arctan2(n, s) / n)
    return factor * qv
