"""Predictive metrics of the GP dynamics: one-step log predictive density of held-out latents.

The GPDM dynamics GP shares one kernel across the ``latent_dim`` output columns, so its
one-step predictive of ``z_{t+1}`` given ``z_t`` is a product of independent Gaussians with a
common variance per input (:func:`bayes_gpdm.dynamics.gp.predict` returns ``var (n,)``). Log
densities are natural logarithms (nats) of densities over latent coordinates.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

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


def one_step_log_density(
    predict_fn: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    segments: Sequence[np.ndarray],
) -> dict:
    """One-step log predictive density of held-out latent trajectories, in nats.

    For every transition ``z_t -> z_{t+1}`` inside a segment (none joins two segments),
    ``ℓ_t = log p(z_{t+1} | z_t) = gaussian_log_density(z_{t+1}; μ(z_t), σ²(z_t))`` with
    ``(μ, σ²) = predict_fn(z_t)``, which must already include the observation noise. Totals:
    ``total = sum_t ℓ_t`` and ``mean_per_transition = total / n`` with ``n`` the number of
    transitions. ``predict_fn`` is called once, on all inputs stacked in segment order.

    Args:
        predict_fn: ``X (n, d) -> (mean (n, d), var (n,) or (n, d))``, e.g.
            ``lambda X: predict(posterior, X, include_noise=True)``.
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
    mean, var = predict_fn(X)
    per = gaussian_log_density(Y, np.asarray(mean), np.asarray(var))
    total = float(per.sum())
    return {
        "total": total,
        "mean_per_transition": total / per.size,
        "per_transition": per,
        "num_transitions": int(per.size),
    }
