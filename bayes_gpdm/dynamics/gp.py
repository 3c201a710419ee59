"""GP dynamics: the GPDM transition likelihood and the conditioned predictive.

Notation (Rémillard & Kry; Wang, Fleet & Hertzmann 2008). A clip is a latent trajectory
``z_1 .. z_N`` (``(num_frames, latent_dim)``). The dynamics map ``z_t -> z_{t+1}`` is a GP with one
kernel ``k`` shared by the ``latent_dim`` output columns:

* ``X = Z₋ = (z_1 .. z_{N-1})`` are the inputs, ``Y = Z₊ = (z_2 .. z_N)`` the targets
  (:func:`transitions`), stacked over clips without cross-clip transitions;
* ``K = k(X, X) + noise I + jitter I`` (``(num_transitions, num_transitions)``);
* ``log p(Y | X, θ) = -d/2 log|K| - 1/2 tr(K⁻¹ Y Yᵀ) - N d/2 log 2π``
  (:func:`log_marginal_likelihood`), with ``N = num_transitions`` and ``d = latent_dim`` columns.

| symbol | code |
|---|---|
| ``Z₋``, ``Z₊`` | ``X``, ``Y`` |
| ``K`` | ``kernel.gram(X) + jitter * I`` |
| ``L`` (``K = L Lᵀ``) | ``GPPosterior.solver.L`` |
| ``K⁻¹ Y`` | ``GPPosterior.alpha`` |
| ``μ(z)``, ``σ²(z)`` | the two outputs of :func:`predict` |

Jitter policy: a **fixed absolute** jitter (:data:`DEFAULT_JITTER` ``= 1e-8`` unless the caller
passes another value) is added to the diagonal of every training Gram matrix, in the likelihood
and in :func:`condition` alike, so both see exactly the same ``K``. It is part of the model
(it acts as a floor on the noise variance): :func:`predict` with ``include_noise=True`` adds
``noise + jitter``. A fixed value (rather than one relative to ``mean(diag K)``) keeps the model a
plain function of ``θ`` and ``X``, gives gradients without a jitter term and matches
scikit-learn's ``alpha``. The GPDM kernel has its own noise variance, so the jitter only guards
the Cholesky factorisation when that noise is tiny; latent coordinates of order one (variances
of order one) keep ``1e-8`` negligible next to the kernel's scale.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..config import require_float64
from .kernels import Kernel, gpdm_kernel
from .solver import CholeskySolver, FITCSolver, factorize, factorize_fitc

#: Absolute jitter added to the diagonal of training Gram matrices (see the module docstring).
DEFAULT_JITTER = 1e-8
#: Relative jitter of the inducing Gram matrix in FITC: ``K_UU = k(U, U) + j_U I`` with
#: ``j_U = INDUCING_JITTER · mean(diag k(U, U))``, relative so that it guards the factorisation
#: of the (smooth, quickly ill-conditioned) ``K_UU`` at any scale of the latents.
INDUCING_JITTER = 1e-8


def transitions(
    segments: Sequence[jax.Array] | jax.Array, *, difference: bool = False
) -> tuple[jax.Array, jax.Array]:
    """Inputs ``Z₋`` and targets ``Z₊`` of the dynamics GP, stacked over clips.

    For each segment ``z_1 .. z_N`` the inputs are ``z_1 .. z_{N-1}`` and the targets are
    ``z_2 .. z_N`` (the paper's form) or, with ``difference=True``, ``z_{t+1} - z_t`` (the
    "velocity" option of the GPDM literature). Segments are stacked in order; no transition joins
    the last frame of one clip to the first frame of the next.

    Differentiable in the segments (plain ``jnp`` slicing and concatenation).

    Args:
        segments: one latent trajectory ``(num_frames_i, latent_dim)`` per clip, each with at
            least two frames. A single 2-D array is one segment.
        difference: targets are ``z_{t+1} - z_t`` instead of ``z_{t+1}``.

    Returns:
        ``(X, Y)``, each ``(sum_i (num_frames_i - 1), latent_dim)``.

    Raises:
        ValueError: no segment, a segment that is not 2-D or has fewer than two frames, or
            segments of different ``latent_dim``.
    """
    if hasattr(segments, "ndim") and segments.ndim == 2:
        segments = [segments]
    segments = [jnp.asarray(s) for s in segments]
    if not segments:
        raise ValueError("transitions() needs at least one segment")
    latent_dim = segments[0].shape[-1] if segments[0].ndim == 2 else None
    for i, s in enumerate(segments):
        if s.ndim != 2 or s.shape[0] < 2:
            raise ValueError(
                f"segment {i} has shape {s.shape}; expected (num_frames >= 2, latent_dim)"
            )
        if s.shape[1] != latent_dim:
            raise ValueError(f"segment {i} has latent_dim {s.shape[1]}, segment 0 has {latent_dim}")
    X = jnp.concatenate([s[:-1] for s in segments], axis=0)  # Z₋ = z_1 .. z_{N-1}
    Y = jnp.concatenate([s[1:] for s in segments], axis=0)  # Z₊ = z_2 .. z_N
    if difference:
        Y = Y - X  # z_{t+1} - z_t
    return X, Y


def _as_targets(X: jax.Array, Y: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Check shapes: ``X (N, latent_dim)``, ``Y (N, d)`` (a 1-D ``Y`` is one column)."""
    X = jnp.atleast_2d(jnp.asarray(X))
    Y = jnp.asarray(Y)
    if Y.ndim == 1:
        Y = Y[:, None]
    if X.ndim != 2 or Y.ndim != 2 or X.shape[0] != Y.shape[0]:
        raise ValueError(f"expected X (N, latent_dim) and Y (N, d); got {X.shape} and {Y.shape}")
    return X, Y


def training_covariance(kernel: Kernel, X: jax.Array, jitter: float = DEFAULT_JITTER) -> jax.Array:
    """``K = k(X, X) + noise I + jitter I``, the Gram matrix of both likelihood and predictive."""
    K = kernel.gram(X)
    return K + jitter * jnp.eye(K.shape[0], dtype=K.dtype)


def log_marginal_likelihood(
    kernel: Kernel, X: jax.Array, Y: jax.Array, *, jitter: float = DEFAULT_JITTER
) -> jax.Array:
    """GPDM transition log-likelihood with one kernel shared by the ``d`` output columns.

    ``log p(Y | X, θ) = -d/2 log|K| - 1/2 tr(K⁻¹ Y Yᵀ) - N d/2 log 2π``, with
    ``K = k(X, X) + (noise + jitter) I``, ``N`` transitions and ``d`` output columns.

    It is the sum over columns of the GP log-likelihoods ``log N(Y[:, j] | 0, K)``. With
    ``K = L Lᵀ``: ``log|K| = 2 Σ_i log L_ii`` and ``tr(K⁻¹ Y Yᵀ) = ||L⁻¹ Y||²_F``.

    Pure and jittable; differentiable in the kernel's hyperparameters (a pytree), in ``X`` and in
    ``Y``. Returns ``-inf`` (never NaN, and with finite zero gradients) when the Cholesky
    factorisation fails; any other non-finite result also becomes ``-inf``. A ``theta`` outside
    :func:`~bayes_gpdm.dynamics.kernels.gpdm_kernel`'s support (not finite, or
    ``|log θ| > LOG_BOUND``) gives such a kernel, so the same ``-inf`` and zero gradient. It
    does not check float64 itself (it is meant to run inside jitted code): use
    :func:`make_log_likelihood` or check with :func:`bayes_gpdm.config.require_float64`.

    Args:
        kernel: covariance kernel (including its white noise).
        X: inputs ``Z₋``, ``(N, latent_dim)``.
        Y: targets ``Z₊``, ``(N, d)``; a 1-D ``Y`` is one column.
        jitter: absolute jitter added to the diagonal (see the module docstring).

    Returns:
        The scalar log-likelihood.
    """
    X, Y = _as_targets(X, Y)
    return factorize(training_covariance(kernel, X, jitter)).log_normal(Y)


def fitc_solver(
    kernel: Kernel, X: jax.Array, U: jax.Array, *, jitter: float = DEFAULT_JITTER
) -> FITCSolver:
    """The factorised FITC covariance ``C = Q + diag(K - Q) + (noise + jitter) I`` of inputs ``X``
    with inducing inputs ``U`` (:class:`~bayes_gpdm.dynamics.solver.FITCSolver`), ``O(N M²)``.
    """
    X = jnp.atleast_2d(jnp.asarray(X))
    U = jnp.atleast_2d(jnp.asarray(U))
    Kuu = kernel(U, U)
    Kuu = Kuu + INDUCING_JITTER * jnp.mean(jnp.diag(Kuu)) * jnp.eye(U.shape[0], dtype=Kuu.dtype)
    return factorize_fitc(Kuu, kernel(U, X), kernel.diag(X), kernel.noise_variance() + jitter)


def fitc_log_likelihood(
    kernel: Kernel, X: jax.Array, Y: jax.Array, U: jax.Array, *, jitter: float = DEFAULT_JITTER
) -> jax.Array:
    """FITC transition log-likelihood, the inducing-point counterpart of
    :func:`log_marginal_likelihood`.

    ``log p(Y | X, U, θ) = Σ_j log N(Y[:, j] | 0, C)``,
    ``C = Q + diag(K - Q) + (noise + jitter) I``, ``Q = k(X, U) K_UU⁻¹ k(U, X)``
    (:class:`~bayes_gpdm.dynamics.solver.FITCSolver`): a proper Gaussian density of ``Y`` for
    every θ, so a valid MCMC target; with ``U = X`` it is the exact likelihood up to the
    inducing jitter. ``O(N M²)`` instead of ``O(N³)``. The same failure policy: ``-inf`` with
    finite (zero) gradients; pure and jittable.

    Args:
        kernel: covariance kernel (including its white noise).
        X: inputs ``Z₋``, ``(N, latent_dim)``.
        Y: targets ``Z₊``, ``(N, d)``.
        U: inducing inputs ``(M, latent_dim)``, fixed (e.g.
            :func:`~bayes_gpdm.dynamics.inducing.inducing_inputs` of ``X``).
        jitter: absolute jitter added to the noise (see the module docstring).
    """
    X, Y = _as_targets(X, Y)
    return fitc_solver(kernel, X, U, jitter=jitter).log_normal(Y)


def make_log_likelihood(
    kernel_fn: Callable[[dict[str, jax.Array]], Kernel] = gpdm_kernel,
    *,
    jitter: float = DEFAULT_JITTER,
) -> Callable[[dict[str, jax.Array], jax.Array, jax.Array], jax.Array]:
    """A jitted ``log_lik(theta, X, Y)`` = :func:`log_marginal_likelihood` of ``kernel_fn(theta)``.

    Checks float64 once, here. The returned function is compiled once per shape of its
    arguments; new values of the same shapes reuse the compiled code.

    Args:
        kernel_fn: builds the kernel from a dict of log hyperparameters ``theta``
            (default :func:`bayes_gpdm.dynamics.kernels.gpdm_kernel`).
        jitter: absolute jitter (see the module docstring).

    Returns:
        ``log_lik(theta, X, Y) -> scalar``, differentiable in ``theta`` and ``X``.
    """
    require_float64()

    def log_lik(theta, X, Y):
        return log_marginal_likelihood(kernel_fn(theta), X, Y, jitter=jitter)

    return jax.jit(log_lik)


class GPPosterior(NamedTuple):
    """A dynamics GP conditioned on training transitions (a pytree).

    Attributes:
        kernel: the kernel.
        X: training inputs ``(N, latent_dim)``.
        solver: the factorised ``K = k(X, X) + (noise + jitter) I``
            (:class:`~bayes_gpdm.dynamics.solver.CholeskySolver`; ``solver.ok`` is ``False``
            when ``K`` is not positive definite, and :func:`predict` then returns NaN).
        alpha: ``K⁻¹ Y``, ``(N, d)``.
        jitter: the jitter used in ``K`` (added to the noise by ``predict(include_noise=True)``).
    """

    kernel: Kernel
    X: jax.Array
    solver: CholeskySolver
    alpha: jax.Array
    jitter: jax.Array

    @property
    def ok(self) -> jax.Array:
        """The training covariance factorised (the predictive is NaN otherwise)."""
        return self.solver.ok


class FITCPosterior(NamedTuple):
    """A dynamics GP under FITC conditioned on training transitions (a pytree).

    The FITC predictive (Snelson & Ghahramani 2006): the test point is one more FITC point, its
    cross-covariance with the training targets ``Q_zX`` and its own prior variance ``k(z, z)``::

        μ(z)  = Q_zX C⁻¹ Y = wᵀ beta,                    w = L_U⁻¹ k(U, z), beta = V C⁻¹ Y
        σ²(z) = k(z, z) - Q_zX C⁻¹ Q_Xz = k(z, z) - ||w||² + ||L_A⁻¹ w||²

    Attributes:
        kernel: the kernel.
        U: inducing inputs ``(M, latent_dim)``.
        solver: the factorised FITC covariance (:class:`~bayes_gpdm.dynamics.solver.FITCSolver`).
        beta: ``V C⁻¹ Y``, ``(M, d)``.
        jitter: the jitter added to the noise.
    """

    kernel: Kernel
    U: jax.Array
    solver: FITCSolver
    beta: jax.Array
    jitter: jax.Array

    @property
    def ok(self) -> jax.Array:
        """The FITC covariance factorised (the predictive is NaN otherwise)."""
        return self.solver.ok


def condition_fitc(
    kernel: Kernel, X: jax.Array, Y: jax.Array, U: jax.Array, *, jitter: float = DEFAULT_JITTER
) -> FITCPosterior:
    """Condition the dynamics GP on transitions ``X -> Y`` under FITC with inducing inputs ``U``.

    The FITC counterpart of :func:`condition` (same ``C`` as :func:`fitc_log_likelihood`),
    ``O(N M²)``; :func:`predict` accepts the result. ``ok`` is ``False`` (and the predictions NaN)
    where the FITC covariance cannot be factorised.
    """
    require_float64()
    X, Y = _as_targets(X, Y)
    U = jnp.atleast_2d(jnp.asarray(U))
    solver = fitc_solver(kernel, X, U, jitter=jitter)
    beta = solver.V @ solver.solve(Y)  # V C⁻¹ Y
    return FITCPosterior(kernel, U, solver, beta, jnp.asarray(jitter, dtype=beta.dtype))


def condition(
    kernel: Kernel, X: jax.Array, Y: jax.Array, *, jitter: float = DEFAULT_JITTER
) -> GPPosterior:
    """Condition the dynamics GP on transitions ``X -> Y``.

    Factorises ``K`` (the same ``K`` as :func:`log_marginal_likelihood`) once and computes
    ``alpha = K⁻¹ Y``. Jittable. If ``K`` is not positive definite, ``posterior.ok`` is ``False``
    and the predictions are NaN (the likelihood is ``-inf`` then): flagged, never a silent number.

    Args:
        kernel: covariance kernel (including its white noise).
        X: inputs ``Z₋``, ``(N, latent_dim)``.
        Y: targets ``Z₊`` (or differences), ``(N, d)``.
        jitter: absolute jitter (see the module docstring).

    Returns:
        The :class:`GPPosterior`.

    Raises:
        Float64Required: JAX is not in float64.

    A latent cycle, its transitions, and the predictive at the training inputs:

    >>> import jax.numpy as jnp
    >>> from bayes_gpdm.dynamics import gpdm_kernel, log_marginal_likelihood, predict, transitions
    >>> t = jnp.linspace(0.0, 2 * jnp.pi, 41)
    >>> Z = jnp.stack([jnp.cos(t), jnp.sin(t)], axis=1)  # z_1 .. z_N, (num_frames, latent_dim)
    >>> X, Y = transitions(Z)  # Z₋, Z₊
    >>> X.shape, Y.shape
    ((40, 2), (40, 2))
    >>> theta = {"log_rbf_variance": 0.0, "log_lengthscale": 0.0,
    ...          "log_linear_variance": -2.0, "log_noise_variance": -8.0}
    >>> kernel = gpdm_kernel(theta)
    >>> posterior = condition(kernel, X, Y)
    >>> mean, var = predict(posterior, X[:3])  # μ(z), σ²(z)
    >>> mean.shape, var.shape
    ((3, 2), (3,))
    >>> bool(posterior.ok), bool(jnp.allclose(mean, Y[:3], atol=1e-3))
    (True, True)
    >>> bool(jnp.isfinite(log_marginal_likelihood(kernel, X, Y)))
    True
    """
    require_float64()
    X, Y = _as_targets(X, Y)
    solver = factorize(training_covariance(kernel, X, jitter))
    alpha = solver.solve(Y)  # K⁻¹ Y
    return GPPosterior(kernel, X, solver, alpha, jnp.asarray(jitter, dtype=alpha.dtype))


def predict(
    posterior: GPPosterior | FITCPosterior,
    Xstar: jax.Array,
    *,
    include_noise: bool = False,
    difference: bool = False,
) -> tuple[jax.Array, jax.Array]:
    """Predictive mean and variance of the next latent point at test inputs ``Xstar``.

    ``μ(z) = k(z, X) K⁻¹ Y`` and ``σ²(z) = k(z, z) - k(z, X) K⁻¹ k(X, z)``,
    computed as ``μ = k(z, X) alpha`` and ``σ² = k(z, z) - ||L⁻¹ k(X, z)||²``. ``σ²`` is the
    variance of the latent function ``f(z)``, shared by the ``d`` output columns; it is clipped
    at zero (rounding can make it slightly negative near training inputs). With
    ``include_noise=True`` it is the variance of a new target, ``σ²(z) + noise + jitter``.

    Args:
        posterior: from :func:`condition` (exact) or :func:`condition_fitc` (FITC: the
            formulas of :class:`FITCPosterior`).
        Xstar: test inputs ``(num_test, latent_dim)``.
        include_noise: add the white-noise variance (and the jitter, which the likelihood counts
            as noise) to ``σ²``.
        difference: the posterior was conditioned on difference targets ``z_{t+1} - z_t``; the
            mean returned is then that of ``z_{t+1}``, ``z + μ(z)`` (the variance is unchanged).

    Returns:
        ``(mean, var)``: ``mean (num_test, d)``, ``var (num_test,)``.
    """
    kernel, X, solver, alpha, jitter = posterior
    Xstar = jnp.atleast_2d(jnp.asarray(Xstar))
    if isinstance(posterior, FITCPosterior):  # X is U, alpha is beta = V C⁻¹ Y
        W = solver.inducing_weights(kernel(X, Xstar))  # w = L_U⁻¹ k(U, z)
        mean = W.T @ alpha  # μ(z) = Q_zX C⁻¹ Y
        var = kernel.diag(Xstar) - solver.explained_variance(W)  # k(z,z) - Q_zX C⁻¹ Q_Xz
    else:
        Ks = kernel(Xstar, X)  # k(z, X), (num_test, N); white noise does not enter
        mean = Ks @ alpha  # μ(z) = k(z, X) K⁻¹ Y
        V = solver.whiten(Ks.T)  # L⁻¹ k(X, z)
        var = kernel.diag(Xstar) - jnp.sum(V * V, axis=0)  # k(z,z) - k(z,X) K⁻¹ k(X,z)
    var = jnp.maximum(var, 0.0)
    if include_noise:
        var = var + kernel.noise_variance() + jitter
    if difference:
        if mean.shape[-1] != Xstar.shape[-1]:
            raise ValueError(
                f"difference=True needs d == latent_dim; got d={mean.shape[-1]}, "
                f"latent_dim={Xstar.shape[-1]}"
            )
        mean = Xstar + mean  # z_{t+1} = z_t + (z_{t+1} - z_t)
    return jnp.where(solver.ok, mean, jnp.nan), jnp.where(solver.ok, var, jnp.nan)
