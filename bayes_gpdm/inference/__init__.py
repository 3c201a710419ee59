"""Bayesian inference: priors, the hyperparameter posterior (emcee), diagnostics.

* :mod:`.priors`: log-normal priors on the GPDM log hyperparameters, prior predictive rollouts;
* :mod:`.ensemble`: the hyperparameter posterior with independent emcee ensembles (HDF5
  resuming, arviz output);
* :mod:`.classifier_posterior`: the GP classifier's hyperparameter posterior (Laplace marginal,
  emcee); given the labels it factorises from the per-state dynamics posteriors;
* :mod:`.nuts`: the same hyperparameter posterior with NUTS (a check on the ensembles);
* :mod:`.latent`: the latent-trajectory posterior with NUTS;
* :mod:`.comparison`: exact GP leave-one-out and held-out pointwise densities, PSIS-LOO, elpd;
* :mod:`.diagnostics`: R-hat, ESS, τ, acceptance, E-BFMI and divergence checks for any sampler;
* :mod:`.states`: the switched GPDM with unknown labels (sticky Markov prior, collapsed);
* :mod:`.state_sampler`: its exact MCMC over the labels and θ (Gibbs, block moves, tempering);
* :mod:`.state_labels`: label switching (alignment of draws and chains) and naming inferred
  states by contact states (matched accuracy, adjusted Rand index);
* :mod:`.arhmm`: the known baseline of the learned states, a Gaussian autoregressive HMM
  (dynamax's) by MAP EM, its Viterbi states and held-out one-step density;
* :mod:`.hmm`: the one-step predictive density of a sequence under hidden Markov states (the
  forward filter), shared by the learned states and the AR-HMM.
"""

from .classifier_posterior import (
    CLASSIFIER_LENGTHSCALE_SD,
    CLASSIFIER_VARIANCE_SD,
    classifier_log_posterior,
    classifier_params_for_draws,
    classifier_priors,
    sample_classifier_hyperparameters,
)
from .comparison import (
    compare_models,
    elpd_heldout,
    from_state_major,
    heldout_moments_switched,
    heldout_over_draws,
    heldout_pointwise,
    heldout_pointwise_switched,
    heldout_state_moments,
    loo_pointwise,
    loo_pointwise_fitc,
    loo_pointwise_switched,
    pointwise_over_draws,
    psis_loo,
    state_major_order,
)
from .diagnostics import (
    ConvergenceWarning,
    Summary,
    diagnostic_warnings,
    summarize,
)
from .ensemble import (
    EnsembleResult,
    ResumeWarning,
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
from .state_labels import (
    Alignment,
    StateNames,
    adjusted_rand_index,
    align_result,
    align_states,
    name_states,
    state_fractions,
    transition_labels,
)
from .state_sampler import StatesResult, sample_states
from .states import DEFAULT_ALPHA, DEFAULT_KAPPA, StatesProblem, states_problem

__all__ = [
    "compare_models",
    "elpd_heldout",
    "from_state_major",
    "heldout_pointwise",
    "heldout_moments_switched",
    "heldout_over_draws",
    "heldout_pointwise_switched",
    "heldout_state_moments",
    "loo_pointwise",
    "loo_pointwise_fitc",
    "loo_pointwise_switched",
    "pointwise_over_draws",
    "psis_loo",
    "state_major_order",
    "CLASSIFIER_LENGTHSCALE_SD",
    "CLASSIFIER_VARIANCE_SD",
    "classifier_log_posterior",
    "classifier_params_for_draws",
    "classifier_priors",
    "sample_classifier_hyperparameters",
    "ConvergenceWarning",
    "EnsembleResult",
    "ResumeWarning",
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
    "Alignment",
    "DEFAULT_ALPHA",
    "DEFAULT_KAPPA",
    "StateNames",
    "StatesProblem",
    "StatesResult",
    "adjusted_rand_index",
    "align_result",
    "align_states",
    "name_states",
    "sample_states",
    "state_fractions",
    "states_problem",
    "transition_labels",
]
