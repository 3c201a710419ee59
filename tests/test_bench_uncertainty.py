"""The uncertainty benchmark: its statistics against closed forms, its gates (with negative
controls), its files, and one quick run whose every gate must pass (marker ``uncertainty``).

References are independent of the module: scipy's chi-square and normal distributions, a
conjugate normal model's exact posterior for SBC, dense numpy Gaussian conditioning for the
prequential GP predictive, and the library's per-state ``gpdm_log_posterior`` for the
block-diagonal target.
"""

import argparse
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats

import bayes_gpdm  # noqa: F401  (turns on float64)
from bayes_gpdm.bench import uncertainty as U
from bayes_gpdm.dynamics.kernels import GPDM_PARAMS, gpdm_kernel
from bayes_gpdm.dynamics.theta import by_state
from bayes_gpdm.errors import BayesGPDMError
from bayes_gpdm.inference import LogNormalPrior, gpdm_log_posterior
from bayes_gpdm.predictive.simulate import TransitionSet

THETA = {
    "log_rbf_variance": -0.3,
    "log_lengthscale": 0.2,
    "log_linear_variance": -1.5,
    "log_noise_variance": -2.5,
}


# ------------------------------------------------------------------------------ SBC statistics


def test_rank_pvalue_is_scipy_chisquare_of_bin_counts():
    ranks = np.array([0, 1, 2, 3, 4, 5, 14, 14, 13, 7, 8, 9])  # L = 14, 3 bins of 5 ranks
    counts = np.array([5, 4, 3])  # ranks 0-4, 5-9, 10-14
    chi2 = np.sum((counts - 4.0) ** 2 / 4.0)
    assert U.rank_uniformity_pvalue(ranks, 14, 3) == pytest.approx(scipy.stats.chi2.sf(chi2, 2))
    with pytest.raises(BayesGPDMError, match="equal bins"):
        U.rank_uniformity_pvalue(ranks, 14, 4)
    with pytest.raises(BayesGPDMError, match="ranks"):
        U.rank_uniformity_pvalue([15], 14, 3)


def test_sbc_statistic_accepts_exact_posterior_and_rejects_shrunk_draws():
    """Conjugate normal: θ ~ N(0, 1), y ~ N(θ, 1), posterior N(y/2, 1/2) drawn exactly."""
    rng = np.random.default_rng(7)
    R, L = 300, 19
    theta = rng.normal(size=R)
    y = theta + rng.normal(size=R)
    draws = (y / 2)[:, None, None] + np.sqrt(0.5) * rng.normal(size=(R, L, 1))
    ranks = U.sbc_ranks(theta[:, None], draws)[:, 0]
    assert U.rank_uniformity_pvalue(ranks, L, 5) > 1e-3
    shrunk = U.sbc_ranks(theta[:, None], U.shrink_draws(draws, U.SBC_SHRINK))[:, 0]
    assert U.rank_uniformity_pvalue(shrunk, L, 5) < 1e-6


def test_bonferroni_z():
    assert U.bonferroni_z(0.05, 1) == pytest.approx(1.959964, abs=1e-5)
    assert U.bonferroni_z(0.01, 12) == pytest.approx(scipy.stats.norm.isf(0.01 / 24))


# ------------------------------------------------------------------------------ coverage gate


def _calibration_case(pred_sd, rng, n=400, d=3):
    y = rng.normal(size=(n, d))
    mu = np.zeros((n, 1, d))
    var = np.full((n, 1), pred_sd**2)
    return y, U.mixture_scores(y, mu, var, None, ensemble_size=64, rng=rng)


def test_pit_of_one_gaussian_is_its_cdf():
    rng = np.random.default_rng(1)
    y, sc = _calibration_case(0.7, rng)
    np.testing.assert_allclose(sc.pit, scipy.stats.norm.cdf(y / 0.7), rtol=1e-12)
    inside = U.inside_from_pit(sc.pit, 0.8)
    lo, hi = scipy.stats.norm.ppf([0.1, 0.9], scale=0.7)
    np.testing.assert_array_equal(inside, (y >= lo) & (y <= hi))


def test_coverage_gate_passes_calibrated_and_fails_overconfident_predictive():
    """Negative control: a predictive with half the true sd must fail every level's gate."""
    rng = np.random.default_rng(2)
    z = U.bonferroni_z(U.FAMILY_ALPHA, 12)
    for pred_sd, ok in ((1.0, True), (0.5, False)):
        inside = {lv: [] for lv in U.LEVELS}
        for _ in range(4):  # replicates
            _, sc = _calibration_case(pred_sd, rng, n=100)
            for lv in U.LEVELS:
                inside[lv].append(U.inside_from_pit(sc.pit, lv))
        for lv in U.LEVELS:
            g = U.coverage_gate(np.stack(inside[lv]), lv, z=z, max_lag=2)
            assert g["passed"] is ok, (pred_sd, lv, g)
            assert g["threshold"] == pytest.approx(
                z * np.sqrt(lv * (1 - lv) / np.floor(g["n_eff"]))
            )


def test_design_effect_of_repeated_indicators():
    rng = np.random.default_rng(3)
    iid = rng.random((20, 200, 1)) < 0.8
    n_eff, deff = U.effective_sample_size(iid, 0.8, max_lag=6)
    assert deff == pytest.approx(1.0, abs=0.15) and n_eff <= iid.size
    blocks = np.repeat(rng.random((20, 40, 1)) < 0.8, 5, axis=1)  # each value held 5 steps
    _, deff = U.effective_sample_size(blocks, 0.8, max_lag=6)
    assert deff == pytest.approx(5.0, rel=0.25)


def test_mixture_nlpd_against_scipy():
    rng = np.random.default_rng(4)
    y = rng.normal(size=(5, 3))
    mu = rng.normal(size=(5, 2, 3))
    var = rng.uniform(0.5, 2.0, size=(5, 2))
    lw = np.log(np.array([0.3, 0.7]))[None].repeat(5, 0)
    sc = U.mixture_scores(y, mu, var, lw, ensemble_size=8, rng=rng)
    for i in range(5):
        p = sum(
            w * scipy.stats.multivariate_normal(mu[i, c], var[i, c] * np.eye(3)).pdf(y[i])
            for c, w in enumerate([0.3, 0.7])
        )
        assert sc.nlpd[i] == pytest.approx(-np.log(p), rel=1e-10)
    assert sc.samples.shape == (8, 5, 3)


def test_systematic_resample_follows_weights():
    rng = np.random.default_rng(5)
    w = np.array([0.5, 0.25, 0.125, 0.125])
    idx = U.systematic_resample(np.log(w), 800, rng)
    np.testing.assert_allclose(np.bincount(idx, minlength=4) / 800, w, atol=2 / 800)


# ------------------------------------------------------------------------------ regression gate


def test_regression_gate():
    base = {"value": 1.0, "mc_sd": 0.01}
    assert U.regression_gate(1.02, 0.01, base)["passed"]  # within 5 % of the baseline
    assert U.regression_gate(0.5, 0.01, base)["passed"]  # better is fine
    g = U.regression_gate(1.2, 0.01, base)
    assert not g["passed"] and g["threshold"] == pytest.approx(1.05)
    g = U.regression_gate(1.2, 0.1, base)  # 3 √(0.1² + 0.01²) ≈ 0.30 of Monte Carlo noise
    assert g["passed"] and g["tolerance"] == pytest.approx(3 * np.hypot(0.1, 0.01))
    assert U.regression_gate(9.0, 0.0, None) | {} == {
        "passed": True,
        "skipped": True,
        "value": 9.0,
        "threshold": None,
    }


# ------------------------------------------------------------------------------ GP pieces


def _rows(rng, n=9, d=2):
    X = rng.normal(size=(n, d))
    Y = rng.normal(size=(n, d))
    states = np.array([0, 1, 0, 0, 1, 2, 1, 0, 1], dtype=np.int32)[:n]
    return X, Y, states


def _dense_conditional(X, Y, st, i, theta):
    """GP predictive of row i from rows < i of its own state, by numpy solves."""
    kern = gpdm_kernel({k: jnp.asarray(v) for k, v in theta.items()})
    prev = np.flatnonzero((np.arange(len(X)) < i) & (st == st[i]))
    noise = np.exp(theta["log_noise_variance"]) + 1e-8
    kii = float(kern(X[i : i + 1], X[i : i + 1])[0, 0]) + noise
    if prev.size == 0:
        return np.zeros(Y.shape[1]), kii
    K = np.asarray(kern(X[prev], X[prev])) + noise * np.eye(prev.size)
    k = np.asarray(kern(X[prev], X[i : i + 1]))[:, 0]
    return k @ np.linalg.solve(K, Y[prev]), kii - k @ np.linalg.solve(K, k)


def test_prequential_matches_dense_conditionals():
    rng = np.random.default_rng(6)
    X, Y, st = _rows(rng)
    th = by_state(THETA, 3)
    mean, var, ll = U.prequential(th, TransitionSet(*map(jnp.asarray, (X, Y, st)), 3), 1e-8)
    for i in range(len(X)):
        m, v = _dense_conditional(X, Y, st, i, THETA)
        np.testing.assert_allclose(mean[i], m, rtol=1e-8, atol=1e-10)
        assert var[i] == pytest.approx(v, rel=1e-8)
        ref = scipy.stats.multivariate_normal(m, v * np.eye(2)).logpdf(Y[i])
        assert ll[i] == pytest.approx(ref, rel=1e-9)


def test_block_log_posterior_is_per_state_gpdm_log_posterior():
    rng = np.random.default_rng(8)
    X, Y, st = _rows(rng)
    priors = {k: LogNormalPrior(0.0, 2.0) for k in GPDM_PARAMS}
    theta = {k: jnp.asarray(v) for k, v in THETA.items()}
    got = U.block_log_posterior(theta, X, Y, st, priors, num_states=3)
    pairs = [(jnp.asarray(X[st == s]), jnp.asarray(Y[st == s])) for s in range(3)]
    ref = gpdm_log_posterior(theta, pairs, priors, {}, 1e-8)
    assert float(got) == pytest.approx(float(ref), rel=1e-10)


def test_one_step_component_ignores_parked_rows():
    """horizon 1: the GP predictive at z0 from the real rows; parked rows change nothing."""
    rng = np.random.default_rng(9)
    X, Y, _ = _rows(rng)
    st = np.zeros(len(X), np.int32)
    parked = st.copy()
    parked[5:] = 1  # the model has 1 state: state 1 is the parking state
    z0, y = rng.normal(size=2), rng.normal(size=2)
    th = by_state(THETA, 2)
    kw = dict(horizon=1, num_states=1, classify=None, cparams=None)
    key = jax.random.key(0)
    m, v, _ = U.horizon_components(key, th, X, Y, parked, z0, y, **kw)
    m2, v2, _ = U.horizon_components(key, th, X[:5], Y[:5], st[:5], z0, y, **kw)
    Xa, Ya = np.vstack([X[:5], z0]), np.vstack([Y[:5], y])
    m_ref, v_ref = _dense_conditional(Xa, Ya, np.zeros(6, int), 5, THETA)
    np.testing.assert_allclose(m, m_ref, rtol=1e-8)
    np.testing.assert_allclose(m2, m_ref, rtol=1e-8)
    assert float(v) == pytest.approx(v_ref, rel=1e-8) and float(v2) == pytest.approx(v_ref)


# ------------------------------------------------------------------------------ files and CLI


def test_history_appends_lines_atomically(tmp_path):
    path = tmp_path / "h.jsonl"
    U.append_history({"a": 1}, path)
    U.append_history({"a": 2}, path)
    assert U.read_history(path) == [{"a": 1}, {"a": 2}]
    assert [p.name for p in tmp_path.iterdir()] == ["h.jsonl"]  # no temporary left


def test_parser_registers_the_subcommand():
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    U.add_parser(sub)
    args = parser.parse_args(["uncertainty", "--quick", "--json", "--history", "h.jsonl"])
    assert args.quick and args.json and args.history == "h.jsonl"
    assert args.baseline == U.BASELINE_PATH and args.func is U.cmd_uncertainty


def test_committed_baseline_matches_quick_settings():
    from pathlib import Path

    path = Path(__file__).parents[1] / U.BASELINE_PATH
    base = json.loads(path.read_text())
    assert base["settings"]["name"] == "quick"
    assert set(base["scores"]) == {
        f"{m}_h{h}_{s}" for m in U.MODELS for h in (1, U.QUICK.horizon) for s in U.REGRESSION_SCORES
    }


# ------------------------------------------------------------------------------ the quick run

RECORD_KEYS = {
    "version",
    "commit",
    "date",
    "settings",
    "sbc",
    "simulated",
    "heldout",
    "samplers",
    "gates",
    "passed",
}


@pytest.fixture(scope="module")
def quick_record():
    from pathlib import Path

    base = U.load_baseline(Path(__file__).parents[1] / U.BASELINE_PATH)
    return U.run_uncertainty_benchmark(
        quick=True, seed=U.DEFAULT_SEED, progress=False, baseline=base
    )


@pytest.mark.uncertainty
def test_quick_benchmark_passes_every_gate(quick_record):
    rec = quick_record
    assert RECORD_KEYS <= set(rec)
    json.dumps(rec, allow_nan=False)  # strict JSON
    failed = {k: g for k, g in rec["gates"].items() if not g["passed"]}
    assert not failed, failed
    assert rec["passed"] is True
    names = set(rec["gates"])
    assert {"sbc_uniformity", "sbc_power"} <= names
    assert sum(n.startswith("coverage_") for n in names) == 2 * 2 * len(U.LEVELS)
    assert sum(n.startswith("regression_") for n in names) == 2 * 2 * len(U.REGRESSION_SCORES)
    assert not any(rec["gates"][n].get("skipped") for n in names if n.startswith("regression_"))
    for m in U.MODELS:
        for part in ("simulated", "heldout"):
            for h in ("h1", f"h{U.QUICK.horizon}"):
                v = rec[part][m][h]
                assert set(v["coverage"]) == {str(lv) for lv in U.LEVELS}
                assert np.isfinite(v["crps"]) and np.isfinite(v["nlpd"])
        s = rec["samplers"][m]["walk_posterior"]
        assert s["max_rhat"] is not None and s["min_ess_bulk"] > 0 and s["ess_per_s"] > 0
