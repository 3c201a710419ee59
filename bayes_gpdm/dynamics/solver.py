"""The linear algebra of every Gaussian process in the library, behind one small interface.

A solver is built once from a covariance matrix ``K`` (:func:`factorize`) and then answers
everything a GP needs of ``K``: ``K⁻¹ B`` (:meth:`CholeskySolver.solve`), ``L⁻¹ B``
(:meth:`~CholeskySolver.whiten`), ``½ log|K|`` (:meth:`~CholeskySolver.half_log_det`) and the
Gaussian log density of target columns (:meth:`~CholeskySolver.log_normal`). The likelihood,
the predictive and its conditioning (:mod:`bayes_gpdm.dynamics.gp`), the consistent simulation
(:mod:`bayes_gpdm.predictive.simulate`), leave-one-out (:mod:`bayes_gpdm.inference.comparison`)
and the benchmarks factorise through :func:`factorize`; the classifier's Laplace factors
(:mod:`bayes_gpdm.switching.classifier`), positive definite by construction, through
:func:`factorize_definite`.

One failure policy. A factorisation fails when ``K`` is not numerically positive definite or not
finite. The solver then holds the identity in place of ``L`` (everything computed from it stays
finite, so no NaN reaches a gradient through an unselected branch) and ``ok = False``:
:meth:`~CholeskySolver.log_normal` is ``-inf``, and a predictive built on it must carry the flag
(:class:`bayes_gpdm.dynamics.gp.GPPosterior` keeps ``ok``; simulated paths become NaN, which the
experiment counts as diverged draws, with every other metric missing). Never a silent number.

Two solvers. :class:`CholeskySolver` (:func:`factorize`) is the exact one, ``O(N³)``.
:class:`FITCSolver` (:func:`factorize_fitc`) is the inducing-point one, ``O(N M²)``: it
factorises the FITC covariance ``C = Q + diag(K - Q) + σ² I`` of ``M`` inducing inputs and
answers :meth:`~FITCSolver.solve`, :meth:`~FITCSolver.half_log_det`,
:meth:`~FITCSolver.log_normal` and ``ok`` the same way, with the same failure policy. It has no
``whiten`` or ``inverse_factor``: ``C`` has no cheap ``N × N`` triangular factor, and the callers
that need one (the exact consistent simulation, exact LOO) keep the Cholesky solver.

>>> import jax.numpy as jnp
>>> s = factorize(jnp.array([[4.0, 2.0], [2.0, 3.0]]))
>>> bool(s.ok), round(float(2 * s.half_log_det()), 12)  # log|K| = log 8
(True, 2.07944154168)
>>> bool(factorize(jnp.array([[1.0, 2.0], [2.0, 1.0]])).ok)  # indefinite
False
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.linalg import cho_solve, solve_triangular

LOG_2PI = float(np.log(2.0 * np.pi))


@jax.custom_jvp
def safe_cholesky(K: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Lower Cholesky factor of ``K`` that is always finite, and whether it succeeded.

    ``K = L Lᵀ``. When the factorisation fails JAX returns NaNs; here ``L`` is the identity and
    ``ok`` is ``False`` (see the module docstring).

    The derivative is the usual one, ``dL = L Φ(L⁻¹ dK L⁻ᵀ)`` with ``Φ`` the lower triangle with
    halved diagonal (the input is symmetrised, as :func:`jax.numpy.linalg.cholesky` does), and
    zero where the factorisation failed.

    Args:
        K: symmetric ``(n, n)`` matrix.

    Returns:
        ``(L, ok)``: ``L (n, n)`` lower triangular, ``ok`` a boolean scalar.
    """
    L = jnp.linalg.cholesky(K)
    ok = jnp.all(jnp.isfinite(L))
    return jnp.where(ok, L, jnp.eye(K.shape[-1], dtype=L.dtype)), ok


@safe_cholesky.defjvp
def _safe_cholesky_jvp(primals, tangents):
    (K,), (dK,) = primals, tangents
    L, ok = safe_cholesky(K)
    dK = 0.5 * (dK + dK.T)  # the primal factorises the symmetrised input
    S = solve_triangular(L, dK, lower=True)  # L⁻¹ dK
    S = solve_triangular(L, S.T, lower=True)  # L⁻¹ (L⁻¹ dK)ᵀ = L⁻¹ dK L⁻ᵀ (dK symmetric)
    phi = jnp.tril(S) - 0.5 * jnp.diag(jnp.diag(S))  # Φ(S): L⁻¹ dL is lower triangular
    dL = jnp.where(ok, L @ phi, 0.0)
    return (L, ok), (dL, np.zeros((), dtype=jax.dtypes.float0))


class CholeskySolver(NamedTuple):
    """``K = L Lᵀ``, factorised once (a pytree; build it with :func:`factorize`).

    Attributes:
        L: lower factor ``(n, n)`` (the identity where the factorisation failed).
        ok: the factorisation succeeded (boolean scalar).
    """

    L: jax.Array
    ok: jax.Array

    def solve(self, B: jax.Array) -> jax.Array:
        """``K⁻¹ B``."""
        return cho_solve((self.L, True), B)

    def whiten(self, B: jax.Array) -> jax.Array:
        """``L⁻¹ B``."""
        return solve_triangular(self.L, B, lower=True)

    def inverse_factor(self) -> jax.Array:
        """``L⁻¹`` (``(n, n)``, lower triangular)."""
        return self.whiten(jnp.eye(self.L.shape[0], dtype=self.L.dtype))

    def half_log_det(self) -> jax.Array:
        """``½ log|K| = Σ_i log L_ii``."""
        return jnp.sum(jnp.log(jnp.diag(self.L)))

    def log_normal(self, Y: jax.Array) -> jax.Array:
        """``Σ_j log N(Y[:, j] | 0, K) = -d/2 log|K| - ½ ||L⁻¹ Y||²_F - n d/2 log 2π``.

        ``-inf`` when the factorisation failed or the value is not finite (never NaN).
        """
        Y = Y[:, None] if Y.ndim == 1 else Y
        n, d = Y.shape
        A = self.whiten(Y)  # L⁻¹ Y
        value = -d * self.half_log_det() - 0.5 * jnp.sum(A * A) - 0.5 * n * d * LOG_2PI
        return jnp.where(self.ok & jnp.isfinite(value), value, -jnp.inf)


def factorize(K: jax.Array) -> CholeskySolver:
    """Factorise a symmetric covariance ``K`` (see the module docstring for failures).

    Its derivative is finite (zero) where the factorisation fails, so a sampler or optimiser
    that differentiates a log density through it sees ``-inf`` and never a NaN gradient.
    """
    return CholeskySolver(*safe_cholesky(K))


def factorize_definite(K: jax.Array) -> CholeskySolver:
    """Factorise a matrix that is positive definite by construction, e.g. the Laplace
    approximation's ``B = I + W^½ K W^½`` (eigenvalues ≥ 1).

    The same failure flag as :func:`factorize`, with JAX's own Cholesky derivative (the one the
    classifier's implicit gradients are tested with); a failure can only come from non-finite
    input, and then the derivative is not guarded.
    """
    L = jnp.linalg.cholesky(K)
    ok = jnp.all(jnp.isfinite(L))
    return CholeskySolver(jnp.where(ok, L, jnp.eye(K.shape[-1], dtype=L.dtype)), ok)


class FITCSolver(NamedTuple):
    """The FITC covariance ``C = Q + Λ`` of ``N`` training inputs, factorised in ``O(N M²)``.

    FITC (Snelson & Ghahramani 2006; "fully independent training conditional" in
    Quiñonero-Candela & Rasmussen 2005). With ``M`` inducing inputs ``U``::

        K_UU = k(U, U) + j_U I = L_U L_Uᵀ,       V = L_U⁻¹ k(U, X)            (M, N)
        Q    = k(X, U) K_UU⁻¹ k(U, X) = Vᵀ V,    λ_i = k(x_i, x_i) - Q_ii + noise + jitter
        C    = Q + diag(λ)                                                   (N, N)

    Woodbury with ``A = I_M + V Λ⁻¹ Vᵀ = L_A L_Aᵀ`` (an ``M × M`` Cholesky)::

        C⁻¹ B   = Λ⁻¹ B - Λ⁻¹ Vᵀ A⁻¹ V Λ⁻¹ B
        log|C|  = Σ_i log λ_i + 2 Σ_m log (L_A)_mm
        Bᵀ C⁻¹ B = Bᵀ Λ⁻¹ B - ||L_A⁻¹ V Λ⁻¹ B||²

    For each θ, ``C`` is a covariance matrix (``Q`` positive semi-definite, ``λ > 0``), so
    ``N(Y[:, j] | 0, C)`` is a **proper Gaussian density of the targets**: the likelihood of a
    well-defined generative model (the GP prior with the FITC conditional), and hence a valid
    MCMC target ``p(θ | Z) ∝ p(θ) N(Y | 0, C_θ)``. Titsias' variational bound (VFE,
    ``log N(Y | 0, Q + σ² I) - tr(K - Q) / (2σ²)``) was not chosen: it is a lower bound on the
    exact log likelihood, not the density of ``Y`` under any model (its ``exp`` does not
    integrate to one over ``Y``), so a posterior built on it is not the posterior of a model.

    With ``U = X`` (and ``j_U → 0``) ``Q = K``, ``diag(K - Q) = 0`` and FITC is the exact GP.

    Attributes:
        V: ``L_U⁻¹ k(U, X)``, ``(M, N)``.
        lam: ``λ``, the diagonal of ``Λ``, ``(N,)`` (ones where the factorisation failed).
        LA: lower factor of ``A`` ``(M, M)`` (the identity where it failed).
        LU: lower factor of ``K_UU`` ``(M, M)`` (the identity where it failed).
        ok: both factorisations succeeded and ``λ`` is finite and positive (boolean scalar).
    """

    V: jax.Array
    lam: jax.Array
    LA: jax.Array
    LU: jax.Array
    ok: jax.Array

    def _whiten_inducing(self, B: jax.Array) -> jax.Array:
        """``L_A⁻¹ V Λ⁻¹ B``, ``(M, ...)``."""
        return solve_triangular(self.LA, self.V @ (B / self._lam_b(B)), lower=True)

    def _lam_b(self, B: jax.Array) -> jax.Array:
        return self.lam if B.ndim == 1 else self.lam[:, None]

    def solve(self, B: jax.Array) -> jax.Array:
        """``C⁻¹ B = Λ⁻¹ B - Λ⁻¹ Vᵀ A⁻¹ V Λ⁻¹ B``."""
        W = solve_triangular(self.LA.T, self._whiten_inducing(B), lower=False)  # A⁻¹ V Λ⁻¹ B
        return (B - self.V.T @ W) / self._lam_b(B)

    def half_log_det(self) -> jax.Array:
        """``½ log|C| = ½ Σ_i log λ_i + Σ_m log (L_A)_mm``."""
        return 0.5 * jnp.sum(jnp.log(self.lam)) + jnp.sum(jnp.log(jnp.diag(self.LA)))

    def log_normal(self, Y: jax.Array) -> jax.Array:
        """``Σ_j log N(Y[:, j] | 0, C) = -d/2 log|C| - ½ tr(Yᵀ C⁻¹ Y) - n d/2 log 2π``.

        ``tr(Yᵀ C⁻¹ Y) = Σ Y² / λ - ||L_A⁻¹ V Λ⁻¹ Y||²_F``. ``-inf`` when a factorisation
        failed or the value is not finite (never NaN).
        """
        Y = Y[:, None] if Y.ndim == 1 else Y
        n, d = Y.shape
        G = self._whiten_inducing(Y)  # L_A⁻¹ V Λ⁻¹ Y
        quad = jnp.sum(Y * Y / self.lam[:, None]) - jnp.sum(G * G)
        value = -d * self.half_log_det() - 0.5 * quad - 0.5 * n * d * LOG_2PI
        return jnp.where(self.ok & jnp.isfinite(value), value, -jnp.inf)

    def inverse_diag(self) -> jax.Array:
        """``[C⁻¹]_ii = 1/λ_i - ||L_A⁻¹ V_i||² / λ_i²`` (``V_i``: column ``i`` of ``V``)."""
        H = solve_triangular(self.LA, self.V / self.lam, lower=True)  # L_A⁻¹ V Λ⁻¹
        return 1.0 / self.lam - jnp.sum(H * H, axis=0)

    def inducing_weights(self, Kus: jax.Array) -> jax.Array:
        """``w = L_U⁻¹ k(U, z)`` of test inputs (``Kus = k(U, z)``, ``(M, num_test)``)."""
        return solve_triangular(self.LU, Kus, lower=True)

    def explained_variance(self, W: jax.Array) -> jax.Array:
        """``Q_zX C⁻¹ Q_Xz = ||w||² - ||L_A⁻¹ w||²`` per test column of ``W = L_U⁻¹ k(U, z)``.

        (``V C⁻¹ Vᵀ = I - A⁻¹``, from the Woodbury form of ``C⁻¹`` with ``A - I = V Λ⁻¹ Vᵀ``.)
        """
        H = solve_triangular(self.LA, W, lower=True)
        return jnp.sum(W * W, axis=0) - jnp.sum(H * H, axis=0)


def factorize_fitc(
    Kuu: jax.Array, Kux: jax.Array, kxx_diag: jax.Array, noise: jax.Array
) -> FITCSolver:
    """Factorise the FITC covariance ``C = Q + diag(k_xx - Q_xx) + noise`` (:class:`FITCSolver`).

    ``O(N M²)``: two ``M × M`` Cholesky factorisations (:func:`safe_cholesky`) and two
    ``M × M × N`` matrix products (``V`` and ``V Λ⁻¹ Vᵀ``). ``diag(K - Q)`` is clipped at zero
    (rounding can make it slightly negative at inputs close to an inducing input). On failure
    (``K_UU`` or ``A`` not positive definite, or ``λ`` not finite and positive) ``ok`` is
    ``False``, the factors are finite stand-ins (identities, ``λ = 1``), so ``log_normal`` is
    ``-inf`` with a finite (zero) gradient, as for :func:`factorize`.

    Args:
        Kuu: ``k(U, U) + j_U I``, ``(M, M)``, the inducing jitter already added.
        Kux: ``k(U, X)``, ``(M, N)``.
        kxx_diag: ``k(x_i, x_i)`` without noise, ``(N,)``.
        noise: the variance added to every training point (kernel noise + jitter), a scalar.

    Returns:
        The :class:`FITCSolver`.
    """
    LU, ok_u = safe_cholesky(Kuu)
    # V = L_U⁻¹ k(U, X) as the product with the M × M inverse: one GEMM, measured 1.7x faster
    # than the triangular solve with N right-hand sides (N = 1806, M = 64, 32 walkers vmapped)
    V = solve_triangular(LU, jnp.eye(LU.shape[0], dtype=LU.dtype), lower=True) @ Kux
    lam = jnp.maximum(kxx_diag - jnp.sum(V * V, axis=0), 0.0) + noise  # diag(K - Q) + σ²
    ok_lam = jnp.all(jnp.isfinite(lam) & (lam > 0))
    lam = jnp.where(ok_lam, lam, 1.0)  # a finite stand-in: no NaN reaches a gradient
    Vs = V / jnp.sqrt(lam)  # V Λ^-½
    LA, ok_a = safe_cholesky(jnp.eye(V.shape[0], dtype=V.dtype) + Vs @ Vs.T)
    return FITCSolver(V, lam, LA, LU, ok_u & ok_lam & ok_a)
