"""Scaled conjugate gradients (Møller 1993), the optimiser of the original GPDM code.

M. F. Møller, "A scaled conjugate gradient algorithm for fast supervised learning",
Neural Networks 6 (1993) 525-533. The loop follows the paper in the form of Netlab's ``scg.m``
(Nabney), which the GPDM and GP-LVM MATLAB code used:

* a conjugate direction ``p_k`` (Polak-Ribière ``β``, restarted to ``-g`` every ``n`` successes);
* the curvature along ``p_k`` from one extra gradient, ``s_k = (g(x + σ p) - g(x)) / σ`` with
  ``σ = σ₀ / |p|``, so ``δ_k = p·s_k ≈ pᵀ H p``;
* a Levenberg-Marquardt scale ``λ`` making ``δ_k + λ|p|²`` positive, step
  ``α = -μ / (δ + λ|p|²)`` with ``μ = p·g``;
* the comparison ratio ``Δ = 2 (f(x + α p) - f(x)) / (α μ)``: the step is taken if ``Δ >= 0``,
  ``λ`` is multiplied by 4 if ``Δ < 1/4`` and halved if ``Δ > 3/4``.

Netlab's handling of a non-positive ``δ`` is used (``δ ← λ|p|²``, ``λ ← λ - δ_old/|p|²``) rather
than the paper's step 3; both make the denominator positive. Differences from Netlab, for robust
use on log-densities: a non-finite value or gradient at a trial point counts as a failed step
(``Δ = -∞``, so ``λ`` grows), never as a result; a non-finite curvature probe falls back to
``δ = 0``; the value and gradient come from one call; there is a gradient-norm test.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np


class OptimizeResult(NamedTuple):
    """Result of :func:`scg`.

    Attributes:
        x: the final point ``(n,)`` (always one where the objective was finite).
        fun: the objective there.
        grad: its gradient ``(n,)``.
        nit: iterations done.
        nfev: calls of ``fun_and_grad``.
        success: a convergence test was met (not the iteration limit or a stalled ``λ``).
        message: which test stopped the loop.
    """

    x: np.ndarray
    fun: float
    grad: np.ndarray
    nit: int
    nfev: int
    success: bool
    message: str


_LAMBDA_MIN = 1e-15
_LAMBDA_MAX = 1e100


def scg(
    fun_and_grad: Callable[[np.ndarray], tuple[float, np.ndarray]],
    x0: np.ndarray,
    *,
    max_iter: int = 1000,
    gtol: float = 1e-6,
    ftol: float = 1e-10,
    xtol: float = 1e-10,
    sigma0: float = 1e-4,
    lambda0: float = 1.0,
) -> OptimizeResult:
    """Minimise ``f`` by scaled conjugate gradients.

    Stops (successfully) when ``max|g| <= gtol``, or when an accepted step has
    ``max|α p| < xtol`` **and** ``|f_new - f_old| < ftol`` (Netlab's test; ``ftol`` is absolute),
    or when the gradient is exactly zero. Stops unsuccessfully after ``max_iter`` iterations, or
    when no step reduces ``f``: ``λ`` reached ``1e100`` or a rejected step no longer changes
    ``x`` in floating point (the rounding limit of ``f``; tighten ``xtol`` and ``ftol`` only so far
    as rounding of ``f`` allows).

    Args:
        fun_and_grad: ``x (n,) -> (f(x), ∇f(x))``; may return a non-finite value where ``f`` is
            undefined (e.g. ``+inf`` for a failed Cholesky).
        x0: starting point ``(n,)``, where ``f`` must be finite.
        max_iter: maximum number of iterations (one trial step each).
        gtol: tolerance on the largest absolute gradient component.
        ftol: absolute tolerance on the change of ``f`` (with ``xtol``).
        xtol: tolerance on the largest absolute step component (with ``ftol``).
        sigma0: ``σ₀`` of the finite-difference curvature probe ``σ = σ₀ / |p|``.
        lambda0: initial scale ``λ₁``.

    Returns:
        An :class:`OptimizeResult`.

    Raises:
        ValueError: ``x0`` is not 1-D, or ``f`` or its gradient is not finite at ``x0``.

    A quadratic ``f(x) = xᵀAx/2 - bᵀx``, minimised at ``A⁻¹b``:

    >>> import numpy as np
    >>> A, b = np.array([[3.0, 1.0], [1.0, 2.0]]), np.array([1.0, -1.0])
    >>> res = scg(lambda x: (0.5 * x @ A @ x - b @ x, A @ x - b), np.zeros(2))
    >>> res.success, np.round(res.x, 6).tolist(), round(res.fun, 6)
    (True, [0.6, -0.8], -0.7)
    """
    x = np.array(x0, dtype=np.float64)
    if x.ndim != 1:
        raise ValueError(f"x0 must be 1-D, got shape {x.shape}")
    n = x.size
    nfev = 0

    def evaluate(z):
        """``(f, g)``, with ``f = +inf`` where the value or the gradient is not finite."""
        nonlocal nfev
        nfev += 1
        f, g = fun_and_grad(z)
        f = float(f)
        g = np.asarray(g, dtype=np.float64).reshape(n)
        if not (np.isfinite(f) and np.all(np.isfinite(g))):
            return np.inf, g
        return f, g

    f_old, g_new = evaluate(x)
    if not np.isfinite(f_old):
        raise ValueError("the objective or its gradient is not finite at x0")

    def result(nit, success, message):
        return OptimizeResult(x, f_old, g_new, nit, nfev, success, message)

    p = -g_new  # search direction p_1 = r_1 = -g_1
    lam = lambda0  # λ
    success = True
    num_success = 0
    mu = kappa = delta = 0.0
    for it in range(1, max_iter + 1):
        if np.max(np.abs(g_new)) <= gtol:
            return result(it - 1, True, "gradient below gtol")
        if success:
            mu = p @ g_new  # μ = p·g (Netlab's sign: < 0 for a descent direction)
            if mu >= 0:  # not a descent direction: restart along -g
                p = -g_new
                mu = p @ g_new
            kappa = p @ p  # |p|²
            if kappa == 0.0:
                return result(it - 1, True, "gradient is zero")
            sigma = sigma0 / np.sqrt(kappa)  # σ = σ₀ / |p|
            f_plus, g_plus = evaluate(x + sigma * p)
            # δ = p·s, s = (g(x + σp) - g(x)) / σ ≈ H p; no curvature information if non-finite
            delta = p @ (g_plus - g_new) / sigma if np.isfinite(f_plus) else 0.0
        # scale the curvature: δ + λ|p|² must be positive
        denom = delta + lam * kappa
        if denom <= 0:
            denom = lam * kappa
            lam = lam - delta / kappa
        alpha = -mu / denom  # step size α = -μ / (δ + λ|p|²)
        step = alpha * p
        x_old, x_new = x, x + step
        f_new, g_cand = evaluate(x_new)
        # comparison parameter Δ = 2 (f(x + αp) - f(x)) / (α μ); failure if f is undefined
        ratio = 2.0 * (f_new - f_old) / (alpha * mu) if np.isfinite(f_new) else -np.inf
        success = bool(ratio >= 0)
        if success:
            num_success += 1
            x = x_new
            f_change = abs(f_new - f_old)
            f_old, g_old, g_new = f_new, g_new, g_cand
            if np.max(np.abs(step)) < xtol and f_change < ftol:
                return result(it, True, "step below xtol and change of f below ftol")
            if not np.any(g_new):
                return result(it, True, "gradient is zero")
        if ratio < 0.25:
            lam = min(4.0 * lam, _LAMBDA_MAX)
        if ratio > 0.75:
            lam = max(0.5 * lam, _LAMBDA_MIN)
        if lam >= _LAMBDA_MAX:
            return result(it, False, "lambda reached its maximum: no step decreases f")
        if np.array_equal(x_new, x_old):
            return result(it, False, "the step is below the resolution of x: no step decreases f")
        if num_success == n:  # restart every n successful steps
            p = -g_new
            num_success = 0
        elif success:
            beta = (g_old - g_new) @ g_new / mu  # Polak-Ribière β = (|r₊|² - r₊·r) / (p·r)
            p = beta * p - g_new  # p₊ = r₊ + β p
    return result(max_iter, False, "maximum number of iterations reached")
