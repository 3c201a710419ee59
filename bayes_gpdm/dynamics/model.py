"""A fitted GP dynamics model: hyperparameters by maximum likelihood or at the posterior mode
(maximum a posteriori, given priors on the log hyperparameters), conditioned predictive.

Training data are latent trajectories, one per clip. Transitions ``z_t -> z_{t+1}`` are taken
within each clip (:func:`~bayes_gpdm.dynamics.gp.transitions`); a clip marked cyclic (a looping
clip such as the DeepMimic walk, whose features are periodic) also contributes the wrap-around
transition ``z_N -> z_1``, as a recording of two consecutive cycles would.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..config import require_float64
from ..errors import BayesGPDMError
from ..optim.fit import FitResult, Theta, fit_hyperparameters
from .gp import DEFAULT_JITTER, GPPosterior, condition, log_marginal_likelihood, transitions
from .kernels import GPDM_PARAMS, gpdm_kernel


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


def initial_gpdm_theta(X: jax.Array, Y: jax.Array) -> Theta:
    """A data-driven starting point for the GPDM kernel's log hyperparameters.

    With ``m² = mean(Y²)`` the mean square of the targets (the GP has zero mean, so the second
    moment about zero is the scale to match) and ``r² = mean_t |x_t|²``:

    * RBF variance ``m² / 2`` and linear variance ``m² / (2 r²)`` share the prior variance of
      ``f``: ``k(x, x) ≈ m²`` at a typical input;
    * lengthscale: the median distance between distinct training inputs (median heuristic);
    * noise variance ``m² / 100`` (1 % of the target scale).

    Args:
        X: inputs ``(N, latent_dim)``.
        Y: targets ``(N, d)``.

    Returns:
        A dict with the keys of :data:`bayes_gpdm.dynamics.kernels.GPDM_PARAMS`.
    """
    X = np.atleast_2d(np.asarray(X, dtype=np.float64))
    Y = np.asarray(Y, dtype=np.float64)
    tiny = np.finfo(np.float64).tiny ** 0.25  # ~1e-77: keeps the logs finite for zero data
    m2 = max(float(np.mean(Y**2)), tiny)
    r2 = max(float(np.mean(np.sum(X**2, axis=1))), tiny)
    dist = np.sqrt(np.maximum(np.sum((X[:, None, :] - X[None, :, :]) ** 2, axis=-1), 0.0))
    dist = dist[np.triu_indices(X.shape[0], k=1)]
    dist = dist[dist > 0]
    lengthscale = float(np.median(dist)) if dist.size else 1.0
    values = (0.5 * m2, lengthscale, 0.5 * m2 / r2, 0.01 * m2)
    return {name: jnp.asarray(np.log(v)) for name, v in zip(GPDM_PARAMS, values, strict=True)}


def prior_log_density(theta: Mapping[str, jax.Array], priors: Mapping[str, Any]) -> jax.Array:
    """``Σ_j log p_j(θ_j)`` over the entries of ``theta``; ``priors`` maps names to objects with
    a ``log_prob`` method (e.g. :class:`~bayes_gpdm.inference.priors.LogNormalPrior`), a pytree
    that may be traced.
    """
    return sum(jnp.sum(priors[name].log_prob(value)) for name, value in theta.items())


@functools.cache
def _map_objective(jitter: float):
    """``-(log p(Y | X, θ) + log p(θ))``, one function object per jitter; ``priors`` is traced,
    so one compilation serves every data set and prior of the same shapes.
    """

    def neg_log_posterior(theta, X, Y, priors):
        value = log_marginal_likelihood(gpdm_kernel(theta), X, Y, jitter=jitter)
        return -(value + prior_log_density(theta, priors))

    return neg_log_posterior


@functools.cache
def _gpdm_objective(log_prior: Callable[[Theta], jax.Array] | None, jitter: float):
    """``-(log p(Y | X, θ) + log_prior(θ))``, one function object per (prior, jitter)."""

    def neg_log_density(theta, X, Y):
        value = log_marginal_likelihood(gpdm_kernel(theta), X, Y, jitter=jitter)
        if log_prior is not None:
            value = value + log_prior(theta)
        return -value

    return neg_log_density


def map_starts(X, Y, priors) -> list[Theta]:
    """Starts of the posterior-mode search (:func:`fit_gpdm` with ``priors`` and no ``theta0``).

    SCG is a local method and the GPDM posterior has (at least) two modes: one where the RBF
    term carries the dynamics and one where the linear term does. The prior's mode starts in
    the first's basin, the data-driven start (:func:`initial_gpdm_theta`) in the second's, so
    the fit runs from both and keeps the higher posterior (:func:`best_fit`). Measured with the
    default priors: on each bundled walk alone both starts reach the same mode, or the prior's
    is higher (``walker/turn_right0``: 432.4 against 414.5); on the five training walks of
    ``make report`` the data-driven start's linear mode is 44.6 nats higher (4418.1 against
    4373.5), and the samplers, which find it too, had left a fit from the prior's mode behind.
    """
    prior_mode = {name: jnp.asarray(float(priors[name].mean)) for name in GPDM_PARAMS}
    return [prior_mode, initial_gpdm_theta(X, Y)]


def best_fit(fits) -> FitResult:
    """The fit of highest finite log density among ``fits`` (the first on ties)."""
    fits = list(fits)
    finite = [f for f in fits if np.isfinite(f.log_density)]
    return max(finite or fits, key=lambda f: f.log_density)


def fit_gpdm(
    X: jax.Array,
    Y: jax.Array,
    theta0: Mapping[str, Any] | None = None,
    method: str = "scg",
    *,
    log_prior: Callable[[Theta], jax.Array] | None = None,
    priors: Mapping[str, Any] | None = None,
    jitter: float = DEFAULT_JITTER,
    max_iter: int = 1000,
    gtol: float = 1e-6,
    options: Mapping[str, Any] | None = None,
) -> FitResult:
    """Maximise ``log p(Y | X, θ) [+ log_prior(θ)]`` over the GPDM kernel's log hyperparameters.

    Args:
        X: inputs ``Z₋``, ``(N, latent_dim)`` (fixed).
        Y: targets ``Z₊``, ``(N, d)`` (fixed).
        theta0: starting point; default :func:`initial_gpdm_theta`, or with ``priors`` both
            starts of :func:`map_starts` (the better optimum is kept).
        method: ``"scg"`` or ``"lbfgs"`` (see :func:`fit_hyperparameters`).
        log_prior: optional pure JAX ``theta -> scalar`` added to the log-likelihood (pass the
            same function object across fits to reuse the compilation).
        priors: a prior per hyperparameter (a pytree, see :func:`prior_log_density`): the fit
            is then the posterior mode (MAP). Traced, so it does not recompile per prior; not
            together with ``log_prior``.
        jitter: absolute jitter (see :mod:`bayes_gpdm.dynamics.gp`).
        max_iter: maximum number of iterations.
        gtol: tolerance on the largest absolute gradient component.
        options: method-specific options (see :func:`fit_hyperparameters`).

    Returns:
        A :class:`FitResult`; ``log_density`` is the log-likelihood (plus log-prior) at the optimum.
    """
    require_float64()
    X = jnp.asarray(X, dtype=jnp.float64)
    Y = jnp.asarray(Y, dtype=jnp.float64)
    if priors is not None:
        if log_prior is not None:
            raise ValueError("pass either log_prior or priors, not both")
        starts = map_starts(X, Y, priors) if theta0 is None else [theta0]
        return best_fit(
            fit_hyperparameters(
                _map_objective(float(jitter)),
                start,
                args=(X, Y, priors),
                method=method,
                max_iter=max_iter,
                gtol=gtol,
                options=options,
            )
            for start in starts
        )
    if theta0 is None:
        theta0 = initial_gpdm_theta(X, Y)
    return fit_hyperparameters(
        _gpdm_objective(log_prior, float(jitter)),
        theta0,
        args=(X, Y),
        method=method,
        max_iter=max_iter,
        gtol=gtol,
        options=options,
    )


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
    priors: Mapping[str, Any] | None = None,
    jitter: float = DEFAULT_JITTER,
    max_iter: int = 2000,
) -> DynamicsModel:
    """Fit the GPDM kernel to transitions ``X -> Y`` and condition on them: by maximum likelihood,
    or at the posterior mode when ``priors`` are given.

    Args:
        X: inputs ``(N, latent_dim)``.
        Y: targets ``(N, latent_dim)`` (next latents, or differences when ``difference``).
        difference: whether ``Y`` holds differences (affects prediction only).
        method: ``"scg"`` (scaled conjugate gradients, as the paper) or ``"lbfgs"``.
        theta0: starting point; default the priors' means with ``priors``, else data-driven
            (see ``initial_gpdm_theta``).
        priors: a prior per log hyperparameter (MAP), or ``None`` (maximum likelihood).
        jitter: absolute diagonal jitter.
        max_iter: optimiser iterations.
    """
    X = jnp.asarray(X, dtype=jnp.float64)
    Y = jnp.asarray(Y, dtype=jnp.float64)
    if X.shape[0] < 2:
        raise BayesGPDMError(f"a GP needs at least 2 transitions, got {X.shape[0]}")
    if theta0 is not None:
        theta0 = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in theta0.items()}
    res = fit_gpdm(X, Y, theta0, method, priors=priors, jitter=jitter, max_iter=max_iter)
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
