"""The paper's Figure 1: foot-location error of PCA-reconstructed poses against latent dimension.

For each ``d``, features are projected to ``d`` components and back, decoded and passed through
kinematics. The error of a foot point at a frame is the distance between its original and
reconstructed positions **in the root's heading frame** (``R_y(h)^T (p_foot - p_root)``, each
pose in its own frame), so that drift of the integrated root path does not count: the error
measures the pose, as the paper's comparison of poses does. Reported in centimetres: the mean
over frames and foot points, and the 2-standard-deviation spread.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..features.pose import PoseFeatures, feature_kinematics
from ..kinematics.fk import point_index
from .pca import fit_pca, project, reconstruct


def heading_frame_points(values, origin, layout, positions, idx):
    """Points ``idx`` of ``positions (F, P, 3)`` relative to the root, in its heading frame."""
    h = origin[2] + layout.frame_time * np.cumsum(np.asarray(values)[:, 3])
    rel = np.asarray(positions)[:, idx] - np.asarray(positions)[:, :1]
    c, s = np.cos(h)[:, None], np.sin(h)[:, None]
    # R_y(h)^T (x, y, z) = (x c - z s, y, x s + z c)
    return np.stack(
        [rel[..., 0] * c - rel[..., 2] * s, rel[..., 1], rel[..., 0] * s + rel[..., 2] * c], -1
    )


def foot_error_by_dimension(
    features: list[PoseFeatures],
    dims=range(1, 11),
    *,
    effectors=("left_foot", "right_foot"),
    standardize: bool = False,
    scale=None,
) -> dict:
    """Energy and foot error (cm) of PCA reconstructions for each latent dimension in ``dims``.

    Args:
        features: training clips (one layout).
        dims: latent dimensions to evaluate.
        effectors: foot points measured.
        standardize: as :func:`fit_pca`.
        scale: column scales, as :func:`fit_pca` (e.g. the fitted map's).

    Returns:
        ``{"dims": [...], "energy": [...], "mean_cm": [...], "two_sd_cm": [...]}``.
    """
    layout = features[0].layout
    pos_fn = feature_kinematics(layout)
    idx = [point_index(layout.skeleton, e) for e in effectors]
    dims = [d for d in dims if d <= min(layout.pose_dim, sum(f.num_frames for f in features))]
    full = fit_pca([f.values for f in features], max(dims), standardize=standardize, scale=scale)
    energy = np.asarray(full.energy)
    out = {"dims": [], "energy": [], "mean_cm": [], "two_sd_cm": []}
    orig = [
        heading_frame_points(
            f.values, f.origin, layout, pos_fn(jnp.asarray(f.values), jnp.asarray(f.origin)), idx
        )
        for f in features
    ]
    for d in dims:
        lmap = full._replace(components=full.components[:d])
        errs = []
        for f, o in zip(features, orig, strict=True):
            rec = np.asarray(reconstruct(lmap, project(lmap, jnp.asarray(f.values))))
            p = pos_fn(jnp.asarray(rec), jnp.asarray(f.origin))
            r = heading_frame_points(rec, f.origin, layout, p, idx)
            errs.append(np.linalg.norm(r - o, axis=-1).ravel())
        e = np.concatenate(errs) * 100.0
        out["dims"].append(int(d))
        out["energy"].append(float(energy[d - 1]))
        out["mean_cm"].append(float(e.mean()))
        out["two_sd_cm"].append(float(2.0 * e.std()))
    return out
