"""Scaled conjugate gradients and hyperparameter fitting against closed forms and L-BFGS."""

import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize

import bayes_gpdm  # noqa: F401  (turns on float64)
from bayes_gpdm.dynamics import (
    GPDM_PARAMS,
    gpdm_kernel,
    log_marginal_likelihood,
    training_covariance,
)
from bayes_gpdm.dynamics.model import fit_gpdm, initial_gpdm_theta
from bayes_gpdm.optim import fit_hyperparameters, scg


def test_scg_solves_convex_quadratic():
    rng = np.random.default_rng(1)
    M = rng.normal(size=(8, 8))
    A = M @ M.T + 0.5 * np.eye(8)  # SPD
    b = rng.normal(size=8)
    res = scg(lambda x: (0.5 * x @ A @ x - b @ x, A @ x - b), np.zeros(8), gtol=1e-12)
    x_star = np.linalg.solve(A, b)  # ∇f = A x - b = 0
    assert res.success, res.message
    np.testing.assert_allclose(res.x, x_star, rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.fun, -0.5 * b @ x_star, rtol=1e-12)


@pytest.mark.parametrize(
    "x0",
    [
        np.array([-1.2, 1.0]),
        np.zeros(10),
        np.array([1.3, 0.7, 0.8, 1.9, 1.2, -0.5, 0.3, 1.1, 0.9, 0.4]),
    ],
)
def test_scg_minimises_rosenbrock(x0):
    res = scg(
        lambda x: (scipy.optimize.rosen(x), scipy.optimize.rosen_der(x)),
        x0,
        max_iter=5000,
        gtol=1e-10,
        ftol=0.0,
        xtol=0.0,
    )
    assert res.success, res.message
    np.testing.assert_allclose(res.x, np.ones_like(x0), rtol=0, atol=1e-9)
    assert res.fun < 1e-18
    assert res.nfev <= 2 * res.nit + 1  # one curvature probe and one trial per iteration


def test_scg_treats_non_finite_values_as_failed_steps():
    """f(x) = (x - 2)² - log(1 - x) is undefined (NaN) for x >= 1; minimum 2x² - 6x + 3 = 0."""

    def f(x):
        inside = x[0] < 1
        value = (x[0] - 2) ** 2 - np.log(np.abs(1 - x[0])) if inside else np.nan
        grad = 2 * (x[0] - 2) + 1 / (1 - x[0]) if inside else np.nan
        return value, np.array([grad])

    res = scg(f, np.zeros(1), gtol=1e-12)
    assert res.success, res.message
    np.testing.assert_allclose(res.x, [(6 - np.sqrt(12)) / 4], rtol=1e-10)
    assert np.isfinite(res.fun) and np.all(np.isfinite(res.grad))


def test_scg_rejects_bad_start():
    with pytest.raises(ValueError, match="not finite"):
        scg(lambda x: (np.inf, np.zeros_like(x)), np.zeros(2))
    with pytest.raises(ValueError, match="1-D"):
        scg(lambda x: (0.0, np.zeros_like(x)), np.zeros((2, 2)))


def test_scg_reports_iteration_limit():
    res = scg(
        lambda x: (scipy.optimize.rosen(x), scipy.optimize.rosen_der(x)),
        np.array([-1.2, 1.0]),
        max_iter=3,
    )
    assert not res.success and res.nit == 3 and "maximum" in res.message


@pytest.mark.parametrize("method", ["scg", "lbfgs"])
def test_fit_hyperparameters_on_a_dict(method):
    """Minimise (a - 1)² + |b - c|² over {a: scalar, b: (3,)}; flattening round-trips."""
    c = jnp.array([0.5, -2.0, 3.0])

    def neg(theta, target):
        return (theta["a"] - 1.0) ** 2 + jnp.sum((theta["b"] - target) ** 2)

    res = fit_hyperparameters(
        neg, {"a": 0.0, "b": np.zeros(3)}, args=(c,), method=method, gtol=1e-10
    )
    assert res.success, res.message
    assert set(res.theta) == {"a", "b"} and res.theta["b"].shape == (3,)
    np.testing.assert_allclose(res.theta["a"], 1.0, atol=1e-8)
    np.testing.assert_allclose(res.theta["b"], c, atol=1e-8)
    assert abs(res.log_density) < 1e-14


def test_fit_hyperparameters_rejects_unknown_method():
    with pytest.raises(ValueError, match="unknown method"):
        fit_hyperparameters(lambda t: t["a"] ** 2, {"a": 1.0}, method="newton")


TRUE_THETA = {
    "log_rbf_variance": np.log(1.0),
    "log_lengthscale": np.log(0.8),
    "log_linear_variance": np.log(0.3),
    "log_noise_variance": np.log(0.01),
}


@pytest.fixture(scope="module")
def gp_data():
    """40 inputs in a 2-D latent space, 2 target columns drawn from the GPDM kernel's GP."""
    rng = np.random.default_rng(3)
    X = rng.normal(size=(40, 2))
    kernel = gpdm_kernel({k: jnp.asarray(v) for k, v in TRUE_THETA.items()})
    K = np.asarray(training_covariance(kernel, X))
    Y = np.linalg.cholesky(K) @ rng.normal(size=(40, 2))
    return X, Y


def test_scg_and_lbfgs_agree_on_gp_marginal_likelihood(gp_data):
    X, Y = gp_data
    traces = []

    def zero_prior(theta):
        traces.append(1)  # counts traces: the objective must be compiled once for both fits
        return 0.0

    theta0 = initial_gpdm_theta(X, Y)
    assert set(theta0) == set(GPDM_PARAMS)
    fits = {
        method: fit_gpdm(X, Y, theta0, method, log_prior=zero_prior, gtol=1e-8)
        for method in ("scg", "lbfgs")
    }
    for fit in fits.values():
        assert fit.success, fit.message
        assert max(abs(float(g)) for g in fit.grad.values()) < 1e-5
    scg_fit, lbfgs_fit = fits["scg"], fits["lbfgs"]
    np.testing.assert_allclose(scg_fit.log_density, lbfgs_fit.log_density, rtol=1e-9)
    for name in GPDM_PARAMS:
        np.testing.assert_allclose(scg_fit.theta[name], lbfgs_fit.theta[name], atol=1e-5)
    assert len(traces) == 1
    # the optimum is better than the truth and than the starting point
    for theta in (TRUE_THETA, theta0):
        value = log_marginal_likelihood(
            gpdm_kernel({k: jnp.asarray(v) for k, v in theta.items()}), X, Y
        )
        assert scg_fit.log_density > value
