"""Sampler speed: effective samples per second against a plain numpy/scipy + emcee baseline.

``bayes-gpdm bench speed [--quick] [--json] [--out FILE] [--seed N]``.

Measures, at three data sizes (:data:`SIZES`: the walk; the six bundled walks; all bundled clips,
each clip its own segment, cyclic clips closed with the wrap transition, one PCA with
``latent_dim = 3`` fitted on the pooled pose features of the size's clips):

* **Hyperparameter posterior** ``p(θ | Z)`` (the latents ``Z`` fixed at the PCA projection):
  :func:`~bayes_gpdm.inference.sample_gpdm` (emcee, :data:`NUM_ENSEMBLES` ensembles as one
  sampler with :class:`~bayes_gpdm.inference.ensemble.GroupedStretchMove`, one jitted ``vmap``
  call per half of every ensemble) against two baselines:

  - :class:`~bayes_gpdm.bench.baseline.NumpyGPDMPosterior` driving the same sampler with
    ``vectorize=False``, one walker per call: the same fixed number of steps (no stopping
    rule), the same walkers, starting balls, MAP and emcee random state, so both draw (up to
    rounding) the same chains and the ESS ratio is a ratio of speeds;
  - plain emcee driving the same jitted ``vmap`` log density: one ``EnsembleSampler`` with
    emcee's own stretch move per ensemble, :data:`VMAP_WALKERS` walkers each, the same steps.

  All get the same burn-in and thinning (``burn = 2 max τ``, ``thin = min τ / 2``, τ pooled
  over ensembles, the rule of :mod:`bayes_gpdm.inference.ensemble`). Then the time to a
  result: ``sample_gpdm`` at its defaults, its stopping rule (R-hat, bulk ESS, τ) deciding the
  length, beside the time each fixed-length run would need for a bulk ESS of 400 at its
  measured ESS/s (``time_to_ess_target_s``).
* **Latent posterior** ``p(X, θ, log σ_q² | Q)`` (all latent coordinates sampled):
  BlackJAX NUTS (:func:`~bayes_gpdm.inference.latent.sample_latent_posterior`) where it fits
  the time budget, emcee with the JAX log density on the walk (a negative example: emcee's
  stretch move does not mix in 100+ dimensions), and at every size the cost of one jitted
  ``value_and_grad``.
* **Consistent simulation** (:mod:`~bayes_gpdm.bench.simulation`): the report's predictive
  work on the walk, pathwise against exact conditioning, draws/s and compile time per model.
* **Scaling**: the time of one evaluation against the number of transitions ``N`` and the
  log-log slope ``d log t / d log N`` (least squares over the sizes, and between the two
  largest), next to the Cholesky factorisation's nominal 3.

Definitions::

    ESS/s = min_j ESS_bulk(θ_j) / wall time of sampling (compilation excluded, reported apart)
    ratio = ESS/s (JAX) / ESS/s (numpy baseline)

``ESS_bulk`` is arviz's rank-normalised bulk ESS over the independent chains (ensembles for
emcee, each read as its walkers concatenated one after another,
:func:`~bayes_gpdm.inference.diagnostics.walker_major`: read in the stored, interleaved order
the estimator overstates the ESS several-fold), R-hat arviz's rank-normalised
split R-hat (the maximum over parameters is reported). An ESS below :data:`ESS_RELIABLE` is
flagged ``ess_reliable: false``: the estimate itself is then too noisy to trust.

Threads. Both log densities reach the same OpenBLAS LAPACK (JAX's CPU Cholesky calls scipy's).
On a small shared machine OpenBLAS's own threads make small factorisations orders of magnitude
slower (threads spin-waiting for a busy core), so the benchmark limits BLAS to
:data:`BLAS_THREADS` thread(s) for both sides with ``threadpoolctl`` when it is installed, and
records the limit and the load average in ``machine``.
"""

from __future__ import annotations

import contextlib
import os
import platform
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any, NamedTuple

import emcee
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from ..config import require_float64
from ..dynamics.gp import DEFAULT_JITTER
from ..dynamics.model import close_cycles, stack_transitions
from ..errors import BayesGPDMError
from ..inference.diagnostics import ESS_MIN, walker_major
from ..inference.ensemble import (
    INIT_SCALE,
    GroupedStretchMove,
    autocorr_time,
    burn_thin,
    ensembles_start,
)
from ..inference.latent import (
    initial_log_obs_noise,
    latent_map_point,
    make_latent_logdensity,
    sample_latent_posterior,
)
from ..inference.priors import LogNormalPrior, default_priors, log_prior
from ..latent.pca import LatentMap, fit_pca, project
from ..motion.deepmimic import WALK_CLIPS
from ..serialize import to_jsonable as _jsonable
from .baseline import NumpyGPDMPosterior
from .simulation import format_simulation, simulation_benchmark
from .table import fmt, header, show, write_json_atomic

#: The six bundled walking clips.
WALKS = WALK_CLIPS
#: Data sizes: name -> clip names (``None``: every bundled clip).
SIZES: dict[str, tuple[str, ...] | None] = {
    "walk": ("walk",),
    "six_walks": WALKS,
    "all_clips": None,
}
#: Independent emcee ensembles (chains of R-hat) for both samplers.
NUM_ENSEMBLES = 4
#: Walkers per ensemble of the plain emcee + jax.vmap baseline (the issue's reference run).
VMAP_WALKERS = 32
#: NUTS chains.
NUM_CHAINS = 4
#: PCA components: the paper's 3 (a fixed problem size; the report chooses its own by
#: :func:`~bayes_gpdm.experiment.fit.choose_latent_dim`), on unscaled features.
LATENT_DIM = 3
#: Smallest bulk ESS taken as a trustworthy estimate.
ESS_RELIABLE = 100.0
#: Target of the issue: at least this ESS/s ratio to the numpy baseline on the walk.
TARGET_WALK_RATIO = 20.0
#: Nominal exponent of the Cholesky factorisation's cost, ``O(N³)``.
CHOLESKY_EXPONENT = 3.0
#: BLAS threads during the benchmark (both samplers); ``None`` leaves BLAS as it is.
BLAS_THREADS: int | None = 1
#: Default ``--seed`` of the command line.
DEFAULT_SEED = 0
#: Log-normal prior sd of ``log σ_q²`` in the latent posterior (centred on the PCA residual).
OBS_NOISE_SD = 2.0


@dataclass(frozen=True)
class SizeSettings:
    """What is run at one data size (``None``: that part is not run).

    Attributes:
        hyper_steps: emcee steps per ensemble, the same for both samplers.
        map_max_iter: L-BFGS iterations of the hyperparameter MAP (the start of both samplers).
        nuts_warmup: NUTS adaptation steps per chain.
        nuts_samples: NUTS draws per chain.
        latent_emcee_steps: steps of emcee on the latent posterior (JAX log density).
        latent_map_max_iter: L-BFGS iterations of the latent MAP (start of NUTS and emcee).
        eval_min_time_s: each per-evaluation timing repeats calls for at least this long.
        rule_max_steps: ``max_steps`` of the run to the stopping rule (``None``: the sampler's
            default).
    """

    hyper_steps: int
    map_max_iter: int = 2000
    nuts_warmup: int | None = None
    nuts_samples: int | None = None
    latent_emcee_steps: int | None = None
    latent_map_max_iter: int = 500
    eval_min_time_s: float = 0.5
    rule_max_steps: int | None = None


#: Settings of the full benchmark (about 15 minutes on 2 cores).
#: NUTS runs only on the walk: on 2 cores one six-walk gradient costs milliseconds and NUTS
#: needs ~100 of them per draw and chain, so even a short run takes many minutes; all_clips
#: (1806 transitions) is out of reach. Their cost per gradient is measured instead.
FULL_SETTINGS: dict[str, SizeSettings] = {
    "walk": SizeSettings(
        hyper_steps=2000, nuts_warmup=200, nuts_samples=300, latent_emcee_steps=500
    ),
    "six_walks": SizeSettings(hyper_steps=400),
    "all_clips": SizeSettings(hyper_steps=4, map_max_iter=10, eval_min_time_s=0.0),
}
#: Settings of ``--quick``: the walk only, the hyperparameter samplers and the cost per latent
#: gradient (no NUTS: its compilation alone takes about a minute on 2 cores).
QUICK_SETTINGS: dict[str, SizeSettings] = {
    "walk": SizeSettings(hyper_steps=500, eval_min_time_s=0.2),
}
#: ``(num_draws, num_steps)`` of the simulation benchmark: the report's default preset and its
#: quick one (:data:`~bayes_gpdm.experiment.sample.QUICK`).
FULL_SIMULATION = (200, 1000)
QUICK_SIMULATION = (40, 300)


# ----------------------------------------------------------------------------------------------
# data
# ----------------------------------------------------------------------------------------------


class Problem(NamedTuple):
    """The data of one size.

    Attributes:
        clips: clip names.
        poses: pose features per clip, each ``(num_frames_i, pose_dim)``.
        cyclic: per clip, whether it loops (adds the wrap transition).
        lmap: the PCA fitted on the pooled poses.
        X: inputs ``Z₋``, ``(N, latent_dim)``, stacked over clips (no cross-clip transitions).
        Y: targets ``Z₊``, ``(N, latent_dim)``.
    """

    clips: tuple[str, ...]
    poses: tuple[np.ndarray, ...]
    cyclic: tuple[bool, ...]
    lmap: LatentMap
    X: np.ndarray
    Y: np.ndarray

    @property
    def num_transitions(self) -> int:
        return int(self.X.shape[0])

    @property
    def num_frames(self) -> int:
        return int(sum(q.shape[0] for q in self.poses))


def load_problem(clips: Sequence[str], latent_dim: int = LATENT_DIM) -> Problem:
    """Pose features of bundled clips, one PCA on the pooled frames, stacked transitions.

    The steps of :func:`~bayes_gpdm.experiment.fit.fit_models` (with unscaled features, not
    despiked: a fixed benchmark problem) on the pooled clips: ``Z_i = f(Q_i)`` per clip; cyclic
    clips get ``z_N -> z_1``
    (:func:`close_cycles`); ``(X, Y) = stack_transitions(...)``.
    """
    from ..features.pose import encode
    from ..motion.deepmimic import load_clip

    if not clips:
        raise BayesGPDMError("a benchmark size needs at least one clip")
    motions = [load_clip(c) for c in clips]
    poses = tuple(np.asarray(encode(m).values, dtype=np.float64) for m in motions)
    cyclic = tuple(bool(m.loop) for m in motions)
    lmap = fit_pca(list(poses), latent_dim)
    latents = [np.asarray(project(lmap, q)) for q in poses]
    X, Y = stack_transitions(close_cycles(latents, list(cyclic)))
    return Problem(tuple(clips), poses, cyclic, lmap, X, Y)


def size_clips(size: str) -> tuple[str, ...]:
    """Clip names of a size of :data:`SIZES`."""
    from ..motion.deepmimic import list_clips

    if size not in SIZES:
        raise BayesGPDMError(f"unknown benchmark size {size!r}; expected one of {list(SIZES)}")
    clips = SIZES[size]
    return tuple(list_clips()) if clips is None else clips


# ----------------------------------------------------------------------------------------------
# the latent posterior over several clips
# ----------------------------------------------------------------------------------------------


def pooled_latent_logdensity(
    poses: Sequence[np.ndarray],
    lmap: LatentMap,
    cyclic: Sequence[bool],
    *,
    x1_scale: float = 1.0,
    obs_noise_sd: float = OBS_NOISE_SD,
    jitter: float = DEFAULT_JITTER,
) -> tuple[Callable[[dict], jax.Array], dict]:
    """Joint log posterior of ``(X, θ, log σ_q²)`` of several clips with one dynamics GP.

    :func:`~bayes_gpdm.inference.latent.make_latent_logdensity` of the clips end to end
    (``clips``: their lengths; one θ and one ``σ_q²`` shared, transitions within each clip), with
    ``p(θ)`` the :func:`~bayes_gpdm.inference.default_priors` of the PCA transitions, θ
    starting at their means, and ``log σ_q² ~ N(l₀, obs_noise_sd²)`` about the initial
    ``l₀`` (:func:`~bayes_gpdm.inference.latent.initial_log_obs_noise`).

    Returns:
        ``(logdensity_fn, initial_position)``, the position ``{"Z", "theta", "log_obs_noise"}``.
    """
    require_float64()
    Q = jnp.concatenate([jnp.asarray(q, dtype=jnp.float64) for q in poses], axis=0)
    X0 = np.asarray(project(lmap, Q))
    firsts = np.cumsum([0] + [q.shape[0] for q in poses])[1:-1]
    priors = default_priors(*stack_transitions(close_cycles(np.split(X0, firsts), list(cyclic))))
    noise_prior = LogNormalPrior(initial_log_obs_noise(Q, lmap), obs_noise_sd)
    return make_latent_logdensity(
        Q,
        lmap,
        cyclic=list(cyclic),
        clips=[q.shape[0] for q in poses],
        log_prior_theta=lambda theta: log_prior(theta, priors),
        log_prior_noise=noise_prior.log_prob,
        theta0={k: p.mean for k, p in priors.items()},
        x1_scale=x1_scale,
        jitter=jitter,
    )


# ----------------------------------------------------------------------------------------------
# measurements
# ----------------------------------------------------------------------------------------------


def time_per_call(fn: Callable[[], Any], *, min_time_s: float, min_repeats: int = 3) -> float:
    """Median seconds per call of ``fn()`` after one warm-up call.

    Over at least ``min_repeats`` calls and at least ``min_time_s`` seconds in all.
    """
    fn()
    times = []
    start = time.perf_counter()
    while len(times) < min_repeats or time.perf_counter() - start < min_time_s:
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def chain_diagnostics(
    chains: np.ndarray, names: Sequence[str], num_walkers: int | None = None
) -> dict[str, Any]:
    """Minimum bulk ESS and maximum rank-normalised split R-hat over coordinates (arviz).

    Args:
        chains: ``(num_chains, num_draws, dim)`` draws (independent chains or ensembles).
        names: one name per coordinate.
        num_walkers: for ensembles (draws step-major, walker-minor): the ESS is computed with
            each ensemble's walkers concatenated
            (:func:`~bayes_gpdm.inference.diagnostics.walker_major`; the interleaved order
            overstates it several-fold).
    """
    import arviz as az

    idata = az.from_dict(posterior={"x": chains})  # one variable with a coordinate axis
    series = chains if not num_walkers else walker_major(chains, num_walkers)
    ess = np.asarray(
        az.ess(az.from_dict(posterior={"x": series}), method="bulk")["x"].values, dtype=float
    )
    rhat = np.asarray(az.rhat(idata, method="rank")["x"].values, dtype=float)
    j = int(np.nanargmin(ess))
    return {
        "min_bulk_ess": float(ess[j]),
        "min_ess_parameter": names[j],
        "max_rhat": float(np.nanmax(rhat)),
        "posterior_mean": {n: float(np.mean(chains[..., k])) for k, n in enumerate(names)},
        "posterior_sd": {n: float(np.std(chains[..., k], ddof=1)) for k, n in enumerate(names)},
    }


def _idata_diagnostics(idata) -> dict[str, Any]:
    """Minimum bulk ESS and maximum R-hat over every coordinate of every posterior variable."""
    import arviz as az

    ess = az.ess(idata, method="bulk")
    rhat = az.rhat(idata, method="rank")
    ess_min, where = np.inf, None
    for name in ess.data_vars:
        values = np.asarray(ess[name].values, dtype=float)
        if np.nanmin(values) < ess_min:
            ess_min, where = float(np.nanmin(values)), name
    rhat_max = max(float(np.nanmax(np.asarray(rhat[n].values))) for n in rhat.data_vars)
    return {"min_bulk_ess": ess_min, "min_ess_variable": where, "max_rhat": rhat_max}


def _rate(diag: dict, wall_s: float, ess_tau: float | None = None) -> dict:
    """ESS/s and whether the ESS can be trusted.

    Trusted: the bulk ESS (and, for emcee, the τ-based ESS, which is 0 when the run is too short
    to estimate τ) is at least :data:`ESS_RELIABLE`.
    """
    ess = diag["min_bulk_ess"]
    reliable = np.isfinite(ess) and ess >= ESS_RELIABLE
    if ess_tau is not None:
        reliable = reliable and np.isfinite(ess_tau) and ess_tau >= ESS_RELIABLE
    return {"ess_per_s": ess / wall_s if wall_s > 0 else None, "ess_reliable": bool(reliable)}


def run_numpy_emcee(
    log_prob: Callable[[np.ndarray], float],
    x_map: np.ndarray,
    *,
    num_walkers: int,
    num_steps: int,
    seed: int,
    num_ensembles: int = NUM_ENSEMBLES,
    init_scale: float = INIT_SCALE,
) -> dict[str, Any]:
    """One walker per call, the ensembles of :func:`~bayes_gpdm.inference.sample_gpdm` in emcee.

    One ``EnsembleSampler(vectorize=False)`` over ``num_ensembles · num_walkers`` walkers with
    :class:`~bayes_gpdm.inference.ensemble.GroupedStretchMove`, started by
    :func:`~bayes_gpdm.inference.ensemble.ensembles_start` (walkers and emcee's random state
    from ``seed``): the same chains as the JAX sampler, up to rounding, ``num_steps`` steps.

    Returns:
        ``{"chains": (num_ensembles, num_steps, num_walkers, dim), "acceptance":
        (num_ensembles, num_walkers), "wall_s": seconds}``.
    """
    dim = x_map.size
    t0 = time.perf_counter()

    def evaluate(rows):
        return np.array([log_prob(r) for r in rows])

    x, state = ensembles_start(evaluate, x_map, num_ensembles, num_walkers, init_scale, seed)
    sampler = emcee.EnsembleSampler(
        num_ensembles * num_walkers, dim, log_prob, moves=GroupedStretchMove(num_ensembles)
    )
    sampler.random_state = state
    sampler.run_mcmc(x, num_steps)
    chain = sampler.get_chain().reshape(num_steps, num_ensembles, num_walkers, dim)
    return {
        "chains": chain.transpose(1, 0, 2, 3),
        "acceptance": sampler.acceptance_fraction.reshape(num_ensembles, num_walkers),
        "wall_s": time.perf_counter() - t0,
    }


def run_vmap_emcee(
    evaluate: Callable[[np.ndarray], np.ndarray],
    x_map: np.ndarray,
    *,
    num_walkers: int,
    num_steps: int,
    seed: int,
    num_ensembles: int = NUM_ENSEMBLES,
    init_scale: float = INIT_SCALE,
) -> dict[str, Any]:
    """Plain emcee driving a batched log density: one ``EnsembleSampler`` per ensemble.

    Each of ``num_ensembles`` ensembles is its own ``EnsembleSampler(num_walkers, dim,
    evaluate, vectorize=True)`` with emcee's stretch move (one call per half-ensemble), started
    from the same balls as :func:`~bayes_gpdm.inference.ensemble.ensembles_start` and emcee's
    random state of ``SeedSequence([seed, k])``'s first child, run one after another for
    ``num_steps`` steps. Returns what :func:`run_numpy_emcee` returns.
    """
    dim = x_map.size
    t0 = time.perf_counter()
    x, _ = ensembles_start(evaluate, x_map, num_ensembles, num_walkers, init_scale, seed)
    chains, acceptance = [], []
    for k in range(num_ensembles):
        seq = np.random.SeedSequence([*np.atleast_1d(seed).tolist(), k])
        sampler = emcee.EnsembleSampler(num_walkers, dim, evaluate, vectorize=True)
        sampler.random_state = np.random.RandomState(np.random.MT19937(seq.spawn(1)[0])).get_state()
        sampler.run_mcmc(x[k * num_walkers : (k + 1) * num_walkers], num_steps)
        chains.append(sampler.get_chain())
        acceptance.append(sampler.acceptance_fraction)
    return {
        "chains": np.stack(chains),
        "acceptance": np.stack(acceptance),
        "wall_s": time.perf_counter() - t0,
    }


def _burned(chains: np.ndarray) -> tuple[np.ndarray, int, int, np.ndarray]:
    """Burn-in and thinning of full ``(E, steps, W, dim)`` chains by the ensemble module's rule.

    Returns ``(draws (E, kept · W, dim), burn, thin, τ pooled over ensembles)``; draws are
    step-major, walker-minor as in :class:`~bayes_gpdm.inference.EnsembleResult`.
    """
    E, steps, W, dim = chains.shape
    pooled = np.concatenate(list(chains), axis=1)  # (steps, E · W, dim)
    tau = autocorr_time(pooled)
    burn, thin = burn_thin(tau, steps)
    kept = chains[:, burn + thin - 1 :: thin]  # emcee's get_chain(discard=burn, thin=thin)
    return kept.reshape(E, -1, dim), burn, thin, tau


def _sampler_row(diag: dict, *, wall_s, cpu_s, compile_s, ess_tau, steps, walkers, **rest) -> dict:
    """One sampler's row of the hyperparameter table (``rest``: ``burn``, ``thin``, ...)."""
    return {
        **_rate(diag, wall_s, ess_tau),
        **diag,
        "min_ess_tau": ess_tau,
        "cpu_s": cpu_s,
        "ess_per_cpu_s": diag["min_bulk_ess"] / cpu_s,
        "wall_s": wall_s,
        "compile_s": compile_s,
        "steps": steps,
        "walkers": walkers,
        "ensembles": NUM_ENSEMBLES,
        **rest,
        "s_per_walker_step": wall_s / (steps * NUM_ENSEMBLES * walkers),
    }


def _jax_emcee(X, Y, priors, theta_map, *, steps: int, seed: int):
    """:func:`~bayes_gpdm.inference.sample_gpdm` for exactly ``steps`` steps, compiled first.

    Returns ``(result, row)``.
    """
    from ..inference import sample_gpdm

    def run(num_steps, num_ensembles=NUM_ENSEMBLES):
        return sample_gpdm(
            [(X, Y)],
            seed=seed,
            priors=priors,
            theta_map=theta_map,
            max_steps=num_steps,
            check_every=num_steps,  # one chunk of exactly num_steps: the rule never stops it
            num_ensembles=num_ensembles,
            warn=False,
            inducing=None,  # the exact GP at every size, as the baselines
        )

    # compile (one ensemble, one step); the timed run below reuses the cached executables
    compile_s = run(1, num_ensembles=1).compile_time
    cpu0 = time.process_time()
    res = run(steps)
    row = _sampler_row(
        chain_diagnostics(res.chains, res.names, res.num_walkers),
        wall_s=res.wall_time,
        cpu_s=time.process_time() - cpu0,
        compile_s=compile_s,
        ess_tau=float(np.min(res.ess_tau)),
        steps=res.num_steps,
        walkers=res.num_walkers,
        burn=res.burn,
        thin=res.thin,
        acceptance=float(np.mean(res.acceptance)),
    )
    return res, row


def _jax_emcee_rule(X, Y, priors, theta_map, *, seed: int, max_steps: int | None):
    """:func:`~bayes_gpdm.inference.sample_gpdm` at its defaults, its stopping rule deciding the
    length (compiled already by :func:`_jax_emcee`): the time to a result; its row.
    """
    from ..inference import sample_gpdm, summarize

    cpu0 = time.process_time()
    kw = {} if max_steps is None else {"max_steps": max_steps}
    res = sample_gpdm(
        [(X, Y)], seed=seed, priors=priors, theta_map=theta_map, warn=False, inducing=None, **kw
    )
    row = _sampler_row(
        chain_diagnostics(res.chains, res.names, res.num_walkers),
        wall_s=res.wall_time,
        cpu_s=time.process_time() - cpu0,
        compile_s=res.compile_time,
        ess_tau=float(np.min(res.ess_tau)),
        steps=res.num_steps,
        walkers=res.num_walkers,
        burn=res.burn,
        thin=res.thin,
        acceptance=float(np.mean(res.acceptance)),
        converged=bool(res.converged),
        warnings=summarize(res).warnings,
    )
    return row


def _vmap_emcee(X, Y, priors, names, x_map, *, walkers: int, steps: int, seed: int):
    """:func:`run_vmap_emcee` on the batched JAX log density, burned and thinned alike; its row."""
    from ..inference import gpdm_log_posterior
    from ..inference.ensemble import as_data, batched_log_density, evaluate_walkers

    leaves, treedef = jax.tree_util.tree_flatten({n: jnp.zeros(()) for n in names})
    batched = batched_log_density(gpdm_log_posterior, treedef, tuple(x.shape for x in leaves))
    args = jax.tree_util.tree_map(jnp.asarray, (as_data([(X, Y)]), priors, {}, DEFAULT_JITTER))

    def evaluate(rows):
        return evaluate_walkers(batched, rows, args)

    tc = time.perf_counter()
    for rows in (NUM_ENSEMBLES * walkers, walkers, walkers // 2):  # every batch shape it uses
        evaluate(np.tile(x_map, (rows, 1)))
    compile_s = time.perf_counter() - tc
    cpu0 = time.process_time()
    run = run_vmap_emcee(evaluate, x_map, num_walkers=walkers, num_steps=steps, seed=seed)
    cpu_s = time.process_time() - cpu0
    draws, burn, thin, tau = _burned(run["chains"])
    return _sampler_row(
        chain_diagnostics(draws, names, walkers),
        wall_s=run["wall_s"],
        cpu_s=cpu_s,
        compile_s=compile_s,
        ess_tau=float(np.min(NUM_ENSEMBLES * walkers * (steps - burn) / tau)),
        steps=steps,
        walkers=walkers,
        burn=burn,
        thin=thin,
        acceptance=float(np.mean(run["acceptance"])),
    )


def _numpy_emcee(baseline: NumpyGPDMPosterior, x_map, *, walkers: int, steps: int, seed: int):
    """:func:`run_numpy_emcee` on the baseline, burned and thinned as the JAX run; its row."""
    cpu0 = time.process_time()
    run = run_numpy_emcee(baseline, x_map, num_walkers=walkers, num_steps=steps, seed=seed)
    cpu_s = time.process_time() - cpu0
    draws, burn, thin, tau = _burned(run["chains"])
    return _sampler_row(
        chain_diagnostics(draws, baseline.names, walkers),
        wall_s=run["wall_s"],
        cpu_s=cpu_s,
        compile_s=0.0,
        ess_tau=float(np.min(NUM_ENSEMBLES * walkers * (steps - burn) / tau)),
        steps=steps,
        walkers=walkers,
        burn=burn,
        thin=thin,
        acceptance=float(np.mean(run["acceptance"])),
    )


def _per_eval_times(X, Y, priors, theta_map, baseline, *, walkers: int, min_time_s: float):
    """Seconds per evaluation outside the samplers: JAX per call, numpy per walker.

    The JAX call is the one emcee makes (:func:`~bayes_gpdm.inference.ensemble.
    batched_log_density` of :func:`~bayes_gpdm.inference.gpdm_log_posterior`), half the walkers
    of every ensemble.
    """
    from ..inference import gpdm_log_posterior
    from ..inference.ensemble import as_data, batched_log_density, evaluate_walkers

    leaves, treedef = jax.tree_util.tree_flatten({n: jnp.zeros(()) for n in baseline.names})
    batched = batched_log_density(gpdm_log_posterior, treedef, tuple(x.shape for x in leaves))
    args = jax.tree_util.tree_map(jnp.asarray, (as_data([(X, Y)]), priors, {}, DEFAULT_JITTER))
    x_map = np.array([float(theta_map[n]) for n in baseline.names])
    batch = np.tile(x_map, (NUM_ENSEMBLES * walkers // 2, 1))
    t_batch = time_per_call(lambda: evaluate_walkers(batched, batch, args), min_time_s=min_time_s)
    return {
        "jax_batch_call": t_batch,
        "jax_batch_size": int(batch.shape[0]),
        "jax_per_walker": t_batch / batch.shape[0],
        "numpy_per_walker": time_per_call(lambda: baseline(x_map), min_time_s=min_time_s),
    }


def hyperparameter_benchmark(
    problem: Problem, settings: SizeSettings, *, seed: int, log: Callable[[str], None]
) -> dict[str, Any]:
    """JAX emcee against numpy emcee on ``p(θ | Z)``, and per-evaluation times of both."""
    from ..inference import map_hyperparameters

    X, Y = problem.X, problem.Y
    priors = default_priors(X, Y)
    log("hyperparameter MAP")
    theta_map = map_hyperparameters([(X, Y)], priors, max_iter=settings.map_max_iter)
    steps = settings.hyper_steps
    log(f"hyperparameters: JAX emcee, {steps} steps x {NUM_ENSEMBLES} ensembles")
    res, jax_row = _jax_emcee(X, Y, priors, theta_map, steps=steps, seed=seed)
    names, walkers = res.names, res.num_walkers
    baseline = NumpyGPDMPosterior(X, Y, priors, names=names)
    x_map = np.array([float(theta_map[n]) for n in names])
    log(f"hyperparameters: numpy emcee, {steps} steps x {NUM_ENSEMBLES} ensembles")
    np_row = _numpy_emcee(baseline, x_map, walkers=walkers, steps=steps, seed=seed)
    log(f"hyperparameters: plain emcee + jax vmap, {steps} steps x {NUM_ENSEMBLES} ensembles")
    vmap_row = _vmap_emcee(X, Y, priors, names, x_map, walkers=VMAP_WALKERS, steps=steps, seed=seed)
    log("hyperparameters: JAX emcee to its stopping rule (time to result)")
    rule_row = _jax_emcee_rule(
        X, Y, priors, theta_map, seed=seed, max_steps=settings.rule_max_steps
    )
    sd = np.array([np_row["posterior_sd"][n] for n in names])
    diff = np.array([jax_row["posterior_mean"][n] - np_row["posterior_mean"][n] for n in names])
    log("per-evaluation timings (hyperparameters)")
    per_eval = _per_eval_times(
        X, Y, priors, theta_map, baseline, walkers=walkers, min_time_s=settings.eval_min_time_s
    )
    jax_rate, np_rate = jax_row["ess_per_s"], np_row["ess_per_s"]
    vmap_rate = vmap_row["ess_per_s"]
    return {
        "jax_emcee": jax_row,
        "numpy_emcee": np_row,
        "vmap_emcee": vmap_row,
        "jax_emcee_rule": rule_row,
        "ratio_to_baseline": jax_rate / np_rate if jax_rate and np_rate else None,
        "ratio_to_vmap": jax_rate / vmap_rate if jax_rate and vmap_rate else None,
        "time_to_ess_target_s": {
            "jax_emcee_rule": rule_row["wall_s"],
            **{
                k: ESS_MIN / r["ess_per_s"] if r["ess_per_s"] else None
                for k, r in (
                    ("jax_emcee", jax_row),
                    ("numpy_emcee", np_row),
                    ("vmap_emcee", vmap_row),
                )
            },
        },
        "wall_ratio": np_row["wall_s"] / jax_row["wall_s"],
        "cpu_ratio": np_row["cpu_s"] / jax_row["cpu_s"],
        "max_mean_difference_in_sd": float(np.max(np.abs(diff) / sd)),
        "theta_map": {n: float(theta_map[n]) for n in names},
        "per_eval_s": per_eval,
    }


def latent_benchmark(
    problem: Problem, settings: SizeSettings, *, seed: int, log: Callable[[str], None]
) -> dict[str, Any]:
    """Cost of ``value_and_grad`` of the latent posterior; NUTS and emcee where configured."""
    ld, p0 = pooled_latent_logdensity(problem.poses, problem.lmap, problem.cyclic)
    x0, unravel = ravel_pytree(p0)
    dim = int(x0.size)
    value_and_grad = jax.jit(jax.value_and_grad(lambda x: ld(unravel(x))))
    log(f"latent: value_and_grad timing (dim {dim})")
    tc = time.perf_counter()
    jax.block_until_ready(value_and_grad(x0))
    compile_s = time.perf_counter() - tc
    t_vg = time_per_call(
        lambda: jax.block_until_ready(value_and_grad(x0)), min_time_s=settings.eval_min_time_s
    )
    out: dict[str, Any] = {
        "dim": dim,
        "value_and_grad_s": t_vg,
        "value_and_grad_compile_s": compile_s,
    }
    needs_start = settings.nuts_warmup is not None or settings.latent_emcee_steps is not None
    start = p0
    if needs_start:
        log("latent MAP (start of the samplers)")
        mp = latent_map_point(ld, p0, max_iter=settings.latent_map_max_iter)
        start = mp.position
        out["map"] = {"log_density": mp.log_density, "nit": mp.nit, "success": mp.success}

    if settings.nuts_warmup is not None:
        warmup, samples = settings.nuts_warmup, settings.nuts_samples
        log(f"latent: NUTS, {NUM_CHAINS} chains x ({warmup} warmup + {samples} draws)")
        post = sample_latent_posterior(
            ld,
            start,
            key=jax.random.key(seed),
            num_chains=NUM_CHAINS,
            num_warmup=warmup,
            num_samples=samples,
        )
        wall = post.wall_time_s - post.compile_time_s
        diag = _idata_diagnostics(post.to_inference_data())
        out["nuts"] = {
            "run": True,
            **_rate(diag, wall),
            **diag,
            "wall_s": wall,
            "compile_s": post.compile_time_s,
            "chains": NUM_CHAINS,
            "warmup": warmup,
            "samples": samples,
            "mean_leapfrog_steps": float(np.mean(post.stats.mean_num_steps)),
            "divergences": int(np.sum(post.stats.num_divergent)),
            "note": "wall time covers warmup and sampling (compilation excluded)",
        }
    else:
        out["nuts"] = {"run": False, "note": "too expensive here: the cost per gradient only"}

    if settings.latent_emcee_steps is not None:
        from ..inference import sample_hyperparameters

        steps = settings.latent_emcee_steps
        walkers = 2 * dim + (2 * dim) % 2
        log(f"latent: emcee with the JAX log density, {walkers} walkers x {steps} steps")
        res = sample_hyperparameters(
            ld,
            theta_map=start,
            seed=seed,
            num_walkers=walkers,
            num_ensembles=NUM_ENSEMBLES,
            max_steps=steps,
            check_every=steps,
            warn=False,
        )
        diag = chain_diagnostics(res.chains, res.names, res.num_walkers)
        diag.pop("posterior_mean"), diag.pop("posterior_sd")
        out["emcee_jax"] = {
            "run": True,
            **_rate(diag, res.wall_time, float(np.min(res.ess_tau))),
            **diag,
            "wall_s": res.wall_time,
            "compile_s": res.compile_time,
            "steps": steps,
            "walkers": walkers,
            "ensembles": NUM_ENSEMBLES,
            "acceptance": float(np.mean(res.acceptance)),
        }
    else:
        out["emcee_jax"] = {"run": False}
    return out


def log_log_slope(n: Sequence[float], t: Sequence[float]) -> float | None:
    """Least-squares slope of ``log t`` against ``log n`` (``None`` with fewer than 2 points)."""
    n, t = np.asarray(n, dtype=float), np.asarray(t, dtype=float)
    ok = np.isfinite(n) & np.isfinite(t) & (n > 0) & (t > 0)
    if ok.sum() < 2:
        return None
    return float(np.polyfit(np.log(n[ok]), np.log(t[ok]), 1)[0])


def _scaling(sizes: Mapping[str, dict]) -> dict[str, Any]:
    names = list(sizes)
    n = [sizes[s]["num_transitions"] for s in names]
    series = {
        key: [sizes[s]["per_eval_s"].get(key) for s in names]
        for key in ("jax_per_walker", "numpy_per_walker", "latent_value_and_grad")
    }
    slopes = {k: log_log_slope(n, v) for k, v in series.items()}
    order = np.argsort(n)[-2:]
    last_two = {
        k: log_log_slope([n[i] for i in order], [v[i] for i in order]) for k, v in series.items()
    }
    finite = [s for s in last_two.values() if s is not None]
    return {
        "sizes": names,
        "num_transitions": n,
        "per_eval_s": series,
        "slope_all_sizes": slopes,
        "slope_two_largest": last_two,
        "cholesky_nominal": CHOLESKY_EXPONENT,
        "no_faster_than_cholesky": (
            bool(all(s <= CHOLESKY_EXPONENT + 0.25 for s in finite)) if finite else None
        ),
        "note": "slope of log(time per evaluation) against log N; small sizes are dominated "
        "by per-call overhead, so the slope between the two largest sizes is the closer "
        "estimate of the asymptotic exponent (0.25 allowed for timing noise)",
    }


# ----------------------------------------------------------------------------------------------
# the benchmark
# ----------------------------------------------------------------------------------------------


@contextlib.contextmanager
def _blas_limit(threads: int | None):
    """Limit BLAS threads with threadpoolctl (if installed); yields what was applied."""
    if threads is None:
        yield None
        return
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - optional dependency
        yield "threadpoolctl not installed: BLAS threads not limited"
        return
    with threadpool_limits(limits=threads):
        yield threads


def _load_average() -> list[float] | None:
    return list(os.getloadavg()) if hasattr(os, "getloadavg") else None


def _machine() -> dict[str, Any]:
    import scipy

    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        affinity = None
    model = None
    with contextlib.suppress(OSError):
        with open("/proc/cpuinfo") as f:
            model = next((ln.split(":", 1)[1].strip() for ln in f if "model name" in ln), None)
    versions = {"python": platform.python_version(), "numpy": np.__version__}
    versions |= {"scipy": scipy.__version__, "jax": jax.__version__, "emcee": emcee.__version__}
    for mod in ("jaxlib", "blackjax", "arviz"):
        with contextlib.suppress(Exception):
            versions[mod] = __import__(mod).__version__
    return {
        "cpu_count": os.cpu_count(),
        "cpus_available": affinity,
        "cpu_model": model,
        "platform": platform.platform(),
        "jax_backend": jax.default_backend(),
        "jax_devices": [str(d) for d in jax.devices()],
        "versions": versions,
        "load_average_start": _load_average(),
    }


def run_speed_benchmark(
    *,
    quick: bool,
    seed: int,
    progress: bool,
    _sizes: Sequence[str] | None = None,
    _settings: Mapping[str, SizeSettings] | None = None,
    _blas_threads: int | None = BLAS_THREADS,
    _simulation: tuple[int, int] | None = None,
) -> dict[str, Any]:
    """Run the speed benchmark (see the module docstring); a JSON-ready dict.

    Args:
        quick: the walk only, shorter runs (:data:`QUICK_SETTINGS`) instead of
            :data:`FULL_SETTINGS`.
        seed: seed of every sampler (emcee ensembles ``[seed, k]``, NUTS ``key(seed)``).
        progress: one line per stage on stderr.
        _sizes: sizes to run (testing knob; default all of the chosen settings).
        _settings: settings per size (testing knob).
        _blas_threads: BLAS thread limit (testing knob; default :data:`BLAS_THREADS`).
        _simulation: ``(num_draws, num_steps)`` of the simulation benchmark (testing knob;
            default :data:`QUICK_SIMULATION` or :data:`FULL_SIMULATION`; ``(0, 0)`` skips it).

    Returns:
        ``{"machine", "settings", "sizes": {size: {"num_transitions", "num_frames",
        "num_clips", "hyperparameters": {"jax_emcee", "numpy_emcee", "ratio_to_baseline",
        ...}, "latent": {...}, "per_eval_s": {...}}}, "scaling", "simulation", "target"}``
        (``simulation``: :func:`~bayes_gpdm.bench.simulation.simulation_benchmark` on the walk,
        pathwise against exact consistent simulation); non-finite numbers are ``None``.
    """
    require_float64()
    table = dict(_settings or (QUICK_SETTINGS if quick else FULL_SETTINGS))
    sizes = list(_sizes or table)
    unknown = [s for s in sizes if s not in SIZES or s not in table]
    if unknown:
        raise BayesGPDMError(f"unknown or unconfigured sizes {unknown}; expected {list(table)}")
    t_start = time.perf_counter()

    def log(message: str) -> None:
        if progress:
            print(f"[bench speed {time.perf_counter() - t_start:7.1f}s] {message}", file=sys.stderr)

    machine = _machine()
    out_sizes: dict[str, Any] = {}
    with _blas_limit(_blas_threads) as applied:
        machine["blas_threads"] = applied
        for size in sizes:
            settings = table[size]
            log(f"== {size}: loading clips")
            load = _load_average()
            problem = load_problem(size_clips(size))
            hyper = hyperparameter_benchmark(problem, settings, seed=seed, log=log)
            latent = latent_benchmark(problem, settings, seed=seed, log=log)
            per_eval = hyper.pop("per_eval_s")
            per_eval["latent_value_and_grad"] = latent["value_and_grad_s"]
            out_sizes[size] = {
                "num_transitions": problem.num_transitions,
                "num_frames": problem.num_frames,
                "num_clips": len(problem.clips),
                "load_average_start": load,
                "hyperparameters": hyper,
                "latent": latent,
                "per_eval_s": per_eval,
            }
            log(f"{size}: ratio to baseline {fmt(hyper['ratio_to_baseline'])}")
        draws, steps = _simulation or (QUICK_SIMULATION if quick else FULL_SIMULATION)
        simulation = None
        if draws > 0:
            log(f"== consistent simulation: {draws} draws x {steps} steps per model")
            simulation = simulation_benchmark(
                "walk", num_draws=draws, num_steps=steps, seed=seed, log=log
            )
    machine["load_average_end"] = _load_average()
    walk_ratio = out_sizes.get("walk", {}).get("hyperparameters", {}).get("ratio_to_baseline")
    result = {
        "machine": machine,
        "settings": {
            "quick": bool(quick),
            "seed": int(seed),
            "num_ensembles": NUM_ENSEMBLES,
            "nuts_chains": NUM_CHAINS,
            "latent_dim": LATENT_DIM,
            "ess_reliable_at_least": ESS_RELIABLE,
            "sizes": {s: asdict(table[s]) for s in sizes},
            "total_wall_s": time.perf_counter() - t_start,
        },
        "sizes": out_sizes,
        "scaling": _scaling(out_sizes),
        "simulation": simulation,
        "target": {
            "walk_ratio_at_least": TARGET_WALK_RATIO,
            "walk_ratio": walk_ratio,
            "met": bool(walk_ratio is not None and walk_ratio >= TARGET_WALK_RATIO),
        },
    }
    return _jsonable(result)


# ----------------------------------------------------------------------------------------------
# output
# ----------------------------------------------------------------------------------------------


def _sampler_cells(row: Mapping[str, Any], rhat_width: int) -> str:
    """Min ESS (``*``: not reliable), R-hat, wall and compile seconds, ESS/s of a sampler row."""
    flag = "" if row.get("ess_reliable") else "*"
    return (
        f"{fmt(row['min_bulk_ess'], '.0f') + flag:>8} {fmt(row['max_rhat'], '.3f'):>{rhat_width}} "
        f"{fmt(row['wall_s'], '.2f'):>8} {fmt(row['compile_s'], '.1f'):>7} "
        f"{fmt(row['ess_per_s'], '.4g'):>9}"
    )


def format_table(result: Mapping[str, Any]) -> str:
    """A plain-text report of :func:`run_speed_benchmark`'s result: one row per size and sampler."""
    lines = []
    m = result.get("machine", {})
    lines.append(
        f"machine: {m.get('cpus_available')} CPUs ({m.get('cpu_model')}), jax "
        f"{m.get('versions', {}).get('jax')} on {m.get('jax_backend')}, BLAS threads "
        f"{m.get('blas_threads')}, load {fmt((m.get('load_average_start') or [None])[0])}"
    )
    lines.append("")
    lines.append("hyperparameter posterior p(θ | Z), emcee (jax and numpy: the same chains)")
    head = (
        f"{'size':<10} {'N':>5} {'sampler':<12} {'steps':>6} {'walk.':>5} {'min ESS':>8} "
        f"{'R-hat':>6} {'wall s':>8} {'comp. s':>7} {'ESS/s':>9} {'ratio':>7}"
    )
    lines += header(head)
    for size, r in result["sizes"].items():
        h = r["hyperparameters"]
        labels = (
            ("jax_emcee", "jax"),
            ("numpy_emcee", "numpy"),
            ("vmap_emcee", "emcee+vmap"),
            ("jax_emcee_rule", "jax (rule)"),
        )
        for key, label in labels:
            if key not in h:
                continue
            row = h[key]
            ratio = fmt(h.get("ratio_to_baseline"), ".1f") + "x" if key == "jax_emcee" else ""
            lines.append(
                f"{size if key == 'jax_emcee' else '':<10} "
                f"{r['num_transitions'] if key == 'jax_emcee' else '':>5} {label:<12} "
                f"{row['steps']:>6} {row['walkers']:>5} {_sampler_cells(row, 6)} {ratio:>7}"
            )
    lines.append(f"  * ESS < {ESS_RELIABLE:.0f}: not a trustworthy estimate")
    lines.append(
        "  jax (rule): sample_gpdm at its defaults, stopped by its rule (R-hat, ESS, τ): the "
        "time to a result"
    )
    for size, r in result["sizes"].items():
        times = r["hyperparameters"].get("time_to_ess_target_s", {})
        if times:
            lines.append(
                f"  time to ESS {ESS_MIN:.0f} on {size} (s; fixed runs: at their ESS/s): "
                + ", ".join(f"{k} {fmt(v, '.3g')}" for k, v in times.items())
            )
    lines.append("")
    lines.append("latent posterior p(X, θ, log σ_q² | Q)")
    head = (
        f"{'size':<10} {'dim':>6} {'v&g ms':>9} {'sampler':<10} {'min ESS':>8} {'R-hat':>7} "
        f"{'wall s':>8} {'comp. s':>7} {'ESS/s':>9}"
    )
    lines += header(head)
    for size, r in result["sizes"].items():
        lat = r["latent"]
        first = True
        for key in ("nuts", "emcee_jax"):
            row = lat.get(key, {})
            if not row.get("run"):
                if key == "nuts":
                    lines.append(
                        f"{size:<10} {lat['dim']:>6} "
                        f"{fmt(lat['value_and_grad_s'] * 1e3, '.3g'):>9} "
                        f"{'nuts':<10} {'not run':>8}"
                    )
                    first = False
                continue
            lines.append(
                f"{size if first else '':<10} {lat['dim'] if first else '':>6} "
                f"{fmt(lat['value_and_grad_s'] * 1e3, '.3g') if first else '':>9} "
                f"{key.replace('_jax', '(jax)'):<10} {_sampler_cells(row, 7)}"
            )
            first = False
    lines.append("")
    lines.append("cost per evaluation (s) against N transitions")
    head = f"{'size':<10} {'N':>5} {'jax/walker':>11} {'numpy/walker':>13} {'latent v&g':>11}"
    lines += header(head)
    for size, r in result["sizes"].items():
        p = r["per_eval_s"]
        lines.append(
            f"{size:<10} {r['num_transitions']:>5} {fmt(p.get('jax_per_walker')):>11} "
            f"{fmt(p.get('numpy_per_walker')):>13} {fmt(p.get('latent_value_and_grad')):>11}"
        )
    sc = result.get("scaling", {})
    for key in ("slope_all_sizes", "slope_two_largest"):
        s = sc.get(key, {})
        lines.append(
            f"log-log slope ({key.removeprefix('slope_').replace('_', ' ')}): "
            + ", ".join(f"{k} {fmt(v, '.2f')}" for k, v in s.items())
            + f"  (Cholesky: {fmt(sc.get('cholesky_nominal'), '.0f')})"
        )
    if result.get("simulation"):
        lines.append("")
        lines.append(format_simulation(result["simulation"]))
    t = result.get("target", {})
    lines.append(
        f"target: ratio on the walk >= {fmt(t.get('walk_ratio_at_least'), '.0f')}x: "
        f"{fmt(t.get('walk_ratio'), '.1f')}x, met {fmt(t.get('met'))}"
    )
    return "\n".join(lines)


def cmd_speed(args) -> int:
    """Handler of ``bayes-gpdm bench speed``."""
    result = run_speed_benchmark(quick=args.quick, seed=args.seed, progress=not args.no_progress)
    if args.out:
        write_json_atomic(result, args.out)
    show(result, as_json=args.json, table=format_table)
    return 0


def add_parser(subparsers):
    """Register ``speed`` on the ``bench`` subparsers.

    Options ``--quick``, ``--json``, ``--out FILE``, ``--seed N`` and ``--no-progress``; sets
    ``func`` to :func:`cmd_speed`.
    """
    p = subparsers.add_parser(
        "speed",
        help="ESS per second of the samplers against a numpy/scipy + emcee baseline",
        description=(__doc__ or "").split("\n\n")[0],
    )
    p.add_argument("--quick", action="store_true", help="the walk only, short runs (~1 min)")
    p.add_argument("--json", action="store_true", help="print the result as JSON on stdout")
    p.add_argument("--out", metavar="FILE", help="also write the JSON to FILE (atomically)")
    p.add_argument(
        "--seed",
        type=int,
        default=DEFAULT_SEED,
        help=f"seed of every sampler (default {DEFAULT_SEED})",
    )
    p.add_argument("--no-progress", action="store_true", help="no stage lines on stderr")
    p.set_defaults(func=cmd_speed)
    return p
