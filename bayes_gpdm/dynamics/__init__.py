"""GP dynamics of the latent trajectories: kernels, transition likelihood, predictive."""

from .gp import (
    DEFAULT_JITTER,
    GPPosterior,
    condition,
    log_marginal_likelihood,
    make_log_likelihood,
    predict,
    training_covariance,
    transitions,
)
from .kernels import GPDM_PARAMS, RBF, Kernel, Linear, Sum, WhiteNoise, gpdm_kernel
from .solver import CholeskySolver, factorize, safe_cholesky

__all__ = [
    "CholeskySolver",
    "DEFAULT_JITTER",
    "GPDM_PARAMS",
    "GPPosterior",
    "Kernel",
    "Linear",
    "RBF",
    "Sum",
    "WhiteNoise",
    "condition",
    "factorize",
    "gpdm_kernel",
    "log_marginal_likelihood",
    "make_log_likelihood",
    "predict",
    "safe_cholesky",
    "training_covariance",
    "transitions",
]
