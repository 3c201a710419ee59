"""Pathwise conditioning against the dense joint posterior and the exact sequential simulation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gp_reference import circle, np_kernel

import bayes_gpdm  # noqa: F401  (float64, XLA flags)
from bayes_gpdm.dynamics.gp import DEFAULT_JITTER
from bayes_gpdm.dynamics.theta import by_state
from bayes_gpdm.errors import BayesGPDMError
from bayes_gpdm.metrics.scoring import crps_ensemble
from bayes_gpdm.predictive import rollouts_over_draws, transition_set
from bayes_gpdm.predictive.pathwise import along_path
from bayes_gpdm.switching.classifier import fit_classifier, state_logits_mean

# RBF-dominated (the Fourier features matter) and linear-dominated hyperparameters
RBF = {
    "log_rbf_variance": np.log(1.0),
    "log_lengthscale": np.log(0.5),
    "log_linear_variance": np.log(0.01),
    "log_noise_variance": np.log(1e-3),
}
LINEAR = {
    "log_rbf_variance": np.log(0.3),
    "log_lengthscale": np.log(0.8),
    "log_linear_variance": np.log(0.3),
    "log_noise_variance": np.log(4e-3),
}
Z_MAX = 4.5  # MC z-scores: with ~100 comparisons per test a false alarm is ~1e-3


def _dense_posterior(thetas, per_state, path, path_states):
    """Joint posterior mean and covariance of f along the path (block-diagonal over states)."""
    Xs = np.concatenate([X for X, _ in per_state])
    Ys = np.concatenate([Y for _, Y in per_state])
    ss = np.concatenate([np.full(len(X), s) for s, (X, _) in enumerate(per_state)])
    allx, alls = np.concatenate([Xs, path]), np.concatenate([ss, path_states])
    K = np.zeros((len(allx), len(allx)))
    for s, th in enumerate(thetas):
        idx = np.flatnonzero(alls == s)
        K[np.ix_(idx, idx)] = np_kernel(th, allx[idx], allx[idx])
    n = len(Xs)
    noise = np.array([np.exp(thetas[s]["log_noise_variance"]) for s in ss])
    Ktt = K[:n, :n] + np.diag(noise + DEFAULT_JITTER)
    Kpt, Kpp = K[n:, :n], K[n:, n:]
    return Kpt @ np.linalg.solve(Ktt, Ys), Kpp - Kpt @ np.linalg.solve(Ktt, Kpt.T)


def _two_states():
    Z = circle(30, 0.02, 0)
    X, Y = Z[:-1], Z[1:]
    s = (X[:, 1] > 0).astype(int)
    return Z, [(X[s == 0], Y[s == 0]), (X[s == 1], Y[s == 1])], s


@pytest.mark.parametrize("states", [1, 2])
def test_draws_at_fixed_inputs_have_the_dense_posterior_mean_and_covariance(states):
    """Over draws (fresh frequencies each), the moments at fixed inputs are the GP's exactly."""
    Z, per_state, _ = _two_states()
    if states == 1:
        per_state = [(Z[:-1], Z[1:])]
    thetas = [RBF, LINEAR][:states]
    theta_s = {k: jnp.asarray([th[k] for th in thetas]) for k in RBF}
    path = np.array([[0.9, 0.4, 0.1], [-0.2, 0.95, -0.2], [0.3, -0.9, 0.0], [1.6, 0.2, 0.5]])
    path_states = np.array([0, states - 1, 0, states - 1])
    data = transition_set(per_state)
    M = 4000
    keys = jax.random.split(jax.random.key(5), M)
    f = np.asarray(
        jax.jit(jax.vmap(lambda k: along_path(k, theta_s, data, path, path_states)))(keys)
    )  # (M, 4, 3)
    mean, cov = _dense_posterior(thetas, per_state, path, path_states)
    dev = f - f.mean(0)
    for j in range(3):  # each output column is an independent GP
        se = f[:, :, j].std(0) / np.sqrt(M)
        assert np.all(np.abs(f[:, :, j].mean(0) - mean[:, j]) < Z_MAX * se)
        prod = dev[:, :, None, j] * dev[:, None, :, j]  # (M, 4, 4)
        se_cov = prod.std(0) / np.sqrt(M)
        assert np.all(np.abs(prod.mean(0) - cov) < Z_MAX * se_cov + 1e-12)


def test_one_draw_is_one_function():
    """A draw evaluated twice at a point gives the same value; two keys give two functions."""
    Z, per_state, _ = _two_states()
    data = transition_set(per_state)
    theta_s = by_state(RBF, 2)
    path = np.array([[0.5, 0.5, 0.0], [0.9, -0.1, 0.2], [0.5, 0.5, 0.0]])
    a = np.asarray(along_path(jax.random.key(0), theta_s, data, path, [0, 1, 0]))
    b = np.asarray(along_path(jax.random.key(1), theta_s, data, path, [0, 1, 0]))
    np.testing.assert_array_equal(a[0], a[2])
    assert np.abs(a - b).max() > 1e-3


def _sample_sd_se(x, rng, num_boot=300):
    """Bootstrap standard error of the sample standard deviation of each column."""
    idx = rng.integers(0, len(x), (num_boot, len(x)))
    return x[idx].std(axis=1).std(axis=0)


def _crps_se(x, y, rng, num_boot=300):
    idx = rng.integers(0, len(x), (num_boot, len(x)))
    return np.std([crps_ensemble(x[i], y) for i in idx], axis=0)


def _compare(exact, pathwise, obs, rng):
    """Worst MC z-score of mean, sd, quantiles (5..95 %) and CRPS against ``obs``."""
    M = exact.shape[0]
    z = {}
    z["mean"] = np.abs(exact.mean(0) - pathwise.mean(0)) / np.hypot(
        exact.std(0) / np.sqrt(M), pathwise.std(0) / np.sqrt(M)
    )
    z["sd"] = np.abs(exact.std(0) - pathwise.std(0)) / np.hypot(
        _sample_sd_se(exact, rng), _sample_sd_se(pathwise, rng)
    )
    # the exact draws' quantile q: the pathwise fraction below it is q within binomial error
    qs = np.array([0.05, 0.25, 0.5, 0.75, 0.95])
    cut = np.quantile(exact, qs, axis=0)  # (5, d)
    frac = (pathwise[None] < cut[:, None]).mean(1)  # (5, d)
    z["quantiles"] = np.abs(frac - qs[:, None]) / np.sqrt(2 * qs * (1 - qs) / M)[:, None]
    z["crps"] = np.abs(crps_ensemble(exact, obs) - crps_ensemble(pathwise, obs)) / np.hypot(
        _crps_se(exact, obs, rng), _crps_se(pathwise, obs, rng)
    )
    return {k: float(np.max(v)) for k, v in z.items()}


def _both_methods(theta, states, num_draws, num_frequencies=None):
    Z, per_state, s = _two_states()
    kw = {}
    if states == 1:
        per_state = [(Z[:-1], Z[1:])]
    else:
        kw = dict(classify=state_logits_mean, classifier_params=fit_classifier(Z[:-1], s, 2).params)
    data = transition_set(per_state)
    draws = {k: np.full((num_draws, states), v) for k, v in theta.items()}
    run = dict(kind="simulate", **kw)
    exact = rollouts_over_draws(draws, data, Z[0], 51, key=jax.random.key(1), method="exact", **run)
    freq = {} if num_frequencies is None else {"num_frequencies": num_frequencies}
    path = rollouts_over_draws(draws, data, Z[0], 51, key=jax.random.key(2), **run, **freq)
    return Z, exact.latents, path.latents


@pytest.mark.parametrize("theta, states", [(RBF, 1), (LINEAR, 1), (RBF, 2)])
def test_pathwise_simulations_match_the_exact_ones_at_1_5_and_50_steps(theta, states):
    """The default (pathwise, NUM_FREQUENCIES) against exact sequential conditioning, with
    feedback through the states and the path: 1-, 5- and 50-step moments, quantiles and CRPS
    agree within Monte-Carlo error (2,000 draws each).
    """
    Z, exact, path = _both_methods(theta, states, 2000)
    rng = np.random.default_rng(0)
    for h in (1, 5, 50):
        worst = _compare(exact[:, h], path[:, h], Z[h % 30], rng)
        assert max(worst.values()) < Z_MAX, (h, worst)


def test_the_comparison_detects_too_few_frequencies():
    """Negative control: one Fourier frequency makes each function draw a single sinusoid, and
    the same comparison tells it from the exact method.
    """
    Z, exact, path = _both_methods(RBF, 1, 2000, num_frequencies=1)
    rng = np.random.default_rng(0)
    worst = max(max(_compare(exact[:, h], path[:, h], Z[h % 30], rng).values()) for h in (5, 50))
    assert worst > Z_MAX


def test_options_are_checked():
    Z = circle(10, 0.0, 0)
    data = transition_set([(Z[:-1], Z[1:])])
    draws = {k: np.zeros(2) for k in RBF}
    with pytest.raises(BayesGPDMError, match="method must be one of"):
        rollouts_over_draws(draws, data, Z[0], 5, kind="simulate", key=jax.random.key(0),
                            method="fast")  # fmt: skip
    with pytest.raises(BayesGPDMError, match="num_frequencies"):
        rollouts_over_draws(draws, data, Z[0], 5, kind="simulate", key=jax.random.key(0),
                            num_frequencies=0)  # fmt: skip
