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

The dense Cholesky solver is the one here; another solver (e.g. inducing points) provides the
same methods and a ``factorize``-like constructor, and callers do not change.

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
