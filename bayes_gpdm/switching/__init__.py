"""Contact switching: the GP classifier of the discrete contact state from the latent position."""

from .classifier import (
    THETA_KEYS,
    ClassifierError,
    ClassifierParams,
    GPClassifier,
    LaplaceMode,
    accuracy,
    default_theta,
    fit_classifier,
    laplace_mode,
    log_marginal_likelihood,
    log_marginal_likelihood_and_grad,
    predict_latent,
    predict_proba,
    predict_state,
    state_logits_mean,
    state_probabilities,
)
from .model import SwitchedDynamics, fit_switched, state_transitions

__all__ = [
    "THETA_KEYS",
    "ClassifierError",
    "ClassifierParams",
    "GPClassifier",
    "LaplaceMode",
    "accuracy",
    "default_theta",
    "fit_classifier",
    "laplace_mode",
    "log_marginal_likelihood",
    "log_marginal_likelihood_and_grad",
    "predict_latent",
    "predict_proba",
    "predict_state",
    "state_logits_mean",
    "state_probabilities",
    "SwitchedDynamics",
    "fit_switched",
    "state_transitions",
]
