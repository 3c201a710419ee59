"""Optimisers for point estimates: scaled conjugate gradients and hyperparameter fitting."""

from .fit import FitResult, fit_gpdm, fit_hyperparameters, initial_gpdm_theta
from .scg import OptimizeResult, scg

__all__ = [
    "FitResult",
    "OptimizeResult",
    "fit_gpdm",
    "fit_hyperparameters",
    "initial_gpdm_theta",
    "scg",
]
