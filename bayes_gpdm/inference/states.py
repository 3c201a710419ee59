"""Switching states without labels: the switched GPDM with the labels ``s`` among the unknowns.

The model (issue 13; the source paper's future work). Training data are latent trajectories,
one per segment (clip); transition ``t`` is ``x_t = z_t -> y_t = z_{t+1}`` (or the difference
``z_{t+1} - z_t``) within a segment, never across two, numbered ``t = 0 .. T-1`` over the
segments in order. Each transition has a state ``s_t ∈ {0 .. K-1}``: the state of its source
frame, as in the supervised switched model (:func:`~bayes_gpdm.switching.model.
state_transitions`), so that given ``s`` the likelihood is exactly the switched GPDM's::

    p(Z | s, θ)   = Π_k N(Y_k | 0, K_θk(X_k))      (columns independent; an empty state gives 1)
    P_k           ~ Dirichlet(α 1 + κ e_k)          (row k of the transition matrix, sticky)
    s_first       ~ Uniform{0 .. K-1}               (the chain restarts in every segment)
    s_{t+1} | s_t ~ Categorical(P_{s_t})            (within a segment)
    log θ_j       ~ Normal(mean_j, sd_j²)           (:mod:`~bayes_gpdm.inference.priors`)

with ``X_k, Y_k`` the transitions with ``s_t = k`` and ``K_θ = k_θ(X, X) + (noise + jitter) I``
the GPDM kernel's Gram matrix (:func:`~bayes_gpdm.dynamics.kernels.gpdm_kernel`, the same
jitter). θ is shared by the states (leaves ``()``) or one per state (leaves ``(num_states,)``,
:mod:`bayes_gpdm.dynamics.theta`; each state gets the same prior, so the model is exchangeable
in the state names).

``P`` is integrated out (collapsed): with ``n_kj`` the transitions ``k -> j`` of ``s`` within
segments, ``β_k = α 1 + κ e_k`` and ``B`` the multivariate beta function (Dirichlet-multinomial)::

    log p(s) = Σ_k [log B(β_k + n_k) - log B(β_k)] - num_segments · log K.

A draw of ``P`` is made after every sweep from its exact conditional
``P_k | s ~ Dirichlet(β_k + n_k)``, so ``(s, θ, P)`` are joint posterior draws.

The sampler is :func:`~bayes_gpdm.inference.state_sampler.sample_states`; state names are not
identified (the posterior is invariant to permuting them), so compare chains and draws after
:func:`~bayes_gpdm.inference.state_labels.align_states`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg.lapack import dpotrf, dtrtrs

from ..dynamics.gp import DEFAULT_JITTER
from ..dynamics.kernels import GPDM_PARAMS, LOG_BOUND
from ..dynamics.model import initial_gpdm_theta, stack_transitions
from ..errors import BayesGPDMError
from .priors import default_priors

#: Default Dirichlet concentration ``α`` of every entry of a transition-matrix row.
DEFAULT_ALPHA = 1.0
#: Default extra mass ``κ`` on staying: the prior mean of ``P_kk`` is ``(α + κ)/(K α + κ)``,
#: 0.92 for two states and 0.85 for three (mean runs of about 12 and 7 transitions: contact
#: phases last several frames, not one), while ``κ = 10`` is still weak next to the counts of
#: a few dozen transitions.
DEFAULT_KAPPA = 10.0
#: ``log 2π``.
LOG_2PI = math.log(2.0 * math.pi)


# --------------------------------------------------------------------------- the model


@dataclass(frozen=True)
class StatesProblem:
    """The data and fixed settings of the unsupervised switched GPDM (build with
    :func:`states_problem`).

    Attributes:
        X: transition sources ``Z₋``, ``(num_transitions, latent_dim)``.
        Y: targets ``Z₊`` (or differences), ``(num_transitions, latent_dim)``.
        segment_lengths: transitions of each segment, in order (they sum to ``T``).
        prev: the previous transition of the same segment, ``-1`` at a segment's start, ``(T,)``.
        next: the next transition of the same segment, ``-1`` at a segment's end, ``(T,)``.
        num_states: ``K``.
        alpha: Dirichlet concentration ``α``.
        kappa: stickiness ``κ``.
        shared: one θ for every state (else one per state).
        prior_mean: per name, the prior mean of the log hyperparameter, ``(num_states,)``.
        prior_sd: per name, its prior sd, ``(num_states,)``.
        jitter: absolute jitter of every Gram matrix (:mod:`bayes_gpdm.dynamics.gp`).
    """

    X: np.ndarray
    Y: np.ndarray
    segment_lengths: tuple[int, ...]
    prev: np.ndarray
    next: np.ndarray
    num_states: int
    alpha: float
    kappa: float
    shared: bool
    prior_mean: Mapping[str, np.ndarray]
    prior_sd: Mapping[str, np.ndarray]
    jitter: float

    @property
    def num_transitions(self) -> int:
        return int(self.X.shape[0])

    @property
    def beta(self) -> np.ndarray:
        """The Dirichlet parameters ``β_k = α 1 + κ e_k`` of the rows, ``(K, K)``."""
        return self.alpha + self.kappa * np.eye(self.num_states)


def states_problem(
    Z_segments: Sequence[np.ndarray],
    num_states: int,
    *,
    priors: Mapping[str, Any] | None = None,
    alpha: float = DEFAULT_ALPHA,
    kappa: float = DEFAULT_KAPPA,
    share_hyperparameters: bool = True,
    difference: bool = False,
    jitter: float = DEFAULT_JITTER,
) -> StatesProblem:
    """The unsupervised switched GPDM of latent segments (see the module docstring).

    Args:
        Z_segments: one latent trajectory ``(num_frames_i, latent_dim)`` per segment (clip); a
            cyclic clip should be closed first (:func:`~bayes_gpdm.dynamics.model.close_cycles`).
            Segments of one frame have no transition and are skipped.
        num_states: ``K ≥ 1``.
        priors: a :class:`~bayes_gpdm.inference.priors.LogNormalPrior` per name of
            :data:`~bayes_gpdm.dynamics.kernels.GPDM_PARAMS` (scalar, for every state, or with
            ``(num_states,)`` leaves); default :func:`~bayes_gpdm.inference.priors.
            default_priors` of all transitions (the states are unknown, so each state's prior is
            the pooled one).
        alpha: ``α > 0``.
        kappa: ``κ ≥ 0``.
        share_hyperparameters: one θ for all states (default) or one per state.
        difference: targets are ``z_{t+1} - z_t``.
        jitter: absolute jitter.
    """
    if num_states < 1:
        raise BayesGPDMError(f"num_states must be >= 1, got {num_states}")
    if not (alpha > 0 and kappa >= 0):
        raise BayesGPDMError(f"need alpha > 0 and kappa >= 0, got {alpha}, {kappa}")
    segs = [np.asarray(z, dtype=np.float64) for z in Z_segments]
    segs = [z for z in segs if z.shape[0] >= 2]
    X, Y = stack_transitions(segs, difference=difference)
    lengths = tuple(int(z.shape[0] - 1) for z in segs)
    T = X.shape[0]
    ends = np.cumsum(lengths)
    starts = ends - np.asarray(lengths)
    prev = np.arange(T) - 1
    nxt = np.arange(T) + 1
    prev[starts] = -1
    nxt[ends - 1] = -1
    if priors is None:
        priors = default_priors(X, Y)
    mean, sd = {}, {}
    for name in GPDM_PARAMS:
        p = priors[name]
        mean[name] = np.broadcast_to(np.asarray(p.mean, dtype=np.float64), (num_states,)).copy()
        sd[name] = np.broadcast_to(np.asarray(p.sd, dtype=np.float64), (num_states,)).copy()
    if share_hyperparameters and any(np.ptp(m) > 0 for m in (*mean.values(), *sd.values())):
        raise BayesGPDMError("a shared θ takes one prior per name, not one per state")
    return StatesProblem(
        X, Y, lengths, prev, nxt, int(num_states), float(alpha), float(kappa),
        bool(share_hyperparameters), mean, sd, float(jitter),
    )  # fmt: skip


def pairwise(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``|x_i - x_j|²`` and ``x_i · x_j``, ``(T, T)`` each."""
    G = X @ X.T
    sq = np.diag(G)
    return np.maximum(sq[:, None] + sq[None, :] - 2.0 * G, 0.0), G


def in_support(theta_k: Mapping[str, float]) -> bool:
    return all(math.isfinite(v) and abs(v) <= LOG_BOUND for v in theta_k.values())


def gram_matrix(D, G, theta_k, jitter) -> np.ndarray | None:
    """GPDM Gram matrix of every transition (``None`` outside θ's support), as
    :func:`~bayes_gpdm.dynamics.kernels.gpdm_kernel` + jitter:
    ``a_rbf exp(-D / (2 l²)) + a_lin G + (noise + jitter) I``.
    """
    if not in_support(theta_k):
        return None
    K = kernel_values(D, G, theta_k)
    K.flat[:: K.shape[0] + 1] += math.exp(theta_k["log_noise_variance"]) + jitter
    return K


def kernel_values(D, G, theta_k) -> np.ndarray:
    """``a_rbf exp(-D / (2 l²)) + a_lin G``: the GPDM kernel without its white noise, from
    squared distances ``D`` and inner products ``G`` of any two point sets.
    """
    K = math.exp(theta_k["log_rbf_variance"]) * np.exp(
        -0.5 * D * math.exp(-2.0 * theta_k["log_lengthscale"])
    )
    return K + math.exp(theta_k["log_linear_variance"]) * G


def state_theta(theta: Mapping[str, Any], k: int) -> dict[str, float]:
    """State ``k``'s log hyperparameters as floats (a leaf of one value is shared)."""
    out = {}
    for n in GPDM_PARAMS:
        v = theta[n]
        out[n] = float(v[k] if getattr(v, "ndim", 0) and v.shape[0] > 1 else np.ravel(v)[0])
    return out


def set_log_likelihood(K: np.ndarray, Y: np.ndarray) -> float:
    """``Σ_j log N(Y[:, j] | 0, K)`` by Cholesky (``-inf`` when it fails; ``0`` for no rows)."""
    n, d = Y.shape
    if n == 0:
        return 0.0
    L, info = dpotrf(K, lower=1, clean=1)
    if info != 0:
        return -math.inf
    W, _ = dtrtrs(L, Y, lower=1)  # L⁻¹ Y
    value = -d * float(np.log(L.diagonal()).sum()) - 0.5 * float((W * W).sum())
    value -= 0.5 * n * d * LOG_2PI
    return value if math.isfinite(value) else -math.inf


def cross_gram(Xtest: np.ndarray, X: np.ndarray, theta_k: Mapping[str, float]) -> np.ndarray:
    """``k(x*_i, x_j)`` of the GPDM kernel without its white noise, ``(num_test, T)``."""
    G = Xtest @ X.T
    D = np.maximum(np.sum(Xtest**2, 1)[:, None] + np.sum(X**2, 1)[None, :] - 2.0 * G, 0.0)
    return kernel_values(D, G, theta_k)


def state_predictive(
    problem: StatesProblem,
    s: np.ndarray,
    theta: Mapping[str, Any],
    Xtest: np.ndarray,
    *,
    difference: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Every state's one-step predictive at test inputs, given the labels ``s`` and ``θ``.

    State ``k``'s GP conditioned on its transitions (``s_t = k``), as
    :func:`~bayes_gpdm.dynamics.gp.predict` with ``include_noise=True``:
    ``μ_k(x*) = k(x*, X_k) K_k⁻¹ Y_k`` (plus ``x*`` for difference targets, so the mean is a
    next point) and ``σ²_k(x*) = k(x*, x*) - k(x*, X_k) K_k⁻¹ k(X_k, x*) + noise + jitter``. A
    state without transitions gives its prior predictive (mean ``0``, or ``x*``); a failed
    factorisation, or θ outside its support, gives NaN.

    Args:
        problem: the model (its transitions and jitter).
        s: labels of the transitions ``(T,)``.
        theta: one draw's θ (leaves ``()`` shared or ``(num_states,)``).
        Xtest: test inputs ``(num_test, latent_dim)``.
        difference: the problem's targets are differences ``z_{t+1} - z_t``.

    Returns:
        ``(mean (K, num_test, d), variance (K, num_test))``.
    """
    s = np.asarray(s)
    Xtest = np.atleast_2d(np.asarray(Xtest, dtype=np.float64))
    K_states, n, d = problem.num_states, Xtest.shape[0], problem.Y.shape[1]
    mean = np.full((K_states, n, d), np.nan)
    var = np.full((K_states, n), np.nan)
    for k in range(K_states):
        th = state_theta(theta, k)
        if not in_support(th):
            continue
        idx = np.flatnonzero(s == k)
        Ks = cross_gram(Xtest, problem.X[idx], th)
        prior = math.exp(th["log_rbf_variance"]) + math.exp(th["log_linear_variance"]) * np.sum(
            Xtest**2, axis=1
        )  # k(x*, x*)
        m, v = np.zeros((n, d)), prior
        if idx.size:
            gram = gram_matrix(*pairwise(problem.X[idx]), th, problem.jitter)
            L, info = dpotrf(gram, lower=1, clean=1)
            if info != 0:
                continue
            A, _ = dtrtrs(L, problem.Y[idx], lower=1)  # L⁻¹ Y_k
            V, _ = dtrtrs(L, Ks.T, lower=1)  # L⁻¹ k(X_k, x*)
            m, v = V.T @ A, prior - np.sum(V * V, axis=0)
        noise = math.exp(th["log_noise_variance"]) + problem.jitter
        mean[k] = m + (Xtest if difference else 0.0)
        var[k] = np.maximum(v, 0.0) + noise
    return mean, var


def transition_counts(problem: StatesProblem, s: np.ndarray) -> np.ndarray:
    """``n_kj``: transitions ``k -> j`` of ``s`` within segments, ``(K, K)`` integers."""
    s = np.asarray(s)
    K = problem.num_states
    src = np.flatnonzero(problem.next >= 0)
    return np.bincount(s[src] * K + s[src + 1], minlength=K * K).reshape(K, K)


def log_dirichlet_multinomial(n: np.ndarray, beta: np.ndarray) -> float:
    """``Σ_k log B(β_k + n_k) - log B(β_k)``, the collapsed Markov prior without the start
    (scalar ``lgamma`` over the ``K²`` cells: faster than array calls for a few states).
    """
    lg = math.lgamma
    value = 0.0
    for nk, bk in zip(n.tolist(), beta.tolist(), strict=True):
        value += lg(sum(bk)) - lg(sum(bk) + sum(nk))
        value += sum(lg(b + c) - lg(b) for b, c in zip(bk, nk, strict=True))
    return value


def log_markov_prior(problem: StatesProblem, s: np.ndarray) -> float:
    """``log p(s)`` with ``P`` integrated out (the module docstring's Dirichlet-multinomial).

    With ``α = 1, κ = 0`` and one segment ``s = (0, 0, 1)``: the start ``1/2``, then ``0 -> 0``
    with ``(β_00 + 0) / (Σβ_0 + 0) = 1/2`` and ``0 -> 1`` with ``(β_01 + 0) / (Σβ_0 + 1) = 1/3``:

    >>> import numpy as np
    >>> prob = states_problem([np.arange(8.0).reshape(4, 2)], 2, kappa=0.0)
    >>> round(float(np.exp(log_markov_prior(prob, np.array([0, 0, 1])))), 12)  # 1/12
    0.083333333333
    """
    start = len(problem.segment_lengths) * math.log(problem.num_states)
    return log_dirichlet_multinomial(transition_counts(problem, s), problem.beta) - start


def log_theta_prior(problem: StatesProblem, theta: Mapping[str, Any]) -> float:
    """``Σ_j log N(log θ_j | mean_j, sd_j²)``, once for a shared θ, per state otherwise."""
    total = 0.0
    for name in GPDM_PARAMS:
        v = np.asarray(theta[name], dtype=np.float64)
        m, sd = (problem.prior_mean[name], problem.prior_sd[name])
        if problem.shared:
            m, sd = m[:1], sd[:1]
        u = (np.ravel(v) - m) / sd
        total += float(np.sum(-0.5 * u * u - np.log(sd) - 0.5 * LOG_2PI))
    return total


def log_likelihood(problem: StatesProblem, s: np.ndarray, theta: Mapping[str, Any]) -> float:
    """``log p(Z | s, θ) = Σ_k log N(Y_k | 0, K_θk(X_k))``, each state refactorised."""
    s = np.asarray(s)
    D, G = pairwise(problem.X)
    total = 0.0
    for k in range(problem.num_states):
        K = gram_matrix(D, G, state_theta(theta, k), problem.jitter)
        if K is None:
            return -math.inf
        idx = np.flatnonzero(s == k)
        total += set_log_likelihood(K[np.ix_(idx, idx)], problem.Y[idx])
    return total


def log_joint(problem: StatesProblem, s: np.ndarray, theta: Mapping[str, Any]) -> float:
    """``log p(Z | s, θ) + log p(s) + log p(θ)`` (``P`` integrated out)."""
    return (
        log_likelihood(problem, s, theta)
        + log_markov_prior(problem, s)
        + log_theta_prior(problem, theta)
    )


def initial_theta(problem: StatesProblem) -> dict[str, float]:
    """The data-driven θ of all transitions (:func:`~bayes_gpdm.dynamics.model.
    initial_gpdm_theta`), a start for :func:`sample_states`.
    """
    return {n: float(v) for n, v in initial_gpdm_theta(problem.X, problem.Y).items()}


__all__ = [
    "DEFAULT_ALPHA",
    "DEFAULT_KAPPA",
    "LOG_2PI",
    "StatesProblem",
    "cross_gram",
    "gram_matrix",
    "in_support",
    "initial_theta",
    "kernel_values",
    "log_dirichlet_multinomial",
    "log_joint",
    "log_likelihood",
    "log_markov_prior",
    "log_theta_prior",
    "pairwise",
    "set_log_likelihood",
    "state_predictive",
    "state_theta",
    "states_problem",
    "transition_counts",
]
