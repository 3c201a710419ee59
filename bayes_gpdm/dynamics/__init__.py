"""GP dynamics of the latent trajectories: kernels, transition likelihood, predictive."""

from .gp import (
    DEFAULT_JITTER,
    INDUCING_JITTER,
    FITCPosterior,
    GPPosterior,
    condition,
    condition_fitc,
    fitc_log_likelihood,
    fitc_solver,
    log_marginal_likelihood,
    make_log_likelihood,
    predict,
    training_covariance,
    transitions,
)
from .inducing import AUTO_INDUCING, FITC_THRESHOLD, inducing_inputs, resolve_inducing
from .kernels import GPDM_PARAMS, RBF, Kernel, Linear, Sum, WhiteNoise, gpdm_kernel
from .solver import CholeskySolver, FITCSolver, factorize, factorize_fitc, safe_cholesky

__all__ = [
    "AUTO_INDUCING",
    "CholeskySolver",
    "DEFAULT_JITTER",
    "FITCPosterior",
    "FITCSolver",
    "FITC_THRESHOLD",
    "INDUCING_JITTER",
    "GPDM_PARAMS",
    "GPPosterior",
    "Kernel",
    "Linear",
    "RBF",
    "Sum",
    "WhiteNoise",
    "condition",
    "condition_fitc",
    "factorize",
    "factorize_fitc",
    "fitc_log_likelihood",
    "fitc_solver",
    "gpdm_kernel",
    "inducing_inputs",
    "log_marginal_likelihood",
    "make_log_likelihood",
    "predict",
    "resolve_inducing",
    "safe_cholesky",
    "training_covariance",
    "transitions",
]
