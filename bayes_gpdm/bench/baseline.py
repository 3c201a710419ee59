"""The plain numpy/scipy baseline: the GPDM hyperparameter log posterior without JAX.

This is the log density a researcher would write for emcee without JAX, one walker per call
(``emcee.EnsembleSampler(..., vectorize=False)``), and the honest baseline of the speed
benchmark (:mod:`bayes_gpdm.bench.speed`). It is the same unnormalised log posterior as
:func:`bayes_gpdm.inference.gpdm_log_posterior` for the unswitched GPDM, written independently::

    K = a_rbf exp(-D² / (2 l²)) + a_lin X Xᵀ + (σ² + jitter) I,     D²_ij = |x_i - x_j|²
    log p(θ | Z) = -d/2 log|K| - ½ tr(K⁻¹ Y Yᵀ) - N d/2 log 2π
                   + Σ_j [ -½ ((θ_j - m_j) / s_j)² - log s_j - ½ log 2π ]

with ``θ = (log a_rbf, log l, log a_lin, log σ²)``, ``N`` transitions, ``d`` output columns and
log-normal priors ``θ_j ~ N(m_j, s_j²)`` (:class:`~bayes_gpdm.inference.priors.LogNormalPrior`).
``K = L Lᵀ`` by :func:`scipy.linalg.cho_factor`; ``log|K| = 2 Σ log L_ii`` and
``tr(K⁻¹ Y Yᵀ) = Σ Y ∘ K⁻¹Y`` (:func:`scipy.linalg.cho_solve`). A failed factorisation
(:class:`numpy.linalg.LinAlgError`) or any non-finite value gives ``-inf``.

The baseline is not a straw man: the pairwise squared distances ``D²`` and the linear Gram
``X Xᵀ`` do not depend on θ and are computed once, so each call only rescales them, factorises
and solves (the JAX version rebuilds the kernel from the points at every call).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import scipy.linalg
from scipy.spatial.distance import cdist

from ..dynamics.gp import DEFAULT_JITTER
from ..dynamics.kernels import GPDM_PARAMS
from ..errors import BayesGPDMError

_LOG_2PI = float(np.log(2.0 * np.pi))


class NumpyGPDMPosterior:
    """``x -> log p(θ | Z)`` in numpy/scipy for one walker: a flat ``(4,)`` vector ``x``.

    Args:
        X: inputs ``Z₋``, ``(N, latent_dim)``.
        Y: targets ``Z₊``, ``(N, d)`` (a 1-D ``Y`` is one column).
        priors: a prior per name of :data:`~bayes_gpdm.dynamics.kernels.GPDM_PARAMS`, objects
            with ``mean`` and ``sd`` (e.g. :func:`~bayes_gpdm.inference.default_priors`).
        names: order of the coordinates of ``x``, a permutation of ``GPDM_PARAMS`` (default
            sorted, the order of :func:`jax.flatten_util.ravel_pytree` on a dict and so of
            :func:`~bayes_gpdm.inference.sample_gpdm`'s ``names``).
        jitter: absolute diagonal jitter (:data:`~bayes_gpdm.dynamics.gp.DEFAULT_JITTER`).

    Raises:
        BayesGPDMError: bad shapes, names that are not a permutation of ``GPDM_PARAMS`` or a
            missing prior.
    """

    def __init__(
        self,
        X,
        Y,
        priors: Mapping,
        *,
        names: Sequence[str] | None = None,
        jitter: float = DEFAULT_JITTER,
    ):
        X = np.atleast_2d(np.asarray(X, dtype=np.float64))
        Y = np.asarray(Y, dtype=np.float64)
        if Y.ndim == 1:
            Y = Y[:, None]
        if X.ndim != 2 or Y.ndim != 2 or X.shape[0] != Y.shape[0] or X.shape[0] < 1:
            raise BayesGPDMError(
                f"expected X (N, latent_dim) and Y (N, d) with N >= 1; got {X.shape}, {Y.shape}"
            )
        names = tuple(sorted(GPDM_PARAMS) if names is None else names)
        if sorted(names) != sorted(GPDM_PARAMS):
            raise BayesGPDMError(f"names must be a permutation of {GPDM_PARAMS}; got {names}")
        missing = [n for n in names if n not in priors]
        if missing:
            raise BayesGPDMError(f"a prior is needed for every hyperparameter; missing {missing}")
        self.names = names
        self.Y = Y
        self.num_transitions, self.num_columns = Y.shape
        self.sq_dist = cdist(X, X, "sqeuclidean")  # D²_ij = |x_i - x_j|², fixed
        self.linear_gram = X @ X.T  # X Xᵀ, fixed
        self.jitter = float(jitter)
        self.prior_mean = np.array([float(priors[n].mean) for n in names])
        self.prior_sd = np.array([float(priors[n].sd) for n in names])
        self._index = {n: i for i, n in enumerate(names)}
        self._const = -0.5 * self.num_transitions * self.num_columns * _LOG_2PI

    def log_prior(self, x: np.ndarray) -> float:
        """``Σ_j -½ ((x_j - m_j)/s_j)² - log s_j - ½ log 2π``."""
        u = (x - self.prior_mean) / self.prior_sd
        return float(np.sum(-0.5 * u * u - np.log(self.prior_sd) - 0.5 * _LOG_2PI))

    def log_likelihood(self, x: np.ndarray) -> float:
        """``-d/2 log|K| - ½ tr(K⁻¹ Y Yᵀ) - N d/2 log 2π``; ``-inf`` if ``K`` is not factorable."""
        i = self._index
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            a_rbf = np.exp(x[i["log_rbf_variance"]])
            lengthscale = np.exp(x[i["log_lengthscale"]])
            a_lin = np.exp(x[i["log_linear_variance"]])
            noise = np.exp(x[i["log_noise_variance"]])
            K = a_rbf * np.exp(-0.5 * self.sq_dist / lengthscale**2) + a_lin * self.linear_gram
        K[np.diag_indices_from(K)] += noise + self.jitter  # + (σ² + jitter) I
        if not np.all(np.isfinite(K)):
            return -np.inf
        try:
            factor = scipy.linalg.cho_factor(K, lower=True, check_finite=False)  # K = L Lᵀ
        except np.linalg.LinAlgError:
            return -np.inf
        half_log_det = np.sum(np.log(np.diag(factor[0])))  # ½ log|K| = Σ log L_ii
        quad = np.sum(self.Y * scipy.linalg.cho_solve(factor, self.Y, check_finite=False))
        value = -self.num_columns * half_log_det - 0.5 * quad + self._const
        return float(value) if np.isfinite(value) else -np.inf

    def __call__(self, x) -> float:
        """The log posterior ``log p(Y | X, θ) + log p(θ)`` at the flat vector ``x``."""
        x = np.asarray(x, dtype=np.float64)
        if x.shape != (len(self.names),) or not np.all(np.isfinite(x)):
            return -np.inf
        value = self.log_likelihood(x)
        if not np.isfinite(value):
            return -np.inf
        return value + self.log_prior(x)


__all__ = ["NumpyGPDMPosterior"]
