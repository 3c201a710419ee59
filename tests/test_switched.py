import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bayes_gpdm.contacts import label_contacts
from bayes_gpdm.dynamics.gp import condition
from bayes_gpdm.dynamics.kernels import gpdm_kernel
from bayes_gpdm.dynamics.model import close_cycles, fit_dynamics, stack_transitions
from bayes_gpdm.dynamics.rollout import rollout, rollout_switched
from bayes_gpdm.features import encode
from bayes_gpdm.latent import fit_pca, project
from bayes_gpdm.switching.classifier import state_logits_mean
from bayes_gpdm.switching.model import (
    absorb_rare,
    fit_switched,
    neg_joint_log_likelihood,
    state_transitions,
)


@pytest.fixture(scope="module")
def walk_latents(walk):
    f = encode(walk)
    lm = fit_pca(f.values, 3)
    Z = np.asarray(project(lm, jnp.asarray(f.values)))
    labels = label_contacts(walk)
    return close_cycles([Z], True), close_cycles([labels.states], True), labels.alphabet


def _numpy_gp_mean(theta, X, Y, z, jitter=1e-8):
    """Closed-form GP mean with dense numpy solves (independent of the JAX code)."""
    a, ell = np.exp(theta["log_rbf_variance"]), np.exp(theta["log_lengthscale"])
    b, s2 = np.exp(theta["log_linear_variance"]), np.exp(theta["log_noise_variance"])

    def k(A, B):
        d2 = ((A[:, None, :] - B[None, :, :]) ** 2).sum(-1)
        return a * np.exp(-0.5 * d2 / ell**2) + b * A @ B.T

    K = k(X, X) + (s2 + jitter) * np.eye(len(X))
    return k(z[None], X) @ np.linalg.solve(K, Y)


def test_mean_rollout_matches_a_plain_loop(walk_latents):
    segs, _, _ = walk_latents
    X, Y = stack_transitions(segs)
    m = fit_dynamics(X, Y)
    zs = np.asarray(rollout(m.posterior, jnp.asarray(segs[0][0]), 25))
    z = segs[0][0]
    for t in range(1, 25):
        z = _numpy_gp_mean(m.theta, X, Y, z)[0]
        np.testing.assert_allclose(zs[t], z, atol=1e-8)


def test_transitions_are_assigned_to_their_source_state():
    z = np.arange(12, dtype=float).reshape(6, 2)
    s = np.array([0, 0, 1, 1, 0, 1])
    per = state_transitions([z], [s], 2)
    np.testing.assert_array_equal(per[0][0], z[[0, 1, 4]])
    np.testing.assert_array_equal(per[0][1], z[[1, 2, 5]])
    np.testing.assert_array_equal(per[1][0], z[[2, 3]])
    np.testing.assert_array_equal(per[1][1], z[[3, 4]])


def test_rare_states_take_the_previous_state():
    out = absorb_rare([np.array([2, 0, 0, 3, 3, 1, 1, 2])], keep={0, 1})
    np.testing.assert_array_equal(out[0], [0, 0, 0, 0, 0, 1, 1, 1])


@pytest.mark.parametrize("share", [True, False])
def test_switched_with_one_state_is_the_unswitched_model(walk_latents, share):
    segs, _, _ = walk_latents
    X, Y = stack_transitions(segs)
    plain = fit_dynamics(X, Y)
    one = fit_switched(
        segs, [np.zeros(len(segs[0]), dtype=int)], ("all",), share_hyperparameters=share
    )
    assert one.num_states == 1
    assert one.models[0].log_likelihood == pytest.approx(plain.log_likelihood, abs=1e-6)
    z0 = jnp.asarray(segs[0][0])
    a = np.asarray(rollout(plain.posterior, z0, 200))
    b, s = rollout_switched(one.posteriors, one.classifier.params, state_logits_mean, z0, 200)
    np.testing.assert_allclose(np.asarray(b), a, atol=1e-6)
    assert np.all(np.asarray(s) == 0)


@pytest.fixture(scope="module")
def walk_switched(walk_latents):
    segs, states, alphabet = walk_latents
    return fit_switched(segs, [s.astype(int) for s in states], alphabet)


def test_classifier_on_walk_labels(walk_switched, walk_latents):
    segs, states, alphabet = walk_latents
    sw = walk_switched
    assert sw.alphabet == ("left", "right", "both")  # no flight in walking
    assert sw.train_accuracy >= 0.95
    p = sw.classifier.predict_proba(segs[0])
    np.testing.assert_allclose(p.sum(axis=1), 1.0, atol=1e-9)
    assert np.all((p >= 0) & (p <= 1))


def test_shared_hyperparameters_maximise_the_joint_likelihood(walk_switched, walk_latents):
    segs, states, _ = walk_latents
    sw = walk_switched
    assert len({tuple(sorted(m.theta.items())) for m in sw.models}) == 1
    per = state_transitions(segs, [s.astype(int) for s in states], 4)[:3]
    data = tuple((jnp.asarray(X), jnp.asarray(Y)) for X, Y in per)
    theta = {k: jnp.asarray(v) for k, v in sw.models[0].theta.items()}
    grad = jax.grad(neg_joint_log_likelihood)(theta, data, 1e-8)
    # a stationary point (SCG stops near it; the linear variance drifts along a flat asymptote)
    assert max(abs(float(g)) for g in grad.values()) < 1e-2
    joint = -float(neg_joint_log_likelihood(theta, data, 1e-8))
    assert joint == pytest.approx(sum(m.log_likelihood for m in sw.models), abs=1e-8)
    for k in theta:  # and a maximum: moving any hyperparameter does not raise it
        for step in (-0.05, 0.05):
            moved = {**theta, k: theta[k] + step}
            assert -float(neg_joint_log_likelihood(moved, data, 1e-8)) < joint + 1e-6


def test_rollouts_of_1000_steps_are_finite(walk_switched, walk_latents):
    segs, _, _ = walk_latents
    sw = walk_switched
    z0 = jnp.asarray(segs[0][0])
    zs, ss = rollout_switched(sw.posteriors, sw.classifier.params, state_logits_mean, z0, 1000)
    assert zs.shape == (1000, 3) and np.all(np.isfinite(np.asarray(zs)))
    assert set(np.unique(np.asarray(ss))) <= {0, 1, 2}
    # the switched mean rollout keeps walking: it visits every state again late in the rollout
    assert set(np.unique(np.asarray(ss)[-200:])) == {0, 1, 2}
    post = condition(
        gpdm_kernel({k: jnp.asarray(v) for k, v in sw.models[0].theta.items()}),
        jnp.asarray(segs[0][:-1]),
        jnp.asarray(segs[0][1:]),
    )
    assert np.all(np.isfinite(np.asarray(rollout(post, z0, 1000))))


def test_scg_and_lbfgs_reach_the_same_optimum_on_the_walk(walk_latents):
    segs, _, _ = walk_latents
    X, Y = stack_transitions(segs)
    scg = fit_dynamics(X, Y, method="scg")
    lbfgs = fit_dynamics(X, Y, method="lbfgs")
    assert scg.log_likelihood == pytest.approx(lbfgs.log_likelihood, abs=1e-6)
    for k in scg.theta:
        assert scg.theta[k] == pytest.approx(lbfgs.theta[k], abs=1e-3)
