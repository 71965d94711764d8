"""Test configuration: float64 everywhere, before any array exists."""

import jax

jax.config.update("jax_enable_x64", True)
