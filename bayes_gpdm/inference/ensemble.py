"""Posterior of the GPDM log hyperparameters with emcee's affine-invariant ensemble sampler.

Scope. The target is ``p(θ | Z) ∝ p(θ) Π_s p(Z₊^s | Z₋^s, θ)`` over the log hyperparameters θ
with the latent trajectories ``Z`` held fixed (the latents get their own sampler, see the NUTS
module). The log density is a pure JAX function of a pytree ``theta``; this module is the impure
shell around it: it flattens ``theta`` (:func:`jax.flatten_util.ravel_pytree`, only here), hands
emcee one batched call per half-sweep of all ensembles (``vectorize=True`` over a jitted
``vmap`` returning a numpy array, non-finite values as ``-inf``), chooses the run length, stores
chains in HDF5 and builds :class:`arviz.InferenceData`.

Ensembles and chains. The walkers of one ensemble move together (each proposal uses the others),
so they are not independent chains: convergence is judged from R-hat over ``K`` independent
ensembles, each started from its own random ball around the MAP, from the honest bulk ESS (each
ensemble's walkers read one after another) and from the integrated autocorrelation time τ
(emcee's estimator, averaged over walkers). The ``K`` ensembles of ``W`` walkers are one
:class:`emcee.EnsembleSampler` over ``K · W`` walkers whose move, :class:`GroupedStretchMove`
(emcee's documented extension point, a :class:`~emcee.moves.StretchMove`), draws each walker's
complementary walker from its own ensemble only: the ensembles stay independent Markov chains
while every call of the vectorised log density evaluates all of them (``K · W / 2`` walkers),
and one HDF5 group stores them.

Run length. The sampler advances in chunks of ``check_every`` steps; after each, the stopping
rule (:func:`check_stopping`, stated in :func:`sample_hyperparameters`) is checked on the stored
chain: split R-hat ``≤ 1.01``, bulk ESS ``≥ 400`` and τ stable (``5 %`` between checks, a run of
at least ``10 τ``), or ``n = max_steps``. Then ``burn = ⌊2 max_j τ_j⌋`` steps are discarded and
every ``thin = max(1, ⌊min_j τ_j / 2⌋)``-th step is kept, τ pooled over all walkers.

Resuming. With ``backend_path`` the chain is an :class:`emcee.backends.HDFBackend` group
``{backend_prefix}ensembles`` of one HDF5 file, written once per chunk of ``check_every`` steps
and when a chunk is interrupted by an exception (:class:`ChunkedHDFBackend`; writing every step
took most of the sampling time). Calling again with
the same path continues from the last stored state and random state (emcee's
``run_mcmc(None, n)``): stored samples are kept as they are, and since the stopping rule is a
function of the stored chain alone, an interrupted run continues, and stops at, the same Markov
chain it would have run without the interruption. A file left unreadable by a process killed
while writing it is moved aside with a :class:`ResumeWarning`, and the run starts again from
its seed: the same chain, only later (:func:`set_aside_unreadable`).

Switched dynamics. Given the state labels, transitions split into per-state sets
``(Z₋^s, Z₊^s)`` and the log posterior is ``Σ_s log p(Z₊^s | Z₋^s, θ_s) + log p(θ)``
(:func:`gpdm_log_posterior` with one pair per state). θ follows :mod:`bayes_gpdm.dynamics.theta`:
shared by the states, or one θ_s per state (``(num_states,)`` leaves), in which case the
posterior factorises, ``p(θ_1..θ_S | Z) = Π_s p(θ_s | Z^s)``, and is sampled as one run over
every state's θ (:func:`sample_switched` with ``share_hyperparameters=False``).
"""

from __future__ import annotations

import functools
import os
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import emcee
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from ..config import require_float64
from ..dynamics.gp import (
    DEFAULT_JITTER,
    fitc_log_likelihood,
    log_marginal_likelihood,
    training_covariance,
)
from ..dynamics.inducing import inducing_sets
from ..dynamics.kernels import GPDM_PARAMS, gpdm_kernel
from ..dynamics.model import initial_gpdm_theta
from ..dynamics.solver import LOG_2PI, factorize
from ..dynamics.theta import by_state, for_state, is_per_state, stack_states, state_dims
from ..errors import BayesGPDMError
from ..files import atomic_path
from ..optim.fit import fit_hyperparameters
from .diagnostics import (
    ESS_MIN,
    RHAT_MAX,
    TAU_FACTOR,
    TAU_RTOL,
    ConvergenceWarning,
    rhat_ess,
    summarize,
)
from .priors import LogNormalPrior, default_priors, log_prior

#: Default walkers per ensemble as a multiple of the dimension (emcee's advice: at least twice).
#: Measured on the walk's 4-D hyperparameter posterior (``bench speed``'s problem, 4 ensembles,
#: 2 shared cores, median of 4 seeds): W = 8/16/24/32/64 walkers per ensemble gave 90/150/244/
#: 246/251 ESS/s over 500 steps, but a result by the stopping rule (ESS 400) in 5.8/3.7/4.7/
#: 6.0/11.4 s: the rule's τ conditions count steps, so past W = 16 the extra walkers buy ESS
#: beyond the target at a higher cost per step. 4 · dim (16 here) gives the shortest time to a
#: result; ask for more walkers (``walkers_factor`` 6-8) when far more than 400 ESS is wanted.
WALKERS_FACTOR = 4
#: Default steps between checks of the stopping rule.
CHECK_EVERY = 50
#: Default standard deviation of the starting ball about the MAP, in log-hyperparameter units.
INIT_SCALE = 1e-2
#: Tries at redrawing a start point whose log density is not finite.
_MAX_INIT_TRIES = 100


# --------------------------------------------------------------------------- log densities


def gpdm_log_posterior(
    theta: Mapping[str, jax.Array],
    data: Sequence[tuple[jax.Array, jax.Array]],
    priors: Mapping[str, LogNormalPrior],
    fixed: Mapping[str, jax.Array],
    jitter: float,
    inducing: Sequence[jax.Array | None] | None = None,
) -> jax.Array:
    """Unnormalised log posterior of GPDM log hyperparameters shared by transition sets.

    ``log p(θ | Z) = Σ_s log p(Y_s | X_s, θ) + log p(θ) + const``, the GPDM transition
    likelihood (:func:`~bayes_gpdm.dynamics.gp.log_marginal_likelihood`) of each pair
    ``(X_s, Y_s)`` with state ``s``'s kernel, plus :func:`~bayes_gpdm.inference.priors.log_prior`
    of the free entries. One pair is the unswitched model; one pair per state is the switched
    model. θ follows :mod:`bayes_gpdm.dynamics.theta`: a leaf ``()`` is shared by the states, a
    leaf ``(num_states,)`` is one value per state (its prior then has ``(num_states,)`` leaves
    too). Pure and jittable; ``-inf`` where a Cholesky factorisation fails.

    With ``inducing`` a set ``s`` whose entry ``U_s`` is not ``None`` uses the FITC likelihood
    (:func:`~bayes_gpdm.dynamics.gp.fitc_log_likelihood`, a proper density of ``Y_s``, ``O(N M²)``)
    with the fixed inducing inputs ``U_s`` instead of the exact one.

    Args:
        theta: the free log hyperparameters (a subset of ``GPDM_PARAMS``).
        data: transition sets ``((X_s, Y_s), ...)``.
        priors: a prior per free name.
        fixed: the other log hyperparameters, held at these values (empty when all are free).
        jitter: absolute diagonal jitter.
        inducing: per set, inducing inputs ``U_s (M_s, latent_dim)`` (FITC) or ``None``
            (exact); ``None``: exact for every set.

    Returns:
        The scalar log posterior density (up to a constant).
    """
    full = {**fixed, **theta}
    if is_per_state(full):
        full = by_state(full, len(data))  # every leaf () or (num_states,), else an error
        kernels = [gpdm_kernel(for_state(full, s)) for s in range(len(data))]
    else:  # one kernel object: the same graph, so the same rounding, for any number of states
        kernels = [gpdm_kernel(full)] * len(data)
    if inducing is None:
        inducing = (None,) * len(data)
    value = sum(
        log_marginal_likelihood(k, X, Y, jitter=jitter)
        if U is None
        else fitc_log_likelihood(k, X, Y, U, jitter=jitter)
        for k, (X, Y), U in zip(kernels, data, inducing, strict=True)
    )
    return value + log_prior(theta, priors)


def loo_fold_log_posterior(
    theta: Mapping[str, jax.Array],
    fold: jax.Array,
    data: Sequence[tuple[jax.Array, jax.Array]],
    priors: Mapping[str, LogNormalPrior],
    fixed: Mapping[str, jax.Array],
    jitter: float,
    inducing: Sequence[jax.Array | None] | None = None,
) -> jax.Array:
    """:func:`gpdm_log_posterior` without transition ``fold`` (state-major order, traced):
    the difference of the two terms of :func:`loo_fold_terms`. Every fold has the data's
    shapes, so all folds share one compiled function (:func:`sample_loo_folds`). The prior is
    the full data's (as in the refits of :func:`~bayes_gpdm.experiment.score.refit_loo`); a
    FITC set keeps the full data's inducing inputs. ``-inf`` where a factorisation fails.
    ``jitter`` must be a Python float.
    """
    full, loo = loo_fold_terms(theta, fold, data, priors, fixed, jitter, inducing)
    value = full - loo
    return jnp.where(jnp.isfinite(value), value, -jnp.inf)


def loo_fold_terms(
    theta: Mapping[str, jax.Array],
    fold: jax.Array,
    data: Sequence[tuple[jax.Array, jax.Array]],
    priors: Mapping[str, LogNormalPrior],
    fixed: Mapping[str, jax.Array],
    jitter: float,
    inducing: Sequence[jax.Array | None] | None = None,
) -> tuple[jax.Array, jax.Array]:
    """``(log p(Y | θ) + log p(θ), log p(y_i | y_-i, θ))`` for transition ``i = fold``.

    The transitions of a state are jointly Gaussian, ``Y_s[:, c] ~ N(0, C_s)``, so by the chain
    rule ``log p(Y_-i | θ) = log p(Y | θ) - log p(y_i | y_-i, θ)``: the likelihood of the data
    without transition ``i`` is the full likelihood less ``i``'s exact leave-one-out
    conditional. For an exact set, with ``C = L Lᵀ``, ``A = L⁻¹ Y`` (the likelihood's own
    whitened targets) and ``v = L⁻¹ e_j`` (one more triangular solve), ``[C⁻¹]_jj = vᵀv`` and
    ``(C⁻¹ Y)_j = vᵀ A``, so ``log p(y_j | y_-j) = Σ_columns [-½ log 2π + ½ log c_j - α_jc² /
    (2 c_j)]`` (R&W eqs. 5.10-5.12, as :func:`~bayes_gpdm.inference.comparison.loo_pointwise`)
    costs ``O(N²)`` beside the factorisation; a FITC set's term is
    :func:`~bayes_gpdm.inference.comparison.loo_pointwise_fitc` (the FITC covariance's
    Gaussian). Both terms are ``-inf`` where a factorisation fails.
    """
    from .comparison import loo_pointwise_fitc

    full = {**fixed, **theta}
    S = len(data)
    if is_per_state(full):
        full = by_state(full, S)
        thetas = [for_state(full, s) for s in range(S)]
        kernels = [gpdm_kernel(t) for t in thetas]
    else:
        thetas = [full] * S
        kernels = [gpdm_kernel(full)] * S
    inducing = (None,) * S if inducing is None else inducing
    value, loo_term, offset = 0.0, 0.0, 0
    for t, k, (X, Y), U in zip(thetas, kernels, data, inducing, strict=True):
        n, d = Y.shape
        j = fold - offset
        inside = (j >= 0) & (j < n)
        if U is None:
            solver = factorize(training_covariance(k, X, jitter))
            e = (jnp.arange(n) == j).astype(Y.dtype)
            B = solver.whiten(jnp.concatenate([Y, e[:, None]], axis=1))  # L⁻¹ [Y, e_j]
            A, v = B[:, :d], B[:, d]
            lml = -d * solver.half_log_det() - 0.5 * jnp.sum(A * A) - 0.5 * n * d * LOG_2PI
            c, a = v @ v, v @ A  # [C⁻¹]_jj, (C⁻¹ Y)_j
            loo = -0.5 * d * LOG_2PI + 0.5 * d * jnp.log(c) - 0.5 * jnp.sum(a * a) / c
            ok = solver.ok & jnp.isfinite(lml)
        else:
            loo = loo_pointwise_fitc(t, X, Y, U, jitter=jitter)[jnp.clip(j, 0, n - 1)]
            lml = fitc_log_likelihood(k, X, Y, U, jitter=jitter)
            ok = jnp.isfinite(lml)
        value = value + jnp.where(ok, lml, -jnp.inf)
        # only the fold's own state has a leave-one-out term (elsewhere v = 0 and c = 0)
        loo_ok = ok & jnp.isfinite(loo)
        loo_term = loo_term + jnp.where(inside, jnp.where(loo_ok, loo, -jnp.inf), 0.0)
        offset += n
    return value + log_prior(theta, priors), loo_term


@functools.cache
def _fold_problem(jitter: float) -> Callable:
    """Problem ``g`` of :func:`sample_loo_folds`, fold ``folds[g]``, with a static ``jitter``
    (the leave-one-out functions compile it in): one function object per jitter, so one
    compilation per shapes.
    """

    def problem(theta, g, folds, data, priors, fixed, inducing):
        return loo_fold_log_posterior(theta, folds[g], data, priors, fixed, jitter, inducing)

    return problem


def _neg_gpdm_log_posterior(theta, data, priors, fixed, jitter, inducing=None):
    """``-gpdm_log_posterior`` for the MAP fit (module level: compiled once per shapes)."""
    return -gpdm_log_posterior(theta, data, priors, fixed, jitter, inducing)


def _as_inducing(data, inducing):
    """The ``inducing`` argument of :func:`gpdm_log_posterior` from an ``inducing`` option.

    ``"auto"``, ``None``/``0`` or an integer ``M``: chosen by
    :func:`~bayes_gpdm.dynamics.inducing.inducing_sets` (farthest-point inducing inputs of each
    set's ``X``, fixed before sampling); a sequence is taken as given (``U_s`` or ``None`` per set).
    """
    if inducing is None or isinstance(inducing, str | int | np.integer):
        sets = inducing_sets(data, inducing)
    else:
        sets = tuple(inducing)
    if sets is None:
        return None
    return tuple(None if U is None else jnp.asarray(U, dtype=jnp.float64) for U in sets)


def _leaf_names(tree) -> tuple[str, ...]:
    """One name per flat coordinate, in :func:`ravel_pytree` order (``name`` or ``name[i]``)."""
    names = []
    for path, leaf in jax.tree_util.tree_flatten_with_path(tree)[0]:
        base = ".".join(
            str(getattr(p, "key", getattr(p, "name", getattr(p, "idx", p)))) for p in path
        )
        size = int(np.size(leaf))
        if np.ndim(leaf) == 0:
            names.append(base or "x")
        else:
            names.extend(f"{base}[{i}]" for i in range(size))
    return tuple(names)


@functools.cache
def batched_log_density(logdensity_fn: Callable, treedef, shapes: tuple) -> Callable:
    """``jit(vmap(x -> logdensity_fn(unravel(x), *args)))`` with non-finite values as ``-inf``.

    Cached on the function object and the parameter structure, so every ensemble (and every later
    call with the same function) reuses one compiled function per batch shape; data enter as
    traced ``args``.
    """
    template = jax.tree_util.tree_unflatten(
        treedef, [jnp.zeros(s, dtype=jnp.float64) for s in shapes]
    )
    _, unravel = ravel_pytree(template)

    def flat(x, args):
        value = logdensity_fn(unravel(x), *args)
        return jnp.where(jnp.isfinite(value), value, -jnp.inf)  # never NaN

    return jax.jit(jax.vmap(flat, in_axes=(0, None)))


def evaluate_walkers(batched: Callable, x: np.ndarray, args: tuple) -> np.ndarray:
    """The numpy boundary: ``(num_walkers, dim)`` positions -> ``(num_walkers,)`` float64."""
    # numpy in, numpy out: jnp.asarray on the input would cost more than the evaluation itself
    value = np.asarray(batched(np.asarray(x, dtype=np.float64), args), dtype=np.float64)
    return np.where(np.isfinite(value), value, -np.inf)


# --------------------------------------------------------------------------- result


@dataclass(frozen=True)
class EnsembleResult:
    """Draws from :func:`sample_hyperparameters`, after burn-in and thinning.

    Draw layout: within an ensemble the kept steps ``t = burn + thin - 1, burn + 2 thin - 1, ...``
    are taken in order and, at each, the walkers ``0 .. num_walkers - 1``, i.e.
    ``draw = step_index * num_walkers + walker``. Thinned by ``τ/2`` after a burn-in of ``2τ``,
    successive draws of one walker are weakly correlated (about ``e^{-1/2}`` for an AR(1)-like
    chain) and the walkers of one step nearly independent. An ESS estimator read along this
    order sees neighbouring walkers and overstates the ESS, so
    :func:`~bayes_gpdm.inference.diagnostics.summarize` computes every ESS on the walker-major
    order (:func:`~bayes_gpdm.inference.diagnostics.walker_major`); :attr:`ess_tau` gives
    emcee's estimate ``num_ensembles · num_walkers · (num_steps - burn) / τ`` beside it.

    Attributes:
        names: one name per flat coordinate (``ravel_pytree`` order).
        chains: ``(num_ensembles, num_draws, dim)`` flat draws.
        log_prob: ``(num_ensembles, num_draws)`` log densities of the draws.
        tau: ``(dim,)`` integrated autocorrelation times (steps) at the last check, pooled over
            ensembles (the estimate the run-length rule, burn-in and thinning use).
        tau_ensembles: ``(num_ensembles, dim)`` the same, estimated per ensemble.
        acceptance: ``(num_ensembles, num_walkers)`` acceptance fraction of every walker.
        num_walkers: walkers per ensemble.
        num_steps: steps of every ensemble, burn-in included.
        burn: steps discarded at the start.
        thin: thinning interval (steps).
        converged: the stopping rule stopped the run (rather than ``max_steps``).
        wall_time: seconds spent sampling (compilation excluded).
        compile_time: seconds spent compiling (first calls of the batched log density).
        unravel: maps a flat ``(dim,)`` vector back to the ``theta`` pytree.
    """

    names: tuple[str, ...]
    chains: np.ndarray
    log_prob: np.ndarray
    tau: np.ndarray
    tau_ensembles: np.ndarray
    acceptance: np.ndarray
    num_walkers: int
    num_steps: int
    burn: int
    thin: int
    converged: bool
    wall_time: float
    compile_time: float
    unravel: Callable = field(repr=False, compare=False)

    @property
    def num_ensembles(self) -> int:
        return self.chains.shape[0]

    @property
    def ess_tau(self) -> np.ndarray:
        """Effective sample size per parameter by emcee's rule, all ensembles together.

        ``num_ensembles · num_walkers · (num_steps - burn) / τ_j``, ``(dim,)``.
        """
        return self.num_ensembles * self.num_walkers * (self.num_steps - self.burn) / self.tau

    def theta_draws(self) -> Any:
        """The draws as a ``theta`` pytree with leading ``(num_ensembles, num_draws)`` axes."""
        flat = jnp.asarray(self.chains)
        return jax.vmap(jax.vmap(self.unravel))(flat)

    def to_inference_data(self, state_names: Sequence[str] | None = None):
        """An :class:`arviz.InferenceData`: chains are ensembles, draws as described above.

        ``posterior`` has one variable per hyperparameter; a per-state one
        (:mod:`bayes_gpdm.dynamics.theta`) has the dimension ``state`` with ``state_names`` as
        coordinates. A θ that is not a mapping has one scalar variable per flat coordinate
        (:attr:`names`);
        ``sample_stats`` has ``lp`` (the log density) and ``acceptance`` (the acceptance
        fraction of the walker that made the draw). ``sample_stats.attrs`` carry ``tau_<name>``
        (pooled), ``tau_ensembles_<name>`` (per ensemble), ``num_steps``, ``burn``, ``thin``,
        ``num_walkers`` and ``converged`` for
        :func:`~bayes_gpdm.inference.diagnostics.summarize`.
        """
        import arviz as az

        num_kept = self.chains.shape[1] // self.num_walkers
        acc = np.tile(self.acceptance, (1, num_kept))  # draw = step * num_walkers + walker
        attrs = {
            "sampler": "emcee",
            "num_steps": int(self.num_steps),
            "burn": int(self.burn),
            "thin": int(self.thin),
            "num_walkers": int(self.num_walkers),
            "converged": int(self.converged),
            "wall_time": float(self.wall_time),
            "compile_time": float(self.compile_time),
        }
        for j, n in enumerate(self.names):
            attrs[f"tau_{n}"] = float(self.tau[j])
            attrs[f"tau_ensembles_{n}"] = self.tau_ensembles[:, j].astype(np.float64)
        draws = self.theta_draws()
        if isinstance(draws, Mapping):
            posterior = {k: np.asarray(v) for k, v in draws.items()}
            dims = state_dims(draws, draw_axes=2)
        else:
            posterior = {n: self.chains[..., j] for j, n in enumerate(self.names)}
            dims = {}
        coords = {"state": list(state_names)} if state_names is not None else None
        idata = az.from_dict(
            posterior=posterior,
            sample_stats={"lp": self.log_prob, "acceptance": acc},
            dims={k: v for k, v in dims.items() if v},
            coords=coords,
        )
        idata.sample_stats.attrs.update(attrs)
        return idata


#: zlib level of :func:`save_netcdf` (HDF5's deflate filter, with the byte-shuffle filter).
NETCDF_COMPLEVEL = 4


def netcdf_encoding(dataset, *, float32: bool = False) -> dict:
    """The xarray ``encoding`` of every numeric variable of ``dataset``: zlib at
    :data:`NETCDF_COMPLEVEL` after HDF5's byte shuffle (which groups the bytes of equal
    significance, so floats compress better), and with ``float32`` the float64 variables
    stored as float32.
    """
    out = {}
    for name, var in dataset.variables.items():
        if var.dtype.kind not in "biufc":
            continue
        enc = {"zlib": True, "complevel": NETCDF_COMPLEVEL, "shuffle": True}
        if float32 and var.dtype == np.float64:
            enc["dtype"] = "float32"
        out[name] = enc
    return out


def save_netcdf(idata, path: str | os.PathLike, *, float32_groups: Sequence[str] = ()) -> None:
    """Write ``idata`` to NetCDF4/HDF5 atomically (:func:`~bayes_gpdm.files.atomic_path`),
    compressed (:func:`netcdf_encoding`).

    The layout is ArviZ's (``InferenceData.to_netcdf``: the attributes at the root, one HDF5
    group per InferenceData group), so ``arviz.from_netcdf`` and :func:`load_netcdf` read it.
    The float64 variables of the groups ``float32_groups`` are stored as float32 (e.g. the
    ``posterior_predictive`` trajectories, whose Monte-Carlo spread is far above float32's
    rounding); every other group keeps its dtype. A magnitude past float32's largest (3.4e38:
    only a diverged draw's, which the predictive flags) is stored as ±inf, the float32 value
    nearest to it, without numpy's overflow warning. A reader never sees a half-written file,
    and an existing file is replaced only once the new one is complete.

    Raises:
        ValueError: a group of ``float32_groups`` is not in ``idata``.
    """
    import xarray as xr

    groups = list(idata.groups())
    unknown = [g for g in float32_groups if g not in groups]
    if unknown:
        raise ValueError(f"float32_groups {unknown} are not groups of the data ({groups})")
    with atomic_path(path) as tmp:
        mode = "w"
        if idata.attrs:
            xr.Dataset(attrs=idata.attrs).to_netcdf(tmp, mode=mode, engine="h5netcdf")
            mode = "a"
        for g in groups:
            data = idata[g]
            enc = netcdf_encoding(data, float32=g in float32_groups)
            with np.errstate(over="ignore"):  # past float32's range: ±inf (see above)
                data.to_netcdf(tmp, mode=mode, group=g, engine="h5netcdf", encoding=enc)
            mode = "a"
        if mode == "w":  # no attributes, no group: an empty file, as ArviZ writes it
            xr.Dataset().to_netcdf(tmp, engine="h5netcdf")


def load_netcdf(path: str | os.PathLike):
    """Read an :class:`arviz.InferenceData` written by :func:`save_netcdf` (fully into memory)."""
    import arviz as az

    idata = az.from_netcdf(os.fspath(path), engine="h5netcdf")
    for group in idata.groups():
        idata[group].load()
    return idata


# --------------------------------------------------------------------------- the grouped move


class GroupedStretchMove(emcee.moves.StretchMove):
    """emcee's stretch move on ``num_groups`` groups of walkers that never mix.

    The walkers ``g·W .. (g+1)·W - 1`` of an ``EnsembleSampler`` over ``num_groups · W`` walkers
    form group ``g``. As in :class:`emcee.moves.RedBlueMove`, each group is split at random into
    two halves of ``W/2``; the first halves of all groups move, then the second halves. A moving
    walker ``s`` of group ``g`` proposes (Goodman & Weare 2010)

    ``q = c + z (s - c)``, ``c`` drawn uniformly from the *other half of group g*,
    ``p(z) ∝ 1/√z`` on ``[1/a, a]``, accepted with probability
    ``min(1, z^(dim-1) p(q) / p(s))``,

    so every group is its own emcee ensemble, an independent Markov chain of its walkers (R-hat
    across groups stays meaningful), while one call of the vectorised log density evaluates the
    proposals of every group at once (``num_groups · W/2`` rows). With ``num_groups = 1`` this
    is emcee's stretch move (the same distribution; the random numbers are drawn in another
    order).

    Args:
        num_groups: number of groups ``K``; the sampler's walkers must be ``K · W`` with ``W``
            even and ``≥ 2 dim``.
        a: the stretch scale (emcee's default 2).
    """

    def __init__(self, num_groups: int, a: float = 2.0):
        super().__init__(a=a)
        if int(num_groups) < 1:
            raise ValueError(f"num_groups must be >= 1; got {num_groups}")
        self.num_groups = int(num_groups)

    def propose(self, model, state):
        """One sweep over both halves of every group; ``(new state, accepted)`` (emcee's API)."""
        nwalkers, ndim = state.coords.shape
        K = self.num_groups
        W = nwalkers // K
        if W * K != nwalkers or W % 2 or W < 2 * ndim:
            raise ValueError(
                f"{nwalkers} walkers are not {K} groups of an even number >= 2 dim = {2 * ndim}"
            )
        half = W // 2
        order = np.argsort(model.random.rand(K, W), axis=1)  # a random split of each group
        index = order + W * np.arange(K)[:, None]  # (K, W) walker indices, group by group
        accepted = np.zeros(nwalkers, dtype=bool)
        for moving, fixed in (
            (index[:, :half], index[:, half:]),
            (index[:, half:], index[:, :half]),
        ):
            s, c = state.coords[moving], state.coords[fixed]  # (K, W/2, dim) each
            z = ((self.a - 1.0) * model.random.rand(K, half) + 1.0) ** 2 / self.a
            pick = model.random.randint(half, size=(K, half))  # complement from the own group
            cj = np.take_along_axis(c, pick[..., None], axis=1)
            q = cj - (cj - s) * z[..., None]
            rows = np.argsort(moving.ravel())  # emcee's update wants ascending walker order
            walkers = moving.ravel()[rows]
            q = q.reshape(-1, ndim)[rows]
            factors = (ndim - 1.0) * np.log(z.ravel()[rows])
            new_log_probs, new_blobs = model.compute_log_prob_fn(q)
            lnpdiff = factors + new_log_probs - state.log_prob[walkers]
            accepted[walkers] = lnpdiff > np.log(model.random.rand(walkers.size))
            subset = np.zeros(nwalkers, dtype=bool)
            subset[walkers] = True
            new_state = emcee.State(q, log_prob=new_log_probs, blobs=new_blobs)
            state = self.update(state, new_state, accepted, subset)
        return state, accepted


# --------------------------------------------------------------------------- sampler


def _num_walkers(dim: int, walkers_factor: int, num_walkers: int | None) -> int:
    """``num_walkers`` or the smallest even number ``≥ walkers_factor · dim`` (and ``≥ 2 dim``)."""
    if num_walkers is None:
        num_walkers = max(walkers_factor, 2) * dim
        num_walkers += num_walkers % 2
    if num_walkers < 2 * dim or num_walkers % 2:
        raise ValueError(f"need an even number of walkers >= 2 dim = {2 * dim}; got {num_walkers}")
    return num_walkers


def ensembles_start(
    evaluate, x_map, num_ensembles: int, num_walkers: int, scale: float, seed
) -> tuple[np.ndarray, tuple]:
    """Fresh start of ``num_ensembles`` ensembles: ``(K · W, dim)`` walkers, emcee's random state.

    Ensemble ``k``'s walkers ``x_map + scale ε``, ``ε ~ N(0, I)``, come from the generator of
    ``SeedSequence([*seed, k])`` (``seed``: an int or ints; the entropy the named streams of
    :mod:`bayes_gpdm.experiment.streams` expect); rows where ``evaluate``, a batch of rows -> log
    densities, is not finite are redrawn from the same generator, all ensembles evaluated in one
    call. emcee's ``RandomState`` is an MT19937 on the first child of ``SeedSequence([*seed,
    0])``. Walker ``k · W + w`` is walker ``w`` of ensemble ``k``.

    Raises:
        BayesGPDMError: still a non-finite density after ``_MAX_INIT_TRIES`` redraws.
    """
    return problems_start(
        evaluate, np.asarray(x_map)[None], num_ensembles, num_walkers, scale, [seed]
    )


def problems_start(
    evaluate, x_maps, num_ensembles: int, num_walkers: int, scale: float, seeds
) -> tuple[np.ndarray, tuple]:
    """:func:`ensembles_start` of ``G = len(seeds)`` problems in one array: ``(G · K · W, dim)``.

    Problem ``g``'s ensembles start about ``x_maps[g]`` from the generators of
    ``SeedSequence([*seeds[g], k])`` (as :func:`ensembles_start` with ``seeds[g]``), every row
    evaluated in one call; emcee's random state comes from ``seeds[0]``. Walker ``(g · K + k) ·
    W + w`` is walker ``w`` of ensemble ``k`` of problem ``g``.
    """
    x_maps = np.asarray(x_maps, dtype=np.float64)
    G, dim = x_maps.shape
    K = num_ensembles
    seqs = [
        [
            np.random.SeedSequence([*np.atleast_1d(np.asarray(sd, dtype=np.int64)).tolist(), k])
            for k in range(K)
        ]
        for sd in seeds
    ]
    rngs = [np.random.default_rng(q) for row in seqs for q in row]  # (G · K,) in walker order
    centre = np.repeat(x_maps, K, axis=0)  # (G · K, dim)
    state = np.random.RandomState(np.random.MT19937(seqs[0][0].spawn(1)[0])).get_state()
    x = np.stack(
        [
            c + scale * rng.standard_normal((num_walkers, dim))
            for c, rng in zip(centre, rngs, strict=True)
        ]
    )
    for _ in range(_MAX_INIT_TRIES):
        bad = ~np.isfinite(evaluate(x.reshape(-1, dim))).reshape(G * K, num_walkers)
        if not bad.any():
            return x.reshape(-1, dim), state
        for k, rng in enumerate(rngs):
            if bad[k].any():
                x[k, bad[k]] = centre[k] + scale * rng.standard_normal((int(bad[k].sum()), dim))
    raise BayesGPDMError(
        "could not start the walkers: the log density is not finite about theta_map "
        f"(ball sd {scale}); check theta_map and the data"
    )


def autocorr_time(chain: np.ndarray, c: float = 5.0) -> np.ndarray:
    """Integrated autocorrelation time per parameter of a ``(steps, walkers, dim)`` chain.

    emcee's estimator (:func:`emcee.autocorr.integrated_time`, ``tol=0``), vectorised: the
    normalised autocorrelation ``ρ_w(t)`` of every walker by FFT, averaged over walkers,
    ``τ(M) = 2 Σ_{t≤M} ρ̄(t) - 1`` at the smallest window ``M ≥ c τ(M)``; ``inf`` where it is
    undefined (e.g. a walker that never moved).
    """
    steps, walkers, dim = chain.shape
    if steps < 2:
        return np.full(dim, np.inf)
    n = 2 ** int(np.ceil(np.log2(steps)))
    x = (chain - chain.mean(axis=0)).reshape(steps, walkers * dim)
    acf = np.empty((steps, walkers * dim))
    block = max(1, (1 << 22) // (2 * n))  # columns per FFT: about 64 MiB of complex numbers
    with np.errstate(invalid="ignore", divide="ignore"):
        for j in range(0, walkers * dim, block):
            f = np.fft.rfft(x[:, j : j + block], n=2 * n, axis=0)
            a = np.fft.irfft(f * np.conj(f), n=2 * n, axis=0)[:steps]
            acf[:, j : j + block] = a / a[0]
        rho = acf.reshape(steps, walkers, dim).mean(axis=1)  # (steps, dim)
        taus = 2.0 * np.cumsum(rho, axis=0) - 1.0
        small = np.arange(steps)[:, None] < c * taus
        window = np.where(small.all(axis=0), steps - 1, np.argmin(small, axis=0))
        tau = taus[window, np.arange(dim)]
    return np.where(np.isfinite(tau), tau, np.inf)


def burn_thin(tau: np.ndarray, num_steps: int) -> tuple[int, int]:
    """``burn = ⌊2 max τ⌋`` (at most half the run), ``thin = max(1, ⌊min τ / 2⌋)``."""
    tau_max, tau_min = float(np.max(tau)), float(np.min(tau))
    burn = int(2 * tau_max) if np.isfinite(tau_max) else num_steps // 2
    burn = min(burn, num_steps // 2)
    thin = max(1, int(0.5 * tau_min)) if np.isfinite(tau_min) else 1
    thin = min(thin, max(1, (num_steps - burn) // 2))
    return burn, thin


def kept_draws(chain: np.ndarray, num_ensembles: int, burn: int, thin: int) -> np.ndarray:
    """The draws of a ``(steps, K · W, dim)`` chain after burn-in and thinning, per ensemble.

    Returns ``(K, kept · W, dim)``, ``draw = step_index · W + walker`` (the layout of
    :class:`EnsembleResult`); the kept steps are emcee's ``get_chain(discard=burn, thin=thin)``.
    """
    kept = chain[burn + thin - 1 :: thin]
    steps, walkers, dim = kept.shape
    grouped = kept.reshape(steps, num_ensembles, walkers // num_ensembles, dim)
    return grouped.transpose(1, 0, 2, 3).reshape(num_ensembles, -1, dim)


class StoppingRule(NamedTuple):
    """The numbers of the run-length rule (see :func:`sample_hyperparameters`).

    Attributes:
        rhat_max: largest rank-normalised split R-hat over the ensembles, every parameter.
        ess_target: smallest honest bulk ESS (walker-major) and τ-based ESS, every parameter.
        tau_factor: the run must be at least ``tau_factor · max τ`` steps long.
        tau_rtol: largest relative change of every τ since the check ``check_every`` steps
            earlier.
    """

    rhat_max: float = RHAT_MAX
    ess_target: float = ESS_MIN
    tau_factor: float = TAU_FACTOR
    tau_rtol: float = TAU_RTOL


#: The default stopping rule: R-hat ≤ 1.01, ESS ≥ 400, τ within 5 % between checks, n ≥ 10 τ.
DEFAULT_RULE = StoppingRule()


class StopCheck(NamedTuple):
    """One check of the stopping rule on a stored chain (:func:`check_stopping`).

    Attributes:
        stop: every condition holds.
        tau: ``(dim,)`` τ of the whole chain, all walkers pooled.
        tau_previous: ``(dim,)`` τ of the chain without its last ``check_every`` steps.
        burn, thin: the burn-in and thinning of these τ (:func:`burn_thin`).
        r_hat: ``(dim,)`` split R-hat over the ensembles (``None``: not computed, the τ
            conditions failed first).
        ess_bulk: ``(dim,)`` honest bulk ESS (``None`` likewise).
        ess_tau: ``(dim,)`` ``K · W · (steps - burn) / τ``.
        long_enough, tau_stable: the τ conditions.
    """

    stop: bool
    tau: np.ndarray
    tau_previous: np.ndarray
    burn: int
    thin: int
    r_hat: np.ndarray | None
    ess_bulk: np.ndarray | None
    ess_tau: np.ndarray
    long_enough: bool
    tau_stable: bool


def check_stopping(
    chain: np.ndarray,
    num_ensembles: int,
    check_every: int,
    rule: StoppingRule = DEFAULT_RULE,
    tau_previous: np.ndarray | None = None,
) -> StopCheck:
    """Whether a ``(steps, K · W, dim)`` chain of ``K`` ensembles meets the stopping rule.

    With ``n`` steps, τ of the whole chain and τ' of its first ``n - check_every`` steps (both
    :func:`autocorr_time`, all walkers pooled), ``burn, thin = burn_thin(τ, n)``, and the kept
    draws (:func:`kept_draws`), stop when

    1. ``n ≥ tau_factor · max_j τ_j`` and ``|τ_j - τ'_j| ≤ tau_rtol · τ_j`` for every ``j``;
    2. ``K · W · (n - burn) / τ_j ≥ ess_target`` for every ``j``;
    3. split R-hat of the kept draws over the ``K`` ensembles ``≤ rhat_max`` and their honest
       bulk ESS ``≥ ess_target`` for every ``j`` (:func:`~bayes_gpdm.inference.diagnostics.
       rhat_ess`, the estimators :func:`~bayes_gpdm.inference.diagnostics.summarize` reports).

    Condition 3 (arviz, the costly part) is evaluated only when 1 and 2 hold. A pure function of
    the chain, so an interrupted and resumed run checks, and stops, exactly where the
    uninterrupted run does. ``tau_previous``: τ' when the caller has it already (the ``tau`` of
    the check ``check_every`` steps earlier, the same numbers), else computed here.
    """
    n, walkers, _ = chain.shape
    tau = autocorr_time(chain)
    if tau_previous is None:
        tau_previous = autocorr_time(chain[: n - check_every])
    tau_prev = tau_previous
    burn, thin = burn_thin(tau, n)
    ess_tau = walkers * (n - burn) / tau
    long_enough = bool(n > check_every and np.all(n >= rule.tau_factor * tau))
    with np.errstate(invalid="ignore"):
        stable = bool(np.all(np.abs(tau - tau_prev) <= rule.tau_rtol * tau))
    r_hat = ess_bulk = None
    stop = long_enough and stable and bool(np.all(ess_tau >= rule.ess_target))
    if stop:
        draws = kept_draws(chain, num_ensembles, burn, thin)
        r_hat, ess_bulk = rhat_ess(draws, walkers // num_ensembles)
        stop = bool(np.all(r_hat <= rule.rhat_max) and np.all(ess_bulk >= rule.ess_target))
    return StopCheck(stop, tau, tau_prev, burn, thin, r_hat, ess_bulk, ess_tau, long_enough, stable)


def projected_steps(
    check: StopCheck, num_steps: int, num_walkers: int, check_every: int, rule: StoppingRule
) -> int:
    """The run length the stopping rule needs, projected from one check at ``num_steps``.

    At the check's τ: ``n ≥ tau_factor · max τ`` and the τ-based ESS ``W (n − 2 max τ) / τ ≥
    ess_target``; where the honest bulk ESS was computed and falls short, it is taken to grow
    in proportion to the kept steps, and R-hat − 1 to fall in inverse proportion. Rounded up to
    the next check, at least one check past ``num_steps`` unless the rule stopped there. A
    lower bound more than a forecast (τ itself grows while its estimate settles, and the τ
    stability condition has no projection): what a progress bar shows as its total, while the
    rule (:func:`check_stopping`) decides when to stop.
    """
    if check.stop:
        return num_steps
    tau_max = float(np.max(check.tau))
    if not np.isfinite(tau_max):
        return num_steps + check_every
    need = max(rule.tau_factor * tau_max, 2 * tau_max + rule.ess_target * tau_max / num_walkers)
    if check.ess_bulk is not None:  # conditions 1 and 2 held: R-hat and the honest ESS
        kept = num_steps - check.burn
        shortfall = rule.ess_target / max(float(np.min(check.ess_bulk)), 1.0)
        # R-hat − 1 falls about as 1 / kept steps
        excess = (float(np.max(check.r_hat)) - 1.0) / (rule.rhat_max - 1.0)
        need = max(need, check.burn + kept * max(shortfall, excess))
    need = max(need, num_steps + check_every)
    return int(np.ceil(need / check_every) * check_every)


def progress_text(check: StopCheck, rule: StoppingRule) -> str:
    """The stopping rule's state at a check, for a progress bar: τ, ESS and R-hat so far."""
    ess = check.ess_tau if check.ess_bulk is None else check.ess_bulk
    r_hat = "–" if check.r_hat is None else f"{float(np.max(check.r_hat)):.3f}"
    waiting = [
        what
        for what, ok in (
            (f"n ≥ {rule.tau_factor:g}τ", check.long_enough),
            ("τ to settle", check.tau_stable),
            ("ESS", float(np.min(ess)) >= rule.ess_target),
            ("R-hat", check.r_hat is not None and float(np.max(check.r_hat)) <= rule.rhat_max),
        )
        if not ok
    ]
    state = "stopped" if check.stop else "waiting for " + ", ".join(waiting)
    return (
        f"τ {float(np.max(check.tau)):.1f}, ESS {float(np.min(ess)):.0f}/{rule.ess_target:.0f}, "
        f"R-hat {r_hat}/{rule.rhat_max}; {state}"
    )


def sample_hyperparameters(
    logdensity_fn: Callable[..., jax.Array],
    *,
    theta_map: Any,
    seed: int | Sequence[int],
    args: tuple = (),
    num_ensembles: int = 4,
    walkers_factor: int = WALKERS_FACTOR,
    num_walkers: int | None = None,
    max_steps: int = 20_000,
    check_every: int = CHECK_EVERY,
    tau_factor: float = TAU_FACTOR,
    tau_rtol: float = TAU_RTOL,
    ess_target: float = ESS_MIN,
    rhat_max: float = RHAT_MAX,
    init_scale: float = INIT_SCALE,
    backend_path: str | os.PathLike | None = None,
    backend_prefix: str = "",
    progress: bool = False,
    warn: bool = True,
) -> EnsembleResult:
    """Sample ``p(θ) ∝ exp(logdensity_fn(θ, *args))`` with independent emcee ensembles.

    See the module docstring for the layout, burn-in, thinning and resuming. The ``K =
    num_ensembles`` ensembles of ``W`` walkers are one :class:`emcee.EnsembleSampler` over
    ``K · W`` walkers with :class:`GroupedStretchMove` (the groups never mix), so each call of
    the jitted ``vmap`` evaluates ``K · W / 2`` walkers.

    Stopping rule. Every ``check_every`` steps the stored chain of ``n`` steps is checked
    (:func:`check_stopping`) and sampling stops at the first check where, for every parameter
    ``j``,

    * split R-hat over the ``K`` ensembles ``≤ rhat_max`` (1.01),
    * honest bulk ESS (each ensemble's walkers concatenated) ``≥ ess_target`` (400), and the
      τ-based ESS ``K · W · (n - burn) / τ_j ≥ ess_target`` too,
    * τ is stable: ``|τ_j(n) - τ_j(n - check_every)| ≤ tau_rtol · τ_j(n)`` (5 %), and the run
      is long enough to trust it: ``n ≥ tau_factor · max_j τ_j`` (10),

    R-hat and ESS on the draws the result keeps (after ``burn = 2 max τ``, thinned by
    ``min τ / 2``), τ pooled over all walkers; or when ``n = max_steps`` (``converged`` is then
    false).

    Args:
        logdensity_fn: pure JAX ``(theta, *args) -> scalar``, the unnormalised log density of a
            pytree ``theta`` (e.g. :func:`gpdm_log_posterior`). Compilations are cached on this
            function object: pass the same object to reuse them.
        theta_map: a point of high density (e.g. the MAP, or ``fit_dynamics(...).theta``); gives
            the pytree structure and the centre of the starting balls.
        seed: seed of the run: ``numpy.random.SeedSequence(seed)``'s children give each
            ensemble's starting ball and emcee's random state (:func:`ensembles_start`). Only a
            fresh run uses it: a resumed one continues with the random state stored in the
            backend.
        args: data arguments of ``logdensity_fn``, traced (new values of the same shapes reuse the
            compiled function).
        num_ensembles: independent ensembles ``K`` (chains of R-hat); at least 1.
        walkers_factor: walkers per ensemble as a multiple of the dimension (made even; the
            default from measurements, see :data:`WALKERS_FACTOR`).
        num_walkers: walkers per ensemble, overriding ``walkers_factor`` (even, ``≥ 2 dim``).
        max_steps: most steps, burn-in and earlier runs on the backend included.
        check_every: steps between checks of the stopping rule.
        tau_factor: the run must be at least ``tau_factor · max τ`` steps long.
        tau_rtol: largest relative change of τ between checks.
        ess_target: smallest bulk ESS (honest and τ-based) of every parameter.
        rhat_max: largest split R-hat of every parameter.
        init_scale: sd of the starting ball about ``theta_map`` (log units).
        backend_path: HDF5 file to store (and resume) the chain; ``None`` keeps it in memory.
        backend_prefix: prefix of the group name ``{backend_prefix}ensembles`` in that file.
        progress: show a tqdm progress bar over the steps.
        warn: issue a :class:`~bayes_gpdm.inference.diagnostics.ConvergenceWarning` for every
            failed diagnostic (R-hat, ESS, run length, acceptance).

    Returns:
        An :class:`EnsembleResult`.

    Raises:
        BayesGPDMError: no start point with a finite log density near ``theta_map``.
        ValueError: a bad number of walkers or ensembles, or a backend of another shape.
        Float64Required: JAX is not in float64.
    """
    require_float64()
    if num_ensembles < 1 or max_steps < 1 or check_every < 1:
        raise ValueError(
            "num_ensembles, max_steps and check_every must be >= 1; got "
            f"{num_ensembles}, {max_steps}, {check_every}"
        )
    rule = StoppingRule(rhat_max, ess_target, tau_factor, tau_rtol)
    import arviz  # noqa: F401  (the rule's R-hat and ESS: a first import, seconds, is not sampling)

    theta_map, x_map, unravel, evaluate = _flat_target(logdensity_fn, theta_map, args)
    n_walk = _num_walkers(x_map.size, walkers_factor, num_walkers)
    compile_time = _warm_up(evaluate, x_map, num_ensembles * n_walk)
    t0 = time.perf_counter()
    sampler, start = _open_sampler(
        evaluate, x_map, num_ensembles, n_walk, seed, init_scale, backend_path, backend_prefix
    )
    desc = backend_prefix.rstrip("/") or None
    check = _run(sampler, start, num_ensembles, max_steps, check_every, rule, progress, desc)
    result = _result(
        sampler, check, num_ensembles, theta_map, unravel, time.perf_counter() - t0, compile_time
    )
    if warn:
        for message in summarize(result, tau_factor=tau_factor).warnings:
            warnings.warn(message, ConvergenceWarning, stacklevel=2)
    return result


def _flat_target(logdensity_fn, theta_map, args):
    """``theta_map`` in float64, its flat vector, ``unravel`` and ``evaluate(x)`` of walkers.

    ``evaluate`` is the batched log density (:func:`batched_log_density`, compiled once per
    function and shapes) behind the numpy boundary :func:`evaluate_walkers`, looked up at call time.
    """
    theta_map = jax.tree_util.tree_map(lambda v: jnp.asarray(v, dtype=jnp.float64), theta_map)
    x_map, unravel = ravel_pytree(theta_map)
    leaves, treedef = jax.tree_util.tree_flatten(theta_map)
    batched = batched_log_density(logdensity_fn, treedef, tuple(np.shape(v) for v in leaves))
    args = jax.tree_util.tree_map(jnp.asarray, tuple(args))  # convert once, not at every call

    def evaluate(x):
        return evaluate_walkers(batched, x, args)

    return theta_map, np.asarray(x_map), unravel, evaluate


@functools.cache
def batched_problem_log_density(logdensity_fn: Callable, treedef, shapes: tuple) -> Callable:
    """``jit(vmap((x, g) -> logdensity_fn(unravel(x), g, *args)))``, non-finite as ``-inf``:
    :func:`batched_log_density` with a per-row problem index ``g`` (int32).
    """
    template = jax.tree_util.tree_unflatten(
        treedef, [jnp.zeros(s, dtype=jnp.float64) for s in shapes]
    )
    _, unravel = ravel_pytree(template)

    def flat(x, g, args):
        value = logdensity_fn(unravel(x), g, *args)
        return jnp.where(jnp.isfinite(value), value, -jnp.inf)  # never NaN

    return jax.jit(jax.vmap(flat, in_axes=(0, 0, None)))


def sample_problems(
    logdensity_fn: Callable[..., jax.Array],
    *,
    theta_maps: Sequence[Any],
    seeds: Sequence[int | Sequence[int]],
    args: tuple = (),
    num_ensembles: int = 4,
    walkers_factor: int = WALKERS_FACTOR,
    num_walkers: int | None = None,
    max_steps: int = 20_000,
    check_every: int = CHECK_EVERY,
    tau_factor: float = TAU_FACTOR,
    tau_rtol: float = TAU_RTOL,
    ess_target: float = ESS_MIN,
    rhat_max: float = RHAT_MAX,
    init_scale: float = INIT_SCALE,
    backend_path: str | os.PathLike | None = None,
    backend_prefix: str = "",
    progress: bool = False,
) -> list[EnsembleResult]:
    """:func:`sample_hyperparameters` of ``G`` related posteriors in one emcee run.

    Problem ``g`` is ``p_g(θ) ∝ exp(logdensity_fn(θ, g, *args))`` (``g`` a traced int32, so
    every problem shares one compiled function), started about ``theta_maps[g]`` with seed
    ``seeds[g]`` (:func:`problems_start`). Its ``K`` ensembles of ``W`` walkers are groups
    ``g · K .. g · K + K - 1`` of one :class:`GroupedStretchMove` over ``G · K`` groups: no
    walker ever sees another problem's walkers, so each problem is the Markov chain of its own
    ``K`` ensembles, while every call of the vectorised log density evaluates all problems
    (``G · K · W / 2`` rows; the move hands the rows over in walker order, so row ``r`` of a
    call of ``R`` rows belongs to problem ``r // (R / G)``). Every ``check_every`` steps each
    problem's chain is checked by the stopping rule of :func:`sample_hyperparameters`
    (:func:`check_stopping`); the run stops at the first check where every problem meets it, or
    at ``max_steps``, and each result keeps its own burn-in and thinning. Resumes from
    ``backend_path`` as :func:`sample_hyperparameters` does (group
    ``{backend_prefix}ensembles``).

    Returns:
        One :class:`EnsembleResult` per problem, in order (``wall_time`` and ``compile_time``
        are those of the whole run).
    """
    require_float64()
    G = len(theta_maps)
    if G < 1 or len(seeds) != G:
        raise ValueError(f"need one seed per problem (>= 1); got {G} problems, {len(seeds)} seeds")
    if num_ensembles < 1 or max_steps < 1 or check_every < 1:
        raise ValueError(
            "num_ensembles, max_steps and check_every must be >= 1; got "
            f"{num_ensembles}, {max_steps}, {check_every}"
        )
    rule = StoppingRule(rhat_max, ess_target, tau_factor, tau_rtol)
    import arviz  # noqa: F401  (as in sample_hyperparameters)

    theta_maps = [
        jax.tree_util.tree_map(lambda v: jnp.asarray(v, dtype=jnp.float64), t) for t in theta_maps
    ]
    x_maps = np.stack([np.asarray(ravel_pytree(t)[0]) for t in theta_maps])
    _, unravel = ravel_pytree(theta_maps[0])
    leaves, treedef = jax.tree_util.tree_flatten(theta_maps[0])
    batched = batched_problem_log_density(
        logdensity_fn, treedef, tuple(np.shape(v) for v in leaves)
    )
    args = jax.tree_util.tree_map(jnp.asarray, tuple(args))

    def evaluate(x):
        x = np.asarray(x, dtype=np.float64)
        g = np.repeat(np.arange(G, dtype=np.int32), x.shape[0] // G)
        value = np.asarray(batched(x, g, args), dtype=np.float64)
        return np.where(np.isfinite(value), value, -np.inf)

    K = num_ensembles
    W = _num_walkers(x_maps.shape[1], walkers_factor, num_walkers)
    compile_time = _warm_up(evaluate, x_maps[0], G * K * W)
    t0 = time.perf_counter()
    backend = None
    if backend_path is not None:
        backend = ChunkedHDFBackend(os.fspath(backend_path), name=f"{backend_prefix}ensembles")
    sampler = emcee.EnsembleSampler(
        G * K * W,
        x_maps.shape[1],
        evaluate,
        vectorize=True,
        backend=backend,
        moves=GroupedStretchMove(G * K),
    )
    start = None
    if sampler.iteration == 0:
        start, sampler.random_state = problems_start(evaluate, x_maps, K, W, init_scale, seeds)
    desc = backend_prefix.rstrip("/") or None
    checks = _run_problems(sampler, start, G, K, max_steps, check_every, rule, progress, desc)
    wall = time.perf_counter() - t0
    chain, log_prob = sampler.get_chain(), sampler.get_log_prob()
    acceptance = sampler.acceptance_fraction
    rows = K * W
    return [
        _result_of(
            chain[:, g * rows : (g + 1) * rows],
            log_prob[:, g * rows : (g + 1) * rows],
            acceptance[g * rows : (g + 1) * rows],
            checks[g],
            K,
            theta_maps[g],
            unravel,
            wall,
            compile_time,
        )
        for g in range(G)
    ]


def _run_problems(
    sampler, start, G, K, max_steps, check_every, rule, progress, desc=None
) -> list[StopCheck]:
    """:func:`_run` of ``G`` problems: checks each problem's walkers, stops when all stop."""
    from tqdm.auto import tqdm

    taus: dict = {}  # (problem, step) -> τ, the next check's τ'
    with tqdm(total=None, initial=sampler.iteration, disable=not progress, desc=desc) as bar:
        while True:
            n = sampler.iteration
            if n > 0 and (n % check_every == 0 or n >= max_steps):
                chain = sampler.get_chain()
                rows = chain.shape[1] // G
                checks = []
                for g in range(G):
                    check = check_stopping(
                        chain[:, g * rows : (g + 1) * rows],
                        K,
                        check_every,
                        rule,
                        taus.get((g, n - check_every)),
                    )
                    taus[(g, n)] = check.tau
                    checks.append(check)
                slowest = max(
                    range(G),
                    key=lambda g: projected_steps(checks[g], n, rows, check_every, rule),
                )
                show_check(bar, checks[slowest], n, rows, check_every, rule, max_steps)
                if all(c.stop for c in checks) or n >= max_steps:
                    return checks
            steps = min(max_steps, (n // check_every + 1) * check_every) - n
            try:
                sampler.run_mcmc(start, steps)
            finally:
                if isinstance(sampler.backend, ChunkedHDFBackend):
                    sampler.backend.flush()
            start = None
            bar.update(steps)


def _warm_up(evaluate, x_map: np.ndarray, num_walkers: int) -> float:
    """Compile (or find compiled) both batch shapes emcee uses, all walkers and half of them.

    Returns the seconds spent (the result's ``compile_time``).
    """
    t0 = time.perf_counter()
    for rows in (num_walkers, num_walkers // 2):
        evaluate(np.tile(x_map, (rows, 1)))
    return time.perf_counter() - t0


class ResumeWarning(UserWarning):
    """A stored chain file could not be read back, so its run starts again from its seed."""


def hdf5_problem(path: str | os.PathLike) -> str | None:
    """Why the HDF5 file at ``path`` cannot be read back, or ``None`` (no file, or every group
    and dataset opens with its attributes).

    A process killed while HDF5 writes (a worker's SIGKILL in the middle of
    :meth:`ChunkedHDFBackend.flush`) can leave a file that opens but has a group whose object
    header is half-written ("bad object header version number" on opening that group), or a
    truncated file; HDF5 does not journal its metadata.
    """
    import h5py

    if not os.path.exists(path):
        return None

    def touch(_name, obj):
        dict(obj.attrs)
        if isinstance(obj, h5py.Dataset):
            _ = obj.shape, obj.dtype

    try:
        with h5py.File(path, "r") as f:
            f.visititems(touch)
    except Exception as e:  # h5py raises OSError, KeyError, RuntimeError or ValueError
        return f"{type(e).__name__}: {e}"
    return None


def set_aside_unreadable(path: str | os.PathLike) -> None:
    """Move an unreadable chain file (:func:`hdf5_problem`) to ``<path>.unreadable`` with a
    :class:`ResumeWarning`, so that every run stored in it starts again: a seeded run started
    again is the same Markov chain, so only the time of the file's runs is lost.
    """
    problem = hdf5_problem(path)
    if problem is None:
        return
    aside = f"{os.fspath(path)}.unreadable"
    os.replace(path, aside)
    warnings.warn(
        f"{os.fspath(path)}: the stored chains cannot be read back ({problem}), probably because "
        f"a process was killed while writing them; moved to {aside}, and every run stored in "
        "it starts again from its seed (the same chains, computed again)",
        ResumeWarning,
        stacklevel=3,
    )


class ChunkedHDFBackend(emcee.backends.HDFBackend):
    """emcee's :class:`~emcee.backends.HDFBackend` that writes a chunk of steps at once.

    emcee's backend opens the HDF5 file, checks the shapes and writes one step at every step
    (a file open and several small writes per step: most of a fast sampler's time). Here
    :meth:`save_step` keeps the step in memory and :meth:`flush` appends every kept step in one
    open: the same datasets and attributes (``chain``, ``log_prob``, ``accepted``, the random
    state, ``iteration``), so the file reads back as emcee's and resumes as it does.
    :func:`_run` flushes after every chunk of steps, also when the chunk is interrupted by an
    exception; a killed process loses at most the steps since the last flush, and since the
    stored random state is the one of the last stored step, the resumed run is still the same
    Markov chain. A kill *during* a flush can leave the file unreadable (HDF5 does not journal
    its metadata): opening such a file for writing sets it aside and starts the run again
    (:func:`set_aside_unreadable`).
    """

    def __init__(self, filename, *args, **kwargs):
        if not kwargs.get("read_only", False):
            set_aside_unreadable(filename)  # a file a killed process left half-written
        super().__init__(filename, *args, **kwargs)
        self._pending: list = []

    def save_step(self, state, accepted):
        """Keep the step for the next :meth:`flush` (emcee's API)."""
        self._pending.append(
            (
                np.array(state.coords, dtype=np.float64),
                np.array(state.log_prob, dtype=np.float64),
                np.array(accepted, dtype=bool),
                tuple(state.random_state),
            )
        )

    def flush(self) -> None:
        """Append the kept steps to the file in one open (nothing kept: nothing written)."""
        if not self._pending:
            return
        coords = np.stack([p[0] for p in self._pending])
        log_prob = np.stack([p[1] for p in self._pending])
        accepted = np.sum([p[2] for p in self._pending], axis=0)
        random_state = self._pending[-1][3]
        with self.open("a") as f:
            g = f[self.name]
            it = int(g.attrs["iteration"])
            n = it + coords.shape[0]
            if g["chain"].shape[0] < n:  # emcee grows before a run; a safe guard otherwise
                g["chain"].resize(n, axis=0)
                g["log_prob"].resize(n, axis=0)
            if coords.shape[1:] != g["chain"].shape[1:]:
                raise ValueError(f"invalid coordinate dimensions; expected {g['chain'].shape[1:]}")
            g["chain"][it:n] = coords
            g["log_prob"][it:n] = log_prob
            g["accepted"][:] += accepted
            for i, v in enumerate(random_state):
                g.attrs[f"random_state_{i}"] = v
            g.attrs["iteration"] = n
        self._pending = []


def _open_sampler(evaluate, x_map, num_ensembles, walkers, seed, init_scale, backend_path, prefix):
    """The one sampler of all ensembles and its start.

    Fresh (nothing stored): seeded balls about ``x_map`` and a seeded emcee random state, both
    from :func:`ensembles_start`. Resumed: ``None``, so emcee continues from the backend group's
    stored last state and random state.
    """
    backend = None
    if backend_path is not None:
        backend = ChunkedHDFBackend(os.fspath(backend_path), name=f"{prefix}ensembles")
    sampler = emcee.EnsembleSampler(
        num_ensembles * walkers,
        x_map.size,
        evaluate,
        vectorize=True,
        backend=backend,
        moves=GroupedStretchMove(num_ensembles),
    )
    if sampler.iteration > 0:
        return sampler, None
    start, sampler.random_state = ensembles_start(
        evaluate, x_map, num_ensembles, walkers, init_scale, seed
    )
    return sampler, start


def show_check(bar, check, n, num_walkers, check_every, rule, max_steps) -> None:
    """Set a tqdm bar to the rule's projected run length and its τ, ESS and R-hat."""
    bar.total = min(max_steps, projected_steps(check, n, num_walkers, check_every, rule))
    bar.set_postfix_str(progress_text(check, rule), refresh=False)
    bar.refresh()


def _run(
    sampler, start, num_ensembles, max_steps, check_every, rule, progress, desc=None
) -> StopCheck:
    """Advance in chunks up to the next multiple of ``check_every`` until the rule stops the run.

    Checks (:func:`check_stopping`) happen at multiples of ``check_every`` and at ``max_steps``,
    on the stored chain only, so a resumed run first completes the interrupted chunk. Returns
    the last :class:`StopCheck` (its ``stop`` false when ``max_steps`` ended the run).
    """
    from tqdm.auto import tqdm

    taus = {}  # τ at each check, reused as τ' by the next one (the same numbers, computed once)
    with tqdm(total=None, initial=sampler.iteration, disable=not progress, desc=desc) as bar:
        while True:
            n = sampler.iteration
            if n > 0 and (n % check_every == 0 or n >= max_steps):
                check = check_stopping(
                    sampler.get_chain(), num_ensembles, check_every, rule, taus.get(n - check_every)
                )
                taus[n] = check.tau
                show_check(bar, check, n, sampler.nwalkers, check_every, rule, max_steps)
                if check.stop or n >= max_steps:
                    return check
            steps = min(max_steps, (n // check_every + 1) * check_every) - n
            try:
                sampler.run_mcmc(start, steps)
            finally:  # one write per chunk (ChunkedHDFBackend), interrupted or not
                if isinstance(sampler.backend, ChunkedHDFBackend):
                    sampler.backend.flush()
            start = None  # afterwards emcee continues from its (or the backend's) last state
            bar.update(steps)


def _result(sampler, check: StopCheck, num_ensembles, theta_map, unravel, wall_time, compile_time):
    """The :class:`EnsembleResult`: the chains after the last check's burn-in and thinning."""
    return _result_of(
        sampler.get_chain(),
        sampler.get_log_prob(),
        sampler.acceptance_fraction,
        check,
        num_ensembles,
        theta_map,
        unravel,
        wall_time,
        compile_time,
    )


def _result_of(
    chain, log_prob, acceptance, check, num_ensembles, theta_map, unravel, wall_time, compile_time
):
    """:func:`_result` of a ``(steps, K · W, dim)`` chain, its log densities and acceptance."""
    n, walkers, dim = chain.shape
    log_prob = log_prob[..., None]
    w = walkers // num_ensembles
    return EnsembleResult(
        names=_leaf_names(theta_map),
        chains=kept_draws(chain, num_ensembles, check.burn, check.thin),
        log_prob=kept_draws(log_prob, num_ensembles, check.burn, check.thin)[..., 0],
        tau=check.tau,
        tau_ensembles=np.stack(
            [autocorr_time(chain[:, k * w : (k + 1) * w]) for k in range(num_ensembles)]
        ),
        acceptance=np.asarray(acceptance).reshape(num_ensembles, w),
        num_walkers=w,
        num_steps=int(n),
        burn=check.burn,
        thin=check.thin,
        converged=bool(check.stop),
        wall_time=wall_time,
        compile_time=compile_time,
        unravel=unravel,
    )


# --------------------------------------------------------------------------- GPDM front ends


def as_data(per_state) -> tuple[tuple[jax.Array, jax.Array], ...]:
    """Transition sets as float64 ``(X, Y)`` pairs with 2-D ``X`` and ``Y`` (at least one)."""
    data = []
    for X, Y in per_state:
        X = jnp.atleast_2d(jnp.asarray(X, dtype=jnp.float64))
        Y = jnp.asarray(Y, dtype=jnp.float64)
        data.append((X, Y[:, None] if Y.ndim == 1 else Y))
    if not data:
        raise BayesGPDMError("no transition sets given")
    return tuple(data)


def _as_fixed(fixed: Mapping[str, float] | None) -> dict[str, jax.Array]:
    """The held-fixed log hyperparameters as float64 arrays (``None``: none)."""
    return {k: jnp.asarray(v, dtype=jnp.float64) for k, v in (fixed or {}).items()}


def _pooled(data) -> tuple[np.ndarray, np.ndarray]:
    """The transitions of every set stacked, ``(X, Y)`` (for data-driven defaults)."""
    return (
        np.concatenate([np.asarray(X) for X, _ in data]),
        np.concatenate([np.asarray(Y) for _, Y in data]),
    )


def map_hyperparameters(
    per_state: Sequence[tuple[jax.Array, jax.Array]],
    priors: Mapping[str, LogNormalPrior],
    *,
    fixed: Mapping[str, float] | None = None,
    theta0: Mapping[str, float] | None = None,
    jitter: float = DEFAULT_JITTER,
    method: str = "lbfgs",
    max_iter: int = 2000,
    inducing: int | str | Sequence | None = None,
) -> dict[str, jax.Array]:
    """The MAP of :func:`gpdm_log_posterior` over the free log hyperparameters.

    ``argmax_θ Σ_s log p(Y_s | X_s, θ) + log p(θ)``, from ``theta0`` (default: the data-driven
    :func:`~bayes_gpdm.dynamics.model.initial_gpdm_theta` of the pooled transitions).
    ``inducing`` as in :func:`sample_gpdm` (default exact).
    """
    data = as_data(per_state)
    inducing = _as_inducing(data, inducing)
    fixed = _as_fixed(fixed)
    if theta0 is None:
        pooled = initial_gpdm_theta(*_pooled(data))
        theta0 = {k: v for k, v in pooled.items() if k not in fixed}
    res = fit_hyperparameters(
        _neg_gpdm_log_posterior,
        theta0,
        args=(data, priors, fixed, float(jitter), inducing),
        method=method,
        max_iter=max_iter,
    )
    return res.theta


def sample_gpdm(
    per_state: Sequence[tuple[jax.Array, jax.Array]],
    *,
    seed: int | Sequence[int],
    priors: Mapping[str, LogNormalPrior] | None = None,
    theta_map: Mapping[str, float] | None = None,
    fixed: Mapping[str, float] | None = None,
    jitter: float = DEFAULT_JITTER,
    inducing: int | str | Sequence | None = "auto",
    **kwargs,
) -> EnsembleResult:
    """Posterior of GPDM log hyperparameters shared by one or more transition sets.

    Samples :func:`gpdm_log_posterior`: ``per_state = [(X, Y)]`` for the unswitched model, one
    pair per state for the switched model with shared θ. The solver of each set's likelihood
    follows ``inducing`` (:mod:`bayes_gpdm.dynamics.inducing`): by default the exact GP up to
    :data:`~bayes_gpdm.dynamics.inducing.FITC_THRESHOLD` transitions and FITC with
    :data:`~bayes_gpdm.dynamics.inducing.AUTO_INDUCING` farthest-point inducing inputs past it;
    the inducing inputs are chosen once, here, and stay fixed during the MAP fit and sampling.

    Args:
        per_state: transition sets ``[(X_s, Y_s), ...]``.
        seed: seed of the run (see :func:`sample_hyperparameters`).
        priors: priors of the free names; default :func:`~bayes_gpdm.inference.priors.
            default_priors` of the pooled transitions.
        theta_map: centre of the starting balls (free names only); default the MAP
            (:func:`map_hyperparameters`).
        fixed: log hyperparameters held fixed (left out of the sampled vector).
        jitter: absolute diagonal jitter.
        inducing: ``"auto"`` (default), an integer ``M`` (FITC with ``M`` inducing inputs where a
            set has more than ``M`` transitions), ``None`` or ``0`` (exact everywhere), or one
            ``U_s`` / ``None`` per set.
        **kwargs: passed to :func:`sample_hyperparameters`.

    Returns:
        An :class:`EnsembleResult` over the free names, in sorted order.
    """
    data = as_data(per_state)
    fixed = _as_fixed(fixed)
    inducing = _as_inducing(data, inducing)
    if priors is None:
        priors = default_priors(*_pooled(data))
    if theta_map is None:
        theta_map = map_hyperparameters(data, priors, fixed=fixed, jitter=jitter, inducing=inducing)
    free = {k: theta_map[k] for k in GPDM_PARAMS if k in theta_map and k not in fixed}
    missing = [k for k in GPDM_PARAMS if k not in free and k not in fixed]
    no_prior = [k for k in free if k not in priors]
    if missing or no_prior:
        raise BayesGPDMError(
            f"every hyperparameter must be free (in theta_map) or fixed: missing {missing}; "
            f"every free one needs a prior: missing {no_prior}"
        )
    return sample_hyperparameters(
        gpdm_log_posterior,
        theta_map=free,
        seed=seed,
        args=(data, priors, fixed, float(jitter), inducing),
        **kwargs,
    )


def sample_loo_folds(
    per_state: Sequence[tuple[jax.Array, jax.Array]],
    folds: Sequence[int],
    *,
    seeds: Sequence[int | Sequence[int]],
    theta_centre: Mapping[str, Any],
    priors: Mapping[str, LogNormalPrior] | Sequence[Mapping[str, LogNormalPrior]],
    fixed: Mapping[str, float] | None = None,
    jitter: float = DEFAULT_JITTER,
    inducing: int | str | Sequence | None = "auto",
    warn: bool = True,
    **kwargs,
) -> list[EnsembleResult]:
    """Posteriors ``p(θ | y_-i)`` for every transition ``i`` of ``folds``, in one emcee run.

    Each fold is a problem of :func:`sample_problems` with the log density
    :func:`loo_fold_log_posterior` (the data without transition ``i``, state-major order as
    :func:`~bayes_gpdm.inference.comparison.loo_pointwise_switched`), ``K`` ensembles started
    about ``theta_centre`` (e.g. the full posterior's median) with seed ``seeds[k]``, and the
    stopping rule of :func:`sample_hyperparameters` for every fold. θ, ``priors`` and the
    solver (``inducing``, chosen on all the data) are as in :func:`sample_switched`: one
    mapping shared by the states, or one per state (stacked).

    Returns:
        One :class:`EnsembleResult` per fold.
    """
    data = as_data(per_state)
    if not isinstance(priors, Mapping):
        priors = stack_states(list(priors))
    fixed = _as_fixed(fixed)
    centre = {k: v for k, v in theta_centre.items() if k not in fixed}
    n = sum(int(X.shape[0]) for X, _ in data)
    if not folds or any(not 0 <= int(i) < n for i in folds):
        raise BayesGPDMError(f"folds must be transitions 0..{n - 1}; got {list(folds)}")
    results = sample_problems(
        _fold_problem(float(jitter)),
        theta_maps=[centre] * len(folds),
        seeds=list(seeds),
        args=(
            jnp.asarray(folds, dtype=jnp.int32),
            data,
            priors,
            fixed,
            _as_inducing(data, inducing),
        ),
        **kwargs,
    )
    if warn:
        for r in results:
            for message in summarize(r).warnings:
                warnings.warn(message, ConvergenceWarning, stacklevel=2)
    return results


def sample_switched(
    per_state: Sequence[tuple[jax.Array, jax.Array]],
    *,
    seed: int | Sequence[int],
    share_hyperparameters: bool = True,
    priors: Mapping[str, LogNormalPrior] | Sequence[Mapping[str, LogNormalPrior]] | None = None,
    theta_map: Mapping[str, float] | Sequence[Mapping[str, float]] | None = None,
    **kwargs,
) -> EnsembleResult:
    """Hyperparameter posterior of the switched model given the state labels.

    * ``share_hyperparameters=True``: one θ for all states,
      ``log p(θ | Z) = Σ_s log p(Z₊^s | Z₋^s, θ) + log p(θ)``.
    * ``False``: one θ_s per state, ``(num_states,)`` leaves (:mod:`bayes_gpdm.dynamics.theta`).
      Given the labels the posterior factorises, ``p(θ_1..θ_S | Z) = Π_s p(θ_s | Z^s)``; it is
      sampled as one run over every state's θ (so every state has the same draws, chains and
      diagnostics), started at the per-state MAPs (the joint MAP, since the density separates).

    Args:
        per_state: transitions per state, e.g. from
            :func:`~bayes_gpdm.switching.model.state_transitions`.
        seed: seed of the run.
        share_hyperparameters: one θ for all states, or one per state.
        priors: priors: one mapping (shared by the states, or with ``(num_states,)`` leaves) or
            one mapping per state; default each state's data-relative priors when not shared.
        theta_map: starting centre, in the same forms; default the (per-state) MAP.
        **kwargs: passed to :func:`sample_gpdm`.

    Returns:
        One :class:`EnsembleResult` (per-state leaves when not shared).
    """
    if share_hyperparameters:
        return sample_gpdm(per_state, seed=seed, priors=priors, theta_map=theta_map, **kwargs)
    data = as_data(per_state)

    def per(x):
        """One value per state: a sequence as given, a mapping with state axes split, else x."""
        if isinstance(x, Sequence) and not isinstance(x, Mapping):
            return list(x)
        shapes = {np.shape(v) for v in jax.tree_util.tree_leaves(x)}
        if shapes <= {()}:
            return [x] * len(data)
        if shapes != {(len(data),)}:
            raise BayesGPDMError(f"per-state leaves must be ({len(data)},); got {sorted(shapes)}")
        return [jax.tree_util.tree_map(lambda v, s=s: v[s], x) for s in range(len(data))]

    state_priors = [
        default_priors(X, Y) if p is None else p
        for p, (X, Y) in zip(per(priors), data, strict=True)
    ]
    jitter = kwargs.get("jitter", DEFAULT_JITTER)
    inducing = _as_inducing(data, kwargs.pop("inducing", "auto"))
    per_u = (None,) * len(data) if inducing is None else inducing
    maps = [
        map_hyperparameters(
            [pair], p, fixed=kwargs.get("fixed"), jitter=jitter, inducing=None if u is None else [u]
        )
        if t is None
        else t
        for pair, p, t, u in zip(data, state_priors, per(theta_map), per_u, strict=True)
    ]
    kwargs["inducing"] = inducing
    return sample_gpdm(
        data, seed=seed, priors=stack_states(state_priors), theta_map=stack_states(maps), **kwargs
    )
