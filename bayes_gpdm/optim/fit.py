"""Point estimates of log hyperparameters: maximise a log density with SCG or L-BFGS.

The log density is a pure JAX function of a dict of log hyperparameters ``theta`` (plus data
arguments). Its value and gradient are jitted once at module level, keyed on the function
object, so repeated fits with the same function and argument shapes reuse the compiled code.
The dict is flattened (:func:`jax.flatten_util.ravel_pytree`) only at the boundary with the
numpy optimisers.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize
from jax.flatten_util import ravel_pytree

from ..config import require_float64
from .scg import scg

Theta = dict[str, jax.Array]

#: L-BFGS-B's relative-reduction tolerance: tighter than scipy's 2.2e-9, so that ``gtol`` is
#: normally the test that stops it (log densities of GPs are smooth and cheap to make precise).
_LBFGS_FTOL = 1e-12


class FitResult(NamedTuple):
    """Result of :func:`fit_hyperparameters`.

    Attributes:
        theta: the optimum, a dict like ``theta0`` (float64 scalars or arrays).
        log_density: the log density there (``-neg_log_density``).
        grad: gradient of ``neg_log_density`` there, a dict like ``theta``.
        nit: optimiser iterations.
        nfev: value-and-gradient evaluations.
        success: the optimiser met its convergence test.
        message: the optimiser's message.
        method: ``"scg"`` or ``"lbfgs"``.
    """

    theta: Theta
    log_density: float
    grad: Theta
    nit: int
    nfev: int
    success: bool
    message: str
    method: str


@functools.partial(jax.jit, static_argnums=0)
def _value_and_grad(neg_log_density, theta, args):
    """``(f(theta, *args), ∇_theta f)``; one compilation per function and argument shapes."""
    return jax.value_and_grad(neg_log_density)(theta, *args)


def fit_hyperparameters(
    neg_log_density: Callable[..., jax.Array],
    theta0: Mapping[str, Any],
    *,
    args: tuple = (),
    method: str = "scg",
    max_iter: int = 1000,
    gtol: float = 1e-6,
    options: Mapping[str, Any] | None = None,
) -> FitResult:
    """Maximise a log density over log hyperparameters, i.e. minimise ``neg_log_density``.

    ``theta* = argmin_θ neg_log_density(θ, *args)`` from ``theta0``. A non-finite value (e.g.
    ``+inf`` where a Cholesky factorisation failed) is a rejected trial point for both methods.

    Args:
        neg_log_density: pure JAX function ``(theta, *args) -> scalar``, the negative log
            density. It is a static argument of a jitted function: pass the same function object
            to reuse the compilation.
        theta0: starting point, a dict of log hyperparameters (scalars or arrays).
        args: further arguments of ``neg_log_density`` (data), traced, not baked in.
        method: ``"scg"`` (:func:`bayes_gpdm.optim.scg.scg`) or ``"lbfgs"``
            (:func:`scipy.optimize.minimize` with ``method="L-BFGS-B"``, ``jac=True``).
        max_iter: maximum number of iterations.
        gtol: tolerance on the largest absolute gradient component.
        options: further method-specific options: keyword arguments of ``scg`` (``ftol``,
            ``xtol``, ...) or entries of L-BFGS-B's ``options`` (``ftol``, default ``1e-12``
            here rather than scipy's ``2.2e-9``; ``maxcor``, ...).

    Returns:
        A :class:`FitResult`.

    Raises:
        ValueError: unknown method, or a non-finite objective at ``theta0``.
        Float64Required: JAX is not in float64.
    """
    require_float64()
    theta0 = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in theta0.items()}
    x0, unravel = ravel_pytree(theta0)
    args = tuple(args)

    def fun_and_grad(x):
        value, grad = _value_and_grad(neg_log_density, unravel(jnp.asarray(x)), args)
        return float(value), np.asarray(ravel_pytree(grad)[0])

    options = dict(options or {})
    x0 = np.asarray(x0)
    if method == "scg":
        res = scg(fun_and_grad, x0, max_iter=max_iter, gtol=gtol, **options)
        x, fun, nit, nfev, success, message = (
            res.x,
            res.fun,
            res.nit,
            res.nfev,
            res.success,
            res.message,
        )
    elif method == "lbfgs":
        if not np.isfinite(fun_and_grad(x0)[0]):
            raise ValueError("the objective is not finite at theta0")

        def lbfgs_fun(x):
            value, grad = fun_and_grad(x)
            if not (np.isfinite(value) and np.all(np.isfinite(grad))):
                return np.inf, np.zeros_like(grad)  # rejected by the line search
            return value, grad

        res = scipy.optimize.minimize(
            lbfgs_fun,
            x0,
            jac=True,
            method="L-BFGS-B",
            options={"maxiter": max_iter, "gtol": gtol, "ftol": _LBFGS_FTOL, **options},
        )
        x, fun, nit, nfev, success, message = (
            res.x,
            float(res.fun),
            int(res.nit),
            int(res.nfev),
            bool(res.success),
            str(res.message),
        )
    else:
        raise ValueError(f"unknown method {method!r}; expected 'scg' or 'lbfgs'")
    _, grad = fun_and_grad(x)
    return FitResult(
        theta=unravel(jnp.asarray(x)),
        log_density=-fun,
        grad=unravel(jnp.asarray(grad)),
        nit=nit,
        nfev=nfev,
        success=success,
        message=message,
        method=method,
    )
