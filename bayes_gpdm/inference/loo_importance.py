"""Leave-one-out densities where PSIS fails, by importance sampling from a wide proposal.

PSIS-LOO (:func:`~bayes_gpdm.inference.comparison.psis_loo`) reweights the full posterior's
draws; for an influential transition ``i`` (Pareto ``k > 0.7``) the ratios ``1 / p(y_i | y_-i,
θ)`` are too heavy-tailed and the point needs ``p(θ | y_-i)`` itself. With a few
hyperparameters that posterior is close to the full one, so instead of sampling it again by MCMC
(:func:`~bayes_gpdm.inference.ensemble.sample_loo_folds`, minutes per model) we draw ``L``
points ``θ_l`` once from a proposal ``q`` wider than the full posterior -- a multivariate
Student-t with :data:`PROPOSAL_DF` degrees of freedom, the draws' mean and covariance as location
and shape -- and use them for *every* point at once. With ``ℓ(θ) = log p(Y | θ) + log p(θ)`` the
unnormalised full log posterior and ``ℓ_i(θ) = log p(y_i | y_-i, θ)`` the exact GP leave-one-out
conditional (so ``log p(Y_-i | θ) p(θ) = ℓ(θ) - ℓ_i(θ)``, the chain rule),

    p(y_i | y_-i) = E_{p(θ | y_-i)} p(y_i | y_-i, θ)
                  ≈ Σ_l w̃_il p(y_i | y_-i, θ_l) / Σ_l w̃_il,
    log w_il = ℓ(θ_l) - ℓ_i(θ_l) - log q(θ_l),

the self-normalised importance-sampling estimate, with ``w̃`` the Pareto-smoothed weights
(:func:`arviz.psislw`; Vehtari et al. 2024). Equivalently ``p(y_i | y_-i) = Z / Z_-i``, the
ratio of the normalising constants of the posteriors with and without ``i``, each estimated
with the same draws: the numerator's weights target the full posterior, the denominator's the
posterior without ``i``. A point is trusted where the larger of the two smoothings' ``k`` is at
most :data:`IMPORTANCE_K` (0.7, the same bound as PSIS-LOO's).

An influential transition (a gross outlier) moves ``p(θ | y_-i)`` away from the full
posterior, beyond the shared proposal's reach. Such a point gets proposals of its own (up to
:data:`MAX_ADAPTATIONS`): an equal mixture of the shared t and a t fitted to the moments of
the point's weights under the previous proposal (adaptive importance sampling with a
deterministic mixture; Cappé et al. 2004, Owen & Zhou 2000), so that both constants stay
covered. A point that still fails is left to the MCMC refit. The cost is ``L`` evaluations of
the factorisation shared by all points, plus ``L`` per adaptation with one extra triangular
solve (:func:`~bayes_gpdm.inference.ensemble.loo_fold_terms`): 30-60 s for the nine and seven
points of the five bundled walks (191 transitions, 2 loaded cores), against 26 minutes of
MCMC refits. On those points the MCMC refits' ``log mean p(y_i | y_-i, θ)`` was lower by up to
18 nats for the grossest outliers: a log-mean-exp over draws is biased low when the integrand
lives in the tail of ``p(θ | y_-i)``, which the mixture's full-posterior half covers.

Only exact-GP transition sets are handled (a FITC set's leave-one-out conditional differs from
the exact one); :func:`importance_loo` says so with an error and the caller refits by MCMC.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from scipy.special import logsumexp
from scipy.stats import multivariate_t

from ..dynamics.gp import DEFAULT_JITTER
from ..dynamics.theta import stack_states
from ..errors import BayesGPDMError
from .comparison import loo_pointwise_switched, pointwise_over_draws
from .ensemble import batched_log_density, gpdm_log_posterior, loo_fold_terms
from .priors import LogNormalPrior

#: Proposal draws shared by every point (PSIS's ``k`` threshold is 0.7 from 2,154 draws on).
NUM_PROPOSALS = 4000
#: Degrees of freedom of the Student-t proposal: tails heavier than any Gaussian-like posterior,
#: so the weights stay bounded, and a variance ``df / (df - 2) = 2`` times the draws'.
PROPOSAL_DF = 4.0
#: Largest Pareto ``k`` at which a point's importance-sampling estimate is trusted.
IMPORTANCE_K = 0.7
#: Most proposals of its own per point (:func:`importance_loo`).
MAX_ADAPTATIONS = 4


@dataclass(frozen=True)
class ImportanceLOO:
    """Importance-sampled leave-one-out densities of some transitions.

    Attributes:
        points: the transitions (state-major order).
        elpd: ``(len(points),)`` estimates of ``log p(y_i | y_-i)`` (nats).
        pareto_k: ``(len(points),)`` the larger Pareto ``k`` of each point's two weight sets,
            ``w_i`` (the posterior without ``i``) and ``w_i p(y_i | y_-i, θ)`` (the integrand;
            Vehtari et al. 2024, sec. 3, for PSIS of an expectation).
        adaptations: ``(len(points),)`` proposals refitted to the point's own weights before
            its final estimate (0: the shared proposal sufficed).
        num_proposals: proposal draws per proposal.
    """

    points: tuple[int, ...]
    elpd: np.ndarray
    pareto_k: np.ndarray
    adaptations: np.ndarray
    num_proposals: int

    @property
    def reliable(self) -> np.ndarray:
        """``(len(points),)`` booleans: the point's estimate can be used."""
        return self.pareto_k <= IMPORTANCE_K


def student_t_proposal(
    draws: np.ndarray, df: float = PROPOSAL_DF, weights: np.ndarray | None = None
) -> multivariate_t:
    """The proposal ``q``: a multivariate t with the draws' mean as location and their
    covariance as shape (``draws (num_draws, dim)``, flat θ coordinates; ``weights``: normalised
    importance weights of the draws, for the moments of the distribution they target).
    """
    draws = np.asarray(draws, dtype=np.float64)
    if draws.ndim != 2 or draws.shape[0] <= draws.shape[1]:
        raise BayesGPDMError(
            f"the proposal needs more draws than dimensions, got draws of shape {draws.shape}"
        )
    w = None if weights is None else np.asarray(weights, dtype=np.float64)
    cov = np.atleast_2d(np.cov(draws, rowvar=False, aweights=w))
    cov = cov + 1e-12 * np.trace(cov) / len(cov) * np.eye(len(cov))  # a degenerate draw set
    return multivariate_t(loc=np.average(draws, axis=0, weights=w), shape=cov, df=df)


def smoothed_log_weights(log_weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`arviz.psislw` over the last axis: normalised smoothed log weights and ``k``."""
    import arviz as az

    lw, k = az.psislw(np.asarray(log_weights, dtype=np.float64), reff=1.0)
    return np.asarray(lw), np.atleast_1d(np.asarray(k, dtype=np.float64))


def importance_loo(
    draws: np.ndarray,
    unravel: Callable,
    per_state: Sequence[tuple[np.ndarray, np.ndarray]],
    points: Sequence[int],
    *,
    priors: Mapping[str, LogNormalPrior] | Sequence[Mapping[str, LogNormalPrior]],
    seed,
    fixed: Mapping[str, float] | None = None,
    jitter: float = DEFAULT_JITTER,
    inducing: Sequence | None = None,
    num_proposals: int = NUM_PROPOSALS,
    df: float = PROPOSAL_DF,
    max_adaptations: int = MAX_ADAPTATIONS,
) -> ImportanceLOO:
    """``log p(y_i | y_-i)`` of ``points`` by importance sampling (module docstring).

    The shared proposal is fitted to the full posterior's draws. A point whose ``k`` exceeds
    :data:`IMPORTANCE_K` under it gets up to ``max_adaptations`` proposals of its own, each a
    t fitted to the moments of the previous proposal's smoothed weights for that point (adaptive
    importance sampling; Cappé et al. 2004): an influential transition moves ``p(θ | y_-i)``
    away from the full posterior, and the proposal follows it. The last proposal's draws give
    the estimate and its ``k``.

    Args:
        draws: the full posterior's flat draws ``(num_draws, dim)`` (they set the proposal).
        unravel: flat ``(dim,)`` vector -> θ pytree (:attr:`EnsembleResult.unravel`).
        per_state: ``[(X_s, Y_s), ...]`` the model's transition sets (exact GP).
        points: transitions in state-major order
            (:func:`~bayes_gpdm.inference.comparison.loo_pointwise_switched`).
        priors: the prior of the free θ entries, as sampled: one mapping, or one per state
            (stacked, as :func:`~bayes_gpdm.inference.ensemble.sample_switched` does).
        seed: anything :func:`numpy.random.default_rng` takes (the proposals' draws).
        fixed: θ entries held fixed during sampling.
        jitter: absolute diagonal jitter, as in the likelihood.
        inducing: the sampler's inducing sets; any FITC set is an error (module docstring).
        num_proposals: ``L``, draws per proposal.
        df: the t proposals' degrees of freedom.
        max_adaptations: most proposals of its own per point.
    """
    if inducing is not None and any(U is not None for U in inducing):
        raise BayesGPDMError("importance-sampled LOO handles exact-GP transition sets only")
    data = tuple((np.asarray(X, np.float64), np.asarray(Y, np.float64)) for X, Y in per_state)
    n = sum(len(X) for X, _ in data)
    points = tuple(int(i) for i in points)
    if not points or any(not 0 <= i < n for i in points):
        raise BayesGPDMError(f"points must be transitions 0..{n - 1}; got {list(points)}")
    if not isinstance(priors, Mapping):
        priors = stack_states(list(priors))
    rng = np.random.default_rng(seed)
    fixed = {k: np.float64(v) for k, v in (fixed or {}).items()}
    shared, one_fold = _evaluators(unravel, np.shape(draws)[1], data, priors, fixed, float(jitter))
    q = student_t_proposal(draws, df)
    x = _rvs(q, rng, int(num_proposals))
    log_post, loo = shared(x)
    log_q = q.logpdf(x)
    elpd, k = np.empty(len(points)), np.empty(len(points))
    adapted = np.zeros(len(points), dtype=np.int64)
    half = max(int(num_proposals) // 2, q.dim + 2)
    for j, i in enumerate(points):
        elpd[j], k[j], w = _estimate(log_post, loo[:, i], log_q)
        xi = x
        while k[j] > IMPORTANCE_K and adapted[j] < max_adaptations:
            # half the draws from the full posterior's t, half from one fitted to this
            # point's weights: the integrand's weights target the first, the posterior
            # without i the second, and the mixture covers both (deterministic mixture)
            qi = student_t_proposal(xi, df, weights=w)
            xi = np.concatenate([_rvs(q, rng, half), _rvs(qi, rng, half)])
            lq = np.logaddexp(q.logpdf(xi), qi.logpdf(xi)) - np.log(2.0)
            lp, ll = one_fold(xi, i)
            elpd[j], k[j], w = _estimate(lp, ll, lq)
            adapted[j] += 1
    return ImportanceLOO(points, elpd, k, adapted, int(num_proposals))


def _rvs(q: multivariate_t, rng, num: int) -> np.ndarray:
    """``num`` draws of ``q``, ``(num, dim)``."""
    return np.asarray(q.rvs(size=num, random_state=rng), dtype=np.float64).reshape(num, q.dim)


def _estimate(log_post, loo_i, log_q) -> tuple[float, float, np.ndarray]:
    """``log p(y_i | y_-i)``, its ``k`` and the normalised weights of ``p(θ | y_-i)``; draws of
    non-finite density keep zero weight.
    """
    finite = np.isfinite(log_post) & np.isfinite(loo_i)
    if finite.sum() < 2:
        return np.nan, np.inf, np.full(len(log_post), 1.0 / len(log_post))
    lw_fold = log_post[finite] - loo_i[finite] - log_q[finite]  # no inf - inf off the mask
    lw, k_fold = smoothed_log_weights(lw_fold)
    _, k_int = smoothed_log_weights(lw_fold + loo_i[finite])  # the integrand's weights
    w = np.zeros(len(log_post))
    w[finite] = np.exp(lw)
    return float(logsumexp(lw + loo_i[finite])), float(max(k_fold[0], k_int[0])), w


def _evaluators(unravel, dim: int, data, priors, fixed, jitter: float):
    """Two functions of flat θ draws ``x (L, dim)``: ``shared(x) -> (ℓ (L,), every ℓ_i (L, n))``
    and ``one_fold(x, i) -> (ℓ (L,), ℓ_i (L,))`` (one extra triangular solve per draw,
    :func:`~bayes_gpdm.inference.ensemble.loo_fold_terms`).
    """
    template = unravel(np.zeros(dim))
    leaves, treedef = jax.tree_util.tree_flatten(template)
    batched = batched_log_density(
        _log_posterior(jitter), treedef, tuple(np.shape(v) for v in leaves)
    )

    def shared(x):
        log_post = np.asarray(batched(x, (data, priors, fixed)), dtype=np.float64)
        theta = jax.vmap(unravel)(x)
        theta = {
            **{k: np.broadcast_to(v, (len(x),) + np.shape(v)) for k, v in fixed.items()},
            **theta,
        }
        loo = pointwise_over_draws(loo_pointwise_switched, theta, data, draw_axes=1, jitter=jitter)
        return log_post, np.asarray(loo, dtype=np.float64)

    @jax.jit
    def terms(x, i, data, priors, fixed):
        return jax.vmap(
            lambda xx: loo_fold_terms(unravel(xx), i, data, priors, fixed, jitter)
        )(x)

    def one_fold(x, i):
        full, loo = terms(x, jnp.int32(i), data, priors, fixed)
        return np.asarray(full, dtype=np.float64), np.asarray(loo, dtype=np.float64)

    return shared, one_fold


@functools.cache
def _log_posterior(jitter: float) -> Callable:
    """``(θ, data, priors, fixed) -> ℓ(θ)`` with a static ``jitter``: one function object per
    value (as :func:`~bayes_gpdm.inference.ensemble.sample_loo_folds`' problems), so one
    compilation per shapes.
    """

    def log_posterior(theta, data, priors, fixed):
        return gpdm_log_posterior(theta, data, priors, fixed, jitter)

    return log_posterior


__all__ = [
    "IMPORTANCE_K",
    "MAX_ADAPTATIONS",
    "NUM_PROPOSALS",
    "PROPOSAL_DF",
    "ImportanceLOO",
    "importance_loo",
    "smoothed_log_weights",
    "student_t_proposal",
]
