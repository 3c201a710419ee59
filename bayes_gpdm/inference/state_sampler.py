"""Exact MCMC of the unsupervised switched GPDM (:mod:`bayes_gpdm.inference.states`).

The sampler (:func:`sample_states`): one sweep of several exact MCMC kernels, each leaving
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
   * *flip*: two labels (uniformly) exchanged on such an interval; the same interval and pair
     undo it, so the proposal is symmetric and the acceptance ``min(1, π(s') / π(s))``;
   * *boundary shift*: one of the ``B(s)`` boundaries between runs (uniformly) moves by
     ``δ ∈ ±{1 .. SHIFT_MAX}`` (uniformly), only when the shrinking run keeps at least one
     transition; the boundaries keep their number and order, so the reverse move has the same
     probability ``1 / (2 SHIFT_MAX B(s))`` and the acceptance is ``min(1, π(s') / π(s))``.
   * *filtered block proposal*: an interval ``I`` (a whole segment with probability 1/2, else
     ``2 .. FILTER_MAX`` transitions of one), chosen independently of ``s``, gets labels drawn
     by forward filtering, backward sampling from the HMM whose emissions are
     ``β log p(y_t | Y_{k∖I})``, each state's GP predictive given its transitions *outside*
     ``I``, and whose transition matrix is the posterior mean of ``P`` given the links that do
     not touch ``I`` (entering and leaving ``I`` included). That proposal ignores the coupling
     of the interval's transitions inside a state's GP, and it depends on the labels outside
     ``I`` only, so it is an independence proposal on ``I`` and the MH ratio
     ``π(s') q(s_I) / (π(s) q(c))`` makes the move exact. It relabels a whole clip
     consistently with the others in one step. On the bundled walk (``K = 3``, 4 chains of
     300 sweeps, one such proposal per sweep) it raised the state fractions' bulk ESS from
     70-104 to 1,230 and lowered their R-hat from 1.02-1.07 to 1.00, for 1.5x the sweep time
     (57 against 38 ms): about 8x the ESS per second. It did not make the crawl's or the five
     walks' chains agree (R-hat 2-3 either way at 100-150 sweeps).
   * *long-run proposal*: an interval of ``2 ..`` its whole segment, its length log-uniform
     and chosen independently of ``s`` (:meth:`SamplerState._long_interval`), gets one
     constant run (probability 1/2) or two runs ``k₁^j k₂^{m-j}`` (1/2); an independence
     proposal on the interval, accepted with ``min(1, π(s') q(s_I) / (π(s) q(c)))``, and
     rejected outright where ``s_I`` has three runs or more (``q(s_I) = 0``). It moves a run
     of any length at once, which the block proposal (``≤ BLOCK_MAX``) and the boundary shift
     (``≤ SHIFT_MAX`` a step, through configurations of low density) cannot. Opt-in
     (``long_moves``, default 0): at K = 3, 4 chains, one per segment per sweep cost 1.1x
     the sweep time (five walks 263 against 236 ms; crawl 203 against 198 ms) and let two
     of four chains on the five walks find a gait-phase split shared by all five clips
     (state fractions 0.46 / 0.54, mean log posterior 5182 against 5175-5183 for one state
     holding about 90 % of the transitions), but the chains still did not mix between those
     modes: the state fractions' R-hat rose from 1.6-2.0 to 2.3-4.0 at 80 sweeps.
3. **θ | s, Z**: univariate slice sampling with stepping out and shrinkage (Neal 2003) on each
   log hyperparameter in turn (each state's in turn when per state), with a fixed initial width:
   no tuning, so the chain is one homogeneous Markov chain from the first sweep on and warm-up
   is only discarded. (An emcee ensemble would not be valid here: each walker would carry its
   own ``s``, and the stretch move's proposal density assumes the walkers share one target.)

4. **parallel tempering** (Geyer 1991): each chain runs ``R`` replicas whose targets raise the
   likelihood to powers ``1 = β_0 > β_1 > ... > β_{R-1}``,
   ``π_r(s, θ) ∝ p(Z | s, θ)^{β_r} p(s) p(θ)`` (every kernel above, with its likelihood changes
   multiplied by ``β_r``, leaves ``π_r`` invariant); after each sweep neighbours ``r, r+1`` swap
   states with probability ``min(1, exp((β_r - β_{r+1}) (ℓ_{r+1} - ℓ_r)))``, ``ℓ`` their log
   likelihoods (even pairs, then odd pairs on the next sweep). Only the ``β = 1`` replica is
   kept. Why: a mislabelling repeated in several clips (the same phase of each cycle given to
   the wrong state) is a mode that no move on one clip leaves, since fixing one clip alone
   lowers the density; at a lower power the fix is affordable (:data:`NUM_TEMPERATURES`).

Cost. Sweep times are stored per sweep (all replicas). On two clips of 20 transitions (2 states,
``latent_dim = 2``) on a 2-core machine at load average 7, one replica's sweep took 10-18 ms:
Gibbs over the 40 sites 3-3.5 ms, 10 block proposals and 10 flips 4.4-4.8 ms, 10 boundary
shifts 2-3 ms, θ 2.5-4 ms; a sweep of 3 replicas 30-40 ms, of 4 replicas 40-55 ms. On the
bundled walk (39 transitions, ``latent_dim = 8``) a 4-replica sweep took about 57 ms.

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
from scipy.linalg import solve_triangular
from scipy.linalg.lapack import dpotrf, dtrtri
from scipy.special import logsumexp

from ..dynamics.kernels import GPDM_PARAMS
from ..errors import BayesGPDMError
from .states import (
    LOG_2PI,
    StatesProblem,
    gram_matrix,
    log_dirichlet_multinomial,
    log_theta_prior,
    pairwise,
    set_log_likelihood,
    state_theta,
    transition_counts,
)

#: Longest interval of a block proposal (transitions).
BLOCK_MAX = 8
#: Longest interval of a filtered block proposal that is not a whole segment (transitions).
FILTER_MAX = 24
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
#: The label moves whose acceptance is counted.
MOVES = ("block", "flip", "shift", "filter", "long")
#: Initial width of the slice sampler's interval (log units of a hyperparameter).
SLICE_WIDTH = 1.0
#: Most stepping-out steps on each side, and most shrinkage steps, of one slice update.
SLICE_MAX_STEPS = 50


class StateSet:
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
        ll -= 0.5 * n * d * LOG_2PI
        self.ll = ll if math.isfinite(ll) else -math.inf


def leave_one_out(state: StateSet, pos: int, d: int) -> float:
    """``log p(y_t | Y_{S∖t})`` of the transition at position ``pos`` of ``state``'s set:
    ``var = 1 / [K⁻¹]_tt``, residual ``[K⁻¹ Y]_t / [K⁻¹]_tt`` (Rasmussen & Williams eq. 5.12).
    """
    c = state.Kinv[pos, pos]
    a = state.A[pos]
    return -0.5 * d * (LOG_2PI - math.log(c)) - 0.5 * float(a @ a) / c


def join_one(state: StateSet, K: np.ndarray, Y: np.ndarray, t: int) -> float:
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
    return -0.5 * d * (LOG_2PI + math.log(var)) - 0.5 * float(r @ r) / var


class SamplerState:
    """The mutable state of one chain: labels, θ, Gram matrices, per-state sets and counts."""

    def __init__(self, problem: StatesProblem, s: np.ndarray, theta: dict, rng, power=1.0):
        self.p = problem
        self.power = float(power)  # β: the likelihood enters as p(Z | s, θ)^β
        self.rng = rng
        self.D, self.G = pairwise(problem.X)
        ends = np.cumsum(problem.segment_lengths)
        lengths = np.asarray(problem.segment_lengths)
        self.seg_end = np.repeat(ends, lengths)  # one past the last transition of t's segment
        self.seg_start = np.repeat(ends - lengths, lengths)
        self.linked = np.flatnonzero(problem.next >= 0)  # transitions followed in their segment
        self.s = np.asarray(s, dtype=np.int64).copy()
        self.theta = {n: np.broadcast_to(np.asarray(theta[n], float), (problem.num_states,)).copy()
                      for n in GPDM_PARAMS}  # fmt: skip
        self.beta = problem.beta
        self.counts = transition_counts(problem, self.s)
        self.grams = self._grams(self.theta)
        if self.grams is None:
            raise BayesGPDMError("the initial θ is outside the support (|log θ| <= LOG_BOUND)")
        self.refresh_all()
        if not math.isfinite(self.log_likelihood()):
            raise BayesGPDMError("a state's Gram matrix cannot be factorised at the initial θ")
        self.accepted = {kind: [0, 0] for kind in MOVES}

    # -- caches
    def _grams(self, theta) -> list[np.ndarray] | None:
        K = self.p.num_states
        if self.p.shared:
            g = gram_matrix(self.D, self.G, state_theta(theta, 0), self.p.jitter)
            return None if g is None else [g] * K
        out = [gram_matrix(self.D, self.G, state_theta(theta, k), self.p.jitter) for k in range(K)]
        return None if any(g is None for g in out) else out

    def refresh(self, k: int):
        self.sets[k] = StateSet(self.grams[k], self.p.Y, np.flatnonzero(self.s == k))

    def refresh_all(self):
        self.sets = [None] * self.p.num_states
        for k in range(self.p.num_states):
            self.refresh(k)

    def log_likelihood(self) -> float:
        return float(sum(st.ll for st in self.sets))

    def log_prior_s(self, counts=None) -> float:
        return log_dirichlet_multinomial(self.counts if counts is None else counts, self.beta)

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
        touched = set(self.s[changed].tolist()) | set(s_new[changed].tolist())
        new_ll = {}
        for k in touched:
            idx = np.flatnonzero(s_new == k)
            new_ll[k] = set_log_likelihood(self.grams[k][np.ix_(idx, idx)], self.p.Y[idx])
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
            c = self._two_runs(m)
        s_new = self.s.copy()
        s_new[u:end] = c
        log_q_ratio = self._block_log_q(self.s[u:end]) - self._block_log_q(c)
        self._propose_labels(s_new, log_q_ratio, "block")

    def _two_runs(self, m: int) -> np.ndarray:
        """``k₁^j k₂^{m-j}``: a split ``j`` uniform on ``1 .. m - 1``, then ``k₁`` uniform and
        ``k₂ ≠ k₁`` uniform (probability ``1 / ((m - 1) K (K - 1))``).
        """
        K = self.p.num_states
        j = int(self.rng.integers(1, m))
        k1 = int(self.rng.integers(K))
        k2 = (k1 + 1 + int(self.rng.integers(K - 1))) % K
        return np.concatenate([np.full(j, k1), np.full(m - j, k2)])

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
        src = self.linked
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

    def _long_interval(self) -> tuple[int, int]:
        """An interval of ``2 ..`` its segment's length, chosen independently of ``s``: a start
        ``u`` uniform over the transitions, a length ``m`` log-uniform (``⌊e^U⌋``, ``U`` uniform
        on ``[log 2, log(L + 1))``, ``L`` the segment's length), cut at the segment's end.
        """
        u = int(self.rng.integers(self.p.num_transitions))
        L = int(self.seg_end[u] - self.seg_start[u])
        m = int(math.exp(self.rng.uniform(math.log(2), math.log(L + 1))))
        return u, min(u + max(m, 2), int(self.seg_end[u]))

    def _runs_log_q(self, c: np.ndarray) -> float:
        """``log q(c)`` of the long-run proposal: a constant run with probability 1/2, two runs
        ``k₁^j k₂^{m-j}`` with 1/2 (``j``, then ``k₁ ≠ k₂``, uniform); ``-inf`` for three runs or
        more, which it never proposes.
        """
        K, m = self.p.num_states, c.size
        runs = 1 + int(np.count_nonzero(np.diff(c)))
        if runs == 1:
            return math.log(0.5 / K)
        if runs == 2:
            return math.log(0.5 / ((m - 1) * K * (K - 1)))
        return -math.inf

    def long_move(self):
        """A long-run proposal (module docstring): an interval of up to its whole segment
        (:meth:`_long_interval`) gets one or two runs of labels; an independence proposal on
        the interval, accepted with ``min(1, π(s') q(s_I) / (π(s) q(c)))``, so an interval whose
        labels are three runs or more (``q(s_I) = 0``) is left as it is.
        """
        K = self.p.num_states
        u, end = self._long_interval()
        m = end - u
        back = self._runs_log_q(self.s[u:end])
        if m < 2 or back == -math.inf:
            self.accepted["long"][1] += 1
            return  # the reverse move is impossible: rejected, with no likelihood to compute
        c = np.full(m, self.rng.integers(K)) if self.rng.random() < 0.5 else self._two_runs(m)
        s_new = self.s.copy()
        s_new[u:end] = c
        self._propose_labels(s_new, back - self._runs_log_q(c), "long")

    def _moments_without(self, k: int, u: int, end: int):
        """State ``k``'s GP predictive at transitions ``u .. end - 1`` given its transitions
        outside them: ``(mean (m, d), var (m,))`` with the noise, or ``None`` when its Gram
        matrix cannot be factorised.
        """
        K, Y = self.grams[k], self.p.Y
        idx = self.sets[k].idx
        keep = idx[(idx < u) | (idx >= end)]
        kss = np.diagonal(K)[u:end]  # k(x, x) + noise + jitter
        if keep.size == 0:
            return np.zeros((end - u, Y.shape[1])), kss.copy()
        L, info = dpotrf(K[np.ix_(keep, keep)], lower=1, clean=1)
        if info != 0:
            return None
        A = solve_triangular(L, K[keep, u:end], lower=True, check_finite=False)
        W = solve_triangular(L, Y[keep], lower=True, check_finite=False)
        return A.T @ W, kss - np.sum(A * A, axis=0)

    def _block_links(self, u: int, end: int) -> np.ndarray:
        """The counts ``n_kj`` without the links that touch transitions ``u .. end - 1``."""
        counts = self.counts.copy()
        pv, nx = self.p.prev[u], self.p.next[end - 1]
        if pv >= 0:
            counts[self.s[pv], self.s[u]] -= 1
        np.subtract.at(counts, (self.s[u : end - 1], self.s[u + 1 : end]), 1)
        if nx >= 0:
            counts[self.s[end - 1], self.s[nx]] -= 1
        return counts

    def filter_move(self):
        """A filtered block proposal: new labels of an interval drawn by forward filtering,
        backward sampling under an approximation of ``p(s_I | s_-I, θ, Z)`` that depends on the
        labels outside the interval only (module docstring); MH-corrected, so exact.
        """
        K, T, d = self.p.num_states, self.p.num_transitions, self.p.Y.shape[1]
        u = int(self.rng.integers(T))
        if self.rng.random() < 0.5:  # its whole segment
            u, end = int(self.seg_start[u]), int(self.seg_end[u])
        else:
            end = min(u + int(self.rng.integers(2, FILTER_MAX + 1)), int(self.seg_end[u]))
        m = end - u
        e = np.full((m, K), -math.inf)
        y = self.p.Y[u:end]
        for k in range(K):
            moments = self._moments_without(k, u, end)
            if moments is None:
                continue
            mean, var = moments
            with np.errstate(invalid="ignore", divide="ignore"):
                ll = -0.5 * d * (LOG_2PI + np.log(var)) - 0.5 * np.sum((y - mean) ** 2, 1) / var
            e[:, k] = np.where(var > 0, self.power * ll, -math.inf)
        counts = self._block_links(u, end)
        log_p = np.log(self.beta + counts) - np.log((self.beta + counts).sum(1, keepdims=True))
        pv, nx = self.p.prev[u], self.p.next[end - 1]
        first = log_p[self.s[pv]] if pv >= 0 else np.zeros(K)
        last = log_p[:, self.s[nx]] if nx >= 0 else np.zeros(K)
        fwd = np.empty((m, K))
        fwd[0] = first + e[0]
        for t in range(1, m):
            fwd[t] = logsumexp(fwd[t - 1][:, None] + log_p, axis=0) + e[t]
        fwd[-1] += last
        if not np.isfinite(fwd[-1]).any():
            self.accepted["filter"][1] += 1
            return  # no state explains some transition: stay
        c = np.empty(m, dtype=np.int64)
        c[-1] = self._draw(fwd[-1])
        for t in range(m - 2, -1, -1):
            c[t] = self._draw(fwd[t] + log_p[:, c[t + 1]])

        def log_q(x):  # up to log Z, which the ratio cancels
            return float(first[x[0]] + e[np.arange(m), x].sum() + log_p[x[:-1], x[1:]].sum()
                         + last[x[-1]])  # fmt: skip

        s_new = self.s.copy()
        s_new[u:end] = c
        self._propose_labels(s_new, log_q(self.s[u:end]) - log_q(c), "filter")

    def _draw(self, logw: np.ndarray) -> int:
        w = np.exp(logw - logw.max())
        return min(int(np.searchsorted(np.cumsum(w), self.rng.random() * w.sum())), len(w) - 1)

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
            K = gram_matrix(D, G, state_theta(theta, k), self.p.jitter)
            if K is None:
                return -math.inf
            ll += set_log_likelihood(K, Y)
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
        acceptance: acceptance rates, over every replica, of the ``"block"``, ``"flip"`` and
            ``"shift"`` moves (proposals of the current labels are not counted; a boundary
            shift that would empty a run counts as a rejection) and of the tempering
            swaps (``"swap"``).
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


def default_filter_moves(problem: StatesProblem) -> int:
    """Filtered block proposals per sweep: one per segment (half of them whole segments)."""
    return len(problem.segment_lengths)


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
    filter_moves: int | None = None,
    long_moves: int = 0,
    num_temperatures: int = NUM_TEMPERATURES,
    powers: Sequence[float] | None = None,
) -> StatesResult:
    """Sample ``p(s, θ, P | Z)`` of the unsupervised switched GPDM (module docstring).

    A sweep is, in every replica of the tempering ladder: single-site Gibbs over every ``s_t``
    (if ``gibbs``), ``block_moves`` block proposals and as many flips, ``shift_moves`` boundary
    shifts, one slice update of every log hyperparameter (if ``sample_theta``); then swaps of
    neighbouring replicas and a draw of ``P | s`` of the ``β = 1`` replica, which is kept.

    Args:
        problem: the model (:func:`states_problem`).
        num_sweeps: sweeps kept per chain (draws).
        seed: ``numpy.random.SeedSequence(seed)``'s children seed the chains.
        num_chains: independent chains.
        num_warmup: sweeps discarded first (default ``num_sweeps // 2``).
        init: ``"prior"`` (a draw from the sticky Markov prior, per chain), ``"random"``
            (labels uniform and independent) or labels ``(T,)`` or ``(num_chains, T)``.
        theta0: starting θ (default the prior means: the data-driven
            :func:`~bayes_gpdm.dynamics.model.initial_gpdm_theta` under the default priors).
        sample_theta: update θ (``False`` holds it at ``theta0``: the posterior of ``s`` given θ).
        gibbs: run the single-site Gibbs sweep.
        block_moves: block proposals, and flips, per sweep (default ``max(1, T // 4)``).
        shift_moves: boundary shifts per sweep (default ``max(1, T // 4)``).
        filter_moves: filtered block proposals per sweep (default
            :func:`default_filter_moves`).
        long_moves: long-run proposals per sweep (default 0: opt-in, module docstring).
        num_temperatures: replicas of the parallel-tempering ladder (1: no tempering).
        powers: the ladder's likelihood powers ``1 = β_0 > β_1 > ... > 0`` (default
            :func:`temperature_ladder` of ``num_temperatures``).
    """
    T = problem.num_transitions
    num_warmup = num_sweeps // 2 if num_warmup is None else int(num_warmup)
    block_moves = max(1, T // 4) if block_moves is None else int(block_moves)
    shift_moves = max(1, T // 4) if shift_moves is None else int(shift_moves)
    filter_moves = default_filter_moves(problem) if filter_moves is None else int(filter_moves)
    if theta0 is None:
        theta0 = {n: problem.prior_mean[n] for n in GPDM_PARAMS}
    total = num_warmup + num_sweeps
    K = problem.num_states
    S = np.zeros((num_chains, num_sweeps, T), dtype=np.int64)
    th = {n: np.zeros((num_chains, num_sweeps, K)) for n in GPDM_PARAMS}
    P = np.zeros((num_chains, num_sweeps, K, K))
    lp = np.zeros((num_chains, num_sweeps))
    secs = np.zeros((num_chains, total))
    acc = {kind: [0, 0] for kind in MOVES}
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
                for _ in range(filter_moves if K > 1 else 0):
                    chain.filter_move()
                for _ in range(long_moves if K > 1 else 0):
                    chain.long_move()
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


__all__ = [
    "BLOCK_MAX",
    "NUM_TEMPERATURES",
    "FILTER_MAX",
    "MOVES",
    "SHIFT_MAX",
    "SamplerState",
    "StateSet",
    "StatesResult",
    "default_filter_moves",
    "join_one",
    "leave_one_out",
    "sample_states",
    "temperature_ladder",
]
