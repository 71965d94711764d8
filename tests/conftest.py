"""Test configuration: float64 everywhere, before any array exists."""

from flexjax.xla import apply_xla_workarounds

apply_xla_workarounds()

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
