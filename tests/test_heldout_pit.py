"""The held-out one-step predictive as moments and its probability integral transform (PIT).

References: dense numpy Gaussian conditioning with the kernel written out (RBF + linear +
noise), the normal CDF of scipy, and calibration on data drawn from the GP itself.
"""

import numpy as np
import pytest
import scipy.stats

import bayes_gpdm  # noqa: F401  (float64)
from bayes_gpdm.inference.comparison import (
    heldout_moments_switched,
    heldout_over_draws,
    heldout_pointwise_switched,
)
from bayes_gpdm.metrics.calibration import pit_calibration

JITTER = 1e-8
THETA = {
    "log_rbf_variance": np.log(0.8),
    "log_lengthscale": np.log(0.7),
    "log_linear_variance": np.log(0.3),
    "log_noise_variance": np.log(0.05),
}


def heldout_pit(*args):
    """The PIT of :func:`heldout_over_draws`."""
    return heldout_over_draws(*args)[1]


def _k(A, B, th):
    sq = np.sum((A[:, None, :] - B[None]) ** 2, axis=-1)
    rbf = np.exp(th["log_rbf_variance"]) * np.exp(-0.5 * sq / np.exp(th["log_lengthscale"]) ** 2)
    return rbf + np.exp(th["log_linear_variance"]) * A @ B.T


def _dense(th, X, Y, Xs):
    """Predictive mean and variance (noise and jitter included) by numpy solves."""
    noise = np.exp(th["log_noise_variance"]) + JITTER
    K = _k(X, X, th) + noise * np.eye(len(X))
    Ks = _k(Xs, X, th)
    mean = Ks @ np.linalg.solve(K, Y)
    var = np.diag(_k(Xs, Xs, th)) - np.sum(Ks * np.linalg.solve(K, Ks.T).T, axis=1) + noise
    return mean, var


def _two_states(rng):
    sets = [(rng.normal(size=(9, 2)), rng.normal(size=(9, 2))) for _ in range(2)]
    theta = {k: np.array([v, v + 0.3]) for k, v in THETA.items()}  # one θ per state
    return sets, theta


def test_moments_are_the_dense_conditional_of_each_points_state():
    rng = np.random.default_rng(0)
    sets, theta = _two_states(rng)
    Xs = rng.normal(size=(5, 2))
    states = np.array([0, 1, 1, 0, 1])
    mean, var = heldout_moments_switched(theta, sets, Xs, states)
    for s in (0, 1):
        th = {k: v[s] for k, v in theta.items()}
        m, v = _dense(th, *sets[s], Xs)
        rows = states == s
        np.testing.assert_allclose(np.asarray(mean)[rows], m[rows], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(np.asarray(var)[rows], v[rows], rtol=1e-9)
    # the Gaussian of those moments has the held-out log density
    Ys = rng.normal(size=(5, 2))
    want = scipy.stats.norm.logpdf(Ys, np.asarray(mean), np.sqrt(np.asarray(var))[:, None])
    got = heldout_pointwise_switched(theta, sets, Xs, Ys, states)
    np.testing.assert_allclose(np.asarray(got), want.sum(axis=1), rtol=1e-10)


def test_pit_is_the_mixture_cdf_over_draws_each_with_its_states():
    rng = np.random.default_rng(1)
    sets, theta = _two_states(rng)
    M = 3
    draws = {k: v[None] + 0.1 * rng.normal(size=(M, 2)) for k, v in theta.items()}
    Xs, Ys = rng.normal(size=(4, 2)), rng.normal(size=(4, 2))
    states = rng.integers(0, 2, size=(M, 4))
    u = heldout_pit(draws, sets, Xs, Ys, states)
    want = np.zeros((4, 2))
    for m in range(M):
        for j in range(4):
            th = {k: v[m, states[m, j]] for k, v in draws.items()}
            mu, var = _dense(th, *sets[states[m, j]], Xs[j : j + 1])
            want[j] += scipy.stats.norm.cdf(Ys[j], mu[0], np.sqrt(var[0])) / M
    np.testing.assert_allclose(u, want, rtol=1e-9)


def test_a_draw_whose_factorisation_fails_is_left_out():
    rng = np.random.default_rng(2)
    sets, theta = _two_states(rng)
    draws = {k: np.stack([v, v]) for k, v in theta.items()}
    draws["log_noise_variance"] = draws["log_noise_variance"].copy()
    draws["log_noise_variance"][1] = np.nan  # outside the support: K not finite
    Xs, Ys = rng.normal(size=(3, 2)), rng.normal(size=(3, 2))
    states = np.zeros((2, 3), dtype=int)
    both = heldout_pit(draws, sets, Xs, Ys, states)
    first = heldout_pit({k: v[:1] for k, v in draws.items()}, sets, Xs, Ys, states[:1])
    np.testing.assert_allclose(both, first)
    failed = heldout_pit({k: v[1:] for k, v in draws.items()}, sets, Xs, Ys, states[1:])
    assert np.isnan(failed).all()


def test_log_densities_over_draws_are_each_draws_pointwise_densities():
    rng = np.random.default_rng(4)
    sets, theta = _two_states(rng)
    M = 4
    draws = {k: v[None] + 0.2 * rng.normal(size=(M, 2)) for k, v in theta.items()}
    draws["log_noise_variance"][2, 1] = np.nan  # draw 2 fails where it uses state 1
    Xs, Ys = rng.normal(size=(6, 2)), rng.normal(size=(6, 2))
    states = rng.integers(0, 2, size=(M, 6))
    states[2, 0] = 1
    log_density, _ = heldout_over_draws(draws, sets, Xs, Ys, states)
    for m in range(M):
        th = {k: v[m] for k, v in draws.items()}
        want = np.asarray(heldout_pointwise_switched(th, sets, Xs, Ys, states[m]))
        np.testing.assert_allclose(log_density[m], want, rtol=1e-10)
    assert log_density[2, 0] == -np.inf
    with pytest.raises(Exception, match="test_states must lie in"):
        heldout_over_draws(draws, sets, Xs, Ys, states + 1)


def test_state_probabilities_weigh_the_states_gps_into_a_mixture():
    """Weights ``w_mjs``: the log density is ``log Σ_s w Π_c N(y; μ_s, σ²_s)`` and the PIT
    ``Σ_s w Φ``, each state's moments by dense numpy conditioning; one-hot weights are the
    integer states exactly, and a state of zero weight may fail without harm."""
    rng = np.random.default_rng(8)
    sets, theta = _two_states(rng)
    M, n = 3, 5
    draws = {k: v[None] + 0.1 * rng.normal(size=(M, 2)) for k, v in theta.items()}
    Xs, Ys = rng.normal(size=(n, 2)), rng.normal(size=(n, 2))
    w = rng.dirichlet([1.0, 1.0], size=(M, n))
    log_density, u = heldout_over_draws(draws, sets, Xs, Ys, w)
    want_ld, want_u = np.zeros((M, n)), np.zeros((n, 2))
    for m in range(M):
        dens = np.zeros(n)
        for s in (0, 1):
            th = {k: v[m, s] for k, v in draws.items()}
            mu, var = _dense(th, *sets[s], Xs)
            sd = np.sqrt(var)[:, None]
            dens += w[m, :, s] * np.prod(scipy.stats.norm.pdf(Ys, mu, sd), axis=1)
            want_u += w[m, :, s, None] * scipy.stats.norm.cdf(Ys, mu, sd) / M
        want_ld[m] = np.log(dens)
    np.testing.assert_allclose(log_density, want_ld, rtol=1e-10)
    np.testing.assert_allclose(u, want_u, rtol=1e-9)
    # one-hot weights are the plug-in states, to the last bit
    states = rng.integers(0, 2, size=(M, n))
    hard = heldout_over_draws(draws, sets, Xs, Ys, states)
    soft = heldout_over_draws(draws, sets, Xs, Ys, np.eye(2)[states])
    np.testing.assert_array_equal(hard[0], soft[0])
    np.testing.assert_allclose(hard[1], soft[1], rtol=1e-15)
    # a failed state: harmless where its weight is 0, -inf (and out of the PIT) where it is not
    draws["log_noise_variance"][0, 1] = np.nan
    w[0, 0] = [1.0, 0.0]
    ld, _ = heldout_over_draws(draws, sets, Xs, Ys, w)
    assert np.isfinite(ld[0, 0]) and np.all(ld[0, 1:] == -np.inf) and np.isfinite(ld[1:]).all()
    with pytest.raises(Exception, match="sum to one"):
        heldout_over_draws(draws, sets, Xs, Ys, w * 2)


def _gp_replications(noise_scale: float, reps: int = 60, n: int = 25, n_test: int = 8):
    """PIT values of test points drawn jointly with the training data from the GP (true θ),
    scored with the noise variance scaled by ``noise_scale``."""
    rng = np.random.default_rng(3)
    th = {k: np.asarray([v]) for k, v in THETA.items()}
    scored = dict(th, log_noise_variance=th["log_noise_variance"] + np.log(noise_scale))
    out = []
    for _ in range(reps):
        X = rng.uniform(-2, 2, size=(n + n_test, 1))
        K = _k(X, X, THETA) + (np.exp(THETA["log_noise_variance"]) + JITTER) * np.eye(len(X))
        Y = np.linalg.cholesky(K) @ rng.normal(size=(len(X), 2))  # two independent columns
        u = heldout_pit(scored, [(X[:n], Y[:n])], X[n:], Y[n:], np.zeros((1, n_test), dtype=int))
        out.append(u)
    return np.concatenate(out)


def test_pit_is_uniform_on_data_drawn_from_the_gp_and_not_when_overconfident():
    u = _gp_replications(1.0)
    assert scipy.stats.kstest(u.ravel(), "uniform").pvalue > 1e-3
    cal = pit_calibration(u)
    for level in ("0.5", "0.8", "0.95"):  # 960 values; 4 binomial sd at most ~0.065
        assert abs(cal["coverage"][level] - float(level)) < 0.07, cal
    # a predictive whose noise is a tenth of the truth's is overconfident: low coverage
    over = pit_calibration(_gp_replications(0.1))
    assert over["coverage"]["0.5"] < 0.35 and over["ks_distance"] > 3 * cal["ks_distance"]


def test_pit_calibration_counts_and_its_empty_case():
    u = np.array([0.5, 0.3, 0.74, 0.76, 0.02, 0.99, np.nan])
    c = pit_calibration(u)
    assert c["num_values"] == 6
    assert c["coverage"]["0.5"] == pytest.approx(3 / 6)  # |u - 1/2| <= 0.25
    assert c["coverage"]["0.95"] == pytest.approx(4 / 6)  # 0.02 and 0.99 outside [.025, .975]
    assert c["ks_distance"] == pytest.approx(scipy.stats.kstest(u[:6], "uniform").statistic)
    empty = pit_calibration(np.array([np.nan]))
    assert empty["num_values"] == 0 and empty["coverage"]["0.5"] is None


# ------------------------------------------------------------------------------- LOO-PIT


def _dense_loo(th, X, Y):
    """Leave-one-out predictive mean and sd of every target, by conditioning on the others."""
    n = len(X)
    mu, sd = np.zeros_like(Y), np.zeros(n)
    for i in range(n):
        keep = np.arange(n) != i
        m, v = _dense(th, X[keep], Y[keep], X[i : i + 1])
        mu[i], sd[i] = m[0], np.sqrt(v[0])
    return mu, sd


def test_loo_terms_are_the_loo_densities_and_the_standardised_loo_residuals():
    from bayes_gpdm.inference.comparison import loo_pointwise_switched, loo_terms_switched

    rng = np.random.default_rng(5)
    sets, theta = _two_states(rng)
    terms = np.asarray(loo_terms_switched(theta, sets))
    np.testing.assert_allclose(terms[:, 0], np.asarray(loo_pointwise_switched(theta, sets)))
    for s, (X, Y) in enumerate(sets):
        th = {k: v[s] for k, v in theta.items()}
        mu, sd = _dense_loo(th, X, Y)
        rows = slice(9 * s, 9 * (s + 1))  # state-major
        np.testing.assert_allclose(terms[rows, 1:], (Y - mu) / sd[:, None], rtol=1e-7, atol=1e-9)


def test_loo_pit_matches_arviz_loo_pit_on_predictive_draws():
    """The closed-form Gaussian CDF against ArviZ's weighted ECDF of predictive draws (one per
    posterior draw, the same PSIS weights): equal within the draws' Monte-Carlo error."""
    import arviz as az

    from bayes_gpdm.inference.comparison import loo_pit, loo_terms_switched, pointwise_over_draws

    rng = np.random.default_rng(6)
    X = rng.uniform(-2, 2, size=(14, 1))
    Y = np.sin(2 * X) + 0.2 * rng.normal(size=X.shape)
    M = 4000
    draws = {k: v + 0.15 * rng.normal(size=M) for k, v in THETA.items()}
    terms = pointwise_over_draws(loo_terms_switched, draws, [(X, Y)])  # (M, n, 2)
    u, k = loo_pit(terms[..., 0], terms[..., 1:])
    assert u.shape == (14, 1) and np.all(k < 0.7)
    # a predictive draw per posterior draw: y_rep = y - r σ + σ ε, since r = (y - μ) / σ
    sd = np.stack([_dense_loo({kk: v[m] for kk, v in draws.items()}, X, Y)[1] for m in range(300)])
    mu = Y[None, :, 0] - terms[:300, :, 1] * sd
    y_rep = mu + sd * rng.normal(size=mu.shape)
    lw, _ = az.psislw(-terms[:300, :, 0].T)
    ref = az.loo_pit(y=Y[:, 0], y_hat=y_rep.T, log_weights=lw)
    u300, _ = loo_pit(terms[:300, :, 0], terms[:300, :, 1:])
    np.testing.assert_allclose(u300[:, 0], ref, atol=0.12)  # one draw each: ~1/sqrt(ESS)
    assert np.mean(np.abs(u300[:, 0] - ref)) < 0.05


def test_loo_pit_is_uniform_on_data_drawn_from_the_gp():
    from bayes_gpdm.inference.comparison import loo_pit, loo_terms_switched

    rng = np.random.default_rng(7)
    th = {k: np.asarray(v) for k, v in THETA.items()}
    us = []
    for _ in range(40):
        X = rng.uniform(-2, 2, size=(20, 1))
        K = _k(X, X, THETA) + (np.exp(THETA["log_noise_variance"]) + JITTER) * np.eye(20)
        Y = np.linalg.cholesky(K) @ rng.normal(size=(20, 2))
        terms = np.asarray(loo_terms_switched(th, [(X, Y)]))[None]  # one draw: the truth
        us.append(loo_pit(np.repeat(terms[..., 0], 2, 0), np.repeat(terms[..., 1:], 2, 0))[0])
    u = np.concatenate(us)
    assert scipy.stats.kstest(u.ravel(), "uniform").pvalue > 1e-3
