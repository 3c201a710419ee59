"""The speed benchmark (bayes_gpdm.bench): the numpy baseline against the JAX log posterior
(two independent implementations), -inf where the Cholesky fails, the multi-clip latent density
against the library's one-clip density, and a tiny smoke run of the machinery. No timing
assertions: speed targets live in the benchmark's output, not in tests."""

import argparse
import json
import os
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree

import bayes_gpdm  # noqa: F401  (turns on float64)
from bayes_gpdm import BayesGPDMError
from bayes_gpdm.bench import add_bench_parser, format_table, run_speed_benchmark
from bayes_gpdm.bench.baseline import NumpyGPDMPosterior
from bayes_gpdm.bench.speed import (
    SIZES,
    SizeSettings,
    load_problem,
    log_log_slope,
    pooled_latent_logdensity,
    write_json_atomic,
)
from bayes_gpdm.dynamics import gpdm_kernel, log_marginal_likelihood
from bayes_gpdm.dynamics.model import close_cycles, stack_transitions
from bayes_gpdm.inference import default_priors, gpdm_log_posterior, log_prior
from bayes_gpdm.inference.latent import log_initial, log_observation, make_latent_logdensity
from bayes_gpdm.inference.priors import LogNormalPrior

JITTER = 1e-8


@pytest.fixture(scope="module")
def walk_problem():
    return load_problem(["walk"])


@pytest.fixture(scope="module")
def jax_log_post(walk_problem):
    p = walk_problem
    priors = default_priors(p.X, p.Y)
    data = ((jnp.asarray(p.X), jnp.asarray(p.Y)),)
    f = jax.jit(lambda theta: gpdm_log_posterior(theta, data, priors, {}, JITTER))
    return priors, f


def test_walk_problem_shapes(walk_problem):
    # the walk is cyclic: 39 frames closed with the wrap transition give 39 transitions
    assert walk_problem.cyclic == (True,)
    assert walk_problem.X.shape == (39, 3) and walk_problem.Y.shape == (39, 3)
    np.testing.assert_allclose(walk_problem.X[1:], walk_problem.Y[:-1])
    np.testing.assert_allclose(walk_problem.Y[-1], walk_problem.X[0])


def test_baseline_equals_jax_log_posterior(walk_problem, jax_log_post):
    priors, f = jax_log_post
    base = NumpyGPDMPosterior(walk_problem.X, walk_problem.Y, priors)
    centre = np.array([priors[n].mean for n in base.names])
    rng = np.random.default_rng(3)
    for _ in range(6):
        x = centre + rng.normal(0.0, 1.0, size=4)
        expected = float(f({n: jnp.asarray(v) for n, v in zip(base.names, x, strict=True)}))
        assert np.isfinite(expected)
        assert base(x) == pytest.approx(expected, rel=1e-9)


def test_baseline_respects_coordinate_order(walk_problem, jax_log_post):
    priors, f = jax_log_post
    names = ("log_noise_variance", "log_rbf_variance", "log_linear_variance", "log_lengthscale")
    base = NumpyGPDMPosterior(walk_problem.X, walk_problem.Y, priors, names=names)
    theta = {"log_noise_variance": -4.0, "log_rbf_variance": -1.0}
    theta |= {"log_linear_variance": -2.0, "log_lengthscale": -0.5}
    x = np.array([theta[n] for n in names])
    expected = float(f({k: jnp.asarray(v) for k, v in theta.items()}))
    assert base(x) == pytest.approx(expected, rel=1e-9)


def test_baseline_minus_inf_where_cholesky_fails(walk_problem, jax_log_post):
    priors, f = jax_log_post
    base = NumpyGPDMPosterior(walk_problem.X, walk_problem.Y, priors)
    # huge RBF and linear variances next to a negligible noise: K is numerically singular
    bad = {"log_rbf_variance": 40.0, "log_lengthscale": 10.0}
    bad |= {"log_linear_variance": 40.0, "log_noise_variance": -40.0}
    x = np.array([bad[n] for n in base.names])
    assert float(f({k: jnp.asarray(v) for k, v in bad.items()})) == -np.inf  # really fails
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no RuntimeWarning either
        assert base(x) == -np.inf
        huge = np.array([800.0 if n == "log_rbf_variance" else 0.0 for n in base.names])
        assert base(huge) == -np.inf  # exp overflows: K is not finite
        assert base(np.array([np.nan, 0.0, 0.0, 0.0])) == -np.inf
        assert base(np.zeros(3)) == -np.inf  # wrong length


def test_baseline_bad_input():
    priors = default_priors(np.ones((4, 2)), np.ones((4, 2)))
    with pytest.raises(BayesGPDMError, match="expected X"):
        NumpyGPDMPosterior(np.ones((4, 2)), np.ones((3, 2)), priors)
    with pytest.raises(BayesGPDMError, match="permutation"):
        NumpyGPDMPosterior(np.ones((4, 2)), np.ones((4, 2)), priors, names=("log_lengthscale",))


def _random_position(p0, seed, scale=0.05):
    flat, unravel = ravel_pytree(p0)
    rng = np.random.default_rng(seed)
    return unravel(flat + scale * jnp.asarray(rng.standard_normal(flat.shape)))


def test_pooled_latent_density_equals_library_on_one_clip(walk_problem):
    p = walk_problem
    ld, p0 = pooled_latent_logdensity(p.poses, p.lmap, p.cyclic)
    # the library's one-clip density with the same priors
    X0 = np.asarray(p0["Z"])
    priors = default_priors(X0, np.roll(X0, -1, axis=0))
    noise_prior = LogNormalPrior(float(p0["log_obs_noise"]), 2.0)
    ref, _ = make_latent_logdensity(
        p.poses[0],
        p.lmap,
        cyclic=True,
        log_prior_theta=lambda th: log_prior(th, priors),
        log_prior_noise=noise_prior.log_prob,
        theta0={k: v for k, v in p0["theta"].items()},
    )
    value_and_grad, ref = jax.jit(jax.value_and_grad(ld)), jax.jit(ref)  # compile once each
    for seed in range(3):
        pos = _random_position(p0, seed)
        expected = float(ref(pos))
        assert float(value_and_grad(pos)[0]) == pytest.approx(expected, rel=1e-10)
    value, grad = value_and_grad({**p0, "log_obs_noise": jnp.asarray(jnp.nan)})
    assert float(value) == -np.inf
    assert np.all(np.isfinite(ravel_pytree(grad)[0]))


def test_pooled_latent_density_two_clips_no_cross_transitions():
    rng = np.random.default_rng(0)
    poses = [rng.standard_normal((6, 5)), rng.standard_normal((4, 5))]
    from bayes_gpdm.latent.pca import fit_pca

    lmap = fit_pca(poses, 2)
    cyclic = (True, False)
    ld, p0 = pooled_latent_logdensity(poses, lmap, cyclic)
    pos = _random_position(p0, 1, scale=0.1)
    X = np.asarray(pos["Z"])
    # reference: the transitions built by the dynamics module from the split trajectory
    Xs, Ys = stack_transitions(close_cycles([X[:6], X[6:]], list(cyclic)))
    assert Xs.shape[0] == 6 + 3  # 6 in the closed cyclic clip, 3 in the open one
    Q = np.concatenate(poses)
    Z0 = np.asarray(p0["Z"])
    Xs0, Ys0 = stack_transitions(close_cycles([Z0[:6], Z0[6:]], list(cyclic)))
    priors = default_priors(Xs0, Ys0)
    expected = (
        log_observation(pos["Z"], pos["log_obs_noise"], Q, lmap)
        + log_initial(pos["Z"][:6], 1.0)
        + log_initial(pos["Z"][6:], 1.0)
        + log_marginal_likelihood(gpdm_kernel(pos["theta"]), Xs, Ys, jitter=JITTER)
        + log_prior(pos["theta"], priors)
        + LogNormalPrior(float(p0["log_obs_noise"]), 2.0).log_prob(pos["log_obs_noise"])
    )
    assert float(jax.jit(ld)(pos)) == pytest.approx(float(expected), rel=1e-10)


def test_log_log_slope_recovers_power_law():
    n = np.array([39.0, 229.0, 1806.0])
    assert log_log_slope(n, 2e-9 * n**3) == pytest.approx(3.0)
    assert log_log_slope(n, 5e-6 * n**1.5) == pytest.approx(1.5)
    assert log_log_slope([10.0], [1.0]) is None
    assert log_log_slope([10.0, 20.0], [1.0, None]) is None


def test_parser_and_atomic_json(tmp_path):
    parser = argparse.ArgumentParser(prog="bayes-gpdm")
    add_bench_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["bench", "speed", "--quick", "--json", "--out", "r.json"])
    assert args.quick and args.json and args.out == "r.json" and args.seed == 0
    assert callable(args.func)
    assert parser.parse_args(["bench", "speed", "--seed", "7"]).seed == 7
    path = tmp_path / "r.json"
    write_json_atomic({"a": 1.5, "b": [1, None]}, path)
    assert json.loads(path.read_text()) == {"a": 1.5, "b": [1, None]}
    assert os.listdir(tmp_path) == ["r.json"]  # no temporary file left behind


@pytest.fixture(scope="module")
def smoke():
    settings = {
        "walk": SizeSettings(
            hyper_steps=30, map_max_iter=30, eval_min_time_s=0.0, rule_max_steps=60
        ),
    }
    return run_speed_benchmark(
        quick=True,
        seed=0,
        progress=False,
        _sizes=("walk",),
        _settings=settings,
        _simulation=(4, 20),
    )


def test_smoke_run_keys_and_values(smoke):
    json.dumps(smoke, allow_nan=False)  # strict JSON
    assert set(smoke) == {"machine", "settings", "sizes", "scaling", "simulation", "target"}
    assert smoke["machine"]["cpu_count"] >= 1 and smoke["machine"]["jax_backend"]
    walk = smoke["sizes"]["walk"]
    assert walk["num_transitions"] == 39 and walk["num_frames"] == 39
    hyper = walk["hyperparameters"]
    for key in ("jax_emcee", "numpy_emcee"):
        row = hyper[key]
        for field in ("ess_per_s", "min_bulk_ess", "max_rhat", "wall_s", "compile_s", "cpu_s"):
            assert np.isfinite(row[field]), (key, field)
        assert row["ess_per_s"] > 0 and row["min_bulk_ess"] > 0 and row["wall_s"] > 0
        assert row["steps"] == 30 and row["walkers"] == 16 and row["ensembles"] == 4
        assert isinstance(row["ess_reliable"], bool)
    # plain emcee on the jitted vmap: its own walkers, the same steps
    vmap = hyper["vmap_emcee"]
    assert vmap["steps"] == 30 and vmap["walkers"] == 32 and vmap["min_bulk_ess"] > 0
    assert hyper["ratio_to_vmap"] > 0
    # the run to the stopping rule (capped here): its length is the rule's, not hyper_steps
    rule = hyper["jax_emcee_rule"]
    assert rule["steps"] in (50, 60)  # a check (every 50 steps) stopped it, or max_steps
    assert isinstance(rule["converged"], bool) and isinstance(rule["warnings"], list)
    times = hyper["time_to_ess_target_s"]
    assert set(times) == {"jax_emcee_rule", "jax_emcee", "numpy_emcee", "vmap_emcee"}
    assert times["jax_emcee_rule"] == rule["wall_s"]
    assert hyper["ratio_to_baseline"] > 0
    # same starts, same random states, same density: both samplers draw the same chains
    assert hyper["max_mean_difference_in_sd"] < 1e-6
    assert hyper["jax_emcee"]["min_bulk_ess"] == pytest.approx(
        hyper["numpy_emcee"]["min_bulk_ess"], rel=1e-6
    )
    per_eval = walk["per_eval_s"]
    for key in ("jax_per_walker", "numpy_per_walker", "latent_value_and_grad"):
        assert per_eval[key] > 0
    assert walk["latent"]["dim"] == 39 * 3 + 4 + 1
    assert walk["latent"]["nuts"]["run"] is False
    assert smoke["target"]["walk_ratio_at_least"] == 20
    assert isinstance(smoke["target"]["met"], bool)
    assert smoke["scaling"]["slope_all_sizes"]["jax_per_walker"] is None  # one size only
    sim = smoke["simulation"]
    assert sim["clip"] == "walk" and sim["num_draws"] == 4 and sim["num_steps"] == 20
    assert set(sim["models"]) == {"unswitched", "switched"}
    for row in sim["models"].values():
        assert row["num_transitions"] == 39
        for method in ("pathwise", "exact"):
            r = row[method]
            assert r["run_s"] > 0 and r["compile_s"] >= 0
            assert r["draws_per_s"] == pytest.approx(4 / r["run_s"])
            assert r["finite_fraction"] == 1.0  # 20 steps from the clip at the ML θ
        assert row["speedup"] == pytest.approx(row["exact"]["run_s"] / row["pathwise"]["run_s"])


def test_format_table_has_every_size(smoke):
    result = dict(smoke)
    result["sizes"] = {name: smoke["sizes"]["walk"] for name in SIZES}
    table = format_table(result)
    lines = table.splitlines()
    for name in SIZES:
        assert sum(line.startswith(name + " ") for line in lines) >= 3, name  # three tables
    assert "ratio" in table and "not run" in table
    assert "time to ESS 400" in table and "emcee+vmap" in table
    assert "consistent simulation, walk" in table and "pathwise is" in table
