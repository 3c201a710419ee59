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

* variances (RBF, noise): ``sd = 2``, a 95 % interval of ``×/÷ e^{3.9} ≈ 50`` about the
  centre, from a negligible to a dominant share of ``m²``;
* the linear variance is the exception: centred ``e^{LINEAR_LOG_SHARE} = e^{-10}`` below its
  data-driven centre, ``sd = 1`` (:data:`LINEAR_LOG_SHARE`, :data:`LINEAR_SD`), so the linear
  term keeps well under 0.1 % of the function's prior variance at a typical input and the RBF
  carries the dynamics. Why: a GP function drawn with a linear term is, far from the data, a
  random linear map ``z ↦ A z``; on a cycle its spectral radius is near 1, so posterior
  uncertainty puts it above 1 in about half the draws, and a 1,000-step simulation of such a
  draw grows without bound (77 % of the function draws of the bundled walk did at its
  maximum-likelihood θ, which is almost linear: ``a_lin ≈ 0.15`` against ``a_rbf ≈ 0.001``).
  An RBF draw is bounded and reverts to the mean pose away from the data. Held-out density
  agrees: fitted to the bundled walk (d = 8), the one-step log density of the five
  ``walker/`` walks is 10.2 nats per transition with the linear term suppressed against 8.3 at
  the maximum-likelihood fit, the mean rollout keeps cycling (persistence 0.999 against 1e-5)
  and no function draws diverge (0 % against 77 %). Enough data can still override the prior:
  the five training walks of ``make report`` (191 transitions) do, and their posterior sits in
  the linear mode (``log a_lin ≈ -2.7``, ``log a_rbf ≈ -5.7``; see
  :func:`~bayes_gpdm.dynamics.model.map_starts`), where 92-96 % of the function draws diverge.
  ``default_priors(..., linear_log_share=0.0, linear_sd=2.0)``
  restores the symmetric prior;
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
from ..dynamics.model import initial_gpdm_theta, prior_log_density
from ..dynamics.rollout import rollout

_LOG_2PI = float(np.log(2.0 * np.pi))

#: Default prior sd (log scale) of the RBF, linear and noise variances.
VARIANCE_SD = 2.0
#: Default prior sd (log scale) of the RBF lengthscale.
LENGTHSCALE_SD = 1.5
#: Default shift of the linear variance's prior centre below the data-driven one (log scale):
#: the linear term's prior share of the function variance is about ``e^-10`` (module docstring).
LINEAR_LOG_SHARE = -10.0
#: Default prior sd (log scale) of the linear variance.
LINEAR_SD = 1.0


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
    linear_log_share: float = LINEAR_LOG_SHARE,
    linear_sd: float = LINEAR_SD,
) -> GPDMPriors:
    """Weakly informative priors centred on the data-driven scales (see the module docstring).

    ``mean_j = initial_gpdm_theta(X, Y)[j]`` (plus ``linear_log_share`` for the linear
    variance); ``sd_j = variance_sd`` for the RBF and noise variances, ``linear_sd`` for the
    linear variance and ``lengthscale_sd`` for the lengthscale.

    Args:
        X: inputs ``Z₋``, ``(N, latent_dim)``.
        Y: targets ``Z₊``, ``(N, d)``.
        variance_sd: log-scale sd of the RBF and noise variances.
        lengthscale_sd: log-scale sd of the lengthscale.
        linear_log_share: shift of the linear variance's centre (log scale; ``0`` centres it
            where the linear term shares the prior variance equally with the RBF).
        linear_sd: log-scale sd of the linear variance.

    Returns:
        The :class:`GPDMPriors`.

    >>> import jax.numpy as jnp
    >>> t = jnp.linspace(0.0, 2 * jnp.pi, 41)
    >>> Z = jnp.stack([jnp.cos(t), jnp.sin(t)], axis=1)
    >>> priors = default_priors(Z[:-1], Z[1:])  # Z₋, Z₊
    >>> list(priors)  # the GPDM kernel's log hyperparameters
    ['log_rbf_variance', 'log_lengthscale', 'log_linear_variance', 'log_noise_variance']
    >>> [priors[name].sd for name in priors]
    [2.0, 1.5, 1.0, 2.0]
    >>> at_centre = {name: prior.mean for name, prior in priors.items()}
    >>> round(float(log_prior(at_centre, priors)), 4)  # Σ_j (-log sd_j - ½ log 2π)
    -5.4675
    """
    centre = initial_gpdm_theta(X, Y)
    sds = {name: variance_sd for name in GPDM_PARAMS} | {
        "log_lengthscale": lengthscale_sd,
        "log_linear_variance": linear_sd,
    }
    shift = {"log_linear_variance": linear_log_share}
    return GPDMPriors(
        **{
            name: LogNormalPrior(float(centre[name]) + shift.get(name, 0.0), float(sds[name]))
            for name in GPDM_PARAMS
        }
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
    return prior_log_density(theta, priors)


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
