"""Hyperparameters of the switched GPDM: one pytree, with a state axis only where θ is per state.

The convention, defined here once and used by the likelihood, the samplers, leave-one-out, the
predictive and the report:

* ``theta`` maps each name of :data:`~bayes_gpdm.dynamics.kernels.GPDM_PARAMS` to an array;
* a leaf of shape ``()`` is **shared** by every state, a leaf of shape ``(num_states,)`` gives
  each state its own value (``theta[name][s]`` is state ``s``'s);
* a collection of draws adds one leading ``(num_draws,)`` axis to every leaf (so draws are
  ``(num_draws,)`` shared or ``(num_draws, num_states)`` per state);
* the unswitched model is the switched model with ``num_states = 1``.

In :class:`arviz.InferenceData` a per-state leaf has the dimension ``state`` with the state names
as coordinates (:func:`state_dims`), never names with suffixes.

>>> import jax.numpy as jnp
>>> theta = {"log_noise_variance": jnp.array([-2.0, -3.0]), "log_lengthscale": jnp.array(0.5)}
>>> {k: float(v) for k, v in for_state(theta, 1).items()}
{'log_noise_variance': -3.0, 'log_lengthscale': 0.5}
>>> by_state(theta, 2)["log_lengthscale"].tolist()
[0.5, 0.5]
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import jax
import jax.numpy as jnp

from ..errors import BayesGPDMError


def for_state(theta: Mapping[str, Any], s) -> dict[str, jax.Array]:
    """State ``s``'s hyperparameters (scalar leaves); ``s`` may be traced."""
    return {k: v if jnp.ndim(v) == 0 else v[s] for k, v in theta.items()}


def is_per_state(theta: Mapping[str, Any]) -> bool:
    """Whether any leaf of one θ (no draw axes) carries a state axis."""
    return any(jnp.ndim(v) > 0 for v in theta.values())


def by_state(theta: Mapping[str, Any], num_states: int, *, draw_axes: int = 0) -> dict:
    """Every leaf with its state axis: shared leaves are broadcast to ``num_states`` values.

    With ``draw_axes`` leading draw axes (e.g. 1 for ``(num_draws,)`` draws) the state axis comes
    after them.
    """
    out = {}
    for k, v in theta.items():
        v = jnp.asarray(v, dtype=jnp.float64)
        lead = v.shape[:draw_axes]
        if v.ndim == draw_axes:
            v = jnp.broadcast_to(v[..., None], (*lead, num_states))
        if v.shape != (*lead, num_states):
            raise BayesGPDMError(
                f"theta[{k!r}] has shape {v.shape}; expected {lead} (shared) or "
                f"{(*lead, num_states)} (one value per state)"
            )
        out[k] = v
    return out


def stack_states(per_state: Sequence[Mapping[str, Any]]) -> Any:
    """One pytree with ``(num_states,)`` leaves from one pytree per state (θ, priors...)."""
    return jax.tree_util.tree_map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *per_state)


def state_dims(theta: Mapping[str, Any], *, draw_axes: int) -> dict[str, list[str]]:
    """ArviZ ``dims`` of each leaf after its draw axes: ``["state"]`` per state, else none."""
    return {k: ["state"] if jnp.ndim(v) > draw_axes else [] for k, v in theta.items()}


__all__ = ["by_state", "for_state", "is_per_state", "stack_states", "state_dims"]
