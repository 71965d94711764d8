"""Spacecraft parameters as PyTrees: a rigid bus carrying flexible appendages.

This is the "topological tree" of Nguyen & Hughes (1976) one level deep: every
appendage hangs off the bus at its own interface point, either rigidly attached
(``axis is None``) or articulated about its own axis by its own motor. Each appendage
carries component modes (fixed at the interface, mass-normalised) described by their
modal momentum coefficients ``alpha`` and ``h`` and frequencies (Tadikonda 1997,
Eq. 5-7 and Tables 1-3).

All quantities are SI. Appendage vectors are in the appendage's own frame; its frame
is ``C(theta) = rot(axis, theta) @ mounting`` relative to the bus frame.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float


class Motor(eqx.Module):
    """Stepper motor as a PD joint, Tadikonda Eq. (14).

    Torque ``U = -[omega^2 (theta - theta_hat) + 2 zeta omega thetadot] inertia``, with
    ``theta_hat`` increased by ``step`` at the start of every step, every ``period``.
    """

    omega: Float[Array, ""]
    """Joint bandwidth Omega [rad/s] (paper: 80)."""
    zeta: Float[Array, ""]
    """Joint damping ratio [-] (paper: 0.1)."""
    step: Float[Array, ""]
    """Step angle [rad] (paper: 0.007 deg)."""
    period: float = eqx.field(static=True)
    """Step period [s] (paper: 1.69). Static: it sets the integrator's stop times."""
    inertia: Float[Array, ""]
    """Inertia scaling the PD law [kg m^2] (paper: I_1(2,2) = 28.7784)."""


class Bus(eqx.Module):
    """The rigid central body (bus plus magnetometer boom, Table 1)."""

    mass: Float[Array, ""]
    """Mass [kg]."""
    r_c: Float[Array, 3]
    """Centre of mass from the bus-frame origin, bus frame [m]."""
    inertia: Float[Array, "3 3"]
    """Inertia about the bus-frame origin, bus frame [kg m^2]."""


class Appendage(eqx.Module):
    """A flexible body attached to the bus, with component modes fixed at its interface."""

    name: str = eqx.field(static=True)
    """Name used to address it (``array``, ``sail``)."""
    mode_names: tuple[str, ...] = eqx.field(static=True)
    """Names of the retained modes (``OP1``, ``IP1``, ...)."""
    mass: Float[Array, ""]
    """Mass [kg]."""
    r_c: Float[Array, 3]
    """Centre of mass from the interface (hinge) point, appendage frame [m]."""
    interface: Float[Array, 3]
    """Interface point from the bus-frame origin, bus frame [m] (r_i)."""
    inertia: Float[Array, "3 3"]
    """Inertia about the interface point, appendage frame [kg m^2]."""
    mounting: Float[Array, "3 3"]
    """Appendage-to-bus rotation at joint angle zero [-]."""
    axis: Float[Array, 3] | None
    """Unit joint axis, bus frame [-]; ``None`` for a rigidly attached appendage."""
    motor: Motor | None
    """The joint's motor (articulated appendages only)."""
    alpha: Float[Array, "3 N"]
    """Modal linear-momentum coefficients, appendage frame [sqrt(kg)] (Eq. 5)."""
    h: Float[Array, "3 N"]
    """Modal angular-momentum coefficients about the interface, appendage frame
    [sqrt(kg) m] (Eq. 6)."""
    frequency_hz: Float[Array, " N"]
    """Component (fixed-free) modal frequencies [Hz]; K = diag((2 pi f)^2)."""
    damping_ratio: Float[Array, " N"]
    """Viscous modal damping ratios [-]; D = diag(2 zeta (2 pi f))."""

    def __check_init__(self):
        n = len(self.mode_names)
        if self.alpha.shape != (3, n) or self.h.shape != (3, n):
            raise ValueError(
                f"appendage {self.name!r}: alpha and h must be (3, {n}), got "
                f"{self.alpha.shape} and {self.h.shape}"
            )
        if self.frequency_hz.shape != (n,) or self.damping_ratio.shape != (n,):
            raise ValueError(f"appendage {self.name!r}: frequency_hz/damping_ratio must be ({n},)")
        if (self.axis is None) != (self.motor is None):
            raise ValueError(f"appendage {self.name!r}: an articulated appendage needs a motor")

    @property
    def articulated(self) -> bool:
        return self.axis is not None

    @property
    def n_modes(self) -> int:
        return len(self.mode_names)

    @property
    def stiffness(self) -> Float[Array, " N"]:
        """Diagonal of the modal stiffness K [1/s^2] (mass-normalised modes)."""
        return (2 * jnp.pi * self.frequency_hz) ** 2

    @property
    def damping(self) -> Float[Array, " N"]:
        """Diagonal of the modal damping D [1/s]."""
        return 2 * self.damping_ratio * (2 * jnp.pi * self.frequency_hz)

    def rotation(self, theta: Float[Array, ""] | float) -> Float[Array, "3 3"]:
        """Appendage-to-bus rotation ``C(theta)`` (Tadikonda's C_1^s) [-]."""
        if self.axis is None:
            return self.mounting
        return axis_rotation(self.axis, theta) @ self.mounting


class Spacecraft(eqx.Module):
    """A rigid bus and its appendages. GOES-8: an articulated array and a fixed sail."""

    name: str = eqx.field(static=True)
    bus: Bus
    appendages: tuple[Appendage, ...]
    identify: tuple[tuple[str, tuple[str, ...], tuple[str, ...]], ...] = eqx.field(
        static=True, default=()
    )
    """The spacecraft file's ``[identify]`` tables, kept as data: per table ``(appendage,
    modes, frequencies)``, the appendage and the names of its modes whose coefficients
    and whose frequencies an identification fits. flexjax does not read them."""

    def __check_init__(self):
        names = [a.name for a in self.appendages]
        if len(set(names)) != len(names):
            raise ValueError(f"appendage names must be unique, got {names}")

    @property
    def articulated(self) -> tuple[Appendage, ...]:
        return tuple(a for a in self.appendages if a.articulated)

    @property
    def n_joints(self) -> int:
        return len(self.articulated)

    @property
    def n_modes(self) -> int:
        return sum(a.n_modes for a in self.appendages)

    @property
    def n_v(self) -> int:
        """Number of generalised speeds: V (3), omega (3), joint rates, modal rates."""
        return 6 + self.n_joints + self.n_modes

    @property
    def total_mass(self) -> Float[Array, ""]:
        return self.bus.mass + sum(a.mass for a in self.appendages)

    def appendage(self, name: str) -> Appendage:
        for a in self.appendages:
            if a.name == name:
                return a
        raise KeyError(f"no appendage {name!r}; have {[a.name for a in self.appendages]}")

    def mode_labels(self) -> tuple[str, ...]:
        """``appendage.mode`` labels of the modal coordinates, in state order."""
        return tuple(f"{a.name}.{m}" for a in self.appendages for m in a.mode_names)

    def joint_labels(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.articulated)


def skew(r: Float[Array, 3]) -> Float[Array, "3 3"]:
    """The cross-product matrix: ``skew(a) @ b == cross(a, b)``."""
    z = jnp.zeros_like(r[0])
    return jnp.array([[z, -r[2], r[1]], [r[2], z, -r[0]], [-r[1], r[0], z]])


def axis_rotation(axis: Float[Array, 3], theta) -> Float[Array, "3 3"]:
    """Right-handed rotation by ``theta`` [rad] about the unit ``axis`` (Rodrigues)."""
    k = skew(axis)
    return jnp.eye(3) + jnp.sin(theta) * k + (1 - jnp.cos(theta)) * (k @ k)
