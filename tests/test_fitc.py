"""FITC, the inducing-point solver of the GP core, against closed forms and dense references."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats

import bayes_gpdm  # noqa: F401  (turns on float64)
from bayes_gpdm.dynamics import (
    DEFAULT_JITTER,
    INDUCING_JITTER,
    FITCPosterior,
    condition,
    condition_fitc,
    fitc_log_likelihood,
    fitc_solver,
    gpdm_kernel,
    inducing_inputs,
    log_marginal_likelihood,
    predict,
    resolve_inducing,
)
from bayes_gpdm.dynamics.kernels import LOG_BOUND
from bayes_gpdm.errors import BayesGPDMError
from bayes_gpdm.inference import default_priors
from bayes_gpdm.inference.ensemble import gpdm_log_posterior

THETA = {
    "log_rbf_variance": 0.2,
    "log_lengthscale": 0.3,
    "log_linear_variance": -1.0,
    "log_noise_variance": -3.0,
}
N, M, D = 40, 9, 3


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(3)
    X = rng.normal(size=(N, D))
    Y = np.sin(X) + 0.1 * rng.normal(size=(N, D))
    return X, Y


def _dense_fitc(theta, X, U, jitter=DEFAULT_JITTER):
    """The FITC covariance written out in numpy: Q + diag(K - Q) + (noise + jitter) I."""
    a, ell, lin, noise = (np.exp(theta[k]) for k in THETA)

    def k(A, B):
        sq = np.sum((A[:, None] - B[None]) ** 2, axis=-1)
        return a * np.exp(-0.5 * sq / ell**2) + lin * A @ B.T

    Kuu = k(U, U)
    Kuu = Kuu + INDUCING_JITTER * np.mean(np.diag(Kuu)) * np.eye(len(U))
    Kux = k(U, X)
    Q = Kux.T @ np.linalg.solve(Kuu, Kux)
    C = Q + np.diag(np.diag(k(X, X)) - np.diag(Q) + noise + jitter)
    return C, k, Kuu


def test_inducing_inputs_farthest_point_rule():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(50, 3))
    U = inducing_inputs(X, 10)
    assert U.shape == (10, 3)
    np.testing.assert_array_equal(U, inducing_inputs(X.copy(), 10))  # deterministic
    rows = [int(np.flatnonzero((X == u).all(axis=1))[0]) for u in U]
    assert len(set(rows)) == 10  # distinct rows of X
    assert rows[0] == int(np.argmin(np.sum((X - X.mean(0)) ** 2, axis=1)))  # nearest the mean
    for i in range(1, 10):  # each next one is the farthest from those chosen before it
        d = np.min(np.sum((X[:, None] - U[None, :i]) ** 2, axis=-1), axis=1)
        assert np.isclose(d[rows[i]], d.max())
    assert inducing_inputs(X, 80).shape == (50, 3)  # M >= N: every row
    with pytest.raises(BayesGPDMError):
        inducing_inputs(X, 0)


def test_resolve_inducing():
    assert resolve_inducing([229, 1806], "auto") == (None, 64)
    assert resolve_inducing([229, 1806], 100) == (100, 100)
    assert resolve_inducing([50], 100) == (None,)  # M >= N: the exact GP
    assert resolve_inducing([1806], None) == resolve_inducing([1806], 0) == (None,)
    with pytest.raises(BayesGPDMError):
        resolve_inducing([10], "fast")


def test_fitc_with_every_input_is_exact(data):
    """U = X: Q = K, diag(K - Q) = 0, so FITC is the exact likelihood (up to j_U ~ 1e-8)."""
    X, Y = data
    k = gpdm_kernel(THETA)
    exact = float(log_marginal_likelihood(k, X, Y))
    fitc = float(fitc_log_likelihood(k, X, Y, X))
    assert abs(fitc - exact) <= 1e-8 * abs(exact)
    # and the predictive: FITC with U = X is the exact GP's
    Xs = np.random.default_rng(1).normal(size=(6, D))
    m_e, v_e = predict(condition(k, X, Y), Xs)
    m_f, v_f = predict(condition_fitc(k, X, Y, X), Xs)
    np.testing.assert_allclose(m_f, m_e, atol=1e-6)
    np.testing.assert_allclose(v_f, v_e, atol=1e-6)


def test_fitc_density_against_dense_multivariate_normal(data):
    X, Y = data
    U = inducing_inputs(X, M)
    C, _, _ = _dense_fitc(THETA, X, U)
    ref = sum(scipy.stats.multivariate_normal(np.zeros(N), C).logpdf(Y[:, j]) for j in range(D))
    solver = fitc_solver(gpdm_kernel(THETA), X, U)
    np.testing.assert_allclose(float(solver.log_normal(Y)), ref, rtol=1e-11)
    np.testing.assert_allclose(solver.solve(Y), np.linalg.solve(C, Y), rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(2 * float(solver.half_log_det()), np.linalg.slogdet(C)[1])
    # the FITC approximation is not the exact GP with M < N
    assert (
        abs(float(solver.log_normal(Y)) - float(log_marginal_likelihood(gpdm_kernel(THETA), X, Y)))
        > 1e-3
    )


def test_fitc_predictive_against_dense(data):
    """μ = Q_zX C⁻¹ Y and σ² = k(z,z) - Q_zX C⁻¹ Q_Xz, written out densely."""
    X, Y = data
    U = inducing_inputs(X, M)
    C, k, Kuu = _dense_fitc(THETA, X, U)
    Xs = np.random.default_rng(2).normal(size=(7, D))
    Qsx = k(U, Xs).T @ np.linalg.solve(Kuu, k(U, X))
    post = condition_fitc(gpdm_kernel(THETA), X, Y, U)
    assert isinstance(post, FITCPosterior) and bool(post.ok)
    mean, var = predict(post, Xs)
    np.testing.assert_allclose(mean, Qsx @ np.linalg.solve(C, Y), rtol=1e-9, atol=1e-11)
    ref_var = np.diag(k(Xs, Xs)) - np.sum(Qsx * np.linalg.solve(C, Qsx.T).T, axis=1)
    np.testing.assert_allclose(var, ref_var, rtol=1e-9, atol=1e-11)
    _, var_noise = predict(post, Xs, include_noise=True)
    np.testing.assert_allclose(
        var_noise - var, np.exp(THETA["log_noise_variance"]) + DEFAULT_JITTER
    )


@jax.jit
def _fitc_value_and_grad(theta, X, Y, U):
    """Compiled once for every extreme θ below."""
    return jax.value_and_grad(lambda t: fitc_log_likelihood(gpdm_kernel(t), X, Y, U))(theta)


@pytest.mark.parametrize(
    "extreme",
    [
        {"log_lengthscale": -LOG_BOUND},
        {"log_lengthscale": LOG_BOUND},
        {"log_noise_variance": -LOG_BOUND},
        {"log_rbf_variance": LOG_BOUND, "log_noise_variance": -LOG_BOUND},
        {"log_noise_variance": LOG_BOUND + 1.0},  # outside the support: -inf
        {"log_rbf_variance": np.nan},
    ],
)
def test_fitc_gradients_finite_at_extreme_theta(data, extreme):
    X, Y = data
    U = jnp.asarray(inducing_inputs(X, M))
    theta = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in {**THETA, **extreme}.items()}
    value, grad = _fitc_value_and_grad(theta, X, Y, U)
    assert not np.isnan(float(value))
    assert all(np.isfinite(float(g)) for g in grad.values())
    inside = all(np.isfinite(v) and abs(v) <= LOG_BOUND for v in theta.values())
    if not inside:
        assert float(value) == -np.inf
        assert all(float(g) == 0.0 for g in grad.values())
        mean, var = predict(condition_fitc(gpdm_kernel(theta), X, Y, U), X[:2])
        assert np.all(np.isnan(mean)) and np.all(np.isnan(var))  # a flagged predictive


def test_failed_inducing_factorisation_is_minus_inf(data):
    """Duplicated inducing inputs with no jitter cannot be factorised: -inf, finite gradient."""
    from bayes_gpdm.dynamics.solver import factorize_fitc

    X, Y = data
    k = gpdm_kernel(THETA)
    U = np.concatenate([X[:3], X[:3]])

    def value(t):
        kt = gpdm_kernel(t)
        return factorize_fitc(kt(U, U) - 1e-3 * jnp.eye(6), kt(U, X), kt.diag(X), 0.05).log_normal(
            Y
        )

    theta = {n: jnp.asarray(v) for n, v in THETA.items()}
    assert not bool(factorize_fitc(k(U, U) - 1e-3 * jnp.eye(6), k(U, X), k.diag(X), 0.05).ok)
    v, g = jax.value_and_grad(value)(theta)
    assert float(v) == -np.inf and all(np.isfinite(float(x)) for x in g.values())


def test_log_posterior_uses_fitc_per_set(data):
    X, Y = data
    U = jnp.asarray(inducing_inputs(X, M))
    priors = default_priors(X, Y)
    theta = {k: jnp.asarray(v) for k, v in THETA.items()}
    pair = (jnp.asarray(X), jnp.asarray(Y))
    exact = gpdm_log_posterior(theta, [pair, pair], priors, {}, DEFAULT_JITTER)
    mixed = gpdm_log_posterior(theta, [pair, pair], priors, {}, DEFAULT_JITTER, (None, U))
    k = gpdm_kernel(theta)
    diff = fitc_log_likelihood(k, X, Y, U) - log_marginal_likelihood(k, X, Y)
    np.testing.assert_allclose(float(mixed - exact), float(diff), rtol=1e-10)


@pytest.mark.slow
def test_six_walks_fitc_posterior_means_match_exact():
    """On bench speed's six walks (N = 229), FITC with M = 64 moves every posterior mean of θ by
    at most 0.1 exact-posterior sd. Both runs: the library's emcee sampler, the same priors and
    seed (common random numbers, so the difference measures the approximation, not Monte Carlo
    noise), a fixed 200 steps of 4 ensembles. Negative control: FITC with M = 4 inducing inputs
    must fail the same check (the check can see an approximation that changes the posterior).
    """
    from bayes_gpdm.bench.speed import load_problem, size_clips
    from bayes_gpdm.inference import sample_gpdm

    prob = load_problem(size_clips("six_walks"))
    X, Y = prob.X, prob.Y
    priors = default_priors(X, Y)
    run = dict(seed=11, priors=priors, max_steps=200, check_every=200, warn=False)

    def moments(inducing):
        res = sample_gpdm([(X, Y)], inducing=inducing, **run)
        flat = res.chains.reshape(-1, res.chains.shape[-1])
        return flat.mean(axis=0), flat.std(axis=0, ddof=1)

    mean_exact, sd_exact = moments(None)
    mean_fitc, _ = moments(64)
    delta = (mean_fitc - mean_exact) / sd_exact
    assert np.all(np.abs(delta) <= 0.1), delta
    mean_poor, _ = moments(4)
    assert np.max(np.abs((mean_poor - mean_exact) / sd_exact)) > 0.1


def test_inducing_option_reaches_the_samplers():
    from bayes_gpdm.cli import build_parser
    from bayes_gpdm.experiment.sample import PosteriorSettings, emcee_options

    args = build_parser().parse_args(["report", "walk", "--inducing", "64"])
    assert args.inducing == 64
    assert build_parser().parse_args(["report", "walk"]).inducing is None  # the settings' default
    assert PosteriorSettings().inducing == "auto"
    assert emcee_options(PosteriorSettings(inducing=32))["inducing"] == 32
    for bad in ("fast", -1, 2.5):
        with pytest.raises(BayesGPDMError):
            PosteriorSettings(inducing=bad)


def test_fitc_loo_against_dense_conditionals(data):
    """log p(y_i | y_-i) under N(0, C): the O(N M²) closed form against each Gaussian
    conditional computed from the dense FITC covariance."""
    from bayes_gpdm.inference import loo_pointwise, loo_pointwise_fitc

    X, Y = data
    U = inducing_inputs(X, M)
    C, _, _ = _dense_fitc(THETA, X, U)
    theta = {k: jnp.asarray(v) for k, v in THETA.items()}
    got = np.asarray(loo_pointwise_fitc(theta, X, Y, U))
    for i in (0, 17, N - 1):
        rest = np.delete(np.arange(N), i)
        w = np.linalg.solve(C[np.ix_(rest, rest)], C[rest, i])
        mean, var = Y[rest].T @ w, C[i, i] - C[i, rest] @ w
        ref = scipy.stats.norm(mean, np.sqrt(var)).logpdf(Y[i]).sum()
        np.testing.assert_allclose(got[i], ref, rtol=1e-9)
    # with U = X it is the exact GP's leave-one-out
    np.testing.assert_allclose(
        loo_pointwise_fitc(theta, X, Y, X), loo_pointwise(theta, X, Y), rtol=1e-7
    )
