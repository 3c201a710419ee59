"""Label switching and naming of inferred switching states.

The posterior of the unsupervised switched GPDM (:mod:`bayes_gpdm.inference.states`) is
invariant to permuting the state names, so draws and chains may call the same state by different
names. :func:`align_states` relabels every draw to agree with a reference assignment: for a draw
``s`` and reference ``r`` the co-occurrence ``C_ij = #{t : s_t = i, r_t = j}`` is maximised over
permutations ``σ`` (``Σ_i C_{i σ(i)}``, the Hungarian algorithm, :func:`scipy.optimize.
linear_sum_assignment`), and ``s_t ↦ σ(s_t)``. The reference starts as the draw of highest log
posterior and becomes the per-site mode of the aligned draws until it no longer changes (a
Stephens-style relabelling on the 0-1 loss).

:func:`name_states` names each inferred state by its best-matching contact state (the same
assignment on the co-occurrence of all aligned draws with the contact labels) and scores each
draw by matched accuracy (the fraction of transitions whose inferred state is named by their
contact state) and the adjusted Rand index (Hubert & Arabie 1985; permutation-invariant, so it
needs no naming)::

    ARI = (Σ_ij C(n_ij, 2) - E) / (½ [Σ_i C(a_i, 2) + Σ_j C(b_j, 2)] - E),
    E   = Σ_i C(a_i, 2) Σ_j C(b_j, 2) / C(n, 2),

with ``n_ij`` the contingency table of the two labellings, ``a``, ``b`` its margins.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..errors import BayesGPDMError


def co_occurrence(s: np.ndarray, r: np.ndarray, num_s: int, num_r: int) -> np.ndarray:
    """``C_ij = #{t : s_t = i, r_t = j}``, ``(num_s, num_r)``."""
    C = np.zeros((num_s, num_r), dtype=np.int64)
    np.add.at(C, (np.asarray(s), np.asarray(r)), 1)
    return C


def matching(C: np.ndarray) -> np.ndarray:
    """``σ`` maximising ``Σ_i C_{i σ(i)}``: ``σ[i]`` the column matched to row ``i`` (``-1``
    for rows left unmatched when there are more rows than columns).
    """
    rows, cols = linear_sum_assignment(C, maximize=True)
    sigma = np.full(C.shape[0], -1, dtype=np.int64)
    sigma[rows] = cols
    return sigma


@dataclass(frozen=True)
class Alignment:
    """State names of every draw made to agree (:func:`align_states`).

    Attributes:
        states: aligned labels, the shape of the input (``(..., T)``).
        permutations: ``σ`` of every draw (``(..., K)``): aligned label ``= σ[raw label]``.
        reference: the final reference assignment ``(T,)``.
    """

    states: np.ndarray
    permutations: np.ndarray
    reference: np.ndarray

    def permute_states_axis(self, x: np.ndarray) -> np.ndarray:
        """Reorder a trailing state axis of per-draw values (``(..., K)``, e.g. per-state θ)
        so that entry ``σ[k]`` holds raw state ``k``'s value.
        """
        x = np.asarray(x)
        out = np.empty_like(x)
        np.put_along_axis(out, self.permutations, x, axis=-1)
        return out

    def permute_transition_matrix(self, P: np.ndarray) -> np.ndarray:
        """``P'_{σ(i) σ(j)} = P_ij`` for draws ``(..., K, K)``."""
        P = np.asarray(P)
        K = P.shape[-1]
        flat_p = self.permutations.reshape(-1, K)
        flat = P.reshape(-1, K, K)
        out = np.empty_like(flat)
        for d, sig in enumerate(flat_p):
            out[d][np.ix_(sig, sig)] = flat[d]
        return out.reshape(P.shape)


def align_states(
    states: np.ndarray,
    num_states: int,
    *,
    log_posterior: np.ndarray | None = None,
    reference: np.ndarray | None = None,
    max_iter: int = 20,
) -> Alignment:
    """Relabel draws ``states (..., T)`` (e.g. ``(num_chains, num_draws, T)``) to a reference.

    Args:
        states: label draws in ``0 .. num_states - 1``.
        num_states: ``K``.
        log_posterior: per draw (``states.shape[:-1]``); the first reference is the draw of the
            highest (default: the first draw).
        reference: a fixed reference ``(T,)`` (then no iteration).
        max_iter: most reference updates.
    """
    S = np.asarray(states, dtype=np.int64)
    lead, T = S.shape[:-1], S.shape[-1]
    flat = S.reshape(-1, T)
    fixed = reference is not None
    if fixed:
        ref = np.asarray(reference, dtype=np.int64)
    elif log_posterior is not None:
        ref = flat[int(np.argmax(np.asarray(log_posterior).ravel()))]
    else:
        ref = flat[0]
    if ref.shape != (T,):
        raise BayesGPDMError(f"the reference needs shape ({T},), got {ref.shape}")
    for _ in range(1 if fixed else max_iter):
        perms = np.stack([matching(co_occurrence(s, ref, num_states, num_states)) for s in flat])
        aligned = np.take_along_axis(perms, flat, axis=1)
        counts = np.stack([(aligned == k).sum(0) for k in range(num_states)])
        new_ref = np.argmax(counts, axis=0)
        if fixed or np.array_equal(new_ref, ref):
            break
        ref = new_ref
    return Alignment(aligned.reshape(S.shape), perms.reshape(*lead, num_states), ref)


def align_result(result, **kwargs):
    """A :class:`~bayes_gpdm.inference.state_sampler.StatesResult` with aligned state names: labels,
    per-state θ leaves and transition matrices permuted together (:func:`align_states`, with
    the draws' log posterior; ``kwargs`` passed on). Returns ``(result, alignment)``.
    """
    K = result.problem.num_states
    al = align_states(result.states, K, log_posterior=result.log_posterior, **kwargs)
    theta = {
        n: al.permute_states_axis(v) if np.ndim(v) == result.states.ndim else v
        for n, v in result.theta.items()
    }
    P = al.permute_transition_matrix(result.transition_matrix)
    return dataclasses.replace(result, states=al.states, theta=theta, transition_matrix=P), al


def _pairs(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=np.float64)
    return float(np.sum(x * (x - 1.0) / 2.0))


def adjusted_rand_index(a: np.ndarray, b: np.ndarray) -> float:
    """The adjusted Rand index of two labellings of the same items (module docstring); ``1.0``
    when both put every item in one cluster (or both are all singletons).
    """
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape or a.ndim != 1:
        raise BayesGPDMError(f"two labellings of the same items needed, got {a.shape}, {b.shape}")
    _, ai = np.unique(a, return_inverse=True)
    _, bi = np.unique(b, return_inverse=True)
    table = co_occurrence(ai, bi, ai.max() + 1, bi.max() + 1)
    index = _pairs(table)
    sa, sb = _pairs(table.sum(1)), _pairs(table.sum(0))
    expected = sa * sb / _pairs(np.array([a.size]))
    top = 0.5 * (sa + sb)
    if top == expected:
        return 1.0
    return (index - expected) / (top - expected)


@dataclass(frozen=True)
class StateNames:
    """Inferred states named by contact states (:func:`name_states`).

    Attributes:
        names: the contact state of each inferred state (``None``: no contact state left to
            match, when there are more inferred states than contact states).
        assignment: ``σ[k]``, the contact index matched to inferred state ``k`` (``-1``: none).
        accuracy: matched accuracy of every draw, ``(num_draws,)``.
        ari: adjusted Rand index of every draw, ``(num_draws,)``.
        co_occurrence: transitions of inferred state ``k`` with contact state ``j``, summed over
            draws, ``(num_states, num_contact_states)``.
    """

    names: tuple[Any, ...]
    assignment: np.ndarray
    accuracy: np.ndarray
    ari: np.ndarray
    co_occurrence: np.ndarray

    def summary(self) -> dict[str, Any]:
        """Names and the posterior mean and 90 % interval of both scores."""

        def band(x):
            return {
                "mean": float(np.mean(x)),
                "q05": float(np.quantile(x, 0.05)),
                "q95": float(np.quantile(x, 0.95)),
            }

        return {"names": list(self.names), "accuracy": band(self.accuracy), "ari": band(self.ari)}


def name_states(
    aligned_states: np.ndarray,
    contact_labels: np.ndarray,
    contact_names: Sequence[Any] | Mapping[int, Any] | None = None,
    *,
    num_states: int | None = None,
) -> StateNames:
    """Name aligned inferred states by contact states and score every draw.

    Args:
        aligned_states: aligned label draws ``(..., T)`` (:func:`align_states`).
        contact_labels: the contact state of each transition ``(T,)``, the state of its source
            frame (per-frame labels of a segment less their last frame; concatenated over
            segments in the order of the model's transitions).
        contact_names: names of the contact indices (default the indices themselves).
        num_states: ``K`` (default: the largest label seen plus one).
    """
    S = np.asarray(aligned_states, dtype=np.int64)
    T = S.shape[-1]
    flat = S.reshape(-1, T)
    c = np.asarray(contact_labels, dtype=np.int64)
    if c.shape != (T,):
        raise BayesGPDMError(f"contact labels need shape ({T},), got {c.shape}")
    K = int(flat.max()) + 1 if num_states is None else int(num_states)
    J = int(c.max()) + 1
    C = sum(co_occurrence(s, c, K, J) for s in flat)
    sigma = matching(C)
    named = np.append(sigma, -1)  # index -1 -> no name
    accuracy = np.array([np.mean(named[s] == c) for s in flat])
    ari = np.array([adjusted_rand_index(s, c) for s in flat])
    label = (lambda j: j) if contact_names is None else (lambda j: contact_names[j])
    names = tuple(None if j < 0 else label(int(j)) for j in sigma)
    return StateNames(names, sigma, accuracy, ari, C)


def transition_labels(state_segments: Sequence[np.ndarray]) -> np.ndarray:
    """Per-frame labels of each segment as per-transition labels (each segment's last frame
    dropped, concatenated): the labels :func:`name_states` compares with.
    """
    return np.concatenate([np.asarray(s)[:-1] for s in state_segments if np.size(s) >= 2])


def state_fractions(states: np.ndarray, num_states: int) -> np.ndarray:
    """The fraction of transitions in each state, per draw: ``(..., T) -> (..., K)``."""
    S = np.asarray(states)
    return np.stack([(S == k).mean(-1) for k in range(num_states)], axis=-1)


__all__ = [
    "Alignment",
    "StateNames",
    "adjusted_rand_index",
    "align_result",
    "align_states",
    "co_occurrence",
    "matching",
    "name_states",
    "state_fractions",
    "transition_labels",
]
