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

The sampler (:func:`sample_states`), one sweep of several exact MCMC kernels, each leaving
``p(s, θ | Z)`` invariant (so does their composition):

1. **single-site Gibbs** over ``s_t``, in order: ``p(s_t = k | s_{-t}, θ, Z)`` ∝
   ``p(s_{-t}, s_t = k)`` times the change of the two states' GP marginal likelihoods when
   transition ``t`` leaves its state ``a`` and joins ``k``, in closed form from each state's
   current inverse Gram matrix: leaving is the leave-one-out density
   ``log p(y_t | Y_{a∖t}) = Σ_j log N(y_tj | y_tj - [K⁻¹Y]_tj / [K⁻¹]_tt, 1 / [K⁻¹]_tt)``, joining
   the GP predictive ``log p(y_t | Y_k) = Σ_j log N(y_tj | μ_k(x_t), σ²_k(x_t) + noise)``
   (both are exact identities of the Gaussian, checked against a full refactorisation in the
   tests). A state whose set changed is refactorised (``n ≲ 40``: a Cholesky is microseconds;
   numpy beats a JAX dispatch for these tiny sequential updates).
2. **block moves** (Metropolis-Hastings), which single sites cannot make (a run of frames moving
   together from one state to another passes through configurations of low density):

   * *block proposal*: an interval ``I`` of ``1 .. BLOCK_MAX`` consecutive transitions of one
     segment, chosen independently of ``s``; its labels are replaced by a configuration ``c``
     drawn from a fixed distribution ``q`` (a constant run with probability ``(1-ε)/2``, two
     runs ``k₁^j k₂^{m-j}`` with ``(1-ε)/2``, uniform over ``K^m`` with ``ε``), accepted with
     ``min(1, π(s') q(s_I) / (π(s) q(c)))`` (an independence proposal on the block). These
     merge, split, relabel and shift runs;
   * *boundary shift*: one of the ``B(s)`` boundaries between runs (uniformly) moves by
     ``δ ∈ ±{1 .. SHIFT_MAX}`` (uniformly), only when the shrinking run keeps at least one
     transition; the boundaries keep their number and order, so the reverse move has the same
     probability ``1 / (2 SHIFT_MAX B(s))`` and the acceptance is ``min(1, π(s') / π(s))``.
3. **θ | s, Z**: univariate slice sampling with stepping out and shrinkage (Neal 2003) on each
   log hyperparameter in turn (each state's in turn when per state), with a fixed initial width:
   no tuning, so the chain is one homogeneous Markov chain from the first sweep on and warm-up
   is only discarded. (An emcee ensemble would not be valid here: each walker would carry its
   own ``s``, and the stretch move's proposal density assumes the walkers share one target.)

Chains are independent (their own seed, their own random start of ``s``); state names are not
identified (the posterior is invariant to permuting them), so compare chains and draws after
:func:`~bayes_gpdm.inference.state_labels.align_states`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg.lapack import dpotrf, dtrtri, dtrtrs

from ..dynamics.gp import DEFAULT_JITTER
from ..dynamics.kernels import GPDM_PARAMS, LOG_BOUND
from ..dynamics.model import initial_gpdm_theta, stack_transitions
from ..errors import BayesGPDMError
from .priors import default_priors

#: Default Dirichlet concentration ``α`` of every entry of a transition-matrix row.
DEFAULT_ALPHA = 1.0
#: Default extra mass ``κ`` on staying: the prior mean of ``P_kk`` is ``(α + κ)/(K α + κ)``,
#: 0.92 for two states and 0.85 for three (mean runs of about 12 and 7 transitions; a contact
#: phase of the bundled walk lasts about 10 frames), while ``κ = 10`` is still weak next to the
#: counts of a few dozen transitions.
DEFAULT_KAPPA = 10.0
#: Longest interval of a block proposal (transitions).
BLOCK_MAX = 8
#: Largest shift of a boundary move (transitions).
SHIFT_MAX = 3
#: Weight ``ε`` of the uniform component of the block proposal (keeps ``q > 0`` everywhere).
BLOCK_UNIFORM = 0.1
#: Default replicas of the parallel-tempering ladder (likelihood powers 1, 1/2, 1/4, 1/8).
#: Measured on two clips of 20 transitions simulated from two rotations (a turning point whose
#: transitions both states explain: a mislabelling shared by the two clips is a local mode that
#: single-clip moves cannot leave): of 16 untempered chains 5 stayed in it for 200 sweeps; with
#: 2 replicas every chain reached the true labels within 35 sweeps, with 4 within 4.
NUM_TEMPERATURES = 4
#: Initial width of the slice sampler's interval (log units of a hyperparameter).
SLICE_WIDTH = 1.0
#: Most stepping-out steps on each side, and most shrinkage steps, of one slice update.
SLICE_MAX_STEPS = 50

_LOG_2PI = math.log(2.0 * math.pi)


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


def _distances(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``|x_i - x_j|²`` and ``x_i · x_j``, ``(T, T)`` each."""
    G = X @ X.T
    sq = np.diag(G)
    return np.maximum(sq[:, None] + sq[None, :] - 2.0 * G, 0.0), G


def _in_support(theta_k: Mapping[str, float]) -> bool:
    return all(math.isfinite(v) and abs(v) <= LOG_BOUND for v in theta_k.values())


def _gram(D, G, theta_k, jitter) -> np.ndarray | None:
    """GPDM Gram matrix of every transition (``None`` outside θ's support), as
    :func:`~bayes_gpdm.dynamics.kernels.gpdm_kernel` + jitter:
    ``a_rbf exp(-D / (2 l²)) + a_lin G + (noise + jitter) I``.
    """
    if not _in_support(theta_k):
        return None
    K = math.exp(theta_k["log_rbf_variance"]) * np.exp(
        -0.5 * D * math.exp(-2.0 * theta_k["log_lengthscale"])
    )
    K += math.exp(theta_k["log_linear_variance"]) * G
    K.flat[:: K.shape[0] + 1] += math.exp(theta_k["log_noise_variance"]) + jitter
    return K


def _theta_k(theta: Mapping[str, Any], k: int) -> dict[str, float]:
    """State ``k``'s log hyperparameters as floats (a leaf of one value is shared)."""
    out = {}
    for n in GPDM_PARAMS:
        v = theta[n]
        out[n] = float(v[k] if getattr(v, "ndim", 0) and v.shape[0] > 1 else np.ravel(v)[0])
    return out


def _set_log_likelihood(K: np.ndarray, Y: np.ndarray) -> float:
    """``Σ_j log N(Y[:, j] | 0, K)`` by Cholesky (``-inf`` when it fails; ``0`` for no rows)."""
    n, d = Y.shape
    if n == 0:
        return 0.0
    L, info = dpotrf(K, lower=1, clean=1)
    if info != 0:
        return -math.inf
    W, _ = dtrtrs(L, Y, lower=1)  # L⁻¹ Y
    value = -d * float(np.log(L.diagonal()).sum()) - 0.5 * float((W * W).sum())
    value -= 0.5 * n * d * _LOG_2PI
    return value if math.isfinite(value) else -math.inf


def transition_counts(problem: StatesProblem, s: np.ndarray) -> np.ndarray:
    """``n_kj``: transitions ``k -> j`` of ``s`` within segments, ``(K, K)`` integers."""
    s = np.asarray(s)
    has_next = problem.next >= 0
    n = np.zeros((problem.num_states, problem.num_states), dtype=np.int64)
    np.add.at(n, (s[has_next], s[problem.next[has_next]]), 1)
    return n


def _log_dm(n: np.ndarray, beta: np.ndarray) -> float:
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
    """``log p(s)`` with ``P`` integrated out (the module docstring's Dirichlet-multinomial)."""
    start = len(problem.segment_lengths) * math.log(problem.num_states)
    return _log_dm(transition_counts(problem, s), problem.beta) - start


def log_theta_prior(problem: StatesProblem, theta: Mapping[str, Any]) -> float:
    """``Σ_j log N(log θ_j | mean_j, sd_j²)``, once for a shared θ, per state otherwise."""
    total = 0.0
    for name in GPDM_PARAMS:
        v = np.asarray(theta[name], dtype=np.float64)
        m, sd = (problem.prior_mean[name], problem.prior_sd[name])
        if problem.shared:
            m, sd = m[:1], sd[:1]
        u = (np.ravel(v) - m) / sd
        total += float(np.sum(-0.5 * u * u - np.log(sd) - 0.5 * _LOG_2PI))
    return total


def log_likelihood(problem: StatesProblem, s: np.ndarray, theta: Mapping[str, Any]) -> float:
    """``log p(Z | s, θ) = Σ_k log N(Y_k | 0, K_θk(X_k))``, each state refactorised."""
    s = np.asarray(s)
    D, G = _distances(problem.X)
    total = 0.0
    for k in range(problem.num_states):
        K = _gram(D, G, _theta_k(theta, k), problem.jitter)
        if K is None:
            return -math.inf
        idx = np.flatnonzero(s == k)
        total += _set_log_likelihood(K[np.ix_(idx, idx)], problem.Y[idx])
    return total


def log_joint(problem: StatesProblem, s: np.ndarray, theta: Mapping[str, Any]) -> float:
    """``log p(Z | s, θ) + log p(s) + log p(θ)`` (``P`` integrated out)."""
    return (
        log_likelihood(problem, s, theta)
        + log_markov_prior(problem, s)
        + log_theta_prior(problem, theta)
    )


# --------------------------------------------------------------------------- the sampler


class _StateSet:
    """One state's transitions and its GP's inverse Gram matrix, kept current."""

    __slots__ = ("idx", "Kinv", "A", "ll")

    def __init__(self, K: np.ndarray, Y: np.ndarray, idx: np.ndarray):
        self.idx = idx
        n, d = idx.size, Y.shape[1]
        if n == 0:
            self.Kinv, self.A, self.ll = np.zeros((0, 0)), np.zeros((0, d)), 0.0
            return
        Ys = Y[idx]
        L, info = dpotrf(K[np.ix_(idx, idx)], lower=1, clean=1)
        if info != 0:
            self.Kinv, self.A, self.ll = None, None, -math.inf
            return
        Linv, _ = dtrtri(L, lower=1)  # L⁻¹
        W = Linv @ Ys  # L⁻¹ Y
        self.Kinv = Linv.T @ Linv
        self.A = Linv.T @ W  # K⁻¹ Y
        ll = -d * float(np.log(L.diagonal()).sum()) - 0.5 * float((W * W).sum())
        ll -= 0.5 * n * d * _LOG_2PI
        self.ll = ll if math.isfinite(ll) else -math.inf


def leave_one_out(state: _StateSet, pos: int, d: int) -> float:
    """``log p(y_t | Y_{S∖t})`` of the transition at position ``pos`` of ``state``'s set:
    ``var = 1 / [K⁻¹]_tt``, residual ``[K⁻¹ Y]_t / [K⁻¹]_tt`` (Rasmussen & Williams eq. 5.12).
    """
    c = state.Kinv[pos, pos]
    a = state.A[pos]
    return -0.5 * d * (_LOG_2PI - math.log(c)) - 0.5 * float(a @ a) / c


def join_one(state: _StateSet, K: np.ndarray, Y: np.ndarray, t: int) -> float:
    """``log p(y_t | Y_S)``: the GP predictive of state ``S`` at ``x_t`` (with its noise),
    ``μ = k_St K_S⁻¹ Y_S``, ``σ² = K_tt - k_St K_S⁻¹ k_St`` (``K_tt`` includes noise + jitter).
    """
    d = Y.shape[1]
    if state.idx.size == 0:
        mu, var = 0.0, K[t, t]
    else:
        kv = K[state.idx, t]
        mu = kv @ state.A
        var = K[t, t] - kv @ (state.Kinv @ kv)
    if not var > 0:
        return -math.inf
    r = Y[t] - mu
    return -0.5 * d * (_LOG_2PI + math.log(var)) - 0.5 * float(r @ r) / var


class SamplerState:
    """The mutable state of one chain: labels, θ, Gram matrices, per-state sets and counts."""

    def __init__(self, problem: StatesProblem, s: np.ndarray, theta: dict, rng, power=1.0):
        self.p = problem
        self.power = float(power)  # β: the likelihood enters as p(Z | s, θ)^β
        self.rng = rng
        self.D, self.G = _distances(problem.X)
        ends = np.cumsum(problem.segment_lengths)
        lengths = np.asarray(problem.segment_lengths)
        self.seg_end = np.repeat(ends, lengths)  # one past the last transition of t's segment
        self.seg_start = np.repeat(ends - lengths, lengths)
        self.s = np.asarray(s, dtype=np.int64).copy()
        self.theta = {n: np.broadcast_to(np.asarray(theta[n], float), (problem.num_states,)).copy()
                      for n in GPDM_PARAMS}  # fmt: skip
        self.beta = problem.beta
        self.counts = transition_counts(problem, self.s)
        self.grams = self._grams(self.theta)
        if self.grams is None:
            raise BayesGPDMError("the initial θ is outside the support (|log θ| <= LOG_BOUND)")
        self.refresh_all()
        self.accepted = {"block": [0, 0], "flip": [0, 0], "shift": [0, 0]}

    # -- caches
    def _grams(self, theta) -> list[np.ndarray] | None:
        K = self.p.num_states
        if self.p.shared:
            g = _gram(self.D, self.G, _theta_k(theta, 0), self.p.jitter)
            return None if g is None else [g] * K
        out = [_gram(self.D, self.G, _theta_k(theta, k), self.p.jitter) for k in range(K)]
        return None if any(g is None for g in out) else out

    def refresh(self, k: int):
        self.sets[k] = _StateSet(self.grams[k], self.p.Y, np.flatnonzero(self.s == k))

    def refresh_all(self):
        self.sets = [None] * self.p.num_states
        for k in range(self.p.num_states):
            self.refresh(k)

    def log_likelihood(self) -> float:
        return float(sum(st.ll for st in self.sets))

    def log_prior_s(self, counts=None) -> float:
        return _log_dm(self.counts if counts is None else counts, self.beta)

    def log_posterior(self) -> float:
        start = len(self.p.segment_lengths) * math.log(self.p.num_states)
        return (
            self.log_likelihood() + self.log_prior_s() - start + log_theta_prior(self.p, self.theta)
        )

    # -- 1. single-site Gibbs
    def _relink(self, counts, t, old, new):
        """Counts with transition ``t``'s label changed from ``old`` to ``new`` (in place)."""
        pv, nx = self.p.prev[t], self.p.next[t]
        if pv >= 0:
            counts[self.s[pv], old] -= 1
            counts[self.s[pv], new] += 1
        if nx >= 0:
            counts[old, self.s[nx]] -= 1
            counts[new, self.s[nx]] += 1

    def _prior_weights(self, t: int, a: int) -> np.ndarray:
        """``log p(s_t = k | s_{-t})`` up to a constant, for every ``k``: with ``n⁻`` the counts
        without ``t``'s two links ``p -> s_t -> q``, the Dirichlet-multinomial chain rule
        ``(β_pk + n⁻_pk) (β_kq + n⁻_kq + [p = k = q]) / (Σβ_k + n⁻_k + [p = k])``
        (the factor ``1 / (Σβ_p + n⁻_p)`` is the same for every ``k``).
        """
        pv, nx = self.p.prev[t], self.p.next[t]
        nm = self.counts.copy()  # n⁻
        if pv >= 0:
            nm[self.s[pv], a] -= 1
        if nx >= 0:
            nm[a, self.s[nx]] -= 1
        w = np.zeros(self.p.num_states)
        same_as_p = np.zeros(self.p.num_states)
        if pv >= 0:
            p = self.s[pv]
            w += np.log(self.beta[p] + nm[p])
            same_as_p[p] = 1.0
        if nx >= 0:
            q = self.s[nx]
            stay = same_as_p * (np.arange(self.p.num_states) == q)
            w += np.log(self.beta[:, q] + nm[:, q] + stay)
            w -= np.log(self.beta.sum(1) + nm.sum(1) + same_as_p)
        return w

    def gibbs_sweep(self):
        K, d, Y = self.p.num_states, self.p.Y.shape[1], self.p.Y
        for t in range(self.p.num_transitions):
            a = int(self.s[t])
            st_a = self.sets[a]
            leave = leave_one_out(st_a, int(np.searchsorted(st_a.idx, t)), d)
            logw = self._prior_weights(t, a)
            for k in range(K):
                if k != a:
                    logw[k] += self.power * (join_one(self.sets[k], self.grams[k], Y, t) - leave)
            w = np.exp(logw - logw.max())
            k = min(int(np.searchsorted(np.cumsum(w), self.rng.random() * w.sum())), K - 1)
            if k != a:
                self._relink(self.counts, t, a, k)
                self.s[t] = k
                self.refresh(a)
                self.refresh(k)

    # -- 2. block moves
    def _propose_labels(self, s_new: np.ndarray, log_q_ratio: float, kind: str) -> None:
        """MH on ``s -> s_new`` with ``log q(s | s') - log q(s' | s) = log_q_ratio``."""
        changed = np.flatnonzero(s_new != self.s)
        if changed.size == 0:
            return  # proposed the current labels: not counted in the acceptance rate
        self.accepted[kind][1] += 1
        touched = np.union1d(self.s[changed], s_new[changed])
        new_ll = {}
        for k in touched:
            idx = np.flatnonzero(s_new == k)
            new_ll[k] = _set_log_likelihood(self.grams[k][np.ix_(idx, idx)], self.p.Y[idx])
        counts = transition_counts(self.p, s_new)
        delta = self.power * sum(new_ll[k] - self.sets[k].ll for k in touched)
        delta += self.log_prior_s(counts) - self.log_prior_s()
        if math.log(self.rng.random()) < delta + log_q_ratio:
            self.s = s_new
            self.counts = counts
            for k in touched:
                self.refresh(k)
            self.accepted[kind][0] += 1

    def _block_log_q(self, c: np.ndarray) -> float:
        """``log q(c)`` of the block proposal (module docstring)."""
        K, m = self.p.num_states, c.size
        if m == 1 or K == 1:
            return -m * math.log(K)
        runs = 1 + int(np.count_nonzero(np.diff(c)))
        q = BLOCK_UNIFORM * K ** (-m)
        if runs == 1:
            q += 0.5 * (1 - BLOCK_UNIFORM) / K
        elif runs == 2:
            q += 0.5 * (1 - BLOCK_UNIFORM) / ((m - 1) * K * (K - 1))
        return math.log(q)

    def block_move(self):
        """One block proposal: an interval of ``u``'s segment, new labels from ``q``."""
        K, T = self.p.num_states, self.p.num_transitions
        u = int(self.rng.integers(T))
        end = min(u + int(self.rng.integers(1, BLOCK_MAX + 1)), int(self.seg_end[u]))
        m = end - u
        r = self.rng.random()
        if m == 1 or r < BLOCK_UNIFORM:
            c = self.rng.integers(K, size=m)
        elif r < BLOCK_UNIFORM + 0.5 * (1 - BLOCK_UNIFORM):
            c = np.full(m, self.rng.integers(K))
        else:
            j = int(self.rng.integers(1, m))
            k1 = int(self.rng.integers(K))
            k2 = (k1 + 1 + int(self.rng.integers(K - 1))) % K
            c = np.concatenate([np.full(j, k1), np.full(m - j, k2)])
        s_new = self.s.copy()
        s_new[u:end] = c
        log_q_ratio = self._block_log_q(self.s[u:end]) - self._block_log_q(c)
        self._propose_labels(s_new, log_q_ratio, "block")

    def flip_move(self):
        """Two labels exchanged on an interval: symmetric (the same interval and pair undo it)."""
        K, T = self.p.num_states, self.p.num_transitions
        u = int(self.rng.integers(T))
        end = min(u + int(self.rng.integers(1, BLOCK_MAX + 1)), int(self.seg_end[u]))
        k1 = int(self.rng.integers(K))
        k2 = (k1 + 1 + int(self.rng.integers(K - 1))) % K
        s_new = self.s.copy()
        block = s_new[u:end]
        s_new[u:end] = np.where(block == k1, k2, np.where(block == k2, k1, block))
        self._propose_labels(s_new, 0.0, "flip")

    def shift_move(self):
        """One boundary shift (module docstring); a shift that would empty a run is rejected."""
        src = np.flatnonzero(self.p.next >= 0)
        bounds = src[self.s[src] != self.s[src + 1]]  # boundary between b and b + 1
        self.accepted["shift"][1] += 1
        if bounds.size == 0:
            return
        b = int(bounds[self.rng.integers(bounds.size)])
        m = int(self.rng.integers(1, SHIFT_MAX + 1))
        s_new = self.s.copy()
        if self.rng.random() < 0.5:  # right: b+1 .. b+m join the left run, b+m+1 stays
            lo, hi, keep = b + 1, b + m, b + m + 1
            ok = keep < self.seg_end[b] and np.all(self.s[lo : keep + 1] == self.s[b + 1])
            s_new[lo : hi + 1] = self.s[b]
        else:  # left: b-m+1 .. b join the right run, b-m stays
            lo, hi, keep = b - m + 1, b, b - m
            ok = keep >= self.seg_start[b] and np.all(self.s[keep : hi + 1] == self.s[b])
            s_new[lo : hi + 1] = self.s[b + 1]
        if not ok:
            return  # the shrinking run would vanish or the shift leaves the segment: stay
        self.accepted["shift"][1] -= 1  # counted in _propose_labels
        self._propose_labels(s_new, 0.0, "shift")

    # -- 3. θ | s by slice sampling
    def _theta_log_density(self, theta, states, subsets) -> float:
        """``Σ_{k ∈ states} log N(Y_k | 0, K_θk(X_k)) + log p(θ)`` (the terms that vary)."""
        lp = 0.0
        for name in GPDM_PARAMS:
            for k in states if not self.p.shared else (0,):
                u = (theta[name][k] - self.p.prior_mean[name][k]) / self.p.prior_sd[name][k]
                lp -= 0.5 * u * u
        ll = 0.0
        for k in states:
            D, G, Y = subsets[k]
            K = _gram(D, G, _theta_k(theta, k), self.p.jitter)
            if K is None:
                return -math.inf
            ll += _set_log_likelihood(K, Y)
        return lp + self.power * ll

    def theta_sweep(self):
        K = self.p.num_states
        subsets = []
        for k in range(K):
            idx = np.flatnonzero(self.s == k)
            subsets.append((self.D[np.ix_(idx, idx)], self.G[np.ix_(idx, idx)], self.p.Y[idx]))
        blocks = [list(range(K))] if self.p.shared else [[k] for k in range(K)]
        for states in blocks:
            for name in GPDM_PARAMS:
                self._slice(name, states, subsets)
        self.grams = self._grams(self.theta)
        self.refresh_all()

    def _slice(self, name: str, states: list[int], subsets):
        """One slice update of ``theta[name]`` at ``states`` (all of them when shared)."""
        theta = {n: v.copy() for n, v in self.theta.items()}

        def f(x):
            theta[name][states] = x
            return self._theta_log_density(theta, states, subsets)

        x0 = float(self.theta[name][states[0]])
        level = f(x0) + math.log(self.rng.random())
        left = x0 - SLICE_WIDTH * self.rng.random()
        right = left + SLICE_WIDTH
        j = int(self.rng.integers(SLICE_MAX_STEPS))
        k = SLICE_MAX_STEPS - 1 - j
        while j > 0 and f(left) > level:
            left -= SLICE_WIDTH
            j -= 1
        while k > 0 and f(right) > level:
            right += SLICE_WIDTH
            k -= 1
        x1 = x0
        for _ in range(10 * SLICE_MAX_STEPS):
            x = left + (right - left) * self.rng.random()
            if f(x) > level:
                x1 = x
                break
            if x < x0:
                left = x
            else:
                right = x
        self.theta[name][states] = x1

    def transition_matrix(self) -> np.ndarray:
        b = self.beta + self.counts
        return np.stack([self.rng.dirichlet(row) for row in b])


@dataclass(frozen=True)
class StatesResult:
    """Draws of the unsupervised switched GPDM (:func:`sample_states`).

    Attributes:
        states: ``s`` draws, ``(num_chains, num_draws, num_transitions)`` integers (state names
            not aligned: see :func:`~bayes_gpdm.inference.state_labels.align_states`).
        theta: θ draws, leaves ``(num_chains, num_draws)`` (shared) or
            ``(num_chains, num_draws, num_states)`` (per state).
        transition_matrix: ``P`` draws from ``P | s``, ``(num_chains, num_draws, K, K)``.
        log_posterior: ``log p(Z | s, θ) + log p(s) + log p(θ)`` per draw (``P`` integrated).
        sweep_seconds: wall time of every sweep, warm-up included, ``(num_chains, num_sweeps)``.
        acceptance: acceptance rates of the block and the boundary-shift moves (proposals of a
            boundary shift that would remove a run count as rejections).
        problem: the model.
    """

    states: np.ndarray
    theta: dict[str, np.ndarray]
    transition_matrix: np.ndarray
    log_posterior: np.ndarray
    sweep_seconds: np.ndarray
    acceptance: dict[str, float]
    problem: StatesProblem

    @property
    def num_chains(self) -> int:
        return int(self.states.shape[0])

    @property
    def num_draws(self) -> int:
        return int(self.states.shape[1])

    def flat_states(self) -> np.ndarray:
        """``s`` draws of every chain, one after another, ``(num_chains * num_draws, T)``."""
        return self.states.reshape(-1, self.states.shape[-1])


def temperature_ladder(num_temperatures: int) -> np.ndarray:
    """Likelihood powers ``β_r = 2^{-r}`` (``r = 0 .. num_temperatures - 1``)."""
    if num_temperatures < 1:
        raise BayesGPDMError(f"num_temperatures must be >= 1, got {num_temperatures}")
    return 0.5 ** np.arange(num_temperatures, dtype=np.float64)


def _initial_states(init, problem: StatesProblem, chain: int, rng) -> np.ndarray:
    """A chain's first ``s``: a draw from the sticky Markov prior, independent labels, or given."""
    T, K = problem.num_transitions, problem.num_states
    if isinstance(init, str):
        if init == "random":
            return rng.integers(K, size=T)
        if init != "prior":
            raise BayesGPDMError(f"init must be 'prior', 'random' or labels, got {init!r}")
        P = np.stack([rng.dirichlet(row) for row in problem.beta])
        s = np.empty(T, dtype=np.int64)
        for t in range(T):
            pv = problem.prev[t]
            s[t] = rng.integers(K) if pv < 0 else rng.choice(K, p=P[s[pv]])
        return s
    s = np.asarray(init[chain] if np.ndim(init) == 2 else init, dtype=np.int64)
    if s.shape != (T,) or s.min() < 0 or s.max() >= K:
        raise BayesGPDMError(f"initial labels need shape ({T},) and values in 0..K-1")
    return s


def sample_states(
    problem: StatesProblem,
    *,
    num_sweeps: int,
    seed: int | Sequence[int],
    num_chains: int = 4,
    num_warmup: int | None = None,
    init: str | np.ndarray = "prior",
    theta0: Mapping[str, Any] | None = None,
    sample_theta: bool = True,
    gibbs: bool = True,
    block_moves: int | None = None,
    shift_moves: int | None = None,
    num_temperatures: int = NUM_TEMPERATURES,
    powers: Sequence[float] | None = None,
) -> StatesResult:
    """Sample ``p(s, θ, P | Z)`` of the unsupervised switched GPDM (module docstring).

    A sweep is: single-site Gibbs over every ``s_t`` (if ``gibbs``), ``block_moves`` block
    proposals, ``shift_moves`` boundary shifts, one slice update of every log hyperparameter
    (if ``sample_theta``), then a draw of ``P | s``.

    Args:
        problem: the model (:func:`states_problem`).
        num_sweeps: sweeps kept per chain (draws).
        seed: ``numpy.random.SeedSequence(seed)``'s children seed the chains.
        num_chains: independent chains.
        num_warmup: sweeps discarded first (default ``num_sweeps // 2``).
        init: ``"prior"`` (a draw from the sticky Markov prior, per chain), ``"random"``
            (labels uniform and independent) or labels ``(T,)`` or ``(num_chains, T)``.
        theta0: starting θ (default the prior centre of state 0,
            :func:`~bayes_gpdm.dynamics.model.initial_gpdm_theta` under the default priors).
        sample_theta: update θ (``False`` holds it at ``theta0``: the posterior of ``s`` given θ).
        gibbs: run the single-site Gibbs sweep.
        block_moves: block proposals per sweep (default ``max(1, T // 4)``).
        shift_moves: boundary shifts per sweep (default ``max(1, T // 4)``).
        num_temperatures: replicas of the parallel-tempering ladder (1: no tempering).
        powers: the ladder's likelihood powers ``1 = β_0 > β_1 > ... > 0`` (default
            :func:`temperature_ladder` of ``num_temperatures``).
    """
    T = problem.num_transitions
    num_warmup = num_sweeps // 2 if num_warmup is None else int(num_warmup)
    block_moves = max(1, T // 4) if block_moves is None else int(block_moves)
    shift_moves = max(1, T // 4) if shift_moves is None else int(shift_moves)
    if theta0 is None:
        theta0 = {n: float(problem.prior_mean[n][0]) for n in GPDM_PARAMS}
    total = num_warmup + num_sweeps
    K = problem.num_states
    S = np.zeros((num_chains, num_sweeps, T), dtype=np.int64)
    th = {n: np.zeros((num_chains, num_sweeps, K)) for n in GPDM_PARAMS}
    P = np.zeros((num_chains, num_sweeps, K, K))
    lp = np.zeros((num_chains, num_sweeps))
    secs = np.zeros((num_chains, total))
    acc = {"block": [0, 0], "flip": [0, 0], "shift": [0, 0]}
    powers = temperature_ladder(num_temperatures) if powers is None else np.asarray(powers, float)
    if powers[0] != 1.0 or np.any(np.diff(powers) >= 0) or powers[-1] <= 0:
        raise BayesGPDMError(f"powers must start at 1 and decrease to > 0, got {powers}")
    swaps = np.zeros(2)
    for c, ss in enumerate(np.random.SeedSequence(seed).spawn(num_chains)):
        rng = np.random.default_rng(ss)
        s0 = _initial_states(init, problem, c, rng)
        ladder = [SamplerState(problem, s0 if r == 0 else _initial_states("prior", problem, c, rng),
                         dict(theta0), rng, b) for r, b in enumerate(powers)]  # fmt: skip
        for i in range(total):
            t0 = time.perf_counter()
            for chain in ladder:
                if gibbs:
                    chain.gibbs_sweep()
                for _ in range(block_moves if K > 1 else 0):
                    chain.block_move()
                    chain.flip_move()
                for _ in range(shift_moves if K > 1 else 0):
                    chain.shift_move()
                if sample_theta:
                    chain.theta_sweep()
            for r in range(i % 2, len(ladder) - 1, 2):  # swap neighbours, even and odd in turn
                lo, hi = ladder[r], ladder[r + 1]
                log_a = (lo.power - hi.power) * (hi.log_likelihood() - lo.log_likelihood())
                swaps[1] += 1
                if math.log(rng.random()) < log_a:
                    lo.power, hi.power = hi.power, lo.power
                    ladder[r], ladder[r + 1] = hi, lo
                    swaps[0] += 1
            chain = ladder[0]
            Pi = chain.transition_matrix()
            secs[c, i] = time.perf_counter() - t0
            j = i - num_warmup
            if j >= 0:
                S[c, j] = chain.s
                for n in GPDM_PARAMS:
                    th[n][c, j] = chain.theta[n]
                P[c, j] = Pi
                lp[c, j] = chain.log_posterior()
        for chain in ladder:
            for kind, (a, n) in chain.accepted.items():
                acc[kind][0] += a
                acc[kind][1] += n
    acc["swap"] = swaps.astype(int).tolist()
    if problem.shared:
        th = {n: v[..., 0] for n, v in th.items()}
    rates = {kind: (a / n if n else math.nan) for kind, (a, n) in acc.items()}
    return StatesResult(S, th, P, lp, secs, rates, problem)


def initial_theta(problem: StatesProblem) -> dict[str, float]:
    """The data-driven θ of all transitions (:func:`~bayes_gpdm.dynamics.model.
    initial_gpdm_theta`), a start for :func:`sample_states`.
    """
    return {n: float(v) for n, v in initial_gpdm_theta(problem.X, problem.Y).items()}


__all__ = [
    "BLOCK_MAX",
    "DEFAULT_ALPHA",
    "DEFAULT_KAPPA",
    "SHIFT_MAX",
    "StatesProblem",
    "StatesResult",
    "join_one",
    "initial_theta",
    "leave_one_out",
    "log_joint",
    "log_likelihood",
    "log_markov_prior",
    "log_theta_prior",
    "sample_states",
    "states_problem",
    "transition_counts",
]
