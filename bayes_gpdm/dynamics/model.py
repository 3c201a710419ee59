"""A fitted GP dynamics model: hyperparameters by maximum likelihood, conditioned predictive.

Training data are latent trajectories, one per clip. Transitions ``z_t -> z_{t+1}`` are taken
within each clip (:func:`~bayes_gpdm.dynamics.gp.transitions`); a clip marked cyclic (a looping
clip such as the DeepMimic walk, whose features are periodic) also contributes the wrap-around
transition ``z_N -> z_1``, as a recording of two consecutive cycles would.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from ..errors import BayesGPDMError
from ..optim.fit import fit_gpdm
from .gp import DEFAULT_JITTER, GPPosterior, condition, log_marginal_likelihood, transitions
from .kernels import gpdm_kernel


def close_cycles(segments: Sequence, cyclic: Sequence[bool] | bool = False) -> list[np.ndarray]:
    """Segments with the first frame appended to the cyclic ones (adds the wrap transition)."""
    segs = [np.asarray(s, dtype=np.float64) for s in segments]
    if isinstance(cyclic, bool):
        cyclic = [cyclic] * len(segs)
    if len(cyclic) != len(segs):
        raise BayesGPDMError("one cyclic flag per segment")
    return [np.concatenate([s, s[:1]]) if c else s for s, c in zip(segs, cyclic, strict=True)]


def stack_transitions(segments: Sequence, *, difference: bool = False):
    """:func:`~bayes_gpdm.dynamics.gp.transitions` as numpy arrays, skipping one-frame segments."""
    segs = [np.asarray(s, dtype=np.float64) for s in segments]
    segs = [s for s in segs if s.shape[0] >= 2]
    if not segs:
        raise BayesGPDMError("no transitions: every segment has fewer than two frames")
    X, Y = transitions(segs, difference=difference)
    return np.asarray(X), np.asarray(Y)


@dataclass(frozen=True)
class DynamicsModel:
    """GP dynamics with fitted hyperparameters.

    Attributes:
        theta: log hyperparameters (see :data:`~bayes_gpdm.dynamics.kernels.GPDM_PARAMS`).
        posterior: the GP conditioned on the training transitions.
        difference: targets are ``z_{t+1} - z_t``.
        log_likelihood: ``log p(Z₊ | Z₋, θ)`` at ``theta``.
        num_transitions: training transitions.
        converged: the optimiser met its convergence test.
    """

    theta: dict
    posterior: GPPosterior
    difference: bool
    log_likelihood: float
    num_transitions: int
    converged: bool


def fit_dynamics(
    X,
    Y,
    *,
    difference: bool = False,
    method: str = "scg",
    theta0: dict | None = None,
    jitter: float = DEFAULT_JITTER,
    max_iter: int = 2000,
) -> DynamicsModel:
    """Fit the GPDM kernel to transitions ``X -> Y`` by maximum likelihood and condition on them.

    Args:
        X: inputs ``(N, latent_dim)``.
        Y: targets ``(N, latent_dim)`` (next latents, or differences when ``difference``).
        difference: whether ``Y`` holds differences (affects prediction only).
        method: ``"scg"`` (scaled conjugate gradients, as the paper) or ``"lbfgs"``.
        theta0: starting point; default data-driven (see ``initial_gpdm_theta``).
        jitter: absolute diagonal jitter.
        max_iter: optimiser iterations.
    """
    X = jnp.asarray(X, dtype=jnp.float64)
    Y = jnp.asarray(Y, dtype=jnp.float64)
    if X.shape[0] < 2:
        raise BayesGPDMError(f"a GP needs at least 2 transitions, got {X.shape[0]}")
    if theta0 is not None:
        theta0 = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in theta0.items()}
    res = fit_gpdm(X, Y, theta0, method, jitter=jitter, max_iter=max_iter)
    kernel = gpdm_kernel(res.theta)
    ll = float(log_marginal_likelihood(kernel, X, Y, jitter=jitter))
    if not np.isfinite(ll):
        raise BayesGPDMError("GP fit failed: the likelihood at the optimum is not finite")
    return DynamicsModel(
        theta={k: float(v) for k, v in res.theta.items()},
        posterior=condition(kernel, X, Y, jitter=jitter),
        difference=difference,
        log_likelihood=ll,
        num_transitions=int(X.shape[0]),
        converged=bool(res.success),
    )
