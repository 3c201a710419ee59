r"""Posterior of the GP classifier's log hyperparameters with emcee.

Scope. The switched model has one GP per state for the dynamics and a GP classifier mapping the
latent position to the state (:mod:`bayes_gpdm.switching.classifier`). Given the state labels
``s`` and the latents ``Z``, the dynamics of state ``s`` see only the transitions that leave
state ``s`` and the classifier sees only the pairs ``(z_t, s_t)``, so the posterior factorises::

    p(θ_1..θ_S, θ_c | Z, s) = Π_s p(θ_s | Z^s) · p(θ_c | Z, s).

Each factor is sampled on its own: the dynamics with
:func:`~bayes_gpdm.inference.ensemble.sample_switched` (``share_hyperparameters=False``), the
classifier here.

Target. ``θ_c = {"log_variance", "log_lengthscale"}``: the natural logs of the variance and
lengthscale of the classifier's RBF kernel, one kernel shared by every latent function (scalars).
The exact marginal ``p(s | Z, θ_c) = ∫ p(s | f) p(f | Z, θ_c) df`` has no closed form; the target
uses the **Laplace approximation** of it, ``log q(s | Z, θ_c)`` (R&W eq. 3.32 / 3.44, computed
by :func:`~bayes_gpdm.switching.classifier.log_marginal_likelihood` at the Newton mode ``f^``)::

    log p(θ_c | s, Z) ≈ log q(s | Z, θ_c) + log p(θ_c) + const,
    log q = -½ f^ᵀ K⁻¹ f^ + log p(s | f^) - ½ log|I + W^½ K W^½|.

The sampler draws from this approximate posterior exactly (up to Monte Carlo error); how far it
is from the exact one is the Laplace approximation's error, not checked here.

Models, as :func:`~bayes_gpdm.switching.classifier.fit_classifier` builds them over the states
present in the labels: two present states give the logistic model (one latent function),
three or more (or ``force_multiclass=True``) the softmax model. With one present state the
classifier is constant and has no hyperparameters: :func:`sample_classifier_hyperparameters`
raises :class:`~bayes_gpdm.switching.classifier.ClassifierError` (use
``fit_classifier(...).params``).

Priors (:func:`classifier_priors`), log-normal as in :mod:`.priors`::

    log σ²_c ~ Normal(0, 1.5²)            (logits of order one; 95 % in ×/÷ 19 about 1),
    log ℓ_c  ~ Normal(log d_med, 1.5²)    (d_med: median pairwise distance of Z).

Both priors are needed for a proper posterior: as ``ℓ → 0`` (independent points) and as
``ℓ → ∞`` (one shared value for every point) ``log q`` tends to finite constants, and for
(nearly) separable labels it rises or stays flat as the variance grows (larger logits fit the
labels better). The lengthscale prior is relative to the data's scale, as the GPDM's is.

Evaluation. The label vector must be concrete (it fixes the targets of the likelihood), so the
log density handed to :func:`~bayes_gpdm.inference.ensemble.sample_hyperparameters` is a closure
over the labels, cached on them (one compiled function per label vector and shapes; ``Z`` and
the priors are traced arguments). emcee's batched call is a ``jit(vmap)`` of the Newton mode
search (a ``lax.while_loop``): it vmaps, and each batch iterates until its slowest walker has
converged (typically about five Newton steps; all walkers of a batch cost the same). Sampling
runs with one BLAS thread (see :func:`_single_threaded_blas`).
"""

from __future__ import annotations

import contextlib
import functools
import warnings
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..config import require_float64
from ..switching.classifier import (
    THETA_KEYS,
    ClassifierError,
    ClassifierParams,
    check_points,
    check_states,
    default_theta,
    fit_classifier,
    laplace_mode,
    log_marginal_likelihood,
)
from .ensemble import EnsembleResult, sample_hyperparameters
from .priors import LogNormalPrior, log_prior

#: Default prior sd (log scale) of the classifier's RBF variance (centred at log 1).
CLASSIFIER_VARIANCE_SD = 1.5
#: Default prior sd (log scale) of the classifier's lengthscale (centred at log d_med).
CLASSIFIER_LENGTHSCALE_SD = 1.5
#: Draws per vmapped batch of mode searches in :func:`classifier_params_for_draws`.
_DRAW_BATCH = 64


# --------------------------------------------------------------------------- BLAS threads


@contextlib.contextmanager
def _single_threaded_blas() -> Iterator[None]:
    """One BLAS thread while sampling (with ``threadpoolctl`` when it is installed).

    The triangular solves with matrix right-hand sides of the softmax model go to OpenBLAS
    ``dtrsm`` through jaxlib's LAPACK kernels; on ``n x n`` blocks of a few dozen rows its threads
    gain nothing, and on a loaded machine their hand-offs cost milliseconds per call (measured: a
    batched 12 x 39 x 39 solve 1-45 ms with two threads, 0.2-0.4 ms with one).
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - optional
        yield
        return
    with threadpool_limits(limits=1, user_api="blas"):
        yield


# --------------------------------------------------------------------------- priors


def classifier_priors(
    Z,
    *,
    variance_sd: float = CLASSIFIER_VARIANCE_SD,
    lengthscale_sd: float = CLASSIFIER_LENGTHSCALE_SD,
) -> dict[str, LogNormalPrior]:
    """Log-normal priors of ``θ_c`` centred on the classifier's ``default_theta``.

    ``log σ² ~ N(0, variance_sd²)``, ``log ℓ ~ N(log d_med, lengthscale_sd²)`` with ``d_med`` the
    median pairwise distance of the training points (see the module docstring).

    Args:
        Z: training points ``(num_frames, latent_dim)``.
        variance_sd: log-scale sd of the RBF variance.
        lengthscale_sd: log-scale sd of the lengthscale.

    Returns:
        ``{"log_variance": LogNormalPrior, "log_lengthscale": LogNormalPrior}``.
    """
    centre = default_theta(Z)
    sds = {"log_variance": variance_sd, "log_lengthscale": lengthscale_sd}
    return {k: LogNormalPrior(float(centre[k][0]), float(sds[k])) for k in THETA_KEYS}


def _check_priors(priors: Mapping[str, LogNormalPrior]) -> dict[str, LogNormalPrior]:
    missing = [k for k in THETA_KEYS if k not in priors]
    extra = [k for k in priors if k not in THETA_KEYS]
    if missing or extra:
        raise ClassifierError(
            f"classifier priors need exactly the keys {THETA_KEYS}; "
            f"missing {missing}, unexpected {extra}"
        )
    return {k: priors[k] for k in THETA_KEYS}


@dataclass(frozen=True)
class _LogPrior:
    """Hashable ``log p(θ_c)`` for ``fit_classifier(log_prior=...)`` (a static jit argument).

    Equal priors give equal objects, so repeated fits reuse one compiled gradient.
    """

    items: tuple[tuple[str, float, float], ...]

    @classmethod
    def of(cls, priors: Mapping[str, LogNormalPrior]) -> _LogPrior:
        return cls(tuple((k, float(priors[k].mean), float(priors[k].sd)) for k in THETA_KEYS))

    def __call__(self, theta: Mapping[str, jax.Array]) -> jax.Array:
        return log_prior(theta, {k: LogNormalPrior(m, s) for k, m, s in self.items})


# --------------------------------------------------------------------------- log density


def classifier_log_posterior(
    theta: Mapping[str, jax.Array],
    Z: jax.Array,
    labels,
    priors: Mapping[str, LogNormalPrior],
    *,
    likelihood: str,
    num_classes: int,
    jitter: float = 1e-6,
    max_iter: int = 100,
    tol: float = 1e-9,
) -> jax.Array:
    r"""Unnormalised Laplace-approximate log posterior of the classifier's log hyperparameters.

    .. math::

        \log p(\theta_c | s, Z) \approx \log q(s | Z, \theta_c) + \log p(\theta_c) + \text{const}

    with ``log q`` the Laplace approximate log marginal likelihood (R&W eq. 3.32 / 3.44) of
    :func:`~bayes_gpdm.switching.classifier.log_marginal_likelihood` and ``log p`` the
    log-normal priors. Pure and jittable in ``theta``, ``Z`` and ``priors``; ``labels`` must be
    concrete. ``-inf`` where ``log q`` is not finite.

    Args:
        theta: ``{"log_variance": (), "log_lengthscale": ()}``.
        Z: training points ``(num_frames, latent_dim)``.
        labels: internal class indices ``(num_frames,)`` in ``0..num_classes-1`` (concrete).
        priors: a :class:`~bayes_gpdm.inference.priors.LogNormalPrior` per key of ``theta``.
        likelihood: ``"logistic"`` or ``"softmax"``.
        num_classes: number of classes of the model.
        jitter: value added to the diagonal of ``K``.
        max_iter: maximum Newton steps of the mode search.
        tol: Newton tolerance on the step in ``f``.

    Returns:
        The scalar log density.
    """
    value = log_marginal_likelihood(
        theta,
        Z,
        labels,
        likelihood=likelihood,
        num_classes=num_classes,
        jitter=jitter,
        max_iter=max_iter,
        tol=tol,
    )
    return value + log_prior(theta, priors)


@functools.cache
def _target(likelihood: str, labels: tuple[int, ...], num_classes: int, jitter, max_iter, tol):
    """``(theta, Z, priors) -> log density`` closed over concrete labels, one object per labels.

    The emcee driver caches its compiled batch function on the function object, so the same
    labels (and options) reuse one compilation.
    """
    labels_np = np.asarray(labels, dtype=np.int64)

    def logdensity(theta, Z, priors):
        return classifier_log_posterior(
            theta,
            Z,
            labels_np,
            priors,
            likelihood=likelihood,
            num_classes=num_classes,
            jitter=jitter,
            max_iter=max_iter,
            tol=tol,
        )

    return logdensity


# --------------------------------------------------------------------------- model choice


@dataclass(frozen=True)
class _Setup:
    Z: np.ndarray
    states: np.ndarray
    present: tuple[int, ...]
    labels: np.ndarray
    likelihood: str

    @property
    def num_classes(self) -> int:
        return len(self.present)


def _setup(Z, states, num_states: int, force_multiclass: bool) -> _Setup:
    """Validate and choose the model as :func:`fit_classifier` does (present states only)."""
    Z = check_points(Z, "Z")
    states = check_states(states, Z.shape[0], num_states)
    present = tuple(int(s) for s in np.unique(states))
    if len(present) == 1:
        raise ClassifierError(
            f"only state {present[0]} occurs in the labels: the classifier is constant and has "
            "no hyperparameters to sample; use fit_classifier(...).params"
        )
    labels = np.searchsorted(np.asarray(present), states)
    likelihood = "logistic" if len(present) == 2 and not force_multiclass else "softmax"
    return _Setup(Z, states, present, labels, likelihood)


# --------------------------------------------------------------------------- sampler


def sample_classifier_hyperparameters(
    Z,
    states,
    num_states: int,
    *,
    seed: int | tuple[int, ...],
    priors: Mapping[str, LogNormalPrior] | None = None,
    theta_map: Mapping[str, float] | None = None,
    force_multiclass: bool = False,
    jitter: float = 1e-6,
    max_newton_iter: int = 100,
    newton_tol: float = 1e-9,
    **kwargs,
) -> EnsembleResult:
    """Sample ``p(θ_c | s, Z) ∝ q(s | Z, θ_c) p(θ_c)`` with independent emcee ensembles.

    The log density is :func:`classifier_log_posterior` (Laplace-approximate marginal, see the
    module docstring); sampling is :func:`~bayes_gpdm.inference.ensemble.sample_hyperparameters`
    (run length by the autocorrelation time, burn-in, thinning, R-hat over ensembles).

    Args:
        Z: training points ``(num_frames, latent_dim)``.
        states: integer states ``(num_frames,)`` in ``0..num_states-1``; the model is built over
            the present states (logistic for two, softmax for more).
        num_states: size of the state alphabet.
        seed: seed of the run (see :func:`~bayes_gpdm.inference.ensemble.sample_hyperparameters`).
        priors: ``{"log_variance", "log_lengthscale"}`` log-normal priors; default
            :func:`classifier_priors` of ``Z``.
        theta_map: centre of the starting balls; default the MAP,
            ``fit_classifier(..., log_prior=log p(θ_c)).theta`` (L-BFGS-B within the fit's
            bounds).
        force_multiclass: use the softmax model with two present states too.
        jitter: value added to the diagonal of ``K``.
        max_newton_iter: maximum Newton steps per mode search.
        newton_tol: Newton tolerance on the step in ``f``.
        **kwargs: passed to ``sample_hyperparameters`` (``max_steps``, ``check_every``,
            ``num_ensembles``, ``num_walkers``, ``backend_path``, ``progress``, ``warn``, ...).

    Returns:
        An :class:`~bayes_gpdm.inference.ensemble.EnsembleResult` over ``("log_lengthscale",
        "log_variance")`` (``ravel_pytree`` order).

    Raises:
        ClassifierError: bad ``Z`` / ``states`` / priors, or only one state present.
    """
    require_float64()
    setup = _setup(Z, states, num_states, force_multiclass)
    priors = _check_priors(classifier_priors(setup.Z) if priors is None else priors)
    logdensity = _target(
        setup.likelihood,
        tuple(int(c) for c in setup.labels),
        setup.num_classes,
        float(jitter),
        int(max_newton_iter),
        float(newton_tol),
    )
    with _single_threaded_blas():
        if theta_map is None:  # the MAP of the same target (fit within the fit's bounds)
            clf = fit_classifier(
                setup.Z,
                setup.states,
                num_states,
                force_multiclass=force_multiclass,
                log_prior=_LogPrior.of(priors),
                jitter=jitter,
                max_newton_iter=max_newton_iter,
                newton_tol=newton_tol,
            )
            theta_map = {k: clf.theta[k][0] for k in THETA_KEYS}
        theta_map = {k: jnp.asarray(theta_map[k], jnp.float64).reshape(()) for k in THETA_KEYS}
        return sample_hyperparameters(
            logdensity,
            theta_map=theta_map,
            seed=seed,
            args=(jnp.asarray(setup.Z), priors),
            **kwargs,
        )


# --------------------------------------------------------------------------- draws -> params


@functools.partial(
    jax.jit, static_argnames=("likelihood", "labels", "num_classes", "jitter", "max_iter", "tol")
)
def _modes_for_draws(
    log_variance, log_lengthscale, Z, *, likelihood, labels, num_classes, jitter, max_iter, tol
):
    """``alpha (num_draws, C, n)`` and ``converged (num_draws,)`` of the Laplace mode per draw."""
    labels_np = np.asarray(labels, dtype=np.int64)

    def one(th):
        lv, ll = th
        mode = laplace_mode(
            {"log_variance": lv, "log_lengthscale": ll},
            Z,
            labels_np,
            likelihood=likelihood,
            num_classes=num_classes,
            jitter=jitter,
            max_iter=max_iter,
            tol=tol,
        )
        return mode.alpha, mode.converged

    return jax.lax.map(one, (log_variance, log_lengthscale), batch_size=_DRAW_BATCH)


def _flat_draws(theta_draws) -> tuple[np.ndarray, np.ndarray]:
    if hasattr(theta_draws, "theta_draws"):  # an EnsembleResult
        theta_draws = theta_draws.theta_draws()
    if not isinstance(theta_draws, Mapping) or any(k not in theta_draws for k in THETA_KEYS):
        raise ClassifierError(
            f"theta_draws must be a mapping with keys {THETA_KEYS} (or an EnsembleResult)"
        )
    lv = np.asarray(theta_draws["log_variance"], dtype=np.float64)
    ll = np.asarray(theta_draws["log_lengthscale"], dtype=np.float64)
    if lv.shape != ll.shape or lv.size == 0:
        raise ClassifierError(
            "theta_draws['log_variance'] and ['log_lengthscale'] must be non-empty arrays of one "
            f"shape (one scalar per draw); got {lv.shape} and {ll.shape}"
        )
    if not (np.all(np.isfinite(lv)) and np.all(np.isfinite(ll))):
        raise ClassifierError("theta_draws contains non-finite values")
    return lv.reshape(-1), ll.reshape(-1)


def classifier_params_for_draws(
    Z,
    states,
    num_states: int,
    theta_draws: Mapping[str, Any] | EnsembleResult,
    *,
    force_multiclass: bool = False,
    jitter: float = 1e-6,
    max_newton_iter: int = 100,
    newton_tol: float = 1e-9,
) -> ClassifierParams:
    """Classifier parameters for every posterior draw of ``θ_c``, batched over draws.

    For each draw ``θ⁽ⁱ⁾`` the Laplace mode ``f^⁽ⁱ⁾`` is found (R&W Algorithm 3.1 / 3.3) and
    ``alpha⁽ⁱ⁾ = K_θ⁽ⁱ⁾⁻¹ f^⁽ⁱ⁾`` stored with ``θ⁽ⁱ⁾``, as
    :attr:`~bayes_gpdm.switching.classifier.GPClassifier.params` does for one ``θ``. Every leaf
    gets a leading ``num_draws`` axis, so ``jax.vmap(state_logits_mean, in_axes=(0, None))(
    params, z)`` gives the ``(num_draws, num_states)`` logits at ``z``.

    Args:
        Z: training points ``(num_frames, latent_dim)`` (those the draws were sampled with).
        states: training states ``(num_frames,)``.
        num_states: size of the state alphabet.
        theta_draws: ``{"log_variance", "log_lengthscale"}`` arrays of one shape (flattened to
            ``(num_draws,)``, e.g. ``EnsembleResult.theta_draws()``), or an
            :class:`~bayes_gpdm.inference.ensemble.EnsembleResult`.
        force_multiclass: use the softmax model with two present states (as when sampling).
        jitter: value added to the diagonal of ``K``.
        max_newton_iter: maximum Newton steps per mode search.
        newton_tol: Newton tolerance on the step in ``f``.

    Returns:
        :class:`~bayes_gpdm.switching.classifier.ClassifierParams` with ``Z (num_draws, n,
        latent_dim)``, ``alpha (num_draws, C, n)`` (``C = 1`` logistic), ``log_variance`` and
        ``log_lengthscale (num_draws, 1)``, ``present (num_draws, C_eff)``, ``base_logits
        (num_draws, num_states)``. A ``RuntimeWarning`` names draws whose Newton search did not
        converge.

    Raises:
        ClassifierError: bad inputs, or only one state present (use ``fit_classifier(...).params``).
    """
    require_float64()
    setup = _setup(Z, states, num_states, force_multiclass)
    lv, ll = _flat_draws(theta_draws)
    Zj = jnp.asarray(setup.Z)
    with _single_threaded_blas():
        alpha, converged = _modes_for_draws(
            jnp.asarray(lv),
            jnp.asarray(ll),
            Zj,
            likelihood=setup.likelihood,
            labels=tuple(int(c) for c in setup.labels),
            num_classes=setup.num_classes,
            jitter=float(jitter),
            max_iter=int(max_newton_iter),
            tol=float(newton_tol),
        )
        converged = np.asarray(converged)
    bad = np.flatnonzero(~converged)
    if bad.size:
        warnings.warn(
            f"the Newton mode search did not converge for {bad.size} of {lv.size} draws "
            f"(first: {bad[:5].tolist()}); raise max_newton_iter",
            RuntimeWarning,
            stacklevel=2,
        )
    num_draws = lv.size
    present = jnp.asarray(setup.present, dtype=jnp.int32)
    return ClassifierParams(
        Z=jnp.broadcast_to(Zj, (num_draws,) + Zj.shape),
        alpha=alpha,
        log_variance=jnp.asarray(lv)[:, None],
        log_lengthscale=jnp.asarray(ll)[:, None],
        present=jnp.broadcast_to(present, (num_draws,) + present.shape),
        base_logits=jnp.full((num_draws, num_states), -jnp.inf),
    )
