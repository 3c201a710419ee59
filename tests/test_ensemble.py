"""The emcee hyperparameter sampler: a known Gaussian (with negative controls), a tiny GP problem,
HDF5 resuming, compile-once, -inf instead of NaN, arviz output and the diagnostics."""

import os
import warnings

import arviz as az
import emcee
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import bayes_gpdm  # noqa: F401  (turns on float64)
from bayes_gpdm import BayesGPDMError
from bayes_gpdm.dynamics import DEFAULT_JITTER, GPDM_PARAMS, gpdm_kernel, log_marginal_likelihood
from bayes_gpdm.dynamics.theta import stack_states
from bayes_gpdm.inference import (
    ConvergenceWarning,
    ResumeWarning,
    default_priors,
    diagnostic_warnings,
    gpdm_log_posterior,
    load_netcdf,
    log_prior,
    sample_gpdm,
    sample_hyperparameters,
    sample_switched,
    save_netcdf,
    summarize,
)
from bayes_gpdm.inference import ensemble as ens
from bayes_gpdm.inference.diagnostics import TAU_FACTOR, walker_major

# --------------------------------------------------------------------------- a known Gaussian

COV = np.array([[1.0, 0.6], [0.6, 2.0]])
PREC = jnp.asarray(np.linalg.inv(COV))


def gaussian(theta, prec):
    """``log N(x | 0, prec⁻¹)`` up to a constant."""
    x = theta["x"]
    return -0.5 * x @ prec @ x


def gaussian_missing_half(theta, prec):
    """A wrong target: the ½ forgotten, so every variance is halved."""
    x = theta["x"]
    return -x @ prec @ x


def _moments_agree(result, mean, cov, k=4.0):
    """Per coordinate ``|m̂ - μ| ≤ k σ/√ESS`` and ``|v̂ - σ²| ≤ k √2 σ²/√ESS`` (Gaussian errors).

    ESS is emcee's ``walkers · kept steps / τ`` (lower, i.e. stricter, than the bulk ESS of the
    interleaved walkers). With two coordinates and two moments at k = 4, a correct sampler fails
    with probability about 2.5e-4.
    """
    draws = result.chains.reshape(-1, result.chains.shape[-1])
    ess = result.ess_tau
    sd = np.sqrt(np.diag(cov))
    mean_ok = np.abs(draws.mean(axis=0) - mean) <= k * sd / np.sqrt(ess)
    var_ok = np.abs(draws.var(axis=0, ddof=1) - sd**2) <= k * np.sqrt(2.0) * sd**2 / np.sqrt(ess)
    return bool(np.all(mean_ok) and np.all(var_ok))


def _run_gaussian(logdensity, seed, **kwargs):
    kwargs = {"num_ensembles": 4, "walkers_factor": 8, "max_steps": 4000, "warn": False} | kwargs
    return sample_hyperparameters(
        logdensity, theta_map={"x": jnp.zeros(2)}, args=(PREC,), seed=seed, **kwargs
    )


@pytest.fixture(scope="module")
def gaussian_run():
    return _run_gaussian(gaussian, seed=101)


def test_gaussian_moments_within_the_ess_band(gaussian_run):
    res = gaussian_run
    assert res.converged and res.num_steps < 4000
    assert res.chains.shape[0] == 4 and res.chains.shape[2] == 2
    assert np.all(res.ess_tau > 1000), res.ess_tau  # gate: enough effective draws to judge
    assert _moments_agree(res, np.zeros(2), COV)
    draws = res.chains.reshape(-1, 2)  # the correlation too, at the same tolerance
    rho = np.corrcoef(draws.T)[0, 1]
    assert abs(rho - 0.6 / np.sqrt(2.0)) < 4.0 * (1 - 0.18) / np.sqrt(res.ess_tau.min())


def test_negative_control_misstated_variance_fails(gaussian_run):
    """The same chains checked against a variance 30 % too large must fail."""
    assert not _moments_agree(gaussian_run, np.zeros(2), 1.3 * COV)


def test_negative_control_wrong_target_fails():
    """A sampler of the wrong target (the ½ forgotten) must fail the same check."""
    wrong = _run_gaussian(gaussian_missing_half, seed=102, num_ensembles=2)
    assert np.all(wrong.ess_tau > 500)
    assert not _moments_agree(wrong, np.zeros(2), COV)
    assert _moments_agree(wrong, np.zeros(2), COV / 2)  # it is right about its own target


def test_run_stops_at_max_steps_with_a_warning_when_the_rule_fails():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = _run_gaussian(
            gaussian, seed=103, num_ensembles=2, max_steps=100, tau_factor=50.0, warn=True
        )
    assert not res.converged and res.num_steps == 100
    messages = [str(w.message) for w in caught if issubclass(w.category, ConvergenceWarning)]
    assert any("50 autocorrelation times" in m for m in messages), messages  # its tau_factor
    assert any("ESS" in m for m in messages), messages  # 100 steps: too few draws as well


def test_progress_bar(capsys):
    _run_gaussian(gaussian, seed=104, num_ensembles=1, max_steps=20, check_every=10, progress=True)
    assert "20/20" in capsys.readouterr().err


def test_nan_regions_become_minus_inf_and_are_never_visited():
    """log x₀ is NaN for x₀ < 0: emcee must see -inf there (it raises on NaN)."""

    def half_plane(theta):
        x = theta["x"]
        return -0.5 * jnp.sum((x - 1.0) ** 2) + 0.0 * jnp.log(x[0])

    res = sample_hyperparameters(
        half_plane, theta_map={"x": jnp.array([1.0, 1.0])}, seed=5, max_steps=300, warn=False
    )
    assert np.all(res.chains[..., 0] > 0)
    assert np.all(np.isfinite(res.log_prob))


# --------------------------------------------------------------------------- a tiny GP problem

TRUE_THETA = {
    "log_rbf_variance": np.log(1.0),
    "log_lengthscale": np.log(1.0),
    "log_linear_variance": np.log(0.25),
    "log_noise_variance": np.log(0.01),
}


def _gp_data(seed, n=30, dim=2):
    """``X`` iid ``N(0, I)``, ``Y`` drawn from the GPDM GP with :data:`TRUE_THETA`."""
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, dim))
    theta = {k: jnp.asarray(v) for k, v in TRUE_THETA.items()}
    K = np.asarray(gpdm_kernel(theta).gram(jnp.asarray(X))) + 1e-8 * np.eye(n)
    return X, np.linalg.cholesky(K) @ rng.normal(size=(n, dim))


@pytest.fixture(scope="module")
def gp_data():
    return _gp_data(7)


@pytest.fixture(scope="module")
def gp_run(gp_data):
    return sample_gpdm([gp_data], seed=2, num_ensembles=4, max_steps=6000, warn=False)


def test_gp_run_stops_by_the_rule(gp_run):
    res = gp_run
    assert res.names == tuple(sorted(GPDM_PARAMS))
    assert res.converged and res.num_steps < 6000
    assert res.num_steps >= TAU_FACTOR * res.tau.max()
    assert res.burn == int(2 * res.tau.max()) and res.thin == max(1, int(res.tau.min() / 2))
    assert res.chains.shape == (4, res.chains.shape[1], 4)
    assert res.chains.shape[1] % res.num_walkers == 0
    assert res.num_walkers == ens.WALKERS_FACTOR * 4
    assert res.compile_time > 0 and res.wall_time > 0
    assert np.all(np.isfinite(res.log_prob))
    draws = res.theta_draws()  # back to the theta dict, ravel_pytree (sorted) order
    for j, name in enumerate(res.names):
        np.testing.assert_array_equal(np.asarray(draws[name]), res.chains[..., j])


def test_gp_rhat_over_four_ensembles(gp_run):
    summary = summarize(gp_run)
    assert set(summary.table) == set(GPDM_PARAMS)
    for name, row in summary.table.items():
        assert row["r_hat"] < 1.01, (name, row)
        assert row["ess_bulk"] > 400 and row["ess_tau"] > 400
        assert row["mcse_mean"] < 0.1 * row["sd"]
    # the only check a healthy 4-D run fails is the upper end of emcee's usual acceptance band
    assert all("acceptance" in w for w in summary.warnings)


def test_gp_posterior_is_near_the_truth(gp_run):
    """Loose sanity check: the well-identified hyperparameters lie within 4 posterior sd."""
    table = summarize(gp_run).table
    for name in ("log_lengthscale", "log_noise_variance"):
        row = table[name]
        assert abs(row["mean"] - TRUE_THETA[name]) < 4 * row["sd"], (name, row)


def test_inference_data_round_trips_through_netcdf(gp_run, tmp_path):
    idata = gp_run.to_inference_data()
    assert {"posterior", "sample_stats"} <= set(idata.groups())
    assert idata.posterior.sizes["chain"] == 4
    assert idata.posterior.sizes["draw"] == gp_run.chains.shape[1]
    assert {"lp", "acceptance"} <= set(idata.sample_stats.data_vars)
    path = tmp_path / "posterior.nc"
    save_netcdf(idata, path)
    save_netcdf(idata, path)  # replacing an existing file works too
    assert os.listdir(tmp_path) == ["posterior.nc"]  # no temporary file left behind
    back = load_netcdf(path)
    for name in gp_run.names:
        np.testing.assert_array_equal(back.posterior[name].values, idata.posterior[name].values)
    np.testing.assert_array_equal(back.sample_stats["lp"].values, gp_run.log_prob)
    assert back.sample_stats.attrs["num_steps"] == gp_run.num_steps
    assert summarize(back).table == summarize(idata).table


def _trajectory_idata(seed):
    """θ draws and smooth predictive trajectories shaped like a report's InferenceData."""
    rng = np.random.default_rng(seed)
    steps = np.cumsum(0.01 * rng.standard_normal((1, 16, 200, 6)), axis=2)  # random walks
    idata = az.from_dict(
        posterior={"log_lengthscale": rng.standard_normal((4, 300))},
        sample_stats={"lp": rng.standard_normal((4, 300))},
        posterior_predictive={"foot_height": steps, "diverged": np.zeros((1, 16), bool)},
    )
    idata.sample_stats.attrs.update(num_walkers=8, tau_ensembles=np.arange(4.0))
    idata.attrs["run"] = "test"
    return idata


def test_netcdf_is_compressed_and_trajectories_float32(tmp_path):
    import h5py

    idata = _trajectory_idata(0)
    path = tmp_path / "small.nc"
    save_netcdf(idata, path, float32_groups=("posterior_predictive",))
    back = load_netcdf(path)
    # θ draws keep float64 bit for bit; trajectories are their float32 rounding
    assert back.posterior["log_lengthscale"].dtype == np.float64
    np.testing.assert_array_equal(
        back.posterior["log_lengthscale"].values, idata.posterior["log_lengthscale"].values
    )
    fh = back.posterior_predictive["foot_height"]
    assert fh.dtype == np.float32
    np.testing.assert_array_equal(
        fh.values, idata.posterior_predictive["foot_height"].values.astype(np.float32)
    )
    assert back.posterior_predictive["diverged"].dtype == bool
    assert back.attrs["run"] == "test" and back.sample_stats.attrs["num_walkers"] == 8
    np.testing.assert_array_equal(back.sample_stats.attrs["tau_ensembles"], np.arange(4.0))
    with h5py.File(path) as f:  # every array through HDF5's shuffle and deflate filters
        for g in ("posterior", "sample_stats", "posterior_predictive"):
            for name in ("log_lengthscale", "lp", "foot_height"):
                if name in f[g]:
                    assert f[g][name].compression == "gzip" and f[g][name].shuffle, (g, name)
    # ArviZ's own writer (float64, zlib without shuffle: what a report wrote before) is the
    # reference the size is measured against
    plain = tmp_path / "plain.nc"
    idata.to_netcdf(str(plain), engine="h5netcdf")
    assert path.stat().st_size < plain.stat().st_size

    def stored(f, group, name):
        with h5py.File(f) as h:
            return h[group][name].id.get_storage_size()

    ratio = stored(path, "posterior_predictive", "foot_height") / stored(
        plain, "posterior_predictive", "foot_height"
    )
    assert ratio < 0.5, ratio
    assert stored(path, "posterior", "log_lengthscale") < stored(
        plain, "posterior", "log_lengthscale"
    )
    # without float32_groups every group keeps float64
    save_netcdf(idata, tmp_path / "f64.nc")
    assert load_netcdf(tmp_path / "f64.nc").posterior_predictive["foot_height"].dtype == np.float64
    with pytest.raises(ValueError, match="posterior_predictiv"):
        save_netcdf(idata, tmp_path / "x.nc", float32_groups=("posterior_predictiv",))
    assert not (tmp_path / "x.nc").exists()


def test_a_diverged_value_past_float32_is_stored_as_inf_without_a_warning(tmp_path):
    import warnings

    idata = _trajectory_idata(0)
    fh = idata.posterior_predictive["foot_height"].values  # a view: edits the dataset
    fh.flat[0], fh.flat[1], fh.flat[2] = 1e140, -7.4e300, 3.0e38  # the last one still fits
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        save_netcdf(idata, tmp_path / "d.nc", float32_groups=("posterior_predictive",))
    back = load_netcdf(tmp_path / "d.nc").posterior_predictive["foot_height"].values
    assert back.flat[0] == np.inf and back.flat[1] == -np.inf
    assert back.flat[2] == np.float32(3.0e38) and np.isfinite(back.flat[3:]).all()


def _log_lik(theta, X, Y):
    return log_marginal_likelihood(gpdm_kernel(theta), X, Y)


_log_post = gpdm_log_posterior


def test_gp_log_posterior_is_likelihood_plus_prior(gp_data):
    X, Y = gp_data
    priors = default_priors(X, Y)
    theta = {k: jnp.asarray(v + 0.1) for k, v in TRUE_THETA.items()}
    expected = _log_lik(theta, X, Y) + log_prior(theta, priors)
    got = _log_post(theta, [(X, Y)], priors, {}, 1e-8)
    np.testing.assert_allclose(float(got), float(expected), rtol=1e-12)
    # fixed hyperparameters enter the kernel but not the prior
    free = {"log_noise_variance": theta["log_noise_variance"]}
    fixed = {k: v for k, v in theta.items() if k not in free}
    got = _log_post(free, [(X, Y)], priors, fixed, 1e-8)
    expected = _log_lik(theta, X, Y) + log_prior(free, priors)
    np.testing.assert_allclose(float(got), float(expected), rtol=1e-12)


def test_shared_switched_posterior_sums_state_likelihoods_with_one_prior(gp_data):
    X, Y = gp_data
    priors = default_priors(X, Y)
    theta = {k: jnp.asarray(v) for k, v in TRUE_THETA.items()}
    states = [(X[:15], Y[:15]), (X[15:], Y[15:])]
    got = _log_post(theta, states, priors, {}, 1e-8)
    lls = sum(_log_lik(theta, Xs, Ys) for Xs, Ys in states)
    np.testing.assert_allclose(float(got), float(lls + log_prior(theta, priors)), rtol=1e-12)


def test_every_hyperparameter_must_be_free_or_fixed(gp_data):
    theta_map = {"log_noise_variance": -4.0}
    with pytest.raises(BayesGPDMError, match="free"):
        sample_gpdm([gp_data], seed=0, theta_map=theta_map)
    fixed = {k: v for k, v in TRUE_THETA.items() if k != "log_noise_variance"}
    with pytest.raises(BayesGPDMError, match="prior"):
        sample_gpdm([gp_data], seed=0, theta_map=theta_map, fixed=fixed, priors={})


def test_non_finite_log_posterior_is_minus_inf_never_nan(gp_data):
    X, Y = gp_data
    priors = default_priors(X, Y)
    theta = {k: jnp.asarray(v) for k, v in TRUE_THETA.items()}
    _, treedef = jax.tree_util.tree_flatten(theta)
    batched = ens.batched_log_density(gpdm_log_posterior, treedef, ((),) * 4)
    args = (((jnp.asarray(X), jnp.asarray(Y)),), priors, {}, jnp.asarray(1e-8))
    good = np.array([TRUE_THETA[k] for k in sorted(TRUE_THETA)])
    rows = np.stack([good, good, good, good])
    rows[1, 3] = 800.0  # outside LOG_BOUND (e^800 would overflow): -inf
    rows[2, 0] = np.nan  # a NaN hyperparameter
    rows[3, 2] = -140.0  # noise ~0 (e^-140, inside LOG_BOUND) and ...
    rows[3, 3] = -140.0  # ... no RBF term: K = a X Xᵀ + jitter I has rank 2 + 1e-8 (fine)
    out = ens.evaluate_walkers(batched, rows, args)
    assert out.dtype == np.float64 and not np.any(np.isnan(out))
    assert np.isfinite(out[0]) and out[1] == -np.inf and out[2] == -np.inf
    assert np.isfinite(out[3])
    # the Cholesky failure itself: an indefinite K (negative noise cannot be written in log
    # space, so build one directly) gives -inf from the likelihood
    bad = jax.jit(log_marginal_likelihood)(gpdm_kernel(theta), jnp.asarray(X) * np.nan, Y)
    assert float(bad) == -np.inf


def test_a_second_ensemble_and_a_second_run_do_not_recompile(gp_data):
    traces = []

    def counted(theta, *args):
        traces.append(1)  # runs once per trace, not per call
        return gpdm_log_posterior(theta, *args)

    X, Y = gp_data
    priors = default_priors(X, Y)
    theta_map = {k: jnp.asarray(v) for k, v in TRUE_THETA.items()}
    run = dict(theta_map=theta_map, num_ensembles=3, max_steps=50, warn=False)
    first = sample_hyperparameters(counted, args=(((X, Y),), priors, {}, 1e-8), seed=1, **run)
    assert len(traces) == 2  # one trace per batch shape (all walkers, half), all 3 ensembles
    Y2 = Y + 0.01  # new data of the same shapes
    second = sample_hyperparameters(counted, args=(((X, Y2),), priors, {}, 1e-8), seed=2, **run)
    assert len(traces) == 2
    assert second.compile_time < first.compile_time
    assert not np.allclose(first.chains[0, :16], second.chains[0, :16])


# --------------------------------------------------------------------------- HDF5 resuming


def _raw_chain(path, prefix=""):
    return emcee.backends.HDFBackend(
        str(path), name=f"{prefix}ensembles", read_only=True
    ).get_chain()


def test_interrupted_run_resumes_from_the_backend_and_loses_nothing(gp_data, tmp_path, monkeypatch):
    X, Y = gp_data
    path = tmp_path / "chains.h5"
    run = dict(seed=9, num_ensembles=2, max_steps=200, check_every=100, warn=False)
    theta_map = {k: float(v) for k, v in TRUE_THETA.items()}

    # "interrupt": the log density raises KeyboardInterrupt part-way through the 2nd chunk
    # (calls: two warm-up shapes, the start, emcee's first evaluation, then two per step)
    calls = {"n": 0}
    evaluate = ens.evaluate_walkers

    def interrupting(*a):
        calls["n"] += 1
        if calls["n"] > 4 + 2 * 150:
            raise KeyboardInterrupt
        return evaluate(*a)

    monkeypatch.setattr(ens, "evaluate_walkers", interrupting)
    with pytest.raises(KeyboardInterrupt):
        sample_gpdm([(X, Y)], theta_map=theta_map, backend_path=path, **run)
    monkeypatch.setattr(ens, "evaluate_walkers", evaluate)
    before = _raw_chain(path)
    assert before.shape[0] == 150  # mid-chunk, every ensemble at the same step

    resumed = sample_gpdm([(X, Y)], theta_map=theta_map, backend_path=path, **run)
    after = _raw_chain(path)
    assert resumed.num_steps == 200 and after.shape[0] == 200
    np.testing.assert_array_equal(after[:150], before)  # stored samples are unchanged

    # the resumed run is the very chain an uninterrupted run gives
    reference = sample_gpdm([(X, Y)], theta_map=theta_map, **run)
    np.testing.assert_array_equal(resumed.chains, reference.chains)
    np.testing.assert_array_equal(resumed.log_prob, reference.log_prob)

    # calling again on a finished run adds nothing and restarts nothing
    again = sample_gpdm([(X, Y)], theta_map=theta_map, backend_path=path, **run)
    assert again.num_steps == 200 and _raw_chain(path).shape[0] == 200
    np.testing.assert_array_equal(again.chains, resumed.chains)


def _damage_group_header(path, group):
    """Overwrite the start of ``group``'s object header: what a process killed while HDF5
    rewrites it leaves (opening the group then fails with "bad object header version number").
    """
    import h5py

    with h5py.File(path, "r") as f:
        addr = h5py.h5o.get_info(f[group].id).addr
    with open(path, "r+b") as fh:
        fh.seek(addr)
        fh.write(b"\xff" * 8)


def _truncate(path, group):
    size = os.path.getsize(path)
    with open(path, "r+b") as fh:
        fh.truncate(size // 2)


@pytest.mark.parametrize("damage", [_damage_group_header, _truncate])
def test_a_chain_file_left_unreadable_by_a_kill_is_set_aside_and_the_run_starts_again(
    gp_data, tmp_path, damage
):
    X, Y = gp_data
    path = tmp_path / "chains.h5"
    run = dict(seed=9, num_ensembles=2, max_steps=100, check_every=50, warn=False)
    theta_map = {k: float(v) for k, v in TRUE_THETA.items()}
    sample_gpdm([(X, Y)], theta_map=theta_map, backend_path=path, **run)
    damage(path, "ensembles")
    assert ens.hdf5_problem(path) is not None
    with pytest.warns(ResumeWarning, match=r"chains\.h5: the stored chains cannot be read"):
        again = sample_gpdm([(X, Y)], theta_map=theta_map, backend_path=path, **run)
    assert (tmp_path / "chains.h5.unreadable").exists()  # kept for a look, out of the way
    assert ens.hdf5_problem(path) is None and _raw_chain(path).shape[0] == 100
    reference = sample_gpdm([(X, Y)], theta_map=theta_map, **run)  # the same seeded chain
    np.testing.assert_array_equal(again.chains, reference.chains)
    # a readable file is resumed, not set aside
    with warnings.catch_warnings():
        warnings.simplefilter("error", ResumeWarning)
        sample_gpdm([(X, Y)], theta_map=theta_map, backend_path=path, **run)


def test_independent_states_are_one_run_with_a_state_axis(gp_data, tmp_path):
    X, Y = gp_data
    path = tmp_path / "states.h5"
    states = [(X[:15], Y[:15]), (X[15:], Y[15:])]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        res = sample_switched(
            states,
            seed=4,
            share_hyperparameters=False,
            num_ensembles=1,
            max_steps=60,
            check_every=30,
            backend_path=path,
            warn=False,
        )
    draws = res.theta_draws()
    assert res.num_steps == 60 and all(v.shape[2:] == (2,) for v in draws.values())
    assert not np.allclose(draws["log_lengthscale"][..., 0], draws["log_lengthscale"][..., 1])
    assert emcee.backends.HDFBackend(str(path), name="ensembles", read_only=True).iteration == 60
    # the joint density is the sum of the states' own posteriors (it factorises)
    priors = [default_priors(Xs, Ys) for Xs, Ys in states]
    one = {k: v[0, 0] for k, v in draws.items()}
    joint = gpdm_log_posterior(one, states, stack_states(priors), {}, DEFAULT_JITTER)
    separate = sum(
        gpdm_log_posterior({k: v[s] for k, v in one.items()}, [pair], p, {}, DEFAULT_JITTER)
        for s, (pair, p) in enumerate(zip(states, priors, strict=True))
    )
    np.testing.assert_allclose(float(joint), float(separate), rtol=1e-12)
    idata = res.to_inference_data(state_names=["left", "right"])
    assert idata.posterior["log_lengthscale"].dims == ("chain", "draw", "state")
    assert list(idata.posterior["state"].values) == ["left", "right"]
    assert {"posterior", "sample_stats"} <= set(idata.groups())  # kept in the per-state mode


def test_per_state_inputs_in_any_form_give_the_same_run_and_bad_state_axes_raise(gp_data):
    X, Y = gp_data
    states = [(X[:15], Y[:15]), (X[15:], Y[15:])]
    priors = [default_priors(Xs, Ys) for Xs, Ys in states]
    run = dict(seed=5, share_hyperparameters=False, num_ensembles=1, max_steps=20, check_every=10,
               warn=False)  # fmt: skip
    as_list = sample_switched(states, priors=priors, **run)
    stacked = sample_switched(states, priors=stack_states(priors), **run)  # one pytree
    np.testing.assert_array_equal(as_list.chains, stacked.chains)
    with pytest.raises(BayesGPDMError, match=r"per-state leaves must be \(2,\)"):
        sample_switched(states, priors=stack_states(priors * 2), **run)
    # a θ with one value too many per state is an error, not a silently unused value
    theta = {k: jnp.zeros(3) for k in GPDM_PARAMS}
    with pytest.raises(BayesGPDMError, match=r"expected \(\) \(shared\) or \(2,\)"):
        gpdm_log_posterior(theta, states, {}, {}, DEFAULT_JITTER)


# --------------------------------------------------------------------------- diagnostics


def test_diagnostic_warnings_pass_a_healthy_run_and_name_each_failure():
    healthy = {
        "r_hat": {"a": 1.001},
        "ess_bulk": {"a": 2000.0},
        "ess_tau": {"a": 1500.0},
        "tau": {"a": 20.0},
        "chain_length": 5000,
        "acceptance": [0.3, 0.35],
        "ebfmi": [0.9],
        "divergences": 0,
    }
    assert diagnostic_warnings(healthy) == []
    assert diagnostic_warnings({}) == []
    failures = {
        "r_hat": ({"a": 1.05}, "R-hat"),
        "ess_bulk": ({"a": 120.0}, "bulk ESS"),
        "ess_tau": ({"a": 120.0}, "ESS from τ"),
        "chain_length": (150, "autocorrelation times"),  # 150 < 10 τ
        "acceptance": ([0.3, 0.05], "acceptance"),
        "ebfmi": ([0.1], "E-BFMI"),
        "divergences": (3, "divergent"),
    }
    for key, (value, text) in failures.items():
        messages = diagnostic_warnings(healthy | {key: value})
        assert len(messages) == 1 and text in messages[0], (key, messages)
    assert "chain 1" in diagnostic_warnings(healthy | {"acceptance": [0.3, 0.05]})[0]
    assert diagnostic_warnings(healthy | {"r_hat": {"a": np.nan}})  # NaN fails, not passes


def test_summarize_flags_disagreeing_chains_and_nuts_statistics():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(4, 500)) + np.array([0.0, 0.0, 0.0, 1.0])[:, None]  # chain 3 is off
    idata = az.from_dict(
        posterior={"x": x},
        sample_stats={
            "diverging": np.zeros((4, 500), dtype=bool) | (rng.random((4, 500)) < 0.01),
            "energy": np.cumsum(rng.normal(size=(4, 500)), axis=1),  # random walk: low E-BFMI
        },
    )
    summary = summarize(idata)
    assert summary.table["x"]["r_hat"] > 1.01
    text = " | ".join(summary.warnings)
    assert "R-hat" in text and "divergent" in text and "E-BFMI" in text
    good = az.from_dict(posterior={"x": rng.normal(size=(4, 500))})
    assert summarize(good).warnings == []


def _ar1_ensembles(phi, chains, steps, walkers, rng):
    """Independent stationary AR(1) walkers, stored as ensembles are: ``draw = step · W + w``."""
    x = np.empty((chains, steps, walkers))
    x[:, 0] = rng.normal(size=(chains, walkers))
    noise = rng.normal(size=(chains, steps, walkers)) * np.sqrt(1.0 - phi**2)
    for t in range(1, steps):
        x[:, t] = phi * x[:, t - 1] + noise[:, t]
    return x.reshape(chains, steps * walkers)


def test_ess_of_ensembles_treats_the_walkers_as_time_series():
    # AR(1) with coefficient φ: integrated autocorrelation time τ = (1 + φ) / (1 - φ), so the
    # true ESS of C·W walkers of T steps is C·W·T / τ (closed form)
    phi, C, T, W = 0.9, 4, 2000, 16
    x = _ar1_ensembles(phi, C, T, W, np.random.default_rng(5))
    truth = C * W * T * (1 - phi) / (1 + phi)
    idata = az.from_dict(posterior={"x": x}, sample_stats={"lp": np.zeros_like(x)})
    idata.sample_stats.attrs["num_walkers"] = W
    honest = summarize(idata).table["x"]["ess_bulk"]
    assert honest == pytest.approx(truth, rel=0.15)
    # the estimator read along the stored, interleaved order: several times too high
    interleaved = float(az.ess(az.from_dict(posterior={"x": x}), method="bulk")["x"])
    assert interleaved > 3 * truth
    # walker_major: each walker's steps contiguous, as an array and as a Dataset
    wm = walker_major(x, W)
    np.testing.assert_array_equal(wm[2, 5 * T : 6 * T], x[2].reshape(T, W)[:, 5])
    ds = walker_major(idata.posterior, W)
    np.testing.assert_array_equal(ds["x"].values, wm)
    with pytest.raises(BayesGPDMError, match="whole number"):
        walker_major(x[:, :-1], W)


# --------------------------------------------------------------------------- the grouped move


def _tagged_run(moves, K=4, W=6, steps=40, seed=0):
    """An emcee run over K·W walkers in 3-D whose coordinate 0 tags the group: walker k·W + w
    starts at x₀ = k. A stretch move q = c + z (s - c) keeps x₀ = k exactly when c is of the
    same group (c₀ = s₀), and lands between tags otherwise. Records every batch evaluated."""
    batches = []

    def log_prob(x):
        batches.append(x.copy())
        return -0.5 * np.sum(x[:, 1:] ** 2, axis=1)  # x₀ is free (flat)

    rng = np.random.default_rng(seed)
    x = rng.normal(size=(K * W, 3))
    x[:, 0] = np.repeat(np.arange(K), W)
    sampler = emcee.EnsembleSampler(K * W, 3, log_prob, vectorize=True, moves=moves)
    sampler.random_state = np.random.RandomState(seed).get_state()
    sampler.run_mcmc(x, steps)
    return sampler, batches


def test_grouped_move_never_mixes_the_groups_and_evaluates_all_in_one_call():
    K, W, steps = 4, 6, 40
    sampler, batches = _tagged_run(ens.GroupedStretchMove(K), K, W, steps)
    chain = sampler.get_chain()  # (steps, K·W, 3)
    tags = np.repeat(np.arange(K), W)
    np.testing.assert_array_equal(chain[..., 0], np.broadcast_to(tags, (steps, K * W)))
    # every proposal ever evaluated has an integer tag: no complement from another group
    proposals = np.concatenate(batches[1:])
    np.testing.assert_array_equal(proposals[:, 0], np.round(proposals[:, 0]))
    # one call per half-sweep, with half of every group in it (K·W/2 rows, W/2 per tag)
    assert len(batches) == 1 + 2 * steps
    for b in batches[1:]:
        assert b.shape == (K * W // 2, 3)
        np.testing.assert_array_equal(np.bincount(b[:, 0].astype(int)), [W // 2] * K)
    assert np.all(np.ptp(chain[..., 1:], axis=0) > 0)  # the free coordinates did move
    assert 0.2 < sampler.acceptance_fraction.mean() < 0.95


def test_negative_control_emcee_stretch_move_mixes_the_groups():
    """The same run with emcee's own move over all walkers mixes the tags at once."""
    sampler, batches = _tagged_run(emcee.moves.StretchMove())
    proposals = np.concatenate(batches[1:])
    assert np.mean(proposals[:, 0] != np.round(proposals[:, 0])) > 0.5


def test_grouped_move_rejects_walkers_that_are_not_whole_groups():
    sampler = emcee.EnsembleSampler(
        10, 3, lambda x: -np.sum(x**2, axis=1), vectorize=True, moves=ens.GroupedStretchMove(2)
    )
    with pytest.raises(ValueError, match="groups"):  # 2 groups of 5: W must be even
        sampler.run_mcmc(np.random.default_rng(0).normal(size=(10, 3)), 1)


def test_one_group_is_emcee_stretch_move_in_distribution():
    """K = 1: the same target sampled by both moves agrees within Monte Carlo error."""
    K1 = ens.GroupedStretchMove(1)
    draws = {}
    for name, move in (("grouped", K1), ("emcee", emcee.moves.StretchMove())):
        sampler = emcee.EnsembleSampler(
            16, 2, lambda x: -0.5 * np.sum(x**2 / np.array([1.0, 4.0]), axis=1),
            vectorize=True, moves=move,
        )  # fmt: skip
        sampler.random_state = np.random.RandomState(3).get_state()
        sampler.run_mcmc(np.random.default_rng(3).normal(size=(16, 2)) * 0.1, 3000)
        draws[name] = sampler.get_chain(discard=500, thin=10).reshape(-1, 2)
    for name, d in draws.items():
        ess = d.shape[0] / 4.0  # thinned by 10, τ ≈ 30-40 steps: a conservative ESS
        se = np.sqrt(np.array([1.0, 4.0]) / ess)
        assert np.all(np.abs(d.mean(axis=0)) < 4 * se), (name, d.mean(axis=0))
        assert np.all(np.abs(d.var(axis=0) / np.array([1.0, 4.0]) - 1) < 4 * np.sqrt(2 / ess))


# --------------------------------------------------------------------------- the stopping rule


def test_autocorr_time_is_emcees_estimator():
    rng = np.random.default_rng(1)
    walk = np.cumsum(rng.normal(size=(700, 12, 3)), axis=0) * 0.05 + rng.normal(size=(700, 12, 3))
    for chain in (walk, rng.normal(size=(300, 8, 2)), walk[:37]):
        expected = emcee.autocorr.integrated_time(chain, tol=0, quiet=True)
        np.testing.assert_allclose(ens.autocorr_time(chain), expected, rtol=1e-10)
    stuck = rng.normal(size=(50, 4, 2))
    stuck[:, 1] = 0.0  # a walker that never moved: τ undefined
    assert np.all(np.isinf(ens.autocorr_time(stuck)))
    assert np.all(np.isinf(ens.autocorr_time(walk[:1]))) and ens.autocorr_time(walk[:0]).shape == (
        3,
    )


def _ar1_chain(phi, steps, K, W, dim, rng, offset=None):
    """Stationary AR(1) walkers, ``(steps, K·W, dim)``, τ = (1 + φ)/(1 - φ); ``offset`` (K,)
    shifts each ensemble's mean (R-hat must then fail)."""
    x = np.empty((steps, K * W, dim))
    x[0] = rng.normal(size=(K * W, dim))
    e = rng.normal(size=(steps, K * W, dim)) * np.sqrt(1 - phi**2)
    for t in range(1, steps):
        x[t] = phi * x[t - 1] + e[t]
    if offset is not None:
        x += np.repeat(np.asarray(offset, dtype=float), W)[None, :, None]
    return x


def _rule_by_hand(chain, K, check_every, rule):
    """The rule of sample_hyperparameters' docstring, from emcee's and arviz's own functions."""
    n, walkers, dim = chain.shape
    tau = emcee.autocorr.integrated_time(chain, tol=0, quiet=True)
    if n <= check_every:
        return False
    tau_prev = emcee.autocorr.integrated_time(chain[: n - check_every], tol=0, quiet=True)
    burn, thin = ens.burn_thin(tau, n)
    W = walkers // K
    kept = chain[burn + thin - 1 :: thin]  # (steps, K·W, dim) -> each ensemble's draws
    draws = np.stack([kept[:, k * W : (k + 1) * W].reshape(-1, dim) for k in range(K)])
    idata = az.from_dict(
        posterior={f"p{j}": draws[..., j] for j in range(dim)},
        sample_stats={"lp": np.zeros(draws.shape[:2])},
    )
    idata.sample_stats.attrs["num_walkers"] = W
    table = summarize(idata).table  # R-hat on the stored order, ESS walker-major
    return bool(
        np.all(n >= rule.tau_factor * tau)
        and np.all(np.abs(tau - tau_prev) <= rule.tau_rtol * tau)
        and np.all(walkers * (n - burn) / tau >= rule.ess_target)
        and all(r["r_hat"] <= rule.rhat_max and r["ess_bulk"] >= rule.ess_target
                for r in table.values())
    )  # fmt: skip


def test_stopping_rule_stops_when_its_conditions_hold_and_not_before():
    K, W, every = 4, 8, 50
    rule = ens.StoppingRule()  # the defaults: R-hat 1.01, ESS 400, τ 5 % and 10 τ
    assert rule == (1.01, 400.0, 10.0, 0.05)
    chain = _ar1_chain(0.9, 1500, K, W, 2, np.random.default_rng(2))  # τ = 19
    decisions = []
    for n in range(every, 1501, every):
        check = ens.check_stopping(chain[:n], K, every, rule)
        assert check.stop == _rule_by_hand(chain[:n], K, every, rule), n
        decisions.append(check.stop)
        # the sampler passes the previous check's τ instead of recomputing it: the same check
        given = ens.check_stopping(chain[:n], K, every, rule, ens.autocorr_time(chain[: n - every]))
        assert given.stop == check.stop and np.array_equal(given.tau_previous, check.tau_previous)
    first = decisions.index(True)  # it does stop, and not at once
    assert first >= 3 and not any(decisions[:first])
    n = (first + 1) * every
    check = ens.check_stopping(chain[:n], K, every, rule)
    assert np.all(check.r_hat <= 1.01) and np.all(check.ess_bulk >= 400)
    assert check.long_enough and check.tau_stable and n >= 10 * check.tau.max()


def test_each_condition_of_the_stopping_rule_can_stop_it_alone():
    K, W, every = 4, 8, 50
    rng = np.random.default_rng(3)
    chain = _ar1_chain(0.8, 1200, K, W, 2, rng)  # τ = 9: the defaults are met
    base = ens.StoppingRule()
    assert ens.check_stopping(chain, K, every, base).stop
    fails = {
        "tau_factor": base._replace(tau_factor=200.0),  # 1200 steps < 200 τ
        "tau_rtol": base._replace(tau_rtol=0.0),  # τ always changes a little
        "ess_target": base._replace(ess_target=1e6),
        "rhat_max": base._replace(rhat_max=0.9),
    }
    for name, rule in fails.items():
        assert not ens.check_stopping(chain, K, every, rule).stop, name
    # an ensemble stuck elsewhere: R-hat fails although τ and the pooled ESS look fine
    shifted = _ar1_chain(0.8, 1200, K, W, 2, rng, offset=[0.0, 0.0, 0.0, 0.3])
    check = ens.check_stopping(shifted, K, every, base)
    assert check.long_enough and check.tau_stable and np.all(check.ess_tau >= 400)
    assert not check.stop and np.max(check.r_hat) > 1.01


def test_the_sampler_stops_at_the_first_check_that_passes(tmp_path):
    """On the stored chain: every earlier check fails, the last passes, and the result's
    diagnostics then pass too (summarize uses the same estimators)."""
    path = tmp_path / "g.h5"
    res = _run_gaussian(gaussian, seed=105, backend_path=path, check_every=50)
    assert res.converged and res.num_steps % 50 == 0
    chain = _raw_chain(path)
    assert chain.shape == (res.num_steps, 4 * res.num_walkers, 2)
    for n in range(50, res.num_steps, 50):
        assert not ens.check_stopping(chain[:n], 4, 50).stop, n
    assert ens.check_stopping(chain, 4, 50).stop
    summary = summarize(res)
    assert not [w for w in summary.warnings if "acceptance" not in w]
    assert all(r["r_hat"] <= 1.01 and r["ess_bulk"] >= 400 for r in summary.table.values())
    # the result is the stored chain, burned, thinned and split into its ensembles
    burn, thin = res.burn, res.thin
    W = res.num_walkers
    kept = chain[burn + thin - 1 :: thin]
    np.testing.assert_array_equal(res.chains[1], kept[:, W : 2 * W].reshape(-1, 2))


def test_a_run_stopped_by_the_rule_resumes_into_the_same_chain(tmp_path, monkeypatch):
    path = tmp_path / "resume.h5"
    run = dict(seed=106, num_ensembles=2, check_every=50, max_steps=4000)
    reference = _run_gaussian(gaussian, **run)
    assert reference.converged and reference.num_steps >= 150
    calls = {"n": 0}
    evaluate = ens.evaluate_walkers

    def interrupting(*a):
        calls["n"] += 1
        if calls["n"] > 4 + 2 * 125:  # in the third chunk
            raise KeyboardInterrupt
        return evaluate(*a)

    monkeypatch.setattr(ens, "evaluate_walkers", interrupting)
    with pytest.raises(KeyboardInterrupt):
        _run_gaussian(gaussian, backend_path=path, **run)
    monkeypatch.undo()
    assert _raw_chain(path).shape[0] == 125
    resumed = _run_gaussian(gaussian, backend_path=path, **run)
    assert resumed.num_steps == reference.num_steps and resumed.converged
    np.testing.assert_array_equal(resumed.chains, reference.chains)
    np.testing.assert_array_equal(resumed.log_prob, reference.log_prob)
    np.testing.assert_array_equal(resumed.acceptance, reference.acceptance)
    np.testing.assert_array_equal(resumed.tau, reference.tau)


def test_start_is_one_seeded_ball_per_ensemble_evaluated_in_one_call():
    calls = []

    def evaluate(x):
        calls.append(x.shape)
        return np.where(x[:, 0] > 0.0, 0.0, -np.inf)  # half the ball is redrawn

    x_map = np.array([0.0, 1.0])
    x, state = ens.ensembles_start(evaluate, x_map, 3, 4, 1.0, [7, 8])
    assert x.shape == (12, 2) and np.all(x[:, 0] > 0)
    assert all(c == (12, 2) for c in calls) and len(calls) > 1
    again, state2 = ens.ensembles_start(evaluate, x_map, 3, 4, 1.0, [7, 8])
    np.testing.assert_array_equal(x, again)
    np.testing.assert_array_equal(state[1], state2[1])
    # ensemble k's ball comes from SeedSequence([*seed, k]) alone (adding ensembles moves none)
    more, _ = ens.ensembles_start(evaluate, x_map, 4, 4, 1.0, [7, 8])
    np.testing.assert_array_equal(more[:12], x)


def test_gp_posterior_agrees_with_plain_emcee(gp_run, gp_data):
    """The reference: emcee's own stretch move on the same log density (one sampler per
    ensemble, as before the grouped move) gives the same posterior within Monte Carlo error."""
    X, Y = gp_data
    priors = default_priors(X, Y)
    names = gp_run.names
    _, treedef = jax.tree_util.tree_flatten({n: 0.0 for n in names})
    batched = ens.batched_log_density(gpdm_log_posterior, treedef, ((),) * 4)
    args = (((jnp.asarray(X), jnp.asarray(Y)),), priors, {}, jnp.asarray(DEFAULT_JITTER))
    centre = gp_run.chains.reshape(-1, 4).mean(axis=0)
    chains = []
    for k in range(4):
        sampler = emcee.EnsembleSampler(
            16, 4, lambda x: ens.evaluate_walkers(batched, x, args), vectorize=True
        )
        rng = np.random.default_rng([31, k])
        sampler.random_state = np.random.RandomState(k).get_state()
        sampler.run_mcmc(centre + 0.01 * rng.standard_normal((16, 4)), 3000)
        chains.append(sampler.get_chain(discard=500))
    ref = np.concatenate(chains, axis=1).reshape(-1, 4)
    ref_ess = 4 * 16 * 2500 / emcee.autocorr.integrated_time(np.concatenate(chains, 1), tol=0)
    table = summarize(gp_run).table
    for j, name in enumerate(names):
        row = table[name]
        se = np.hypot(row["mcse_mean"], np.std(ref[:, j]) / np.sqrt(ref_ess[j]))
        assert abs(row["mean"] - ref[:, j].mean()) < 4 * se, (name, row, ref[:, j].mean())
        rel_se = np.sqrt(0.5 / row["ess_bulk"] + 0.5 / ref_ess[j])  # of a Gaussian's sd ratio
        assert abs(row["sd"] / np.std(ref[:, j]) - 1) < 4 * rel_se, (name, row)


# --------------------------------------------------------------------------- several problems


def shifted_gaussian(theta, g, means, prec):
    """Problem ``g``: ``log N(x | means[g], prec⁻¹)``."""
    x = theta["x"] - means[g]
    return -0.5 * x @ prec @ x


def test_problems_in_one_run_each_sample_their_own_target():
    """Three Gaussians of other means in one grouped run: each result has its own target's
    moments (a walker mixed into another problem would pull the means together); one compiled
    function; the same result as a run of each problem alone is not asked (other random
    numbers), but problem 0 alone starts from the same balls."""
    means = jnp.asarray([[0.0, 0.0], [3.0, -2.0], [-5.0, 1.0]])
    kw = dict(num_ensembles=4, walkers_factor=8, max_steps=4000)
    res = ens.sample_problems(
        shifted_gaussian,
        theta_maps=[{"x": m} for m in means],
        seeds=[11, 12, 13],
        args=(means, PREC),
        **kw,
    )
    assert len(res) == 3
    for r, m in zip(res, np.asarray(means), strict=True):
        assert r.converged and np.all(r.ess_tau > 400)
        assert _moments_agree(r, m, COV)
    # negative control: problem 1's draws do not have problem 2's mean
    assert not _moments_agree(res[1], np.asarray(means[2]), COV)
    # the starting balls of problem 0 are those of a lone run with its seed
    flat = lambda x: np.zeros(len(x))  # noqa: E731
    x0, state0 = ens.problems_start(flat, np.zeros((3, 2)), 4, 16, 1.0, [11, 12, 13])
    x1, state1 = ens.ensembles_start(flat, np.zeros(2), 4, 16, 1.0, 11)
    np.testing.assert_array_equal(x0[: 4 * 16], x1)
    assert str(state0) == str(state1)


def test_fold_density_is_the_posterior_without_that_transition(gp_data):
    """loo_fold_log_posterior equals gpdm_log_posterior on the data with the transition removed
    (the reference), for a shared and a per-state θ, in state-major order."""
    X, Y = gp_data
    states = [(X[:12], Y[:12]), (X[12:], Y[12:])]
    posterior = jax.jit(gpdm_log_posterior, static_argnums=4)  # compiled: fast, same numbers
    fold_posterior = jax.jit(ens.loo_fold_log_posterior, static_argnums=5)
    priors = default_priors(X, Y)
    theta = {k: jnp.asarray(float(v) + 0.1) for k, v in TRUE_THETA.items()}
    per = {k: jnp.asarray([float(v), float(v) - 0.2]) for k, v in TRUE_THETA.items()}
    per_priors = stack_states([priors, priors])
    for th, pr in ((theta, priors), (per, per_priors)):
        for i in (11, 12):  # the last of state 0, the first of state 1
            s, j = (0, i) if i < 12 else (1, i - 12)
            keep = np.arange(len(states[s][0])) != j
            without = list(states)
            without[s] = (states[s][0][keep], states[s][1][keep])
            ref = posterior(th, without, pr, {}, DEFAULT_JITTER)
            got = fold_posterior(th, jnp.int32(i), states, pr, {}, DEFAULT_JITTER)
            np.testing.assert_allclose(got, ref, rtol=1e-10, atol=1e-8)
        full = posterior(th, states, pr, {}, DEFAULT_JITTER)
        assert abs(float(full) - float(ref)) > 1e-3  # removing a transition does change it
    # a FITC set: its Gaussian over the other transitions is the FITC covariance's submatrix
    U = (jnp.asarray(X[:12:3]), None)
    for i in (2,):
        s, j = (0, i) if i < 12 else (1, i - 12)
        keep = np.arange(len(states[s][0])) != j
        without = list(states)
        without[s] = (states[s][0][keep], states[s][1][keep])
        ref = posterior(theta, without, priors, {}, DEFAULT_JITTER, U)
        got = fold_posterior(theta, jnp.int32(i), states, priors, {}, DEFAULT_JITTER, U)
        np.testing.assert_allclose(got, ref, rtol=1e-10, atol=1e-8)


def test_the_projected_run_length_bounds_where_the_rule_stops():
    # AR(1) walkers with ρ = 0.9 (τ = 19): at every check the progress bar's projected total is
    # past the check and no later than where the stopping rule really stops (a lower bound:
    # the τ estimate still grows), it reaches that stop one check before, and it says what the
    # rule is waiting for
    rng = np.random.default_rng(5)
    steps, walkers, dim, rho = 2_000, 32, 2, 0.9
    x = np.zeros((steps, walkers, dim))
    x[0] = rng.normal(size=(walkers, dim))
    for t in range(1, steps):
        x[t] = rho * x[t - 1] + np.sqrt(1 - rho**2) * rng.normal(size=(walkers, dim))
    every, rule = 50, ens.DEFAULT_RULE
    checks = {n: ens.check_stopping(x[:n], 4, every) for n in range(every * 2, steps + 1, every)}
    stop_at = min(n for n, c in checks.items() if c.stop)
    projected = {n: ens.projected_steps(checks[n], n, walkers, every, rule) for n in checks}
    assert all(p % every == 0 for p in projected.values())
    assert all(n < projected[n] <= stop_at for n in checks if n < stop_at), (projected, stop_at)
    assert projected[stop_at - every] == stop_at and projected[stop_at] == stop_at
    assert max(projected[n] - n for n in checks if n < stop_at) > every  # more than "one more"
    early = ens.progress_text(checks[every * 2], rule)
    assert "waiting for" in early and "τ to settle" in early and "/400" in early
    assert ens.progress_text(checks[stop_at], rule).endswith("stopped")
