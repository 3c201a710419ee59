"""Posterior of the GPDM log hyperparameters with emcee's affine-invariant ensemble sampler.

Scope. The target is ``p(θ | Z) ∝ p(θ) Π_s p(Z₊^s | Z₋^s, θ)`` over the log hyperparameters θ
with the latent trajectories ``Z`` held fixed (the latents get their own sampler, see the NUTS
module). The log density is a pure JAX function of a pytree ``theta``; this module is the impure
shell around it: it flattens ``theta`` (:func:`jax.flatten_util.ravel_pytree`, only here), hands
emcee one batched call per half-ensemble (``vectorize=True`` over a jitted ``vmap`` returning a
numpy array, non-finite values as ``-inf``), chooses the run length, stores chains in HDF5 and
builds :class:`arviz.InferenceData`.

Ensembles and chains. The walkers of one ensemble move together (each proposal uses the others),
so they are not independent chains: convergence is judged from the integrated autocorrelation
time τ (emcee's estimator, averaged over walkers) and from R-hat over several independent
ensembles, each started from its own random ball around the MAP with its own seed.

Run length (the emcee recipe). The ensembles advance in lockstep chunks of ``check_every``
steps. After each chunk ``τ_j`` of every parameter is estimated from the walkers of all ensembles
pooled (every ensemble targets the same τ; pooling makes the estimate, and so the rule, less
noisy than one ensemble's), and sampling stops when ``n > tau_factor · max_j τ_j`` (default 50)
and every ``τ_j`` changed by less than ``tau_rtol`` (1 %) since the previous check, or when
``n = max_steps``. Then ``burn = ⌊2 max_j τ_j⌋`` steps are discarded and every
``thin = max(1, ⌊min_j τ_j / 2⌋)``-th step is kept.

Resuming. With ``backend_path`` each ensemble is an :class:`emcee.backends.HDFBackend` group
``{backend_prefix}ensemble_{k}`` of one HDF5 file, written after every step. Calling again with
the same path continues every ensemble from its last stored state and random state (emcee's
``run_mcmc(None, n)``): stored samples are kept as they are and an interrupted run continues the
same Markov chain it would have run without the interruption.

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
from ..dynamics.gp import DEFAULT_JITTER, log_marginal_likelihood
from ..dynamics.kernels import GPDM_PARAMS, gpdm_kernel
from ..dynamics.model import initial_gpdm_theta
from ..dynamics.theta import by_state, for_state, is_per_state, stack_states, state_dims
from ..errors import BayesGPDMError
from ..files import atomic_path
from ..optim.fit import fit_hyperparameters
from .diagnostics import ConvergenceWarning, summarize
from .priors import LogNormalPrior, default_priors, log_prior

#: Default smallest walkers-to-dimension ratio (emcee's advice: at least twice, better more).
WALKERS_FACTOR = 4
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
) -> jax.Array:
    """Unnormalised log posterior of GPDM log hyperparameters shared by transition sets.

    ``log p(θ | Z) = Σ_s log p(Y_s | X_s, θ) + log p(θ) + const``, the GPDM transition
    likelihood (:func:`~bayes_gpdm.dynamics.gp.log_marginal_likelihood`) of each pair
    ``(X_s, Y_s)`` with state ``s``'s kernel, plus :func:`~bayes_gpdm.inference.priors.log_prior`
    of the free entries. One pair is the unswitched model; one pair per state is the switched
    model. θ follows :mod:`bayes_gpdm.dynamics.theta`: a leaf ``()`` is shared by the states, a
    leaf ``(num_states,)`` is one value per state (its prior then has ``(num_states,)`` leaves
    too). Pure and jittable; ``-inf`` where a Cholesky factorisation fails.

    Args:
        theta: the free log hyperparameters (a subset of ``GPDM_PARAMS``).
        data: transition sets ``((X_s, Y_s), ...)``.
        priors: a prior per free name.
        fixed: the other log hyperparameters, held at these values (empty when all are free).
        jitter: absolute diagonal jitter.

    Returns:
        The scalar log posterior density (up to a constant).
    """
    full = {**fixed, **theta}
    if is_per_state(full):
        full = by_state(full, len(data))  # every leaf () or (num_states,), else an error
        kernels = [gpdm_kernel(for_state(full, s)) for s in range(len(data))]
    else:  # one kernel object: the same graph, so the same rounding, for any number of states
        kernels = [gpdm_kernel(full)] * len(data)
    value = sum(
        log_marginal_likelihood(k, X, Y, jitter=jitter)
        for k, (X, Y) in zip(kernels, data, strict=True)
    )
    return value + log_prior(theta, priors)


def _neg_gpdm_log_posterior(theta, data, priors, fixed, jitter):
    """``-gpdm_log_posterior`` for the MAP fit (module level: compiled once per shapes)."""
    return -gpdm_log_posterior(theta, data, priors, fixed, jitter)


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
        converged: the τ rule stopped the run (rather than ``max_steps``).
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
    rounding); every other group keeps its dtype. A reader never sees a half-written file, and
    an existing file is replaced only once the new one is complete.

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


# --------------------------------------------------------------------------- sampler


def _num_walkers(dim: int, walkers_factor: int, num_walkers: int | None) -> int:
    """``num_walkers`` or the smallest even number ``≥ walkers_factor · dim`` (and ``≥ 2 dim``)."""
    if num_walkers is None:
        num_walkers = max(walkers_factor, 2) * dim
        num_walkers += num_walkers % 2
    if num_walkers < 2 * dim or num_walkers % 2:
        raise ValueError(f"need an even number of walkers >= 2 dim = {2 * dim}; got {num_walkers}")
    return num_walkers


def ensemble_start(evaluate, x_map, num_walkers: int, scale: float, seed, k: int) -> tuple:
    """Fresh start of ensemble ``k`` (``seed``: an int or ints): walkers, emcee's random state.

    Both come from ``SeedSequence([*seed, k])``: walkers ``x_map + scale ε``, ``ε ~ N(0, I)``
    from its generator (those where ``evaluate``, a batch of rows -> log densities, is not
    finite are redrawn), emcee's ``RandomState`` from an MT19937 on its first child.

    Raises:
        BayesGPDMError: still a non-finite density after ``_MAX_INIT_TRIES`` redraws.
    """
    seq = np.random.SeedSequence([*np.atleast_1d(np.asarray(seed, dtype=np.int64)).tolist(), k])
    rng = np.random.default_rng(seq)
    state = np.random.RandomState(np.random.MT19937(seq.spawn(1)[0])).get_state()
    x = x_map + scale * rng.standard_normal((num_walkers, x_map.size))
    for _ in range(_MAX_INIT_TRIES):
        bad = ~np.isfinite(evaluate(x))
        if not bad.any():
            return x, state
        x[bad] = x_map + scale * rng.standard_normal((int(bad.sum()), x_map.size))
    raise BayesGPDMError(
        "could not start the walkers: the log density is not finite about theta_map "
        f"(ball sd {scale}); check theta_map and the data"
    )


def autocorr_time(chain: np.ndarray) -> np.ndarray:
    """Integrated autocorrelation time per parameter of a ``(steps, walkers, dim)`` chain.

    emcee's estimator (autocorrelation averaged over walkers, automatic window); ``inf`` where
    it is undefined.
    """
    with np.errstate(invalid="ignore", divide="ignore"):
        tau = emcee.autocorr.integrated_time(chain, tol=0)
    return np.where(np.isfinite(tau), tau, np.inf)


def _check(chains: list[np.ndarray], check_every: int, tau_factor: float, tau_rtol: float):
    """τ pooled over ensembles, τ per ensemble, and whether the τ rule is met.

    The pooled estimate treats the walkers of all ensembles as one set (emcee's estimator averages
    the autocorrelation function over walkers); every ensemble targets the same τ, and pooling
    makes the estimate, and so the stopping rule, less noisy than any single ensemble's.
    """
    n = chains[0].shape[0]
    pooled = np.concatenate(chains, axis=1)  # (steps, num_ensembles * num_walkers, dim)
    tau = autocorr_time(pooled)
    tau_each = np.stack([autocorr_time(c) for c in chains])
    if n <= check_every:
        return tau, tau_each, False
    old = autocorr_time(pooled[: n - check_every])
    long_enough = bool(np.all(n > tau_factor * tau))
    with np.errstate(invalid="ignore"):
        stable = bool(np.all(np.abs(old - tau) < tau_rtol * tau))
    return tau, tau_each, long_enough and stable


def burn_thin(tau: np.ndarray, num_steps: int) -> tuple[int, int]:
    """``burn = ⌊2 max τ⌋`` (at most half the run), ``thin = max(1, ⌊min τ / 2⌋)``."""
    tau_max, tau_min = float(np.max(tau)), float(np.min(tau))
    burn = int(2 * tau_max) if np.isfinite(tau_max) else num_steps // 2
    burn = min(burn, num_steps // 2)
    thin = max(1, int(0.5 * tau_min)) if np.isfinite(tau_min) else 1
    thin = min(thin, max(1, (num_steps - burn) // 2))
    return burn, thin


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
    check_every: int = 100,
    tau_factor: float = 50.0,
    tau_rtol: float = 0.01,
    init_scale: float = INIT_SCALE,
    backend_path: str | os.PathLike | None = None,
    backend_prefix: str = "",
    progress: bool = False,
    warn: bool = True,
) -> EnsembleResult:
    """Sample ``p(θ) ∝ exp(logdensity_fn(θ, *args))`` with independent emcee ensembles.

    See the module docstring for the run-length rule, burn-in, thinning and resuming.

    Args:
        logdensity_fn: pure JAX ``(theta, *args) -> scalar``, the unnormalised log density of a
            pytree ``theta`` (e.g. :func:`gpdm_log_posterior`). Compilations are cached on this
            function object: pass the same object to reuse them.
        theta_map: a point of high density (e.g. the MAP, or ``fit_dynamics(...).theta``); gives
            the pytree structure and the centre of the starting balls.
        seed: seed of the run; ensemble ``k`` uses ``numpy.random.SeedSequence([*seed, k])`` for
            its starting ball and for emcee's random state. Only ensembles that start afresh use
            it: resumed ones continue with the random state stored in the backend.
        args: data arguments of ``logdensity_fn``, traced (new values of the same shapes reuse the
            compiled function).
        num_ensembles: independent ensembles (chains of R-hat); at least 1.
        walkers_factor: walkers per ensemble as a multiple of the dimension (made even).
        num_walkers: walkers per ensemble, overriding ``walkers_factor`` (even, ``≥ 2 dim``).
        max_steps: most steps per ensemble, burn-in and earlier runs on the backend included.
        check_every: steps between τ checks.
        tau_factor: the run must be longer than ``tau_factor · τ``.
        tau_rtol: largest relative change of τ between checks.
        init_scale: sd of the starting ball about ``theta_map`` (log units).
        backend_path: HDF5 file to store (and resume) the chains; ``None`` keeps them in memory.
        backend_prefix: prefix of the ensembles' group names in that file.
        progress: show a tqdm progress bar over all ensembles' steps.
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
    theta_map, x_map, unravel, evaluate = _flat_target(logdensity_fn, theta_map, args)
    n_walk = _num_walkers(x_map.size, walkers_factor, num_walkers)
    compile_time = _warm_up(evaluate, x_map, n_walk)
    t0 = time.perf_counter()
    opened = [
        _open_ensemble(k, evaluate, x_map, n_walk, seed, init_scale, backend_path, backend_prefix)
        for k in range(num_ensembles)
    ]
    samplers, starts = [s for s, _ in opened], [x for _, x in opened]
    run = _run_lockstep(samplers, starts, max_steps, check_every, tau_factor, tau_rtol, progress)
    result = _result(samplers, run, theta_map, unravel, time.perf_counter() - t0, compile_time)
    if warn:
        for message in summarize(result).warnings:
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


def _warm_up(evaluate, x_map: np.ndarray, num_walkers: int) -> float:
    """Compile (or find compiled) both batch shapes emcee uses, all walkers and half of them.

    Returns the seconds spent (the result's ``compile_time``).
    """
    t0 = time.perf_counter()
    for rows in (num_walkers, num_walkers // 2):
        evaluate(np.tile(x_map, (rows, 1)))
    return time.perf_counter() - t0


def _open_ensemble(k, evaluate, x_map, walkers, seed, init_scale, backend_path, prefix):
    """The sampler of ensemble ``k`` and its start.

    Fresh (nothing stored): a seeded ball about ``x_map`` and a seeded emcee random state, both
    from :func:`ensemble_start`. Resumed: ``None``, so emcee continues from the backend group's
    stored last state and random state.
    """
    backend = None
    if backend_path is not None:
        backend = emcee.backends.HDFBackend(os.fspath(backend_path), name=f"{prefix}ensemble_{k}")
    sampler = emcee.EnsembleSampler(walkers, x_map.size, evaluate, vectorize=True, backend=backend)
    if sampler.iteration > 0:
        return sampler, None
    start, sampler.random_state = ensemble_start(evaluate, x_map, walkers, init_scale, seed, k)
    return sampler, start


class _Run(NamedTuple):
    """Where the lockstep run stopped: τ pooled and per ensemble, the rule, the steps."""

    tau: np.ndarray
    tau_each: np.ndarray
    converged: bool
    num_steps: int


def _run_lockstep(samplers, starts, max_steps, check_every, tau_factor, tau_rtol, progress):
    """Advance the ensembles in lockstep chunks until the τ rule or ``max_steps`` stops them.

    τ is checked (:func:`_check`) only when every ensemble stands at the same step, so an
    interrupted run first brings the ensembles that fell behind up to the others. Returns a
    :class:`_Run`.
    """
    from tqdm.auto import tqdm

    iters = [s.iteration for s in samplers]
    with tqdm(total=len(samplers) * max_steps, initial=sum(iters), disable=not progress) as bar:
        while True:
            iters = [s.iteration for s in samplers]
            if iters[0] > 0 and min(iters) == max(iters):
                tau, tau_each, converged = _check(
                    [s.get_chain() for s in samplers], check_every, tau_factor, tau_rtol
                )
                bar.set_postfix(tau=f"{np.max(tau):.1f}")
                if converged or iters[0] >= max_steps:
                    return _Run(tau, tau_each, converged, iters[0])
            target = min(max_steps, (max(iters) // check_every + 1) * check_every)
            _advance_to(samplers, starts, max(target, max(iters)), bar)


def _advance_to(samplers, starts, target: int, bar) -> None:
    """Run every ensemble up to step ``target``.

    A start is used once; afterwards (``None``) emcee continues from the sampler's (or
    backend's) last state.
    """
    for k, sampler in enumerate(samplers):
        steps = target - sampler.iteration
        if steps > 0:
            sampler.run_mcmc(starts[k], steps)
            starts[k] = None
            bar.update(steps)


def _result(samplers, run: _Run, theta_map, unravel, wall_time, compile_time) -> EnsembleResult:
    """The :class:`EnsembleResult`: the chains after :func:`burn_thin`'s burn-in and thinning."""
    burn, thin = burn_thin(run.tau, run.num_steps)
    chains = np.stack([s.get_chain(discard=burn, thin=thin) for s in samplers])
    log_prob = np.stack([s.get_log_prob(discard=burn, thin=thin) for s in samplers])
    return EnsembleResult(
        names=_leaf_names(theta_map),
        chains=chains.reshape(len(samplers), -1, samplers[0].ndim),
        log_prob=log_prob.reshape(len(samplers), -1),
        tau=run.tau,
        tau_ensembles=run.tau_each,
        acceptance=np.stack([s.acceptance_fraction for s in samplers]),
        num_walkers=samplers[0].nwalkers,
        num_steps=int(run.num_steps),
        burn=burn,
        thin=thin,
        converged=bool(run.converged),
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
) -> dict[str, jax.Array]:
    """The MAP of :func:`gpdm_log_posterior` over the free log hyperparameters.

    ``argmax_θ Σ_s log p(Y_s | X_s, θ) + log p(θ)``, from ``theta0`` (default: the data-driven
    :func:`~bayes_gpdm.dynamics.model.initial_gpdm_theta` of the pooled transitions).
    """
    data = as_data(per_state)
    fixed = _as_fixed(fixed)
    if theta0 is None:
        pooled = initial_gpdm_theta(*_pooled(data))
        theta0 = {k: v for k, v in pooled.items() if k not in fixed}
    res = fit_hyperparameters(
        _neg_gpdm_log_posterior,
        theta0,
        args=(data, priors, fixed, float(jitter)),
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
    **kwargs,
) -> EnsembleResult:
    """Posterior of GPDM log hyperparameters shared by one or more transition sets.

    Samples :func:`gpdm_log_posterior`: ``per_state = [(X, Y)]`` for the unswitched model, one
    pair per state for the switched model with shared θ.

    Args:
        per_state: transition sets ``[(X_s, Y_s), ...]``.
        seed: seed of the run (see :func:`sample_hyperparameters`).
        priors: priors of the free names; default :func:`~bayes_gpdm.inference.priors.
            default_priors` of the pooled transitions.
        theta_map: centre of the starting balls (free names only); default the MAP
            (:func:`map_hyperparameters`).
        fixed: log hyperparameters held fixed (left out of the sampled vector).
        jitter: absolute diagonal jitter.
        **kwargs: passed to :func:`sample_hyperparameters`.

    Returns:
        An :class:`EnsembleResult` over the free names, in sorted order.
    """
    data = as_data(per_state)
    fixed = _as_fixed(fixed)
    if priors is None:
        priors = default_priors(*_pooled(data))
    if theta_map is None:
        theta_map = map_hyperparameters(data, priors, fixed=fixed, jitter=jitter)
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
        args=(data, priors, fixed, float(jitter)),
        **kwargs,
    )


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
    maps = [
        map_hyperparameters([pair], p, fixed=kwargs.get("fixed"), jitter=jitter) if t is None else t
        for pair, p, t in zip(data, state_priors, per(theta_map), strict=True)
    ]
    return sample_gpdm(
        data, seed=seed, priors=stack_states(state_priors), theta_map=stack_states(maps), **kwargs
    )
