"""Posterior of the GP classifier's log hyperparameters (emcee over the Laplace marginal)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import norm

import bayes_gpdm  # noqa: F401  (float64, XLA flag)
from bayes_gpdm.contacts import label_contacts
from bayes_gpdm.features import encode
from bayes_gpdm.inference.classifier_posterior import (
    classifier_params_for_draws,
    classifier_priors,
    sample_classifier_hyperparameters,
)
from bayes_gpdm.inference.diagnostics import summarize
from bayes_gpdm.inference.priors import LogNormalPrior
from bayes_gpdm.latent import fit_pca, project
from bayes_gpdm.switching.classifier import (
    ClassifierError,
    default_theta,
    fit_classifier,
    log_marginal_likelihood,
    state_logits_mean,
    state_probabilities,
)

NAMES = ("log_lengthscale", "log_variance")  # ravel_pytree order of the sampled coordinates


def _toy():
    """20 points on a line, two classes drawn from sigmoid(3 sin(1.2 x)): not separable."""
    rng = np.random.default_rng(3)
    x = np.linspace(-3.0, 3.0, 20)
    p = 1.0 / (1.0 + np.exp(-3.0 * np.sin(1.2 * x)))
    return x[:, None], (rng.uniform(size=x.size) < p).astype(int)


def _grid_moments(log_q, A, B, priors):
    """Mean, sd and 4th central moment per axis of exp(log q + log prior) on the grid."""
    lp = (
        log_q
        + norm.logpdf(A, priors["log_variance"].mean, priors["log_variance"].sd)
        + norm.logpdf(B, priors["log_lengthscale"].mean, priors["log_lengthscale"].sd)
    )
    w = np.exp(lp - lp.max())
    w /= w.sum()
    out = {}
    for name, X in (("log_variance", A), ("log_lengthscale", B)):
        m = np.sum(w * X)
        out[name] = (m, np.sqrt(np.sum(w * (X - m) ** 2)), np.sum(w * (X - m) ** 4))
    edge = max(w[0].sum(), w[-1].sum(), w[:, 0].sum(), w[:, -1].sum())
    return out, edge


@pytest.fixture(scope="module")
def toy_run():
    Z, y = _toy()
    priors = classifier_priors(Z)
    res = sample_classifier_hyperparameters(
        Z, y, 2, seed=11, max_steps=1000, check_every=250, warn=False
    )
    # Grid reference: log q by the library's definition (the target), the prior by scipy.
    g = 61
    a = priors["log_variance"].mean + np.linspace(-6.0, 6.0, g)
    b = priors["log_lengthscale"].mean + np.linspace(-6.0, 6.0, g)
    A, B = np.meshgrid(a, b, indexing="ij")
    lq = jax.jit(
        jax.vmap(
            lambda lv, ll: log_marginal_likelihood(
                {"log_variance": lv, "log_lengthscale": ll}, Z, y, likelihood="logistic"
            )
        )
    )
    log_q = np.asarray(lq(jnp.asarray(A.ravel()), jnp.asarray(B.ravel()))).reshape(g, g)
    return Z, y, priors, res, (log_q, A, B)


def _mcse(res):
    """Per name: (sample mean, sample sd, conservative ESS = min(bulk ESS, emcee's ESS from τ))."""
    table = summarize(res).table
    draws = res.chains.reshape(-1, res.chains.shape[-1])
    out = {}
    for j, name in enumerate(res.names):
        ess = min(table[name]["ess_bulk"], res.ess_tau[j])
        out[name] = (draws[:, j].mean(), draws[:, j].std(), ess)
    return out


def test_emcee_matches_the_grid_posterior(toy_run):
    Z, y, priors, res, (log_q, A, B) = toy_run
    assert res.names == NAMES
    ref, edge = _grid_moments(log_q, A, B, priors)
    assert edge < 1e-4  # the grid holds the posterior
    est = _mcse(res)
    for name in NAMES:
        m_ref, sd_ref, mu4 = ref[name]
        m, sd, ess = est[name]
        assert ess > 400
        mcse_mean = sd_ref / np.sqrt(ess)
        mcse_sd = np.sqrt((mu4 - sd_ref**4) / (4.0 * sd_ref**2 * ess))  # delta method
        assert abs(m - m_ref) < 4.0 * mcse_mean, (name, m, m_ref, mcse_mean)
        assert abs(sd - sd_ref) < 4.0 * mcse_sd, (name, sd, sd_ref, mcse_sd)
    # the data inform the lengthscale: the posterior is narrower than its prior
    assert ref["log_lengthscale"][1] < 0.85 * priors["log_lengthscale"].sd


def test_negative_control_a_shifted_prior_is_detected(toy_run):
    """The same comparison against the posterior of another prior must fail."""
    Z, y, priors, res, (log_q, A, B) = toy_run
    shifted = dict(priors, log_variance=LogNormalPrior(priors["log_variance"].mean + 0.5, 1.5))
    ref, _ = _grid_moments(log_q, A, B, shifted)
    est = _mcse(res)
    m_ref, sd_ref, _ = ref["log_variance"]
    m, _, ess = est["log_variance"]
    assert abs(m - m_ref) > 4.0 * sd_ref / np.sqrt(ess)


def test_second_run_reuses_the_compiled_density(toy_run):
    Z, y, _, first, _ = toy_run
    again = sample_classifier_hyperparameters(
        Z, y, 2, seed=12, max_steps=20, check_every=10, warn=False
    )
    assert again.compile_time < 0.25 * first.compile_time
    assert np.all(np.isfinite(again.log_prob))


_logits_per_draw = jax.jit(
    jax.vmap(jax.vmap(state_logits_mean, in_axes=(None, 0)), in_axes=(0, None))
)  # (num_draws, num_points, num_states)
_logits = jax.jit(jax.vmap(state_logits_mean, in_axes=(None, 0)))


def _check_params_against_fit_classifier(Z, states, num_states, draws, params, zs):
    """Draw i's batched params reproduce fit_classifier(theta0=theta_i, fit=False).params, and
    their averaged predictive probabilities that classifier's predict_proba."""
    logits = _logits_per_draw(params, zs)
    probs = np.asarray(jax.lax.map(lambda p: state_probabilities(p, zs), params))
    for i in range(params.alpha.shape[0]):
        theta = {k: float(draws[k][i]) for k in draws}
        clf = fit_classifier(Z, states, num_states, theta0=theta, fit=False)
        ref = clf.params
        np.testing.assert_allclose(probs[i], clf.predict_proba(np.asarray(zs)), atol=1e-7)
        np.testing.assert_allclose(params.alpha[i], ref.alpha, rtol=0, atol=1e-8)
        np.testing.assert_array_equal(params.present[i], ref.present)
        np.testing.assert_array_equal(params.base_logits[i], ref.base_logits)
        np.testing.assert_allclose(logits[i], _logits(ref, zs), rtol=0, atol=1e-8)
    return logits


def test_binary_params_reproduce_fit_classifier(toy_run):
    Z, y, _, res, _ = toy_run
    draws = {k: v[0, :3] for k, v in res.theta_draws().items()}
    params = classifier_params_for_draws(Z, y, 2, draws)
    assert params.alpha.shape == (3, 1, Z.shape[0])
    assert params.Z.shape == (3,) + Z.shape
    _check_params_against_fit_classifier(
        Z, y, 2, draws, params, jnp.linspace(-3.5, 3.5, 7)[:, None]
    )


@pytest.fixture(scope="module")
def walk_classifier(walk):
    f = encode(walk)
    Z = np.asarray(project(fit_pca(f.values, 3), jnp.asarray(f.values)))
    labels = label_contacts(walk)
    return Z, np.asarray(labels.states), len(labels.alphabet)


def test_walk_softmax_smoke(walk_classifier):
    Z, states, num_states = walk_classifier
    assert len(np.unique(states)) == 3  # left / right / both: the softmax model, "none" absent
    start = {k: v[0] for k, v in default_theta(Z).items()}  # skips the MAP fit's compilation
    res = sample_classifier_hyperparameters(
        Z,
        states,
        num_states,
        seed=5,
        theta_map=start,
        max_steps=320,  # τ ≈ 20 steps: 160 steps (8τ) left R-hat at 1.02-1.14 over seeds 5-7
        check_every=80,
        num_ensembles=3,
        warn=False,
    )
    assert np.all(np.isfinite(res.chains)) and np.all(np.isfinite(res.log_prob))
    table = summarize(res).table
    for name in NAMES:
        assert table[name]["r_hat"] < 1.1, (name, table[name])
    per_step = res.wall_time / (res.num_ensembles * res.num_steps)
    print(
        f"walk classifier: {per_step * 1e3:.2f} ms per emcee step ({res.num_walkers} walkers), "
        f"compile {res.compile_time:.1f} s, tau {res.tau}"
    )
    draws = {k: np.asarray(v[:, -1]) for k, v in res.theta_draws().items()}  # one per ensemble
    params = classifier_params_for_draws(Z, states, num_states, draws)
    assert params.alpha.shape == (3, 3, Z.shape[0])
    assert params.base_logits.shape == (3, num_states)
    logits = _check_params_against_fit_classifier(
        Z, states, num_states, draws, params, jnp.asarray(Z[::4])
    )
    assert np.all(np.isneginf(np.asarray(logits[..., 3])))  # "none" never occurs
    assert np.all(np.isfinite(np.asarray(logits[..., :3])))


def test_bad_inputs_raise(walk_classifier):
    Z, states, num_states = walk_classifier
    with pytest.raises(ClassifierError, match="constant"):
        sample_classifier_hyperparameters(Z, np.zeros(len(Z), int), 4, seed=0)
    with pytest.raises(ClassifierError, match="constant"):
        classifier_params_for_draws(
            Z, np.ones(len(Z), int), 4, {"log_variance": [0.0], "log_lengthscale": [0.0]}
        )
    with pytest.raises(ClassifierError, match="keys"):
        sample_classifier_hyperparameters(
            Z, states, num_states, seed=0, priors={"log_variance": LogNormalPrior(0.0, 1.0)}
        )
    with pytest.raises(ClassifierError, match="one shape"):
        classifier_params_for_draws(
            Z, states, num_states, {"log_variance": [0.0, 1.0], "log_lengthscale": [0.0]}
        )
    with pytest.raises(ClassifierError, match="states must"):
        sample_classifier_hyperparameters(Z, states[:-1], num_states, seed=0)
