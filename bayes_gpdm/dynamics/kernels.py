"""Covariance kernels in JAX.

A kernel is a small immutable pytree whose :meth:`Kernel.evaluate` takes **one pair** of points
``x1, x2`` (each ``(latent_dim,)``) and returns a scalar; :meth:`Kernel.__call__` vmaps it over two
sets of points, ``(n1, latent_dim) x (n2, latent_dim) -> (n1, n2)``. Kernels compose with ``+``.
White noise is not a function of the points: it only adds ``noise_variance * I`` to the Gram
matrix of a training set (:meth:`Kernel.gram`), never to cross-covariances.

Hyperparameters are stored as they enter the formulas (variances, lengthscales); the models keep
them in log space and build kernels with :func:`gpdm_kernel`.

The GPDM kernel (Wang, Fleet & Hertzmann 2008; the default of the source paper)::

    k(x, x') = a_rbf * exp(-|x - x'|^2 / (2 l^2)) + a_lin * x . x' + noise * delta(x, x')
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import jax
import jax.numpy as jnp


def _pytree(cls):
    """Register a frozen dataclass as a pytree whose fields are all leaves."""
    cls = dataclass(frozen=True)(cls)
    names = [f.name for f in fields(cls)]
    jax.tree_util.register_pytree_node(
        cls,
        lambda k: (tuple(getattr(k, n) for n in names), None),
        lambda _, leaves: cls(*leaves),
    )
    return cls


class Kernel:
    """Base class: subclasses implement :meth:`evaluate` for one pair of points."""

    def evaluate(self, x1: jax.Array, x2: jax.Array) -> jax.Array:
        raise NotImplementedError

    def noise_variance(self) -> jax.Array:
        """Variance added to the diagonal of a training Gram matrix (0 unless white noise)."""
        return jnp.zeros(())

    def __call__(self, X1: jax.Array, X2: jax.Array) -> jax.Array:
        """Cross-covariance ``(n1, n2)`` between point sets ``X1 (n1, d)`` and ``X2 (n2, d)``."""
        X1 = jnp.atleast_2d(X1)
        X2 = jnp.atleast_2d(X2)
        if X1.shape[-1] != X2.shape[-1]:
            raise ValueError(f"point dimensions differ: {X1.shape} vs {X2.shape}")
        return jax.vmap(lambda a: jax.vmap(lambda b: self.evaluate(a, b))(X2))(X1)

    def diag(self, X: jax.Array) -> jax.Array:
        """``k(x_i, x_i)`` for each row of ``X`` (without noise), ``(n,)``."""
        return jax.vmap(lambda a: self.evaluate(a, a))(jnp.atleast_2d(X))

    def gram(self, X: jax.Array) -> jax.Array:
        """Training Gram matrix ``K(X, X) + noise * I``, ``(n, n)``."""
        K = self(X, X)
        return K + self.noise_variance() * jnp.eye(K.shape[0], dtype=K.dtype)

    def __add__(self, other: Kernel) -> Kernel:
        return Sum(self, other)


@_pytree
class Sum(Kernel):
    """``k1 + k2``."""

    k1: Kernel
    k2: Kernel

    def evaluate(self, x1, x2):
        return self.k1.evaluate(x1, x2) + self.k2.evaluate(x1, x2)

    def noise_variance(self):
        return self.k1.noise_variance() + self.k2.noise_variance()


def _squared_distance(x1, x2):
    """``|x1 - x2|^2`` with a finite gradient at zero distance (no square root)."""
    d = x1 - x2
    return jnp.sum(d * d)


@_pytree
class RBF(Kernel):
    """``variance * exp(-|x - x'|^2 / (2 lengthscale^2))``."""

    variance: jax.Array
    lengthscale: jax.Array

    def evaluate(self, x1, x2):
        return self.variance * jnp.exp(-0.5 * _squared_distance(x1, x2) / self.lengthscale**2)


@_pytree
class Linear(Kernel):
    """``variance * x . x'``."""

    variance: jax.Array

    def evaluate(self, x1, x2):
        return self.variance * jnp.dot(x1, x2)


@_pytree
class WhiteNoise(Kernel):
    """``variance * delta(x, x')``: contributes to training Gram matrices only."""

    variance: jax.Array

    def evaluate(self, x1, x2):
        return jnp.zeros((), dtype=jnp.result_type(x1, x2, self.variance))

    def noise_variance(self):
        return self.variance


#: Names (and order) of the GPDM kernel's log hyperparameters.
GPDM_PARAMS = ("log_rbf_variance", "log_lengthscale", "log_linear_variance", "log_noise_variance")

#: The support of every log hyperparameter: ``|log θ| <= LOG_BOUND``. ``e^±150`` is far outside
#: any scale of latent coordinates of order one, and keeps every intermediate of the kernel and of
#: its derivatives finite in float64 (the RBF's derivative in ``l`` divides by ``l⁴ >= e^-600``).
LOG_BOUND = 150.0


def gpdm_kernel(theta: dict[str, jax.Array]) -> Kernel:
    """The GPDM kernel RBF + linear + white noise from log hyperparameters ``theta``.

    A ``theta`` outside the support (a value that is not finite, or ``|log θ| > LOG_BOUND``)
    gives a kernel whose training Gram matrix is not finite (a NaN noise variance), so the
    likelihood is ``-inf`` by the solver's failure policy (:mod:`~bayes_gpdm.dynamics.solver`),
    and its gradient is finite (zero): the exponentials are taken of ``0`` instead, never of the
    extreme value (``e^800`` would overflow, and ``0 · ∞`` in the chain rule is NaN even in a
    branch that ``where`` does not select).

    Args:
        theta: mapping with the keys of :data:`GPDM_PARAMS` (natural logs of the RBF variance,
            the RBF lengthscale, the linear variance and the noise variance).
    """
    logs = [jnp.asarray(theta[k]) for k in GPDM_PARAMS]
    ok = jnp.all(jnp.stack([jnp.all(jnp.isfinite(v) & (jnp.abs(v) <= LOG_BOUND)) for v in logs]))
    rbf, lengthscale, linear, noise = (jnp.exp(jnp.where(ok, v, 0.0)) for v in logs)
    return (
        RBF(rbf, lengthscale)
        + Linear(linear)
        + WhiteNoise(jnp.where(ok, noise, jnp.nan))  # outside the support: K not finite
    )
