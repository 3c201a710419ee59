"""The latent map f (PCA) and f⁻¹, and the paper's Figure 1 (foot error vs latent dimension)."""

from .figure1 import foot_error_by_dimension, heading_frame_points
from .pca import LatentMap, energy_curve, fit_pca, project, reconstruct
from .scaling import FEATURE_SCALINGS, column_scales, foot_weights

__all__ = [
    "FEATURE_SCALINGS",
    "column_scales",
    "foot_weights",
    "LatentMap",
    "energy_curve",
    "fit_pca",
    "foot_error_by_dimension",
    "heading_frame_points",
    "project",
    "reconstruct",
]
