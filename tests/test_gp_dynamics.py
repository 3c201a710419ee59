"""GP dynamics core against independent references (scikit-learn, scipy, dense numpy)."""

import itertools
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF as SkRBF
from sklearn.gaussian_process.kernels import ConstantKernel, DotProduct, WhiteKernel

import bayes_gpdm  # noqa: F401  (turns on float64)
from bayes_gpdm.dynamics import (
    DEFAULT_JITTER,
    GPDM_PARAMS,
    RBF,
    GPPosterior,
    WhiteNoise,
    condition,
    gpdm_kernel,
    log_marginal_likelihood,
    make_log_likelihood,
    predict,
    transitions,
)
from bayes_gpdm.dynamics.kernels import LOG_BOUND
from bayes_gpdm.errors import Float64Required

RBF_VAR, LENGTHSCALE, LIN_VAR, NOISE = 1.3, 0.7, 0.4, 0.05
JITTER = 1e-6  # larger than the default, so that a wrong jitter would show


def _theta(rbf=RBF_VAR, ell=LENGTHSCALE, lin=LIN_VAR, noise=NOISE):
    return {
        "log_rbf_variance": jnp.log(rbf),
        "log_lengthscale": jnp.log(ell),
        "log_linear_variance": jnp.log(lin),
        "log_noise_variance": jnp.log(noise),
    }


def _sklearn_kernel():
    return (
        ConstantKernel(RBF_VAR) * SkRBF(LENGTHSCALE)
        + ConstantKernel(LIN_VAR) * DotProduct(sigma_0=0.0, sigma_0_bounds="fixed")
        + WhiteKernel(NOISE)
    )


def _dense_K(X):
    """The GPDM Gram matrix written out in numpy."""
    sq = np.sum((X[:, None, :] - X[None, :, :]) ** 2, axis=-1)
    K = RBF_VAR * np.exp(-0.5 * sq / LENGTHSCALE**2) + LIN_VAR * X @ X.T
    return K + (NOISE + JITTER) * np.eye(len(X))


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(20240601)
    X = rng.normal(size=(15, 3))
    Y = rng.normal(size=(15, 2)) + 0.5 * X[:, :2]
    Xstar = np.vstack([rng.normal(size=(6, 3)), X[:2]])  # include two training inputs
    return X, Y, Xstar


@pytest.fixture(scope="module")
def sklearn_gp(data):
    X, Y, _ = data
    gp = GaussianProcessRegressor(
        kernel=_sklearn_kernel(), alpha=JITTER, optimizer=None, normalize_y=False
    )
    return gp.fit(X, Y)


def test_log_likelihood_matches_sklearn(data, sklearn_gp):
    X, Y, _ = data
    ours = log_marginal_likelihood(gpdm_kernel(_theta()), X, Y, jitter=JITTER)
    np.testing.assert_allclose(ours, sklearn_gp.log_marginal_likelihood_value_, rtol=1e-12)


def test_log_likelihood_matches_dense_gaussian_per_column(data):
    X, Y, _ = data
    K = _dense_K(X)
    reference = sum(
        scipy.stats.multivariate_normal(np.zeros(len(X)), K).logpdf(Y[:, j])
        for j in range(Y.shape[1])
    )
    ours = log_marginal_likelihood(gpdm_kernel(_theta()), X, Y, jitter=JITTER)
    np.testing.assert_allclose(ours, reference, rtol=1e-12)
    # one column given as a 1-D array
    one = log_marginal_likelihood(gpdm_kernel(_theta()), X, Y[:, 0], jitter=JITTER)
    ref_one = scipy.stats.multivariate_normal(np.zeros(len(X)), K).logpdf(Y[:, 0])
    np.testing.assert_allclose(one, ref_one, rtol=1e-12)


def test_default_jitter_is_used(data):
    X, Y, _ = data
    kernel = gpdm_kernel(_theta())
    np.testing.assert_allclose(
        log_marginal_likelihood(kernel, X, Y),
        log_marginal_likelihood(kernel, X, Y, jitter=DEFAULT_JITTER),
        rtol=0,
    )


def test_predict_matches_sklearn(data, sklearn_gp):
    X, Y, Xstar = data
    post = condition(gpdm_kernel(_theta()), X, Y, jitter=JITTER)
    mean, var_f = predict(post, Xstar)
    _, var_y = predict(post, Xstar, include_noise=True)
    sk_mean, sk_std = sklearn_gp.predict(Xstar, return_std=True)
    assert mean.shape == (len(Xstar), 2) and var_f.shape == (len(Xstar),)
    np.testing.assert_allclose(mean, sk_mean, rtol=1e-10, atol=1e-12)
    # sklearn's predictive variance includes WhiteKernel (its k(x*, x*) has the noise), but not
    # alpha; std is repeated for each output column.
    sk_var = sk_std[:, 0] ** 2
    np.testing.assert_allclose(var_f, sk_var - NOISE, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(var_y, sk_var + JITTER, rtol=1e-9, atol=1e-12)


def test_predict_matches_closed_form_solve(data):
    X, Y, Xstar = data
    K = _dense_K(X)
    sq = np.sum((Xstar[:, None, :] - X[None, :, :]) ** 2, axis=-1)
    Ks = RBF_VAR * np.exp(-0.5 * sq / LENGTHSCALE**2) + LIN_VAR * Xstar @ X.T
    kss = RBF_VAR + LIN_VAR * np.sum(Xstar**2, axis=1)
    ref_mean = Ks @ jnp.linalg.solve(K, Y)
    ref_var = kss - np.sum(Ks * jnp.linalg.solve(K, Ks.T).T, axis=1)
    mean, var = predict(condition(gpdm_kernel(_theta()), X, Y, jitter=JITTER), Xstar)
    np.testing.assert_allclose(mean, ref_mean, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(var, ref_var, rtol=1e-8, atol=1e-12)


def test_predict_difference_adds_input(data):
    X, Y, Xstar = data
    X2, Y2 = X[:, :2], Y  # latent_dim == d
    post = condition(gpdm_kernel(_theta()), X2, Y2 - X2)
    mean_d, var_d = predict(post, Xstar[:, :2])
    mean_z, var_z = predict(post, Xstar[:, :2], difference=True)
    np.testing.assert_allclose(mean_z, Xstar[:, :2] + mean_d, rtol=1e-14)
    np.testing.assert_array_equal(var_z, var_d)
    with pytest.raises(ValueError, match="latent_dim"):
        predict(condition(gpdm_kernel(_theta()), X, Y), Xstar, difference=True)


def test_condition_and_predict_jit(data):
    X, Y, Xstar = data
    kernel = gpdm_kernel(_theta())
    post = jax.jit(condition)(kernel, X, Y)
    assert isinstance(post, GPPosterior)
    jitted = jax.jit(predict, static_argnames=("include_noise", "difference"))(post, Xstar)
    eager = predict(condition(kernel, X, Y), Xstar)
    np.testing.assert_allclose(jitted[0], eager[0], rtol=1e-12)
    np.testing.assert_allclose(jitted[1], eager[1], rtol=1e-12, atol=1e-15)


def _central_difference(f, x, h=1e-6):
    x = np.asarray(x, dtype=np.float64)
    grad = np.zeros_like(x)
    for i in np.ndindex(x.shape):
        e = np.zeros_like(x)
        e[i] = h
        grad[i] = (f(x + e) - f(x - e)) / (2 * h)
    return grad


def test_gradient_wrt_hyperparameters_matches_finite_differences(data):
    X, Y, _ = data
    names = sorted(_theta())
    theta = _theta()

    log_lik = jax.jit(lambda t: log_marginal_likelihood(gpdm_kernel(t), X, Y))

    def f(vec):
        return float(log_lik(dict(zip(names, jnp.asarray(vec), strict=True))))

    grad = jax.grad(log_lik)(theta)
    vec = np.array([float(theta[k]) for k in names])
    np.testing.assert_allclose(
        [grad[k] for k in names], _central_difference(f, vec), rtol=1e-6, atol=1e-7
    )


def test_gradient_wrt_inputs_matches_finite_differences(data):
    X, Y, _ = data
    kernel = gpdm_kernel(_theta())
    X, Y = X[:6], Y[:6]

    log_lik = jax.jit(lambda Xv: log_marginal_likelihood(kernel, Xv, Y))
    grad = jax.grad(log_lik)(jnp.asarray(X))
    fd = _central_difference(lambda Xv: float(log_lik(Xv)), X)
    np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-7)


def test_gradient_through_transitions(data):
    """Gradient w.r.t. a latent trajectory, which enters both X and Y."""
    X, _, _ = data
    Z = jnp.asarray(X[:7])
    kernel = gpdm_kernel(_theta())

    @jax.jit
    def f(Zv):
        return log_marginal_likelihood(kernel, *transitions([Zv]))

    grad = jax.grad(f)(Z)
    fd = _central_difference(lambda Zv: float(f(jnp.asarray(Zv))), np.asarray(Z))
    np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize(
    "case",
    ["negative_variance", "negative_noise", "duplicates_no_noise", "nan_target"],
)
def test_failed_cholesky_gives_minus_inf_not_nan(case):
    rng = np.random.default_rng(7)
    X = rng.normal(size=(8, 2))
    Y = rng.normal(size=(8, 2))
    jitter = DEFAULT_JITTER
    if case == "negative_variance":
        kernel = RBF(jnp.asarray(-1.0), jnp.asarray(1.0))
    elif case == "negative_noise":
        kernel = RBF(jnp.asarray(1.0), jnp.asarray(1.0)) + WhiteNoise(jnp.asarray(-0.5))
    elif case == "duplicates_no_noise":
        # a linear kernel on 2-D inputs has rank 2 < 8: with zero jitter the Gram is singular,
        # and with the inputs' rounding it is indefinite
        X = np.repeat(X[:4], 2, axis=0)
        kernel = gpdm_kernel(_theta(rbf=1e-60, noise=1e-60))  # inside LOG_BOUND
        jitter = 0.0
    else:
        Y[3, 1] = np.nan
        kernel = gpdm_kernel(_theta())
    value = log_marginal_likelihood(kernel, X, Y, jitter=jitter)
    assert value == -np.inf
    jitted = jax.jit(lambda k, Xv: log_marginal_likelihood(k, Xv, Y, jitter=jitter))
    assert jitted(kernel, X) == -np.inf
    if case != "nan_target":
        grads = jax.grad(lambda k, Xv: log_marginal_likelihood(k, Xv, Y, jitter=jitter), (0, 1))(
            kernel, jnp.asarray(X)
        )
        assert all(np.all(np.isfinite(g)) for g in jax.tree_util.tree_leaves(grads))


EXTREME = [700.0, -700.0, 800.0, -800.0, 1e4, -1e4, np.inf, -np.inf, np.nan]


@pytest.mark.parametrize("name", GPDM_PARAMS)
def test_extreme_theta_gives_finite_gradients_or_minus_inf(data, name):
    """Outside |log θ| <= LOG_BOUND (or not finite) the likelihood is -inf with a zero gradient;
    at the bound and inside it the value and the gradient are finite. Before, 20 of these 36
    settings gave a NaN gradient (log lengthscale 800: a finite value and a NaN gradient)."""
    X, Y, _ = data
    value_and_grad = jax.jit(
        jax.value_and_grad(lambda th: log_marginal_likelihood(gpdm_kernel(th), X, Y))
    )
    for v in EXTREME:
        value, grad = value_and_grad({**_theta(), name: jnp.asarray(v)})
        assert value == -np.inf, (name, v, value)
        assert all(float(g) == 0.0 for g in grad.values()), (name, v, grad)
    for v in (LOG_BOUND, -LOG_BOUND):
        value, grad = value_and_grad({**_theta(), name: jnp.asarray(v)})
        assert np.isfinite(value) or value == -np.inf, (name, v, value)  # a singular K is -inf
        assert all(np.isfinite(g) for g in grad.values()), (name, v, grad)


def test_every_corner_of_the_support_has_a_finite_gradient(data):
    X, Y, _ = data
    value_and_grad = jax.jit(
        jax.value_and_grad(lambda th: log_marginal_likelihood(gpdm_kernel(th), X, Y))
    )
    for signs in itertools.product([-1.0, 1.0], repeat=len(GPDM_PARAMS)):
        theta = {k: jnp.asarray(s * LOG_BOUND) for k, s in zip(GPDM_PARAMS, signs, strict=True)}
        value, grad = value_and_grad(theta)
        assert np.isfinite(value) or value == -np.inf, (signs, value)
        assert all(np.isfinite(g) for g in grad.values()), (signs, grad)


def test_transitions_two_segments_have_no_cross_transition():
    a = np.arange(8.0).reshape(4, 2)  # 4 frames
    b = 100.0 + np.arange(6.0).reshape(3, 2)  # 3 frames
    X, Y = transitions([a, b])
    np.testing.assert_array_equal(X, np.vstack([a[:-1], b[:-1]]))
    np.testing.assert_array_equal(Y, np.vstack([a[1:], b[1:]]))
    assert X.shape == (3 + 2, 2)
    pairs = {(tuple(x), tuple(y)) for x, y in zip(np.asarray(X), np.asarray(Y), strict=True)}
    assert (tuple(a[-1]), tuple(b[0])) not in pairs
    assert all(tuple(x) != tuple(a[-1]) for x in np.asarray(X))  # a's last frame is no input
    Xd, Yd = transitions([a, b], difference=True)
    np.testing.assert_array_equal(Xd, X)
    np.testing.assert_array_equal(Yd, Y - X)
    X1, Y1 = transitions(a)  # one 2-D array is one segment
    np.testing.assert_array_equal(X1, a[:-1])
    np.testing.assert_array_equal(Y1, a[1:])


def test_transitions_rejects_bad_segments():
    with pytest.raises(ValueError, match="at least one"):
        transitions([])
    with pytest.raises(ValueError, match="num_frames >= 2"):
        transitions([np.zeros((3, 2)), np.zeros((1, 2))])
    with pytest.raises(ValueError, match="latent_dim"):
        transitions([np.zeros((3, 2)), np.zeros((3, 3))])


def test_shape_mismatch_raises(data):
    X, Y, _ = data
    with pytest.raises(ValueError, match="expected X"):
        log_marginal_likelihood(gpdm_kernel(_theta()), X, Y[:-1])


def test_jitted_likelihood_does_not_recompile(data):
    X, Y, _ = data
    traces = []

    def counting_kernel(theta):
        traces.append(1)  # Python side effect: runs only while tracing
        return gpdm_kernel(theta)

    log_lik = make_log_likelihood(counting_kernel, jitter=JITTER)
    v1 = log_lik(_theta(), X, Y)
    v2 = log_lik(_theta(rbf=2.0, noise=0.1), X + 0.1, Y - 0.2)  # new values, same shapes
    assert len(traces) == 1
    np.testing.assert_allclose(
        v1, log_marginal_likelihood(gpdm_kernel(_theta()), X, Y, jitter=JITTER)
    )
    assert v1 != v2
    log_lik(_theta(), X[:10], Y[:10])  # a new shape compiles once more
    assert len(traces) == 2


def test_float64_is_checked_at_entry_points(data):
    X, Y, _ = data
    kernel = gpdm_kernel(_theta())
    jax.config.update("jax_enable_x64", False)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with pytest.raises(Float64Required):
                condition(kernel, X, Y)
            with pytest.raises(Float64Required):
                make_log_likelihood()
    finally:
        jax.config.update("jax_enable_x64", True)
