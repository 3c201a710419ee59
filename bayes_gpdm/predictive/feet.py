"""From latent trajectories under posterior draws to world feet, and their spread.

Each latent trajectory is decoded by the fixed inverse map ``f⁻¹`` to pose features, whose root
velocities and heading rate are integrated from the clip's origin, then forward kinematics
gives world points (:func:`~bayes_gpdm.features.pose.feature_kinematics`, batched over draws).
The spread across draws at each time is summarised by per-time quantiles (equal-tailed bands),
and every scalar metric by its posterior summary (mean, sd, median and central credible
intervals over draws).
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence

import jax.numpy as jnp
import numpy as np

from ..features.pose import FeatureLayout, feature_kinematics
from ..latent.pca import LatentMap, reconstruct

#: Per-time quantiles (percent) of the predictive bands.
BAND_QUANTILES = (5.0, 25.0, 50.0, 75.0, 95.0)
#: Central credible intervals (probability) of metric posteriors.
CREDIBLE_LEVELS = (0.5, 0.9)


def decode_latents(
    latent_map: LatentMap,
    layout: FeatureLayout,
    origin,
    latents,
    *,
    chunk: int = 50,
) -> np.ndarray:
    """World points ``(num_draws, num_steps, num_points, 3)`` of latent trajectories.

    Args:
        latent_map: the fitted map (``f⁻¹`` is :func:`~bayes_gpdm.latent.pca.reconstruct`).
        layout: the clip's feature layout (skeleton, frame time).
        origin: integration origin ``(3,)`` of the clip (x, z, heading).
        latents: ``(num_draws, num_steps, latent_dim)``.
        chunk: draws decoded per call (bounds memory).
    """
    positions = feature_kinematics(layout)
    latents = np.asarray(latents, dtype=np.float64)
    out = []
    for a in range(0, latents.shape[0], chunk):
        zs = jnp.asarray(latents[a : a + chunk])
        values = reconstruct(latent_map, zs)
        org = jnp.broadcast_to(jnp.asarray(origin, jnp.float64), (zs.shape[0], 3))
        out.append(np.asarray(positions(values, org)))
    return np.concatenate(out)


def quantile_bands(x, quantiles: Sequence[float] = BAND_QUANTILES) -> np.ndarray:
    """Per-time quantiles over draws: ``x (num_draws, ...)`` -> ``(len(quantiles), ...)``.

    Non-finite values (an overflowed trajectory) are left out of the quantiles at that time;
    the ``diverged`` metric of the report counts such draws. When the non-finite values are
    whole draws (the report's diverged draws, masked as NaN), the other draws' quantiles are
    one vectorised :func:`numpy.percentile` (the same numbers as :func:`numpy.nanpercentile`,
    which loops over every time in Python).
    """
    x = np.asarray(x, dtype=np.float64)
    finite = np.isfinite(x)
    rows = finite.reshape(x.shape[0], -1).all(axis=1) if x.ndim > 1 else finite
    if x.ndim > 1 and rows.any() and not finite[~rows].any():  # only whole draws missing
        return np.percentile(x[rows], list(quantiles), axis=0)
    x = np.where(finite, x, np.nan)
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN slices give NaN
        return np.nanpercentile(x, list(quantiles), axis=0)


def foot_bands(
    positions,
    indices: Mapping[str, int],
    quantiles: Sequence[float] = BAND_QUANTILES,
) -> dict[str, dict[str, np.ndarray]]:
    """Bands of each foot's height (y) and horizontal position (x, z), in metres.

    Args:
        positions: ``(num_draws, num_steps, num_points, 3)`` world points (y up).
        indices: foot name -> point index.
        quantiles: percent levels.

    Returns:
        ``{foot: {"height" | "x" | "z": (len(quantiles), num_steps)}}``.
    """
    P = np.asarray(positions)
    return {
        name: {
            "height": quantile_bands(P[:, :, i, 1], quantiles),
            "x": quantile_bands(P[:, :, i, 0], quantiles),
            "z": quantile_bands(P[:, :, i, 2], quantiles),
        }
        for name, i in indices.items()
    }


def posterior_summary(values, levels: Sequence[float] = CREDIBLE_LEVELS) -> dict:
    """Summary of a scalar's posterior draws: mean, sd, median and central intervals.

    Non-finite draws (e.g. a duration of a state never entered) are left out and counted.

    Returns:
        ``{"mean", "sd", "median", "ci50": [lo, hi], "ci90": [lo, hi], "num_draws",
        "num_missing"}`` (``None`` entries when no draw is finite).
    """
    v = np.asarray(values, dtype=np.float64).ravel()
    ok = v[np.isfinite(v)]
    out: dict = {"num_draws": int(v.size), "num_missing": int(v.size - ok.size)}
    if ok.size == 0:
        out.update(mean=None, sd=None, median=None)
        for lvl in levels:
            out[f"ci{round(100 * lvl)}"] = None
        return out
    out.update(
        mean=float(ok.mean()),
        sd=float(ok.std(ddof=1)) if ok.size > 1 else 0.0,
        median=float(np.median(ok)),
    )
    for lvl in levels:
        lo, hi = np.quantile(ok, [(1 - lvl) / 2, (1 + lvl) / 2])
        out[f"ci{round(100 * lvl)}"] = [float(lo), float(hi)]
    return out


__all__ = [
    "BAND_QUANTILES",
    "CREDIBLE_LEVELS",
    "decode_latents",
    "foot_bands",
    "posterior_summary",
    "quantile_bands",
]
