"""The AR-HMM baseline (dynamax's, fitted by our EM loop) against independent references: brute
force over every state sequence, recovery of simulated states, and the held-out one-step density.
"""

import itertools

import numpy as np
import pytest
from scipy.stats import invgamma, invwishart, matrix_normal, multivariate_normal

from bayes_gpdm.errors import BayesGPDMError
from bayes_gpdm.inference.arhmm import COVARIANCES, EmissionPrior, fit_arhmm
from bayes_gpdm.inference.hmm import stationary_distribution
from bayes_gpdm.inference.state_labels import co_occurrence, matching


def brute_force_log_likelihood(fit, segment, start):
    """``log p(z_2 .. z_T | z_1)`` of one segment by summing over all ``K^(T-1)`` sequences."""
    X, Y = segment[:-1], segment[1:]
    K, P = fit.num_states, fit.transition_matrix
    dens = np.array(
        [
            [
                multivariate_normal(fit.weights[k] @ x + fit.biases[k], fit.covariances[k]).pdf(y)
                for k in range(K)
            ]
            for x, y in zip(X, Y, strict=True)
        ]
    )
    total = 0.0
    for seq in itertools.product(range(K), repeat=len(X)):
        p = start[seq[0]] * dens[0, seq[0]]
        for t in range(1, len(seq)):
            p *= P[seq[t - 1], seq[t]] * dens[t, seq[t]]
        total += p
    return np.log(total)


def simulate(rng, A, b, S, P, T, z0):
    K = len(A)
    s = np.zeros(T - 1, dtype=int)
    z = np.zeros((T, z0.size))
    z[0] = z0
    s[0] = rng.integers(K)
    for t in range(T - 1):
        if t:
            s[t] = rng.choice(K, p=P[s[t - 1]])
        z[t + 1] = rng.multivariate_normal(A[s[t]] @ z[t] + b[s[t]], S[s[t]])
    return z, s


@pytest.fixture(scope="module", params=COVARIANCES)
def tiny(request):
    """Two short segments (5 and 4 frames) in d = 2, and a 2-state fit to them."""
    rng = np.random.default_rng(3)
    segs = [rng.normal(size=(5, 2)).cumsum(0), rng.normal(size=(4, 2)).cumsum(0)]
    return segs, fit_arhmm(segs, 2, num_restarts=2, prior_weight=3.0, covariance=request.param)


def test_training_log_likelihood_is_the_sum_over_every_state_sequence(tiny):
    segs, fit = tiny
    brute = sum(brute_force_log_likelihood(fit, s, fit.initial_probs) for s in segs)
    assert fit.log_likelihood == pytest.approx(brute, rel=1e-9, abs=1e-9)
    assert fit.states.shape == (7,) and set(fit.states) <= {0, 1}
    assert np.isfinite(fit.restart_log_posteriors).all()
    assert fit.log_posterior == pytest.approx(fit.restart_log_posteriors.max())
    if fit.covariance == "diagonal":
        off = fit.covariances * (1 - np.eye(2))
        assert np.all(off == 0)


@pytest.mark.parametrize("diagonal", [False, True])
def test_emission_prior_density_is_scipys_matrix_normal_times_inverse_wishart(diagonal):
    rng = np.random.default_rng(5)
    X, Y = rng.normal(size=(30, 3)), rng.normal(size=(30, 3))
    prior = EmissionPrior.pooled(X, Y, 6.0, diagonal=diagonal)
    A, b = rng.normal(size=(2, 3, 3)), rng.normal(size=(2, 3))
    S = np.stack([np.diag(rng.uniform(0.5, 2, 3)) for _ in range(2)])
    if not diagonal:
        S = S + 0.3 * np.ones((3, 3))
    expected = 0.0
    for k in range(2):
        Ab = np.hstack([A[k], b[k][:, None]])
        mn = matrix_normal(prior.M0, S[k], np.linalg.inv(prior.Lambda0)).logpdf(Ab)
        if diagonal:
            v = np.diag(S[k])
            cov = invgamma(prior.nu0 / 2, scale=np.diag(prior.Psi0) / 2).logpdf(v).sum()
        else:
            cov = invwishart(prior.nu0, prior.Psi0).logpdf(S[k])
        expected += mn + cov
    assert float(prior.log_density(A, b, S)) == pytest.approx(expected, rel=1e-10)


def test_heldout_one_step_density_is_the_brute_force_prequential_score(tiny):
    segs, fit = tiny
    rng = np.random.default_rng(4)
    held = [rng.normal(size=(5, 2)).cumsum(0), rng.normal(size=(3, 2)).cumsum(0)]
    res = fit.one_step_log_density(held)
    pi = stationary_distribution(fit.transition_matrix)
    np.testing.assert_allclose(pi @ fit.transition_matrix, pi, atol=1e-12)
    # log p(z_{t+1} | z_1..z_t) = log p(z_2..z_{t+1} | z_1) - log p(z_2..z_t | z_1), by brute force
    expected = []
    for h in held:
        cum = [0.0] + [brute_force_log_likelihood(fit, h[: t + 2], pi) for t in range(len(h) - 1)]
        expected.extend(np.diff(cum))
    np.testing.assert_allclose(res["per_transition"], expected, rtol=1e-9, atol=1e-9)
    assert res["num_transitions"] == 6
    assert res["total"] == pytest.approx(sum(expected))
    assert res["mean_per_transition"] == pytest.approx(sum(expected) / 6)


def test_states_of_a_simulated_two_state_arhmm_are_recovered():
    rng = np.random.default_rng(0)

    def rot(a):
        return 0.95 * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])

    A = [rot(0.3), rot(-0.5)]
    b = [np.array([0.5, 0.0]), np.array([-0.5, 0.3])]
    S = [0.01 * np.eye(2), 0.02 * np.eye(2)]
    P = np.array([[0.95, 0.05], [0.08, 0.92]])
    segs, truth = [], []
    for T in (250, 150):  # two segments of different lengths
        z, s = simulate(rng, A, b, S, P, T, np.zeros(2))
        segs.append(z)
        truth.append(s)
    truth = np.concatenate(truth)
    fit = fit_arhmm(segs, 2, num_restarts=3, seed=1)
    sigma = matching(co_occurrence(fit.states, truth, 2, 2))
    accuracy = np.mean(sigma[fit.states] == truth)
    assert accuracy >= 0.9, accuracy
    # and the dynamics: the matched states' A close to the true ones
    for k in range(2):
        np.testing.assert_allclose(fit.weights[k], A[sigma[k]], atol=0.1)
    assert fit.converged
    # any seed a user may give (k-means' legacy seeding takes only values below 2**32)
    big = fit_arhmm(segs, 2, num_restarts=2, seed=2**31 - 1)
    assert np.isfinite(big.log_posterior)


def test_bad_inputs_are_named():
    with pytest.raises(BayesGPDMError, match="no transition"):
        fit_arhmm([np.zeros((1, 2))], 2)
    with pytest.raises(BayesGPDMError, match="num_states"):
        fit_arhmm([np.zeros((5, 2))], 0)
    with pytest.raises(BayesGPDMError, match="covariance must be one of full, diagonal"):
        fit_arhmm([np.zeros((5, 2))], 2, covariance="spherical")
