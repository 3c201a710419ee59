"""Posterior predictive trajectories against dense joint Gaussians and the tested rollouts."""

import importlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
from gp_reference import circle, np_kernel

import bayes_gpdm  # noqa: F401  (float64, XLA flags)
from bayes_gpdm.dynamics.gp import DEFAULT_JITTER, condition
from bayes_gpdm.dynamics.kernels import gpdm_kernel
from bayes_gpdm.dynamics.rollout import rollout, rollout_switched
from bayes_gpdm.dynamics.theta import by_state
from bayes_gpdm.predictive import (
    draw_along_path,
    mean_rollout,
    rollouts_over_draws,
    transition_set,
)
from bayes_gpdm.predictive.simulate import NUGGET
from bayes_gpdm.switching.classifier import fit_classifier, state_logits_mean

THETA = {
    "log_rbf_variance": np.log(0.8),
    "log_lengthscale": np.log(0.7),
    "log_linear_variance": np.log(0.3),
    "log_noise_variance": np.log(1e-3),
}
THETA2 = {
    "log_rbf_variance": np.log(1.5),
    "log_lengthscale": np.log(0.4),
    "log_linear_variance": np.log(0.1),
    "log_noise_variance": np.log(4e-3),
}


def _dense_joint_draw(thetas, per_state, path, path_states, xi):
    """``m + chol(Σ + diag ν) ξ`` from the dense joint posterior of f along the path."""
    Xs = np.concatenate([X for X, _ in per_state])
    Ys = np.concatenate([Y for _, Y in per_state])
    ss = np.concatenate([np.full(len(X), s) for s, (X, _) in enumerate(per_state)])
    n = len(Xs)
    allx = np.concatenate([Xs, path])
    alls = np.concatenate([ss, path_states])
    K = np.zeros((len(allx), len(allx)))
    for s, th in enumerate(thetas):
        idx = np.flatnonzero(alls == s)
        K[np.ix_(idx, idx)] = np_kernel(th, allx[idx], allx[idx])
    noise = np.array([np.exp(thetas[s]["log_noise_variance"]) for s in ss])
    Ktt = K[:n, :n] + np.diag(noise + DEFAULT_JITTER)
    Kpt, Kpp = K[n:, :n], K[n:, n:]
    m = Kpt @ np.linalg.solve(Ktt, Ys)
    S = Kpp - Kpt @ np.linalg.solve(Ktt, Kpt.T)
    S = S + np.diag(NUGGET * np.diag(Kpp))
    return m + scipy.linalg.cholesky(S, lower=True) @ xi


def test_draw_along_path_is_the_dense_joint_posterior_draw():
    Z = circle(30, 0.02, 0)
    X, Y = Z[:-1], Z[1:]
    path = circle(11, 0.05, 1)[:12]
    data = transition_set([(X, Y)])
    key = jax.random.key(3)
    f = np.asarray(draw_along_path(key, by_state(THETA, 1), data, path, np.zeros(12)))
    xi = np.asarray(jax.random.normal(key, (12, 3)))
    ref = _dense_joint_draw([THETA], [(X, Y)], path, np.zeros(12, int), xi)
    np.testing.assert_allclose(f, ref, atol=1e-7, rtol=1e-7)


def test_switched_draw_is_the_dense_block_diagonal_draw():
    Z = circle(40, 0.02, 2)
    X, Y = Z[:-1], Z[1:]
    s = (X[:, 0] > 0).astype(int)
    per_state = [(X[s == 0], Y[s == 0]), (X[s == 1], Y[s == 1])]
    path = circle(9, 0.05, 4)[:10]
    ps = (path[:, 0] > 0).astype(int)
    theta_s = {k: jnp.array([THETA[k], THETA2[k]]) for k in THETA}
    key = jax.random.key(5)
    f = np.asarray(draw_along_path(key, theta_s, transition_set(per_state), path, ps))
    xi = np.asarray(jax.random.normal(key, (10, 3)))
    ref = _dense_joint_draw([THETA, THETA2], per_state, path, ps, xi)
    np.testing.assert_allclose(f, ref, atol=1e-7, rtol=1e-7)


def test_a_revisited_point_gets_the_same_function_value():
    """Function consistency: f at a point visited twice agrees (not independent per step)."""
    Z = circle(30, 0.02, 0)
    data = transition_set([(Z[:-1], Z[1:])])
    a, b = np.array([1.6, 0.4, 0.2]), np.array([-1.5, 0.9, -0.3])  # far from the data
    path = np.stack([a, b, a])
    fs = np.asarray(
        jax.vmap(lambda k: draw_along_path(k, by_state(THETA, 1), data, path, np.zeros(3)))(
            jax.random.split(jax.random.key(0), 50)
        )
    )
    spread = fs[:, 0].std(axis=0)
    assert np.all(spread > 0.05)  # genuinely uncertain there
    np.testing.assert_allclose(fs[:, 2], fs[:, 0], atol=1e-3)


def test_mean_rollout_matches_the_tested_rollouts():
    Z = circle(30, 0.01, 0)
    X, Y = Z[:-1], Z[1:]
    ref = rollout(condition(gpdm_kernel(THETA), X, Y), jnp.asarray(Z[0]), 60)
    zs, ss = mean_rollout(by_state(THETA, 1), transition_set([(X, Y)]), Z[0], 60)
    np.testing.assert_allclose(np.asarray(zs), np.asarray(ref), atol=1e-9)
    assert not np.any(np.asarray(ss))

    s = (X[:, 1] > 0).astype(int)
    per_state = [(X[s == 0], Y[s == 0]), (X[s == 1], Y[s == 1])]
    clf = fit_classifier(X, s, 2)
    posts = [
        condition(gpdm_kernel(t), Xs, Ys)
        for t, (Xs, Ys) in zip((THETA, THETA2), per_state, strict=True)
    ]
    rz, rs = rollout_switched(posts, clf.params, state_logits_mean, jnp.asarray(Z[0]), 60)
    theta_s = {k: jnp.array([THETA[k], THETA2[k]]) for k in THETA}
    zs, ss = mean_rollout(
        theta_s,
        transition_set(per_state),
        Z[0],
        60,
        classify=state_logits_mean,
        classifier_params=clf.params,
    )
    np.testing.assert_allclose(np.asarray(zs), np.asarray(rz), atol=1e-8)
    np.testing.assert_array_equal(np.asarray(ss), np.asarray(rs))


def test_one_step_simulation_moments_are_the_gp_predictive():
    """z_1 = f(z_0) + ε: mean μ(z_0), variance σ²_f(z_0) + σ² (Monte Carlo, 4000 draws)."""
    Z = circle(30, 0.02, 0)
    X, Y = Z[:-1], Z[1:]
    z0 = np.array([0.9, 0.5, 0.1])
    M = 4000
    draws = {k: np.full(M, v) for k, v in THETA.items()}
    out = rollouts_over_draws(
        draws, transition_set([(X, Y)]), z0, 2, kind="simulate", key=jax.random.key(1), chunk=M
    )
    z1 = out.latents[:, 1]
    K = np_kernel(THETA, X, X) + np.eye(len(X)) * (
        np.exp(THETA["log_noise_variance"]) + DEFAULT_JITTER
    )
    k = np_kernel(THETA, z0[None], X)[0]
    mu = k @ np.linalg.solve(K, Y)
    var = (
        np_kernel(THETA, z0[None], z0[None])[0, 0]
        - k @ np.linalg.solve(K, k)
        + np.exp(THETA["log_noise_variance"])
    )
    se = np.sqrt(var / M)
    assert np.all(np.abs(z1.mean(0) - mu) < 4 * se)
    # sample variance of a Gaussian: sd ≈ var·√(2/M)
    assert np.all(np.abs(z1.var(0) - var) < 4 * var * np.sqrt(2 / M))


def test_draws_do_not_depend_on_chunking_and_mean_needs_no_key():
    Z = circle(20, 0.02, 0)
    data = transition_set([(Z[:-1], Z[1:])])
    rng = np.random.default_rng(0)
    draws = {k: v + 0.1 * rng.standard_normal(5) for k, v in THETA.items()}
    a = rollouts_over_draws(draws, data, Z[0], 15, kind="simulate", key=jax.random.key(2), chunk=2)
    b = rollouts_over_draws(draws, data, Z[0], 15, kind="simulate", key=jax.random.key(2), chunk=5)
    np.testing.assert_allclose(a.latents, b.latents, atol=1e-12)
    m = rollouts_over_draws(draws, data, Z[0], 15, kind="mean")
    assert m.latents.shape == (5, 15, 3)
    assert np.isfinite(m.latents).all()
    with pytest.raises(bayes_gpdm.errors.BayesGPDMError, match="key"):
        rollouts_over_draws(draws, data, Z[0], 15, kind="simulate")


@pytest.mark.parametrize("method", ["pathwise", "exact"])
def test_function_and_full_process_draws_share_one_compiled_program(method):
    """process_noise is traced: the paths without and with the noise come from one compiled
    batch (a second compilation per model cost ~1.4 s of every report), and they are still
    different processes: with the noise a path leaves the noiseless one, and a one-step
    simulation's spread about the function draw is the noise sd."""
    sim = importlib.import_module("bayes_gpdm.predictive.simulate")

    Z = circle(20, 0.02, 0)
    data = transition_set([(Z[:-1], Z[1:])])
    draws = {k: np.full(4, v) for k, v in THETA.items()}
    run = dict(kind="simulate", key=jax.random.key(7), method=method, chunk=4)
    before = sim._batch._cache_size()
    fn = rollouts_over_draws(draws, data, Z[0], 12, process_noise=False, **run)
    after_first = sim._batch._cache_size()
    full = rollouts_over_draws(draws, data, Z[0], 12, process_noise=True, **run)
    assert sim._batch._cache_size() == after_first <= before + 1
    assert not np.allclose(fn.latents[:, 1:], full.latents[:, 1:])
    np.testing.assert_array_equal(fn.latents[:, 0], full.latents[:, 0])
    # the first step: the same function value, plus the noise sd times a standard normal
    many = {k: np.full(400, v) for k, v in THETA.items()}
    run["chunk"] = 400
    f1 = rollouts_over_draws(many, data, Z[0], 2, process_noise=False, **run).latents[:, 1]
    s1 = rollouts_over_draws(many, data, Z[0], 2, process_noise=True, **run).latents[:, 1]
    sd = np.exp(0.5 * THETA["log_noise_variance"])
    assert np.std((s1 - f1) / sd) == pytest.approx(1.0, abs=0.06)


def test_switched_rollouts_over_draws_match_one_draw_at_a_time():
    """The jitted, vmapped path over draws (static num_states) equals single-draw rollouts."""
    Z = circle(30, 0.01, 0)
    X, Y = Z[:-1], Z[1:]
    s = (X[:, 1] > 0).astype(int)
    per_state = [(X[s == 0], Y[s == 0]), (X[s == 1], Y[s == 1])]
    clf = fit_classifier(X, s, 2)
    data = transition_set(per_state)
    draws = {
        k: np.array([[THETA[k], THETA2[k]], [THETA2[k], THETA[k]], [THETA[k], THETA[k]]])
        for k in THETA
    }
    kw = dict(classify=state_logits_mean, classifier_params=clf.params)
    out = rollouts_over_draws(draws, data, Z[0], 25, kind="mean", chunk=2, **kw)
    sim = rollouts_over_draws(
        draws, data, Z[0], 25, kind="simulate", key=jax.random.key(0), chunk=2, **kw
    )
    assert np.isfinite(sim.latents).all() and set(np.unique(sim.states)) <= {0, 1}
    for m in range(3):
        zs, ss = mean_rollout(
            {k: jnp.asarray(v[m]) for k, v in draws.items()}, data, Z[0], 25, **kw
        )
        np.testing.assert_allclose(out.latents[m], np.asarray(zs), atol=1e-9)
        np.testing.assert_array_equal(out.states[m], np.asarray(ss))


def test_a_classifier_of_another_state_count_is_an_error():
    """Inside jit an out-of-range state would be clamped; the count is checked up front."""
    from bayes_gpdm.errors import BayesGPDMError

    rng = np.random.default_rng(0)
    X, Y = rng.normal(size=(6, 2)), rng.normal(size=(6, 2))
    data = transition_set([(X[:3], Y[:3]), (X[3:], Y[3:])])  # two states

    def three_states(params, z):
        return jnp.zeros(3) + params

    theta = {k: np.zeros(1) for k in ("log_rbf_variance", "log_lengthscale",
                                      "log_linear_variance", "log_noise_variance")}  # fmt: skip
    with pytest.raises(BayesGPDMError, match="classifier has 3 states, the dynamics 2"):
        rollouts_over_draws(
            theta, data, X[0], 5, kind="mean", classify=three_states, classifier_params=0.0
        )
