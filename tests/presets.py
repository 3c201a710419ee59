"""Settings shared by the tests that run the whole Bayesian experiment."""

from bayes_gpdm.experiment.fit import CompareSettings
from bayes_gpdm.experiment.sample import PosteriorSettings

#: The smallest Bayesian run that goes through every stage (seconds of emcee per model).
TINY = PosteriorSettings(
    fit=CompareSettings(latent_dim=2, num_steps=20),
    num_draws=4,
    num_steps=20,
    num_ensembles=2,
    max_steps=100,
    check_every=50,
    sample_classifier=False,
    max_refits=0,
)
