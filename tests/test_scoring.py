"""Scores against closed forms, brute force, scipy and properscoring (a test extra)."""

import numpy as np
import properscoring
import pytest
from scipy.stats import norm

import bayes_gpdm  # noqa: F401  (float64, XLA flag)
from bayes_gpdm.errors import BayesGPDMError
from bayes_gpdm.metrics.scoring import (
    central_interval,
    coverage,
    coverage_tolerance,
    crps_ensemble,
    crps_gaussian,
    nlpd_gaussian,
    nlpd_mixture,
    sharpness,
)


def _crps_brute(x, y, fair):
    """O(m²) double sum, one point: mean|x - y| - Σ_{i,j}|x_i - x_j| / (2 m²) (or 2 m (m-1))."""
    m = x.size
    pair = np.abs(x[:, None] - x[None, :]).sum()
    return np.abs(x - y).mean() - pair / (2 * (m * (m - 1) if fair else m * m))


@pytest.mark.parametrize("fair", [False, True])
def test_crps_ensemble_equals_the_brute_force_double_sum(fair):
    rng = np.random.default_rng(1)
    for m in (2, 3, 7, 20):
        x = rng.standard_t(3, size=(m, 4, 3))
        y = rng.normal(size=(4, 3))
        got = crps_ensemble(x, y, fair=fair)
        ref = np.array(
            [[_crps_brute(x[:, i, j], y[i, j], fair) for j in range(3)] for i in range(4)]
        )
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)
    # ties and a one-draw point forecast (= absolute error)
    np.testing.assert_allclose(crps_ensemble(np.array([[1.0], [1.0], [3.0]]), [2.0]), [1 - 4 / 9])
    np.testing.assert_allclose(crps_ensemble(np.array([[1.5]]), [0.25]), [1.25])


def test_crps_ensemble_converges_to_the_gaussian_closed_form():
    """Large ensembles of N(μ, σ²) match σ[z(2Φ(z)-1) + 2φ(z) - 1/√π] within their MC error."""
    rng = np.random.default_rng(2)
    mu, sd = np.array([0.0, 1.0, -2.0, 0.5]), np.array([1.0, 0.3, 2.0, 1.0])
    y = np.array([0.2, 1.9, -2.0, 4.0])
    m, reps = 4000, 30
    ref = crps_gaussian(y, mu, sd)
    est = np.array(
        [crps_ensemble(mu + sd * rng.normal(size=(m, 4)), y, fair=True) for _ in range(reps)]
    )
    mc_se = est.std(axis=0, ddof=1) / np.sqrt(reps)  # error of the mean of the replicates
    assert np.all(np.abs(est.mean(axis=0) - ref) < 4 * mc_se + 1e-12)
    assert np.all(np.abs(est[0] - ref) < 5 * est.std(axis=0, ddof=1))  # one ensemble alone
    # the plain form is biased upwards by E|X - X'|/(2m) = σ/(√π m)
    plain = crps_ensemble(mu + sd * rng.normal(size=(m, 4)), y) - sd / (np.sqrt(np.pi) * m)
    assert np.all(np.abs(plain - ref) < 5 * est.std(axis=0, ddof=1))


def test_crps_gaussian_known_values():
    # z = 0: σ (2/√(2π) - 1/√π) = σ (√2 - 1)/√π
    np.testing.assert_allclose(crps_gaussian(0.0, 0.0, 2.0), 2 * (np.sqrt(2) - 1) / np.sqrt(np.pi))
    # far in the tail CRPS -> |y - μ| - σ/√π
    np.testing.assert_allclose(crps_gaussian(50.0, 0.0, 1.0), 50 - 1 / np.sqrt(np.pi), rtol=1e-12)


def test_crps_ensemble_matches_properscoring():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(50, 6))
    y = rng.normal(size=6)
    np.testing.assert_allclose(crps_ensemble(x, y), properscoring.crps_ensemble(y, x.T), atol=1e-12)


def test_bad_inputs_raise():
    with pytest.raises(BayesGPDMError, match="point shape"):
        crps_ensemble(np.zeros((5, 3)), np.zeros(4))
    with pytest.raises(BayesGPDMError, match="fair"):
        crps_ensemble(np.zeros((1, 3)), np.zeros(3), fair=True)
    with pytest.raises(BayesGPDMError, match="finite"):
        crps_ensemble(np.full((2, 1), np.nan), np.zeros(1))
    with pytest.raises(BayesGPDMError, match="level"):
        central_interval(np.zeros((5, 2)), 1.0)
    with pytest.raises(BayesGPDMError, match="variance"):
        nlpd_gaussian(np.zeros(3), 0.0, np.array([1.0, 0.0, 1.0]))
    with pytest.raises(BayesGPDMError, match="broadcast"):
        nlpd_gaussian(np.zeros(3), np.zeros(4), 1.0)
    with pytest.raises(BayesGPDMError, match="same M"):
        nlpd_mixture(np.zeros(3), np.zeros((2, 3)), np.ones((3, 3)))


def test_central_interval_and_sharpness_of_a_known_ensemble():
    x = np.arange(101.0)[:, None] * np.array([1.0, 2.0])  # quantiles exact on this grid
    lo, hi = central_interval(x, 0.8)
    np.testing.assert_allclose(lo, [10.0, 20.0])
    np.testing.assert_allclose(hi, [90.0, 180.0])
    assert sharpness(x, (0.8, 0.5)) == pytest.approx({0.8: 120.0, 0.5: 75.0})


def test_coverage_is_nominal_for_a_calibrated_forecast_and_fails_for_an_overconfident_one():
    """y ~ N(0,1) and draws from N(0,1): nominal within 3 binomial sd; sd 0.5 draws fail."""
    rng = np.random.default_rng(4)
    n, m = 2000, 1000
    y = rng.normal(size=n)
    calibrated = coverage(rng.normal(size=(m, n)), y)
    narrow = coverage(0.5 * rng.normal(size=(m, n)), y)
    for level in (0.5, 0.8, 0.95):
        tol = coverage_tolerance(level, n)
        assert abs(calibrated[level] - level) < tol
        assert abs(narrow[level] - level) > tol  # negative control
        # the narrow forecast covers P(|y| < 0.5 z) (computed, not assumed)
        expected = 2 * norm.cdf(0.5 * norm.ppf(0.5 + level / 2)) - 1
        assert abs(narrow[level] - expected) < coverage_tolerance(expected, n)


def test_coverage_tolerance_is_the_binomial_sd():
    assert coverage_tolerance(0.8, 400, z=1) == pytest.approx(0.02)
    assert coverage_tolerance(0.5, 100) == pytest.approx(0.15)


def test_nlpd_gaussian_matches_scipy():
    rng = np.random.default_rng(5)
    y, mean = rng.normal(size=(6, 3)), rng.normal(size=(6, 3))
    var = rng.uniform(0.1, 2.0, size=6)
    ref = -norm.logpdf(y, mean, np.sqrt(var)[:, None])
    np.testing.assert_allclose(nlpd_gaussian(y, mean, var[:, None]), ref, rtol=1e-13)
    np.testing.assert_allclose(nlpd_gaussian(y, mean, var, event_dims=1), ref.sum(-1), rtol=1e-13)
    np.testing.assert_allclose(nlpd_gaussian(y, mean, var[:, None], event_dims=2), ref.sum())


def test_nlpd_mixture_matches_scipy_and_is_stable_far_out():
    rng = np.random.default_rng(6)
    M, n, d = 7, 5, 2
    y = rng.normal(size=(n, d))
    means = rng.normal(size=(M, n, d))
    var = rng.uniform(0.2, 2.0, size=(M, n))
    dens = norm.pdf(y, means, np.sqrt(var)[..., None]).prod(-1)  # (M, n), joint over d
    np.testing.assert_allclose(
        nlpd_mixture(y, means, var, event_dims=1), -np.log(dens.mean(0)), rtol=1e-12
    )
    # elementwise (event_dims=0) and one component = the Gaussian
    dens0 = norm.pdf(y, means, np.sqrt(var)[..., None])
    np.testing.assert_allclose(
        nlpd_mixture(y, means, var[..., None]), -np.log(dens0.mean(0)), rtol=1e-12
    )
    np.testing.assert_allclose(
        nlpd_mixture(y, means[:1], var[:1], event_dims=1),
        nlpd_gaussian(y, means[0], var[0], event_dims=1),
        rtol=1e-13,
    )
    # 60 sd away the densities underflow; logsumexp keeps the answer: ≈ 1800 + log terms
    far = nlpd_mixture(np.array([60.0]), np.zeros((3, 1)), np.ones((3, 1)))
    np.testing.assert_allclose(far, -norm.logpdf(60.0), rtol=1e-12)
