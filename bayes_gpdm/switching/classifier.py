r"""GP classifier of the contact state from the latent position: Laplace approximation.

Maps latent points ``z`` (``(latent_dim,)``) to discrete states ``s in {0..num_states-1}``
(contact states such as left / right / both / none), following Rasmussen & Williams (2006),
*Gaussian Processes for Machine Learning* (R&W), chapters 3 and 5.

Notation (R&W symbol -> code name; shapes use ``n = num_points``, ``C`` = number of latent
functions, ``k`` = number of kernels)::

    X, x*            Z (n, latent_dim), Zstar (n*, latent_dim)
    y                Y (C, n): one-hot class indicators (softmax), or t in {0,1} (logistic, C=1)
    f, f^            f, f_hat (C, n): latent function values, their posterior mode
    K                K (k, n, n): prior covariance, one block per class (k = C) or shared (k = 1)
    pi               pi (C, n): sigmoid(f) (logistic) or softmax over classes (softmax)
    W                W = -grad grad log p(y|f): diag(pi (1 - pi)) or diag(pi) - Pi Pi^T
    a                alpha (C, n) = K^{-1} f^ = grad log p(y|f^)      (R&W 3.17, 3.35)
    B                I + W^1/2 K W^1/2
    P                (K + W^{-1})^{-1} = W^1/2 B^{-1} W^1/2 (well defined for singular W)
    theta            {"log_variance": (k,), "log_lengthscale": (k,)} of the RBF kernel
    log q(y|X,theta) approximate log marginal likelihood                  (R&W 3.32, 3.44)

Likelihoods:

* two states present: one latent function with the logistic likelihood
  ``p(y=1|f) = sigmoid(f)`` (R&W Algorithms 3.1, 3.2, 5.1). Internal class 1 is the larger state
  label, so the class logits are ``(0, f)``. ``force_multiclass=True`` uses the softmax instead.
* three or more states present: ``C`` latent functions with the softmax likelihood
  ``p(y=c|f) = exp(f_c) / sum_c' exp(f_c')`` (R&W Algorithms 3.3, 3.4, 5.2), all classes sharing
  one RBF hyperparameter set by default (``per_class=True``: one set per class).
* one state present: a constant classifier that always returns that state.

States absent from the training data (count 0) are **dropped with a mapping**: the model is built
over the ``C_eff`` present states, ``GPClassifier.present`` maps internal class ``c`` to its state
label, predicted probabilities of absent states are exactly 0 and their mean logits ``-inf`` (a
walking clip without a flight phase never predicts "none").

Choices:

* Gradients of log q: implicit differentiation at the mode, exact up to the Newton tolerance,
  not differentiation through the Newton iterations. The mode ``alpha^(K)`` is the root of
  ``G(alpha, K) = alpha - grad log p(y|K alpha) = 0``, so (implicit function theorem,
  ``dG/dalpha = I + W K``) a cotangent ``g`` of ``alpha^`` pulls back to
  ``K_bar = -(P g) alpha^T``; the partial derivatives at fixed ``alpha`` (the explicit terms and
  the dependence of ``log|B|`` on ``W(f^)``) are ordinary autodiff. This is R&W Algorithms
  5.1 / 5.2 (eq. 5.21-5.24) by the chain rule; the binary case is tested against
  scikit-learn's implementation of Algorithm 5.1. Mode search, partial derivatives and the
  mode term run as three separate XLA executables (see the comment above ``_mode_theta``).
* Mode finding: Newton's method in the ``alpha`` parameterisation (``f = K alpha``, so ``K^{-1}``
  is never formed) inside ``lax.while_loop``, with step halving as a safeguard whenever a full
  step would lower ``Psi`` (``Psi`` is concave, so full steps are the rule), stopping when a step
  changes ``f`` by at most ``tol * (1 + max|f|)`` or after ``max_iter`` steps.
* Predictive probabilities (R&W 3.25, Algorithm 3.4) average the softmax of the class logits over
  the Gaussian of ``f*``; by default with a deterministic tensor Gauss-Hermite rule over the
  ``C_eff - 1`` logit differences ``f*_c - f*_0`` (the softmax depends only on those, so this is
  exact for the same integral in one dimension less). Alternatives: ``"mc"`` (R&W Algorithm 3.4,
  Monte Carlo with an explicit ``key``), ``"mean"`` (softmax of the predictive mean, the fast path
  of :func:`state_logits_mean`), and for the logistic model ``"probit"`` (MacKay 1992,
  ``sigmoid(kappa mean)``, ``kappa = (1 + pi var / 8)^{-1/2}``) and ``"erf"`` (Williams & Barber
  1998: the logistic as a combination of five probits; scikit-learn's method).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize
from jax.scipy.linalg import cho_solve, solve_triangular

from ..config import require_float64
from ..dynamics.kernels import RBF
from ..dynamics.solver import factorize_definite
from ..errors import BayesGPDMError

#: Names of the classifier's log hyperparameters (natural logs of the RBF variance, lengthscale).
THETA_KEYS = ("log_variance", "log_lengthscale")

_MAX_HALVINGS = 30
_ACCEPT_SLACK = 1e-10
_LOG_VARIANCE_BOUNDS = (np.log(1e-2), np.log(1e3))
_LOG_LENGTHSCALE_FACTORS = (1e-2, 1e2)  # bounds relative to the data-driven lengthscale
_QUADRATURE_NODES = 1000  # default budget of Gauss-Hermite nodes per test point
_MAP_BATCH = 128


class ClassifierError(BayesGPDMError, ValueError):
    """Bad input to the GP classifier (shapes, state labels, options)."""


# --------------------------------------------------------------------------------------------
# Kernels
# --------------------------------------------------------------------------------------------


def _rbf_cross(theta: dict, X1: jax.Array, X2: jax.Array) -> jax.Array:
    """Cross-covariances ``(k, n1, n2)``, one per kernel of ``theta``."""
    return jax.vmap(lambda lv, ll: RBF(jnp.exp(lv), jnp.exp(ll))(X1, X2))(
        theta["log_variance"], theta["log_lengthscale"]
    )


def _rbf_diag(theta: dict, X: jax.Array) -> jax.Array:
    """Prior variances ``k(x, x)``, ``(k, n)``."""
    return jax.vmap(lambda lv, ll: RBF(jnp.exp(lv), jnp.exp(ll)).diag(X))(
        theta["log_variance"], theta["log_lengthscale"]
    )


def _gram(theta: dict, Z: jax.Array, jitter) -> jax.Array:
    """Training covariances ``K = k(Z, Z) + jitter I``, ``(k, n, n)``."""
    K = _rbf_cross(theta, Z, Z)
    return K + jitter * jnp.eye(Z.shape[0], dtype=K.dtype)


def _matvec(K: jax.Array, v: jax.Array) -> jax.Array:
    """Block-diagonal product ``K v``: ``K (k, n, n)``, ``v (C, n)`` with ``k in {1, C}``."""
    return (K @ v[..., None])[..., 0]


# --------------------------------------------------------------------------------------------
# Likelihoods: the pieces of Newton's method and of the predictions for each model
# --------------------------------------------------------------------------------------------


class _LogisticFactors(NamedTuple):
    pi: jax.Array  # (1, n) sigmoid(f)
    sqrt_w: jax.Array  # (1, n) W^1/2
    chol_b: jax.Array  # (n, n) L = cholesky(B), B = I + W^1/2 K W^1/2
    half_logdet_b: jax.Array  # 1/2 log|B| = sum log diag L


class _SoftmaxFactors(NamedTuple):
    pi: jax.Array  # (C, n) softmax over classes
    E: jax.Array  # (C, n, n) E_c = D_c^1/2 B_c^{-1} D_c^1/2 = (K_c + D_c^{-1})^{-1}
    chol_m: jax.Array  # (n, n) M = cholesky(sum_c E_c)
    half_logdet_b: jax.Array  # 1/2 log|I + W^1/2 K W^1/2|


class _Logistic:
    """Logistic likelihood, one latent function: ``log p(y|f) = sum_i log sigmoid(y_i f_i)``.

    Targets ``t = (y + 1) / 2 in {0, 1}`` of shape ``(1, n)``. R&W Table 3.1 / eq. 3.15:
    ``grad log p = t - pi``, ``W = pi (1 - pi)``.
    """

    name = "logistic"

    @staticmethod
    def log_lik(f, Y):
        # log sigmoid(f) = f - softplus(f), log sigmoid(-f) = -softplus(f)
        return jnp.sum(Y * f - jax.nn.softplus(f))

    @staticmethod
    def grad(f, Y):
        return Y - jax.nn.sigmoid(f)

    @staticmethod
    def factors(K, f) -> _LogisticFactors:
        # R&W Algorithm 3.1 lines 4-5
        pi = jax.nn.sigmoid(f)
        sqrt_w = jnp.sqrt(pi * (1.0 - pi))
        s = sqrt_w[0]
        B = jnp.eye(s.shape[0], dtype=f.dtype) + s[:, None] * K[0] * s[None, :]
        solver = factorize_definite(B)  # B = I + W^1/2 K W^1/2: eigenvalues >= 1
        return _LogisticFactors(pi, sqrt_w, solver.L, solver.half_log_det())

    @staticmethod
    def apply_w(fac: _LogisticFactors, v):
        return fac.sqrt_w**2 * v

    @staticmethod
    def apply_p(fac: _LogisticFactors, v):
        """``P v = W^1/2 B^{-1} W^1/2 v`` (R&W Algorithm 3.1 line 7)."""
        return fac.sqrt_w * cho_solve((fac.chol_b, True), (fac.sqrt_w * v)[0])[None, :]

    @staticmethod
    def predictive_cov(fac: _LogisticFactors, Ks, kss):
        """``V[f*] = k(x*, x*) - v^T v``, ``v = L^{-1} W^1/2 k*`` (R&W Algorithm 3.2 lines 5-6)."""
        v = solve_triangular(fac.chol_b, fac.sqrt_w[0][:, None] * Ks[0], lower=True)
        return (kss[0] - jnp.sum(v * v, axis=0))[:, None, None]


class _Softmax:
    """Softmax likelihood, ``C`` latent functions (R&W eq. 3.34-3.38).

    ``log p(y|f) = y^T f - sum_i log sum_c exp(f_i^c)``, ``grad log p = y - pi``,
    ``W = D - Pi Pi^T`` with ``D = diag(pi)`` and ``Pi`` the vertical stack of ``diag(pi_c)``.
    Targets are one-hot, ``(C, n)``.
    """

    name = "softmax"

    @staticmethod
    def log_lik(f, Y):
        return jnp.sum(Y * f) - jnp.sum(jax.nn.logsumexp(f, axis=0))

    @staticmethod
    def grad(f, Y):
        return Y - jax.nn.softmax(f, axis=0)

    @staticmethod
    def factors(K, f) -> _SoftmaxFactors:
        # R&W Algorithm 3.3 lines 5-8
        pi = jax.nn.softmax(f, axis=0)
        sd = jnp.sqrt(pi)  # D_c^1/2
        n = f.shape[1]
        eye = jnp.eye(n, dtype=f.dtype)
        B = eye + sd[:, :, None] * K * sd[:, None, :]  # (C, n, n); K broadcasts when shared
        L = jax.vmap(factorize_definite)(B).L
        V = jax.vmap(lambda Lc, s: solve_triangular(Lc, jnp.diag(s), lower=True))(L, sd)
        E = jnp.einsum("cki,ckj->cij", V, V)  # D^1/2 L^-T L^-1 D^1/2
        M = factorize_definite(jnp.sum(E, axis=0)).L
        # log|I + W^1/2 K W^1/2| = sum_c log|B_c| + log|sum_c E_c|: with A = I + K D (block
        # diagonal), |A - K Pi Pi^T| = |A| |I - sum_c E_c K_c D_c| and E_c K_c D_c = D_c - E_c,
        # sum_c D_c = I.
        half = jnp.sum(jnp.log(jnp.diagonal(L, axis1=1, axis2=2))) + jnp.sum(jnp.log(jnp.diag(M)))
        return _SoftmaxFactors(pi, E, M, half)

    @staticmethod
    def apply_w(fac: _SoftmaxFactors, v):
        """``(D - Pi Pi^T) v``, applied point by point."""
        return fac.pi * v - fac.pi * jnp.sum(fac.pi * v, axis=0, keepdims=True)

    @staticmethod
    def apply_p(fac: _SoftmaxFactors, v):
        """``P v = (E - E R (R^T E R)^{-1} R^T E) v`` with ``R`` the stack of ``C`` identities.

        R&W Algorithm 3.3 lines 10-11 (``c = E K b``, ``a = b - c + E R M^-T M^-1 R^T c``
        is ``a = b - P K b``).
        """
        Ev = jnp.einsum("cij,cj->ci", fac.E, v)
        s = cho_solve((fac.chol_m, True), jnp.sum(Ev, axis=0))
        return Ev - jnp.einsum("cij,j->ci", fac.E, s)

    @staticmethod
    def predictive_cov(fac: _SoftmaxFactors, Ks, kss):
        """``Sigma* = diag(k(x*, x*)) - Q*^T P Q*`` per test point (R&W eq. 3.43, Alg. 3.4).

        ``Sigma*_cc' = delta_cc' (k_c(x*, x*) - b_c^T k*_c) + b_c^T (M M^T)^{-1} b_c'`` with
        ``b_c = E_c k*_c``; returns ``(n*, C, C)``.
        """
        C = fac.pi.shape[0]
        Kc = jnp.broadcast_to(Ks, (C,) + Ks.shape[1:])  # (C, n, n*)
        b = fac.E @ Kc
        diag = jnp.broadcast_to(kss, (C, Ks.shape[2])) - jnp.sum(b * Kc, axis=1)  # (C, n*)
        G = jax.vmap(lambda bc: solve_triangular(fac.chol_m, bc, lower=True))(b)
        cross = jnp.einsum("cij,dij->jcd", G, G)
        return cross + jax.vmap(jnp.diag)(diag.T)


LIKELIHOODS = {"logistic": _Logistic(), "softmax": _Softmax()}


# --------------------------------------------------------------------------------------------
# Newton's method for the mode (R&W Algorithms 3.1 and 3.3) and its implicit derivative
# --------------------------------------------------------------------------------------------


class LaplaceMode(NamedTuple):
    """Posterior mode of the Laplace approximation.

    Attributes:
        f: mode ``f^``, ``(C, n)`` (``C = 1`` for the logistic model).
        alpha: ``K^{-1} f^ = grad log p(y|f^)``, ``(C, n)``.
        psi: ``Psi(f^) = log p(y|f^) - 1/2 f^T K^{-1} f^`` (R&W eq. 3.12).
        num_iter: Newton steps taken.
        converged: whether the Newton step became negligible within ``max_iter`` steps.

    """

    f: jax.Array
    alpha: jax.Array
    psi: jax.Array
    num_iter: jax.Array
    converged: jax.Array


def _psi(lik, K, a, Y):
    """``Psi = -1/2 a^T f + log p(y|f)`` with ``f = K a`` (R&W Algorithm 3.1 line 10)."""
    f = _matvec(K, a)
    return -0.5 * jnp.sum(a * f) + lik.log_lik(f, Y)


def _newton_step(lik, K, a, Y):
    """Full Newton step in ``a``: ``b = W f + grad log p``, ``a_new = b - P K b`` (R&W 3.18)."""
    f = _matvec(K, a)
    fac = lik.factors(K, f)
    b = lik.apply_w(fac, f) + lik.grad(f, Y)  # Alg. 3.1 line 6 / Alg. 3.3 line 9
    return b - lik.apply_p(fac, _matvec(K, b)) - a


def _newton(lik, K, Y, max_iter, tol) -> LaplaceMode:
    """Maximise ``Psi`` by Newton's method with step halving, from ``f = 0``.

    A step ``a -> a + s d`` (``s = 1, 1/2, 1/4, ...``) is accepted when ``Psi`` does not fall by
    more than a rounding slack ``1e-10 (1 + |Psi|)``. Convergence is tested on the step in
    ``f``, ``max |s K d| <= tol (1 + max |f|)``, not on the rise of ``Psi``: near the mode ``Psi``
    is flat to second order, so a test on ``Psi`` cannot place the mode closer than about
    ``sqrt(eps)``, which would leave ``log q`` (first order in ``f^`` through ``log|B|``) noisy.
    """
    a0 = jnp.zeros_like(Y)
    psi0 = _psi(lik, K, a0, Y)
    false = jnp.zeros((), bool)

    def cond(state):
        _, _, it, converged, stuck = state
        return ~(converged | stuck) & (it < max_iter)

    def body(state):
        a, psi, it, _, _ = state
        d = _newton_step(lik, K, a, Y)
        floor = psi - _ACCEPT_SLACK * (1.0 + jnp.abs(psi))

        def bt_cond(bt):
            _, psi_try, halvings = bt
            return ~(psi_try >= floor) & (halvings < _MAX_HALVINGS)  # NaN keeps halving

        def bt_body(bt):
            step, _, halvings = bt
            step = 0.5 * step
            return step, _psi(lik, K, a + step * d, Y), halvings + 1

        step, psi_try, _ = jax.lax.while_loop(
            bt_cond, bt_body, (jnp.ones((), a.dtype), _psi(lik, K, a + d, Y), 0)
        )
        accepted = psi_try >= floor
        a_next = jnp.where(accepted, a + step * d, a)
        psi_next = jnp.where(accepted, psi_try, psi)
        f_step = jnp.max(jnp.abs(_matvec(K, a_next - a)))
        f_size = jnp.max(jnp.abs(_matvec(K, a_next)))
        converged = accepted & (f_step <= tol * (1.0 + f_size))
        return a_next, psi_next, it + 1, converged, ~accepted

    a, psi, it, converged, _ = jax.lax.while_loop(cond, body, (a0, psi0, 0, false, false))
    return LaplaceMode(_matvec(K, a), a, psi, it, converged)


def _log_q_at(lik, K, Y, a):
    """Approximate log marginal likelihood (R&W eq. 3.32 / 3.44, Algorithms 3.1 / 3.3).

    ``log q(y|X, theta) = -1/2 a^T f + log p(y|f) - 1/2 log|I + W^1/2 K W^1/2|`` with
    ``f = K a``, evaluated at the mode ``a = alpha^`` found for ``K``. Non-finite values become
    ``-inf``.
    """
    f = _matvec(K, a)
    value = -0.5 * jnp.sum(a * f) + lik.log_lik(f, Y) - lik.factors(K, f).half_logdet_b
    return jnp.where(jnp.isfinite(value), value, -jnp.inf)


# Gradient of log q (R&W Algorithms 5.1 / 5.2) by the implicit function theorem. The mode
# alpha^(K) is the root of G(a, K) = a - grad log p(y|K a) = 0, so with dG/da = I + W K and
# dG/dK[dK] = W dK a:
#     d alpha^ = -(I + W K)^{-1} W dK alpha^,
# and for any cotangent g_a, <g_a, d alpha^> = -<P g_a, dK alpha^> because
# W (I + K W)^{-1} = (K + W^{-1})^{-1} = P (R&W eq. 5.24 written for alpha instead of f). Hence
#     d log q / d theta = d/d theta [log q(K(theta), a)]_{a = alpha^}
#                         - d/d theta [(P g_a)^T K(theta) alpha^],  g_a = d log q / d a.
# The three stages are separate executables (mode search; partial derivatives; the mode term):
# the derivative never runs through the Newton iterations, and no executable holds both the
# while loop and gradient work, or the LAPACK-heavy partials and the P solve together, which
# in jax 0.10 sporadically deadlocked XLA:CPU's concurrent scheduler.


@partial(jax.jit, static_argnums=(0, 5, 6))
def _mode_theta(lik, theta, Z, Y, jitter, max_iter, tol) -> LaplaceMode:
    return _newton(lik, _gram(theta, Z, jitter), Y, max_iter, tol)


@partial(jax.jit, static_argnums=0)
def _factors_theta(lik, theta, Z, jitter, f):
    return lik.factors(_gram(theta, Z, jitter), f)


@partial(jax.jit, static_argnums=0)
def _log_q_theta(lik, theta, Z, Y, jitter, a_hat):
    return _log_q_at(lik, _gram(theta, Z, jitter), Y, a_hat)


@partial(jax.jit, static_argnums=(0, 6))
def _log_q_partials(lik, theta, Z, Y, jitter, a_hat, log_prior):
    """``log q + log p(theta)`` and its partial derivatives in ``theta`` and ``a`` at ``a_hat``."""

    def objective(theta, a):
        value = _log_q_at(lik, _gram(theta, Z, jitter), Y, a)
        return value if log_prior is None else value + log_prior(theta)

    value, (g_theta, g_a) = jax.value_and_grad(objective, argnums=(0, 1))(theta, a_hat)
    return value, g_theta, g_a


@partial(jax.jit, static_argnums=0)
def _mode_term(lik, theta, Z, Y, jitter, a_hat, g_a):
    """``-d/d theta [(P g_a)^T K(theta) alpha^]``: the mode's share of the gradient."""
    K = _gram(theta, Z, jitter)
    u = lik.apply_p(lik.factors(K, _matvec(K, a_hat)), g_a)
    return jax.grad(lambda th: -jnp.sum(u * _matvec(_gram(th, Z, jitter), a_hat)))(theta)


def _log_q_and_grad(lik, theta, Z, Y, jitter, max_iter, tol, log_prior=None):
    """``log q (+ log p(theta))`` and its total gradient in ``theta`` (a dict like ``theta``)."""
    a_hat = _mode_theta(lik, theta, Z, Y, jitter, max_iter, tol).alpha
    value, g_theta, g_a = _log_q_partials(lik, theta, Z, Y, jitter, a_hat, log_prior)
    g_mode = _mode_term(lik, theta, Z, Y, jitter, a_hat, g_a)
    return value, jax.tree_util.tree_map(jnp.add, g_theta, g_mode)


@partial(jax.custom_vjp, nondiff_argnums=(0, 4, 5, 6))
def _log_q_differentiable(lik, theta, Z, Y, jitter, max_iter, tol):
    """``log q`` as a function of ``theta`` whose VJP is the implicit gradient above."""
    a_hat = _mode_theta(lik, theta, Z, Y, jitter, max_iter, tol).alpha
    return _log_q_theta(lik, theta, Z, Y, jitter, a_hat)


def _log_q_differentiable_fwd(lik, theta, Z, Y, jitter, max_iter, tol):
    value, grad = _log_q_and_grad(lik, theta, Z, Y, jitter, max_iter, tol)
    return value, (grad, Z, Y)


def _log_q_differentiable_bwd(lik, jitter, max_iter, tol, res, g):
    grad, Z, Y = res
    return jax.tree_util.tree_map(lambda v: g * v, grad), jnp.zeros_like(Z), jnp.zeros_like(Y)


_log_q_differentiable.defvjp(_log_q_differentiable_fwd, _log_q_differentiable_bwd)


# --------------------------------------------------------------------------------------------
# Inputs
# --------------------------------------------------------------------------------------------


def check_points(Z, name: str) -> np.ndarray:
    Z = np.asarray(Z, dtype=np.float64)
    if Z.ndim != 2 or Z.shape[0] == 0:
        raise ClassifierError(
            f"{name} must be a non-empty (num_points, latent_dim) array, got {Z.shape}"
        )
    if not np.all(np.isfinite(Z)):
        raise ClassifierError(f"{name} contains non-finite values")
    return Z


def check_states(states, num_points: int, num_states: int) -> np.ndarray:
    s = np.asarray(states)
    if s.shape != (num_points,):
        raise ClassifierError(f"states must have shape ({num_points},), got {s.shape}")
    if s.size and not np.issubdtype(s.dtype, np.integer):
        if not np.all(np.equal(np.mod(s, 1), 0)):
            raise ClassifierError("states must be integers")
    s = s.astype(np.int64)
    if num_states < 1:
        raise ClassifierError(f"num_states must be at least 1, got {num_states}")
    if s.min() < 0 or s.max() >= num_states:
        raise ClassifierError(
            f"states must lie in 0..{num_states - 1}, got values in {s.min()}..{s.max()}"
        )
    return s


def _targets(labels: np.ndarray, num_classes: int, likelihood: str) -> np.ndarray:
    """``Y``: ``t = 1[label == 1]`` as ``(1, n)`` (logistic) or one-hot ``(C, n)`` (softmax)."""
    if likelihood == "logistic":
        if num_classes != 2:
            raise ClassifierError("the logistic likelihood needs exactly two classes")
        return (labels == 1).astype(np.float64)[None, :]
    if likelihood == "softmax":
        return (labels[None, :] == np.arange(num_classes)[:, None]).astype(np.float64)
    raise ClassifierError(f"unknown likelihood {likelihood!r}; use 'logistic' or 'softmax'")


def _as_theta(theta, num_kernels: int) -> dict[str, jax.Array]:
    """Broadcast a ``{"log_variance", "log_lengthscale"}`` mapping to ``(num_kernels,)`` arrays."""
    missing = set(THETA_KEYS) - set(theta)
    if missing:
        raise ClassifierError(f"theta lacks {sorted(missing)}; expected keys {THETA_KEYS}")
    out = {}
    for key in THETA_KEYS:
        v = jnp.asarray(theta[key], dtype=jnp.float64)
        if v.ndim > 1 or (v.ndim == 1 and v.shape[0] not in (1, num_kernels)):
            raise ClassifierError(
                f"theta[{key!r}] must be a scalar or ({num_kernels},), got {v.shape}"
            )
        out[key] = jnp.broadcast_to(v, (num_kernels,))
    return out


def _typical_distance(Z: np.ndarray) -> float:
    """Median pairwise distance of (at most 256 evenly spaced) points, 1.0 if degenerate."""
    idx = np.unique(np.linspace(0, Z.shape[0] - 1, min(Z.shape[0], 256)).astype(int))
    P = Z[idx]
    d = np.sqrt(np.sum((P[:, None, :] - P[None, :, :]) ** 2, axis=-1))
    d = d[np.triu_indices(P.shape[0], k=1)]
    med = float(np.median(d)) if d.size else 0.0
    return med if med > 0 and np.isfinite(med) else 1.0


def default_theta(Z, num_kernels: int = 1) -> dict[str, jax.Array]:
    """Data-driven starting hyperparameters.

    Lengthscale: the median pairwise distance of the training points (the usual heuristic);
    variance: 1 (logits of order one).

    Args:
        Z: training points ``(n, latent_dim)``.
        num_kernels: 1 (shared) or the number of classes (one kernel per class).

    Returns:
        ``{"log_variance": (num_kernels,), "log_lengthscale": (num_kernels,)}``.

    """
    Z = check_points(Z, "Z")
    return _as_theta(
        {"log_variance": 0.0, "log_lengthscale": np.log(_typical_distance(Z))}, num_kernels
    )


# --------------------------------------------------------------------------------------------
# Functional core
# --------------------------------------------------------------------------------------------


def log_marginal_likelihood(
    theta,
    Z,
    labels,
    *,
    likelihood: str,
    num_classes: int | None = None,
    jitter: float = 1e-6,
    max_iter: int = 100,
    tol: float = 1e-9,
):
    r"""Approximate log marginal likelihood ``log q(y|X, theta)`` (R&W eq. 3.32 / 3.44).

    .. math::

        \log q(y|X,\theta) = -\tfrac12 \hat f^T K^{-1} \hat f + \log p(y|\hat f)
            - \tfrac12 \log|I + W^{1/2} K W^{1/2}|

    Differentiable in ``theta`` with ``jax.grad``: a custom VJP supplies the implicit gradient
    of :func:`log_marginal_likelihood_and_grad` (R&W Algorithms 5.1 / 5.2). Not differentiable
    in ``Z`` (its cotangent is zero).

    Args:
        theta: ``{"log_variance", "log_lengthscale"}``, scalars (shared kernel) or ``(C,)``
            arrays (one kernel per class; softmax only).
        Z: training points ``(n, latent_dim)``.
        labels: internal class indices ``(n,)`` in ``0..num_classes-1`` (concrete, not traced).
        likelihood: ``"logistic"`` (two classes, one latent function) or ``"softmax"``.
        num_classes: number of classes; default ``max(labels) + 1``.
        jitter: fixed value added to the diagonal of ``K``.
        max_iter: maximum Newton steps.
        tol: Newton stops when a step changes ``f`` by at most ``tol * (1 + max |f|)``.

    Returns:
        Scalar ``log q``; ``-inf`` where it is not finite.

    """
    prepared = _prepare(theta, Z, labels, likelihood, num_classes)
    return _log_q_differentiable(*prepared, float(jitter), max_iter, tol)


def log_marginal_likelihood_and_grad(
    theta,
    Z,
    labels,
    *,
    likelihood: str,
    num_classes: int | None = None,
    jitter: float = 1e-6,
    max_iter: int = 100,
    tol: float = 1e-9,
) -> tuple[jax.Array, dict[str, jax.Array]]:
    """``log q(y|X, theta)`` and its gradient in the log hyperparameters (R&W Alg. 5.1 / 5.2).

    Arguments as :func:`log_marginal_likelihood`; the gradient has the keys and shapes of the
    broadcast ``theta`` (``(k,)`` arrays). This is what the hyperparameter fit evaluates.

    Returns:
        ``(value, grad)``.

    """
    prepared = _prepare(theta, Z, labels, likelihood, num_classes)
    return _log_q_and_grad(*prepared, jitter, max_iter, tol)


def laplace_mode(
    theta,
    Z,
    labels,
    *,
    likelihood: str,
    num_classes: int | None = None,
    jitter: float = 1e-6,
    max_iter: int = 100,
    tol: float = 1e-9,
) -> LaplaceMode:
    """Posterior mode ``f^`` by Newton's method (R&W Algorithm 3.1 / 3.3).

    Arguments as :func:`log_marginal_likelihood`.
    """
    prepared = _prepare(theta, Z, labels, likelihood, num_classes)
    return _mode_theta(*prepared, jitter, max_iter, tol)


def _prepare(theta, Z, labels, likelihood, num_classes):
    """The arguments ``(lik, theta, Z, Y)`` of the compiled core, from the public arguments."""
    require_float64()
    labels = np.asarray(labels).astype(np.int64)
    num_classes = int(labels.max()) + 1 if num_classes is None else num_classes
    Y = _targets(labels, num_classes, likelihood)
    lik = LIKELIHOODS[likelihood]
    lv = jnp.asarray(theta["log_variance"])
    num_kernels = 1 if lv.ndim == 0 else lv.shape[0]
    if likelihood == "logistic" and num_kernels != 1:
        raise ClassifierError("the logistic model has one latent function and one kernel")
    return lik, _as_theta(theta, num_kernels), jnp.asarray(Z, jnp.float64), jnp.asarray(Y)


# --------------------------------------------------------------------------------------------
# The fitted classifier
# --------------------------------------------------------------------------------------------


class ClassifierParams(NamedTuple):
    """Everything :func:`state_logits_mean` needs: a jittable pytree of arrays.

    Attributes:
        Z: training points ``(n, latent_dim)``.
        alpha: ``(C, n)``, ``K^{-1} f^`` (``C = 1`` logistic, ``0`` constant).
        log_variance: ``(k,)`` RBF log variances.
        log_lengthscale: ``(k,)`` RBF log lengthscales.
        present: ``(C_eff,)`` state label of each internal class.
        base_logits: ``(num_states,)`` ``-inf`` (overwritten for the present states).

    """

    Z: jax.Array
    alpha: jax.Array
    log_variance: jax.Array
    log_lengthscale: jax.Array
    present: jax.Array
    base_logits: jax.Array


@dataclass(frozen=True, eq=False)
class GPClassifier:
    """A fitted GP classifier (thin object over the functional core).

    Attributes:
        Z: training points ``(n, latent_dim)``.
        states: training states ``(n,)`` (labels in ``0..num_states-1``).
        num_states: number of states of the alphabet (present or not).
        present: state labels seen in training, increasing; internal class ``c`` is
            ``present[c]``.
        likelihood: ``"constant"``, ``"logistic"`` or ``"softmax"``.
        theta: log hyperparameters ``{"log_variance": (k,), "log_lengthscale": (k,)}``.
        jitter: value added to the diagonal of the training covariance.
        f_hat: posterior mode ``(C, n)`` (``C = 1`` logistic, ``0`` constant).
        alpha: ``K^{-1} f^``, ``(C, n)``.
        log_marginal_likelihood: ``log q(y|X, theta)`` at ``theta`` (without the log prior).
        converged: whether Newton's method converged at ``theta``.
        fit_result: scipy's ``OptimizeResult`` when hyperparameters were fitted, else None.
        factors: Cholesky factors at the mode used for predictive variances (internal).

    """

    Z: np.ndarray
    states: np.ndarray
    num_states: int
    present: tuple[int, ...]
    likelihood: str
    theta: dict[str, jax.Array]
    jitter: float
    f_hat: jax.Array
    alpha: jax.Array
    log_marginal_likelihood: float
    converged: bool
    fit_result: Any = None
    factors: Any = None

    @property
    def params(self) -> ClassifierParams:
        """The jittable parameters of the predictive-mean fast path."""
        return ClassifierParams(
            Z=jnp.asarray(self.Z),
            alpha=jnp.asarray(self.alpha),
            log_variance=self.theta["log_variance"],
            log_lengthscale=self.theta["log_lengthscale"],
            present=jnp.asarray(self.present, dtype=jnp.int32),
            base_logits=jnp.full((self.num_states,), -jnp.inf),
        )

    def predict_proba(self, Zstar, **kwargs) -> np.ndarray:
        return predict_proba(self, Zstar, **kwargs)

    def predict_state(self, Zstar, **kwargs) -> np.ndarray:
        return predict_state(self, Zstar, **kwargs)

    def accuracy(self, Z, states, **kwargs) -> float:
        return accuracy(self, Z, states, **kwargs)


def fit_classifier(
    Z,
    states,
    num_states: int,
    *,
    theta0: dict | None = None,
    fit: bool = True,
    per_class: bool = False,
    force_multiclass: bool = False,
    log_prior: Callable[[dict[str, jax.Array]], jax.Array] | None = None,
    jitter: float = 1e-6,
    max_newton_iter: int = 100,
    newton_tol: float = 1e-9,
    maxiter: int = 200,
) -> GPClassifier:
    r"""Fit a Laplace GP classifier of the states ``s`` from the latent points ``Z``.

    The hyperparameters maximise ``log q(y|X, theta) + log_prior(theta)`` over the log RBF
    variance(s) and lengthscale(s) with scipy's L-BFGS-B (analytic gradient), from ``theta0``
    (default :func:`default_theta`), within the bounds ``variance in [1e-2, 1e3]`` and
    ``lengthscale in [1e-2, 1e2] x`` the median pairwise distance.

    Args:
        Z: training points ``(n, latent_dim)``.
        states: integer states ``(n,)`` in ``0..num_states-1``; states that never occur are
            dropped (their probability is 0, see the module docstring).
        num_states: size of the state alphabet.
        theta0: starting (or, with ``fit=False``, final) ``{"log_variance",
            "log_lengthscale"}``: scalars, or ``(C_eff,)`` arrays with ``per_class``.
        fit: optimise the hyperparameters; otherwise keep ``theta0``.
        per_class: one kernel per class (softmax only) instead of one shared kernel.
        force_multiclass: use the softmax model even with two states present.
        log_prior: optional jax-traceable ``log p(theta)`` of the ``theta`` dict of ``(k,)``
            arrays, added to the objective (a static argument of the compiled gradient: pass
            the same function object to reuse the compilation).
        jitter: fixed value added to the diagonal of ``K``.
        max_newton_iter: maximum Newton steps per mode search.
        newton_tol: relative tolerance on the Newton step in ``f``.
        maxiter: maximum L-BFGS-B iterations.

    Returns:
        A :class:`GPClassifier`.

    """
    require_float64()
    Z = check_points(Z, "Z")
    states = check_states(states, Z.shape[0], num_states)
    present = tuple(int(s) for s in np.unique(states))
    likelihood, num_kernels = _model_kind(len(present), per_class, force_multiclass)
    theta = default_theta(Z, num_kernels) if theta0 is None else _as_theta(theta0, num_kernels)
    data = dict(Z=Z, states=states, num_states=num_states, present=present, jitter=jitter)
    if likelihood == "constant":
        empty = jnp.zeros((0, Z.shape[0]))
        laplace = dict(f_hat=empty, alpha=empty, log_marginal_likelihood=0.0, converged=True)
        return GPClassifier(**data, likelihood=likelihood, theta=theta, **laplace)
    lik = LIKELIHOODS[likelihood]
    labels = np.searchsorted(np.asarray(present), states)
    Y = jnp.asarray(_targets(labels, len(present), likelihood))
    Zj = jnp.asarray(Z)
    newton = (jitter, max_newton_iter, newton_tol)
    result = None
    if fit:
        scale = _typical_distance(Z)
        theta, result = _optimise(lik, theta, Zj, Y, *newton, log_prior, maxiter, scale)
    laplace = _laplace_at(lik, theta, Zj, Y, *newton)
    return GPClassifier(**data, likelihood=likelihood, theta=theta, fit_result=result, **laplace)


def _model_kind(num_classes: int, per_class: bool, force_multiclass: bool) -> tuple[str, int]:
    """The likelihood for ``num_classes`` present states and its number of kernels."""
    if num_classes == 1:
        kind = ("constant", 1)
    elif num_classes == 2 and not force_multiclass:
        kind = ("logistic", 1)
    else:
        kind = ("softmax", num_classes if per_class else 1)
    if per_class and kind[0] != "softmax":
        raise ClassifierError(
            "per_class kernels need the softmax model (three or more states, "
            "or force_multiclass=True)"
        )
    return kind


def _laplace_at(lik, theta, Z, Y, jitter, max_iter, tol) -> dict:
    """The Laplace approximation at ``theta``: the :class:`GPClassifier` fields of the mode."""
    mode = _mode_theta(lik, theta, Z, Y, jitter, max_iter, tol)
    factors = _factors_theta(lik, theta, Z, jitter, mode.f)
    lml = float(_log_q_theta(lik, theta, Z, Y, jitter, mode.alpha))
    return dict(
        f_hat=mode.f,
        alpha=mode.alpha,
        log_marginal_likelihood=lml,
        converged=bool(mode.converged),
        factors=factors,
    )


def _unflatten(x, num_kernels):
    return {"log_variance": x[:num_kernels], "log_lengthscale": x[num_kernels:]}


def neg_objective(lik, x, Z, Y, jitter, max_iter, tol, log_prior, num_kernels):
    """``-(log q(y|X, theta) + log p(theta))`` and its gradient in the flat log parameters."""
    value, grad = _log_q_and_grad(
        lik, _unflatten(x, num_kernels), Z, Y, jitter, max_iter, tol, log_prior
    )
    return -value, -jnp.concatenate([grad[k] for k in THETA_KEYS])


def _optimise(lik, theta, Z, Y, jitter, max_iter, tol, log_prior, maxiter, scale):
    num_kernels = theta["log_variance"].shape[0]
    x0 = np.concatenate([np.asarray(theta[k]) for k in THETA_KEYS])
    log_scale = np.log(scale)
    bounds = [_LOG_VARIANCE_BOUNDS] * num_kernels + [
        (
            log_scale + np.log(_LOG_LENGTHSCALE_FACTORS[0]),
            log_scale + np.log(_LOG_LENGTHSCALE_FACTORS[1]),
        )
    ] * num_kernels
    lo, hi = np.array(bounds).T
    x0 = np.clip(x0, lo, hi)

    def fun(x):
        value, grad = neg_objective(
            lik, jnp.asarray(x), Z, Y, jitter, max_iter, tol, log_prior, num_kernels
        )
        value, grad = float(value), np.asarray(grad, dtype=np.float64)
        if not (np.isfinite(value) and np.all(np.isfinite(grad))):
            return np.inf, np.zeros_like(x)  # non-finite objective: +inf for the minimiser
        return value, grad

    result = scipy.optimize.minimize(
        fun, x0, jac=True, method="L-BFGS-B", bounds=bounds, options={"maxiter": maxiter}
    )
    return _unflatten(jnp.asarray(result.x), num_kernels), result


# --------------------------------------------------------------------------------------------
# Predictions
# --------------------------------------------------------------------------------------------


def state_logits_mean(params: ClassifierParams, z: jax.Array) -> jax.Array:
    """Class logits at the predictive mean of ``f*``: the per-step fast path of a rollout.

    ``E[f*_c] = k_c(z)^T alpha_c`` (R&W eq. 3.21 / 3.40, Algorithm 3.2 line 4); the logistic
    model's logits are ``(0, E[f*])``, a constant model's ``(0,)``. Absent states get ``-inf``.
    Pure and jittable; usable inside ``jax.lax.scan``.

    Args:
        params: :attr:`GPClassifier.params`.
        z: one latent point ``(latent_dim,)``.

    Returns:
        ``(num_states,)`` logits; ``argmax`` is the predicted state.

    """
    theta = {"log_variance": params.log_variance, "log_lengthscale": params.log_lengthscale}
    ks = _rbf_cross(theta, params.Z, z[None, :])[:, :, 0]  # (k, n)
    mean = jnp.sum(params.alpha * ks, axis=-1)  # (C,)
    num_zero = params.present.shape[0] - params.alpha.shape[0]
    internal = jnp.concatenate([jnp.zeros((num_zero,), mean.dtype), mean])
    return params.base_logits.at[params.present].set(internal)


_logits_batch = jax.jit(jax.vmap(state_logits_mean, in_axes=(None, 0)))


@partial(jax.jit, static_argnums=0)
def _predictive_moments(lik, theta, Z, alpha, factors, Zstar):
    Ks = _rbf_cross(theta, Z, Zstar)  # (k, n, n*)
    kss = _rbf_diag(theta, Zstar)  # (k, n*)
    Kc = jnp.broadcast_to(Ks, (alpha.shape[0],) + Ks.shape[1:])
    mean = jnp.einsum("cij,ci->jc", Kc, alpha)  # (n*, C)
    return mean, lik.predictive_cov(factors, Ks, kss)


def predict_latent(clf: GPClassifier, Zstar) -> tuple[np.ndarray, np.ndarray]:
    """Gaussian approximation of ``f*`` (R&W eq. 3.21, 3.24, 3.40, 3.43).

    Args:
        clf: a fitted classifier (not constant).
        Zstar: test points ``(n*, latent_dim)``.

    Returns:
        ``mean (n*, C)`` and ``cov (n*, C, C)`` (``C = 1`` for the logistic model).

    """
    require_float64()
    if clf.likelihood == "constant":
        raise ClassifierError("a constant classifier has no latent function")
    Zstar = check_points(Zstar, "Zstar")
    mean, cov = _predictive_moments(
        LIKELIHOODS[clf.likelihood],
        clf.theta,
        jnp.asarray(clf.Z),
        clf.alpha,
        clf.factors,
        jnp.asarray(Zstar),
    )
    return np.asarray(mean), np.asarray(cov)


def _difference_moments(likelihood, mean, cov):
    """Moments of ``d = (f_1 - f_0, ..., f_{C-1} - f_0)``; the logistic ``f`` already is ``d``."""
    if likelihood == "logistic":
        return mean, cov
    C = mean.shape[1]
    A = np.concatenate([-np.ones((C - 1, 1)), np.eye(C - 1)], axis=1)
    return mean @ A.T, jnp.einsum("ac,ncd,bd->nab", A, cov, A)


def _quadrature_order(dim: int, order: int | None) -> int:
    """Gauss-Hermite nodes per dimension: ``order``, or the most with at most 1000 in all."""
    order = order or min(40, int(np.floor(_QUADRATURE_NODES ** (1 / dim))))
    if order < 2:
        raise ClassifierError(
            f"too many states for quadrature ({dim + 1}); use method='mc' with a key"
        )
    return order


def _gauss_hermite_grid(dim: int, order: int) -> tuple[np.ndarray, np.ndarray]:
    """Tensor Gauss-Hermite rule for ``E[g(xi)]``, ``xi ~ N(0, I_dim)``: nodes and weights."""
    x, w = np.polynomial.hermite_e.hermegauss(order)
    w = w / w.sum()
    nodes = np.stack(np.meshgrid(*([x] * dim), indexing="ij"), axis=-1).reshape(-1, dim)
    weights = np.prod(np.stack(np.meshgrid(*([w] * dim), indexing="ij"), -1).reshape(-1, dim), 1)
    return nodes, weights


def _sqrt_psd(S):
    """``R`` with ``R R^T = S`` for a symmetric PSD ``S`` (eigenvalues clipped at 0)."""
    lam, V = jnp.linalg.eigh(0.5 * (S + S.T))
    return V * jnp.sqrt(jnp.clip(lam, 0.0))


def _softmax_with_zero(d):
    """Softmax of the logits ``(0, d)`` along the last axis."""
    zeros = jnp.zeros(d.shape[:-1] + (1,), d.dtype)
    return jax.nn.softmax(jnp.concatenate([zeros, d], axis=-1), axis=-1)


@jax.jit
def _quadrature_probs(mean_d, cov_d, nodes, weights):
    def one(args):
        mu, S = args
        return weights @ _softmax_with_zero(mu + nodes @ _sqrt_psd(S).T)

    return jax.lax.map(one, (mean_d, cov_d), batch_size=_MAP_BATCH)


@partial(jax.jit, static_argnums=3)
def _mc_probs(key, mean_d, cov_d, num_samples):
    keys = jax.random.split(key, mean_d.shape[0])

    def one(args):
        k, mu, S = args
        xi = jax.random.normal(k, (num_samples, mu.shape[0]), mu.dtype)
        return jnp.mean(_softmax_with_zero(mu + xi @ _sqrt_psd(S).T), axis=0)

    return jax.lax.map(one, (keys, mean_d, cov_d), batch_size=_MAP_BATCH)


# Williams & Barber (1998): sigmoid(z) ~ sum_i c_i Phi(sqrt(2) lambda_i z) + 1/2 sum_i c_i, the
# coefficients scikit-learn uses; then int sigmoid(z) N(z|m, v) dz has a closed form.
WB_LAMBDAS = np.array([0.41, 0.4, 0.37, 0.44, 0.39])
WB_COEFS = np.array([-1854.8214151, 3516.89893646, 221.29346712, 128.12323805, -2010.49422654])


def _binary_probs(method, mean, var):
    """``P(class 1) = int sigmoid(f) N(f|mean, var) df`` by the probit or erf approximation."""
    if method == "probit":  # MacKay (1992), R&W section 3.9
        return jax.nn.sigmoid(mean / jnp.sqrt(1.0 + jnp.pi * var / 8.0))
    # int Phi(k f) N(f|m, v) df = Phi(k m / sqrt(1 + k^2 v)) with k = sqrt(2) lambda (R&W 3.82)
    lam = WB_LAMBDAS[:, None]
    terms = 0.5 * jax.scipy.special.erf(lam * mean / jnp.sqrt(1.0 + 2.0 * lam**2 * var))
    return jnp.sum(WB_COEFS[:, None] * terms, axis=0) + 0.5 * WB_COEFS.sum()


_METHODS = ("quadrature", "mc", "mean", "probit", "erf")


def predict_proba(
    clf: GPClassifier,
    Zstar,
    *,
    method: str = "quadrature",
    key=None,
    num_samples: int = 2000,
    quadrature_order: int | None = None,
) -> np.ndarray:
    r"""Averaged predictive state probabilities ``E_q[softmax(f*)]`` (R&W eq. 3.25, Alg. 3.4).

    .. math::

        \bar\pi_* = \int \mathrm{softmax}(f_*)\, \mathcal N(f_*|\mu_*, \Sigma_*)\, df_*

    Args:
        clf: a fitted classifier.
        Zstar: test points ``(n*, latent_dim)``.
        method: ``"quadrature"`` (deterministic tensor Gauss-Hermite over the ``C_eff - 1`` logit
            differences), ``"mc"`` (Monte Carlo with ``num_samples`` draws per point; needs
            ``key``), ``"mean"`` (softmax of the predictive mean, ignores the variance), or for
            the logistic model ``"probit"`` (MacKay) or ``"erf"`` (Williams & Barber, as
            scikit-learn).
        key: ``jax.random`` key, required by ``"mc"``.
        num_samples: Monte Carlo draws per test point.
        quadrature_order: Gauss-Hermite nodes per dimension; default the largest order with at
            most 1000 nodes in all (capped at 40), e.g. 40 / 31 / 10 for 2 / 3 / 4 states.

    Returns:
        ``(n*, num_states)`` probabilities; rows sum to one, absent states get 0.

    """
    require_float64()
    if method not in _METHODS:
        raise ClassifierError(f"unknown method {method!r}; use one of {_METHODS}")
    Zstar = check_points(Zstar, "Zstar")
    out = np.zeros((Zstar.shape[0], clf.num_states))
    if clf.likelihood == "constant":
        out[:, clf.present[0]] = 1.0
        return out
    if method == "mean":
        return np.asarray(jax.nn.softmax(_logits_batch(clf.params, jnp.asarray(Zstar)), axis=-1))
    if method in ("probit", "erf") and clf.likelihood != "logistic":
        raise ClassifierError(f"method {method!r} is for the two-state (logistic) model only")
    if method == "mc" and key is None:
        raise ClassifierError("method 'mc' needs an explicit jax.random key")

    mean, cov = predict_latent(clf, Zstar)
    if method in ("probit", "erf"):
        p1 = np.asarray(_binary_probs(method, mean[:, 0], cov[:, 0, 0]))
        probs = np.stack([1.0 - p1, p1], axis=1)
    else:
        mean_d, cov_d = _difference_moments(clf.likelihood, mean, cov)
        dim = mean_d.shape[1]
        if method == "mc":
            probs = _mc_probs(key, jnp.asarray(mean_d), jnp.asarray(cov_d), int(num_samples))
        else:
            nodes, weights = _gauss_hermite_grid(dim, _quadrature_order(dim, quadrature_order))
            probs = _quadrature_probs(
                jnp.asarray(mean_d), jnp.asarray(cov_d), jnp.asarray(nodes), jnp.asarray(weights)
            )
        probs = np.asarray(probs)
    out[:, list(clf.present)] = probs
    return out


def state_probabilities(
    params: ClassifierParams,
    Zstar: jax.Array,
    *,
    jitter: float = 1e-6,
    quadrature_order: int | None = None,
) -> jax.Array:
    """The averaged predictive state probabilities of :func:`predict_proba` (its default
    ``"quadrature"`` method) from the jittable :class:`ClassifierParams` alone.

    The Laplace mode is ``f^ = K alpha`` (``K`` with ``jitter`` on its diagonal, as when the
    mode was found); the factors at ``f^`` give the Gaussian of ``f*`` (R&W eq. 3.24 / 3.43),
    whose softmax is averaged by Gauss-Hermite quadrature over the logit differences. The
    model follows from the shapes: ``C = 0`` latent functions is the constant classifier,
    ``C = 1`` the logistic one, more the softmax. Pure and jittable, so that it maps over a
    batch of posterior draws' parameters (:func:`jax.lax.map` or :func:`jax.vmap` over
    ``params``' leading axis).

    Args:
        params: one classifier's :attr:`GPClassifier.params` (or one draw's of
            :func:`~bayes_gpdm.inference.classifier_posterior.classifier_params_for_draws`).
        Zstar: test points ``(n*, latent_dim)``.
        jitter: the diagonal jitter of ``K`` when the mode was found (1e-6, the default of
            :func:`fit_classifier` and of the draws).
        quadrature_order: Gauss-Hermite nodes per dimension (default as :func:`predict_proba`).

    Returns:
        ``(n*, num_states)`` probabilities; rows sum to one, absent states get 0.
    """
    Zstar = jnp.atleast_2d(jnp.asarray(Zstar, jnp.float64))
    out = jnp.zeros((Zstar.shape[0], params.base_logits.shape[-1]), Zstar.dtype)
    C = params.alpha.shape[0]
    if C == 0:  # the constant classifier: its one present state
        return out.at[:, params.present[0]].set(1.0)
    likelihood = "logistic" if C == 1 else "softmax"
    lik = LIKELIHOODS[likelihood]
    theta = {"log_variance": params.log_variance, "log_lengthscale": params.log_lengthscale}
    K = _gram(theta, params.Z, jitter)
    factors = lik.factors(K, _matvec(K, params.alpha))
    mean, cov = _predictive_moments(lik, theta, params.Z, params.alpha, factors, Zstar)
    mean_d, cov_d = _difference_moments(likelihood, mean, cov)
    dim = mean_d.shape[1]
    nodes, weights = _gauss_hermite_grid(dim, _quadrature_order(dim, quadrature_order))
    probs = _quadrature_probs(mean_d, cov_d, jnp.asarray(nodes), jnp.asarray(weights))
    return out.at[:, params.present].set(probs)


def predict_state(clf: GPClassifier, Zstar, *, method: str = "quadrature", **kwargs) -> np.ndarray:
    """Most probable state per test point: ``argmax`` of :func:`predict_proba`.

    ``method="mean"`` is the fast path: ``argmax`` of :func:`state_logits_mean`. For the
    logistic model every method gives the same states (the predictive probability is monotone
    in the mean, and 1/2 at mean 0).

    Returns:
        ``(n*,)`` integer states in ``0..num_states-1``.

    """
    if method == "mean" and clf.likelihood != "constant":
        Zstar = check_points(Zstar, "Zstar")
        return np.asarray(jnp.argmax(_logits_batch(clf.params, jnp.asarray(Zstar)), axis=-1))
    return np.argmax(predict_proba(clf, Zstar, method=method, **kwargs), axis=1)


def accuracy(clf: GPClassifier, Z, states, **kwargs) -> float:
    """Fraction of points whose predicted state (:func:`predict_state`) equals ``states``."""
    Z = check_points(Z, "Z")
    states = check_states(states, Z.shape[0], clf.num_states)
    return float(np.mean(predict_state(clf, Z, **kwargs) == states))
