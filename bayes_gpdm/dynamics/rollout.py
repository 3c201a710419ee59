"""Mean rollouts of GP dynamics with ``lax.scan``: ``z_t = μ(z_{t-1})``.

Unswitched: one GP. Switched: at each step the state ``s_{t-1} = argmax_c g_c(z_{t-1})`` given
by the classifier's latent-function means ``g`` picks which state's GP predicts ``z_t``
(``lax.switch`` over the per-state posteriors). Rollouts have ``num_steps`` points, the first
being ``z0``; states are those of each point.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import partial

import jax
import jax.numpy as jnp

from .gp import GPPosterior, predict


def mean_step(posterior: GPPosterior, z, difference: bool = False):
    """``μ(z)`` (or ``z + μ(z)`` for difference targets) for one point ``z (latent_dim,)``."""
    mean, _ = predict(posterior, z[None], difference=difference)
    return mean[0]


@partial(jax.jit, static_argnames=("num_steps", "difference"))
def rollout(posterior: GPPosterior, z0, num_steps: int, difference: bool = False):
    """Mean rollout ``(num_steps, latent_dim)`` of one GP from ``z0``."""

    def step(z, _):
        nxt = mean_step(posterior, z, difference)
        return nxt, nxt

    _, zs = jax.lax.scan(step, z0, None, length=num_steps - 1)
    return jnp.concatenate([z0[None], zs])


@partial(jax.jit, static_argnames=("classify", "num_steps", "difference"))
def rollout_switched(
    posteriors: Sequence[GPPosterior],
    classifier_params,
    classify: Callable,
    z0,
    num_steps: int,
    difference: bool = False,
):
    """Switched mean rollout: ``(latents (num_steps, latent_dim), states (num_steps,))``.

    Args:
        posteriors: one conditioned GP per state (index = state).
        classifier_params: pytree passed to ``classify``.
        classify: pure ``(params, z) -> (num_states,)`` scores; the argmax is the state
            (``None`` with one state: always state 0).
        z0: start ``(latent_dim,)``.
        num_steps: rollout length.
        difference: the GPs predict differences.
    """
    branches = [partial(mean_step, p, difference=difference) for p in posteriors]

    def state(z):
        if classify is None:
            return jnp.zeros((), jnp.int32)
        return jnp.argmax(classify(classifier_params, z)).astype(jnp.int32)

    def step(z, _):
        s = state(z)
        nxt = jax.lax.switch(s, branches, z)
        return nxt, (nxt, s)

    _, (zs, ss) = jax.lax.scan(step, z0, None, length=num_steps - 1)
    # ss[k] is the state of z_k (k < num_steps - 1); add the state of the last point
    last = state(zs[-1])
    return jnp.concatenate([z0[None], zs]), jnp.concatenate([ss, last[None]])
