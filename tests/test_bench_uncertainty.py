"""The uncertainty benchmark: its GP pieces, resampling, random streams, files, and one quick
run whose every gate must pass (marker ``uncertainty``). Its statistics are tested in
``tests/test_calibration.py``.

References are independent of the module: dense numpy Gaussian conditioning for the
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
from bayes_gpdm.experiment import MODELS
from bayes_gpdm.inference import LogNormalPrior, gpdm_log_posterior
from bayes_gpdm.predictive.transitions import TransitionSet

THETA = {
    "log_rbf_variance": -0.3,
    "log_lengthscale": 0.2,
    "log_linear_variance": -1.5,
    "log_noise_variance": -2.5,
}


# ------------------------------------------------------------------------------ resampling


def test_systematic_resample_follows_weights():
    rng = np.random.default_rng(5)
    w = np.array([0.5, 0.25, 0.125, 0.125])
    idx = U.systematic_resample(np.log(w), 800, rng)
    np.testing.assert_allclose(np.bincount(idx, minlength=4) / 800, w, atol=2 / 800)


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


def test_failed_factorisation_gives_minus_inf():
    """One failure policy (``solver.factorize``): a Gram matrix that does not factorise: -inf."""
    X, Y, st = _rows(np.random.default_rng(10))
    bad = {**THETA, "log_noise_variance": np.nan}
    _, _, ll = U.prequential(
        by_state(bad, 3), TransitionSet(*map(jnp.asarray, (X, Y, st)), 3)
    )
    assert np.all(np.asarray(ll) == -np.inf)
    priors = {k: LogNormalPrior(0.0, 2.0) for k in GPDM_PARAMS}
    theta = {k: jnp.asarray(v) for k, v in bad.items()}
    assert float(U.block_log_posterior(theta, X, Y, st, priors, num_states=3)) == -np.inf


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


def test_held_out_one_step_of_the_switched_model_is_the_mixture_over_states():
    """An unlabelled held-out transition: one component per state and θ draw, each the dense
    GP predictive of that state's rows, weighed by the classifier's ``predict_proba`` (the
    report's held-out density), not only the argmax state's."""
    from types import SimpleNamespace

    from scipy.special import logsumexp

    from bayes_gpdm.switching.classifier import fit_classifier

    rng = np.random.default_rng(12)
    X = rng.normal(size=(16, 2))
    Y = X + 0.1 * rng.normal(size=X.shape)
    st = (X[:, 0] > 0).astype(np.int32)
    clf = fit_classifier(X, st, 2)
    z0s = np.array([[-1.0, 0.2], [0.05, -0.3], [1.2, 0.4]])  # one near the boundary
    ys = z0s + 0.1 * rng.normal(size=z0s.shape)
    draws = {k: v + 0.1 * rng.normal(size=2) for k, v in THETA.items()}  # M = 2 draws
    n, M = len(z0s), 2
    # per (point, draw) leaves over the 2 states and the parking one
    thk = {
        k: jnp.broadcast_to(jnp.asarray(draws[k])[None, :, None], (n, M, 3)) for k in GPDM_PARAMS
    }
    keys = jax.random.split(jax.random.key(0), (n, M))
    args = (keys, thk, *map(jnp.asarray, (X, Y, st, z0s, ys)))
    run = dict(horizon=1, num_states=2, batched_rows=False)
    mean, var, logw = U.one_step_state_mixture(SimpleNamespace(classifier=clf.params), args, run)
    assert mean.shape == (n, 2 * M, 2) and var.shape == logw.shape == (n, 2 * M)
    probs = clf.predict_proba(z0s)
    assert 0.05 < probs[1, 0] < 0.95  # the boundary point's mixture has both states
    ll = np.empty((n, 2 * M))
    for j in range(n):
        for s in range(2):
            for m in range(M):
                theta = {k: v[m] for k, v in draws.items()}
                Xa, Ya = np.vstack([X, z0s[j]]), np.vstack([Y, ys[j]])
                mu, v = _dense_conditional(Xa, Ya, np.append(st, s), len(X), theta)
                c = s * M + m
                np.testing.assert_allclose(mean[j, c], mu, rtol=1e-7, atol=1e-10)
                assert var[j, c] == pytest.approx(v, rel=1e-7)
                assert logw[j, c] == pytest.approx(np.log(probs[j, s]), abs=1e-6)
                ll[j, c] = scipy.stats.multivariate_normal(mu, v * np.eye(2)).logpdf(ys[j])
    # the mixture's density: Σ_s p_s · mean over draws of N(y; μ, σ² I)
    sc = U.mixture_scores(ys, mean, var, logw, ensemble_size=8, rng=rng)
    ref = logsumexp(ll + np.log(np.repeat(probs, M, axis=1) / M), axis=1)
    np.testing.assert_allclose(-sc.nlpd, ref, rtol=1e-9)


# ------------------------------------------------------------------------------ random streams


def test_bench_streams_do_not_collide():
    """Every numpy entropy of a quick run (samplers append their ensemble) is distinct."""
    from bayes_gpdm.experiment.streams import Streams, canonical_entropy

    st, q = Streams(U.DEFAULT_SEED), U.QUICK
    ents = [st.entropy(n) + [k] for n in ("emcee/unswitched", "emcee/switched")
            for k in range(q.emcee_ensembles)]  # fmt: skip
    for i in range(len(MODELS)):
        for r in range(q.sbc_replications):
            ents += [st.entropy("bench/sbc", i, r), st.entropy("bench/sbc/emcee", i, r, 0)]
        for r in range(q.sim_replications):
            ents.append(st.entropy("bench/simulated", i, r))
            ents += [st.entropy("bench/simulated/emcee", i, r, k) for k in range(q.emcee_ensembles)]
        ents.append(st.entropy("bench/heldout", i))
    canon = [canonical_entropy(e) for e in ents]
    assert len(set(canon)) == len(canon)


# ------------------------------------------------------------------------------ files and CLI


def test_history_appends_lines_atomically(tmp_path):
    path = tmp_path / "h.jsonl"
    U.append_history({"a": 1}, path)
    U.append_history({"a": 2}, path)
    assert U.read_history(path) == [{"a": 1}, {"a": 2}]
    assert [p.name for p in tmp_path.iterdir()] == ["h.jsonl"]  # no temporary left


def test_json_writer_creates_the_folder(tmp_path):
    path = tmp_path / "new" / "r.json"
    U.write_json_atomic({"b": 1.5}, path)
    assert json.loads(path.read_text()) == {"b": 1.5}
    assert [p.name for p in path.parent.iterdir()] == ["r.json"]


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
        f"{m}_h{h}_{s}" for m in MODELS for h in (1, U.QUICK.horizon) for s in U.REGRESSION_SCORES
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
    for m in MODELS:
        for part in ("simulated", "heldout"):
            for h in ("h1", f"h{U.QUICK.horizon}"):
                v = rec[part][m][h]
                assert set(v["coverage"]) == {str(lv) for lv in U.LEVELS}
                assert np.isfinite(v["crps"]) and np.isfinite(v["nlpd"])
        s = rec["samplers"][m]["walk_posterior"]
        assert s["max_rhat"] is not None and s["min_ess_bulk"] > 0 and s["ess_per_s"] > 0
