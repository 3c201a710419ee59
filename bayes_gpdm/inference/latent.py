"""Posterior over the latent trajectory: the GPDM as a probabilistic model, sampled with NUTS.

The model (Rémillard & Kry's GPDM read as a joint density; Wang, Fleet & Hertzmann 2008). One
clip of pose features ``Q`` (``(num_frames, pose_dim)``, rows ``q_t``) is observed through the
**fixed** linear latent map ``f⁻¹(x) = (x @ W) * c + m`` of a fitted
:class:`~bayes_gpdm.latent.pca.LatentMap`, with Gaussian noise::

    q_t = f⁻¹(z_t) + ε_t,        ε_tj ~ N(0, σ_q² c_j²)

(one observation noise ``σ_q²`` per clip, in the PCA's scaled units: column ``j`` has variance
``σ_q² c_j²``; with an unstandardised map ``c = 1`` and the noise is one shared ``σ_q²``). The
latent trajectory ``Z = (z_1 .. z_N)`` (``(num_frames, latent_dim)``) has the GPDM prior::

    p(Z | θ) = p(z_1) · p(Z₊ | Z₋, θ),        p(z_1) = N(0, σ₁² I)   (σ₁ = ``x1_scale``, 1)

where ``p(Z₊ | Z₋, θ)`` is the GP likelihood of the transitions ``z_t -> z_{t+1}`` with one
kernel shared by the ``latent_dim`` columns
(:func:`~bayes_gpdm.dynamics.gp.log_marginal_likelihood`); a cyclic clip also has the wrap
transition ``z_N -> z_1``. In the switched model (labels fixed) transition ``t`` belongs to the
state of its *source* frame, and the prior is the product over states of each state's GP
likelihood on its own transitions, with one θ shared by the states or one θ per state.
The joint posterior over ``(Z, θ, log σ_q²)`` is::

    log p = Σ_t log N(q_t; f⁻¹(z_t), σ_q² diag(c²)) + log p(z_1) + Σ_s log p(Z₊^s | Z₋^s, θ_s)
            + log_prior_theta(θ) + log_prior_noise(log σ_q²) - log p(Q)

Symmetries. In the original GPDM the map ``f⁻¹`` is learned with ``Z``, so the latent space can
be rotated and scaled freely. Here ``W``, ``c`` and ``m`` are FIXED (from the PCA), so the
observation term pins the orientation and scale of ``Z``: there is no rotational or sign
symmetry. ``W`` has orthonormal rows, so for fixed ``σ_q`` the observation term alone is a
non-degenerate Gaussian in ``Z`` (``z_t ~ N(f(q_t), σ_q² I)``); the posterior over ``Z`` is then
proper for any θ. It is proper jointly when ``log_prior_theta`` and ``log_prior_noise`` are.

Positions are pytrees (dicts) ``{"Z": (num_frames, latent_dim), "theta": {...},
"log_obs_noise": ()}``; ``theta`` holds the kernel's log hyperparameters (the GPDM kernel's
:data:`~bayes_gpdm.dynamics.kernels.GPDM_PARAMS` by default), scalars when shared and arrays
``(num_states,)`` when per state. Parameters can be fixed (left out of the position).

| symbol | code |
|---|---|
| ``q_t``, ``Q`` | ``Q[t]``, ``Q`` |
| ``f⁻¹`` | :func:`~bayes_gpdm.latent.pca.reconstruct` |
| ``z_t``, ``Z`` | ``position["Z"][t]`` |
| ``θ`` | ``position["theta"]`` |
| ``log σ_q²`` | ``position["log_obs_noise"]`` |
| ``σ₁`` | ``x1_scale`` |

Sampling (:func:`sample_latent_posterior`) is BlackJAX NUTS with Stan-style window adaptation
(step size and diagonal inverse mass matrix) per chain, chains vmapped and compiled once per
(log density, chain count, warmup and sample lengths, shapes).
"""

from __future__ import annotations

import collections
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize
from jax.flatten_util import ravel_pytree

from ..config import require_float64
from ..dynamics.gp import DEFAULT_JITTER, log_marginal_likelihood
from ..dynamics.kernels import Kernel, gpdm_kernel
from ..dynamics.model import initial_gpdm_theta
from ..dynamics.theta import for_state, is_per_state
from ..latent.pca import LatentMap, project, reconstruct

Position = dict[str, Any]

#: Log-scale parameters (θ and ``log σ_q²``) outside ``[-LOG_BOUND, LOG_BOUND]`` get log density
#: ``-inf``: ``e^±100`` spans every physical scale, and beyond it ``exp`` over/underflows
#: (an infinite variance or a zero lengthscale would give NaN gradients).
LOG_BOUND = 100.0

_LOG_2PI = float(np.log(2.0 * np.pi))


# ----------------------------------------------------------------------------------------------
# the model
# ----------------------------------------------------------------------------------------------


def clip_transitions(
    lengths: Sequence[int], cyclic: bool | Sequence[bool]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Transitions of clips laid end to end: ``(sources, targets, first frames)``.

    Clip ``c`` holds frames ``s_c .. e_c - 1``; its transitions are ``z_t -> z_{t+1}`` within
    the clip, plus the wrap ``z_{e_c - 1} -> z_{s_c}`` when it is cyclic (none between clips).
    With one clip of ``N`` frames the targets are ``(sources + 1) mod N``.

    Raises:
        ValueError: a clip of fewer than 2 frames, or a ``cyclic`` per clip of another length.
    """
    lengths = [int(n) for n in lengths]
    loops = [bool(cyclic)] * len(lengths) if np.ndim(cyclic) == 0 else [bool(c) for c in cyclic]
    if len(loops) != len(lengths):
        raise ValueError(f"{len(loops)} cyclic flags for {len(lengths)} clips")
    if not lengths or min(lengths) < 2:
        raise ValueError(f"a latent trajectory needs at least 2 frames per clip, got {lengths}")
    firsts = np.cumsum([0, *lengths[:-1]])
    src = [np.arange(s, s + n - 1 + c) for s, n, c in zip(firsts, lengths, loops, strict=True)]
    tgt = [(t - s + 1) % n + s for t, s, n in zip(src, firsts, lengths, strict=True)]
    return np.concatenate(src), np.concatenate(tgt), firsts


def transition_sources(
    num_frames: int | Sequence[int],
    *,
    cyclic: bool | Sequence[bool],
    states: Sequence[Sequence[int]] | np.ndarray | None = None,
    num_states: int | None = None,
) -> tuple[np.ndarray, ...]:
    """Source frames of the transitions of each state.

    Transition ``t`` is ``z_t -> z_{(t+1) mod N}`` (0-based frames): ``t = 0 .. N-2``, plus the
    wrap transition ``t = N-1`` (``z_N -> z_1`` in 1-based notation) for a cyclic clip. With
    several clips end to end, the sources of :func:`clip_transitions`.

    Args:
        num_frames: ``N``, or the frames of each clip.
        cyclic: include the wrap transition (one flag, or one per clip).
        states: ``None`` (one state), a state index per frame ``(num_frames,)`` (transition
            ``t`` takes the state of its source frame ``t``), or a sequence of per-state index
            sets of source frames, which must partition the transitions.
        num_states: number of states for a state vector (default ``max(states) + 1``); states
            without transitions are allowed (their GP term is 0).

    Returns:
        One sorted integer array of source frames per state.

    Raises:
        ValueError: bad shapes, indices out of range, or index sets that do not partition the
            transitions.
    """
    lengths = [num_frames] if np.ndim(num_frames) == 0 else list(num_frames)
    all_sources, _, _ = clip_transitions(lengths, cyclic)
    num_frames, num_transitions = sum(lengths), all_sources.size
    if states is None:
        return (all_sources,)
    is_index_sets = isinstance(states, list | tuple) and all(np.ndim(s) == 1 for s in states)
    if is_index_sets:
        sets = tuple(np.sort(np.asarray(s, dtype=int).reshape(-1)) for s in states)
        if num_states is not None and num_states != len(sets):
            raise ValueError(f"num_states={num_states} but {len(sets)} index sets")
        flat = np.concatenate(sets) if sets else np.zeros(0, dtype=int)
        if flat.size != num_transitions or not np.array_equal(np.sort(flat), all_sources):
            raise ValueError(
                f"the index sets must partition the {num_transitions} transition sources "
                "(each source frame in exactly one state)"
            )
        return sets
    s = np.asarray(states)
    if s.shape != (num_frames,) or not np.issubdtype(s.dtype, np.integer):
        raise ValueError(f"states must be integers of shape ({num_frames},), got {s.shape}")
    if s.min() < 0:
        raise ValueError("state indices must be >= 0")
    n = int(s.max()) + 1 if num_states is None else int(num_states)
    if s.max() >= n:
        raise ValueError(f"state index {int(s.max())} >= num_states={n}")
    src = s[all_sources]
    return tuple(all_sources[src == k] for k in range(n))


def log_observation(
    Z: jax.Array, log_obs_noise: jax.Array, Q: jax.Array, lmap: LatentMap
) -> jax.Array:
    """``Σ_t Σ_j log N(q_tj; f⁻¹(z_t)_j, σ_q² c_j²)``.

    With scaled residuals ``r_tj = (q_tj - f⁻¹(z_t)_j) / c_j`` and ``l = log σ_q²``::

        -N D/2 log 2π - N Σ_j log c_j - N D l / 2 - e^{-l} Σ r² / 2

    Args:
        Z: latents ``(num_frames, latent_dim)``.
        log_obs_noise: ``l = log σ_q²``, a scalar.
        Q: poses ``(num_frames, pose_dim)``.
        lmap: the fixed latent map.

    Returns:
        The scalar log-likelihood.
    """
    N, D = Q.shape
    R = (Q - reconstruct(lmap, Z)) / lmap.scale  # r_tj
    return (
        -0.5 * N * D * (_LOG_2PI + log_obs_noise)
        - N * jnp.sum(jnp.log(lmap.scale))
        - 0.5 * jnp.exp(-log_obs_noise) * jnp.sum(R * R)
    )


def log_initial(Z: jax.Array, x1_scale: float) -> jax.Array:
    """``log N(z_1; 0, σ₁² I) = -d/2 log(2π σ₁²) - |z_1|² / (2 σ₁²)``."""
    z1 = Z[0]
    d = z1.shape[0]
    return -0.5 * d * (_LOG_2PI + 2.0 * np.log(x1_scale)) - 0.5 * jnp.sum(z1 * z1) / x1_scale**2


def log_dynamics(
    Z: jax.Array,
    theta: Mapping[str, jax.Array],
    sources: Sequence[np.ndarray],
    *,
    kernel_fn: Callable[[Mapping[str, jax.Array]], Kernel] = gpdm_kernel,
    jitter: float = DEFAULT_JITTER,
    successor: np.ndarray | None = None,
) -> jax.Array:
    """``Σ_s log p(Z₊^s | Z₋^s, θ_s)``: per-state GP likelihoods of the transitions.

    State ``s`` has inputs ``Z₋^s = Z[sources[s]]`` and targets
    ``Z₊^s = Z[(sources[s] + 1) mod N]`` (``Z[successor[sources[s]]]`` when ``successor``, the
    target frame of each source frame, is given); a state without transitions contributes 0.

    Args:
        Z: latents ``(num_frames, latent_dim)``.
        theta: log hyperparameters, leaves ``()`` shared or ``(num_states,)`` per state
            (:mod:`bayes_gpdm.dynamics.theta`).
        sources: per-state source frames (:func:`transition_sources`), static numpy arrays.
        kernel_fn: builds the kernel from one state's log hyperparameters.
        jitter: absolute diagonal jitter of the Gram matrices.
        successor: ``(num_frames,)`` target frame per source frame (several clips).

    Returns:
        The scalar log-likelihood (``-inf`` if a Cholesky factorisation fails).
    """
    N = Z.shape[0]
    succ = (np.arange(N) + 1) % N if successor is None else np.asarray(successor)
    total = jnp.zeros((), dtype=Z.dtype)
    for s, src in enumerate(sources):
        if src.size == 0:
            continue
        theta_s = for_state(theta, s)
        total = total + log_marginal_likelihood(
            kernel_fn(theta_s), Z[src], Z[succ[src]], jitter=jitter
        )
    return total


def initial_log_obs_noise(Q: jax.Array, lmap: LatentMap) -> float:
    """``log σ_q²`` at the PCA latents: the log mean squared scaled PCA residual.

    Floored at ``1e-6`` times the mean squared scaled feature (``Q`` is ``(num_frames,
    pose_dim)``; the residual is ``Q_scaled - f(Q) W`` with ``Q_scaled = (Q - m) / c``).
    """
    Q_scaled = (Q - lmap.mean) / lmap.scale
    resid = float(jnp.mean((Q_scaled - project(lmap, Q) @ lmap.components) ** 2))
    return float(np.log(max(resid, 1e-6 * max(float(jnp.mean(Q_scaled**2)), 1e-12))))


def _all_finite(tree) -> jax.Array:
    leaves = jax.tree_util.tree_leaves(tree)
    if not leaves:
        return jnp.asarray(True)
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in leaves]))


def _within_bound(tree) -> jax.Array:
    leaves = jax.tree_util.tree_leaves(tree)
    if not leaves:
        return jnp.asarray(True)
    return jnp.all(jnp.stack([jnp.all(jnp.abs(x) <= LOG_BOUND) for x in leaves]))


def _check_poses(Q, lmap: LatentMap) -> jax.Array:
    """``Q`` as float64 ``(num_frames, pose_dim)`` of ``lmap``, or ``ValueError``."""
    Q = jnp.asarray(Q, dtype=jnp.float64)
    if Q.ndim != 2 or Q.shape[1] != lmap.components.shape[1]:
        raise ValueError(
            f"Q must be (num_frames, pose_dim={lmap.components.shape[1]}), got {Q.shape}"
        )
    return Q


def _initial_theta(
    Z0: jax.Array,
    sources: Sequence[np.ndarray],
    successor: np.ndarray,
    theta0: Mapping[str, Any] | None,
    kernel_fn: Callable[[Mapping[str, jax.Array]], Kernel],
    share_theta: bool,
) -> dict[str, jax.Array]:
    """The starting θ: ``theta0`` or the data-driven start on all transitions of ``Z0``,
    broadcast to ``(num_states,)`` leaves when per state.
    """
    S = len(sources)
    if theta0 is None:
        if kernel_fn is not gpdm_kernel:
            raise ValueError("theta0 is required with a custom kernel_fn")
        all_src = np.concatenate(sources)
        theta0 = initial_gpdm_theta(Z0[all_src], Z0[successor[all_src]])
    theta0 = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in theta0.items()}
    if not share_theta:
        theta0 = {k: jnp.broadcast_to(v, (S,)) + 0.0 for k, v in theta0.items()}
    return theta0


def _check_fixed(fixed: Mapping[str, Any], full0: Position, theta_shape: tuple) -> Position:
    """The fixed entries as float64, checked against the full initial position ``full0``:
    θ leaves of shape ``theta_shape``, values finite and within ``[-LOG_BOUND, LOG_BOUND]``.
    """
    fixed = dict(fixed)
    if "theta" in fixed:
        fixed["theta"] = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in fixed["theta"].items()}
        shape = theta_shape
        for k, v in fixed["theta"].items():
            if v.shape != shape:
                raise ValueError(f"fixed theta[{k!r}] has shape {v.shape}, expected {shape}")
    if "log_obs_noise" in fixed:
        fixed["log_obs_noise"] = jnp.asarray(fixed["log_obs_noise"], dtype=jnp.float64)
    reference = {**full0, **fixed}
    if not (bool(_all_finite(fixed)) and bool(_within_bound({k: reference[k] for k in fixed}))):
        raise ValueError("fixed parameters must be finite and within [-LOG_BOUND, LOG_BOUND]")
    return fixed


def _build_logdensity(
    Q: jax.Array,
    lmap: LatentMap,
    transitions: tuple[Sequence[np.ndarray], np.ndarray, np.ndarray],
    fixed: Position,
    reference: Position,
    *,
    log_prior_theta: Callable[[Mapping[str, jax.Array]], jax.Array],
    log_prior_noise: Callable[[jax.Array], jax.Array],
    x1_scale: float,
    kernel_fn: Callable[[Mapping[str, jax.Array]], Kernel],
    jitter: float,
) -> Callable[[Position], jax.Array]:
    """``logdensity_fn(position)`` of :func:`make_latent_logdensity`; ``transitions`` is
    ``(per-state sources, successor of each frame, first frame of each clip)`` and ``reference``
    a valid full position that stands in for rejected ones (so no NaN reaches the gradient).
    """
    sources, successor, firsts = transitions
    num_states = len(sources)

    def log_prior_theta_all(theta):
        if not is_per_state(theta):
            return log_prior_theta(theta)
        return sum(log_prior_theta(for_state(theta, s)) for s in range(num_states))

    def logdensity_fn(position: Position) -> jax.Array:
        full = {**fixed, **position}
        log_scale = {"theta": full["theta"], "log_obs_noise": full["log_obs_noise"]}
        ok = _all_finite(full) & _within_bound(log_scale)
        # double-where: evaluate at a valid position when rejecting, so gradients stay finite
        safe = jax.tree_util.tree_map(lambda x, r: jnp.where(ok, x, r), full, reference)
        Z, theta, l_obs = safe["Z"], safe["theta"], safe["log_obs_noise"]
        value = (
            log_observation(Z, l_obs, Q, lmap)  # Σ_t log N(q_t; f⁻¹(z_t), σ_q² diag(c²))
            + sum(log_initial(Z[i:], x1_scale) for i in firsts)  # Σ_c log p(z_{c,1})
            + log_dynamics(  # Σ_s log p(Z₊^s | Z₋^s, θ_s)
                Z, theta, sources, kernel_fn=kernel_fn, jitter=jitter, successor=successor
            )
        )
        if "theta" not in fixed:
            value = value + log_prior_theta_all(theta)
        if "log_obs_noise" not in fixed:
            value = value + log_prior_noise(l_obs)
        return jnp.where(ok & jnp.isfinite(value), value, -jnp.inf)

    return logdensity_fn


def make_latent_logdensity(
    Q,
    lmap: LatentMap,
    *,
    cyclic: bool | Sequence[bool],
    clips: Sequence[int] | None = None,
    states: Sequence[Sequence[int]] | np.ndarray | None = None,
    num_states: int | None = None,
    share_theta: bool = True,
    log_prior_theta: Callable[[Mapping[str, jax.Array]], jax.Array],
    log_prior_noise: Callable[[jax.Array], jax.Array],
    fixed: Mapping[str, Any] | None = None,
    theta0: Mapping[str, Any] | None = None,
    x1_scale: float = 1.0,
    kernel_fn: Callable[[Mapping[str, jax.Array]], Kernel] = gpdm_kernel,
    jitter: float = DEFAULT_JITTER,
) -> tuple[Callable[[Position], jax.Array], Position]:
    """The joint log posterior of ``(Z, θ, log σ_q²)`` for one clip (see the module docstring).

    ``log p(position) = log_observation + log_initial + log_dynamics + log_prior_theta(θ)
    + log_prior_noise(log σ_q²)``, up to the evidence. With per-state θ the prior is
    ``Σ_s log_prior_theta(θ_s)``.

    The returned ``logdensity_fn(position) -> scalar`` is pure and jittable, float64, and
    returns ``-inf`` (never NaN) for a position with a non-finite leaf, a log-scale parameter
    outside ``[-LOG_BOUND, LOG_BOUND]``, a failed Cholesky factorisation, or any other
    non-finite value; its gradient is then finite (a rejected position is replaced by the
    initial one before evaluation, so no NaN leaks through the unselected branch).

    Args:
        Q: poses of the clip ``(num_frames, pose_dim)`` (of the clips, end to end).
        lmap: the fixed latent map ``f`` (``latent_dim`` columns).
        cyclic: the clip loops: add the wrap transition ``z_N -> z_1`` (one flag per clip).
        clips: frames per clip when ``Q`` holds several (default one clip): one dynamics GP
            over the transitions within the clips (:func:`clip_transitions`) and
            ``p(z_{c,1})`` for the first frame of each.
        states: ``None``, a state per frame, or per-state index sets of transition source
            frames (see :func:`transition_sources`); labels are fixed.
        num_states: number of states for a state vector.
        share_theta: one θ for all states (scalars) or one per state (arrays
            ``(num_states,)`` in the position).
        log_prior_theta: ``log p(θ)`` of one θ dict (scalars), pure JAX.
        log_prior_noise: ``log p(log σ_q²)``, pure JAX, of a scalar.
        fixed: parameters held fixed and left out of the position: ``{"theta": dict}`` and/or
            ``{"log_obs_noise": scalar}``; priors of fixed parameters are not added.
        theta0: initial θ (one dict of scalars, broadcast to the states when per state);
            default data-driven from the PCA latents
            (:func:`~bayes_gpdm.dynamics.model.initial_gpdm_theta`, GPDM kernel only).
        x1_scale: standard deviation ``σ₁`` of ``p(z_1) = N(0, σ₁² I)``.
        kernel_fn: builds the kernel from a θ dict (default the GPDM kernel).
        jitter: absolute diagonal jitter of the GP Gram matrices.

    Returns:
        ``(logdensity_fn, initial_position)``. ``initial_position`` has ``Z = f(Q)`` (the PCA
        latents), ``θ = theta0`` and ``log σ_q²`` = log of the mean squared scaled PCA
        residual (floored at ``1e-6`` times the mean squared scaled feature), minus the fixed
        entries.

    Raises:
        ValueError: bad shapes or states, unknown fixed keys, a non-GPDM ``kernel_fn``
            without ``theta0``, or fixed values outside the support.
        Float64Required: JAX is not in float64.
    """
    require_float64()
    Q = _check_poses(Q, lmap)
    unknown = set(fixed or {}) - {"theta", "log_obs_noise"}
    if unknown:
        raise ValueError(f"unknown fixed parameters {sorted(unknown)}")
    N = Q.shape[0]
    lengths = [N] if clips is None else [int(n) for n in clips]
    if sum(lengths) != N:
        raise ValueError(f"clips of {sum(lengths)} frames for Q of {N}")
    sources = transition_sources(lengths, cyclic=cyclic, states=states, num_states=num_states)
    all_src, all_tgt, firsts = clip_transitions(lengths, cyclic)
    successor = np.full(N, -1)
    successor[all_src] = all_tgt
    Z0 = project(lmap, Q)  # f(Q): the PCA latents
    full0 = {
        "Z": Z0,
        "theta": _initial_theta(Z0, sources, successor, theta0, kernel_fn, share_theta),
        "log_obs_noise": jnp.asarray(initial_log_obs_noise(Q, lmap), dtype=jnp.float64),
    }
    fixed = _check_fixed(fixed or {}, full0, () if share_theta else (len(sources),))
    logdensity_fn = _build_logdensity(
        Q,
        lmap,
        (sources, successor, firsts),
        fixed,
        {**full0, **fixed},
        log_prior_theta=log_prior_theta,
        log_prior_noise=log_prior_noise,
        x1_scale=x1_scale,
        kernel_fn=kernel_fn,
        jitter=jitter,
    )
    return logdensity_fn, {k: v for k, v in full0.items() if k not in fixed}


# ----------------------------------------------------------------------------------------------
# MAP point (GPDM-style estimate)
# ----------------------------------------------------------------------------------------------


class MapResult(NamedTuple):
    """Result of :func:`latent_map_point`.

    Attributes:
        position: the MAP position, a pytree like the initial one.
        log_density: ``logdensity_fn`` there.
        nit: L-BFGS iterations.
        nfev: value-and-gradient evaluations.
        success: L-BFGS met its convergence test.
        message: L-BFGS's message.
    """

    position: Position
    log_density: float
    nit: int
    nfev: int
    success: bool
    message: str


def latent_map_point(
    logdensity_fn: Callable[[Position], jax.Array],
    initial_position: Position,
    *,
    max_iter: int = 2000,
    gtol: float = 1e-6,
) -> MapResult:
    """The MAP estimate ``argmax log p(Z, θ, log σ_q² | Q)`` by L-BFGS-B (the GPDM point estimate).

    Minimises ``-logdensity_fn`` with :func:`scipy.optimize.minimize` (``jac=True``), value and
    gradient from one jitted :func:`jax.value_and_grad`; the pytree is flattened with
    :func:`jax.flatten_util.ravel_pytree` at that boundary only. Non-finite trial points are
    returned to the line search as ``+inf`` (rejected).

    Args:
        logdensity_fn: from :func:`make_latent_logdensity`.
        initial_position: starting point (finite log density).
        max_iter: iteration limit.
        gtol: tolerance on the largest absolute gradient component.

    Returns:
        A :class:`MapResult`.

    Raises:
        ValueError: the log density is not finite at ``initial_position``.
    """
    x0, unravel = ravel_pytree(initial_position)
    value_and_grad = jax.jit(jax.value_and_grad(lambda x: -logdensity_fn(unravel(x))))

    def fun(x):
        v, g = value_and_grad(jnp.asarray(x))
        v, g = float(v), np.asarray(g)
        if not (np.isfinite(v) and np.all(np.isfinite(g))):
            return np.inf, np.zeros_like(g)
        return v, g

    if not np.isfinite(fun(np.asarray(x0))[0]):
        raise ValueError("the log density is not finite at initial_position")
    res = scipy.optimize.minimize(
        fun,
        np.asarray(x0),
        jac=True,
        method="L-BFGS-B",
        options={"maxiter": max_iter, "gtol": gtol, "ftol": 1e-12},
    )
    return MapResult(
        position=unravel(jnp.asarray(res.x)),
        log_density=-float(res.fun),
        nit=int(res.nit),
        nfev=int(res.nfev),
        success=bool(res.success),
        message=str(res.message),
    )


# ----------------------------------------------------------------------------------------------
# NUTS
# ----------------------------------------------------------------------------------------------


class ChainStats(NamedTuple):
    """Per-chain diagnostics, each ``(num_chains,)``.

    Attributes:
        num_divergent: divergent transitions while sampling (``info.is_divergent``), ints ≥ 0.
        num_warmup_divergent: divergent transitions during warmup.
        acceptance_rate: mean NUTS acceptance statistic.
        mean_num_steps: mean number of leapfrog steps per transition.
        step_size: adapted step size.
        ebfmi: ``Σ_t (E_t - E_{t-1})² / Σ_t (E_t - Ē)²`` of the Hamiltonian energies ``E_t``
            (:func:`ebfmi`).
    """

    num_divergent: np.ndarray
    num_warmup_divergent: np.ndarray
    acceptance_rate: np.ndarray
    mean_num_steps: np.ndarray
    step_size: np.ndarray
    ebfmi: np.ndarray


class LatentPosterior(NamedTuple):
    """Draws of :func:`sample_latent_posterior`.

    Attributes:
        samples: the position pytree, each leaf ``(num_chains, num_samples, ...)``.
        sample_stats: per-draw ``(num_chains, num_samples)`` arrays: ``diverging``, ``energy``,
            ``acceptance_rate``, ``lp`` (log density of the draw), ``n_steps`` (leapfrog
            steps), ``tree_depth`` (trajectory doublings).
        stats: :class:`ChainStats`.
        inverse_mass_matrix: adapted diagonal ``(num_chains, num_parameters)`` (flattened
            position order).
        wall_time_s: whole call (compilation included).
        compile_time_s: tracing and compilation (0 when the compiled sampler was reused).
    """

    samples: Position
    sample_stats: dict[str, np.ndarray]
    stats: ChainStats
    inverse_mass_matrix: np.ndarray
    wall_time_s: float
    compile_time_s: float

    def to_inference_data(self):
        """An :class:`arviz.InferenceData` with ``posterior`` and ``sample_stats`` groups.

        Posterior variables: ``Z`` with dims ``("frame", "latent")``, each θ entry under its
        name (dim ``("state",)`` when per state) and ``log_obs_noise``; sample stats
        ``diverging``, ``energy``, ``acceptance_rate``, ``lp``, ``n_steps``, ``step_size``
        (the chain's adapted step size, repeated per draw) and ``tree_depth``.
        """
        import arviz as az

        posterior, dims = {}, {}
        for key, value in self.samples.items():
            if key == "theta":
                for name, v in value.items():
                    posterior[name] = np.asarray(v)
                    if np.ndim(v) == 3:
                        dims[name] = ["state"]
            else:
                posterior[key] = np.asarray(value)
        if "Z" in posterior:
            dims["Z"] = ["frame", "latent"]
        stats = dict(self.sample_stats)
        stats["step_size"] = np.broadcast_to(
            self.stats.step_size[:, None], stats["energy"].shape
        ).copy()
        return az.from_dict(posterior=posterior, sample_stats=stats, dims=dims)


def ebfmi(energy) -> np.ndarray:
    """Energy Bayesian fraction of missing information per chain.

    ``E-BFMI = Σ_{t=2}^{S} (E_t - E_{t-1})² / Σ_{t=1}^{S} (E_t - Ē)²`` (Betancourt 2016).
    It is the value of :func:`arviz.bfmi` (mean squared difference over the ``ddof=1``
    variance); below 0.3 signals poor momentum resampling (heavy-tailed energy).

    Args:
        energy: ``(num_chains, num_samples)`` Hamiltonian energies.

    Returns:
        ``(num_chains,)``.
    """
    E = np.atleast_2d(np.asarray(energy, dtype=np.float64))
    num = np.sum(np.diff(E, axis=1) ** 2, axis=1)
    den = np.sum((E - E.mean(axis=1, keepdims=True)) ** 2, axis=1)
    return num / den


class _Draw(NamedTuple):
    position: Position
    lp: jax.Array
    diverging: jax.Array
    energy: jax.Array
    acceptance_rate: jax.Array
    n_steps: jax.Array
    tree_depth: jax.Array


def _chains_fn(
    logdensity_fn, num_warmup, num_samples, target_acceptance_rate, max_doublings, init_jitter
):
    """``run(keys (C, 2), position) -> per-chain draws``: NUTS with window adaptation, vmapped.

    Traced and compiled by :func:`sample_latent_posterior`, which keeps the executable in
    :data:`_COMPILED`.
    """
    import blackjax
    from blackjax.adaptation.base import get_filter_adapt_info_fn

    def one_chain(key, position0):
        k_jitter, k_warm, k_sample = jax.random.split(key, 3)
        leaves, treedef = jax.tree_util.tree_flatten(position0)
        ks = jax.random.split(k_jitter, len(leaves))
        noisy = [
            x + init_jitter * jax.random.normal(k, x.shape, x.dtype)
            for x, k in zip(leaves, ks, strict=True)
        ]
        jittered = jax.tree_util.tree_unflatten(treedef, noisy)
        usable = jnp.isfinite(logdensity_fn(jittered))  # else start at position0 itself
        start = jax.tree_util.tree_map(lambda a, b: jnp.where(usable, a, b), jittered, position0)
        warmup = blackjax.window_adaptation(
            blackjax.nuts,
            logdensity_fn,
            is_mass_matrix_diagonal=True,
            target_acceptance_rate=target_acceptance_rate,
            adaptation_info_fn=get_filter_adapt_info_fn(info_keys={"is_divergent"}),
            max_num_doublings=max_doublings,
        )
        (state, params), warm_info = warmup.run(k_warm, start, num_warmup)
        step = blackjax.nuts(logdensity_fn, **params).step

        def body(state, k):
            state, info = step(k, state)
            return state, _Draw(
                state.position,
                state.logdensity,
                info.is_divergent,
                info.energy,
                info.acceptance_rate,
                info.num_integration_steps,
                info.num_trajectory_expansions,
            )

        _, draws = jax.lax.scan(body, state, jax.random.split(k_sample, num_samples))
        warm_div = jnp.sum(warm_info.info.is_divergent)
        return draws, params["step_size"], params["inverse_mass_matrix"], warm_div

    return jax.vmap(one_chain, in_axes=(0, None))


#: Compiled samplers, keyed on (configuration, position structure and shapes, key type and
#: chain count); the least recently used are dropped beyond :data:`_MAX_COMPILED`.
_COMPILED: collections.OrderedDict = collections.OrderedDict()
_MAX_COMPILED = 16


def sample_latent_posterior(
    logdensity_fn: Callable[[Position], jax.Array],
    initial_position: Position,
    *,
    key: jax.Array,
    num_chains: int = 4,
    num_warmup: int,
    num_samples: int,
    target_acceptance_rate: float = 0.8,
    max_num_doublings: int = 10,
    init_jitter: float = 1e-2,
) -> LatentPosterior:
    """NUTS draws from the latent posterior, ``num_chains`` independent chains.

    Each chain starts at ``initial_position`` (the PCA latents, or better the MAP of
    :func:`latent_map_point`) plus ``init_jitter · N(0, I)`` on every coordinate (the
    unjittered point if that has no finite density), runs BlackJAX's window adaptation
    (``blackjax.window_adaptation``: dual-averaging step size and diagonal inverse mass matrix,
    Stan's windows) for ``num_warmup`` steps, then ``num_samples`` NUTS transitions in a
    :func:`jax.lax.scan`. ``key`` is split into one key per chain. Chains are vmapped in one
    compiled function; it is compiled once per (``logdensity_fn`` object, ``num_chains``,
    ``num_warmup``, ``num_samples``, settings, position shapes) and reused by later calls
    (``compile_time_s == 0``), e.g. a second batch of chains with a new key. A new
    :func:`make_latent_logdensity` call gives a new function object, hence a new compilation
    (about 15 s on two CPU cores for the small models of the tests).

    Args:
        logdensity_fn: pure ``position -> scalar`` (:func:`make_latent_logdensity`).
        initial_position: one position pytree.
        key: PRNG key.
        num_chains: independent chains.
        num_warmup: adaptation steps per chain.
        num_samples: draws kept per chain.
        target_acceptance_rate: dual-averaging target.
        max_num_doublings: NUTS tree depth limit (at most ``2^max_num_doublings`` steps).
        init_jitter: standard deviation of the jitter of the starting points.

    Returns:
        A :class:`LatentPosterior`.
    """
    require_float64()
    t0 = time.perf_counter()
    position = jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype=jnp.float64), initial_position)
    keys = jax.random.split(key, num_chains)
    config = (
        logdensity_fn,
        int(num_warmup),
        int(num_samples),
        float(target_acceptance_rate),
        int(max_num_doublings),
        float(init_jitter),
    )
    leaves, treedef = jax.tree_util.tree_flatten(position)
    shapes = tuple(x.shape for x in leaves)
    cache_key = (config, treedef, shapes, str(keys.dtype), keys.shape)
    compiled = _COMPILED.get(cache_key)
    compile_time = 0.0
    if compiled is None:
        tc = time.perf_counter()
        compiled = jax.jit(_chains_fn(*config)).lower(keys, position).compile()
        compile_time = time.perf_counter() - tc
        _COMPILED[cache_key] = compiled
        while len(_COMPILED) > _MAX_COMPILED:
            _COMPILED.popitem(last=False)
    else:
        _COMPILED.move_to_end(cache_key)
    draws, step_size, inv_mass, warm_div = jax.block_until_ready(compiled(keys, position))

    sample_stats = {
        "diverging": np.asarray(draws.diverging, dtype=bool),
        "energy": np.asarray(draws.energy),
        "acceptance_rate": np.asarray(draws.acceptance_rate),
        "lp": np.asarray(draws.lp),
        "n_steps": np.asarray(draws.n_steps, dtype=np.int64),
        "tree_depth": np.asarray(draws.tree_depth, dtype=np.int64),
    }
    stats = ChainStats(
        num_divergent=sample_stats["diverging"].sum(axis=1).astype(np.int64),
        num_warmup_divergent=np.asarray(warm_div, dtype=np.int64),
        acceptance_rate=sample_stats["acceptance_rate"].mean(axis=1),
        mean_num_steps=sample_stats["n_steps"].mean(axis=1),
        step_size=np.asarray(step_size),
        ebfmi=ebfmi(sample_stats["energy"]),
    )
    return LatentPosterior(
        samples=jax.tree_util.tree_map(np.asarray, draws.position),
        sample_stats=sample_stats,
        stats=stats,
        inverse_mass_matrix=np.asarray(inv_mass),
        wall_time_s=time.perf_counter() - t0,
        compile_time_s=compile_time,
    )
