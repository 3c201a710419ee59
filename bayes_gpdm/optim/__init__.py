"""Optimisers for point estimates of any log density over a pytree: scaled conjugate
gradients (Møller 1993) and L-BFGS. They know nothing of GPs: the GPDM objective is in
:mod:`bayes_gpdm.dynamics.model`.
"""

from .fit import FitResult, fit_hyperparameters
from .scg import OptimizeResult, scg

__all__ = ["FitResult", "OptimizeResult", "fit_hyperparameters", "scg"]
