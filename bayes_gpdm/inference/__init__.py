"""Bayesian inference: priors, the hyperparameter posterior (emcee), diagnostics.

* :mod:`.priors`: log-normal priors on the GPDM log hyperparameters, prior predictive rollouts;
* :mod:`.ensemble`: the hyperparameter posterior with independent emcee ensembles (HDF5
  resuming, arviz output);
* :mod:`.diagnostics`: R-hat, ESS, τ, acceptance, E-BFMI and divergence checks for any sampler.
"""

from .diagnostics import (
    ConvergenceWarning,
    Summary,
    diagnostic_warnings,
    summarize,
)
from .ensemble import (
    EnsembleResult,
    gpdm_log_posterior,
    load_netcdf,
    map_hyperparameters,
    sample_gpdm,
    sample_hyperparameters,
    sample_switched,
    save_netcdf,
)
from .priors import (
    GPDMPriors,
    LogNormalPrior,
    default_priors,
    log_prior,
    prior_predictive_rollouts,
    sample_prior,
)

__all__ = [
    "ConvergenceWarning",
    "EnsembleResult",
    "GPDMPriors",
    "LogNormalPrior",
    "Summary",
    "default_priors",
    "diagnostic_warnings",
    "gpdm_log_posterior",
    "load_netcdf",
    "log_prior",
    "map_hyperparameters",
    "prior_predictive_rollouts",
    "sample_gpdm",
    "sample_hyperparameters",
    "sample_prior",
    "sample_switched",
    "save_netcdf",
    "summarize",
]
