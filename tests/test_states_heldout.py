"""The learned states' held-out one-step density against independent references: each state's
predictive against the JAX GP core's conditioning, and the filtered density against brute force
over every state sequence of the held-out clip."""

import itertools

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import multivariate_normal

from bayes_gpdm.dynamics.gp import condition, predict
from bayes_gpdm.dynamics.kernels import gpdm_kernel
from bayes_gpdm.experiment.states import learned_one_step_log_density
from bayes_gpdm.inference import states as st
from bayes_gpdm.inference.hmm import one_step_log_densities, stationary_distribution
from bayes_gpdm.inference.state_sampler import StatesResult

THETA = {
    "log_rbf_variance": np.log(0.5),
    "log_lengthscale": np.log(0.8),
    "log_linear_variance": np.log(0.05),
    "log_noise_variance": np.log(0.02),
}


def segments(seed=0, lengths=(7, 6), d=2):
    rng = np.random.default_rng(seed)
    return [np.cumsum(0.3 * rng.standard_normal((n, d)), axis=0) for n in lengths]


def theta_of(theta, k, shared):
    return {n: float(v if shared else v[k]) for n, v in theta.items()}


@pytest.mark.parametrize("shared", [True, False])
@pytest.mark.parametrize("difference", [False, True])
def test_each_states_predictive_is_the_gp_cores_conditioning(shared, difference):
    rng = np.random.default_rng(1)
    prob = st.states_problem(
        segments(), 3, share_hyperparameters=shared, difference=difference
    )
    theta = {n: v if shared else v + rng.normal(0, 0.3, 3) for n, v in THETA.items()}
    s = rng.integers(0, 2, prob.num_transitions)  # state 2 has no transition: its prior
    Xt = rng.normal(size=(4, 2))
    mean, var = st.state_predictive(prob, s, theta, Xt, difference=difference)
    assert mean.shape == (3, 4, 2) and var.shape == (3, 4)
    for k in range(2):
        idx = s == k
        post = condition(
            gpdm_kernel({n: jnp.asarray(v) for n, v in theta_of(theta, k, shared).items()}),
            jnp.asarray(prob.X[idx]),
            jnp.asarray(prob.Y[idx]),
            jitter=prob.jitter,
        )
        m, v = predict(post, jnp.asarray(Xt), include_noise=True, difference=difference)
        np.testing.assert_allclose(mean[k], m, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(var[k], v, rtol=1e-9)
    # the empty state: the GP prior, k(x, x) + noise + jitter, mean 0 (or x)
    th = theta_of(theta, 2, shared)
    prior = np.exp(th["log_rbf_variance"]) + np.exp(th["log_linear_variance"]) * (Xt**2).sum(1)
    np.testing.assert_allclose(
        var[2], prior + np.exp(th["log_noise_variance"]) + prob.jitter, rtol=1e-12
    )
    np.testing.assert_allclose(mean[2], Xt if difference else 0.0, atol=0)


def brute_force(e: np.ndarray, P: np.ndarray) -> np.ndarray:
    """``log p(z_{t+1} | z_1..z_t)`` from ``log p(z_2..z_{t+1} | z_1)``, every state sequence
    summed out, the first state from the stationary distribution."""
    T, K = e.shape
    pi = stationary_distribution(P)
    cum = [0.0]
    for t in range(1, T + 1):
        total = 0.0
        for seq in itertools.product(range(K), repeat=t):
            p = pi[seq[0]] * np.exp(e[0, seq[0]])
            for i in range(1, t):
                p *= P[seq[i - 1], seq[i]] * np.exp(e[i, seq[i]])
            total += p
        cum.append(np.log(total))
    return np.diff(cum)


def test_the_filter_is_the_brute_force_prequential_score():
    rng = np.random.default_rng(2)
    P = rng.dirichlet(np.ones(3) + 5 * np.eye(3)[0], size=3)
    e = rng.normal(-1.0, 2.0, size=(5, 3))
    np.testing.assert_allclose(one_step_log_densities(e, P), brute_force(e, P), rtol=1e-10)
    # densities far below exp's range are shifted, not lost
    np.testing.assert_allclose(
        one_step_log_densities(e - 900.0, P), brute_force(e, P) - 900.0, rtol=1e-12
    )
    # a transition no state explains scores -inf and the others keep their value
    e_bad = e.copy()
    e_bad[2] = -np.inf
    out = one_step_log_densities(e_bad, P)
    assert out[2] == -np.inf and np.isfinite(np.delete(out, 2)).all()


def result_of(prob, states, theta, P) -> StatesResult:
    """A StatesResult of given draws (one chain) for the scoring function."""
    M = states.shape[0]
    return StatesResult(
        states=states[None],
        theta={n: np.asarray(v)[None] for n, v in theta.items()},
        transition_matrix=P[None],
        log_posterior=np.zeros((1, M)),
        sweep_seconds=np.zeros((1, M)),
        acceptance={},
        problem=prob,
    )


def test_heldout_density_is_the_posterior_mixture_of_brute_force_filters():
    train, held = segments(3), segments(4, lengths=(5, 4))
    prob = st.states_problem(train, 2, share_hyperparameters=False)
    rng = np.random.default_rng(5)
    M = 3
    states = rng.integers(0, 2, (M, prob.num_transitions))
    theta = {n: v + rng.normal(0, 0.2, (M, 2)) for n, v in THETA.items()}
    P = rng.dirichlet([4.0, 1.0], size=(M, 2))
    P[:, 1] = P[:, 1, ::-1]
    res = learned_one_step_log_density(result_of(prob, states, theta, P), held)
    # reference: per draw and held-out clip, each state's Gaussian by scipy, brute force over
    # the clip's state sequences, then the mean of the densities over the draws
    per_draw = []
    for m in range(M):
        rows = []
        for z in held:
            mean, var = st.state_predictive(
                prob, states[m], {n: v[m] for n, v in theta.items()}, z[:-1]
            )
            e = np.array(
                [
                    [
                        multivariate_normal(mean[k, t], var[k, t] * np.eye(2)).logpdf(z[t + 1])
                        for k in range(2)
                    ]
                    for t in range(len(z) - 1)
                ]
            )
            rows.append(brute_force(e, P[m]))
        per_draw.append(np.concatenate(rows))
    expected = np.log(np.mean(np.exp(per_draw), axis=0))
    np.testing.assert_allclose(res["per_transition"], expected, rtol=1e-9)
    assert res["num_transitions"] == 7 and res["num_draws"] == M
    assert res["total"] == pytest.approx(expected.sum())
    # thinning keeps evenly spaced draws
    assert learned_one_step_log_density(
        result_of(prob, states, theta, P), held, max_draws=2
    )["num_draws"] == 2


def test_dynamax_is_imported_without_changing_jax_for_the_process():
    """dynamax's import sets jax_default_matmul_precision (part of every trace's cache key:
    every program compiled before would compile again); through dynamax_hmm it stays as it was.
    A fresh process each, so that dynamax is imported for the first time."""
    import subprocess
    import sys

    probe = (
        "import jax, jax.numpy as jnp, bayes_gpdm\n"
        "f = jax.jit(lambda x: 2 * x); f(jnp.ones(3))\n"
        "before = jax.config.jax_default_matmul_precision\n"
        "{imp}\n"
        "print(before, jax.config.jax_default_matmul_precision, f._cache_size())\n"
    )
    ours = "from bayes_gpdm.inference.hmm import dynamax_hmm; dynamax_hmm().hmm_filter"
    raw = "import dynamax.hidden_markov_model"  # the negative control: the side effect itself

    def run(imp):
        code = probe.format(imp=imp) + "f(jnp.ones(3)); print(f._cache_size())\n"
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        assert out.returncode == 0, out.stderr[-2000:]
        first, second = out.stdout.strip().splitlines()[-2:]
        return first.split(), int(second)

    (before, after, n0), n1 = run(ours)
    assert after == before and n1 == int(n0) == 1  # the same compiled program is used again
    (before, after, n0), n1 = run(raw)
    assert after == "float32" != before and n1 == int(n0) + 1  # recompiled under the new key
