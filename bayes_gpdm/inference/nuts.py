"""The GPDM hyperparameter posterior with NUTS: a gradient-based check on the emcee ensembles.

The target is the same ``log p(θ | Z) = Σ_s log p(Z₊^s | Z₋^s, θ) + log p(θ)`` as
:func:`~bayes_gpdm.inference.ensemble.gpdm_log_posterior` (latents fixed), sampled with
BlackJAX NUTS and window adaptation by
:func:`~bayes_gpdm.inference.latent.sample_latent_posterior`, which takes any position pytree:
here the dict of free log hyperparameters. Two samplers that share nothing but the log density
must agree on the posterior within Monte Carlo error; the test suite checks it on the walk.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ..dynamics.gp import DEFAULT_JITTER
from ..dynamics.kernels import GPDM_PARAMS
from .ensemble import as_data, gpdm_log_posterior, map_hyperparameters
from .latent import LatentPosterior, sample_latent_posterior
from .priors import LogNormalPrior, default_priors


def sample_gpdm_nuts(
    per_state: Sequence[tuple[jax.Array, jax.Array]],
    *,
    key: jax.Array,
    priors: Mapping[str, LogNormalPrior] | None = None,
    theta_map: Mapping[str, float] | None = None,
    jitter: float = DEFAULT_JITTER,
    num_chains: int = 4,
    num_warmup: int = 500,
    num_samples: int = 1000,
) -> LatentPosterior:
    """NUTS draws of the GPDM log hyperparameters shared by one or more transition sets.

    Args:
        per_state: transition sets ``[(X_s, Y_s), ...]`` (one pair: the unswitched model).
        key: PRNG key.
        priors: priors per name; default data-relative
            (:func:`~bayes_gpdm.inference.priors.default_priors` of the pooled transitions).
        theta_map: start of the chains; default the MAP.
        jitter: absolute diagonal jitter.
        num_chains: independent chains.
        num_warmup: adaptation steps per chain.
        num_samples: kept draws per chain.

    Returns:
        A :class:`~bayes_gpdm.inference.latent.LatentPosterior` whose position is the θ dict
        (``to_inference_data()`` names the variables as :data:`GPDM_PARAMS`).
    """
    data = as_data(per_state)
    if priors is None:
        priors = default_priors(
            np.concatenate([np.asarray(X) for X, _ in data]),
            np.concatenate([np.asarray(Y) for _, Y in data]),
        )
    if theta_map is None:
        theta_map = map_hyperparameters(data, priors, jitter=jitter)
    position = {k: jnp.asarray(theta_map[k], jnp.float64) for k in GPDM_PARAMS}
    logdensity = partial(_logdensity, data=data, priors=dict(priors), jitter=float(jitter))
    return sample_latent_posterior(
        logdensity,
        {"theta": position},
        key=key,
        num_chains=num_chains,
        num_warmup=num_warmup,
        num_samples=num_samples,
    )


def _logdensity(position, *, data, priors, jitter):
    value = gpdm_log_posterior(position["theta"], data, priors, {}, jitter)
    return jnp.where(jnp.isfinite(value), value, -jnp.inf)


__all__ = ["sample_gpdm_nuts"]
