"""Priors on the GPDM log hyperparameters against scipy, Monte Carlo bands and the data scale."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats

import bayes_gpdm  # noqa: F401  (turns on float64)
from bayes_gpdm.dynamics import GPDM_PARAMS
from bayes_gpdm.dynamics.model import fit_gpdm, initial_gpdm_theta, map_starts, stack_transitions
from bayes_gpdm.inference import (
    GPDMPriors,
    LogNormalPrior,
    default_priors,
    log_prior,
    prior_predictive_rollouts,
    sample_prior,
)
from bayes_gpdm.inference.priors import LENGTHSCALE_SD, LINEAR_LOG_SHARE, LINEAR_SD, VARIANCE_SD


@pytest.fixture(scope="module")
def data():
    """A noisy circle: 24 transitions in 2-D."""
    rng = np.random.default_rng(11)
    t = np.linspace(0.0, 2.0 * np.pi, 25)
    Z = np.stack([np.cos(t), np.sin(t)], axis=1) + 0.02 * rng.normal(size=(25, 2))
    return Z[:-1], Z[1:]


@pytest.fixture(scope="module")
def priors(data):
    return default_priors(*data)


def test_log_prior_is_the_sum_of_normal_log_densities(priors):
    theta = {"log_rbf_variance": -0.3, "log_lengthscale": 0.7, "log_noise_variance": -5.0}
    expected = sum(
        scipy.stats.norm.logpdf(v, loc=priors[n].mean, scale=priors[n].sd) for n, v in theta.items()
    )
    got = log_prior({n: jnp.asarray(v) for n, v in theta.items()}, priors)
    np.testing.assert_allclose(float(got), expected, rtol=1e-12)
    # jittable, with the priors traced
    np.testing.assert_allclose(float(jax.jit(log_prior)(theta, priors)), expected, rtol=1e-12)


def test_array_valued_entries_sum_over_elements(priors):
    values = np.array([-1.0, 0.0, 2.0])
    expected = scipy.stats.norm.logpdf(values, priors["log_lengthscale"].mean, LENGTHSCALE_SD).sum()
    got = log_prior({"log_lengthscale": jnp.asarray(values)}, priors)
    np.testing.assert_allclose(float(got), expected, rtol=1e-12)


def test_defaults_are_centred_on_the_data_driven_start(data, priors):
    """Every centre is the data-driven start, the linear variance's LINEAR_LOG_SHARE below it."""
    centre = initial_gpdm_theta(*data)
    assert tuple(priors) == GPDM_PARAMS
    shift = {"log_linear_variance": LINEAR_LOG_SHARE}
    sds = {"log_lengthscale": LENGTHSCALE_SD, "log_linear_variance": LINEAR_SD}
    for name in GPDM_PARAMS:
        assert priors[name].mean == pytest.approx(float(centre[name]) + shift.get(name, 0.0))
        assert priors[name].sd == sds.get(name, VARIANCE_SD)
    assert LINEAR_LOG_SHARE <= -5.0  # the linear term's prior share of the variance stays tiny


def test_symmetric_linear_prior_on_request(data):
    centre = initial_gpdm_theta(*data)
    sym = default_priors(*data, linear_log_share=0.0, linear_sd=VARIANCE_SD)
    assert sym["log_linear_variance"].mean == pytest.approx(float(centre["log_linear_variance"]))
    assert sym["log_linear_variance"].sd == VARIANCE_SD


def test_map_fit_is_the_mode_of_likelihood_plus_prior(data, priors):
    """fit_dynamics(priors=...) against scipy's L-BFGS on an independent numpy log posterior."""
    import scipy.optimize
    from gp_reference import np_kernel

    from bayes_gpdm.dynamics.gp import DEFAULT_JITTER
    from bayes_gpdm.dynamics.model import fit_dynamics

    X, Y = (np.asarray(a) for a in data)

    def neg_log_post(x):
        th = dict(zip(GPDM_PARAMS, x, strict=True))
        K = np_kernel(th, X, X) + (np.exp(th["log_noise_variance"]) + DEFAULT_JITTER) * np.eye(
            len(X)
        )
        ll = sum(
            scipy.stats.multivariate_normal(np.zeros(len(X)), K).logpdf(Y[:, j])
            for j in range(Y.shape[1])
        )
        lp = sum(scipy.stats.norm.logpdf(th[n], priors[n].mean, priors[n].sd) for n in th)
        return -(ll + lp)

    x0 = [float(v) for v in initial_gpdm_theta(X, Y).values()]
    ref = scipy.optimize.minimize(
        neg_log_post,
        x0,
        method="Nelder-Mead",
        options={"xatol": 1e-7, "fatol": 1e-10, "maxiter": 20000},
    )
    got = fit_dynamics(X, Y, priors=priors)
    ml = fit_dynamics(X, Y)
    np.testing.assert_allclose([got.theta[n] for n in GPDM_PARAMS], ref.x, atol=2e-3)
    # the prior moves the fit: the ML linear variance is far above the prior's reach
    assert ml.theta["log_linear_variance"] > got.theta["log_linear_variance"] + 1.0


def test_defaults_follow_the_data_scale(data, priors):
    """Scaling the data by c moves the variance centres by 2 log c (scale-relative priors)."""
    X, Y = data
    scaled = default_priors(3.0 * X, 3.0 * Y)
    shift = 2.0 * np.log(3.0)
    for name in ("log_rbf_variance", "log_noise_variance"):
        assert scaled[name].mean - priors[name].mean == pytest.approx(shift)
    assert scaled["log_lengthscale"].mean - priors["log_lengthscale"].mean == pytest.approx(
        np.log(3.0)
    )


def test_sample_prior_moments_within_monte_carlo_band(priors):
    n = 20_000
    draws = sample_prior(priors, jax.random.key(3), n)
    assert set(draws) == set(GPDM_PARAMS)
    for name, d in draws.items():
        d = np.asarray(d)
        assert d.shape == (n,) and d.dtype == np.float64
        m, s = priors[name].mean, priors[name].sd
        # 4-sigma bands: mean ± 4 s/√n, sd ± 4 s/√(2n) (Gaussian sampling errors)
        assert abs(d.mean() - m) < 4.0 * s / np.sqrt(n)
        assert abs(d.std(ddof=1) - s) < 4.0 * s / np.sqrt(2 * n)
    # the draws of different names are independent streams
    assert abs(np.corrcoef(draws["log_rbf_variance"], draws["log_noise_variance"])[0, 1]) < 0.05


def test_sample_prior_depends_on_the_key_only(priors):
    a = sample_prior(priors, jax.random.key(5), 10)
    b = sample_prior(priors, jax.random.key(5), 10)
    c = sample_prior(priors, jax.random.key(6), 10)
    for name in GPDM_PARAMS:
        np.testing.assert_array_equal(a[name], b[name])
        assert not np.allclose(a[name], c[name])


def test_overriding_a_prior_changes_it(priors):
    theta = {"log_noise_variance": jnp.asarray(-2.0)}
    tight = priors.replace(log_noise_variance=LogNormalPrior(-2.0, 0.1))
    assert isinstance(tight, GPDMPriors)
    assert tight["log_noise_variance"] == LogNormalPrior(-2.0, 0.1)
    assert tight["log_rbf_variance"] == priors["log_rbf_variance"]  # the others are untouched
    expected = scipy.stats.norm.logpdf(-2.0, -2.0, 0.1)
    np.testing.assert_allclose(float(log_prior(theta, tight)), expected, rtol=1e-12)
    assert float(log_prior(theta, tight)) != pytest.approx(float(log_prior(theta, priors)))
    # a plain dict of priors works the same way
    np.testing.assert_allclose(
        float(log_prior(theta, {"log_noise_variance": LogNormalPrior(-2.0, 0.1)})), expected
    )
    with pytest.raises(KeyError):
        priors.replace(log_period=LogNormalPrior(0.0, 1.0))


@pytest.mark.parametrize("mean, sd", [(0.0, 0.0), (0.0, -1.0), (np.nan, 1.0), (0.0, np.inf)])
def test_invalid_priors_are_rejected(mean, sd):
    with pytest.raises(ValueError):
        LogNormalPrior(mean, sd)


def test_prior_predictive_rollouts_are_finite_with_the_right_shape(data, priors):
    X, Y = data
    out = prior_predictive_rollouts(priors, jax.random.key(0), X, Y, X[0], 16, 30)
    out = np.asarray(out)
    assert out.shape == (16, 30, 2)
    assert np.all(np.isfinite(out))
    np.testing.assert_array_equal(out[:, 0], np.broadcast_to(X[0], (16, 2)))  # start at z0
    # the draws differ (the prior spreads the dynamics), and stay within a sane range here
    assert np.ptp(out[:, -1], axis=0).max() > 1e-3
    assert np.abs(out).max() < 1e3


def _numpy_mean_rollout(theta, X, Y, z0, num_steps, jitter=1e-8):
    """``z_{t+1} = k(z_t, X) K⁻¹ Y`` written out in numpy (the GPDM kernel by hand)."""
    a_rbf, ell, a_lin, noise = (np.exp(float(theta[n])) for n in GPDM_PARAMS)

    def k(A, B):
        sq = np.sum((A[:, None, :] - B[None, :, :]) ** 2, axis=-1)
        return a_rbf * np.exp(-0.5 * sq / ell**2) + a_lin * A @ B.T

    alpha = np.linalg.solve(k(X, X) + (noise + jitter) * np.eye(len(X)), Y)
    zs = [np.asarray(z0)]
    for _ in range(num_steps - 1):
        zs.append((k(zs[-1][None], X) @ alpha)[0])
    return np.stack(zs)


def test_prior_predictive_with_a_tight_prior_reproduces_the_fixed_kernel(data):
    """A prior with tiny spreads collapses the prior predictive onto one kernel's rollout."""
    X, Y = data
    centre = initial_gpdm_theta(X, Y)
    point = GPDMPriors(**{n: LogNormalPrior(float(centre[n]), 1e-9) for n in GPDM_PARAMS})
    out = prior_predictive_rollouts(point, jax.random.key(1), X, Y, X[0], 16, 30)
    ref = _numpy_mean_rollout(centre, X, Y, X[0], 30)
    np.testing.assert_allclose(np.asarray(out), np.broadcast_to(ref, (16, 30, 2)), atol=1e-6)


def _decaying_spiral(n, noise, rng):
    t, r = np.arange(n) * 0.37, np.exp(-0.02 * np.arange(n))
    z = np.stack([r * np.cos(t), r * np.sin(t), 0.5 * r * np.cos(2 * t + 1)], 1)
    return stack_transitions([z + noise * rng.normal(size=z.shape)])


def test_the_posterior_mode_is_the_better_of_the_rbf_and_the_linear_basin():
    """SCG is local and the posterior has an RBF mode and a linear mode: the point fit runs from
    the prior's mode and from the data-driven start and keeps the higher posterior, whichever
    start that is (on these two spirals, one each)."""
    winners, rng = [], np.random.default_rng(0)
    for n, noise in ((100, 0.01), (150, 0.005)):
        X, Y = _decaying_spiral(n, noise, rng)
        priors = default_priors(X, Y)
        single = [fit_gpdm(X, Y, theta0=s, priors=priors) for s in map_starts(X, Y, priors)]
        fit = fit_gpdm(X, Y, priors=priors)
        values = [f.log_density for f in single]
        assert abs(values[0] - values[1]) > 5  # two distinct modes, far apart
        assert fit.log_density == pytest.approx(max(values), abs=1e-6)
        winners.append(int(np.argmax(values)))
        # the linear mode is the one with the large linear variance
        lin = [float(f.theta["log_linear_variance"]) for f in single]
        assert lin[1] > lin[0] + 5
    assert sorted(winners) == [0, 1]
