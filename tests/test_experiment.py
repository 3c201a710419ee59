"""The experiment's stages end to end with one θ per state (a tiny preset on the walk).

The default (shared θ) run is covered by the report tests; this one follows the per-state θ
convention (``(num_states,)`` leaves) through every stage: one emcee run with a state axis, the
predictive, LOO and held-out scores, the summary and the InferenceData, and the figures.
"""

import numpy as np
import pytest

import bayes_gpdm  # noqa: F401
from bayes_gpdm.contacts import label_contacts
from bayes_gpdm.experiment import MODELS
from bayes_gpdm.experiment.fit import CompareSettings
from bayes_gpdm.experiment.run import posterior_compare
from bayes_gpdm.experiment.sample import PosteriorSettings
from bayes_gpdm.experiment.summary import SCHEMA_VERSION
from bayes_gpdm.motion.deepmimic import load_clip
from bayes_gpdm.report import figures

pytestmark = pytest.mark.slow

PER_STATE = PosteriorSettings(
    fit=CompareSettings(num_steps=30, share_hyperparameters=False),
    num_draws=6,
    num_steps=30,
    num_ensembles=2,
    max_steps=200,
    check_every=100,
    sample_classifier=False,
    max_refits=1,
)


@pytest.fixture(scope="module")
def pc():
    walk = load_clip("walk")
    labels = label_contacts(walk)
    heldout = load_clip("walker/0walk_forward")
    return posterior_compare(walk.with_contacts(labels), labels, PER_STATE, seed=2, heldout=heldout)


def test_per_state_theta_has_a_state_axis_in_every_stage(pc):
    sw = pc.fitted.switched
    S, M = sw.num_states, PER_STATE.num_draws
    mp = pc.models["switched"]
    assert all(np.shape(v) == (M, S) for v in mp.theta_draws.values())
    assert all(np.shape(v) == (S,) for v in mp.draws.median_theta.values())
    # one run: chains, draws and diagnostics shared by the states
    post = mp.idata.posterior
    assert post["log_lengthscale"].dims == ("chain", "draw", "state")
    assert list(post["state"].values) == list(sw.alphabet)
    assert "sample_stats" in mp.idata.groups()
    # the states' posteriors are their own
    ls = post["log_lengthscale"].values.reshape(-1, S)
    assert np.ptp(np.median(ls, axis=0)) > 0
    # LOO at every draw, one value per training transition; held out at the predictive draws
    n = sum(len(X) for X, _ in sw.transitions)
    assert mp.loo_pointwise.shape == (post.sizes["chain"], post.sizes["draw"], n)
    assert mp.heldout_pointwise.shape[0] == M and np.isfinite(mp.heldout_pointwise).all()
    # the summary: one entry per state
    theta = pc.summary["switched"]["theta_posterior"]["log_lengthscale"]
    assert isinstance(theta, list) and len(theta) == S
    assert pc.summary["schema_version"] == SCHEMA_VERSION
    for m in MODELS:
        d = pc.fitted.latent_map.latent_dim  # chosen by the auto rule
        assert pc.models[m].sim_latents.shape == (M, PER_STATE.num_steps, d)


def test_at_most_max_refits_mcmc_loo_refits_per_model(pc):
    for m in MODELS:
        loo = pc.summary[m]["loo"]
        # importance sampling has no limit; MCMC refits (the points it cannot do) do
        assert set(loo["importance"]) <= set(loo["refitted"]), m
        assert len(loo["refitted"]) - len(loo["importance"]) <= PER_STATE.max_refits, m
        assert all(k <= 0.7 for k in loo["importance_k"]), m
        # a point above k = 0.7 beyond the limit stays flagged: LOO is then not reliable
        if loo["num_k_above_0_7"]:
            assert not loo["reliable"]


def test_per_state_figures_show_one_group_per_state(pc):
    groups = figures.theta_groups(pc)
    labels = [label for model, label, _, _ in groups if model == "switched"]
    assert labels == [f"switched: {s}" for s in pc.fitted.switched.alphabet]
    rank = figures.rank_plot(pc)  # four θ rows; unswitched, then one column per state
    assert len([a for a in rank.axes if a.get_visible()]) == 4 * (1 + pc.fitted.switched.num_states)


def test_heldout_scores_next_points_with_difference_targets():
    """With ``difference=True`` the GP predicts ``z_t + μ(z_t)``; the held-out density is that of
    the next point ``z_{t+1}`` (a dense numpy reference), not of the difference."""
    from types import SimpleNamespace

    from scipy.stats import multivariate_normal

    from bayes_gpdm.dynamics.gp import DEFAULT_JITTER
    from bayes_gpdm.dynamics.kernels import gpdm_kernel
    from bayes_gpdm.experiment.sample import ModelDraws, ModelSpec
    from bayes_gpdm.experiment.score import score_model

    rng = np.random.default_rng(4)
    Z = np.cumsum(0.3 * rng.standard_normal((12, 2)), axis=0)
    X, Yd = Z[:-1], np.diff(Z, axis=0)
    Zh = Z[3:8] + 0.05 * rng.standard_normal((5, 2))
    theta = {"log_rbf_variance": -1.0, "log_lengthscale": 0.0, "log_linear_variance": -2.0,
             "log_noise_variance": -3.0}  # fmt: skip
    draws1 = {k: np.full(1, v) for k, v in theta.items()}
    ens = SimpleNamespace(
        theta_draws=lambda: {k: v[None] for k, v in draws1.items()}, num_walkers=1
    )
    spec = ModelSpec("unswitched", ((X, Yd),), ("all",), True, (X, Yd))
    got = score_model(ModelDraws(spec, ens, draws1, theta), Zh, difference=True)
    k = gpdm_kernel(theta)
    noise = np.exp(theta["log_noise_variance"]) + DEFAULT_JITTER
    K = np.asarray(k(X, X)) + noise * np.eye(len(X))
    ref = []
    for z, z_next in zip(Zh[:-1], Zh[1:], strict=True):
        ks = np.asarray(k(z[None], X))[0]
        mean = z + ks @ np.linalg.solve(K, Yd)
        var = float(np.asarray(k(z[None], z[None]))[0, 0] - ks @ np.linalg.solve(K, ks)) + noise
        ref.append(multivariate_normal(mean, var * np.eye(2)).logpdf(z_next))
    np.testing.assert_allclose(got.heldout_pointwise[0], ref, rtol=1e-8)


@pytest.mark.parametrize("batched", [False, True], ids=["ml-classifier", "classifier-draws"])
def test_switched_heldout_density_integrates_the_state_with_the_classifier(batched):
    """A switched model scores a held-out transition by the mixture of its states' GPs weighed
    by its classifier's predictive probabilities (each draw's own classifier when they are
    sampled): against dense numpy GP predictives and ``predict_proba`` of a classifier fitted
    at the draw's hyperparameters."""
    from types import SimpleNamespace

    from scipy.special import logsumexp
    from scipy.stats import multivariate_normal

    from bayes_gpdm.dynamics.gp import DEFAULT_JITTER
    from bayes_gpdm.dynamics.kernels import gpdm_kernel
    from bayes_gpdm.experiment.sample import ModelDraws, ModelSpec
    from bayes_gpdm.experiment.score import score_model
    from bayes_gpdm.inference.classifier_posterior import classifier_params_for_draws
    from bayes_gpdm.switching.classifier import fit_classifier

    rng = np.random.default_rng(5)
    Z = np.cumsum(0.3 * rng.standard_normal((21, 2)), axis=0)
    X, Y = Z[:-1], Z[1:]
    states = (X[:, 0] > np.median(X[:, 0])).astype(int)
    per_state = tuple((X[states == s], Y[states == s]) for s in (0, 1))
    Zh = Z[5:12] + 0.1 * rng.standard_normal((7, 2))
    M = 3
    draws = {
        "log_rbf_variance": rng.normal(-1.0, 0.2, M),
        "log_lengthscale": rng.normal(0.0, 0.2, M),
        "log_linear_variance": rng.normal(-2.0, 0.2, M),
        "log_noise_variance": rng.normal(-3.0, 0.2, M),
    }
    clf = fit_classifier(X, states, 2)
    clf_theta = {
        k: np.asarray(v).reshape(-1)[0] + rng.normal(0, 0.3, M) for k, v in clf.theta.items()
    }
    params = classifier_params_for_draws(X, states, 2, clf_theta) if batched else clf.params
    spec = ModelSpec("switched", per_state, ("a", "b"), True, (X, Y), clf)
    ens = SimpleNamespace(theta_draws=lambda: {k: v[None] for k, v in draws.items()}, num_walkers=1)
    median = {k: np.median(v) for k, v in draws.items()}
    got = score_model(ModelDraws(spec, ens, draws, median, None, params, batched), Zh, False)
    for m in range(M):
        theta = {k: v[m] for k, v in draws.items()}
        if batched:
            one = {k: clf_theta[k][m] for k in clf_theta}
            weights = fit_classifier(X, states, 2, theta0=one, fit=False).predict_proba(Zh[:-1])
        else:
            weights = clf.predict_proba(Zh[:-1])
        k = gpdm_kernel(theta)
        noise = np.exp(theta["log_noise_variance"]) + DEFAULT_JITTER
        comp = np.zeros((len(Zh) - 1, 2))
        for s, (Xs, Ys) in enumerate(per_state):
            K = np.asarray(k(Xs, Xs)) + noise * np.eye(len(Xs))
            for j, (z, z_next) in enumerate(zip(Zh[:-1], Zh[1:], strict=True)):
                ks = np.asarray(k(z[None], Xs))[0]
                mean = ks @ np.linalg.solve(K, Ys)
                var = float(np.asarray(k(z[None], z[None]))[0, 0] - ks @ np.linalg.solve(K, ks))
                comp[j, s] = multivariate_normal(mean, (var + noise) * np.eye(2)).logpdf(z_next)
        want = logsumexp(comp, b=weights, axis=1)
        np.testing.assert_allclose(got.heldout_pointwise[m], want, rtol=1e-7)
    # the classifier hesitates here, so the mixture is not the most probable state's density
    plug_in = comp[np.arange(len(comp)), weights.argmax(axis=1)]
    assert np.abs(got.heldout_pointwise[-1] - plug_in).max() > 1e-2
