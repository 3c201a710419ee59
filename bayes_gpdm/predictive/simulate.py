r"""Posterior predictive trajectories: mean rollouts and function-consistent GP simulation.

For one hyperparameter draw θ (one per state in the switched model) the dynamics are a GP
``f ~ GP(0, k_θ)`` conditioned on the training transitions ``(Z₋, Z₊)``, and a trajectory is
``z_{t+1} = f_{s_t}(z_t) + ε_t`` (``+ z_t`` with difference targets), ``ε_t ~ N(0, σ²_{s_t} I)``,
where ``s_t`` is the state of ``z_t`` (always 0 unswitched; the classifier's argmax of its mean
logits, switched). Two kinds of trajectory per draw:

* **mean rollout** -- ``z_{t+1} = μ(z_t)``, the paper's generator, under that draw's θ;
* **stochastic simulation** -- a draw of the *function* ``f`` along the path, consistent with
  itself: the value ``f(z_t)`` is drawn from the GP conditioned on the training transitions
  **and on every value** ``f(z_1) .. f(z_{t-1})`` **already drawn on this path**, then the
  process noise ``ε_t`` is added. A path that comes back near a point it visited gets (nearly)
  the same ``f`` there, as a single sampled function would give; drawing ``f(z_t)`` from the
  one-step marginal at every step instead (independent noise per step) would forget the path
  and make spread grow like a random walk.

The switched model is one GP over state-augmented inputs ``(z, s)``
(:mod:`.transitions`): the states' functions are independent, each conditioned on its own
training transitions and on the values drawn in that state. The unswitched model is the case
of one state.

Two methods draw the function (``method=`` of :func:`rollouts_over_draws`):

* ``"pathwise"`` (the default): one posterior function drawn whole by pathwise conditioning
  (:mod:`.pathwise`), ``O(T·(N + J·d))`` per trajectory;
* ``"exact"``: the sequential conditioning below, ``O(T²·(N + T))``, the reference.

Exact sequential conditioning. With ``K`` the Gram matrix of all conditioning
points (training transitions with their noise ``σ²_s + jitter`` on the diagonal, then the drawn
path points with a small nugget ``ν_t``) and ``L`` its Cholesky factor, the carry holds
``L⁻¹`` and ``w = L⁻¹ y`` in a buffer of ``num_transitions + num_steps`` rows (unused rows are
identity / zero). For a new input ``z`` with ``k = k((z, s), ·)``::

    v = L⁻¹ k,   μ = vᵀ w,   σ² = k((z, s), (z, s)) - vᵀ v,   l = √(σ² + ν)
    f = μ + l ξ,  ξ ~ N(0, I_d)                     (one ξ per output column)
    append:  L⁻¹ ← [[L⁻¹, 0], [-(vᵀ L⁻¹)/l, 1/l]],   w ← [w; ξ]

which is the Cholesky factorisation of the joint GP posterior of ``f(z_1..z_T)`` built one row
at a time: for a fixed input path the drawn values are exactly ``m + chol(Σ + diag ν) ξ_{1:T}``
with ``m, Σ`` the dense joint posterior mean and covariance (the test of this module). The
nugget ``ν_t = nugget · k((z_t, s), (z_t, s))`` (relative, default 1e-8) keeps ``L`` well
conditioned when the path revisits a point. Each step costs two matrix-vector products with
the ``(num_transitions + num_steps)²`` buffer; draws are vmapped in chunks.

Shapes use ``num_draws``, ``num_steps``, ``latent_dim`` (= ``d``, the output columns),
``num_states``, ``num_transitions``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..config import require_float64
from ..dynamics.gp import DEFAULT_JITTER
from ..dynamics.kernels import GPDM_PARAMS
from ..dynamics.solver import factorize
from ..errors import BayesGPDMError
from .pathwise import NUM_FREQUENCIES, simulate_pathwise
from .transitions import (
    TransitionSet,
    cross_covariance,
    draws_by_state,
    next_point,
    state_kernel,
    state_of,
    training_gram,
)

#: Default relative nugget on drawn function values (``ν_t = NUGGET · k(z_t, z_t)``).
NUGGET = 1e-8
#: Draws per compiled batch (bounds the memory of the ``(num_draws, B, B)`` buffers).
CHUNK = 16
#: Draws per compiled batch of pathwise simulation (no buffer; one ``N × N`` solve per draw).
PATHWISE_CHUNK = 64


# ----------------------------------------------------------------------------- kernel pieces


def _alpha(theta_s, data, jitter):
    """``K⁻¹ Y`` of the training transitions, NaN where ``K`` does not factorise (flagged)."""
    solver = factorize(training_gram(theta_s, data, jitter))
    return jnp.where(solver.ok, solver.solve(data.Y), jnp.nan)


# ----------------------------------------------------------------------------- mean rollouts


def mean_rollout(
    theta_s,
    data: TransitionSet,
    z0,
    num_steps: int,
    *,
    classify: Callable | None = None,
    classifier_params: Any = None,
    difference: bool = False,
    jitter: float = DEFAULT_JITTER,
) -> tuple[jax.Array, jax.Array]:
    """Mean rollout ``z_{t+1} = μ_{s_t}(z_t)`` under one θ (pure; vmap it over draws).

    Args:
        theta_s: log hyperparameters per state (leaves ``(num_states,)``, see
            :func:`~bayes_gpdm.dynamics.theta.by_state`).
        data: the training transitions.
        z0: start ``(latent_dim,)``.
        num_steps: points of the rollout, ``z0`` first.
        classify: ``(params, z) -> (num_states,)`` scores (switched), e.g.
            :func:`~bayes_gpdm.switching.classifier.state_logits_mean`.
        classifier_params: its parameters.
        difference: the GPs predict ``z_{t+1} - z_t``.
        jitter: training jitter.

    Returns:
        ``(latents (num_steps, latent_dim), states (num_steps,))``.

    The unswitched model (one state) trained on one turn of a cycle, rolled out for two turns:

    >>> import jax.numpy as jnp
    >>> from bayes_gpdm.dynamics.theta import by_state
    >>> from bayes_gpdm.predictive import transition_set
    >>> t = jnp.linspace(0.0, 2 * jnp.pi, 41)
    >>> Z = jnp.stack([jnp.cos(t), jnp.sin(t)], axis=1)
    >>> data = transition_set([(Z[:-1], Z[1:])])  # one (Z₋, Z₊) pair: one state
    >>> theta = {"log_rbf_variance": 0.0, "log_lengthscale": 0.0,
    ...          "log_linear_variance": -2.0, "log_noise_variance": -8.0}
    >>> zs, states = mean_rollout(by_state(theta, 1), data, Z[0], 81)
    >>> zs.shape, states.shape
    ((81, 2), (81,))
    >>> bool(jnp.all(states == 0)), bool(jnp.allclose(zs[40], Z[0], atol=0.01))  # back at z_1
    (True, True)
    """
    alpha = _alpha(theta_s, data, jitter)

    def step(z, _):
        s = state_of(classify, classifier_params, z, data.num_states)
        k = cross_covariance(theta_s, z, s, data.X, data.states)
        nxt = next_point(z, k @ alpha, difference)
        return nxt, (nxt, s)

    z0 = jnp.asarray(z0, jnp.float64)
    zl, (zs, ss) = jax.lax.scan(step, z0, None, length=num_steps - 1)
    last = state_of(classify, classifier_params, zl, data.num_states)
    return jnp.concatenate([z0[None], zs]), jnp.concatenate([ss, last[None]])


# ------------------------------------------------------------------- function-consistent draws


class _Buffer(NamedTuple):
    Linv: jax.Array  # (B, B) inverse Cholesky factor of all conditioning points
    w: jax.Array  # (B, d) L⁻¹ y
    P: jax.Array  # (B, latent_dim) conditioning inputs
    ps: jax.Array  # (B,) their states
    n: jax.Array  # rows in use


def _initial_buffer(theta_s, data: TransitionSet, num_steps: int, jitter) -> _Buffer:
    n, dim = data.X.shape
    B = n + num_steps
    solver = factorize(training_gram(theta_s, data, jitter))
    # a training covariance that does not factorise makes the whole path NaN (flagged)
    Linv_train = jnp.where(solver.ok, solver.inverse_factor(), jnp.nan)
    Linv = jnp.eye(B).at[:n, :n].set(Linv_train)
    w = jnp.zeros((B, data.Y.shape[1])).at[:n].set(Linv_train @ data.Y)
    P = jnp.zeros((B, dim)).at[:n].set(data.X)
    ps = jnp.full((B,), -1, jnp.int32).at[:n].set(data.states)
    return _Buffer(Linv, w, P, ps, jnp.asarray(n))


def _draw_value(theta_s, buf: _Buffer, z, s, xi, nugget):
    """Draw ``f_s(z)`` given every conditioning point and append it (see the module docstring)."""
    B = buf.P.shape[0]
    k = cross_covariance(theta_s, z, s, buf.P, buf.ps, jnp.arange(B) < buf.n)
    v = buf.Linv @ k
    mean = v @ buf.w
    prior = state_kernel(theta_s, s).diag(z[None])[0]
    var = jnp.maximum(prior - v @ v, 0.0)
    ell = jnp.sqrt(var + nugget * prior + 1e-300)
    f = mean + ell * xi
    row = (-(v @ buf.Linv) / ell).at[buf.n].set(1.0 / ell)
    new = _Buffer(
        buf.Linv.at[buf.n].set(row),
        buf.w.at[buf.n].set(xi),
        buf.P.at[buf.n].set(z),
        buf.ps.at[buf.n].set(s),
        buf.n + 1,
    )
    return f, new


def draw_along_path(
    key,
    theta_s,
    data: TransitionSet,
    path,
    path_states,
    *,
    nugget: float = NUGGET,
    jitter: float = DEFAULT_JITTER,
) -> jax.Array:
    """Jointly draw ``f_{s_t}(z_t)`` along a *given* input path (no feedback), ``(T, d)``.

    The same sequential conditioning as :func:`simulate`, exposed for fixed inputs: the result
    is a draw from the joint GP posterior of the function values at ``path``.
    """
    path = jnp.asarray(path, jnp.float64)
    T = path.shape[0]
    buf = _initial_buffer(theta_s, data, T, jitter)
    xis = jax.random.normal(key, (T, data.Y.shape[1]))

    def step(buf, inp):
        z, s, xi = inp
        f, buf = _draw_value(theta_s, buf, z, s, xi, nugget)
        return buf, f

    _, fs = jax.lax.scan(step, buf, (path, jnp.asarray(path_states, jnp.int32), xis))
    return fs


def simulate(
    key,
    theta_s,
    data: TransitionSet,
    z0,
    num_steps: int,
    *,
    classify: Callable | None = None,
    classifier_params: Any = None,
    difference: bool = False,
    process_noise: bool | jax.Array = True,
    nugget: float = NUGGET,
    jitter: float = DEFAULT_JITTER,
) -> tuple[jax.Array, jax.Array]:
    """One function-consistent stochastic trajectory under one θ (pure; vmap over draws).

    ``z_{t+1} = f_{s_t}(z_t) + ε_t`` with ``f`` drawn consistently along the path (module
    docstring) and ``ε_t ~ N(0, σ²_{s_t} I)`` (``process_noise=False`` leaves it out: a path of
    the sampled function alone).

    Args:
        key: PRNG key of this trajectory.
        theta_s: per-state log hyperparameters (:func:`~bayes_gpdm.dynamics.theta.by_state`).
        data: training transitions.
        z0: start ``(latent_dim,)``.
        num_steps: points, ``z0`` first.
        classify: state scores ``(params, z) -> (num_states,)`` (switched).
        classifier_params: its parameters.
        difference: difference targets.
        process_noise: add ``ε_t`` (a bool, or a traced boolean: one compiled program for
            both).
        nugget: relative nugget of drawn values.
        jitter: training jitter.

    Returns:
        ``(latents (num_steps, latent_dim), states (num_steps,))``.
    """
    buf = _initial_buffer(theta_s, data, num_steps - 1, jitter)
    dim = data.Y.shape[1]
    k_f, k_e = jax.random.split(key)
    xis = jax.random.normal(k_f, (num_steps - 1, dim))
    etas = jax.random.normal(k_e, (num_steps - 1, dim))
    sd = jnp.exp(0.5 * theta_s["log_noise_variance"])

    def step(carry, inp):
        z, buf = carry
        xi, eta = inp
        s = state_of(classify, classifier_params, z, data.num_states)
        f, buf = _draw_value(theta_s, buf, z, s, xi, nugget)
        nxt = next_point(z, f, difference)
        nxt = nxt + jnp.where(process_noise, sd[s], 0.0) * eta  # a bool, or traced
        return (nxt, buf), (nxt, s)

    z0 = jnp.asarray(z0, jnp.float64)
    (zl, _), (zs, ss) = jax.lax.scan(step, (z0, buf), (xis, etas))
    last = state_of(classify, classifier_params, zl, data.num_states)
    return jnp.concatenate([z0[None], zs]), jnp.concatenate([ss, last[None]])


# ----------------------------------------------------------------------------- over draws

#: The ways :func:`rollouts_over_draws` draws the function of a stochastic simulation.
METHODS = ("pathwise", "exact")


class _Options(NamedTuple):
    """Static options of one compiled batch (hashable). Whether to add the process noise is
    an argument instead (traced): function draws and full-process draws share one program.
    """

    nugget: float
    jitter: float
    method: str
    num_frequencies: int


@partial(
    jax.jit,
    static_argnames=("num_steps", "classify", "batched_classifier", "difference", "kind", "opts"),
)
def _batch(
    keys,
    theta_draws,
    data,
    z0,
    classifier_params,
    process_noise,
    *,
    num_steps,
    classify,
    batched_classifier,
    difference,
    kind,
    opts,
):
    cp_axis = 0 if batched_classifier else None

    def one(key, th, cp):
        common = dict(classify=classify, classifier_params=cp, difference=difference)
        common["jitter"] = opts.jitter
        if kind == "mean":
            return mean_rollout(th, data, z0, num_steps, **common)
        common["process_noise"] = process_noise
        if opts.method == "pathwise":
            common["num_frequencies"] = opts.num_frequencies
            return simulate_pathwise(key, th, data, z0, num_steps, **common)
        return simulate(key, th, data, z0, num_steps, nugget=opts.nugget, **common)

    return jax.vmap(one, in_axes=(0, 0, cp_axis))(keys, theta_draws, classifier_params)


class PredictiveDraws(NamedTuple):
    """Trajectories under posterior draws.

    Attributes:
        latents: ``(num_draws, num_steps, latent_dim)``.
        states: ``(num_draws, num_steps)`` model state of each point (0 unswitched).
    """

    latents: np.ndarray
    states: np.ndarray


def rollouts_over_draws(
    theta_draws: Mapping[str, Any],
    data: TransitionSet,
    z0,
    num_steps: int,
    *,
    kind: str,
    key: jax.Array | None = None,
    classify: Callable | None = None,
    classifier_params: Any = None,
    batched_classifier: bool = False,
    difference: bool = False,
    process_noise: bool = True,
    method: str = "pathwise",
    num_frequencies: int = NUM_FREQUENCIES,
    nugget: float = NUGGET,
    jitter: float = DEFAULT_JITTER,
    chunk: int | None = None,
    progress: bool = False,
    desc: str | None = None,
) -> PredictiveDraws:
    """Mean rollouts (``kind="mean"``) or stochastic simulations (``"simulate"``) per draw.

    Args:
        theta_draws: log hyperparameters with a leading ``num_draws`` axis: leaves
            ``(num_draws,)`` (shared by the states) or ``(num_draws, num_states)``.
        data: training transitions (:func:`transition_set`).
        z0: common start ``(latent_dim,)``.
        num_steps: points per trajectory.
        kind: ``"mean"`` or ``"simulate"``.
        key: PRNG key (required for ``"simulate"``); draw ``m`` uses ``fold_in(key, m)``, so a
            draw's trajectory does not depend on the chunking or on the number of draws.
        classify: state scores for the switched model.
        classifier_params: one parameter pytree, or one per draw (``batched_classifier``).
        batched_classifier: ``classifier_params`` leaves have a leading ``num_draws`` axis.
        difference: difference targets.
        process_noise: add the GP noise at every step (simulate only).
        method: how a simulation draws the function, one of :data:`METHODS`: ``"pathwise"``
            (:func:`~bayes_gpdm.predictive.pathwise.simulate_pathwise`, linear in the steps)
            or ``"exact"`` (:func:`simulate`, sequential conditioning, the reference).
        num_frequencies: random Fourier frequencies of a pathwise prior draw.
        nugget: relative nugget (exact simulation only).
        jitter: training jitter.
        chunk: draws per compiled batch (default :data:`CHUNK`; pathwise simulation
            :data:`PATHWISE_CHUNK` at most, in equal batches: its draws need no ``(N + T)²``
            buffer).
        progress: a tqdm bar over chunks.
        desc: the bar's label.

    Returns:
        :class:`PredictiveDraws`.
    """
    require_float64()
    if kind not in ("mean", "simulate"):
        raise BayesGPDMError(f"kind must be 'mean' or 'simulate', got {kind!r}")
    if method not in METHODS:
        raise BayesGPDMError(f"method must be one of {METHODS}, got {method!r}")
    if int(num_frequencies) < 1:
        raise BayesGPDMError(f"num_frequencies must be >= 1, got {num_frequencies}")
    if kind == "simulate" and key is None:
        raise BayesGPDMError("a PRNG key is required for stochastic simulation")
    if data.num_states > 1 and classify is None:
        raise BayesGPDMError("a switched model needs a classifier (classify=...)")
    if classify is not None:  # a state index out of range would be clamped inside jit
        one = classifier_params
        if batched_classifier:
            one = jax.tree_util.tree_map(lambda x: x[0], classifier_params)
        z = jnp.zeros(data.X.shape[1])
        n = jax.eval_shape(classify, one, z).shape[-1]
        if n != data.num_states:
            raise BayesGPDMError(f"the classifier has {n} states, the dynamics {data.num_states}")
    theta = draws_by_state(theta_draws, data.num_states)
    M = int(theta[GPDM_PARAMS[0]].shape[0])
    # mean rollouts use no randomness: any fixed key stands in for the unused argument
    base = key if key is not None else jax.random.key(0)
    keys = jax.vmap(lambda m: jax.random.fold_in(base, m))(jnp.arange(M))
    opts = _Options(float(nugget), float(jitter), method, int(num_frequencies))
    lat, sts = [], []
    if chunk is None and kind == "simulate" and method == "pathwise":
        # equal batches of at most PATHWISE_CHUNK draws: 200 draws run as 4 x 50, not 4 x 64
        chunk = -(-M // -(-M // PATHWISE_CHUNK))
    chunk = max(1, int(CHUNK if chunk is None else chunk))
    starts = range(0, M, chunk)
    if progress:
        from tqdm.auto import tqdm

        starts = tqdm(starts, desc=desc)
    for a in starts:
        b = min(M, a + chunk)
        idx = np.arange(a, b)
        pad = np.concatenate([idx, np.full(chunk - idx.size, idx[-1])])  # one compiled shape
        th = {k: v[pad] for k, v in theta.items()}
        cp = classifier_params
        if batched_classifier:
            cp = jax.tree_util.tree_map(lambda x, p=pad: x[p], classifier_params)
        zs, ss = _batch(
            keys[pad],
            th,
            data,
            jnp.asarray(z0, jnp.float64),
            cp,
            jnp.asarray(bool(process_noise)),
            num_steps=int(num_steps),
            classify=classify,
            batched_classifier=bool(batched_classifier),
            difference=bool(difference),
            kind=kind,
            opts=opts,
        )
        lat.append(np.asarray(zs)[: idx.size])
        sts.append(np.asarray(ss)[: idx.size])
    return PredictiveDraws(np.concatenate(lat), np.concatenate(sts))
