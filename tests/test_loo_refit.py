"""LOO where PSIS fails, by importance sampling and by MCMC refits, against an independent sampler
(NUTS) of p(θ | y_-i)."""

import jax
import numpy as np
import pytest
from scipy.special import logsumexp

import bayes_gpdm  # noqa: F401
from bayes_gpdm.dynamics.model import stack_transitions
from bayes_gpdm.experiment.sample import ModelDraws, ModelSpec, model_priors
from bayes_gpdm.experiment.score import refit_loo, without_transition
from bayes_gpdm.experiment.streams import Streams
from bayes_gpdm.inference import sample_switched
from bayes_gpdm.inference.comparison import (
    heldout_pointwise,
    loo_pointwise_switched,
    pointwise_over_draws,
    psis_loo,
)
from bayes_gpdm.inference.loo_importance import importance_loo
from bayes_gpdm.inference.nuts import sample_gpdm_nuts

KW = dict(num_ensembles=4, max_steps=2000, check_every=100, progress=False, warn=False)


def _circle(n=30, seed=0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    z = np.stack([np.cos(t), np.sin(t), 0.3 * np.cos(2 * t)], 1) + 0.02 * rng.normal(size=(n, 3))
    z[20] += 0.04  # a small glitch: the transitions into and out of frame 20 stand out
    return z


def test_without_removes_one_transition_in_state_major_order():
    a = (np.arange(6.0).reshape(3, 2), np.arange(6.0).reshape(3, 2) + 10)
    b = (np.arange(4.0).reshape(2, 2) + 100, np.arange(4.0).reshape(2, 2) + 200)
    spec = ModelSpec("switched", (a, b), ("p", "q"), True, a)
    per, s, x, y = without_transition(spec, 4)  # the second transition of state 1
    assert s == 1 and x.tolist() == [[102.0, 103.0]] and y.tolist() == [[202.0, 203.0]]
    assert per[0][0].shape == (3, 2) and per[1][0].tolist() == [[100.0, 101.0]]


@pytest.fixture(scope="module")
def circle_posterior():
    """The θ posterior of a noisy circle, its PSIS-LOO and, for the point of largest ``k``,
    the independent reference ``log p(y_i | y_-i)`` by NUTS on ``p(θ | y_-i)``.
    """
    X, Y = stack_transitions([_circle()])
    spec = ModelSpec("unswitched", ((X, Y),), ("all",), True, (X, Y))
    ens = sample_switched([(X, Y)], seed=[1, 2], priors=model_priors(spec), **KW)
    loo_pw = pointwise_over_draws(
        loo_pointwise_switched, ens.theta_draws(), [(X, Y)], draw_axes=2
    )
    loo = psis_loo(loo_pw)
    i = int(np.argmax(loo["pareto_k"]))
    keep = np.arange(len(X)) != i
    post = sample_gpdm_nuts(
        [(X[keep], Y[keep])],
        key=jax.random.key(0),
        priors=model_priors(spec),
        num_chains=2,
        num_warmup=300,
        num_samples=500,
    )
    theta = {k: np.asarray(v).reshape(-1) for k, v in post.samples["theta"].items()}
    ll = pointwise_over_draws(
        heldout_pointwise, theta, X[keep], Y[keep], X[i : i + 1], Y[i : i + 1]
    ).ravel()
    ref = float(logsumexp(ll) - np.log(ll.size))
    return spec, ens, loo, i, ref


def _check_replaced(out, loo, i, ref):
    # an outlier's density is dominated by the posterior's tail (large noise draws), so the
    # glitch is small enough that two samplers' Monte-Carlo estimates can agree to 0.1 nats
    assert abs(out["per_transition"][i] - ref) < 0.1, (out["per_transition"][i], ref)
    # the other points keep their PSIS values; the totals are recomputed from them
    others = np.arange(len(loo["per_transition"])) != i
    np.testing.assert_allclose(out["per_transition"][others], loo["per_transition"][others])
    assert np.isclose(out["elpd"], out["per_transition"].sum())
    assert np.isclose(out["p_loo"] + out["elpd"], loo["p_loo"] + loo["elpd"])


def test_mcmc_refit_matches_nuts_on_the_leave_one_out_posterior(circle_posterior):
    spec, ens, loo, i, ref = circle_posterior
    k_second = float(np.sort(loo["pareto_k"])[-2])
    draws = ModelDraws(spec, ens, {}, {})
    out = refit_loo(draws, loo, False, KW, Streams(5), k_thresh=k_second, importance=False)
    assert out["refitted"] == [i] and out["importance"] == []
    _check_replaced(out, loo, i, ref)


def test_importance_sampled_loo_matches_nuts_on_the_leave_one_out_posterior(circle_posterior):
    spec, ens, loo, i, ref = circle_posterior
    k_second = float(np.sort(loo["pareto_k"])[-2])
    draws = ModelDraws(spec, ens, {}, {})
    # max_refits=0: no MCMC refit may run, so the value can only come from importance sampling
    out = refit_loo(draws, loo, False, KW, Streams(5), k_thresh=k_second, max_refits=0)
    assert out["refitted"] == [i] and out["importance"] == [i]
    assert out["importance_k"][0] <= 0.7
    _check_replaced(out, loo, i, ref)


def test_importance_sampling_flags_a_proposal_that_misses_the_posterior(circle_posterior):
    spec, ens, loo, i, ref = circle_posterior
    flat = ens.chains.reshape(-1, ens.chains.shape[-1])
    # draws shifted by 3 posterior sds and shrunk: the proposal misses most of the posterior
    wrong = flat.mean(0) + 3 * flat.std(0) + 0.3 * (flat - flat.mean(0))
    kw = dict(priors=model_priors(spec), seed=0)
    res = importance_loo(wrong, ens.unravel, spec.per_state, [i], max_adaptations=0, **kw)
    assert res.pareto_k[0] > 0.7 and not res.reliable.any()
    # proposals refitted to the point's own weights find the posterior again
    res = importance_loo(wrong, ens.unravel, spec.per_state, [i], **kw)
    assert res.reliable.all() and res.adaptations[0] >= 1
    assert abs(res.elpd[0] - ref) < 0.1, (res.elpd[0], ref)
