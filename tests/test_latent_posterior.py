"""Latent-trajectory posterior (bayes_gpdm.inference.latent) against independent references.

References: the log density built densely with numpy/scipy (scipy.stats.norm for the
observations, scipy.stats.multivariate_normal per latent column for each state's GP with the
kernel matrix written out by hand), finite differences for the gradient, scipy's optimiser on
the numpy density for the MAP, and brute-force grid integration of the exact posterior of a
3-frame, 1-D trajectory for the NUTS posterior moments (with a negative control that must fail).
"""

import arviz as az
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize
from jax.flatten_util import ravel_pytree
from scipy.stats import multivariate_normal, norm

from bayes_gpdm.dynamics.kernels import GPDM_PARAMS, Linear, WhiteNoise
from bayes_gpdm.inference.latent import (
    LOG_BOUND,
    ChainStats,
    LatentPosterior,
    ebfmi,
    latent_map_point,
    make_latent_logdensity,
    sample_latent_posterior,
    transition_sources,
)
from bayes_gpdm.latent.pca import fit_pca, project

JITTER = 1e-8
THETA_MEAN = {
    "log_rbf_variance": 0.0,
    "log_lengthscale": 0.0,
    "log_linear_variance": -0.5,
    "log_noise_variance": -3.0,
}
NOISE_MEAN = np.log(0.01)


def log_prior_theta(theta):
    """Independent N(mean_k, 1) on each log hyperparameter (works on numpy and jax values)."""
    return sum(-0.5 * (theta[k] - m) ** 2 - 0.5 * np.log(2 * np.pi) for k, m in THETA_MEAN.items())


def log_prior_noise(log_noise):
    """N(log 0.01, 2²) on log σ_q²."""
    return -0.5 * ((log_noise - NOISE_MEAN) / 2.0) ** 2 - np.log(2.0 * np.sqrt(2 * np.pi))


def make_clip(num_frames, latent_dim, pose_dim, seed, noise=0.05):
    """Poses from a noisy closed loop in a random linear embedding, and their PCA map."""
    rng = np.random.default_rng(seed)
    t = 2 * np.pi * np.arange(num_frames) / num_frames
    Z = np.stack([np.cos(t), np.sin(t)], axis=1)[:, :latent_dim]
    Q = Z @ rng.normal(size=(latent_dim, pose_dim)) + noise * rng.normal(
        size=(num_frames, pose_dim)
    )
    Q = Q * np.array([1.0, 2.0, 0.5, 1.5])[:pose_dim] + 1.0
    return Q, fit_pca(Q, latent_dim, standardize=True)


# ----------------------------------------------------------------------------------------------
# dense numpy/scipy reference
# ----------------------------------------------------------------------------------------------


def np_kernel(theta, A, B):
    a, ell = np.exp(theta["log_rbf_variance"]), np.exp(theta["log_lengthscale"])
    b = np.exp(theta["log_linear_variance"])
    d2 = ((A[:, None, :] - B[None, :, :]) ** 2).sum(-1)
    return a * np.exp(-0.5 * d2 / ell**2) + b * A @ B.T


def reference_logdensity(Q, lmap, Z, theta, log_noise, sources, share_theta, x1_scale=1.0):
    """The joint log density written out densely with numpy and scipy.stats."""
    mean, scale, W = (np.asarray(a) for a in (lmap.mean, lmap.scale, lmap.components))
    Z = np.asarray(Z)
    N = Z.shape[0]
    sigma = np.sqrt(np.exp(log_noise)) * scale  # σ_q c_j per column
    value = norm.logpdf(Q, loc=(Z @ W) * scale + mean, scale=sigma).sum()
    value += norm.logpdf(Z[0], 0.0, x1_scale).sum()
    for s, src in enumerate(sources):
        th = theta if share_theta else {k: v[s] for k, v in theta.items()}
        Xin, Y = Z[src], Z[(src + 1) % N]
        K = np_kernel(th, Xin, Xin) + (np.exp(th["log_noise_variance"]) + JITTER) * np.eye(len(src))
        value += sum(
            multivariate_normal.logpdf(Y[:, j], np.zeros(len(src)), K) for j in range(Z.shape[1])
        )
    if share_theta:
        value += log_prior_theta(theta)
    else:
        value += sum(
            log_prior_theta({k: v[s] for k, v in theta.items()}) for s in range(len(sources))
        )
    return value + log_prior_noise(log_noise)


def random_position(p0, seed, share_theta):
    rng = np.random.default_rng(seed)
    shape = () if share_theta else (2,)
    theta = {k: m + 0.3 * rng.normal(size=shape) for k, m in THETA_MEAN.items()}
    Z = np.asarray(p0["Z"]) + 0.1 * rng.normal(size=p0["Z"].shape)
    return {"Z": Z, "theta": theta, "log_obs_noise": np.log(0.02) + 0.2 * rng.normal()}


@pytest.fixture(scope="module")
def clip():
    return make_clip(10, 2, 4, seed=3)


@pytest.mark.parametrize(
    "cyclic, switched, share_theta",
    [(False, False, True), (True, False, True), (True, True, True), (True, True, False)],
)
def test_logdensity_matches_dense_reference(clip, cyclic, switched, share_theta):
    Q, lmap = clip
    states = np.array([0, 0, 1, 1, 1, 0, 0, 1, 1, 0]) if switched else None
    ld, p0 = make_latent_logdensity(
        Q,
        lmap,
        cyclic=cyclic,
        states=states,
        num_states=2 if switched else None,
        share_theta=share_theta,
        log_prior_theta=log_prior_theta,
        log_prior_noise=log_prior_noise,
    )
    if switched:  # sources by hand: transition t = (t -> t+1 mod N) takes the state of frame t
        sources = [np.flatnonzero(states == s) for s in (0, 1)]
        sources = [s[s < (10 if cyclic else 9)] for s in sources]
    else:
        sources = [np.arange(10 if cyclic else 9)]
    ld = jax.jit(ld)
    for seed in range(3):
        pos = random_position(p0, seed, share_theta)
        ref = reference_logdensity(
            Q, lmap, pos["Z"], pos["theta"], pos["log_obs_noise"], sources, share_theta
        )
        got = float(ld(jax.tree_util.tree_map(jnp.asarray, pos)))
        assert np.isfinite(ref)
        assert got == pytest.approx(ref, rel=1e-10, abs=1e-8)


def test_index_sets_equal_state_vector(clip):
    Q, lmap = clip
    states = np.array([0, 0, 1, 1, 1, 0, 0, 1, 1, 0])
    kw = dict(cyclic=True, log_prior_theta=log_prior_theta, log_prior_noise=log_prior_noise)
    ld_vec, p0 = make_latent_logdensity(Q, lmap, states=states, **kw)
    sets = [[0, 1, 5, 6, 9], [2, 3, 4, 7, 8]]
    ld_sets, _ = make_latent_logdensity(Q, lmap, states=sets, **kw)
    ld_one, _ = make_latent_logdensity(Q, lmap, **kw)
    pos = jax.tree_util.tree_map(jnp.asarray, random_position(p0, 7, True))
    v_vec, v_sets, v_one = (float(jax.jit(f)(pos)) for f in (ld_vec, ld_sets, ld_one))
    assert v_vec == pytest.approx(v_sets, abs=1e-10)
    assert abs(v_vec - v_one) > 1e-3  # the split matters
    with pytest.raises(ValueError, match="partition"):
        transition_sources(10, cyclic=True, states=[[0, 1, 2], [3, 4]])
    with pytest.raises(ValueError, match="partition"):  # the wrap source 9 is not a transition
        transition_sources(10, cyclic=False, states=[[0, 1, 2, 3, 4], [5, 6, 7, 8, 9]])


def test_gradient_matches_finite_differences(clip):
    Q, lmap = clip
    ld, p0 = make_latent_logdensity(
        Q,
        lmap,
        cyclic=True,
        states=np.array([0, 0, 1, 1, 1, 0, 0, 1, 1, 0]),
        share_theta=False,
        log_prior_theta=log_prior_theta,
        log_prior_noise=log_prior_noise,
    )
    pos = jax.tree_util.tree_map(jnp.asarray, random_position(p0, 11, False))
    x0, unravel = ravel_pytree(pos)
    f = jax.jit(lambda x: ld(unravel(x)))
    g = np.asarray(jax.jit(jax.grad(lambda x: ld(unravel(x))))(x0))
    h = 1e-5
    eye = np.eye(x0.size)
    fd = np.array([(float(f(x0 + h * e)) - float(f(x0 - h * e))) / (2 * h) for e in eye])
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-6 * np.abs(fd).max())
    n_z = pos["Z"].size  # Z comes first in the flattened order ("Z" < "log_obs_noise" < ...)
    assert np.abs(g[:n_z]).max() > 1.0  # the Z block is exercised, not trivially zero


def test_bad_positions_give_minus_inf_and_finite_gradients(clip):
    Q, lmap = clip
    ld, p0 = make_latent_logdensity(
        Q, lmap, cyclic=True, log_prior_theta=log_prior_theta, log_prior_noise=log_prior_noise
    )
    vg = jax.jit(jax.value_and_grad(ld))
    good = jax.tree_util.tree_map(jnp.asarray, random_position(p0, 1, True))

    def with_(**changes):
        pos = jax.tree_util.tree_map(lambda x: x, good)
        for k, v in changes.items():
            if k == "Z":
                pos["Z"] = v
            elif k == "log_obs_noise":
                pos["log_obs_noise"] = jnp.asarray(v, dtype=jnp.float64)
            else:
                pos["theta"] = {**pos["theta"], k: jnp.asarray(v, dtype=jnp.float64)}
        return pos

    bad = [
        with_(log_obs_noise=1e3),
        with_(log_obs_noise=np.nan),
        with_(log_obs_noise=-np.inf),
        with_(log_noise_variance=1e3),
        with_(log_lengthscale=-(LOG_BOUND + 1)),
        with_(Z=good["Z"].at[3, 1].set(np.nan)),
        with_(Z=good["Z"].at[0, 0].set(np.inf)),
    ]
    for pos in bad:
        value, grad = vg(pos)
        assert float(value) == -np.inf
        assert all(np.all(np.isfinite(g)) for g in jax.tree_util.tree_leaves(grad))
    value, grad = vg(good)
    assert np.isfinite(float(value))

    # a kernel that is not positive definite: the Cholesky factorisation fails -> -inf
    def broken_kernel(theta):
        return Linear(-jnp.exp(theta["a"])) + WhiteNoise(jnp.exp(theta["b"]) * 0.0)

    ld_b, p_b = make_latent_logdensity(
        Q,
        lmap,
        cyclic=True,
        log_prior_theta=lambda th: -0.5 * (th["a"] ** 2 + th["b"] ** 2),
        log_prior_noise=log_prior_noise,
        kernel_fn=broken_kernel,
        theta0={"a": 0.0, "b": 0.0},
    )
    value, grad = jax.jit(jax.value_and_grad(ld_b))(p_b)
    assert float(value) == -np.inf
    assert all(np.all(np.isfinite(g)) for g in jax.tree_util.tree_leaves(grad))


def test_fixed_parameter_checks(clip):
    Q, lmap = clip
    kw = dict(cyclic=True, log_prior_theta=log_prior_theta, log_prior_noise=log_prior_noise)
    ld, p0 = make_latent_logdensity(Q, lmap, fixed={"log_obs_noise": -4.0}, **kw)
    assert set(p0) == {"Z", "theta"}
    with pytest.raises(ValueError, match="unknown fixed"):
        make_latent_logdensity(Q, lmap, fixed={"Z": p0["Z"]}, **kw)
    with pytest.raises(ValueError, match="LOG_BOUND"):
        make_latent_logdensity(Q, lmap, fixed={"log_obs_noise": np.nan}, **kw)
    with pytest.raises(ValueError, match="shape"):
        bad = {k: np.zeros(2) for k in GPDM_PARAMS}
        make_latent_logdensity(Q, lmap, fixed={"theta": bad}, **kw)


# ----------------------------------------------------------------------------------------------
# exact check: 3 frames, 1-D latents, θ and σ_q fixed, posterior moments by grid integration
# ----------------------------------------------------------------------------------------------

THETA_FIXED = {
    "log_rbf_variance": np.log(1.0),
    "log_lengthscale": np.log(0.7),
    "log_linear_variance": np.log(0.5),
    "log_noise_variance": np.log(0.05),
}
LOG_OBS_FIXED = np.log(0.4**2)


def tiny_problem():
    rng = np.random.default_rng(5)
    x = np.array([[0.9], [-0.2], [1.1]])
    Q = x @ rng.normal(size=(1, 4)) + 0.1 * rng.normal(size=(3, 4)) + 0.5
    return Q, fit_pca(Q, 1)


def grid_log_posterior(Q, lmap, g1, g2, g3, with_prior=True):
    """Unnormalised log p(z_1, z_2, z_3 | Q, θ, σ_q) on a grid, closed-form 2x2 GP (numpy).

    Inputs (z_1, z_2), targets (z_2, z_3); K = [[k11, k12], [k12, k22]] + (η + jitter) I.
    """
    m, c, W = (np.asarray(a) for a in (lmap.mean, lmap.scale, lmap.components))
    s2 = np.exp(LOG_OBS_FIXED)
    Q_scaled = (Q - m) / c  # the observation term is Σ_t |Q_scaled[t] - z_t W|² / (2 σ²) + const
    obs = 0.0
    for t, g in enumerate((g1, g2, g3)):
        r = Q_scaled[t][None, None, None, :] - g[..., None] * W[0]
        obs = obs - 0.5 * np.sum(r * r, axis=-1) / s2
    if not with_prior:
        return obs
    th = THETA_FIXED
    a, ell = np.exp(th["log_rbf_variance"]), np.exp(th["log_lengthscale"])
    b, eta = np.exp(th["log_linear_variance"]), np.exp(th["log_noise_variance"]) + JITTER

    def k(u, v):
        return a * np.exp(-0.5 * (u - v) ** 2 / ell**2) + b * u * v

    k11, k12, k22 = k(g1, g1) + eta, k(g1, g2), k(g2, g2) + eta
    det = k11 * k22 - k12**2
    quad = (k22 * g2**2 - 2 * k12 * g2 * g3 + k11 * g3**2) / det  # vᵀ K⁻¹ v, v = (z_2, z_3)
    gp = -0.5 * np.log(det) - 0.5 * quad
    return obs + gp - 0.5 * g1**2  # + log N(z_1; 0, 1)


@pytest.fixture(scope="module")
def tiny():
    Q, lmap = tiny_problem()
    xhat = np.asarray(project(lmap, jnp.asarray(Q)))[:, 0]
    axes = [np.linspace(x - 3.5, x + 3.5, 141) for x in xhat]
    G = np.meshgrid(*axes, indexing="ij")
    lp = grid_log_posterior(Q, lmap, *G)
    edge = max(
        lp[[0, -1]].max(), lp[:, [0, -1]].max(), lp[:, :, [0, -1]].max()
    )  # the box holds the mass
    assert edge < lp.max() - 30  # e^-30: the mass outside is negligible
    w = np.exp(lp - lp.max())
    w /= w.sum()
    moments = {
        "mean": np.array([np.sum(w * g) for g in G]),
        "m2": np.array([np.sum(w * g**2) for g in G]),
        "m4": np.array([np.sum(w * g**4) for g in G]),
    }
    ld, p0 = make_latent_logdensity(
        Q,
        lmap,
        cyclic=False,
        log_prior_theta=log_prior_theta,
        log_prior_noise=log_prior_noise,
        fixed={"theta": THETA_FIXED, "log_obs_noise": LOG_OBS_FIXED},
    )
    return Q, lmap, xhat, moments, ld, p0


def test_map_matches_numpy_optimum(tiny):
    Q, lmap, xhat, _, ld, p0 = tiny
    res = latent_map_point(ld, p0)
    assert res.success
    ref = scipy.optimize.minimize(
        lambda x: -grid_log_posterior(Q, lmap, *x),
        xhat,
        method="Nelder-Mead",
        options={"xatol": 1e-10, "fatol": 1e-14, "maxiter": 20000},
    )
    np.testing.assert_allclose(np.asarray(res.position["Z"])[:, 0], ref.x, atol=1e-5)
    assert res.log_density >= float(ld(p0))


def test_nuts_posterior_moments_match_grid_integration(tiny):
    """Exact check: ESS-gated, |E_nuts[g] - E_grid[g]| < 4 sd_grid(g) / sqrt(ESS(g)) for g = x, x².

    Negative control: the observation-only posterior mean f(q_t) (no GP prior, no p(z_1)) must
    be rejected by the same test, so the check can see the dynamics prior.
    """
    _, _, xhat, mom, ld, p0 = tiny
    post = sample_latent_posterior(
        ld, p0, key=jax.random.key(20240611), num_chains=4, num_warmup=400, num_samples=1000
    )
    Z = post.samples["Z"][..., 0]  # (chains, draws, 3)
    assert int(post.stats.num_divergent.sum()) == 0
    sd = np.sqrt(mom["m2"] - mom["mean"] ** 2)
    sd2 = np.sqrt(mom["m4"] - mom["m2"] ** 2)
    tol_mean = []
    for t in range(3):
        ess = float(az.ess(Z[:, :, t]))
        ess2 = float(az.ess(Z[:, :, t] ** 2))
        assert ess > 800 and ess2 > 800
        tol = 4 * sd[t] / np.sqrt(ess)
        tol_mean.append(tol)
        assert abs(Z[:, :, t].mean() - mom["mean"][t]) < tol
        assert abs((Z[:, :, t] ** 2).mean() - mom["m2"][t]) < 4 * sd2[t] / np.sqrt(ess2)
    # negative control (must fail): the prior-free posterior mean is x̂
    assert np.any(np.abs(xhat - mom["mean"]) > np.array(tol_mean))
    assert float(az.rhat(post.to_inference_data())["Z"].max()) < 1.01


# ----------------------------------------------------------------------------------------------
# full model: Z, θ and σ_q sampled, 4 chains; diagnostics, InferenceData, no recompilation
# ----------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def full_run():
    Q, lmap = make_clip(12, 2, 4, seed=0)
    ld, p0 = make_latent_logdensity(
        Q, lmap, cyclic=True, log_prior_theta=log_prior_theta, log_prior_noise=log_prior_noise
    )
    traces = [0]

    def counted(position):
        traces[0] += 1  # runs only when JAX traces the function
        return ld(position)

    start = latent_map_point(counted, p0).position
    n_map = traces[0]
    kw = dict(num_chains=4, num_warmup=300, num_samples=300)
    first = sample_latent_posterior(counted, start, key=jax.random.key(1), **kw)
    n_first = traces[0]
    second = sample_latent_posterior(counted, start, key=jax.random.key(2), **kw)
    return first, second, (n_map, n_first, traces[0]), ld


def test_no_recompilation_for_a_second_batch(full_run):
    first, second, (n_map, n_first, n_second), _ = full_run
    assert n_first > n_map  # the sampler traced the log density ...
    assert n_second == n_first  # ... once: the second batch reused the compiled chains
    assert first.compile_time_s > 0 and second.compile_time_s == 0.0
    assert second.wall_time_s < first.wall_time_s
    assert not np.allclose(first.samples["Z"], second.samples["Z"])  # new key, new draws


def test_chain_diagnostics(full_run):
    post, _, _, ld = full_run
    s = post.stats
    assert s.num_divergent.dtype.kind == "i" and np.all(s.num_divergent >= 0)
    assert s.num_divergent.shape == (4,)
    assert np.all(np.isfinite(s.ebfmi)) and np.all(s.ebfmi > 0.3)
    assert np.all((s.acceptance_rate > 0.5) & (s.acceptance_rate <= 1.0))
    assert np.all(s.step_size > 0) and np.all(s.mean_num_steps >= 1)
    idata = post.to_inference_data()
    np.testing.assert_allclose(az.bfmi(idata), s.ebfmi, rtol=1e-12)
    np.testing.assert_allclose(ebfmi(post.sample_stats["energy"]), s.ebfmi)
    rhat = az.rhat(idata)
    assert max(float(rhat[v].max()) for v in rhat.data_vars) < 1.05
    # lp is the log density of the stored draw
    assert np.all(np.isfinite(post.sample_stats["lp"]))
    f = jax.jit(ld)
    for c, i in [(0, 0), (1, 150), (3, 299)]:
        draw = jax.tree_util.tree_map(lambda a, c=c, i=i: jnp.asarray(a[c, i]), post.samples)
        assert float(f(draw)) == pytest.approx(post.sample_stats["lp"][c, i], abs=1e-9)


def test_inference_data_layout(full_run):
    post, _, _, _ = full_run
    idata = post.to_inference_data()
    assert {"posterior", "sample_stats"} <= set(idata.groups())
    Z = idata.posterior["Z"]
    assert Z.dims == ("chain", "draw", "frame", "latent")
    assert Z.shape == (4, 300, 12, 2)
    assert set(idata.posterior.data_vars) == {"Z", "log_obs_noise", *GPDM_PARAMS}
    for name in ("diverging", "energy", "acceptance_rate", "lp", "n_steps", "step_size"):
        assert idata.sample_stats[name].dims == ("chain", "draw")
    assert idata.sample_stats["diverging"].dtype == bool
    np.testing.assert_allclose(idata.sample_stats["step_size"][:, 0], post.stats.step_size)


def test_inference_data_per_state_theta():
    """Per-state θ gets a "state" dim (a synthetic result: no sampling needed)."""
    rng = np.random.default_rng(0)
    C, S = 2, 5
    samples = {
        "Z": rng.normal(size=(C, S, 6, 1)),
        "theta": {k: rng.normal(size=(C, S, 3)) for k in GPDM_PARAMS},
    }
    names = ("energy", "acceptance_rate", "lp")
    stats = {k: rng.normal(size=(C, S)) for k in names}
    stats |= {"diverging": np.zeros((C, S), bool), "n_steps": np.ones((C, S), np.int64)}
    chain = ChainStats(*(np.ones(C) for _ in ChainStats._fields))
    post = LatentPosterior(samples, stats, chain, np.ones((C, 10)), 0.0, 0.0)
    idata = post.to_inference_data()
    assert idata.posterior["log_lengthscale"].dims == ("chain", "draw", "state")
    assert idata.posterior["Z"].dims == ("chain", "draw", "frame", "latent")
    assert "log_obs_noise" not in idata.posterior  # fixed parameters are not in the posterior
