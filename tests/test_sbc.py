"""Simulation-based calibration (Talts et al. 2018) of the emcee hyperparameter sampler.

For r = 1..R: draw θ* from the prior, simulate data from the model with θ*, sample the
posterior and record the rank of θ*_j among L posterior draws of θ_j. If the sampler draws from
the exact posterior, every rank in 0..L is equally likely (the data-averaged posterior is the
prior), so a chi-square test over bins of ranks should not reject uniformity.

CI-sized setting:

* model: the GPDM kernel with two free log hyperparameters (RBF variance, noise variance); the
  lengthscale and the linear variance are fixed. Latent dimension 1, ``N = 16`` transitions,
  ``d = 2`` target columns.
* simulation: inputs ``X`` iid ``N(0, 1)`` and targets drawn jointly from the dense Gaussian
  ``Y[:, j] ~ N(0, K_θ*(X) + jitter I)``. Conditioned on ``X`` this is exactly the model whose
  likelihood the sampler uses (:func:`~bayes_gpdm.dynamics.gp.log_marginal_likelihood`); the
  GPDM's feedback of ``Y`` into later inputs does not change the likelihood as a function of θ.
* sampler: :func:`~bayes_gpdm.inference.sample_gpdm` as a user calls it (start about the MAP,
  one ensemble of 8 walkers, emcee's burn-in ``2τ`` and thinning ``τ/2``) capped at 500 steps
  (about 20 τ); ``L = 19`` of the ~300 kept draws, spread over walkers and steps so that they
  are nearly independent.
* test: ``R = 48`` replications, ranks 0..19 in 5 bins of 4 ranks (9.6 expected per bin),
  chi-square with 4 degrees of freedom at level ``α = 0.001`` per hyperparameter. A correct
  sampler fails it by chance with probability about 0.002 for the two hyperparameters together
  (for a new seed; the seeds here are fixed, so the outcome is deterministic).
* negative control: the same draws shrunk by 0.3 about their mean (an overconfident posterior)
  must be rejected (``p < α``) for both hyperparameters.
"""

import numpy as np
import pytest

import bayes_gpdm  # noqa: F401  (turns on float64)
from bayes_gpdm.bench.uncertainty import sbc_posterior_draws, sbc_simulate
from bayes_gpdm.metrics.calibration import rank_uniformity_pvalue, sbc_ranks, shrink_draws

NUM_REPLICATIONS = 48
NUM_TRANSITIONS = 16
NUM_RANK_DRAWS = 19  # L: ranks take the values 0..L
NUM_BINS = 5
LEVEL = 1e-3
SHRINK = 0.3
FREE = ("log_noise_variance", "log_rbf_variance")  # ravel_pytree order of the sampled vector


@pytest.fixture(scope="module")
def sbc_runs():
    """R replications (about 30 s on one core: the two tests share them).

    Per replication: θ* and one set ``X``, ``Y`` from the dense GP Gaussian
    (:func:`~bayes_gpdm.bench.uncertainty.sbc_simulate`: the model, priors, fixed values and
    jitter of the module docstring), then ``L`` spread-out draws of one emcee ensemble capped
    at 500 steps (:func:`~bayes_gpdm.bench.uncertainty.sbc_posterior_draws`).
    """
    rng = np.random.default_rng(20181017)
    truths, draws = [], []
    for r in range(NUM_REPLICATIONS):
        theta, sets = sbc_simulate(rng, 1, NUM_TRANSITIONS)
        truths.append([theta[n] for n in FREE])
        draws.append(
            sbc_posterior_draws(
                "unswitched", sets, seed=(2018, r), num_draws=NUM_RANK_DRAWS, max_steps=500
            )
        )
    return np.array(truths), np.stack(draws)  # (R, 2), (R, L, 2)


@pytest.mark.slow
def test_sbc_ranks_are_uniform(sbc_runs):
    truths, draws = sbc_runs
    ranks = sbc_ranks(truths, draws)
    for j, name in enumerate(FREE):
        p = rank_uniformity_pvalue(ranks[:, j], NUM_RANK_DRAWS, NUM_BINS)
        print(f"SBC {name}: p = {p:.3g}")
        assert p > LEVEL, f"SBC rejects calibration of {name} (p = {p:.3g})"


@pytest.mark.slow
def test_sbc_rejects_an_overconfident_posterior(sbc_runs):
    """Negative control: draws shrunk by 0.3 about their mean must fail the same test."""
    truths, draws = sbc_runs
    ranks = sbc_ranks(truths, shrink_draws(draws, SHRINK))
    for j, name in enumerate(FREE):
        p = rank_uniformity_pvalue(ranks[:, j], NUM_RANK_DRAWS, NUM_BINS)
        print(f"SBC negative control {name}: p = {p:.3g}")
        assert p < LEVEL, f"the overconfident posterior of {name} passed SBC (p = {p:.3g})"
