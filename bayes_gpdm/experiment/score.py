"""Stage 4, score: pointwise predictive log densities of every model.

* **Leave-one-out** on the training transitions, at every posterior draw: the exact GP
  conditional ``log p(y_i | y_-i, θ)`` of each state's GP
  (:func:`~bayes_gpdm.inference.comparison.loo_pointwise_switched`; one state unswitched), for
  PSIS-LOO.
* **Held out**, at the ``num_draws`` predictive draws: the one-step density of each transition
  of a held-out clip under the GP of its source point's state, the state chosen by that draw's
  classifier (:func:`~bayes_gpdm.inference.comparison.heldout_pointwise_switched`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from ..dynamics.model import stack_transitions
from ..inference.comparison import (
    heldout_pointwise_switched,
    loo_pointwise_switched,
    pointwise_over_draws,
)
from ..switching.classifier import state_logits_mean
from .sample import ModelDraws, Posteriors


@dataclass(frozen=True)
class ModelScores:
    """Pointwise log densities of one model (nats).

    Attributes:
        loo_pointwise: ``(num_chains, num_chain_draws, num_transitions)``, in state-major order.
        heldout_pointwise: ``(num_draws, num_heldout_transitions)``, or ``None``.
    """

    loo_pointwise: np.ndarray
    heldout_pointwise: np.ndarray | None


def heldout_states(draws: ModelDraws, Xh: np.ndarray) -> np.ndarray:
    """The state of every held-out source point under each draw's classifier, ``(M, n)``."""
    M = len(next(iter(draws.theta_draws.values())))
    if draws.spec.num_states == 1:
        return np.zeros((M, len(Xh)), dtype=np.int32)
    logits = jax.vmap(state_logits_mean, in_axes=(None, 0))  # (params, (n, d)) -> (n, S)
    if draws.batched_classifier:  # one classifier per draw
        logits = jax.vmap(logits, in_axes=(0, None))
    states = np.asarray(jnp.argmax(logits(draws.classifier_params, jnp.asarray(Xh)), axis=-1))
    return np.broadcast_to(states, (M, len(Xh)))


def heldout_pointwise_draws(draws: ModelDraws, Xh, Yh, difference: bool) -> np.ndarray:
    """Held-out one-step log densities ``(num_draws, n)``, each draw with its own states."""
    states = heldout_states(draws, Xh)
    data = [(jnp.asarray(X), jnp.asarray(Y)) for X, Y in draws.spec.per_state]
    Xh, Yh = jnp.asarray(Xh), jnp.asarray(Yh)
    rows = []
    for m in range(states.shape[0]):
        th = {k: jnp.asarray(v[m]) for k, v in draws.theta_draws.items()}
        s = jnp.asarray(states[m])
        rows.append(
            np.asarray(heldout_pointwise_switched(th, data, Xh, Yh, s, difference=difference))
        )
    return np.stack(rows)


def score_model(draws: ModelDraws, heldout_latents: np.ndarray | None, difference: bool):
    """LOO at every posterior draw, and the held-out densities at the predictive draws."""
    data = [(np.asarray(X), np.asarray(Y)) for X, Y in draws.spec.per_state]
    loo = pointwise_over_draws(
        loo_pointwise_switched, draws.ensemble.theta_draws(), data, draw_axes=2
    )
    held = None
    if heldout_latents is not None:
        # test targets are next points z_{t+1} whatever the training targets: a difference
        # model predicts z_t + μ(z_t) (scoring differences here was a bug with --difference)
        Xh, Yh = stack_transitions([heldout_latents])
        held = heldout_pointwise_draws(draws, Xh, Yh, difference)
    return ModelScores(np.asarray(loo), held)


def score(post: Posteriors, heldout_latents: np.ndarray | None = None) -> Mapping[str, ModelScores]:
    """Stage 4: every model's pointwise scores (held out when the clip's latents are given)."""
    diff = post.fitted.settings.difference
    return {m: score_model(d, heldout_latents, diff) for m, d in post.models.items()}


__all__ = ["ModelScores", "heldout_pointwise_draws", "heldout_states", "score", "score_model"]
