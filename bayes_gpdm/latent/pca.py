"""The latent map f (PCA on pose features) and its inverse f⁻¹.

With training feature frames ``Q`` (``(num_frames, pose_dim)``, several clips stacked), column
mean ``m`` and optional column scales ``c`` (1 by default; the standard deviations with
``standardize=True``), the centred, scaled data ``(Q - m) / c = U S Vᵀ`` give::

    f(q)    = ((q - m) / c) @ W.T          W = V[:, :latent_dim].T   (latent_dim, pose_dim)
    f⁻¹(z)  = (z @ W) * c + m

The energy captured by ``d`` components is ``sum_{i<=d} S_i² / sum_i S_i²`` (the cumulative
energy curve). Both maps are linear, pure and jittable (:class:`LatentMap` is a pytree).
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from ..errors import BayesGPDMError


class LatentMap(NamedTuple):
    """A fitted PCA map.

    Attributes:
        mean: ``(pose_dim,)`` feature mean ``m``.
        scale: ``(pose_dim,)`` column scales ``c``.
        components: ``(latent_dim, pose_dim)`` orthonormal rows ``W``.
        energy: ``(min(num_frames, pose_dim),)`` cumulative energy curve of the fit.
    """

    mean: jnp.ndarray
    scale: jnp.ndarray
    components: jnp.ndarray
    energy: jnp.ndarray

    @property
    def latent_dim(self) -> int:
        return int(self.components.shape[0])


def _stack(values) -> np.ndarray:
    if isinstance(values, np.ndarray | jnp.ndarray) and np.ndim(values) == 2:
        return np.asarray(values, dtype=np.float64)
    arrs = [np.asarray(v, dtype=np.float64) for v in values]
    if not arrs:
        raise BayesGPDMError("PCA needs at least one clip of features")
    return np.concatenate(arrs, axis=0)


def fit_pca(values, latent_dim: int = 3, *, standardize: bool = False, scale=None) -> LatentMap:
    """Fit f on feature frames (an array ``(num_frames, pose_dim)`` or a list of clips).

    Args:
        values: training features.
        latent_dim: number of components kept (the paper uses 3).
        standardize: divide each column by its standard deviation before the decomposition
            (columns mix metres, radians and per-second rates); constant columns keep scale 1.
        scale: explicit column scales ``c`` ``(pose_dim,)`` (e.g. from
            :func:`~bayes_gpdm.latent.scaling.column_scales`); not with ``standardize``.

    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> Q = rng.normal(size=(50, 2)) @ rng.normal(size=(2, 5)) + 3.0  # rank-2 poses, pose_dim 5
    >>> lmap = fit_pca(Q, latent_dim=2)
    >>> Z = project(lmap, Q)  # z_t = f(q_t)
    >>> Z.shape
    (50, 2)
    >>> bool(np.allclose(reconstruct(lmap, Z), Q))  # f⁻¹(f(q)) = q for rank-2 data
    True
    >>> round(float(lmap.energy[1]), 6)  # fraction of variance of the first two components
    1.0
    """
    Q = _stack(values)
    n, D = Q.shape
    if not 1 <= latent_dim <= min(n, D):
        raise BayesGPDMError(
            f"latent_dim must be between 1 and min(num_frames, pose_dim) = {min(n, D)}, "
            f"got {latent_dim}"
        )
    if not np.all(np.isfinite(Q)):
        raise BayesGPDMError("PCA: features contain non-finite values")
    mean = Q.mean(axis=0)
    if scale is not None:
        if standardize:
            raise BayesGPDMError("fit_pca: give standardize or scale, not both")
        scale = np.asarray(scale, dtype=np.float64)
        if scale.shape != (D,) or not np.all(np.isfinite(scale) & (scale > 0)):
            raise BayesGPDMError(f"fit_pca: scale must be ({D},) positive finite values")
    else:
        scale = Q.std(axis=0) if standardize else np.ones(D)
        scale = np.where(scale > 1e-12, scale, 1.0)
    _, s, vt = np.linalg.svd((Q - mean) / scale, full_matrices=False)
    # a deterministic sign: the largest-magnitude loading of each component is positive
    signs = np.sign(vt[np.arange(vt.shape[0]), np.argmax(np.abs(vt), axis=1)])
    vt = vt * signs[:, None]
    e = s**2
    energy = np.cumsum(e) / e.sum() if e.sum() > 0 else np.ones_like(e)
    return LatentMap(
        jnp.asarray(mean), jnp.asarray(scale), jnp.asarray(vt[:latent_dim]), jnp.asarray(energy)
    )


def project(lmap: LatentMap, q):
    """``z = f(q)``: features ``(..., pose_dim)`` to latents ``(..., latent_dim)``."""
    return ((q - lmap.mean) / lmap.scale) @ lmap.components.T


def reconstruct(lmap: LatentMap, z):
    """``q = f⁻¹(z)``: latents ``(..., latent_dim)`` to features ``(..., pose_dim)``."""
    return (z @ lmap.components) * lmap.scale + lmap.mean


def energy_curve(values, *, standardize: bool = False) -> np.ndarray:
    """Cumulative energy fraction captured by 1, 2, ... components."""
    Q = _stack(values)
    return np.asarray(fit_pca(Q, 1, standardize=standardize).energy)
