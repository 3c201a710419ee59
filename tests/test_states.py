"""The unsupervised switched GPDM (:mod:`bayes_gpdm.inference.states`) against independent
references: brute-force enumeration of every label sequence, the library's JAX likelihood, a
full refactorisation, quadrature, and recovery of simulated switching dynamics.
"""

import functools
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.special import gammaln
from scipy.stats import chisquare

from bayes_gpdm.dynamics.gp import log_marginal_likelihood
from bayes_gpdm.dynamics.kernels import gpdm_kernel
from bayes_gpdm.inference import LogNormalPrior, default_priors, sample_switched
from bayes_gpdm.inference import state_labels as sl
from bayes_gpdm.inference import state_sampler as ss
from bayes_gpdm.inference import states as st
from bayes_gpdm.inference.diagnostics import rhat_ess
from bayes_gpdm.switching.model import state_transitions

THETA = {
    "log_rbf_variance": 0.0,
    "log_lengthscale": 0.0,
    "log_linear_variance": -3.0,
    "log_noise_variance": np.log(0.05),
}


def tiny_segments(seed=3):
    """Two clips of 5 frames (8 transitions) whose labels the data leave uncertain."""
    rng = np.random.default_rng(seed)
    return [np.cumsum(0.4 * rng.standard_normal((5, 2)), axis=0) for _ in range(2)]


@functools.cache
def _jitted_likelihood():
    return jax.jit(lambda th, X, Y: log_marginal_likelihood(gpdm_kernel(th), X, Y))


@functools.cache
def _state_log_likelihood(X_bytes, Y_bytes, shape, theta_items):
    X = np.frombuffer(X_bytes).reshape(shape)
    Y = np.frombuffer(Y_bytes).reshape(shape)
    th = {n: jnp.asarray(v) for n, v in theta_items}
    return float(_jitted_likelihood()(th, X, Y))


def reference_log_likelihood(segments, labels, theta, num_states):
    """``Σ_k log p(Y_k | X_k, θ_k)`` by the library's JAX GP and the supervised split."""
    frame_labels, start = [], 0
    for z in segments:
        n = z.shape[0] - 1
        frame_labels.append(np.r_[labels[start : start + n], 0])  # the last frame has no transition
        start += n
    per = state_transitions(segments, frame_labels, num_states)
    total = 0.0
    for k, (X, Y) in enumerate(per):
        if X.shape[0]:
            th = tuple((n, float(np.ravel(v)[min(k, np.size(v) - 1)])) for n, v in theta.items())
            total += _state_log_likelihood(X.tobytes(), Y.tobytes(), X.shape, th)
    return total


def reference_log_prior(labels, lengths, num_states, alpha, kappa):
    """The Dirichlet-multinomial of the sticky prior, uniform start per segment."""
    beta = alpha + kappa * np.eye(num_states)
    n = np.zeros((num_states, num_states))
    start = 0
    for m in lengths:
        s = labels[start : start + m]
        for a, b in zip(s[:-1], s[1:], strict=True):
            n[a, b] += 1
        start += m
    value = 0.0
    for k in range(num_states):
        value += gammaln(beta[k].sum()) - gammaln(beta[k].sum() + n[k].sum())
        value += np.sum(gammaln(beta[k] + n[k]) - gammaln(beta[k]))
    return value - len(lengths) * np.log(num_states)


def statistics(S, lengths, num_states):
    """Indicators whose means the checks compare, ``(..., num_stats)``: ``[s_t = k]`` per site and
    state, ``[s_t = s_u]`` per pair of sites (label-invariant: informative when the posterior is
    symmetric in the state names) and the number of runs.
    """
    S = np.asarray(S)
    T = S.shape[-1]
    parts = [(S[..., :, None] == np.arange(num_states)).reshape(*S.shape[:-1], -1)]
    iu, ju = np.triu_indices(T, k=1)
    parts.append(S[..., iu] == S[..., ju])
    parts.append(num_runs(S, lengths)[..., None])
    return np.concatenate([p.astype(float) for p in parts], axis=-1)


def enumerate_statistics(segments, num_states, theta, alpha, kappa):
    """Exact posterior means of :func:`statistics` given θ, summing over all K^T sequences."""
    lengths = [z.shape[0] - 1 for z in segments]
    T = sum(lengths)
    seqs = np.array(list(itertools.product(range(num_states), repeat=T)))
    logp = np.array(
        [
            reference_log_likelihood(segments, s, theta, num_states)
            + reference_log_prior(s, lengths, num_states, alpha, kappa)
            for s in seqs
        ]
    )
    w = np.exp(logp - logp.max())
    w /= w.sum()
    stats = statistics(seqs, lengths, num_states)
    mean = w @ stats
    var = w @ (stats - mean) ** 2
    return mean, var


def num_runs(S, lengths):
    """Runs of equal labels of each sequence in ``S (..., T)`` (a label-invariant statistic)."""
    S = np.asarray(S)
    ends = np.cumsum(lengths)
    within = np.ones(S.shape[-1] - 1, bool)
    within[ends[:-1] - 1] = False  # no run continues across segments
    return len(lengths) + np.sum((np.diff(S, axis=-1) != 0) & within, axis=-1)


def z_scores(exact, res):
    """|sampled - exact| of every statistic in units of its Monte-Carlo sd (bulk ESS over the
    chains, the exact posterior sd), for the statistics that are not constant.
    """
    mean, var = exact
    stats = statistics(res.states, res.problem.segment_lengths, res.problem.num_states)
    keep = var > 1e-6
    _, ess = rhat_ess(stats[..., keep])
    return np.abs(stats[..., keep].mean(axis=(0, 1)) - mean[keep]) / np.sqrt(var[keep] / ess)


#: Per-state θ that break the symmetry between the state names (so P(s_t = k) is informative).
THETA_PER_STATE = dict(THETA, log_noise_variance=np.log([0.02, 0.2]))


@pytest.fixture(scope="module")
def tiny():
    segs = tiny_segments()
    kw = dict(alpha=st.DEFAULT_ALPHA, kappa=st.DEFAULT_KAPPA)
    return segs, {
        "shared": enumerate_statistics(segs, 2, THETA, **kw),
        "per-state": enumerate_statistics(segs, 2, THETA_PER_STATE, **kw),
    }


def test_numpy_likelihood_is_the_library_gp_likelihood():
    """The sampler's numpy GPDM likelihood equals the JAX one of the supervised split."""
    rng = np.random.default_rng(0)
    segs = tiny_segments(1) + [np.cumsum(rng.standard_normal((7, 2)), axis=0)]
    for shared in (True, False):
        prob = st.states_problem(segs, 3, share_hyperparameters=shared)
        theta = {n: rng.normal(v, 0.5, size=() if shared else 3) for n, v in THETA.items()}
        s = rng.integers(3, size=prob.num_transitions)
        ref = reference_log_likelihood(segs, s, theta, 3)
        np.testing.assert_allclose(st.log_likelihood(prob, s, theta), ref, rtol=1e-10)
        prior = reference_log_prior(s, prob.segment_lengths, 3, prob.alpha, prob.kappa)
        np.testing.assert_allclose(st.log_markov_prior(prob, s), prior, rtol=1e-12)
    bad = dict(THETA, log_noise_variance=200.0)  # outside the support: -inf, never NaN
    assert st.log_likelihood(prob, s, bad) == -np.inf


def test_leave_and_join_updates_equal_a_full_refactorisation():
    """The closed-form changes of a state's GP likelihood (the Gibbs step's) against recomputing."""
    rng = np.random.default_rng(2)
    prob = st.states_problem(tiny_segments(2), 2)
    s = rng.integers(2, size=prob.num_transitions)
    chain = ss.SamplerState(prob, s, THETA, rng)
    d = prob.Y.shape[1]
    for t in range(prob.num_transitions):
        a, b = s[t], 1 - s[t]
        moved = s.copy()
        moved[t] = b
        full = st.log_likelihood(prob, moved, THETA) - st.log_likelihood(prob, s, THETA)
        sa = chain.sets[a]
        fast = ss.join_one(chain.sets[b], chain.grams[b], prob.Y, t) - ss.leave_one_out(
            sa, int(np.searchsorted(sa.idx, t)), d
        )
        np.testing.assert_allclose(fast, full, rtol=1e-8, atol=1e-8)


#: the sweep with no block, shift or filter proposals
NO_LOCAL_MOVES = dict(block_moves=0, shift_moves=0, filter_moves=0)


@pytest.mark.parametrize(
    "case, moves",
    [
        ("shared", dict(num_temperatures=2)),  # the default sweep, tempered
        ("per-state", dict(num_temperatures=1)),  # Gibbs and block moves, untempered
        ("per-state", dict(gibbs=False, num_temperatures=1, filter_moves=0)),  # blocks, shifts
        # the filtered block proposals alone
        ("per-state", dict(gibbs=False, block_moves=0, shift_moves=0, num_temperatures=1)),
        # the long-run proposals alone
        ("per-state", dict(gibbs=False, **NO_LOCAL_MOVES, long_moves=4, num_temperatures=1)),
    ],
    ids=[
        "shared-tempered",
        "per-state",
        "per-state-blocks-only",
        "per-state-filter-only",
        "per-state-long-only",
    ],
)
def test_posterior_of_labels_equals_enumeration(tiny, case, moves):
    """θ fixed, T = 8 over two segments: the sampler's P(s_t = k), P(s_t = s_u) and E[runs]
    equal the sums over all 2^8 sequences within 4.5 Monte-Carlo sd (ESS over 4 chains).
    """
    segs, exact = tiny
    mean, var = exact[case]
    assert np.sum(var > 0.1) >= 10  # the posterior is spread over many sequences
    theta = THETA if case == "shared" else THETA_PER_STATE
    prob = st.states_problem(segs, 2, share_hyperparameters=case == "shared")
    res = ss.sample_states(
        prob, num_sweeps=600, num_warmup=100, seed=11, theta0=theta, sample_theta=False, **moves
    )
    assert z_scores(exact[case], res).max() < 4.5


def test_enumeration_check_fails_for_the_wrong_stickiness(tiny):
    """Negative control: a sampler of another prior (κ = 0) is caught by the same check."""
    segs, exact = tiny
    prob = st.states_problem(segs, 2, kappa=0.0)
    res = ss.sample_states(
        prob, num_sweeps=600, num_warmup=100, seed=11, theta0=THETA, sample_theta=False,
        num_temperatures=1,
    )  # fmt: skip
    assert z_scores(exact["shared"], res).max() > 4.5


# --------------------------------------------------------------------------- simulated switching


def simulate_switching(seed=0, num_clips=2, frames=21, run=10, noise=0.02, turn=-0.3):
    """Clips of a 2-D latent path switching every ``run`` transitions between a rotation by
    0.3 rad and one by ``turn`` rad with a slight contraction (by -0.3 it retraces the first).
    """
    rng = np.random.default_rng(seed)
    segs, labels = [], []
    for _ in range(num_clips):
        z = np.array([1.0, 0.0]) + 0.1 * rng.standard_normal(2)
        path, s = [z], []
        for t in range(frames - 1):
            k = (t // run) % 2
            w, scale = (0.3, 1.0) if k == 0 else (turn, 0.98)
            R = scale * np.array([[np.cos(w), -np.sin(w)], [np.sin(w), np.cos(w)]])
            z = R @ z + noise * rng.standard_normal(2)
            path.append(z)
            s.append(k)
        segs.append(np.array(path))
        labels.append(np.array(s))
    return segs, np.concatenate(labels)


@pytest.fixture(scope="module")
def recovered():
    segs, truth = simulate_switching(noise=0.18)  # noisy: the boundaries are uncertain
    prob = st.states_problem(segs, 2)
    res = ss.sample_states(
        prob, num_sweeps=80, num_warmup=20, seed=5, num_chains=4, num_temperatures=3
    )
    return prob, res, truth


def test_recovers_the_simulated_states(recovered):
    """Matched accuracy against the simulated labels, of the aligned draws on average and of the
    per-transition posterior mode, is at least 90 %.
    """
    prob, res, truth = recovered
    al = sl.align_states(res.states, 2, log_posterior=res.log_posterior)
    named = sl.name_states(al.states, truth, ("ccw", "cw"))
    assert set(named.names) == {"ccw", "cw"}
    assert named.accuracy.mean() >= 0.9
    assert sl.name_states(al.reference, truth).accuracy[0] >= 0.9
    assert named.ari.mean() >= 0.7
    print(f"sweep {1e3 * np.median(res.sweep_seconds):.1f} ms, accuracy {named.summary()}")


def test_chains_agree_on_the_state_fractions(recovered):
    """Split R-hat over 4 independent chains of the aligned state fractions and of the log
    posterior is at most 1.05.
    """
    prob, res, truth = recovered
    al = sl.align_states(res.states, 2, log_posterior=res.log_posterior)
    frac = sl.state_fractions(al.states, 2)[..., :1]
    r_hat, _ = rhat_ess(np.concatenate([frac, res.log_posterior[..., None]], axis=-1))
    assert np.all(r_hat <= 1.05), r_hat


def test_theta_given_labels_matches_the_ensemble_sampler():
    """The slice kernel of θ | s, Z (labels held fixed) against emcee (``sample_switched``)
    on the same transitions and priors: means within 4 Monte-Carlo sd, sds within 20 %.
    """
    segs, truth = simulate_switching()
    X, Y = (np.concatenate(a) for a in zip(*[(z[:-1], z[1:]) for z in segs], strict=True))
    pri = default_priors(X, Y)  # a tighter linear-variance prior: one mode (the RBF one)
    pri = pri.replace(log_linear_variance=LogNormalPrior(pri["log_linear_variance"].mean, 0.5))
    prob = st.states_problem(segs, 2, priors=pri)
    res = ss.sample_states(
        prob, num_sweeps=300, num_warmup=20, seed=2, init=truth, gibbs=False, block_moves=0,
        shift_moves=0, filter_moves=0, num_temperatures=1,
    )  # fmt: skip
    assert np.all(res.states == truth)
    frames = [np.r_[truth[:20], 0], np.r_[truth[20:], 0]]
    per = state_transitions(segs, frames, 2)
    ens = sample_switched(per, seed=3, priors=pri, num_ensembles=4, max_steps=2000, warn=False)
    ref = ens.theta_draws()
    for name in res.theta:
        draws = res.theta[name]
        _, ess = rhat_ess(draws[..., None])
        sd = float(np.std(ref[name]))
        mc = sd * np.sqrt(1 / ess[0] + 1 / 400)  # the ensemble's run stops at ESS >= 400
        assert abs(draws.mean() - float(np.mean(ref[name]))) < 4 * mc, name
        assert abs(draws.std() / sd - 1) < 0.2, name


# --------------------------------------------------------------------------- label switching


def test_adjusted_rand_index_by_hand_and_against_scikit_learn():
    """ARI of a hand-computed case, and of random labellings against scikit-learn's."""
    # a = [0 0 0 1 1 1], b = [0 0 1 1 2 2]: table [[2, 1, 0], [0, 1, 2]]; index = 1 + 1 = 2,
    # rows C(3,2) + C(3,2) = 6, columns 3 · C(2,2) = 3, E = 6 · 3 / C(6,2) = 1.2,
    # ARI = (2 - 1.2) / (4.5 - 1.2) = 0.8 / 3.3
    a, b = np.array([0, 0, 0, 1, 1, 1]), np.array([0, 0, 1, 1, 2, 2])
    assert sl.adjusted_rand_index(a, b) == pytest.approx(0.8 / 3.3, rel=1e-12)
    assert sl.adjusted_rand_index(a, 1 - a) == 1.0  # names do not matter
    sklearn_metrics = pytest.importorskip("sklearn.metrics")
    rng = np.random.default_rng(0)
    for _ in range(20):
        x, y = rng.integers(3, size=30), rng.integers(4, size=30)
        ref = sklearn_metrics.adjusted_rand_score(x, y)
        assert sl.adjusted_rand_index(x, y) == pytest.approx(ref, abs=1e-12)


def test_alignment_undoes_permuted_state_names():
    """Draws that are permutations of noisy copies of one assignment are aligned back to it,
    and the permutation carries per-state values and transition matrices along.
    """
    rng = np.random.default_rng(4)
    truth = np.repeat([0, 1, 2, 0, 1], 8)
    perms = np.array([rng.permutation(3) for _ in range(30)])
    noisy = np.where(rng.random((30, truth.size)) < 0.1, rng.integers(3, size=(30, 40)), truth)
    draws = np.take_along_axis(perms, noisy, axis=1)  # raw label = perm[true label]
    al = sl.align_states(draws.reshape(3, 10, -1), 3)
    ref = al.reference
    # one relabelling of the truth, the same for every draw
    sigma = sl.matching(sl.co_occurrence(truth, ref, 3, 3))
    np.testing.assert_array_equal(sigma[truth], ref)
    np.testing.assert_array_equal(al.states.reshape(30, -1), sigma[noisy])
    values = np.take_along_axis(np.tile([10.0, 20.0, 30.0], (30, 1)), np.argsort(perms), 1)
    aligned = al.permute_states_axis(values.reshape(3, 10, 3)).reshape(30, 3)
    np.testing.assert_array_equal(
        aligned, np.tile(np.array([10.0, 20.0, 30.0])[np.argsort(sigma)], (30, 1))
    )
    named = sl.name_states(al.states, truth, ["a", "b", "c"])
    assert named.accuracy.mean() > 0.85 and named.ari.mean() > 0.7
    assert sorted(named.names) == ["a", "b", "c"]
    more = sl.name_states(al.states, np.minimum(truth, 1), ["a", "b"])  # 3 states, 2 names
    assert sorted(n for n in more.names if n) == ["a", "b"] and None in more.names


# --------------------------------------------------------------------------- calibration


def simulate_from_prior(rng, lengths, theta, alpha, kappa, num_states=2):
    """``(P, s, segments)`` drawn from the model given θ: ``P`` from its Dirichlet rows, ``s``
    from the Markov chain (uniform start per segment) and each target ``y_t = z_{t+1}`` from
    state ``s_t``'s GP given that state's earlier transitions (one function per state, shared
    by the segments; the noise is in ``K``), from a random start ``z_0`` per segment.
    """
    beta = alpha + kappa * np.eye(num_states)
    P = np.stack([rng.dirichlet(b) for b in beta])
    e = {n: np.exp(v) for n, v in theta.items()}

    def k(A, B):  # the GPDM kernel, written out; the noise and jitter on the diagonal below
        sq = ((A[:, None, :] - B[None, :, :]) ** 2).sum(-1)
        rbf = e["log_rbf_variance"] * np.exp(-0.5 * sq / e["log_lengthscale"] ** 2)
        return rbf + e["log_linear_variance"] * A @ B.T

    noise = e["log_noise_variance"] + 1e-8
    seen = [([], []) for _ in range(num_states)]
    segs, labels = [], []
    for m in lengths:
        z = [rng.standard_normal(2)]
        s = [int(rng.integers(num_states))]
        for t in range(m):
            if t:
                s.append(int(rng.choice(num_states, p=P[s[-1]])))
            X, Y = seen[s[-1]]
            x = z[-1][None]
            kxx = k(x, x)[0, 0] + noise
            if X:
                Xa, Ya = np.array(X), np.array(Y)
                kx = k(Xa, x)[:, 0]
                w = np.linalg.solve(k(Xa, Xa) + noise * np.eye(len(X)), kx)
                mean, var = w @ Ya, kxx - w @ kx
            else:
                mean, var = np.zeros(2), kxx
            y = mean + np.sqrt(var) * rng.standard_normal(2)
            X.append(z[-1])
            Y.append(y)
            z.append(y)
        segs.append(np.array(z))
        labels.append(s)
    return P, np.concatenate(labels), segs


def test_stickiness_is_calibrated():
    """Simulation-based calibration (Talts et al. 2018) of the mean self-transition probability
    ``(P_00 + P_11) / 2`` (label-invariant) given θ: its rank among 20 thinned posterior draws is
    uniform over 60 data sets drawn from the model (chi-square over 7 bins, p > 0.001).
    """
    rng = np.random.default_rng(7)
    ranks = []
    for rep in range(60):
        P, s, segs = simulate_from_prior(rng, [6, 6], THETA, st.DEFAULT_ALPHA, st.DEFAULT_KAPPA)
        prob = st.states_problem(segs, 2)
        res = ss.sample_states(
            prob, num_sweeps=80, num_warmup=20, seed=[7, rep], num_chains=1, theta0=THETA,
            sample_theta=False, num_temperatures=1,
        )  # fmt: skip
        draws = np.trace(res.transition_matrix[0, 3::4], axis1=-2, axis2=-1) / 2
        ranks.append(int(np.sum(draws < np.trace(P) / 2)))
    counts = np.bincount(np.asarray(ranks) // 3, minlength=7)
    assert chisquare(counts).pvalue > 1e-3, counts


def test_per_state_theta_of_an_empty_state_is_its_prior():
    """Per-state θ, labels held with no transition in state 1: θ_1's conditional is its prior
    (exact), so its slice draws have the prior's mean and sd; state 0's follow its data.
    """
    segs, _ = simulate_switching()
    prob = st.states_problem(segs, 2, share_hyperparameters=False)
    res = ss.sample_states(
        prob, num_sweeps=300, num_warmup=10, seed=4, num_chains=2, init=np.zeros(40, int),
        gibbs=False, block_moves=0, shift_moves=0, filter_moves=0, num_temperatures=1,
    )  # fmt: skip
    assert all(v.shape == (2, 300, 2) for v in res.theta.values())
    for name, draws in res.theta.items():
        empty = draws[..., 1]
        _, ess = rhat_ess(empty[..., None])
        mean, sd = prob.prior_mean[name][1], prob.prior_sd[name][1]
        assert abs(empty.mean() - mean) < 4 * sd / np.sqrt(ess[0]), name
        assert abs(empty.std() / sd - 1) < 0.2, name
    assert (
        res.theta["log_noise_variance"][..., 0].std() < 0.5 * prob.prior_sd["log_noise_variance"][0]
    )


def test_three_states_equal_enumeration():
    """K = 3 (the two-run proposals and label pairs of the block and flip moves with K - 1 > 1),
    per-state θ, T = 6 over two segments: the sampler against all 3^6 sequences.
    """
    segs = [z[:4] for z in tiny_segments(5)]
    theta = dict(THETA, log_noise_variance=np.log([0.02, 0.1, 0.3]))
    exact = enumerate_statistics(segs, 3, theta, alpha=1.0, kappa=2.0)
    assert np.sum(exact[1] > 0.1) >= 10
    prob = st.states_problem(segs, 3, share_hyperparameters=False, kappa=2.0)
    res = ss.sample_states(
        prob, num_sweeps=600, num_warmup=100, seed=12, theta0=theta, sample_theta=False,
        num_temperatures=1,
    )  # fmt: skip
    z = z_scores(exact, res)
    print(f"K = 3: largest z {z.max():.2f} of {z.size} statistics")
    assert z.max() < 4.5


def test_learned_states_warn_as_the_other_samplers_do():
    """R-hat of a state fraction above RHAT_MAX, or chains no longer than TAU_FACTOR τ, is a
    failed check; a fraction that is the same in every draw (R-hat and τ undefined) is not."""
    from types import SimpleNamespace

    from bayes_gpdm.experiment.states import InferredStates
    from bayes_gpdm.inference.diagnostics import RHAT_MAX, TAU_FACTOR

    def warnings(r_hat, tau, length=100):
        result = SimpleNamespace(states=np.zeros((4, length, 5), dtype=int))
        fractions = np.zeros((4, length, len(r_hat)))
        inf = InferredStates(result, None, fractions, np.asarray(r_hat), np.asarray(tau), (), ())
        return inf.warnings()

    assert warnings([1.0, np.nan], [2.0, np.nan]) == []
    (w,) = warnings([RHAT_MAX + 0.5, 1.0], [2.0, 2.0])
    assert "R-hat" in w and "state0" in w
    (w,) = warnings([1.0, 1.0], [2.0, 100 / TAU_FACTOR])  # 100 sweeps = 10 τ: too short
    assert "state1" in w and "τ" in w
    assert warnings([1.0], [100 / TAU_FACTOR - 0.1]) == []


@pytest.fixture(scope="module")
def one_clip():
    """One clip of 9 frames (8 transitions): long-run proposals reach lengths 2 .. 8."""
    rng = np.random.default_rng(5)
    segs = [np.cumsum(0.4 * rng.standard_normal((9, 2)), axis=0)]
    kw = dict(alpha=st.DEFAULT_ALPHA, kappa=st.DEFAULT_KAPPA)
    return segs, enumerate_statistics(segs, 2, THETA_PER_STATE, **kw)


LONG_ONLY = dict(
    gibbs=False,
    **NO_LOCAL_MOVES,
    long_moves=4,
    num_temperatures=1,
    num_sweeps=2000,
    num_warmup=100,
    seed=11,
    theta0=THETA_PER_STATE,
    sample_theta=False,
)


def test_long_run_proposals_alone_give_the_enumerated_posterior(one_clip, monkeypatch):
    """The long-run move alone (intervals up to the whole clip) samples the labels' posterior
    (θ fixed, against the sum over all 2^8 sequences); without its ``q(s_I) / q(c)`` it does
    not (negative control: the same check fails).
    """
    segs, exact = one_clip
    prob = st.states_problem(segs, 2, share_hyperparameters=False)
    assert z_scores(exact, ss.sample_states(prob, **LONG_ONLY)).max() < 4.5

    def uncorrected(self, c):
        return 0.0 if np.count_nonzero(np.diff(c)) <= 1 else -np.inf

    monkeypatch.setattr(ss.SamplerState, "_runs_log_q", uncorrected)
    assert z_scores(exact, ss.sample_states(prob, **LONG_ONLY)).max() > 4.5
