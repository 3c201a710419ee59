"""Model comparison: pointwise predictive log densities of the GP dynamics, held-out ELPD with
its Monte-Carlo error, PSIS-LOO (ArviZ) and paired model differences.

Notation as in :mod:`bayes_gpdm.dynamics.gp`: transitions ``x_i -> y_i`` (rows of ``X = Z₋``,
``Y = Z₊``, ``(N, latent_dim)``), ``K = k(X, X) + (noise + jitter) I`` shared by the ``d`` output
columns, posterior draws ``θ_m``, ``m = 1..M`` (``num_draws``). Densities are in nats.

Two predictive scores, both sums over transitions of ``elpd_i = log p(y_i | ...)``:

* **held out** (train on one clip, score the transitions of another):
  ``elpd = Σ_j log 1/M Σ_m p(y*_j | X, Y, θ_m)``, the one-step posterior predictive of each
  test transition (:func:`heldout_pointwise`, :func:`elpd_heldout`);
* **leave-one-out** on the training transitions: the GP likelihood does not factorise over
  transitions (they share ``K``), so the pointwise log-likelihood for PSIS-LOO is the exact
  conditional ``log p(y_i | y_-i, θ)`` (:func:`loo_pointwise`; Bürkner, Gabry & Vehtari 2021),
  and PSIS (:func:`psis_loo`) removes the dependence of ``θ`` on ``y_i``.

Pointwise functions take one ``θ`` (a dict of scalar log hyperparameters, see
:data:`~bayes_gpdm.dynamics.kernels.GPDM_PARAMS`) and are pure and jitted (compiled once per shape);
:func:`pointwise_over_draws` maps them over posterior draws with one compiled program per shape.
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Callable, Mapping

import jax
import jax.numpy as jnp
import numpy as np
from scipy.special import logsumexp

from ..config import require_float64
from ..dynamics.gp import DEFAULT_JITTER, condition, fitc_solver, predict, training_covariance
from ..dynamics.kernels import gpdm_kernel
from ..dynamics.solver import LOG_2PI, factorize
from ..dynamics.theta import by_state, for_state
from ..errors import BayesGPDMError
from .diagnostics import walker_major

# --------------------------------------------------------------------------- checks


def _pairs(X, Y, what: str = "X, Y") -> tuple[jax.Array, jax.Array]:
    """``X (N, latent_dim)``, ``Y (N, d)`` as float arrays (shapes are static under jit)."""
    X = jnp.asarray(X, dtype=jnp.float64)
    Y = jnp.asarray(Y, dtype=jnp.float64)
    if Y.ndim == 1:
        Y = Y[:, None]
    if X.ndim != 2 or Y.ndim != 2 or X.shape[0] != Y.shape[0] or X.shape[0] < 1:
        raise BayesGPDMError(
            f"{what} must be (N >= 1, latent_dim) and (N, d) with the same N; "
            f"got {X.shape} and {Y.shape}"
        )
    return X, Y


def _per_state_theta(theta, num_states: int) -> list:
    """One θ per state from the model's θ (leaves ``()`` shared or ``(num_states,)``)."""
    if not isinstance(theta, Mapping):
        raise BayesGPDMError(
            "theta must be one mapping whose leaves are () (shared) or (num_states,) (per state)"
        )
    theta = by_state(theta, num_states)  # checks every leaf is () or (num_states,)
    return [for_state(theta, s) for s in range(num_states)]


def _finite_or_neg_inf(value: jax.Array, ok: jax.Array) -> jax.Array:
    return jnp.where(ok & jnp.isfinite(value), value, -jnp.inf)


# --------------------------------------------------------------------------- pointwise LOO


@functools.partial(jax.jit, static_argnames=("jitter",))
def loo_pointwise(theta, X, Y, *, jitter: float = DEFAULT_JITTER) -> jax.Array:
    """Exact GP leave-one-out log predictive density of every training transition given ``θ``.

    Rasmussen & Williams (2006, eqs. 5.10-5.12): with ``K = k(X, X) + (noise + jitter) I``,
    ``α = K⁻¹ Y`` and ``c_i = [K⁻¹]_ii``, the predictive of ``y_i`` from the other ``N - 1``
    transitions (noise included) has, per output column,
    ``μ_i = y_i - α_i / c_i`` and ``σ_i² = 1 / c_i``, so
    ``log p(y_i | y_-i, θ) = Σ_columns [-1/2 log 2π + 1/2 log c_i - α_ic² / (2 c_i)]``
    (the ``d`` columns share ``K`` and are independent given ``θ``).

    This is the pointwise log-likelihood for PSIS-LOO of a non-factorised model (Bürkner, Gabry &
    Vehtari 2021, "Efficient leave-one-out cross-validation for Bayesian non-factorized normal
    and Student-t models"): ``p(Y | θ) = p(y_-i | θ) p(y_i | y_-i, θ)``, so the importance
    ratios from the full posterior to the one without ``y_i`` are ``1 / p(y_i | y_-i, θ)``, and
    ``p(y_i | y_-i) ≈ Σ_m w_im p(y_i | y_-i, θ_m)`` with PSIS-smoothed ``w_im ∝ 1/p(y_i|y_-i,θ_m)``.

    Whether targets are next points or differences does not matter (the shift by ``x_i`` has a
    unit Jacobian). Pure and jitted; ``-inf`` everywhere when the Cholesky factorisation fails
    and wherever the result is not finite.

    Args:
        theta: log hyperparameters (dict of scalars).
        X: inputs ``(N, latent_dim)``.
        Y: targets ``(N, d)``.
        jitter: absolute diagonal jitter (as in the likelihood).

    Returns:
        ``(N,)`` log densities ``log p(y_i | y_-i, θ)``.
    """
    X, Y = _loo_pairs(X, Y)
    solver = factorize(training_covariance(gpdm_kernel(theta), X, jitter))  # K = L Lᵀ
    Linv = solver.inverse_factor()  # L⁻¹
    c = jnp.sum(Linv * Linv, axis=0)  # [K⁻¹]_ii = Σ_k (L⁻¹)_ki²
    return _loo_closed_form(solver.solve(Y), c, solver.ok)  # α = K⁻¹ Y


def _loo_pairs(X, Y):
    """``(X, Y)`` as 2-D arrays with at least 2 transitions (leave-one-out needs them)."""
    X, Y = _pairs(X, Y)
    if Y.shape[0] < 2:
        raise BayesGPDMError(f"leave-one-out needs at least 2 transitions, got {Y.shape[0]}")
    return X, Y


def _loo_closed_form(alpha, c, ok) -> jax.Array:
    """``Σ_columns [-1/2 log 2π + 1/2 log c_i - α_ic² / (2 c_i)]`` with ``α = C⁻¹ Y`` and
    ``c_i = [C⁻¹]_ii``; ``-inf`` where not finite or the factorisation failed.
    """
    d = alpha.shape[1]
    value = -0.5 * d * LOG_2PI + 0.5 * d * jnp.log(c) - 0.5 * jnp.sum(alpha**2, axis=1) / c
    return _finite_or_neg_inf(value, ok)


@functools.partial(jax.jit, static_argnames=("jitter",))
def loo_pointwise_fitc(theta, X, Y, U, *, jitter: float = DEFAULT_JITTER) -> jax.Array:
    """:func:`loo_pointwise` of the FITC model with inducing inputs ``U``, in ``O(N M²)``.

    The same closed form for the Gaussian ``N(Y[:, j] | 0, C)`` with the FITC covariance ``C``
    (:class:`~bayes_gpdm.dynamics.solver.FITCSolver`): ``α = C⁻¹ Y``, ``c_i = [C⁻¹]_ii``
    (:meth:`~bayes_gpdm.dynamics.solver.FITCSolver.inverse_diag`), and
    ``log p(y_i | y_-i, θ) = Σ_columns [-1/2 log 2π + 1/2 log c_i - α_ic² / (2 c_i)]``: the
    pointwise log-likelihood for PSIS-LOO of a posterior sampled with the FITC likelihood.
    ``-inf`` everywhere when the factorisation fails.

    Args:
        theta: log hyperparameters (dict of scalars).
        X: inputs ``(N, latent_dim)``.
        Y: targets ``(N, d)``.
        U: inducing inputs ``(M, latent_dim)`` (the ones the posterior was sampled with).
        jitter: absolute diagonal jitter (as in the likelihood).

    Returns:
        ``(N,)`` log densities ``log p(y_i | y_-i, θ)``.
    """
    X, Y = _loo_pairs(X, Y)
    solver = fitc_solver(gpdm_kernel(theta), X, U, jitter=jitter)
    return _loo_closed_form(solver.solve(Y), solver.inverse_diag(), solver.ok)  # α, [C⁻¹]_ii


@functools.partial(jax.jit, static_argnames=("jitter",))
def loo_pointwise_switched(theta, per_state, *, jitter: float = DEFAULT_JITTER) -> jax.Array:
    """:func:`loo_pointwise` of the switched model, state by state, concatenated.

    Given the labels the switched likelihood factorises over states,
    ``p(Y | θ) = Π_s p(Y_s | X_s, θ_s)``, so leaving out transition ``i`` of state ``s`` only
    changes that state's GP: ``p(y_i | y_-i, θ) = p(y_i | Y_s without y_i, θ_s)``.

    Order: state 0's transitions in the order of ``per_state[0]``, then state 1's, ... (the
    "state-major" order). Sets built by :func:`~bayes_gpdm.switching.model.state_transitions`
    keep the transitions of each state in their order of appearance, so
    :func:`from_state_major` puts the values back in transition order.

    Args:
        theta: the model's θ (:mod:`bayes_gpdm.dynamics.theta`: leaves ``()`` shared by the
            states or ``(num_states,)``).
        per_state: ``[(X_s, Y_s), ...]``, each state with at least 2 transitions.
        jitter: absolute diagonal jitter.

    Returns:
        ``(Σ_s N_s,)`` log densities in state-major order.
    """
    per_state = list(per_state)
    if not per_state:
        raise BayesGPDMError("per_state holds no transition set")
    thetas = _per_state_theta(theta, len(per_state))
    return jnp.concatenate(
        [loo_pointwise(t, X, Y, jitter=jitter) for t, (X, Y) in zip(thetas, per_state, strict=True)]
    )


def loo_terms_switched(theta, per_state, *, jitter: float = DEFAULT_JITTER) -> jax.Array:
    """:func:`loo_pointwise_switched` and the standardised leave-one-out residuals, in one pass.

    Column 0 is ``log p(y_i | y_-i, θ)`` (the same operations as :func:`loo_pointwise`), and
    columns ``1..d`` are ``r_ic = (y_ic - μ_-i,c) / σ_-i = α_ic / √c_i`` (R&W eqs. 5.10-5.12:
    ``μ_-i = y_i - α_i / c_i``, ``σ²_-i = 1 / c_i``), so ``Φ(r_ic)`` is the leave-one-out
    predictive CDF at the observed value given ``θ`` (:func:`loo_pit`). One array, so that
    :func:`pointwise_over_draws` maps it as any pointwise function; NaN residuals where a
    factorisation failed.

    Returns:
        ``(Σ_s N_s, 1 + d)`` in state-major order.
    """
    per_state = list(per_state)
    if not per_state:
        raise BayesGPDMError("per_state holds no transition set")
    parts = []
    for t, (X, Y) in zip(_per_state_theta(theta, len(per_state)), per_state, strict=True):
        X, Y = _loo_pairs(X, Y)
        solver = factorize(training_covariance(gpdm_kernel(t), X, jitter))
        Linv = solver.inverse_factor()
        c = jnp.sum(Linv * Linv, axis=0)
        alpha = solver.solve(Y)
        r = jnp.where(solver.ok, alpha / jnp.sqrt(c)[:, None], jnp.nan)
        parts.append(jnp.concatenate([_loo_closed_form(alpha, c, solver.ok)[:, None], r], axis=1))
    return jnp.concatenate(parts)


def loo_pit(log_lik, residuals, *, reff: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """LOO-PIT: the leave-one-out predictive CDF of each training target at its value.

    ``u_ic = Σ_m w_im Φ(r_icm)`` over the posterior draws ``m``, with ``r`` the standardised
    leave-one-out residuals of :func:`loo_terms_switched` and ``w_im`` the Pareto-smoothed
    importance weights of PSIS-LOO, ``∝ 1 / p(y_i | y_-i, θ_m)`` (:func:`arviz.psislw`;
    Gabry et al. 2019 for LOO-PIT, Vehtari et al. 2024 for the smoothing): the closed-form
    Gaussian CDF replaces the predictive draws of :func:`arviz.loo_pit`. Uniform when the
    model is calibrated; unreliable where the point's Pareto ``k`` exceeds 0.7.

    Args:
        log_lik: ``(..., n)`` ``log p(y_i | y_-i, θ_m)``, the draw axes first.
        residuals: ``(..., n, d)`` at the same draws.
        reff: relative efficiency of the draws (PSIS).

    Returns:
        ``(u (n, d), pareto_k (n,))``.
    """
    import arviz as az
    from scipy.special import ndtr

    ll = np.asarray(log_lik, dtype=np.float64)
    r = np.asarray(residuals, dtype=np.float64)
    n, d = r.shape[-2:]
    ll = ll.reshape(-1, n)
    r = r.reshape(-1, n, d)
    bad = ~np.isfinite(ll)
    if bad.all():
        return np.full((n, d), np.nan), np.full(n, np.inf)
    # a failed draw (its full likelihood -inf too: it is not a posterior draw) gets no weight
    neg = np.where(bad, np.min(-ll[~bad]) - 1e3, -ll)
    lw, k = az.psislw(neg.T, reff=reff)  # (n, M) normalised log weights
    w = np.exp(np.asarray(lw)).T  # (M, n)
    w = np.where(bad, 0.0, w)
    w = w / np.maximum(w.sum(axis=0, keepdims=True), np.finfo(float).tiny)
    with np.errstate(invalid="ignore"):
        cdf = np.where(np.isfinite(r), ndtr(r), 0.0)
    return np.einsum("mn,mnd->nd", w, cdf), np.asarray(k, dtype=np.float64)


def state_major_order(states) -> np.ndarray:
    """Transition indices in state-major order: ``order[k]`` is the transition behind entry ``k``.

    ``states`` gives the (source-frame) state of every transition in transition order, e.g. the
    concatenation over clips of ``s_t`` for ``t = 1 .. N_clip - 1``. A stable sort, matching the
    order of :func:`~bayes_gpdm.switching.model.state_transitions`.
    """
    states = np.asarray(states)
    if states.ndim != 1 or not np.issubdtype(states.dtype, np.integer):
        raise BayesGPDMError(
            f"states must be a 1-D integer array, got {states.dtype} {states.shape}"
        )
    return np.argsort(states, kind="stable")


def from_state_major(values, states) -> np.ndarray:
    """Put state-major values (last axis) back in transition order.

    ``out[..., order[k]] = values[..., k]`` with ``order = state_major_order(states)``.
    """
    values = np.asarray(values)
    order = state_major_order(states)
    if values.shape[-1] != order.size:
        raise BayesGPDMError(
            f"values have {values.shape[-1]} entries on their last axis, states {order.size}"
        )
    out = np.empty_like(values)
    out[..., order] = values
    return out


# --------------------------------------------------------------------------- held out


def _one_step_log_density(theta, X, Y, Xtest, Ytest, difference: bool, jitter: float):
    post = condition(gpdm_kernel(theta), X, Y, jitter=jitter)
    mean, var = predict(post, Xtest, include_noise=True, difference=difference)
    d = Ytest.shape[1]
    r2 = jnp.sum((Ytest - mean) ** 2, axis=1)
    value = -0.5 * (d * (LOG_2PI + jnp.log(var)) + r2 / var)  # Σ_columns log N(y; μ, σ²)
    return _finite_or_neg_inf(value, post.ok)


@functools.partial(jax.jit, static_argnames=("difference", "jitter"))
def heldout_pointwise(
    theta, X, Y, Xtest, Ytest, *, difference: bool = False, jitter: float = DEFAULT_JITTER
) -> jax.Array:
    """One-step log predictive density of test transitions given the training set and ``θ``.

    ``log p(y*_j | x*_j, X, Y, θ) = Σ_columns log N(y*_jc; μ_c(x*_j), σ²(x*_j) + noise + jitter)``
    with ``μ``, ``σ²`` of :func:`~bayes_gpdm.dynamics.gp.predict` (noise included, one variance
    shared by the ``d`` columns).

    Args:
        theta: log hyperparameters (dict of scalars).
        X: training inputs ``(N, latent_dim)``.
        Y: training targets ``(N, d)``: next points, or differences when ``difference``.
        Xtest: test inputs ``(N_test, latent_dim)``.
        Ytest: test **next points** ``z_{t+1}`` ``(N_test, d)`` whatever ``difference`` (the
            density of ``z_{t+1}`` equals that of ``z_{t+1} - z_t``: unit Jacobian).
        difference: the training targets are differences.
        jitter: absolute diagonal jitter.

    Returns:
        ``(N_test,)`` log densities; ``-inf`` where the Cholesky factorisation failed or the
        value is not finite.
    """
    X, Y = _pairs(X, Y)
    Xtest, Ytest = _pairs(Xtest, Ytest, "Xtest, Ytest")
    if Xtest.shape[1] != X.shape[1] or Ytest.shape[1] != Y.shape[1]:
        raise BayesGPDMError(
            f"test transitions {Xtest.shape} -> {Ytest.shape} do not match the training "
            f"dimensions {X.shape} -> {Y.shape}"
        )
    return _one_step_log_density(theta, X, Y, Xtest, Ytest, difference, jitter)


def heldout_pointwise_switched(
    theta,
    per_state,
    Xtest,
    Ytest,
    test_states,
    *,
    difference: bool = False,
    jitter: float = DEFAULT_JITTER,
) -> jax.Array:
    """:func:`heldout_pointwise` of the switched model: test transition ``j`` uses the GP of
    state ``s_j = test_states[j]`` (the state of its source point, e.g. from the classifier).

    ``log p(y*_j | x*_j, s_j, θ) = log N(y*_j; μ_s(x*_j), σ²_s(x*_j) + noise_s + jitter)`` with
    ``s = s_j``.
    The state is taken as given (a plug-in); a classifier's uncertainty about it is not
    integrated over. Every state's GP is evaluated at all test inputs and one is selected per
    transition (``num_states`` predictive solves, jitted).

    Args:
        theta: the model's θ (leaves ``()`` shared or ``(num_states,)``).
        per_state: ``[(X_s, Y_s), ...]`` training transitions per state.
        Xtest: test inputs ``(N_test, latent_dim)``.
        Ytest: test next points ``(N_test, d)``.
        test_states: ``(N_test,)`` integer states in ``[0, num_states)``.
        difference: training targets are differences.
        jitter: absolute diagonal jitter.

    Returns:
        ``(N_test,)`` log densities in test order.
    """
    if not isinstance(test_states, jax.core.Tracer):  # concrete states: check the range
        s = test_states = np.asarray(test_states)
        num_states = len(list(per_state))
        if s.size and (s.min() < 0 or s.max() >= num_states):
            raise BayesGPDMError(
                f"test_states must lie in [0, {num_states}), got {s.min()}..{s.max()}"
            )
    return _heldout_switched(
        theta, list(per_state), Xtest, Ytest, test_states, difference=difference, jitter=jitter
    )


@functools.partial(jax.jit, static_argnames=("difference", "jitter"))
def _heldout_switched(theta, per_state, Xtest, Ytest, test_states, *, difference, jitter):
    if not per_state:
        raise BayesGPDMError("per_state holds no transition set")
    thetas = _per_state_theta(theta, len(per_state))
    Xtest, Ytest = _pairs(Xtest, Ytest, "Xtest, Ytest")
    if test_states.shape != (Xtest.shape[0],) or not jnp.issubdtype(test_states.dtype, jnp.integer):
        raise BayesGPDMError(
            f"test_states must be ({Xtest.shape[0]},) integers, got {test_states.dtype} "
            f"{test_states.shape}"
        )
    rows = jnp.stack(
        [
            heldout_pointwise(t, X, Y, Xtest, Ytest, difference=difference, jitter=jitter)
            for t, (X, Y) in zip(thetas, per_state, strict=True)
        ]
    )  # (num_states, N_test)
    return jnp.take_along_axis(rows, test_states[None, :], axis=0)[0]


@functools.partial(jax.jit, static_argnames=("difference", "jitter"))
def heldout_state_moments(
    theta, per_state, Xtest, *, difference: bool = False, jitter=DEFAULT_JITTER
):
    """Every state's one-step predictive at every test input, as moments.

    ``y*_j | x*_j, s, θ ~ N(μ_s(x*_j), σ²_s(x*_j) I)`` for each state ``s``, noise and jitter in
    ``σ²`` and ``μ`` a next point whatever ``difference``. NaN where a state's factorisation
    failed.

    Args:
        theta: the model's θ (leaves ``()`` shared or ``(num_states,)``).
        per_state: ``[(X_s, Y_s), ...]`` training transitions per state.
        Xtest: test inputs ``(N_test, latent_dim)``.
        difference: training targets are differences.
        jitter: absolute diagonal jitter.

    Returns:
        ``(mean (num_states, N_test, d), variance (num_states, N_test))``.
    """
    thetas = _per_state_theta(theta, len(per_state))
    Xtest = jnp.atleast_2d(jnp.asarray(Xtest, jnp.float64))
    means, variances = [], []
    for t, (X, Y) in zip(thetas, per_state, strict=True):
        X, Y = _pairs(X, Y)
        post = condition(gpdm_kernel(t), X, Y, jitter=jitter)
        mean, var = predict(post, Xtest, include_noise=True, difference=difference)
        means.append(jnp.where(post.ok, mean, jnp.nan))
        variances.append(jnp.where(post.ok, var, jnp.nan))
    return jnp.stack(means), jnp.stack(variances)


@functools.partial(jax.jit, static_argnames=("difference", "jitter"))
def heldout_moments_switched(
    theta, per_state, Xtest, test_states, *, difference: bool = False, jitter=DEFAULT_JITTER
):
    """The one-step predictive of each test transition under the GP of its state, as moments.

    :func:`heldout_state_moments` of state ``s_j`` for test transition ``j``: the Gaussian whose
    log density is :func:`heldout_pointwise_switched` (the same plug-in state).

    Args:
        theta: the model's θ (leaves ``()`` shared or ``(num_states,)``).
        per_state: ``[(X_s, Y_s), ...]`` training transitions per state.
        Xtest: test inputs ``(N_test, latent_dim)``.
        test_states: ``(N_test,)`` integer states in ``[0, num_states)``.
        difference: training targets are differences.
        jitter: absolute diagonal jitter.

    Returns:
        ``(mean (N_test, d), variance (N_test,))``.
    """
    means, variances = heldout_state_moments(
        theta, per_state, Xtest, difference=difference, jitter=jitter
    )
    pick = jnp.asarray(test_states)[None, :]
    mean = jnp.take_along_axis(means, pick[..., None], axis=0)[0]
    return mean, jnp.take_along_axis(variances, pick, axis=0)[0]


def _state_weights(test_states, num_draws: int, num_test: int, num_states: int) -> np.ndarray:
    """``(M, N_test, num_states)`` state probabilities from integer states (one-hot) or
    probabilities, checked.
    """
    w = np.asarray(test_states)
    if w.ndim == 2 and np.issubdtype(w.dtype, np.integer):
        if w.size and (w.min() < 0 or w.max() >= num_states):
            raise BayesGPDMError(f"test_states must lie in [0, {num_states}), got {w.min()}..")
        w = np.eye(num_states)[w]
    want = (num_draws, num_test, num_states)
    if w.shape != want:
        raise BayesGPDMError(
            f"test_states must be (M, N_test) integers or (M, N_test, num_states) = {want} "
            f"probabilities, got {w.dtype} {w.shape}"
        )
    w = w.astype(np.float64)
    if not (np.all(w >= 0) and np.allclose(w.sum(axis=-1), 1.0, atol=1e-6)):
        raise BayesGPDMError("state probabilities must be >= 0 and sum to one over the states")
    return w


def heldout_over_draws(
    theta_draws, per_state, Xtest, Ytest, test_states, *, difference=False, jitter=DEFAULT_JITTER
) -> tuple[np.ndarray, np.ndarray]:
    """The held-out one-step predictive at every θ draw: its log densities and the PIT.

    One vectorised pass over the ``M`` draws computes every state's predictive moments at every
    test input (:func:`heldout_state_moments`). Each draw weighs the states of test transition
    ``j`` by ``w_mjs``: one-hot for given states (the plug-in), or the classifier's predictive
    probabilities ``p_m(s | x*_j)``, which integrate over the state the way an HMM's filter
    does over its hidden state. Then

    * ``log_density[m, j] = log Σ_s w_mjs Π_c N(y*_jc; μ_mjsc, σ²_mjs)``, the value of
      :func:`heldout_pointwise_switched` at draw ``m`` for one-hot weights (``-inf`` where a
      state of positive weight failed to factorise);
    * ``pit[j, c] = (1/M) Σ_m Σ_s w_mjs Φ((y*_jc - μ_mjsc) / σ_mjs)``, the probability integral
      transform of coordinate ``c`` under the mixture over the draws (and states): uniform on
      ``(0, 1)`` when the predictive is calibrated (Dawid 1984; the held-out counterpart of
      LOO-PIT). Failed draws are left out of the mixture; a transition without any draw left
      is NaN. Consecutive transitions of a clip are dependent, so the ``u`` are not
      independent uniforms even then.

    Args:
        theta_draws: θ with a leading ``M`` axis on every leaf (``(M,)`` or ``(M, num_states)``).
        per_state: ``[(X_s, Y_s), ...]`` training transitions per state.
        Xtest: test inputs ``(N_test, latent_dim)``.
        Ytest: test next points ``(N_test, d)``.
        test_states: ``(M, N_test)`` integer states (zeros for one state), or
            ``(M, N_test, num_states)`` state probabilities.
        difference: training targets are differences.
        jitter: absolute diagonal jitter.

    Returns:
        ``(log_density (M, N_test), pit (N_test, d))``.
    """
    from scipy.special import ndtr

    data = [tuple(jnp.asarray(a, jnp.float64) for a in pair) for pair in per_state]
    theta = {k: jnp.asarray(v, jnp.float64) for k, v in theta_draws.items()}
    Xtest, Ytest = _pairs(Xtest, Ytest, "Xtest, Ytest")
    M = len(next(iter(theta.values())))
    w = _state_weights(test_states, M, Xtest.shape[0], len(data))
    moments = jax.vmap(
        lambda th: heldout_state_moments(th, data, Xtest, difference=difference, jitter=jitter)
    )
    mean, var = (np.asarray(a) for a in moments(theta))  # (M, S, n, d), (M, S, n)
    mean, var = np.moveaxis(mean, 1, 2), np.moveaxis(var, 1, 2)  # (M, n, S, d), (M, n, S)
    y = np.asarray(Ytest)[None, :, None]  # (1, n, 1, d)
    used = w > 0
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        each = -0.5 * (
            y.shape[-1] * (LOG_2PI + np.log(var)) + np.sum((y - mean) ** 2, axis=-1) / var
        )
        u = ndtr((y - mean) / np.sqrt(var)[..., None])  # (M, n, S, d)
    failed = np.any(used & ~np.isfinite(each), axis=-1)  # (M, n): a weighted state failed
    each = np.where(used & np.isfinite(each), each, -np.inf)
    log_density = logsumexp(each, b=w, axis=-1)
    log_density = np.where(failed | ~np.isfinite(log_density), -np.inf, log_density)
    u = np.einsum("mns,mnsd->mnd", w, np.where(used[..., None], u, 0.0))
    u = np.where(failed[..., None], np.nan, u)
    ok = np.isfinite(u)
    count = ok.sum(axis=0)
    pit = np.where(count > 0, np.where(ok, u, 0.0).sum(axis=0) / np.maximum(count, 1), np.nan)
    return log_density, pit


# --------------------------------------------------------------------------- over draws


@functools.lru_cache(maxsize=64)
def _batched(fn: Callable, batch_size: int | None, static: tuple) -> Callable:
    """``jit`` of ``fn`` mapped over the leading axis of ``theta`` (cached per ``fn``)."""
    kwargs = dict(static)

    def mapped(theta_flat, args):
        one = lambda th: fn(th, *args, **kwargs)  # noqa: E731
        if batch_size is None:
            return jax.vmap(one)(theta_flat)
        return jax.lax.map(one, theta_flat, batch_size=batch_size)

    return jax.jit(mapped)


def pointwise_over_draws(
    fn: Callable,
    theta_draws,
    *args,
    batch_size: int | None = 256,
    draw_axes: int | None = None,
    **static,
) -> np.ndarray:
    """Evaluate a pointwise function at every posterior draw: ``out[..., m, :] = fn(θ_m, *args)``.

    ``theta_draws`` is the ``θ`` pytree with the same leading draw axes on every leaf, e.g.
    ``(num_draws,)`` or ``(num_chains, num_draws)`` from
    :meth:`~bayes_gpdm.inference.ensemble.EnsembleResult.theta_draws`, followed by the leaf's own
    shape (``(num_states,)`` for a per-state θ, :mod:`bayes_gpdm.dynamics.theta`). The draws
    are flattened, padded to a whole number of batches, mapped with :func:`jax.lax.map` in
    vmapped batches of ``batch_size`` (bounding memory to ``batch_size`` Gram matrices;
    ``None`` vmaps all at once) and reshaped back.

    Compiled once per ``fn``, ``batch_size``, ``static`` keyword values and argument shapes:
    pass module-level functions (not a fresh ``lambda`` or ``partial`` per call) and keyword
    options (``jitter``, ``difference``) as hashable ``static`` values.

    Args:
        fn: ``fn(theta, *args, **static) -> (n,)``, e.g. :func:`loo_pointwise`.
        theta_draws: draws, leaves of shape ``lead_shape + leaf_shape``.
        *args: the remaining arguments of ``fn`` (arrays or pytrees of arrays), shared by draws.
        batch_size: draws per vmapped batch.
        draw_axes: how many leading axes are draw axes (default: every axis of the first leaf,
            i.e. one scalar per draw).
        **static: keyword arguments of ``fn`` (hashable).

    Returns:
        ``lead_shape + (n,)`` numpy array.
    """
    require_float64()
    leaves, treedef = jax.tree_util.tree_flatten(theta_draws)
    if not leaves:
        raise BayesGPDMError("theta_draws has no leaves")
    n_lead = np.ndim(leaves[0]) if draw_axes is None else int(draw_axes)
    lead = np.shape(leaves[0])[:n_lead]
    if any(np.shape(leaf)[:n_lead] != lead for leaf in leaves) or len(lead) < 1:
        raise BayesGPDMError(
            "every leaf of theta_draws must have the same leading draw shape; got shapes "
            f"{[np.shape(leaf) for leaf in leaves]}"
        )
    num = int(np.prod(lead))
    flat = jax.tree_util.tree_unflatten(
        treedef,
        [
            jnp.reshape(jnp.asarray(leaf, dtype=jnp.float64), (num, *np.shape(leaf)[n_lead:]))
            for leaf in leaves
        ],
    )
    if batch_size is not None:
        batch_size = max(1, min(int(batch_size), num))
        # Pad to whole batches (repeating the last draw): lax.map's separate remainder pass
        # deadlocked XLA's CPU runtime here (jax 0.10, 7296 draws in batches of 256), and one
        # batch shape is one compiled body.
        pad = -num % batch_size
        if pad:
            flat = jax.tree_util.tree_map(
                lambda a: jnp.concatenate([a, jnp.repeat(a[-1:], pad, axis=0)]), flat
            )
    static_key = tuple(sorted(static.items()))
    out = _batched(fn, batch_size, static_key)(flat, tuple(args))
    out = np.asarray(out)[:num]
    return out.reshape(lead + out.shape[1:])


# --------------------------------------------------------------------------- held-out ELPD


def _draws_by_points(log_lik, what: str) -> np.ndarray:
    """``(num_draws, n)`` from ``(num_draws, n)`` or ``(num_chains, num_draws, n)``."""
    ll = np.asarray(log_lik, dtype=np.float64)
    if ll.ndim == 3:
        ll = ll.reshape(-1, ll.shape[-1])
    if ll.ndim != 2 or ll.shape[0] < 2 or ll.shape[1] < 1:
        raise BayesGPDMError(
            f"{what} must be (num_draws >= 2, n) or (num_chains, num_draws, n); "
            f"got {np.shape(log_lik)}"
        )
    if np.any(np.isnan(ll)) or np.any(ll == np.inf):
        raise BayesGPDMError(f"{what} holds NaN or +inf (a -inf log density is allowed)")
    return ll


def elpd_heldout(log_lik, *, ess: float | None = None) -> dict:
    """Expected log pointwise predictive density of held-out transitions, with its errors.

    With ``ℓ_jm = log p(y*_j | θ_m)`` (``num_draws = M`` posterior draws):

    * ``elpd_j = log p̄_j``, ``p̄_j = 1/M Σ_m p_jm`` (``logsumexp_m ℓ_jm - log M``);
      ``elpd = Σ_j elpd_j``.
    * ``mc_se``: the Monte-Carlo standard error of ``elpd`` from the finite number of draws, by
      the delta method. ``elpd = Σ_j log p̂_j`` has gradient ``1/p̄_j`` in ``p̂_j``, so
      ``elpd - E ≈ Σ_j (p̂_j - p̄_j)/p̄_j = 1/M Σ_m (w_m - n)`` with the per-draw weight
      ``w_m = Σ_j p_jm / p̄_j`` (computed as ``Σ_j exp(ℓ_jm - elpd_j)``, each term ``<= M``), and
      ``mc_se = sd_m(w_m) / √ESS``. ``ESS`` is ``M`` unless given (independent draws; pass the
      effective sample size of ``w_m`` for autocorrelated MCMC draws, e.g. ``arviz.ess`` of
      the returned ``draw_weights`` reshaped to chains). ``p̄_j`` is replaced by its estimate
      (plug-in). ``elpd`` itself is biased low by about ``Σ_j Var(p̂_j)/(2 p̄_j²)``, of order
      ``mc_se² / n`` (negligible when ``mc_se`` is small).
    * ``se_points = √n · sd_j(elpd_j)`` (``ddof = 0``, as ArviZ): the usual between-transition
      standard error, which treats the test transitions as independent; along one trajectory
      they are not, so it is optimistic.

    Args:
        log_lik: ``(num_draws, n)`` or ``(num_chains, num_draws, n)`` log densities (``-inf``
            allowed, e.g. a draw whose Cholesky failed).
        ess: effective number of draws for ``mc_se``.

    Returns:
        dict with ``elpd``, ``per_transition (n,)``, ``mc_se``, ``mc_se_per_transition (n,)``
        (``sd_m(p_jm/p̄_j)/√ESS``, the delta-method error of each ``elpd_j``), ``se_points``,
        ``draw_weights (M,)``, ``ess``, ``num_draws``, ``num_transitions``.
    """
    ll = _draws_by_points(log_lik, "log_lik")
    M, n = ll.shape
    ess = float(M if ess is None else ess)
    if not ess > 0:
        raise BayesGPDMError(f"ess must be > 0, got {ess}")
    elpd_j = logsumexp(ll, axis=0) - np.log(M)  # log p̄_j
    with np.errstate(invalid="ignore"):
        ratio = np.exp(ll - elpd_j)  # p_jm / p̄_j, each <= M
    w = ratio.sum(axis=1)  # w_m = Σ_j p_jm / p̄_j
    return {
        "elpd": float(elpd_j.sum()),
        "per_transition": elpd_j,
        "mc_se": float(np.std(w, ddof=1) / np.sqrt(ess)),
        "mc_se_per_transition": np.std(ratio, axis=0, ddof=1) / np.sqrt(ess),
        "se_points": float(np.sqrt(n * np.var(elpd_j))),
        "draw_weights": w,
        "ess": ess,
        "num_draws": M,
        "num_transitions": n,
    }


# --------------------------------------------------------------------------- PSIS-LOO


def _likelihood_reff(ll3: np.ndarray) -> float:
    """Mean over transitions of the relative ESS of ``exp(ℓ_i)`` (the ``loo`` package's rule)."""
    import arviz as az

    lik = np.exp(ll3 - ll3.max(axis=(0, 1), keepdims=True))  # scale per point; ESS invariant
    ds = az.convert_to_dataset({"lik": lik}, coords={}, dims={"lik": ["transition"]})
    ess = az.ess(ds, method="mean")["lik"].values
    return float(np.nanmean(ess) / (ll3.shape[0] * ll3.shape[1]))


def psis_loo(log_lik, *, reff: float | None = None, num_walkers: int | None = None) -> dict:
    """PSIS-LOO (Vehtari, Gelman & Gabry 2017) of pointwise log-likelihoods, by :func:`arviz.loo`.

    ``elpd_loo = Σ_i log Σ_m w_im p(y_i | θ_m) / Σ_m w_im`` with Pareto-smoothed importance
    weights ``w_im ∝ 1 / p(y_i | θ_m)``; for the GP pass ``p(y_i | y_-i, θ_m)`` from
    :func:`loo_pointwise` (see there). The estimate is trusted where the fitted Pareto shapes
    ``k_i`` are small: ArviZ warns when some ``k_i`` exceeds ``good_k = min(1 - 1/log10 S, 0.7)``
    (``S`` draws; ``0.7`` once ``S >= 2154``); above 0.7 the importance-sampling error is large
    and the point needs exact refitting (or a K-fold scheme).

    With the conditional densities of :func:`loo_pointwise`, ArviZ's ``p_loo`` (its "lppd" minus
    ``elpd_loo``) compares two leave-one-out quantities, ``Σ_i log E_θ|y p(y_i | y_-i, θ)`` and
    the PSIS estimate: it measures how much single transitions move the θ posterior, not an
    effective number of parameters.

    Args:
        log_lik: ``(num_chains, num_draws, n)``; ``(num_draws, n)`` is one chain.
        reff: relative efficiency of the draws (ESS / S) used by PSIS; default the mean over
            transitions of the relative ESS of ``exp(ℓ_i)`` (as the ``loo`` R package does per
            point; ArviZ takes one number).
        num_walkers: for emcee ensembles (draws step-major, walker-minor): the ESS behind the
            default ``reff`` is computed with each ensemble's walkers concatenated
            (:func:`~bayes_gpdm.inference.diagnostics.walker_major`); the interleaved order
            overstates it.

    Returns:
        dict with ``elpd`` (``elpd_loo``), ``se`` (``√n sd_i``), ``p_loo``, ``per_transition``
        (``(n,)`` LOO densities), ``pareto_k (n,)``, ``max_k``, ``num_k_above_0_7``,
        ``num_k_0_5_to_0_7`` (in ``(0.5, 0.7]``), ``good_k``, ``reliable`` (every ``k_i <=
        good_k``), ``warning`` (ArviZ's flag, the same test), ``reff``, ``num_draws``,
        ``num_transitions``.
    """
    import arviz as az

    ll = np.asarray(log_lik, dtype=np.float64)
    if ll.ndim == 2:
        ll = ll[None]
    _draws_by_points(ll, "log_lik")  # shape and NaN checks
    if not np.all(np.isfinite(ll)):
        raise BayesGPDMError("PSIS-LOO needs finite log densities (drop draws with -inf)")
    if reff is None:
        series = ll if not num_walkers else walker_major(ll, num_walkers)
        reff = _likelihood_reff(series)
    idata = az.from_dict(
        log_likelihood={"transition": ll}, dims={"transition": ["transition_index"]}
    )
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Estimated shape parameter of Pareto")
        res = az.loo(idata, pointwise=True, reff=float(reff))
    k = np.asarray(res.pareto_k, dtype=np.float64)
    good_k = float(res.good_k)
    return {
        "elpd": float(res.elpd_loo),
        "se": float(res.se),
        "p_loo": float(res.p_loo),
        "per_transition": np.asarray(res.loo_i, dtype=np.float64),
        "pareto_k": k,
        "max_k": float(k.max()),
        "num_k_above_0_7": int(np.sum(k > 0.7)),
        "num_k_0_5_to_0_7": int(np.sum((k > 0.5) & (k <= 0.7))),
        "good_k": good_k,
        "reliable": bool(np.all(k <= good_k)),
        "warning": bool(res.warning),
        "reff": float(reff),
        "num_draws": int(ll.shape[0] * ll.shape[1]),
        "num_transitions": int(ll.shape[2]),
    }


# --------------------------------------------------------------------------- comparison


def compare_models(results: Mapping[str, Mapping]):
    """Rank models by ELPD with paired standard errors of their differences (as ``arviz.compare``).

    For models ``a`` (the best) and ``b`` scored on the **same** transitions (same order), the
    difference ``Δ = Σ_i (elpd_a,i - elpd_b,i)`` has standard error
    ``dse = √n · sd_i(elpd_a,i - elpd_b,i)`` (``ddof = 0``); pairing removes the variation between
    transitions common to both models, so ``dse`` is usually far smaller than either ``se``.

    Args:
        results: ``{name: dict}`` with ``per_transition (n,)`` (from :func:`elpd_heldout`,
            :func:`psis_loo`, or put back in transition order with :func:`from_state_major`);
            ``mc_se``, ``warning`` are carried over when present.

    Returns:
        A :class:`pandas.DataFrame` indexed by name, best first, with columns ``rank``,
        ``elpd``, ``se``, ``elpd_diff`` (best minus this, ``>= 0``), ``dse``, ``mc_se``
        (NaN if absent) and ``warning``.
    """
    import pandas as pd

    if len(results) < 1:
        raise BayesGPDMError("compare_models needs at least one model")
    pointwise = {}
    for name, res in results.items():
        if "per_transition" not in res:
            raise BayesGPDMError(f"model {name!r} has no 'per_transition' pointwise values")
        v = np.asarray(res["per_transition"], dtype=np.float64)
        if v.ndim != 1:
            raise BayesGPDMError(f"model {name!r}: per_transition must be 1-D, got {v.shape}")
        pointwise[name] = v
    sizes = {name: v.size for name, v in pointwise.items()}
    if len(set(sizes.values())) != 1:
        raise BayesGPDMError(
            f"models must be scored on the same transitions; sizes differ: {sizes}"
        )
    n = next(iter(sizes.values()))
    elpd = {name: float(v.sum()) for name, v in pointwise.items()}
    order = sorted(elpd, key=lambda name: -elpd[name])
    best = pointwise[order[0]]
    rows = []
    for rank, name in enumerate(order):
        diff = best - pointwise[name]
        rows.append(
            {
                "rank": rank,
                "elpd": elpd[name],
                "se": float(np.sqrt(n * np.var(pointwise[name]))),
                "elpd_diff": float(diff.sum()),
                "dse": float(np.sqrt(n * np.var(diff))),
                "mc_se": float(results[name].get("mc_se", np.nan)),
                "warning": bool(results[name].get("warning", False)),
            }
        )
    return pd.DataFrame(rows, index=pd.Index(order, name="model"))
