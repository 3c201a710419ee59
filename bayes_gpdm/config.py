"""Checked numerical invariants."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .errors import Float64Required


def require_float64() -> None:
    """Raise :class:`Float64Required` unless JAX computes in float64.

    ``import bayes_gpdm`` turns ``jax_enable_x64`` on; this guards against code that turned it off
    afterwards, since GP Cholesky factors in float32 are not accurate enough for the likelihoods.
    """
    if not jax.config.jax_enable_x64 or jnp.zeros(()).dtype != jnp.float64:
        raise Float64Required(
            "bayes_gpdm needs JAX in float64: call jax.config.update('jax_enable_x64', True) "
            "before using it (importing bayes_gpdm does this unless it is switched off later)"
        )
