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

import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats

import bayes_gpdm  # noqa: F401  (turns on float64)
from bayes_gpdm.dynamics import gpdm_kernel
from bayes_gpdm.inference import LogNormalPrior, sample_gpdm

NUM_REPLICATIONS = 48
NUM_TRANSITIONS = 16
NUM_COLUMNS = 2
NUM_RANK_DRAWS = 19  # L: ranks take the values 0..L
NUM_BINS = 5
LEVEL = 1e-3
JITTER = 1e-8

PRIORS = {
    "log_rbf_variance": LogNormalPrior(0.0, 1.0),
    "log_noise_variance": LogNormalPrior(np.log(0.1), 1.0),
}
FIXED = {"log_lengthscale": np.log(1.0), "log_linear_variance": np.log(0.2)}
FREE = tuple(sorted(PRIORS))  # ravel_pytree order of the sampled vector


def _simulate(rng):
    """θ* from the prior, then ``X`` iid and ``Y`` from the dense GP Gaussian given ``X``."""
    theta = {n: rng.normal(p.mean, p.sd) for n, p in PRIORS.items()}
    X = rng.normal(size=(NUM_TRANSITIONS, 1))
    full = {n: jnp.asarray(v) for n, v in {**FIXED, **theta}.items()}
    K = np.asarray(gpdm_kernel(full).gram(jnp.asarray(X))) + JITTER * np.eye(NUM_TRANSITIONS)
    Y = np.linalg.cholesky(K) @ rng.normal(size=(NUM_TRANSITIONS, NUM_COLUMNS))
    return theta, X, Y


def _posterior_draws(X, Y, seed):
    """``(L, 2)`` near-independent posterior draws of the free log hyperparameters.

    Draw ``i`` of ``L`` is walker ``i mod num_walkers`` at the ``i``-th of ``L`` kept steps spread
    evenly over the run, so two draws of one walker are about ``num_walkers`` thinned steps
    (several τ) apart and draws of one step come from different walkers.
    """
    res = sample_gpdm(
        [(X, Y)],
        seed=seed,
        priors=PRIORS,
        fixed=FIXED,
        jitter=JITTER,
        num_ensembles=1,
        max_steps=500,
        warn=False,  # short chains by design: the τ rule is not met
    )
    assert res.names == FREE
    pool = res.chains[0]  # (kept_steps * num_walkers, 2), draw = step * num_walkers + walker
    kept_steps = pool.shape[0] // res.num_walkers
    i = np.arange(NUM_RANK_DRAWS)
    steps = np.round(np.linspace(0, kept_steps - 1, NUM_RANK_DRAWS)).astype(int)
    return pool[steps * res.num_walkers + i % res.num_walkers]


def _uniformity_p(ranks):
    """Chi-square p-value of ranks in 0..L being uniform, over ``NUM_BINS`` equal bins."""
    counts = np.bincount(ranks * NUM_BINS // (NUM_RANK_DRAWS + 1), minlength=NUM_BINS)
    return scipy.stats.chisquare(counts).pvalue


@pytest.fixture(scope="module")
def sbc_runs():
    """R replications (about 30 s on one core: the two tests share them)."""
    rng = np.random.default_rng(20181017)
    truths, draws = [], []
    for r in range(NUM_REPLICATIONS):
        theta, X, Y = _simulate(rng)
        truths.append([theta[n] for n in FREE])
        draws.append(_posterior_draws(X, Y, seed=(2018, r)))
    return np.array(truths), np.stack(draws)  # (R, 2), (R, L, 2)


def _ranks(truths, draws):
    return np.sum(draws < truths[:, None, :], axis=1)  # (R, 2), values 0..L


@pytest.mark.slow
def test_sbc_ranks_are_uniform(sbc_runs):
    truths, draws = sbc_runs
    ranks = _ranks(truths, draws)
    for j, name in enumerate(FREE):
        p = _uniformity_p(ranks[:, j])
        print(f"SBC {name}: p = {p:.3g}")
        assert p > LEVEL, f"SBC rejects calibration of {name} (p = {p:.3g})"


@pytest.mark.slow
def test_sbc_rejects_an_overconfident_posterior(sbc_runs):
    """Negative control: draws shrunk by 0.3 about their mean must fail the same test."""
    truths, draws = sbc_runs
    centre = draws.mean(axis=1, keepdims=True)
    shrunk = centre + 0.3 * (draws - centre)
    ranks = _ranks(truths, shrunk)
    for j, name in enumerate(FREE):
        p = _uniformity_p(ranks[:, j])
        print(f"SBC negative control {name}: p = {p:.3g}")
        assert p < LEVEL, f"the overconfident posterior of {name} passed SBC (p = {p:.3g})"
