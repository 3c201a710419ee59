"""Proper scores and calibration of probabilistic predictions: CRPS, interval coverage and
width, negative log predictive density.

A prediction of an observation ``y`` is given either by an ensemble of draws from the
predictive distribution, ``samples (num_draws, ...)`` (e.g. one posterior predictive draw per
hyperparameter draw), or in closed form (a Gaussian, or a mixture over draws of Gaussians).
The trailing axes ``...`` index the predicted points, e.g. ``(num_frames, latent_dim)``; every
score is computed per point and the caller averages. Log densities are in nats.

* CRPS (Gneiting & Raftery 2007, eq. 20, "kernel" form):
  ``CRPS(F, y) = E|X - y| - 1/2 E|X - X'|`` with ``X, X'`` independent draws from ``F``. Lower
  is better; it has the units of ``y`` and equals the absolute error for a point forecast.
* Coverage of the central ``level`` interval: the fraction of points whose ``y`` falls between
  the ``(1 - level)/2`` and ``(1 + level)/2`` quantiles of its predictive. A calibrated forecast
  covers ``level`` of them.
* Sharpness: the mean width of those intervals (narrower is sharper; it is only a virtue at
  nominal coverage).
* NLPD: ``-log p(y)``; lower is better.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.special import logsumexp

from ..errors import BayesGPDMError

_LOG_2PI = float(np.log(2.0 * np.pi))

#: Default central-interval levels of the uncertainty benchmark.
DEFAULT_LEVELS = (0.5, 0.8, 0.95)


# --------------------------------------------------------------------------- checks


def _ensemble(samples, y) -> tuple[np.ndarray, np.ndarray]:
    """``samples (num_draws, ...)`` and ``y (...)`` as float arrays with matching point shapes."""
    samples = np.asarray(samples, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if samples.ndim < 1 or samples.shape[0] < 1:
        raise BayesGPDMError(
            f"samples must be (num_draws >= 1, ...) with draws on axis 0; got {samples.shape}"
        )
    if samples.shape[1:] != y.shape:
        raise BayesGPDMError(
            f"samples (num_draws, ...) and y (...) must share the point shape: samples "
            f"{samples.shape} gives {samples.shape[1:]}, y is {y.shape}"
        )
    if not (np.all(np.isfinite(samples)) and np.all(np.isfinite(y))):
        raise BayesGPDMError("samples and y must be finite")
    return samples, y


def _level(level) -> float:
    level = float(level)
    if not 0.0 < level < 1.0:
        raise BayesGPDMError(f"an interval level must lie in (0, 1), got {level}")
    return level


# --------------------------------------------------------------------------- CRPS


def crps_ensemble(samples, y, *, fair: bool = False) -> np.ndarray:
    """CRPS of an ensemble forecast, per point, in ``O(m log m)`` by sorting.

    ``CRPS = 1/m Σ_i |x_i - y| - 1/(2 m²) Σ_{i,j} |x_i - x_j|`` (the empirical ensemble ``F_m``).
    With the draws sorted, ``x_(1) <= .. <= x_(m)``, the double sum is
    ``Σ_{i,j} |x_i - x_j| = 2 Σ_i (2i - m - 1) x_(i)`` (1-based ``i``), so
    ``CRPS = 1/m Σ_i |x_i - y| - 1/m² Σ_i (2i - m - 1) x_(i)``.

    ``fair=True`` gives the unbiased ("fair", Ferro 2014) estimator of the CRPS of the
    distribution the draws come from, with ``1/(2 m (m - 1))`` in place of ``1/(2 m²)``:
    ``CRPS_fair = 1/m Σ_i |x_i - y| - 1/(m (m - 1)) Σ_i (2i - m - 1) x_(i)``; its expectation
    over i.i.d. draws does not depend on ``m``. The plain form is the CRPS of ``F_m`` itself
    (what ``properscoring.crps_ensemble`` returns), biased upwards by ``E|X - X'| / (2m)``.

    Args:
        samples: draws ``(num_draws, ...)``, draws on axis 0.
        y: observations ``(...)``.
        fair: the unbiased estimator (needs ``num_draws >= 2``).

    Returns:
        CRPS per point, shape ``(...)``, in the units of ``y``.

    Raises:
        BayesGPDMError: mismatched shapes, non-finite values, or ``fair`` with one draw.
    """
    x, y = _ensemble(samples, y)
    m = x.shape[0]
    if fair and m < 2:
        raise BayesGPDMError("the fair CRPS needs at least 2 draws")
    abs_err = np.mean(np.abs(x - y), axis=0)  # E|X - y|
    xs = np.sort(x, axis=0)  # x_(1) <= .. <= x_(m)
    w = (2.0 * np.arange(1, m + 1) - m - 1).reshape((m,) + (1,) * y.ndim)  # 2i - m - 1
    spread = np.sum(w * xs, axis=0)  # ½ Σ_{i,j} |x_i - x_j|
    denom = m * (m - 1) if fair else m * m
    return abs_err - spread / denom


def crps_gaussian(y, mean, sd) -> np.ndarray:
    """Closed-form CRPS of ``N(mean, sd²)`` (Gneiting & Raftery 2007, eq. 21).

    ``CRPS = σ [z (2 Φ(z) - 1) + 2 φ(z) - 1/√π]`` with ``z = (y - μ)/σ``; broadcasts.

    >>> round(float(crps_gaussian(0.0, 0.0, 1.0)), 4)  # (√2 - 1)/√π
    0.2337
    >>> crps_gaussian([0.0, 1.0], 0.0, [1.0, 2.0]).shape
    (2,)
    """
    from scipy.stats import norm

    y, mean, sd = (np.asarray(a, dtype=np.float64) for a in (y, mean, sd))
    if not np.all(sd > 0):
        raise BayesGPDMError("every sd must be > 0")
    z = (y - mean) / sd
    return sd * (z * (2.0 * norm.cdf(z) - 1.0) + 2.0 * norm.pdf(z) - 1.0 / np.sqrt(np.pi))


# --------------------------------------------------------------------------- intervals


def central_interval(samples, level: float) -> tuple[np.ndarray, np.ndarray]:
    """Central ``level`` interval of an ensemble per point, from its empirical quantiles.

    ``lo = Q((1 - level)/2)``, ``hi = Q((1 + level)/2)`` with ``Q`` :func:`numpy.quantile`
    (linear interpolation between order statistics) over axis 0.

    Args:
        samples: draws ``(num_draws, ...)``.
        level: in ``(0, 1)``, e.g. ``0.95``.

    Returns:
        ``(lo, hi)``, each ``(...)``.
    """
    samples = np.asarray(samples, dtype=np.float64)
    if samples.ndim < 1 or samples.shape[0] < 2:
        raise BayesGPDMError(f"samples must be (num_draws >= 2, ...); got {samples.shape}")
    level = _level(level)
    lo, hi = np.quantile(samples, [(1.0 - level) / 2.0, (1.0 + level) / 2.0], axis=0)
    return lo, hi


def coverage(samples, y, levels: Sequence[float] = DEFAULT_LEVELS) -> dict[float, float]:
    """Fraction of points whose observation lies in its central predictive interval.

    ``coverage(level) = 1/n Σ_points 1[lo <= y <= hi]`` with ``(lo, hi)`` from
    :func:`central_interval`, over all ``n`` points (every entry of ``y``).

    Args:
        samples: draws ``(num_draws, ...)``.
        y: observations ``(...)``.
        levels: interval levels in ``(0, 1)``.

    Returns:
        ``{level: fraction}``.
    """
    samples, y = _ensemble(samples, y)
    out = {}
    for level in levels:
        lo, hi = central_interval(samples, level)
        out[float(level)] = float(np.mean((y >= lo) & (y <= hi)))
    return out


def coverage_tolerance(level: float, n: int, *, z: float = 3.0) -> float:
    """Monte-Carlo tolerance of an observed coverage: ``z √(p (1 - p) / n)`` with ``p = level``.

    The binomial standard deviation of the covered fraction of ``n`` *independent* points under
    a calibrated forecast. Points along one trajectory are correlated, so pass the effective
    number of independent points there (fewer than the frames), or the tolerance is too tight.
    Finite ensembles add their own quantile error, small next to this when ``num_draws >> n``.
    """
    level = _level(level)
    if n < 1:
        raise BayesGPDMError(f"n must be >= 1, got {n}")
    return float(z * np.sqrt(level * (1.0 - level) / n))


def sharpness(samples, levels: Sequence[float] = DEFAULT_LEVELS) -> dict[float, float]:
    """Mean width ``mean(hi - lo)`` of the central intervals of :func:`central_interval`.

    Returns:
        ``{level: mean width}`` in the units of the predicted quantity.
    """
    out = {}
    for level in levels:
        lo, hi = central_interval(samples, level)
        out[float(level)] = float(np.mean(hi - lo))
    return out


# --------------------------------------------------------------------------- NLPD


def _event_var(var: np.ndarray, y_shape: tuple, event_dims: int) -> np.ndarray:
    """Let a variance of the batch shape (one per point, shared by its event axes) broadcast."""
    if event_dims and var.ndim == len(y_shape) - event_dims:
        var = var.reshape(var.shape + (1,) * event_dims)
    return var


def _check_event_dims(event_dims: int, ndim: int) -> int:
    event_dims = int(event_dims)
    if not 0 <= event_dims <= ndim:
        raise BayesGPDMError(
            f"event_dims must be in [0, {ndim}] for y.ndim={ndim}; got {event_dims}"
        )
    return event_dims


def _gauss_logpdf(y, mean, var) -> np.ndarray:
    """Elementwise ``log N(y; mean, var) = -1/2 [log(2π var) + (y - mean)²/var]``."""
    if not np.all(np.isfinite(var) & (var > 0)):
        raise BayesGPDMError("every predictive variance must be finite and > 0")
    return -0.5 * (_LOG_2PI + np.log(var) + (y - mean) ** 2 / var)


def nlpd_gaussian(y, mean, var, *, event_dims: int = 0) -> np.ndarray:
    """Negative log density of ``y`` under independent Gaussians, per point, in nats.

    ``-log p(y) = 1/2 Σ_event [log(2π σ²) + (y - μ)²/σ²]``: elementwise when ``event_dims=0``;
    with ``event_dims=k`` the last ``k`` axes form one observation with a diagonal covariance
    and are summed (``k = 1`` for latent points ``(num_frames, latent_dim)``). ``mean`` and
    ``var`` broadcast against ``y``; a ``var`` with the batch shape only (e.g. ``(num_frames,)``,
    the shared-kernel GP predictive) is shared by the event axes.

    Args:
        y: observations.
        mean: predictive means.
        var: predictive variances, finite and > 0.
        event_dims: trailing axes summed into one observation.

    Returns:
        ``-log p`` with shape ``y.shape[:y.ndim - event_dims]``.
    """
    y = np.asarray(y, dtype=np.float64)
    event_dims = _check_event_dims(event_dims, y.ndim)
    mean = np.asarray(mean, dtype=np.float64)
    var = _event_var(np.asarray(var, dtype=np.float64), y.shape, event_dims)
    try:
        lp = _gauss_logpdf(*np.broadcast_arrays(y, mean, var))
    except ValueError as e:
        raise BayesGPDMError(
            f"y {y.shape}, mean {mean.shape} and var {var.shape} do not broadcast"
        ) from e
    axes = tuple(range(y.ndim - event_dims, y.ndim))
    return -np.sum(lp, axis=axes) if axes else -lp


def nlpd_mixture(y, means, variances, *, event_dims: int = 0, log_weights=None) -> np.ndarray:
    """Negative log density of ``y`` under a mixture of Gaussians, per point.

    The posterior predictive averaged over ``M`` posterior draws, each Gaussian:
    ``-log p(y) = -log 1/M Σ_m N(y; μ_m, σ²_m) = log M - logsumexp_m log N(y; μ_m, σ²_m)``,
    with ``log N`` summed over the ``event_dims`` trailing axes *inside* each component (the
    event axes of one draw are independent given the draw, not marginally). With
    ``log_weights`` the mixture is ``Σ_m w_m N(y; μ_m, σ²_m)``, ``w_m ∝ exp(log_weights_m)``:
    ``-log p(y) = -logsumexp_m (log w_m + log N(y; μ_m, σ²_m))``.

    Args:
        y: observations ``(...)``.
        means: component means ``(M, ...)`` (broadcasting against ``y`` after axis 0).
        variances: component variances ``(M, ...)``; one per point and component
            (``(M,) + batch shape``) is shared by the event axes.
        event_dims: trailing axes of ``y`` forming one observation.
        log_weights: unnormalised log weights ``(M,) + batch shape`` (``None``: equal).

    Returns:
        ``-log p`` with shape ``y.shape[:y.ndim - event_dims]``.
    """
    y = np.asarray(y, dtype=np.float64)
    event_dims = _check_event_dims(event_dims, y.ndim)
    means = np.asarray(means, dtype=np.float64)
    variances = np.asarray(variances, dtype=np.float64)
    if means.ndim < 1 or variances.ndim < 1 or means.shape[0] != variances.shape[0]:
        raise BayesGPDMError(
            f"means and variances must be (M, ...) with the same M; got {means.shape} and "
            f"{variances.shape}"
        )
    M = means.shape[0]
    if variances.ndim - 1 == y.ndim - event_dims and event_dims:
        variances = variances.reshape(variances.shape + (1,) * event_dims)
    try:
        lp = _gauss_logpdf(*np.broadcast_arrays(y[None], means, variances))
    except ValueError as e:
        raise BayesGPDMError(
            f"y {y.shape} does not broadcast with means {means.shape} and variances "
            f"{variances.shape} after their draw axis"
        ) from e
    axes = tuple(range(1 + y.ndim - event_dims, 1 + y.ndim))
    if axes:
        lp = np.sum(lp, axis=axes)  # log N of one draw's whole observation
    if log_weights is None:
        return np.log(M) - logsumexp(lp, axis=0)
    lw = np.asarray(log_weights, dtype=np.float64)
    return -logsumexp(lw - logsumexp(lw, axis=0) + lp, axis=0)
