"""The training transitions of the switched GPDM's dynamics GP, shared by every predictive.

The switched model is one GP over state-augmented inputs ``(z, s)`` with the kernel
``k((z, s), (z', s')) = δ_{ss'} k_{θ_s}(z, z')``; the unswitched model is the case of one state.
This module holds that GP's data (:class:`TransitionSet`), its block-diagonal training Gram
matrix, cross-covariances and the state of a point, used by the mean rollouts and the exact
simulation (:mod:`.simulate`) and by pathwise conditioning (:mod:`.pathwise`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..dynamics.kernels import GPDM_PARAMS, gpdm_kernel
from ..dynamics.theta import by_state, for_state
from ..errors import BayesGPDMError


@partial(
    jax.tree_util.register_dataclass,
    data_fields=["X", "Y", "states"],
    meta_fields=["num_states"],
)
@dataclass(frozen=True)
class TransitionSet:
    """Training transitions of the (state-augmented) dynamics GP (a pytree; ``num_states`` is
    static).

    Attributes:
        X: sources ``Z₋`` ``(num_transitions, latent_dim)``.
        Y: targets ``Z₊`` (or differences) ``(num_transitions, latent_dim)``.
        states: state of each source ``(num_transitions,)`` (all 0 unswitched).
        num_states: states of the model.
    """

    X: jax.Array
    Y: jax.Array
    states: jax.Array
    num_states: int


def transition_set(per_state: Sequence[tuple[Any, Any]]) -> TransitionSet:
    """Stack per-state transition sets ``[(X_s, Y_s), ...]`` into one :class:`TransitionSet`.

    One pair is the unswitched model. States with no transitions are allowed (their GP is the
    prior).
    """
    if not per_state:
        raise BayesGPDMError("no transition sets given")
    Xs, Ys, ss = [], [], []
    for s, (X, Y) in enumerate(per_state):
        X = np.atleast_2d(np.asarray(X, dtype=np.float64))
        Y = np.asarray(Y, dtype=np.float64).reshape(X.shape[0], -1)
        Xs.append(X)
        Ys.append(Y)
        ss.append(np.full(X.shape[0], s, dtype=np.int32))
    X, Y = np.concatenate(Xs), np.concatenate(Ys)
    if Y.shape[1] != X.shape[1]:
        raise BayesGPDMError(
            f"targets have {Y.shape[1]} columns for {X.shape[1]}-dimensional latents; rollouts "
            "need Z₊ in the latent space"
        )
    return TransitionSet(jnp.asarray(X), jnp.asarray(Y), jnp.asarray(np.concatenate(ss)), len(Xs))


def draws_by_state(theta_draws: Mapping[str, Any], num_states: int) -> dict[str, jax.Array]:
    """Draws as ``(num_draws, num_states)`` leaves (:mod:`bayes_gpdm.dynamics.theta`)."""
    missing = [k for k in GPDM_PARAMS if k not in theta_draws]
    if missing:
        raise BayesGPDMError(f"theta draws lack {missing}")
    return by_state({k: theta_draws[k] for k in GPDM_PARAMS}, num_states, draw_axes=1)


def state_kernel(theta_s: Mapping[str, jax.Array], s):
    """The GPDM kernel of state ``s`` from per-state θ (leaves ``(num_states,)``)."""
    return gpdm_kernel(for_state(theta_s, s))


def cross_covariance(theta_s, z, s, P, ps, mask=None):
    """``δ(s, p_j) k_{θ_s}(z, P_j)`` (masked where ``mask`` is given), ``(len(P),)``: the
    covariance of ``f_s(z)`` with the values at the points ``P`` of states ``ps``.
    """
    kern = state_kernel(theta_s, s)
    keep = ps == s if mask is None else (ps == s) & mask
    return jnp.where(keep, kern(z[None], P)[0], 0.0)


def training_gram(theta_s, data: TransitionSet, jitter) -> jax.Array:
    """Block-diagonal training Gram matrix (one block per state).

    ``K_ij = δ_{s_i s_j} k_{θ_{s_i}}(x_i, x_j) + (σ²_{s_i} + jitter) δ_ij``.
    """
    X, st = data.X, data.states

    def row(x, s):
        return cross_covariance(theta_s, x, s, X, st)

    K = jax.vmap(row)(X, st)
    noise = jnp.exp(theta_s["log_noise_variance"])[st]
    return K + jnp.diag(noise + jitter)


def next_point(z, f, difference):
    """``z + f`` with difference targets, else ``f``."""
    return z + f if difference else f


def state_of(classify, params, z, num_states):
    """The state of ``z``: 0 with one state, else the argmax of the classifier's scores."""
    if classify is None or num_states == 1:
        return jnp.zeros((), jnp.int32)
    return jnp.argmax(classify(params, z)).astype(jnp.int32)
