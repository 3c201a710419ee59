"""Predictive metrics of the GP dynamics: one-step log predictive density of held-out latents.

The GPDM dynamics GP shares one kernel across the ``latent_dim`` output columns, so its
one-step predictive of ``z_{t+1}`` given ``z_t`` is a product of independent Gaussians with a
common variance per input (:func:`bayes_gpdm.dynamics.gp.predict` returns ``var (n,)``). Log
densities are natural logarithms (nats) of densities over latent coordinates.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from scipy.special import logsumexp

from ..errors import BayesGPDMError

_LOG_2PI = float(np.log(2.0 * np.pi))


def gaussian_log_density(y: np.ndarray, mean: np.ndarray, var: np.ndarray) -> np.ndarray:
    """Per-row log density of independent Gaussians over the columns, in nats.

    ``log p_i = sum_d log N(y_id; μ_id, σ²_i)
    = -1/2 sum_d [log(2π σ²_i) + (y_id - μ_id)² / σ²_i]``, with one variance per row
    (``var (n,)``, the shared-kernel GP predictive) or one per entry (``var (n, d)``, then
    ``σ²_id``).

    Args:
        y: observations ``(n, d)``.
        mean: predictive means ``(n, d)``.
        var: predictive variances ``(n,)`` or ``(n, d)``, finite and > 0.

    Returns:
        ``(n,)`` log densities.

    Raises:
        BayesGPDMError: mismatched shapes, or a variance that is not finite and positive.
    """
    y = np.asarray(y, dtype=float)
    mean = np.asarray(mean, dtype=float)
    var = np.asarray(var, dtype=float)
    if y.ndim != 2 or mean.shape != y.shape:
        raise BayesGPDMError(f"y and mean must both be (n, d); got y {y.shape}, mean {mean.shape}")
    if var.shape == y.shape[:1]:
        var = var[:, None]  # σ²_i shared by the d columns
    elif var.shape != y.shape:
        raise BayesGPDMError(
            f"var must be (n,) = {y.shape[:1]} or (n, d) = {y.shape}, got {var.shape}"
        )
    if not np.all(np.isfinite(var) & (var > 0)):
        raise BayesGPDMError("every predictive variance must be finite and > 0")
    var = np.broadcast_to(var, y.shape)
    return -0.5 * np.sum(_LOG_2PI + np.log(var) + (y - mean) ** 2 / var, axis=-1)


def mixture_log_density(
    y: np.ndarray, weights: np.ndarray, mean: np.ndarray, var: np.ndarray
) -> np.ndarray:
    """Per-row log density of a mixture of :func:`gaussian_log_density`'s Gaussians, in nats.

    ``log p_i = log Σ_s w_is Π_d N(y_id; μ_isd, σ²_is)``; components of zero weight do not
    count (their moments may be NaN).

    Args:
        y: observations ``(n, d)``.
        weights: ``(n, S)`` component probabilities, ``>= 0``, each row summing to one.
        mean: ``(n, S, d)`` component means.
        var: ``(n, S)`` component variances (finite and > 0 where the weight is positive).

    Returns:
        ``(n,)`` log densities.

    Raises:
        BayesGPDMError: mismatched shapes, weights that are not probabilities, or a bad
            variance of a weighted component.
    """
    y, w = np.asarray(y, dtype=float), np.asarray(weights, dtype=float)
    mean, var = np.asarray(mean, dtype=float), np.asarray(var, dtype=float)
    if y.ndim != 2 or w.ndim != 2 or w.shape[0] != y.shape[0]:
        raise BayesGPDMError(f"y must be (n, d) and weights (n, S); got {y.shape}, {w.shape}")
    if mean.shape != (*w.shape, y.shape[1]) or var.shape != w.shape:
        raise BayesGPDMError(
            f"mean must be (n, S, d) = {(*w.shape, y.shape[1])} and var (n, S) = {w.shape}; "
            f"got {mean.shape}, {var.shape}"
        )
    if not (np.all(w >= 0) and np.allclose(w.sum(axis=1), 1.0, atol=1e-6)):
        raise BayesGPDMError("mixture weights must be >= 0 and sum to one per row")
    used = w > 0
    each = np.full(w.shape, -np.inf)
    for s in range(w.shape[1]):
        rows = used[:, s]
        if rows.any():
            each[rows, s] = gaussian_log_density(y[rows], mean[rows, s], var[rows, s])
    return logsumexp(each, b=w, axis=1)


def one_step_log_density(
    predict_fn: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    segments: Sequence[np.ndarray],
) -> dict:
    """One-step log predictive density of held-out latent trajectories, in nats.

    For every transition ``z_t -> z_{t+1}`` inside a segment (none joins two segments),
    ``ℓ_t = log p(z_{t+1} | z_t) = gaussian_log_density(z_{t+1}; μ(z_t), σ²(z_t))`` with
    ``(μ, σ²) = predict_fn(z_t)``, which must already include the observation noise; or, when
    ``predict_fn`` returns ``(μ, σ², w)`` with a component axis (a switched model's states
    weighed by its classifier), the mixture's :func:`mixture_log_density`. Totals:
    ``total = sum_t ℓ_t`` and ``mean_per_transition = total / n`` with ``n`` the number of
    transitions. ``predict_fn`` is called once, on all inputs stacked in segment order.

    Args:
        predict_fn: ``X (n, d) -> (mean (n, d), var (n,) or (n, d))``, e.g.
            ``lambda X: predict(posterior, X, include_noise=True)``, or ``X -> (mean (n, S, d),
            var (n, S), weights (n, S))``.
        segments: held-out latent trajectories, each ``(num_frames_i, d)``; a segment of one
            frame has no transition (a single 2-D array is one segment).

    Returns:
        ``{"total": float, "mean_per_transition": float, "per_transition": (n,) array,
        "num_transitions": int}``.

    Raises:
        BayesGPDMError: no transition at all, segments that are not 2-D or differ in ``d``, or
            bad shapes from ``predict_fn``.
    """
    if hasattr(segments, "ndim") and np.ndim(segments) == 2:
        segments = [segments]
    segs = [np.asarray(s, dtype=float) for s in segments]
    for i, s in enumerate(segs):
        if s.ndim != 2:
            raise BayesGPDMError(f"segment {i} has shape {s.shape}; expected (num_frames, d)")
    if len({s.shape[1] for s in segs}) > 1:
        raise BayesGPDMError(f"segments differ in latent_dim: {[s.shape for s in segs]}")
    X = [s[:-1] for s in segs if len(s) > 1]  # z_t
    Y = [s[1:] for s in segs if len(s) > 1]  # z_{t+1}
    if not X:
        raise BayesGPDMError("no transition: every segment needs two frames or more")
    X, Y = np.concatenate(X, axis=0), np.concatenate(Y, axis=0)
    pred = predict_fn(X)
    if len(pred) == 3:
        per = mixture_log_density(Y, pred[2], pred[0], pred[1])
    else:
        per = gaussian_log_density(Y, np.asarray(pred[0]), np.asarray(pred[1]))
    total = float(per.sum())
    return {
        "total": total,
        "mean_per_transition": total / per.size,
        "per_transition": per,
        "num_transitions": int(per.size),
    }
