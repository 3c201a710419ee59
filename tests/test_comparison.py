"""Model comparison: GP LOO and held-out densities against dense numpy GPs, the held-out ELPD's
Monte-Carlo error against simulation, PSIS-LOO against exact LOO of a conjugate model (with a
negative control), and the paired comparison against arviz.compare."""

import warnings

import arviz as az
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import norm

import bayes_gpdm  # noqa: F401  (turns on float64)
from bayes_gpdm import BayesGPDMError
from bayes_gpdm.dynamics.kernels import GPDM_PARAMS
from bayes_gpdm.dynamics.model import close_cycles, initial_gpdm_theta, stack_transitions
from bayes_gpdm.dynamics.theta import stack_states
from bayes_gpdm.features.pose import encode
from bayes_gpdm.inference.comparison import (
    compare_models,
    elpd_heldout,
    from_state_major,
    heldout_pointwise,
    heldout_pointwise_switched,
    loo_pointwise,
    loo_pointwise_switched,
    pointwise_over_draws,
    psis_loo,
    state_major_order,
)
from bayes_gpdm.latent.pca import fit_pca, project
from bayes_gpdm.motion.deepmimic import load_clip
from bayes_gpdm.switching.model import state_transitions

JITTER = 1e-8


# --------------------------------------------------------------------------- dense references


def _k_np(theta, A, B):
    """RBF + linear kernel in plain numpy (no noise): the independent reference."""
    a_rbf, ell, a_lin = (np.exp(float(theta[k])) for k in GPDM_PARAMS[:3])
    sq = np.sum((A[:, None, :] - B[None, :, :]) ** 2, axis=-1)
    return a_rbf * np.exp(-0.5 * sq / ell**2) + a_lin * A @ B.T


def _predictive_np(theta, X, Y, Xs, jitter=JITTER):
    """Dense GP predictive of new targets (noise included): mean (n*, d), var (n*,)."""
    noise = np.exp(float(theta["log_noise_variance"])) + jitter
    K = _k_np(theta, X, X) + noise * np.eye(len(X))
    Ks = _k_np(theta, Xs, X)
    mean = Ks @ np.linalg.solve(K, Y)
    var = np.diag(_k_np(theta, Xs, Xs)) - np.sum(Ks * np.linalg.solve(K, Ks.T).T, axis=1) + noise
    return mean, var


def _loo_brute(theta, X, Y, jitter=JITTER):
    """Condition on the N - 1 other transitions and evaluate the Gaussian density of y_i."""
    out = []
    for i in range(len(X)):
        keep = np.arange(len(X)) != i
        mean, var = _predictive_np(theta, X[keep], Y[keep], X[i : i + 1], jitter)
        out.append(norm.logpdf(Y[i], mean[0], np.sqrt(var[0])).sum())
    return np.array(out)


def _heldout_brute(theta, X, Y, Xs, Ys, difference=False):
    mean, var = _predictive_np(theta, X, Y, Xs)
    if difference:
        mean = Xs + mean
    return norm.logpdf(Ys, mean, np.sqrt(var)[:, None]).sum(axis=1)


def _theta(rng, base=None):
    base = base or {k: 0.0 for k in GPDM_PARAMS}
    return {k: jnp.asarray(float(base[k]) + 0.3 * rng.normal()) for k in GPDM_PARAMS}


@pytest.fixture(scope="module")
def toy():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(12, 3))
    Y = np.tanh(X @ rng.normal(size=(3, 3))) + 0.1 * rng.normal(size=(12, 3))
    theta = {
        "log_rbf_variance": jnp.asarray(0.2),
        "log_lengthscale": jnp.asarray(0.1),
        "log_linear_variance": jnp.asarray(-1.0),
        "log_noise_variance": jnp.asarray(-3.0),
    }
    return X, Y, theta


@pytest.fixture(scope="module")
def walks():
    """Walk (cyclic, wrap transition included) to train, walker/0walk_forward to test, one PCA."""
    train = encode(load_clip("walk")).values
    test = encode(load_clip("walker/0walk_forward")).values
    lmap = fit_pca(train, 3)
    z_train = np.asarray(project(lmap, train))
    z_test = np.asarray(project(lmap, test))
    X, Y = stack_transitions(close_cycles([z_train], True))
    Xs, Ys = stack_transitions([z_test])
    theta = {k: jnp.asarray(float(v)) for k, v in initial_gpdm_theta(X, Y).items()}
    return X, Y, Xs, Ys, theta


# --------------------------------------------------------------------------- LOO


def test_loo_pointwise_equals_conditioning_on_the_other_transitions(toy):
    X, Y, theta = toy
    got = np.asarray(loo_pointwise(theta, X, Y, jitter=JITTER))
    np.testing.assert_allclose(got, _loo_brute(theta, X, Y), rtol=0, atol=1e-9)
    # one output column (1-D Y) and another jitter
    got1 = np.asarray(loo_pointwise(theta, X, Y[:, 0], jitter=1e-3))
    np.testing.assert_allclose(got1, _loo_brute(theta, X, Y[:, :1], 1e-3), rtol=0, atol=1e-9)


def test_loo_and_heldout_on_bundled_walks_match_dense_references(walks):
    X, Y, Xs, Ys, theta = walks
    assert X.shape == (39, 3) and Xs.shape == (37, 3)  # wrap transition included in training
    loo = np.asarray(loo_pointwise(theta, X, Y))
    assert np.all(np.isfinite(loo))
    np.testing.assert_allclose(loo, _loo_brute(theta, X, Y), rtol=0, atol=1e-9)
    held = np.asarray(heldout_pointwise(theta, X, Y, Xs, Ys))
    assert np.all(np.isfinite(held))
    np.testing.assert_allclose(held, _heldout_brute(theta, X, Y, Xs, Ys), rtol=0, atol=1e-9)


def test_failed_cholesky_gives_minus_inf_not_nan(toy):
    X, Y, theta = toy
    Xdup = np.concatenate([X[:4], X[:4]])  # repeated inputs, no noise, no jitter: K singular
    bad = dict(theta, log_noise_variance=jnp.asarray(-140.0), log_linear_variance=jnp.asarray(2.0))
    loo = np.asarray(loo_pointwise(bad, Xdup, np.concatenate([Y[:4], Y[4:8]]), jitter=0.0))
    assert np.all(loo == -np.inf)
    nan_theta = dict(theta, log_lengthscale=jnp.asarray(np.nan))
    held = np.asarray(heldout_pointwise(nan_theta, X, Y, X[:3], Y[:3]))
    assert np.all(held == -np.inf)


# --------------------------------------------------------------------------- held out


def test_heldout_pointwise_matches_the_dense_predictive(toy):
    X, Y, theta = toy
    rng = np.random.default_rng(1)
    Xs, Ys = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    got = np.asarray(heldout_pointwise(theta, X, Y, Xs, Ys))
    np.testing.assert_allclose(got, _heldout_brute(theta, X, Y, Xs, Ys), rtol=0, atol=1e-9)
    # difference targets: trained on y - x, scored on the next points
    got_d = np.asarray(heldout_pointwise(theta, X, Y - X, Xs, Ys, difference=True))
    ref_d = _heldout_brute(theta, X, Y - X, Xs, Ys, difference=True)
    np.testing.assert_allclose(got_d, ref_d, rtol=0, atol=1e-9)


@pytest.fixture(scope="module")
def switched_toy():
    rng = np.random.default_rng(2)
    segments = [rng.normal(size=(11, 2)), rng.normal(size=(9, 2))]
    states = [rng.integers(0, 3, size=11), rng.integers(0, 3, size=9)]
    source = np.concatenate([s[:-1] for s in states])  # state of each transition's source frame
    assert np.all(np.bincount(source, minlength=3) >= 2)
    per_state = state_transitions(segments, states, 3)
    X, Y = stack_transitions(segments)
    return per_state, X, Y, source


def test_state_major_order_maps_state_transitions_back_to_transition_order(switched_toy):
    per_state, X, Y, source = switched_toy
    stacked_X = np.concatenate([Xs for Xs, _ in per_state])
    np.testing.assert_array_equal(from_state_major(stacked_X.T, source).T, X)
    np.testing.assert_array_equal(stacked_X, X[state_major_order(source)])
    with pytest.raises(BayesGPDMError, match="integer"):
        state_major_order(source.astype(float))


@pytest.mark.parametrize("shared", [True, False])
def test_switched_loo_and_heldout_use_each_states_gp(switched_toy, shared):
    per_state, X, Y, source = switched_toy
    rng = np.random.default_rng(3)
    thetas = [_theta(rng)] * 3 if shared else [_theta(rng) for _ in range(3)]
    arg = thetas[0] if shared else stack_states(thetas)
    got = np.asarray(loo_pointwise_switched(arg, per_state))
    ref = np.concatenate(
        [_loo_brute(t, Xs, Ys) for t, (Xs, Ys) in zip(thetas, per_state, strict=True)]
    )
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9)
    # held out: transition j scored by the GP of its state
    Xt, Yt = rng.normal(size=(6, 2)), rng.normal(size=(6, 2))
    st = np.array([0, 2, 1, 1, 0, 2])
    held = np.asarray(heldout_pointwise_switched(arg, per_state, Xt, Yt, st))
    ref_h = [
        _heldout_brute(thetas[s], *per_state[s], Xt[j : j + 1], Yt[j : j + 1])[0]
        for j, s in enumerate(st)
    ]
    np.testing.assert_allclose(held, ref_h, rtol=0, atol=1e-9)


def test_switched_bad_inputs_raise(switched_toy):
    per_state, *_ = switched_toy
    rng = np.random.default_rng(4)
    with pytest.raises(BayesGPDMError, match="one mapping"):
        loo_pointwise_switched([_theta(rng)] * 3, per_state)
    with pytest.raises(BayesGPDMError, match=r"expected \(\) \(shared\) or \(3,\)"):
        loo_pointwise_switched(stack_states([_theta(rng)] * 2), per_state)
    with pytest.raises(BayesGPDMError, match=r"lie in \[0, 3\)"):
        heldout_pointwise_switched(
            _theta(rng), per_state, np.zeros((2, 2)), np.zeros((2, 2)), [0, 3]
        )
    with pytest.raises(BayesGPDMError, match="same N"):
        heldout_pointwise(
            _theta(rng), np.zeros((3, 2)), np.zeros((2, 2)), np.zeros((1, 2)), np.zeros((1, 2))
        )
    with pytest.raises(BayesGPDMError, match="do not match"):
        heldout_pointwise(
            _theta(rng), np.zeros((3, 2)), np.zeros((3, 2)), np.zeros((1, 3)), np.zeros((1, 2))
        )


# --------------------------------------------------------------------------- over draws

_TRACES = []


def _counted_loo(theta, X, Y, *, jitter):
    _TRACES.append(1)  # runs only while tracing
    return loo_pointwise(theta, X, Y, jitter=jitter)


def test_pointwise_over_draws_equals_a_loop_and_compiles_once(toy, switched_toy):
    X, Y, theta = toy
    rng = np.random.default_rng(5)
    lead = (2, 5)  # (num_chains, num_draws); 10 draws in batches of 4 (a remainder of 2)
    draws = {k: jnp.asarray(float(v) + 0.2 * rng.normal(size=lead)) for k, v in theta.items()}
    out = pointwise_over_draws(_counted_loo, draws, X, Y, batch_size=4, jitter=JITTER)
    assert out.shape == lead + (X.shape[0],)
    for c, m in [(0, 0), (1, 3), (1, 4)]:
        one = {k: v[c, m] for k, v in draws.items()}
        np.testing.assert_allclose(out[c, m], loo_pointwise(one, X, Y), rtol=1e-12, atol=1e-12)
    traced = len(_TRACES)
    again = {k: v + 0.1 for k, v in draws.items()}  # new values, same shapes: no recompilation
    out2 = pointwise_over_draws(_counted_loo, again, X, Y + 0.5, batch_size=4, jitter=JITTER)
    assert len(_TRACES) == traced
    assert not np.allclose(out2, out)
    # per-state θ over draws ((num_draws, num_states) leaves), and a static keyword option
    per_state, *_ = switched_toy
    per_draws = {k: jnp.asarray(0.2 * rng.normal(size=(3, 3))) for k in GPDM_PARAMS}
    got = pointwise_over_draws(
        loo_pointwise_switched, per_draws, per_state, batch_size=None, draw_axes=1
    )
    one = {k: v[1] for k, v in per_draws.items()}
    np.testing.assert_allclose(got[1], loo_pointwise_switched(one, per_state), rtol=1e-12)
    with pytest.raises(BayesGPDMError, match="leading draw shape"):
        pointwise_over_draws(loo_pointwise, {"a": jnp.zeros(3), "b": jnp.zeros(4)}, X, Y)


# --------------------------------------------------------------------------- held-out ELPD


def test_elpd_heldout_is_the_log_mean_density():
    rng = np.random.default_rng(6)
    ll = rng.normal(size=(50, 4)) - 3.0
    res = elpd_heldout(ll)
    np.testing.assert_allclose(res["per_transition"], np.log(np.exp(ll).mean(axis=0)), rtol=1e-13)
    assert res["elpd"] == pytest.approx(res["per_transition"].sum(), rel=1e-14)
    sd = np.std(res["per_transition"])
    assert res["se_points"] == pytest.approx(2 * sd)  # √4 · sd
    # (num_chains, num_draws, n) is flattened; ess scales mc_se by 1/√ESS
    res3 = elpd_heldout(ll.reshape(5, 10, 4), ess=12.5)
    assert res3["elpd"] == pytest.approx(res["elpd"], rel=1e-14)
    assert res3["mc_se"] == pytest.approx(2 * res["mc_se"], rel=1e-12)
    # a draw whose Cholesky failed (-inf everywhere) is a zero density, not an error
    ll[0] = -np.inf
    assert np.isfinite(elpd_heldout(ll)["elpd"])
    with pytest.raises(BayesGPDMError, match="NaN"):
        elpd_heldout(np.full((3, 2), np.nan))


def test_elpd_heldout_mc_se_matches_the_spread_of_repeated_estimates():
    """θ ~ N(0, 1), p_j(θ) = N(y_j; θ, s²): redraw the M posterior draws many times; the sd of
    the elpd estimates must match the delta-method mc_se within 20 %, and their mean the exact
    elpd Σ_j log N(y_j; 0, 1 + s²)."""
    rng = np.random.default_rng(7)
    s, n, M, reps = 0.7, 15, 400, 400
    y = rng.normal(0.0, np.sqrt(1 + s**2), size=n)
    exact = norm.logpdf(y, 0.0, np.sqrt(1 + s**2)).sum()
    est, pred = [], []
    for _ in range(reps):
        theta = rng.normal(size=M)
        res = elpd_heldout(norm.logpdf(y[None, :], theta[:, None], s))
        est.append(res["elpd"])
        pred.append(res["mc_se"])
    est, pred = np.array(est), np.array(pred)
    ratio = np.mean(pred) / np.std(est, ddof=1)
    assert 0.8 < ratio < 1.2, ratio
    assert abs(np.mean(est) - exact) < 4 * np.std(est, ddof=1) / np.sqrt(reps) + np.mean(pred) ** 2


# --------------------------------------------------------------------------- PSIS-LOO


def _conjugate(rng, y, tau2, num_chains=4, num_draws=1000):
    """Gaussian mean, known unit variance, prior N(0, τ²): exact posterior draws and exact LOO."""
    n = y.size
    v = 1 / (1 / tau2 + n)
    mu = v * y.sum() + np.sqrt(v) * rng.normal(size=(num_chains, num_draws))
    log_lik = norm.logpdf(y[None, None, :], mu[..., None], 1.0)
    v_i = 1 / (1 / tau2 + n - 1)
    exact = norm.logpdf(y, v_i * (y.sum() - y), np.sqrt(v_i + 1))  # p(y_i | y_-i)
    return mu, log_lik, exact


def test_psis_loo_recovers_exact_loo_of_a_conjugate_model():
    rng = np.random.default_rng(8)
    y = rng.normal(0.3, 1.0, size=20)
    _, log_lik, exact = _conjugate(rng, y, tau2=10.0)
    res = psis_loo(log_lik)
    assert res["reliable"] and not res["warning"]
    assert res["max_k"] < 0.5 and res["num_k_above_0_7"] == 0 and res["num_k_0_5_to_0_7"] == 0
    assert res["elpd"] == pytest.approx(exact.sum(), abs=0.1)  # ≈ 0.02 seen; se is ≈ 1.9
    np.testing.assert_allclose(res["per_transition"], exact, atol=0.03)
    assert abs(res["elpd"] - exact.sum()) < 0.1 * res["se"]
    assert 0.8 < res["reff"] < 1.25  # independent draws
    assert res["num_draws"] == 4000 and res["num_transitions"] == 20


def test_psis_loo_flags_an_outlier_under_a_concentrated_posterior():
    """Negative control: one point 20 sd away under a posterior of sd 1/√30 gives k > 0.7."""
    rng = np.random.default_rng(9)
    y = np.r_[rng.normal(size=29), 20.0]
    _, log_lik, _ = _conjugate(rng, y, tau2=100.0)
    res = psis_loo(log_lik)
    assert res["pareto_k"][-1] > 0.7 and res["num_k_above_0_7"] >= 1
    assert not res["reliable"] and res["warning"]
    assert res["max_k"] == pytest.approx(res["pareto_k"].max())
    with pytest.raises(BayesGPDMError, match="finite"):
        psis_loo(np.where(np.arange(30) == 0, -np.inf, log_lik))


def test_compare_models_matches_arviz_compare():
    rng = np.random.default_rng(10)
    y = rng.standard_t(4, size=25)
    mu, ll_good, _ = _conjugate(rng, y, tau2=10.0, num_chains=1, num_draws=2000)
    ll_wide = norm.logpdf(y[None, None, :], mu[..., None], 1.6)  # same draws, wrong scale
    idatas = {
        name: az.from_dict(posterior={"mu": mu}, log_likelihood={"y": ll})
        for name, ll in [("unit", ll_good), ("wide", ll_wide)]
    }
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = az.compare(idatas, ic="loo")  # one chain: arviz uses reff = 1
    ours = compare_models(
        {"unit": psis_loo(ll_good, reff=1.0), "wide": psis_loo(ll_wide, reff=1.0)}
    )
    assert list(ours.index) == list(ref.index)
    for name in ref.index:
        assert ours.loc[name, "elpd"] == pytest.approx(ref.loc[name, "elpd_loo"], rel=1e-10)
        assert ours.loc[name, "se"] == pytest.approx(ref.loc[name, "se"], rel=1e-10)
        assert ours.loc[name, "elpd_diff"] == pytest.approx(ref.loc[name, "elpd_diff"], abs=1e-10)
        assert ours.loc[name, "dse"] == pytest.approx(ref.loc[name, "dse"], abs=1e-10)
    assert ours["rank"].tolist() == [0, 1]
    with pytest.raises(BayesGPDMError, match="same transitions"):
        compare_models({"a": {"per_transition": np.zeros(3)}, "b": {"per_transition": np.zeros(4)}})


def test_heldout_elpd_over_draws_on_bundled_walks(walks):
    """End to end on the walks: draws around a data-driven θ, held-out ELPD and its MC error."""
    X, Y, Xs, Ys, theta = walks
    rng = np.random.default_rng(11)
    draws = {k: jnp.asarray(float(v) + 0.1 * rng.normal(size=64)) for k, v in theta.items()}
    ll = pointwise_over_draws(heldout_pointwise, draws, X, Y, Xs, Ys, batch_size=32)
    res = elpd_heldout(ll)
    assert ll.shape == (64, Xs.shape[0]) and np.isfinite(res["elpd"])
    assert 0 < res["mc_se"] < res["se_points"]
    # the log of the mean density is at least the mean of the log densities (Jensen)
    assert np.all(res["per_transition"] >= ll.mean(axis=0) - 1e-12)
