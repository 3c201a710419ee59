"""Calibration statistics (:mod:`bayes_gpdm.metrics.calibration`) against closed forms and
independent references (scipy's chi-square, normal and multivariate normal distributions, a
conjugate normal model's exact posterior), with negative controls: shrunk SBC draws and an
overconfident predictive must be rejected.
"""

import numpy as np
import pytest
import scipy.stats

import bayes_gpdm  # noqa: F401  (turns on float64)
from bayes_gpdm.bench.uncertainty import FAMILY_ALPHA, LEVELS, SBC_SHRINK
from bayes_gpdm.errors import BayesGPDMError
from bayes_gpdm.metrics import calibration as C

# ------------------------------------------------------------------------------ SBC


def test_rank_pvalue_is_scipy_chisquare_of_bin_counts():
    ranks = np.array([0, 1, 2, 3, 4, 5, 14, 14, 13, 7, 8, 9])  # L = 14, 3 bins of 5 ranks
    counts = np.array([5, 4, 3])  # ranks 0-4, 5-9, 10-14
    chi2 = np.sum((counts - 4.0) ** 2 / 4.0)
    assert C.rank_uniformity_pvalue(ranks, 14, 3) == pytest.approx(scipy.stats.chi2.sf(chi2, 2))
    with pytest.raises(BayesGPDMError, match="equal bins"):
        C.rank_uniformity_pvalue(ranks, 14, 4)
    with pytest.raises(BayesGPDMError, match="ranks"):
        C.rank_uniformity_pvalue([15], 14, 3)


def test_sbc_statistic_accepts_exact_posterior_and_rejects_shrunk_draws():
    """Conjugate normal: θ ~ N(0, 1), y ~ N(θ, 1), posterior N(y/2, 1/2) drawn exactly."""
    rng = np.random.default_rng(7)
    R, L = 300, 19
    theta = rng.normal(size=R)
    y = theta + rng.normal(size=R)
    draws = (y / 2)[:, None, None] + np.sqrt(0.5) * rng.normal(size=(R, L, 1))
    ranks = C.sbc_ranks(theta[:, None], draws)[:, 0]
    assert C.rank_uniformity_pvalue(ranks, L, 5) > 1e-3
    shrunk = C.sbc_ranks(theta[:, None], C.shrink_draws(draws, SBC_SHRINK))[:, 0]
    assert C.rank_uniformity_pvalue(shrunk, L, 5) < 1e-6


def test_bonferroni_z():
    assert C.bonferroni_z(0.05, 1) == pytest.approx(1.959964, abs=1e-5)
    assert C.bonferroni_z(0.01, 12) == pytest.approx(scipy.stats.norm.isf(0.01 / 24))


# ------------------------------------------------------------------------------ coverage gate


def _calibration_case(pred_sd, rng, n=400, d=3):
    y = rng.normal(size=(n, d))
    mu = np.zeros((n, 1, d))
    var = np.full((n, 1), pred_sd**2)
    return y, C.mixture_scores(y, mu, var, None, ensemble_size=64, rng=rng)


def test_pit_of_one_gaussian_is_its_cdf():
    rng = np.random.default_rng(1)
    y, sc = _calibration_case(0.7, rng)
    np.testing.assert_allclose(sc.pit, scipy.stats.norm.cdf(y / 0.7), rtol=1e-12)
    inside = C.inside_from_pit(sc.pit, 0.8)
    lo, hi = scipy.stats.norm.ppf([0.1, 0.9], scale=0.7)
    np.testing.assert_array_equal(inside, (y >= lo) & (y <= hi))


def test_coverage_gate_passes_calibrated_and_fails_overconfident_predictive():
    """Negative control: a predictive with half the true sd must fail every level's gate."""
    rng = np.random.default_rng(2)
    z = C.bonferroni_z(FAMILY_ALPHA, 12)
    for pred_sd, ok in ((1.0, True), (0.5, False)):
        inside = {lv: [] for lv in LEVELS}
        for _ in range(4):  # replicates
            _, sc = _calibration_case(pred_sd, rng, n=100)
            for lv in LEVELS:
                inside[lv].append(C.inside_from_pit(sc.pit, lv))
        for lv in LEVELS:
            g = C.coverage_gate(np.stack(inside[lv]), lv, z=z, max_lag=2)
            assert g["passed"] is ok, (pred_sd, lv, g)
            assert g["threshold"] == pytest.approx(
                z * np.sqrt(lv * (1 - lv) / np.floor(g["n_eff"]))
            )


def test_design_effect_of_repeated_indicators():
    rng = np.random.default_rng(3)
    iid = rng.random((20, 200, 1)) < 0.8
    n_eff, deff = C.effective_sample_size(iid, 0.8, max_lag=6)
    assert deff == pytest.approx(1.0, abs=0.15) and n_eff <= iid.size
    blocks = np.repeat(rng.random((20, 40, 1)) < 0.8, 5, axis=1)  # each value held 5 steps
    _, deff = C.effective_sample_size(blocks, 0.8, max_lag=6)
    assert deff == pytest.approx(5.0, rel=0.25)


def test_mixture_nlpd_against_scipy():
    rng = np.random.default_rng(4)
    y = rng.normal(size=(5, 3))
    mu = rng.normal(size=(5, 2, 3))
    var = rng.uniform(0.5, 2.0, size=(5, 2))
    lw = np.log(np.array([0.3, 0.7]))[None].repeat(5, 0)
    sc = C.mixture_scores(y, mu, var, lw, ensemble_size=8, rng=rng)
    for i in range(5):
        p = sum(
            w * scipy.stats.multivariate_normal(mu[i, c], var[i, c] * np.eye(3)).pdf(y[i])
            for c, w in enumerate([0.3, 0.7])
        )
        assert sc.nlpd[i] == pytest.approx(-np.log(p), rel=1e-10)
    assert sc.samples.shape == (8, 5, 3)


# ------------------------------------------------------------------------------ regression gate


def test_regression_gate():
    base = {"value": 1.0, "mc_sd": 0.01}
    assert C.regression_gate(1.02, 0.01, base)["passed"]  # within 5 % of the baseline
    assert C.regression_gate(0.5, 0.01, base)["passed"]  # better is fine
    g = C.regression_gate(1.2, 0.01, base)
    assert not g["passed"] and g["threshold"] == pytest.approx(1.05)
    g = C.regression_gate(1.2, 0.1, base)  # 3 √(0.1² + 0.01²) ≈ 0.30 of Monte Carlo noise
    assert g["passed"] and g["tolerance"] == pytest.approx(3 * np.hypot(0.1, 0.01))
    assert C.regression_gate(9.0, 0.0, None) | {} == {
        "passed": True,
        "skipped": True,
        "value": 9.0,
        "threshold": None,
    }


def test_rank_counts_and_spread_draws():
    np.testing.assert_array_equal(C.rank_counts([0, 4, 5, 14], 14, 3), [2, 1, 1])
    pool = np.arange(40)[:, None]  # 10 steps of 4 walkers: draw = step * 4 + walker
    got = C.spread_draws(pool, 4, 4)[:, 0]
    np.testing.assert_array_equal(got, [0 * 4 + 0, 3 * 4 + 1, 6 * 4 + 2, 9 * 4 + 3])


def test_group_mc_sd_is_sd_over_root_groups():
    v = [1.0, 2.0, 4.0, 5.0]
    assert C.group_mc_sd(v) == pytest.approx(np.std(v, ddof=1) / 2.0)


def test_shrink_keeps_the_mean():
    rng = np.random.default_rng(11)
    d = rng.normal(size=(3, 19, 2))
    s = C.shrink_draws(d, 0.2)
    np.testing.assert_allclose(s.mean(axis=1), d.mean(axis=1))
    np.testing.assert_allclose(s.std(axis=1), 0.2 * d.std(axis=1))
