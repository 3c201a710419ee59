"""Priors on the GPDM kernel's log hyperparameters, in one place.

Every hyperparameter ``θ_j`` of the GPDM kernel (see
:data:`~bayes_gpdm.dynamics.kernels.GPDM_PARAMS`) is sampled on the log scale and gets a normal
prior there, i.e. ``θ_j`` is log-normal::

    log θ_j ~ Normal(mean_j, sd_j²),
    log p(log θ) = Σ_j [ -½ ((log θ_j - mean_j) / sd_j)² - log sd_j - ½ log 2π ].

The density is that of ``log θ`` (the sampled coordinates), so no Jacobian enters: samplers work
with :func:`log_prior` directly.

Defaults (:func:`default_priors`): each prior is centred on the data-driven starting point
:func:`~bayes_gpdm.dynamics.model.initial_gpdm_theta` (RBF and linear variances that share the mean
square ``m²`` of the targets, the median-distance lengthscale, a noise variance of ``m²/100``).
The GP likelihood is invariant to rescaling the data together with the hyperparameters, so a
proper prior must be stated relative to the data's scale; centring on these values does that and
uses the data only through its scale, not through the fit. The spreads are weakly informative:

* variances (RBF, linear, noise): ``sd = 2``, a 95 % interval of ``×/÷ e^{3.9} ≈ 50`` about the
  centre, from a negligible to a dominant share of ``m²``;
* lengthscale: ``sd = 1.5``, ``×/÷ 19`` about the median distance. Lengthscales much longer than
  the data's extent make the RBF term indistinguishable from a constant plus the linear term and
  much shorter ones interpolate noise; the likelihood is flat out there, so a slightly tighter
  prior keeps the posterior proper in practice without ruling out any scale seen in the data.

Override any entry with :meth:`GPDMPriors.replace` (or pass any mapping from names to
:class:`LogNormalPrior`); :func:`prior_predictive_rollouts` shows what a choice implies for the
dynamics (the prior predictive check).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Iterator, Mapping
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from ..config import require_float64
from ..dynamics.gp import DEFAULT_JITTER, condition
from ..dynamics.kernels import GPDM_PARAMS, gpdm_kernel
from ..dynamics.model import initial_gpdm_theta
from ..dynamics.rollout import rollout

_LOG_2PI = float(np.log(2.0 * np.pi))

#: Default prior sd (log scale) of the RBF, linear and noise variances.
VARIANCE_SD = 2.0
#: Default prior sd (log scale) of the RBF lengthscale.
LENGTHSCALE_SD = 1.5


def _register_leaves(cls, names):
    """Register a frozen dataclass as a pytree with the given fields as leaves.

    Unflattening bypasses ``__init__`` (and so validation): JAX rebuilds pytrees with tracers or
    placeholder leaves.
    """

    def unflatten(_, leaves):
        obj = object.__new__(cls)
        for name, leaf in zip(names, leaves, strict=True):
            object.__setattr__(obj, name, leaf)
        return obj

    jax.tree_util.register_pytree_node(
        cls, lambda p: (tuple(getattr(p, n) for n in names), None), unflatten
    )
    return cls


@dataclass(frozen=True)
class LogNormalPrior:
    """``θ ~ LogNormal(mean, sd²)``, i.e. ``log θ ~ Normal(mean, sd²)`` (a pytree).

    Attributes:
        mean: mean ``m`` of ``log θ``.
        sd: standard deviation ``s > 0`` of ``log θ``.
    """

    mean: float
    sd: float

    def __post_init__(self):
        if not np.isfinite(self.mean) or not (np.isfinite(self.sd) and self.sd > 0):
            raise ValueError(f"need a finite mean and a finite sd > 0; got {self.mean}, {self.sd}")

    def log_prob(self, log_value: jax.Array) -> jax.Array:
        """``log N(log θ | m, s²) = -½ ((log θ - m)/s)² - log s - ½ log 2π`` (elementwise)."""
        u = (log_value - self.mean) / self.sd
        return -0.5 * u * u - jnp.log(self.sd) - 0.5 * _LOG_2PI

    def sample(self, key: jax.Array, shape: tuple[int, ...] = ()) -> jax.Array:
        """Draws of ``log θ = m + s ε``, ``ε ~ N(0, 1)``."""
        return self.mean + self.sd * jax.random.normal(key, shape, dtype=jnp.float64)


_register_leaves(LogNormalPrior, ("mean", "sd"))


@dataclass(frozen=True)
class GPDMPriors(Mapping):
    """Priors of the four GPDM log hyperparameters: a mapping from names to priors (a pytree).

    Keys and order are those of :data:`~bayes_gpdm.dynamics.kernels.GPDM_PARAMS`. Build the
    data-relative defaults with :func:`default_priors` and change entries with :meth:`replace`.
    """

    log_rbf_variance: LogNormalPrior
    log_lengthscale: LogNormalPrior
    log_linear_variance: LogNormalPrior
    log_noise_variance: LogNormalPrior

    def __getitem__(self, name: str) -> LogNormalPrior:
        if name not in GPDM_PARAMS:
            raise KeyError(name)
        return getattr(self, name)

    def __iter__(self) -> Iterator[str]:
        return iter(GPDM_PARAMS)

    def __len__(self) -> int:
        return len(GPDM_PARAMS)

    def replace(self, **priors: LogNormalPrior) -> GPDMPriors:
        """A copy with the given entries replaced, e.g. ``p.replace(log_noise_variance=...)``."""
        unknown = set(priors) - set(GPDM_PARAMS)
        if unknown:
            raise KeyError(f"unknown hyperparameters {sorted(unknown)}; expected {GPDM_PARAMS}")
        return dataclasses.replace(self, **priors)


_register_leaves(GPDMPriors, GPDM_PARAMS)


def default_priors(
    X: jax.Array,
    Y: jax.Array,
    *,
    variance_sd: float = VARIANCE_SD,
    lengthscale_sd: float = LENGTHSCALE_SD,
) -> GPDMPriors:
    """Weakly informative priors centred on the data-driven scales (see the module docstring).

    ``mean_j = initial_gpdm_theta(X, Y)[j]``; ``sd_j = variance_sd`` for the three variances and
    ``lengthscale_sd`` for the lengthscale.

    Args:
        X: inputs ``Z₋``, ``(N, latent_dim)``.
        Y: targets ``Z₊``, ``(N, d)``.
        variance_sd: log-scale sd of the RBF, linear and noise variances.
        lengthscale_sd: log-scale sd of the lengthscale.

    Returns:
        The :class:`GPDMPriors`.

    >>> import jax.numpy as jnp
    >>> t = jnp.linspace(0.0, 2 * jnp.pi, 41)
    >>> Z = jnp.stack([jnp.cos(t), jnp.sin(t)], axis=1)
    >>> priors = default_priors(Z[:-1], Z[1:])  # Z₋, Z₊
    >>> list(priors)  # the GPDM kernel's log hyperparameters
    ['log_rbf_variance', 'log_lengthscale', 'log_linear_variance', 'log_noise_variance']
    >>> [priors[name].sd for name in priors]
    [2.0, 1.5, 2.0, 2.0]
    >>> at_centre = {name: prior.mean for name, prior in priors.items()}
    >>> round(float(log_prior(at_centre, priors)), 4)  # Σ_j (-log sd_j - ½ log 2π)
    -6.1607
    """
    centre = initial_gpdm_theta(X, Y)
    sds = {name: variance_sd for name in GPDM_PARAMS} | {"log_lengthscale": lengthscale_sd}
    return GPDMPriors(
        **{name: LogNormalPrior(float(centre[name]), float(sds[name])) for name in GPDM_PARAMS}
    )


def log_prior(theta: Mapping[str, jax.Array], priors: Mapping[str, LogNormalPrior]) -> jax.Array:
    """``log p(θ) = Σ_j log N(θ_j | mean_j, sd_j²)`` over the entries of ``theta``.

    Pure and jittable (``priors`` may be traced). Only the hyperparameters present in ``theta``
    contribute, so a model that fixes some of them passes only the free ones; array-valued entries
    (e.g. one value per state) sum over their elements.

    Args:
        theta: log hyperparameters, a subset of the keys of ``priors``.
        priors: a prior per name.

    Returns:
        The scalar log prior density of the log hyperparameters.
    """
    return sum(jnp.sum(priors[name].log_prob(value)) for name, value in theta.items())


def sample_prior(
    priors: Mapping[str, LogNormalPrior], key: jax.Array, num: int
) -> dict[str, jax.Array]:
    """``num`` independent draws of every log hyperparameter from its prior.

    Args:
        priors: a prior per name.
        key: JAX PRNG key (split once per name, in the mapping's order).
        num: number of draws.

    Returns:
        ``{name: (num,)}`` draws of the log hyperparameters.
    """
    keys = jax.random.split(key, len(priors))
    return {name: priors[name].sample(k, (num,)) for name, k in zip(priors, keys, strict=True)}


def prior_predictive_rollouts(
    priors: Mapping[str, LogNormalPrior],
    key: jax.Array,
    X: jax.Array,
    Y: jax.Array,
    z0: jax.Array,
    num_draws: int,
    num_steps: int,
    *,
    difference: bool = False,
    jitter: float = DEFAULT_JITTER,
) -> jax.Array:
    """Prior predictive check: mean rollouts of the GP conditioned on the data, θ from the prior.

    For each draw ``θ⁽ⁱ⁾ ~ p(θ)`` the dynamics GP with kernel ``k_θ⁽ⁱ⁾`` is conditioned on the
    transitions ``X -> Y`` and rolled out from ``z0`` with its mean,
    ``z_{t+1} = μ_θ⁽ⁱ⁾(z_t)`` (:func:`~bayes_gpdm.dynamics.rollout.rollout`, vmapped over draws).
    Trajectories that stay near the data for most draws mean the prior allows the dynamics seen;
    draws that diverge or collapse to a point show what the prior puts mass on besides.

    Args:
        priors: a prior for every name of :data:`~bayes_gpdm.dynamics.kernels.GPDM_PARAMS`.
        key: JAX PRNG key for the prior draws.
        X: inputs ``Z₋``, ``(N, latent_dim)``.
        Y: targets ``Z₊`` (or differences when ``difference``), ``(N, latent_dim)``.
        z0: start ``(latent_dim,)``.
        num_draws: prior draws.
        num_steps: rollout length (the first point is ``z0``).
        difference: ``Y`` holds differences ``z_{t+1} - z_t``.
        jitter: absolute jitter (see :mod:`bayes_gpdm.dynamics.gp`).

    Returns:
        ``(num_draws, num_steps, latent_dim)`` rollouts. A draw whose Gram matrix cannot be
        factorised gives NaN rows (the likelihood is ``-inf`` there).
    """
    require_float64()
    X = jnp.asarray(X, dtype=jnp.float64)
    Y = jnp.asarray(Y, dtype=jnp.float64)
    z0 = jnp.asarray(z0, dtype=jnp.float64)
    return _prior_predictive(
        priors,
        key,
        X,
        Y,
        z0,
        jitter,
        num_draws=num_draws,
        num_steps=num_steps,
        difference=difference,
    )


@functools.partial(jax.jit, static_argnames=("num_draws", "num_steps", "difference"))
def _prior_predictive(priors, key, X, Y, z0, jitter, *, num_draws, num_steps, difference):
    """Jitted body of :func:`prior_predictive_rollouts` (compiled once per shapes)."""
    thetas = sample_prior(priors, key, num_draws)

    def one(theta):
        posterior = condition(gpdm_kernel(theta), X, Y, jitter=jitter)
        return rollout(posterior, z0, num_steps, difference)

    return jax.vmap(one)(thetas)
