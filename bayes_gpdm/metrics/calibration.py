"""Calibration statistics: simulation-based calibration ranks, coverage and regression gates,
Monte Carlo error, and scores of Gaussian-mixture predictives.

Pure numpy functions, each with its formula in its docstring; the uncertainty benchmark
(:mod:`bayes_gpdm.bench.uncertainty`) and ``tests/test_sbc.py`` call them.

* SBC (Talts et al. 2018): the rank ``Σ_l 1[θ_l < θ*]`` of a truth among ``L`` posterior draws is
  uniform on ``0..L`` under an exact posterior (:func:`sbc_ranks`,
  :func:`rank_uniformity_pvalue`; :func:`shrink_draws` makes the overconfident negative control).
* Coverage: ``|coverage - p| <= z √(p (1 - p) / n_eff)`` (:func:`coverage_gate`) with ``n_eff``
  from the autocovariance of the inside indicator (:func:`effective_sample_size`) and a
  Bonferroni ``z`` (:func:`bonferroni_z`).
* Regression: a lower-is-better score may exceed its baseline by
  ``max(z √(sd² + sd_base²), rel |base|)`` (:func:`regression_gate`), ``sd`` from disjoint
  groups (:func:`group_mc_sd`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np
import scipy.stats
from scipy.special import logsumexp

from ..errors import BayesGPDMError
from .scoring import coverage_tolerance, nlpd_mixture

#: Regression gate: z of the Monte Carlo tolerance and the relative floor.
Z_REG = 3.0
REL_TOL = 0.05

# ------------------------------------------------------------------------------------- SBC


def sbc_ranks(truths, draws) -> np.ndarray:
    """Ranks ``Σ_l 1[θ_l < θ*]`` of truths ``(R, p)`` among draws ``(R, L, p)``: ``(R, p)``."""
    return np.sum(np.asarray(draws) < np.asarray(truths)[:, None, :], axis=1)


def rank_counts(ranks, num_draws: int, num_bins: int) -> np.ndarray:
    """Counts of ranks in ``0..L`` over ``B`` equal bins: rank ``r`` in bin ``⌊r B / (L + 1)⌋``.

    ``L + 1`` must be divisible by ``B`` (equal bins).
    """
    ranks = np.asarray(ranks, dtype=int)
    if (num_draws + 1) % num_bins:
        raise BayesGPDMError(
            f"L + 1 = {num_draws + 1} ranks do not split into {num_bins} equal bins"
        )
    if ranks.size == 0 or ranks.min() < 0 or ranks.max() > num_draws:
        raise BayesGPDMError(f"ranks must be non-empty integers in 0..{num_draws}")
    return np.bincount(ranks * num_bins // (num_draws + 1), minlength=num_bins)


def rank_uniformity_pvalue(ranks, num_draws: int, num_bins: int) -> float:
    """Chi-square p-value that ranks in ``0..L`` are uniform, over ``B`` equal bins.

    ``χ² = Σ_b (n_b - R/B)² / (R/B)`` of the :func:`rank_counts` ``n_b``, ``B - 1`` degrees of
    freedom.
    """
    return float(scipy.stats.chisquare(rank_counts(ranks, num_draws, num_bins)).pvalue)


def shrink_draws(draws, factor: float) -> np.ndarray:
    """Draws ``(R, L, p)`` pulled towards their per-replication mean: ``θ̄ + factor (θ - θ̄)``."""
    draws = np.asarray(draws, dtype=np.float64)
    centre = draws.mean(axis=1, keepdims=True)
    return centre + factor * (draws - centre)


def spread_draws(pool, num_walkers: int, num: int) -> np.ndarray:
    """``num`` nearly independent draws of an ensemble chain ``pool (steps · W, p)``.

    Draw ``i`` is walker ``i mod W`` at the ``i``-th of ``num`` steps spread evenly over the
    run (``pool[step · W + walker]``): two draws of one walker are about ``W`` steps apart and
    draws of one step come from different walkers.
    """
    pool = np.asarray(pool)
    kept = pool.shape[0] // num_walkers
    steps = np.round(np.linspace(0, kept - 1, num)).astype(int)
    return pool[steps * num_walkers + np.arange(num) % num_walkers]


# -------------------------------------------------------------------------------- coverage


def bonferroni_z(alpha: float, num_tests: int) -> float:
    """Two-sided ``z = Φ⁻¹(1 - α / (2 m))`` of ``m`` tests at family-wise level ``α``."""
    if not 0 < alpha < 1 or num_tests < 1:
        raise BayesGPDMError(f"need 0 < alpha < 1 and num_tests >= 1; got {alpha}, {num_tests}")
    return float(scipy.stats.norm.ppf(1.0 - alpha / (2.0 * num_tests)))


def effective_sample_size(inside, level: float, max_lag: int) -> tuple[float, float]:
    """Effective number of independent points of inside/outside indicators, and the design effect.

    ``inside`` is ``(num_replicates, num_times, num_coords)`` (replicates independent). With
    ``s_rt = Σ_c (1[inside_rtc] - p)`` (centred on the nominal ``p = level``, as under the null)
    and its autocovariance ``γ_l = mean_{r,t} s_rt s_r(t+l)`` pooled over replicates::

        deff = max(1, (γ_0 + 2 Σ_{l=1}^{max_lag} γ_l) / (num_coords p (1 - p)))
        n_eff = num_replicates · num_times · num_coords / deff

    ``deff = 1`` for independent points; floored at 1 so the tolerance is never tighter than
    that of independent points.
    """
    x = np.asarray(inside, dtype=np.float64)
    if x.ndim != 3 or x.size == 0:
        raise BayesGPDMError(f"inside must be (replicates, times, coords); got {x.shape}")
    p = float(level)
    R, T, C = x.shape
    s = np.sum(x - p, axis=2)  # (R, T)
    gam = [np.mean(s * s)]
    for lag in range(1, min(max_lag, T - 1) + 1):
        gam.append(np.mean(s[:, lag:] * s[:, :-lag]) * (T - lag) / T)
    deff = max(1.0, (gam[0] + 2.0 * sum(gam[1:])) / (C * p * (1.0 - p)))
    return float(R * T * C / deff), float(deff)


def coverage_gate(inside, level: float, *, z: float, max_lag: int) -> dict[str, Any]:
    """Gate ``|coverage - p| <= z √(p (1 - p) / ⌊n_eff⌋)`` of one model, horizon and level.

    Args:
        inside: ``(num_replicates, num_times, num_coords)`` booleans, ``y`` in the interval.
        level: nominal coverage ``p``.
        z: two-sided z (Bonferroni over the gates: :func:`bonferroni_z`).
        max_lag: largest lag of the indicator's autocovariance (:func:`effective_sample_size`).

    Returns:
        ``{"passed", "value", "threshold", "coverage", "nominal", "n", "n_eff",
        "design_effect", "z"}`` with ``value = |coverage - p|`` and ``threshold`` the tolerance
        (:func:`~bayes_gpdm.metrics.scoring.coverage_tolerance`).
    """
    x = np.asarray(inside, dtype=bool)
    n_eff, deff = effective_sample_size(x, level, max_lag)
    cov = float(np.mean(x))
    tol = coverage_tolerance(level, max(1, int(np.floor(n_eff))), z=z)
    return {
        "passed": bool(abs(cov - level) <= tol),
        "value": abs(cov - level),
        "threshold": tol,
        "coverage": cov,
        "nominal": float(level),
        "n": int(x.size),
        "n_eff": n_eff,
        "design_effect": deff,
        "z": float(z),
    }


# ------------------------------------------------------------------------------ regression


def group_mc_sd(group_values: Sequence[float]) -> float:
    """Monte Carlo sd of a score from ``G`` disjoint groups: ``sd(group scores, ddof=1) / √G``."""
    v = np.asarray(group_values, dtype=np.float64)
    return float(np.std(v, ddof=1) / np.sqrt(v.size))


def regression_gate(
    value: float,
    mc_sd: float,
    baseline: Mapping[str, Any] | None,
    *,
    z: float = Z_REG,
    rel: float = REL_TOL,
) -> dict[str, Any]:
    """A lower-is-better score against its baseline ``{"value", "mc_sd"}``.

    Passes when ``value - base <= max(z √(mc_sd² + base_sd²), rel |base|)``; without a
    baseline the gate is skipped (and passes).
    """
    if baseline is None:
        return {"passed": True, "skipped": True, "value": value, "threshold": None}
    base = float(baseline["value"])
    base_sd = float(baseline.get("mc_sd") or 0.0)
    tol = max(z * float(np.hypot(mc_sd, base_sd)), rel * abs(base))
    return {
        "passed": bool(value - base <= tol),
        "skipped": False,
        "value": float(value),
        "baseline": base,
        "threshold": base + tol,
        "tolerance": tol,
        "mc_sd": float(mc_sd),
        "baseline_mc_sd": base_sd,
    }


# ----------------------------------------------------------------------- mixture predictives


class MixtureScores(NamedTuple):
    """Scores of Gaussian-mixture predictives at ``n`` points with ``d`` coordinates.

    Attributes:
        pit: ``(n, d)`` ``u = Σ_c w_c Φ((y - μ_c)/σ_c)``.
        nlpd: ``(n,)`` ``-log Σ_c w_c N(y; μ_c, σ_c² I_d)`` (nats, the ``d`` coordinates one
            observation).
        samples: ``(ensemble_size, n, d)`` draws from the mixture.
    """

    pit: np.ndarray
    nlpd: np.ndarray
    samples: np.ndarray


def mixture_scores(y, means, variances, log_weights, *, ensemble_size: int, rng) -> MixtureScores:
    """PIT, NLPD and an ensemble of mixtures ``Σ_c w_c N(μ_c, σ_c² I)``, one per point.

    The NLPD is :func:`~bayes_gpdm.metrics.scoring.nlpd_mixture` (``event_dims=1``); the
    ensemble draws a component by weight, then its Gaussian noise.

    Args:
        y: ``(n, d)`` observations.
        means: ``(n, C, d)`` component means.
        variances: ``(n, C)`` component variances (shared by the ``d`` coordinates).
        log_weights: ``(n, C)`` unnormalised log weights (``None``: equal weights).
        ensemble_size: draws per point.
        rng: numpy generator.
    """
    y = np.asarray(y, dtype=np.float64)
    mu = np.asarray(means, dtype=np.float64)
    var = np.asarray(variances, dtype=np.float64)
    n, C, d = mu.shape
    if y.shape != (n, d) or var.shape != (n, C):
        raise BayesGPDMError(
            f"y {y.shape}, means {mu.shape} and variances {var.shape} do not match"
        )
    lw = np.zeros((n, C)) if log_weights is None else np.asarray(log_weights, dtype=np.float64)
    w = np.exp(lw - logsumexp(lw, axis=1, keepdims=True))  # normalised
    sd = np.sqrt(var)
    pit = np.sum(w[..., None] * scipy.stats.norm.cdf((y[:, None, :] - mu) / sd[..., None]), axis=1)
    nlpd = nlpd_mixture(
        y,
        mu.transpose(1, 0, 2),
        var.T,
        event_dims=1,
        log_weights=None if log_weights is None else lw.T,
    )
    u = rng.random((ensemble_size, n))
    comp = np.minimum((u[..., None] > np.cumsum(w, axis=1)[None]).sum(axis=2), C - 1)  # (E, n)
    rows = np.arange(n)[None]
    noise = rng.standard_normal((ensemble_size, n, d))
    return MixtureScores(pit, nlpd, mu[rows, comp] + sd[rows, comp][..., None] * noise)


def inside_from_pit(pit, level: float) -> np.ndarray:
    """``y`` in the central ``level`` interval of its predictive iff ``|u - 1/2| <= level/2``."""
    return np.abs(np.asarray(pit) - 0.5) <= 0.5 * float(level)


#: Central predictive intervals whose coverage :func:`pit_calibration` states.
PIT_LEVELS = (0.5, 0.8, 0.95)


def pit_calibration(pit, levels: Sequence[float] = PIT_LEVELS) -> dict[str, Any]:
    """Coverage and uniformity of probability integral transforms ``u`` (any shape; NaN left out).

    ``coverage[p]`` is the fraction of ``u`` with ``|u - 1/2| <= p/2`` (:func:`inside_from_pit`:
    the observation inside its predictive's central ``p`` interval), ``p`` when calibrated; below
    ``p`` the predictive is overconfident, above it underconfident. ``ks_distance`` is
    ``sup_u |F̂(u) - u|``, the Kolmogorov-Smirnov distance of the ``u``'s empirical CDF from the
    uniform's, and ``mean`` their mean (1/2 when calibrated; off it, biased predictions).

    >>> pit_calibration(np.linspace(0.005, 0.995, 100))["coverage"]["0.5"]
    0.5
    """
    u = np.asarray(pit, dtype=np.float64).ravel()
    u = u[np.isfinite(u)]
    if u.size == 0:
        return {"coverage": {str(p): None for p in levels}, "ks_distance": None, "mean": None,
                "num_values": 0}  # fmt: skip
    ks = scipy.stats.kstest(u, "uniform").statistic
    return {
        "coverage": {str(p): float(np.mean(inside_from_pit(u, p))) for p in levels},
        "ks_distance": float(ks),
        "mean": float(np.mean(u)),
        "num_values": int(u.size),
    }


def coverage_text(calibration: Mapping | None) -> str:
    """``"0.43 / 0.72 / 0.85"``: the coverage of a :func:`pit_calibration` result at each of
    :data:`PIT_LEVELS` (``n/a`` where missing).

    >>> coverage_text(pit_calibration(np.linspace(0.005, 0.995, 100)))
    '0.50 / 0.80 / 0.96'
    """
    c = (calibration or {}).get("coverage") or {}
    values = [c.get(str(p)) for p in PIT_LEVELS]
    return " / ".join("n/a" if v is None else f"{v:.2f}" for v in values)


__all__ = [
    "REL_TOL",
    "Z_REG",
    "MixtureScores",
    "PIT_LEVELS",
    "bonferroni_z",
    "coverage_text",
    "coverage_gate",
    "effective_sample_size",
    "group_mc_sd",
    "inside_from_pit",
    "mixture_scores",
    "pit_calibration",
    "rank_counts",
    "rank_uniformity_pvalue",
    "regression_gate",
    "sbc_ranks",
    "shrink_draws",
    "spread_draws",
]
