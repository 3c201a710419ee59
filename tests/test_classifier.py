"""GP classifier (Laplace approximation) against independent references.

Binary: scikit-learn's GaussianProcessClassifier (R&W Algorithms 3.1, 3.2, 5.1) and numerical
integration. Multi-class: a direct scipy maximisation of Psi(f), the dense formulas of R&W
eq. 3.40, 3.43 and 3.44 with the full nC x nC W, and finite differences.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
import scipy.optimize
import scipy.special
from scipy.integrate import quad
from scipy.spatial.transform import Rotation
from scipy.stats import norm
from sklearn.gaussian_process import GaussianProcessClassifier
from sklearn.gaussian_process.kernels import RBF as SkRBF
from sklearn.gaussian_process.kernels import ConstantKernel

from bayes_gpdm.switching import (
    ClassifierError,
    accuracy,
    fit_classifier,
    laplace_mode,
    log_marginal_likelihood,
    log_marginal_likelihood_and_grad,
    predict_latent,
    predict_proba,
    predict_state,
    state_logits_mean,
    state_probabilities,
)
from bayes_gpdm.switching import classifier as gc

# ------------------------------------------------------------------------------------------
# Data
# ------------------------------------------------------------------------------------------

BIN_VAR, BIN_LS = 1.5, 0.8


def _rbf(X1, X2, variance, lengthscale):
    d2 = np.sum((X1[:, None, :] - X2[None, :, :]) ** 2, axis=-1)
    return variance * np.exp(-0.5 * d2 / lengthscale**2)


@pytest.fixture(scope="module")
def binary_data():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(30, 2))
    y = (np.sin(2 * X[:, 0]) + X[:, 1] + 0.5 * rng.normal(size=30) > 0).astype(int)
    Xs = 1.5 * rng.normal(size=(40, 2))
    return X, y, Xs


@pytest.fixture(scope="module")
def binary_fit(binary_data):
    X, y, _ = binary_data
    theta = {"log_variance": np.log(BIN_VAR), "log_lengthscale": np.log(BIN_LS)}
    ours = fit_classifier(X, y, 2, theta0=theta, fit=False, jitter=0.0)
    kernel = ConstantKernel(BIN_VAR, "fixed") * SkRBF(BIN_LS, "fixed")
    sk = GaussianProcessClassifier(kernel=kernel, optimizer=None).fit(X, y)
    return ours, sk


MC_N, MC_C = 15, 3
MC_THETA = {"log_variance": np.log(2.0), "log_lengthscale": np.log(0.9)}
MC_JITTER = 1e-6


@pytest.fixture(scope="module")
def multi_data():
    rng = np.random.default_rng(1)
    X = rng.normal(size=(MC_N, 2))
    labels = np.tile(np.arange(MC_C), MC_N // MC_C)
    rng.shuffle(labels)
    Xs = 1.5 * rng.normal(size=(7, 2))
    return X, labels, Xs


def _one_hot(labels, C):
    return (labels[None, :] == np.arange(C)[:, None]).astype(float)


def _dense_w(pi):
    """Full ``W = diag(pi) - Pi Pi^T`` (R&W eq. 3.38), ``pi (C, n)`` -> ``(nC, nC)``."""
    Pi = np.vstack([np.diag(p) for p in pi])
    return np.diag(pi.ravel()) - Pi @ Pi.T


def _sqrtm_psd(W):
    lam, V = np.linalg.eigh(W)
    return V @ np.diag(np.sqrt(np.clip(lam, 0.0, None))) @ V.T


def _blobs(seed, per_class):
    rng = np.random.default_rng(seed)
    centres = np.array([[2.0, 2.0], [-2.0, 2.0], [-2.0, -2.0], [2.0, -2.0]])
    Z = np.concatenate([c + 0.5 * rng.normal(size=(per_class, 2)) for c in centres])
    return Z, np.repeat(np.arange(4), per_class)


@pytest.fixture(scope="module")
def blobs_fit():
    Z, s = _blobs(0, 25)
    return Z, s, fit_classifier(Z, s, 4)


# ------------------------------------------------------------------------------------------
# Binary: scikit-learn
# ------------------------------------------------------------------------------------------


def test_binary_uses_logistic_model(binary_fit):
    ours, _ = binary_fit
    assert ours.likelihood == "logistic"
    assert ours.f_hat.shape == (1, 30)
    assert ours.converged


def test_binary_mode_and_lml_match_sklearn(binary_fit):
    ours, sk = binary_fit
    base = sk.base_estimator_
    np.testing.assert_allclose(np.asarray(ours.f_hat[0]), base.f_cached, atol=1e-8)
    # sklearn stops when its LML rises by < 1e-10 and reports the last-but-one value
    np.testing.assert_allclose(
        ours.log_marginal_likelihood, sk.log_marginal_likelihood_value_, rtol=0, atol=1e-8
    )


def test_binary_latent_moments_match_sklearn(binary_fit, binary_data):
    ours, sk = binary_fit
    mean, cov = predict_latent(ours, binary_data[2])
    mu_sk, var_sk = sk.latent_mean_and_variance(binary_data[2])
    np.testing.assert_allclose(mean[:, 0], mu_sk, atol=1e-8)
    np.testing.assert_allclose(cov[:, 0, 0], var_sk, atol=1e-8)


def test_binary_erf_probabilities_match_sklearn(binary_fit, binary_data):
    ours, sk = binary_fit
    p = predict_proba(ours, binary_data[2], method="erf")
    np.testing.assert_allclose(p, sk.predict_proba(binary_data[2]), atol=1e-8)
    assert np.array_equal(predict_state(ours, binary_data[2]), sk.predict(binary_data[2]))


def _logistic_gaussian_integral(m, v):
    s = np.sqrt(v)
    return quad(
        lambda z: scipy.special.expit(z) * norm.pdf(z, m, s),
        m - 12 * s,
        m + 12 * s,
        epsabs=1e-13,
        epsrel=1e-12,
    )[0]


def test_binary_quadrature_probabilities(binary_fit, binary_data):
    ours, sk = binary_fit
    Xs = binary_data[2]
    p = predict_proba(ours, Xs)  # default: Gauss-Hermite
    mean, cov = predict_latent(ours, Xs)
    ref = np.array(
        [_logistic_gaussian_integral(m, v) for m, v in zip(mean[:, 0], cov[:, 0, 0], strict=True)]
    )
    np.testing.assert_allclose(p[:, 1], ref, atol=1e-10)
    np.testing.assert_allclose(p.sum(axis=1), 1.0, atol=1e-14)
    # sklearn replaces sigmoid by a 5-probit mixture (Williams & Barber 1998): the error of the
    # integral is at most the sup-norm error of that mixture, measured here on a fine grid
    z = np.linspace(-30, 30, 200001)
    mix = np.sum(gc.WB_COEFS[:, None] * norm.cdf(np.sqrt(2) * gc.WB_LAMBDAS[:, None] * z), 0)
    sup = np.max(np.abs(mix - scipy.special.expit(z)))
    assert sup < 1e-3
    np.testing.assert_allclose(p, sk.predict_proba(Xs), rtol=0, atol=sup + 1e-9)


def test_state_probabilities_from_params_alone(binary_fit, binary_data, blobs_fit):
    """The jittable probabilities of ClassifierParams: the logistic-Gaussian integral by
    adaptive quadrature (binary), predict_proba's (four states, one absent), the constant."""
    ours, _ = binary_fit
    Xs = binary_data[2]
    p = np.asarray(
        jax.jit(state_probabilities, static_argnames="jitter")(ours.params, Xs, jitter=0.0)
    )
    mean, cov = predict_latent(ours, Xs)
    ref = [_logistic_gaussian_integral(m, v) for m, v in zip(mean[:, 0], cov[:, 0, 0], strict=True)]
    np.testing.assert_allclose(p[:, 1], ref, atol=1e-9)
    np.testing.assert_allclose(p.sum(axis=1), 1.0, atol=1e-14)
    Z, s, _ = blobs_fit
    keep = s != 2
    clf = fit_classifier(Z[keep], s[keep], 4, fit=False)
    got = np.asarray(state_probabilities(clf.params, Z))
    np.testing.assert_allclose(got, predict_proba(clf, Z), atol=1e-10)
    assert np.all(got[:, 2] == 0) and got[~keep].sum(axis=1) == pytest.approx(1.0)
    const = fit_classifier(Z[:5], np.full(5, 3), 4)
    np.testing.assert_array_equal(state_probabilities(const.params, Z[:2]), [[0, 0, 0, 1]] * 2)


def test_binary_probit_approximation(binary_fit, binary_data):
    ours, _ = binary_fit
    p = predict_proba(ours, binary_data[2], method="probit")
    mean, _ = predict_latent(ours, binary_data[2])
    assert np.all((p >= 0) & (p <= 1))
    np.testing.assert_allclose(p.sum(axis=1), 1.0)
    assert np.array_equal(p[:, 1] > 0.5, mean[:, 0] > 0)  # MacKay keeps the sign of the mean


def test_binary_lml_gradient_matches_sklearn_alg_5_1_and_fd(binary_data):
    X, y, _ = binary_data
    kernel = ConstantKernel(BIN_VAR) * SkRBF(BIN_LS)  # free hyperparameters: sklearn's 5.1
    sk = GaussianProcessClassifier(kernel=kernel, optimizer=None).fit(X, y)
    for th in (np.log([BIN_VAR, BIN_LS]), np.log([4.0, 0.4])):
        value_sk, grad_sk = sk.base_estimator_.log_marginal_likelihood(th, eval_gradient=True)

        def lml(x):
            return log_marginal_likelihood(
                {"log_variance": x[0], "log_lengthscale": x[1]},
                X,
                y,
                likelihood="logistic",
                jitter=0.0,
            )

        x = jnp.asarray(th)
        np.testing.assert_allclose(lml(x), value_sk, atol=1e-8)
        grad = np.asarray(jax.grad(lml)(x))
        np.testing.assert_allclose(grad, grad_sk, rtol=1e-7, atol=1e-9)
        fd = _central_differences(lml, x)
        np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-8)


def _central_differences(fn, x, h=1e-5):
    out = []
    for i in range(x.shape[0]):
        out.append((float(fn(x.at[i].add(h))) - float(fn(x.at[i].add(-h)))) / (2 * h))
    return np.array(out)


def test_binary_with_absent_states_maps_labels(binary_data):
    X, y, Xs = binary_data
    states = np.where(y == 1, 3, 1)  # states 1 and 3 of {0, 1, 2, 3}
    theta = {"log_variance": np.log(BIN_VAR), "log_lengthscale": np.log(BIN_LS)}
    clf = fit_classifier(X, states, 4, theta0=theta, fit=False, jitter=0.0)
    ref = fit_classifier(X, y, 2, theta0=theta, fit=False, jitter=0.0)
    assert clf.likelihood == "logistic" and clf.present == (1, 3)
    p = predict_proba(clf, Xs)
    assert p.shape == (40, 4)
    assert np.all(p[:, [0, 2]] == 0.0)
    np.testing.assert_allclose(p[:, [1, 3]], predict_proba(ref, Xs), atol=1e-12)
    assert set(np.unique(predict_state(clf, Xs))) <= {1, 3}
    logits = np.asarray(state_logits_mean(clf.params, jnp.asarray(Xs[0])))
    assert np.all(np.isneginf(logits[[0, 2]])) and logits[1] == 0.0


# ------------------------------------------------------------------------------------------
# Multi-class: direct maximisation and dense formulas
# ------------------------------------------------------------------------------------------


def _dense_k(X, jitter=MC_JITTER):
    return _rbf(
        X, X, np.exp(MC_THETA["log_variance"]), np.exp(MC_THETA["log_lengthscale"])
    ) + jitter * np.eye(X.shape[0])


def _direct_mode(X, labels):
    """Maximise Psi(f) = log p(y|f) - 1/2 f^T K^-1 f (R&W 3.39) with BFGS, numpy only."""
    Kinv = np.linalg.inv(_dense_k(X))
    Y = _one_hot(labels, MC_C)

    def neg_psi(x):
        f = x.reshape(MC_C, -1)
        lse = scipy.special.logsumexp(f, axis=0)
        value = np.sum(Y * f) - lse.sum() - 0.5 * np.einsum("ci,ij,cj->", f, Kinv, f)
        grad = Y - np.exp(f - lse) - f @ Kinv
        return -value, -grad.ravel()

    res = scipy.optimize.minimize(
        neg_psi, np.zeros(Y.size), jac=True, method="BFGS", options={"gtol": 1e-10, "maxiter": 2000}
    )
    assert np.max(np.abs(res.jac)) < 1e-6
    return res.x.reshape(MC_C, -1)


def test_softmax_mode_matches_direct_maximisation(multi_data):
    X, labels, _ = multi_data
    mode = laplace_mode(MC_THETA, X, labels, likelihood="softmax", jitter=MC_JITTER)
    assert bool(mode.converged) and int(mode.num_iter) < 20
    np.testing.assert_allclose(np.asarray(mode.f), _direct_mode(X, labels), atol=1e-5)
    # the mode's fixed point: alpha = K^-1 f = y - pi (R&W eq. 3.40)
    pi = scipy.special.softmax(np.asarray(mode.f), axis=0)
    np.testing.assert_allclose(np.asarray(mode.alpha), _one_hot(labels, MC_C) - pi, atol=1e-12)


def test_softmax_lml_matches_dense_eq_3_44(multi_data):
    X, labels, _ = multi_data
    clf = fit_classifier(X, labels, MC_C, theta0=MC_THETA, fit=False, jitter=MC_JITTER)
    f = np.asarray(clf.f_hat)
    Kf = scipy.linalg.block_diag(*[_dense_k(X)] * MC_C)
    Wh = _sqrtm_psd(_dense_w(scipy.special.softmax(f, axis=0)))
    B = np.eye(MC_N * MC_C) + Wh @ Kf @ Wh
    dense = (
        -0.5 * f.ravel() @ np.linalg.solve(Kf, f.ravel())
        + np.sum(_one_hot(labels, MC_C) * f)
        - scipy.special.logsumexp(f, axis=0).sum()
        - 0.5 * np.linalg.slogdet(B)[1]
    )
    np.testing.assert_allclose(clf.log_marginal_likelihood, dense, rtol=0, atol=1e-9)
    value = log_marginal_likelihood(MC_THETA, X, labels, likelihood="softmax", jitter=MC_JITTER)
    np.testing.assert_allclose(float(value), dense, rtol=0, atol=1e-9)


def test_softmax_predictive_moments_match_dense(multi_data):
    X, labels, Xs = multi_data
    clf = fit_classifier(X, labels, MC_C, theta0=MC_THETA, fit=False, jitter=MC_JITTER)
    f = np.asarray(clf.f_hat)
    K = _dense_k(X)
    Ks = _rbf(X, Xs, np.exp(MC_THETA["log_variance"]), np.exp(MC_THETA["log_lengthscale"]))
    Kf = scipy.linalg.block_diag(*[K] * MC_C)
    Qs = scipy.linalg.block_diag(*[Ks] * MC_C)  # (nC, n*C): column c*n*+j is k_c(x*_j)
    Wh = _sqrtm_psd(_dense_w(scipy.special.softmax(f, axis=0)))
    B = np.eye(MC_N * MC_C) + Wh @ Kf @ Wh
    mean_ref = (Qs.T @ np.linalg.solve(Kf, f.ravel())).reshape(MC_C, -1).T  # R&W 3.40
    # R&W 3.43: diag(k(x*, x*)) - Q*^T (K + W^-1)^-1 Q*, (K + W^-1)^-1 = W^1/2 B^-1 W^1/2
    cov_full = np.exp(MC_THETA["log_variance"]) * np.eye(Qs.shape[1]) - Qs.T @ Wh @ np.linalg.solve(
        B, Wh @ Qs
    )
    idx = np.arange(MC_C)[None, :] * Xs.shape[0] + np.arange(Xs.shape[0])[:, None]  # (n*, C)
    cov_ref = cov_full[idx[:, :, None], idx[:, None, :]]
    mean, cov = predict_latent(clf, Xs)
    np.testing.assert_allclose(mean, mean_ref, atol=1e-8)
    np.testing.assert_allclose(cov, cov_ref, atol=1e-9)


@pytest.mark.parametrize("per_class", [False, True])
def test_softmax_lml_gradient_matches_finite_differences(multi_data, per_class):
    X, labels, _ = multi_data
    k = MC_C if per_class else 1
    x0 = jnp.asarray(np.log([2.0, 1.0, 3.0][:k] + [0.9, 0.5, 1.2][:k]))

    def lml(x):
        theta = {"log_variance": x[:k], "log_lengthscale": x[k:]}
        return log_marginal_likelihood(theta, X, labels, likelihood="softmax", jitter=MC_JITTER)

    grad = np.asarray(jax.grad(lml)(x0))
    np.testing.assert_allclose(grad, _central_differences(lml, x0), rtol=1e-6, atol=1e-8)
    theta = {"log_variance": x0[:k], "log_lengthscale": x0[k:]}
    value, g = log_marginal_likelihood_and_grad(
        theta, X, labels, likelihood="softmax", jitter=MC_JITTER
    )
    np.testing.assert_allclose(float(value), float(lml(x0)), rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.concatenate([g["log_variance"], g["log_lengthscale"]]), grad)


# ------------------------------------------------------------------------------------------
# Predictive probabilities
# ------------------------------------------------------------------------------------------


def test_multiclass_probabilities_sum_to_one(multi_data):
    X, labels, Xs = multi_data
    clf = fit_classifier(X, labels, MC_C, theta0=MC_THETA, fit=False, jitter=MC_JITTER)
    key = jax.random.key(3)
    num_samples = 20000
    for method, kw in [
        ("quadrature", {}),
        ("mean", {}),
        ("mc", {"key": key, "num_samples": num_samples}),
    ]:
        p = predict_proba(clf, Xs, method=method, **kw)
        assert p.shape == (Xs.shape[0], MC_C)
        assert np.all((p >= 0) & (p <= 1))
        np.testing.assert_allclose(p.sum(axis=1), 1.0, atol=1e-12)
    p_q = predict_proba(clf, Xs)
    p_mc = predict_proba(clf, Xs, method="mc", key=key, num_samples=num_samples)
    np.testing.assert_array_equal(
        p_mc, predict_proba(clf, Xs, method="mc", key=key, num_samples=num_samples)
    )
    sd = np.sqrt(np.maximum(p_q * (1 - p_q), 1e-12) / num_samples)  # softmax values in [0, 1]
    assert np.all(np.abs(p_mc - p_q) < 5 * sd + 1e-6)
    # a higher quadrature order changes nothing visible
    np.testing.assert_allclose(predict_proba(clf, Xs, quadrature_order=60), p_q, atol=1e-9)


def test_prediction_errors(multi_data):
    X, labels, Xs = multi_data
    clf = fit_classifier(X, labels, MC_C, theta0=MC_THETA, fit=False)
    with pytest.raises(ClassifierError, match="key"):
        predict_proba(clf, Xs, method="mc")
    with pytest.raises(ClassifierError, match="two-state"):
        predict_proba(clf, Xs, method="erf")
    with pytest.raises(ClassifierError, match="unknown method"):
        predict_proba(clf, Xs, method="laplace")
    with pytest.raises(ClassifierError, match="non-finite"):
        predict_proba(clf, np.full((2, 2), np.nan))


# ------------------------------------------------------------------------------------------
# Fitting
# ------------------------------------------------------------------------------------------


def test_fit_four_blobs(blobs_fit):
    Z, s, clf = blobs_fit
    assert clf.likelihood == "softmax" and clf.present == (0, 1, 2, 3)
    assert clf.fit_result.success and clf.converged
    lml0 = float(log_marginal_likelihood(gc.default_theta(Z), Z, s, likelihood="softmax"))
    assert clf.log_marginal_likelihood > lml0 + 1.0
    assert accuracy(clf, Z, s) >= 0.95
    Zt, st = _blobs(1, 50)
    assert accuracy(clf, Zt, st) >= 0.95
    assert accuracy(clf, Zt, st, method="mean") >= 0.95
    # the mean fast path and the averaged probabilities agree on almost every point
    assert np.mean(predict_state(clf, Zt) == predict_state(clf, Zt, method="mean")) >= 0.95


def test_fit_per_class_and_log_prior(multi_data):
    X, labels, _ = multi_data
    calls = []

    def log_prior(theta):
        calls.append(1)  # traced once per compilation
        return -2.0 * jnp.sum(theta["log_variance"] ** 2)  # pulls the variances towards 1

    kw = {"per_class": True, "jitter": MC_JITTER}
    free = fit_classifier(X, labels, MC_C, **kw)
    tied = fit_classifier(X, labels, MC_C, log_prior=log_prior, **kw)
    assert calls and free.theta["log_variance"].shape == (MC_C,)
    assert free.fit_result.success and tied.fit_result.success

    def objective(clf, with_prior):
        value = clf.log_marginal_likelihood
        return value + (float(log_prior(clf.theta)) if with_prior else 0.0)

    # each fit is at least as good as the other's hyperparameters for its own objective
    assert objective(free, False) >= objective(tied, False) - 1e-6
    assert objective(tied, True) >= objective(free, True) - 1e-6
    assert np.sum(tied.theta["log_variance"] ** 2) <= np.sum(free.theta["log_variance"] ** 2)
    assert free.log_marginal_likelihood > float(
        log_marginal_likelihood(
            gc.default_theta(X), X, labels, likelihood="softmax", jitter=MC_JITTER
        )
    )


def _walking_cycle(seed, n=120, noise=0.03):
    """A gait cycle: a noisy circle in 3-D labelled left / both / right / both (40/10/40/10 %)."""
    rng = np.random.default_rng(seed)
    phase = (np.arange(n) + rng.uniform(size=n)) / n
    circle = np.stack([np.cos(2 * np.pi * phase), np.sin(2 * np.pi * phase), np.zeros(n)], 1)
    R = Rotation.from_rotvec([0.4, -0.3, 0.2]).as_matrix()
    Z = circle @ R.T + noise * rng.normal(size=(n, 3))
    left, right, both = 0, 1, 2  # state 3 ("none", flight) never occurs in walking
    s = np.select([phase < 0.4, phase < 0.5, phase < 0.9], [left, both, right], both)
    return Z, s


def test_cyclic_walking_states():
    Z, s = _walking_cycle(0)
    clf = fit_classifier(Z, s, 4)
    assert clf.present == (0, 1, 2) and clf.likelihood == "softmax"
    assert accuracy(clf, Z, s) >= 0.95
    Zt, st = _walking_cycle(1)
    assert accuracy(clf, Zt, st) >= 0.9
    p = predict_proba(clf, Zt)
    assert p.shape == (120, 4) and np.all(p[:, 3] == 0.0)
    np.testing.assert_allclose(p.sum(axis=1), 1.0, atol=1e-12)


# ------------------------------------------------------------------------------------------
# Special cases, rollout fast path, numerics, validation
# ------------------------------------------------------------------------------------------


def test_two_states_force_multiclass(binary_data):
    X, y, Xs = binary_data
    clf = fit_classifier(X, y, 2, force_multiclass=True, fit=False)
    assert clf.likelihood == "softmax" and clf.f_hat.shape == (2, 30)
    binary = fit_classifier(X, y, 2, fit=False)
    assert np.mean(predict_state(clf, Xs) == predict_state(binary, Xs)) >= 0.9
    np.testing.assert_allclose(predict_proba(clf, Xs).sum(axis=1), 1.0, atol=1e-12)


def test_one_state_is_constant():
    Z = np.random.default_rng(0).normal(size=(5, 2))
    clf = fit_classifier(Z, np.full(5, 2), 4)
    assert clf.likelihood == "constant" and clf.present == (2,)
    Zs = np.zeros((3, 2))
    np.testing.assert_array_equal(predict_state(clf, Zs), [2, 2, 2])
    np.testing.assert_array_equal(predict_state(clf, Zs, method="mean"), [2, 2, 2])
    np.testing.assert_array_equal(predict_proba(clf, Zs), np.tile([0.0, 0, 1, 0], (3, 1)))
    logits = np.asarray(jax.jit(state_logits_mean)(clf.params, jnp.zeros(2)))
    assert np.argmax(logits) == 2 and np.isneginf(logits[[0, 1, 3]]).all()


def test_state_logits_mean_inside_scan_compiles_once(blobs_fit):
    Z, s, clf = blobs_fit
    traces = []

    @jax.jit
    def classify_path(params, zs):
        traces.append(1)

        def step(carry, z):
            state = jnp.argmax(state_logits_mean(params, z))
            return carry + state, state

        return jax.lax.scan(step, jnp.zeros((), int), zs)

    _, states = classify_path(clf.params, jnp.asarray(Z))
    np.testing.assert_array_equal(np.asarray(states), predict_state(clf, Z, method="mean"))
    Zt, _ = _blobs(2, 25)
    classify_path(clf.params, jnp.asarray(Zt))
    assert len(traces) == 1
    mean, _ = predict_latent(clf, Z[:5])
    logits = np.asarray(jax.vmap(state_logits_mean, (None, 0))(clf.params, jnp.asarray(Z[:5])))
    np.testing.assert_allclose(logits, mean, atol=1e-10)


def test_non_finite_log_marginal_likelihood_is_minus_inf(multi_data):
    X, labels, _ = multi_data
    for theta in (
        {"log_variance": 800.0, "log_lengthscale": 0.0},
        {"log_variance": 0.0, "log_lengthscale": np.nan},
    ):
        value = log_marginal_likelihood(theta, X, labels, likelihood="softmax")
        assert float(value) == -np.inf
    value = log_marginal_likelihood(
        {"log_variance": 800.0, "log_lengthscale": 0.0}, X, labels == 1, likelihood="logistic"
    )
    assert float(value) == -np.inf
    # the minimiser's objective is +inf there (and finite gradients are not required)
    val, _ = gc.neg_objective(
        gc.LIKELIHOODS["softmax"],
        jnp.array([800.0, 0.0]),
        jnp.asarray(X),
        jnp.asarray(_one_hot(labels, MC_C)),
        1e-6,
        100,
        1e-9,
        None,
        1,
    )
    assert float(val) == np.inf


def test_input_validation(multi_data):
    X, labels, _ = multi_data
    with pytest.raises(ClassifierError, match="0..2"):
        fit_classifier(X, labels + 1, 3, fit=False)
    with pytest.raises(ClassifierError, match="shape"):
        fit_classifier(X, labels[:-1], 3, fit=False)
    with pytest.raises(ClassifierError, match="integers"):
        fit_classifier(X, labels + 0.5, 4, fit=False)
    with pytest.raises(ClassifierError, match="non-finite"):
        fit_classifier(np.where(X > 1, np.inf, X), labels, 3, fit=False)
    with pytest.raises(ClassifierError, match="per_class"):
        fit_classifier(X, labels % 2, 2, per_class=True, fit=False)
    with pytest.raises(ClassifierError, match="log_lengthscale"):
        fit_classifier(X, labels, 3, theta0={"log_variance": 0.0}, fit=False)
