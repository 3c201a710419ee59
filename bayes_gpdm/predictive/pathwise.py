r"""Function-consistent GP simulation at linear cost: pathwise conditioning.

Wilson et al. (2020), *Efficiently sampling functions from Gaussian process posteriors*: a draw
of the posterior function is a draw of the prior function plus a data update,

.. math::

    f(\cdot) \mid Z_+ \;=\; \tilde f(\cdot) + k(\cdot, Z_-)\,(K + \Sigma)^{-1}
    \bigl(Z_+ - \tilde f(Z_-) - \varepsilon\bigr), \qquad \varepsilon \sim N(0, \Sigma),

with ``K + Σ`` the training Gram matrix of :func:`~bayes_gpdm.predictive.transitions.training_gram`
(noise ``σ²_s + jitter`` on the diagonal; block-diagonal over the states) and ``f̃`` a prior
draw. For the GPDM kernel ``a exp(-|z - z'|² / 2l²) + b z·z'`` the prior draw is

* RBF part: random Fourier features, ``J`` frequencies ``ω_j ~ N(0, I / l²)`` with a cosine and a
  sine each, ``f̃_rbf(z) = √(a / J) Σ_j (w_j cos ω_jᵀz + w'_j sin ω_jᵀz)``, ``w, w' ~ N(0, 1)``;
* linear part: exact, ``f̃_lin(z) = √b zᵀu``, ``u ~ N(0, I)``;

independently per state and per output column (the states' functions are independent, as in
the exact method). One draw is then an ordinary function: evaluating it at ``z_t`` costs
``O(N + J·d)`` (``N`` training transitions), so a ``T``-step rollout costs ``O(N³ + T·(N + J·d))``
against ``O(T²·(N + T))`` for the exact sequential conditioning of
:func:`~bayes_gpdm.predictive.simulate.simulate`, and a path that comes back to a point gets
exactly the same value there.

Accuracy. Each draw has its own frequencies, and ``E_ω[φ(z)ᵀφ(z')] = k_rbf(z, z')``; the update is
linear in the prior draw, so at any fixed inputs the draws' mean and covariance *over draws* are
exactly the GP posterior's (tested against the dense joint posterior). What the finite ``J``
approximates is each single function's covariance (so the higher moments of trajectories with
feedback); ``NUM_FREQUENCIES`` is chosen from the comparison of 1-, 5- and 50-step predictive
moments, quantiles and CRPS with the exact method (``tests/test_predictive_pathwise.py``, 2,000
draws of each on a noisy circle with RBF-dominated θ, the case where the features matter): the
worst Monte-Carlo z-score over those statistics was 5.5 with ``J = 4`` (the 5-step CRPS), 3.4
with 16, 1.5 with 64 and 3.9 with 256 (the 5-step sd, at the noise level of the sd estimate);
64 is the smallest ``J`` indistinguishable from exact, and the per-step cost (the ``J`` cosines
and sines of every draw) grows with ``J``: 200 steps of 64 draws on the walk take 0.2 s with 64
frequencies against 0.6 s with 256.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from ..dynamics.gp import DEFAULT_JITTER
from ..dynamics.solver import factorize
from ..dynamics.theta import for_state
from .transitions import cross_covariance, next_point, state_of, training_gram

#: Random Fourier frequencies per state and output column (each gives a cosine and a sine).
NUM_FREQUENCIES = 64


class PriorDraw(NamedTuple):
    """A draw of the prior functions of every state (standard-normal pieces; θ scales them).

    Attributes:
        omega: frequencies before the lengthscale ``(num_states, J, latent_dim)``.
        w: Fourier weights ``(num_states, 2J, out_dim)`` (cosines then sines).
        u: linear weights ``(num_states, latent_dim, out_dim)``.
    """

    omega: jax.Array
    w: jax.Array
    u: jax.Array


class PathwiseDraw(NamedTuple):
    """One posterior function draw: the prior draw and its data update ``v = (K + Σ)⁻¹ r``."""

    prior: PriorDraw
    v: jax.Array  # (num_transitions, out_dim)


def standard_normals(key, *shapes) -> list[jax.Array]:
    """Independent standard-normal arrays of the given shapes from *one* PRNG call.

    One call instead of one per array: XLA's CPU compile time grows with every threefry call
    (about a second each), and the draws are the same in distribution.
    """
    sizes = [math.prod(sh) for sh in shapes]
    flat = jax.random.normal(key, (sum(sizes),))
    cuts = list(itertools.accumulate(sizes))[:-1]
    return [x.reshape(sh) for x, sh in zip(jnp.split(flat, cuts), shapes, strict=True)]


def prior_shapes(num_states: int, latent_dim: int, out_dim: int, num_frequencies: int):
    """The shapes of :class:`PriorDraw`'s fields."""
    return (
        (num_states, num_frequencies, latent_dim),
        (num_states, 2 * num_frequencies, out_dim),
        (num_states, latent_dim, out_dim),
    )


def prior_value(theta_s, prior: PriorDraw, z, s) -> jax.Array:
    """``f̃_s(z)`` ``(out_dim,)``: the prior draw of state ``s`` at ``z`` (θ leaves per state)."""
    th = for_state(theta_s, s)
    a, ell, b = (
        jnp.exp(th[k]) for k in ("log_rbf_variance", "log_lengthscale", "log_linear_variance")
    )
    proj = prior.omega[s] @ z / ell
    J = prior.omega.shape[1]
    phi = jnp.concatenate([jnp.cos(proj), jnp.sin(proj)]) * jnp.sqrt(a / J)
    return phi @ prior.w[s] + jnp.sqrt(b) * (z @ prior.u[s])


def posterior_draw(
    theta_s, data, prior: PriorDraw, noise, jitter: float = DEFAULT_JITTER
) -> PathwiseDraw:
    """The posterior function draw of a prior draw and standard-normal ``noise`` ``(N, d)``
    (the ``ε`` of the data update, scaled here by ``√(σ²_s + jitter)``).

    NaN (flagged, never silent) when the training Gram matrix does not factorise.
    """
    at_x = jax.vmap(lambda z, s: prior_value(theta_s, prior, z, s))(data.X, data.states)
    sd = jnp.sqrt(jnp.exp(theta_s["log_noise_variance"])[data.states] + jitter)
    solver = factorize(training_gram(theta_s, data, jitter))
    v = jnp.where(solver.ok, solver.solve(data.Y - at_x - sd[:, None] * noise), jnp.nan)
    return PathwiseDraw(prior, v)


def _draw_with(key, theta_s, data, num_frequencies, jitter, *extra):
    """A posterior draw and further standard normals of the shapes ``extra``, one PRNG call."""
    n, dim = data.X.shape
    out = data.Y.shape[1]
    shapes = prior_shapes(data.num_states, dim, out, num_frequencies)
    o, w, u, noise, *rest = standard_normals(key, *shapes, (n, out), *extra)
    return posterior_draw(theta_s, data, PriorDraw(o, w, u), noise, jitter), rest


def function_value(theta_s, draw: PathwiseDraw, data, z, s) -> jax.Array:
    """``f_s(z)`` of a posterior draw: the prior draw plus ``k_s(z, Z₋)ᵀ v`` over state ``s``'s
    transitions.
    """
    k = cross_covariance(theta_s, z, s, data.X, data.states)
    return prior_value(theta_s, draw.prior, z, s) + k @ draw.v


def along_path(
    key,
    theta_s,
    data,
    path,
    path_states,
    *,
    num_frequencies: int = NUM_FREQUENCIES,
    jitter: float = DEFAULT_JITTER,
) -> jax.Array:
    """One posterior function draw evaluated along a *given* input path ``(T, out_dim)``."""
    draw, _ = _draw_with(key, theta_s, data, num_frequencies, jitter)
    path = jnp.asarray(path, jnp.float64)
    states = jnp.asarray(path_states, jnp.int32)
    return jax.vmap(lambda z, s: function_value(theta_s, draw, data, z, s))(path, states)


def simulate_pathwise(
    key,
    theta_s,
    data,
    z0,
    num_steps: int,
    *,
    classify: Callable | None = None,
    classifier_params: Any = None,
    difference: bool = False,
    process_noise: bool | jax.Array = True,
    num_frequencies: int = NUM_FREQUENCIES,
    jitter: float = DEFAULT_JITTER,
) -> tuple[jax.Array, jax.Array]:
    """One function-consistent trajectory under one θ by pathwise conditioning (pure; vmap it).

    The same process as :func:`~bayes_gpdm.predictive.simulate.simulate`,
    ``z_{t+1} = f_{s_t}(z_t) + ε_t``, with ``f`` one posterior function draw (module docstring)
    instead of values conditioned one by one. ``process_noise`` may be a traced boolean, so
    that one compiled program draws paths with and without the noise.

    Returns:
        ``(latents (num_steps, latent_dim), states (num_steps,))``.
    """
    draw, (etas,) = _draw_with(
        key, theta_s, data, num_frequencies, jitter, (num_steps - 1, data.Y.shape[1])
    )
    sd = jnp.exp(0.5 * theta_s["log_noise_variance"])

    def step(z, eta):
        s = state_of(classify, classifier_params, z, data.num_states)
        nxt = next_point(z, function_value(theta_s, draw, data, z, s), difference)
        nxt = nxt + jnp.where(process_noise, sd[s], 0.0) * eta  # a bool, or traced
        return nxt, (nxt, s)

    z0 = jnp.asarray(z0, jnp.float64)
    zl, (zs, ss) = jax.lax.scan(step, z0, etas)
    last = state_of(classify, classifier_params, zl, data.num_states)
    return jnp.concatenate([z0[None], zs]), jnp.concatenate([ss, last[None]])
