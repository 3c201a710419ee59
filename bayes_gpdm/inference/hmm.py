"""The one-step predictive density of a sequence under a hidden Markov chain of states.

Both models whose states are hidden, the learned states (:mod:`~bayes_gpdm.inference.states`)
and the AR-HMM baseline (:mod:`~bayes_gpdm.inference.arhmm`), score a held-out latent trajectory
the same way: with ``e_tk = log p(z_{t+1} | z_t, s_t = k)`` each state's one-step density of
transition ``t`` and ``P`` the transition matrix of the states,

    ℓ_t = log p(z_{t+1} | z_1 .. z_t) = log Σ_k p(s_t = k | z_1 .. z_t) exp(e_tk),

the forward filter's predicted state probabilities (dynamax's
:func:`~dynamax.hidden_markov_model.hmm_filter`) times each state's density. The first state
is drawn from ``π``, by default the stationary distribution of ``P`` (:func:`stationary_
distribution`): a held-out clip starts anywhere in the motion. ``Σ_t ℓ_t = log p(z_2 .. z_T |
z_1)``, the sequential (prequential) score of the clip, in the units of the GP models'
``log p(z_{t+1} | z_t)``.

>>> import numpy as np
>>> P = np.array([[0.9, 0.1], [0.2, 0.8]])
>>> stationary_distribution(P).round(4).tolist()
[0.6667, 0.3333]
>>> e = np.log([[0.5, 0.1], [0.2, 0.4]])  # two transitions, two states
>>> ell = one_step_log_densities(e, P)
>>> round(float(np.exp(ell[0])), 4)  # 2/3 * 0.5 + 1/3 * 0.1
0.3667
"""

from __future__ import annotations

import numpy as np

from ..errors import BayesGPDMError


def stationary_distribution(P: np.ndarray) -> np.ndarray:
    """``π`` with ``π P = π``, ``Σ π = 1`` (the left eigenvector of eigenvalue 1)."""
    P = np.asarray(P, dtype=np.float64)
    K = P.shape[0]
    A = np.vstack([P.T - np.eye(K), np.ones((1, K))])
    rhs = np.append(np.zeros(K), 1.0)
    pi, *_ = np.linalg.lstsq(A, rhs, rcond=None)
    pi = np.clip(pi, 0, None)
    return pi / pi.sum()


def dynamax_hmm():
    """``dynamax.hidden_markov_model``, imported without dynamax's side effect on JAX.

    dynamax's ``__init__`` sets ``jax_default_matmul_precision`` to ``"float32"`` for the whole
    process (meant for TPUs and GPUs). That value is part of every JAX trace's cache key, so
    every program compiled before the import compiles again after it (a second report in one
    process recompiled all of its ~950 programs), and on a GPU it would lower the precision of
    every later matrix product. The value from before the import is put back.
    """
    import jax

    before = jax.config.jax_default_matmul_precision
    try:
        import dynamax.hidden_markov_model as hmm
    finally:
        jax.config.update("jax_default_matmul_precision", before)
    return hmm


def one_step_log_densities(
    log_emissions: np.ndarray, transition_matrix: np.ndarray, initial: np.ndarray | None = None
) -> np.ndarray:
    """``ℓ_t`` of every transition of one segment (the module docstring), ``(T,)``.

    Args:
        log_emissions: ``e_tk``, ``(T, K)``; ``-inf`` where a state gives the transition no
            density (a row of ``-inf`` gives ``ℓ_t = -inf``).
        transition_matrix: ``P (K, K)``, rows summing to one.
        initial: ``π (K,)``; default :func:`stationary_distribution` of ``P``.
    """
    import jax.numpy as jnp

    hmm_filter = dynamax_hmm().hmm_filter
    e = np.asarray(log_emissions, dtype=np.float64)
    P = np.asarray(transition_matrix, dtype=np.float64)
    if e.ndim != 2 or P.shape != (e.shape[1], e.shape[1]):
        raise BayesGPDMError(
            f"log_emissions must be (T, K) and the transition matrix (K, K); got {e.shape}, "
            f"{P.shape}"
        )
    pi = stationary_distribution(P) if initial is None else np.asarray(initial, np.float64)
    # the filter's predicted probabilities p(s_t | z_1 .. z_t), each row's best state shifted
    # to 0 so that the likelihoods dynamax exponentiates cannot underflow together; a row no
    # state explains scores -inf and leaves the belief over states as it was
    e = np.where(np.isnan(e), -np.inf, e)
    top = np.max(e, axis=1, initial=-np.inf)
    bad = ~np.isfinite(top)
    rel = np.where(bad[:, None], 0.0, e - np.where(bad, 0.0, top)[:, None])
    post = hmm_filter(jnp.asarray(pi), jnp.asarray(P), jnp.asarray(rel))
    predicted = np.asarray(post.predicted_probs)
    with np.errstate(divide="ignore"):
        ell = top + np.log(np.sum(predicted * np.exp(rel), axis=1))
    return np.where(bad, -np.inf, ell)


__all__ = ["dynamax_hmm", "one_step_log_densities", "stationary_distribution"]
