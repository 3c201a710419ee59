r"""Uncertainty benchmark: sampler calibration, predictive calibration, held-out scores, history.

``bayes-gpdm bench uncertainty [--quick] [--json] [--out FILE] [--history FILE]
[--baseline FILE] [--write-baseline FILE] [--seed N]`` writes one JSON record and exits with 1
when a gate fails (CI turns red), 0 otherwise. Both models run in every part: the
**unswitched** GPDM (one GP) and the **switched** GPDM (one GP per contact state with a shared
θ; a rollout's state is the GP classifier's argmax, and a held-out one-step prediction is the
mixture over the states weighed by the classifier's probabilities).

1. **Simulation-based calibration** (Talts et al. 2018) of the emcee samplers, the design of
   ``tests/test_sbc.py`` parameterised by size: for ``r = 1..R`` draw
   ``θ* ~ p(θ)`` (two free log hyperparameters, RBF and noise variance; lengthscale and
   linear variance fixed), inputs ``X`` iid ``N(0, 1)`` (latent dimension 1) and targets
   ``Y[:, j] ~ N(0, K_θ*(X) + jitter I)``, sample ``p(θ | data)`` with the library front end
   as a user calls it (MAP start, one ensemble, emcee's burn-in and thinning) and record the
   rank of ``θ*_j`` among ``L`` spread-out draws. Samplers: ``unswitched``
   (:func:`~bayes_gpdm.inference.sample_gpdm`, one transition set) and ``switched``
   (:func:`~bayes_gpdm.inference.sample_switched` with shared θ over two states, each state
   its own simulated set). Under an exact sampler the ranks are uniform on ``0..L``; the test
   is a chi-square over ``B`` equal bins, one p-value per sampler and hyperparameter.
   **Gate** ``sbc_uniformity``: no p-value below ``α / m`` (Bonferroni over the ``m`` tests,
   family-wise level ``α`` = :data:`FAMILY_ALPHA`). **Gate** ``sbc_power`` (negative
   control): the same draws shrunk by :data:`SBC_SHRINK` about their mean (an overconfident
   posterior) must be rejected by every test.

2. **Predictive calibration on simulated data** (the model is correct, so coverage must be
   nominal). The walk's fitted model generates the data: per replicate ``r``, ``θ*`` is a
   draw of the walk posterior ``p(θ | Z_walk)`` and a trajectory of
   ``T_train + T_test`` transitions is simulated from the GP **conditioned on the walk**
   (function-consistent, :func:`~bayes_gpdm.predictive.simulate.simulate`) from a random
   walk frame. Inference is then exact Bayes for that generative process:
   ``p(θ | Z_walk, Z_train) ∝ p(θ) p(Z_walk, Z_train | θ)`` (one GP over the walk's and the
   simulated training transitions; per state for the switched model, shared θ), sampled with
   emcee (:func:`~bayes_gpdm.inference.sample_hyperparameters`, the driver every front end
   uses, on the block-diagonal form :func:`block_log_posterior`, so every replicate has the
   same shapes and compiles once). Each test transition ``j`` is predicted from everything
   observed before it (the prequential predictive, calibrated by construction):

   * one step: ``p(z_{j+1} | past) = Σ_m w_mj N(μ_mj, σ²_mj I)`` over ``M`` posterior draws,
     ``μ, σ²`` the GP conditionals of :func:`prequential` (one Cholesky of the Gram matrix of
     training and test rows in time order: row ``i`` given rows ``< i`` has variance ``L_ii²``
     and mean ``y_i - L_ii (L⁻¹ y)_i``), and ``w_mj ∝ Π_{i<j} p(y_i | past_i, θ_m)`` the
     importance weights that turn ``p(θ | train)`` into ``p(θ | train, test_{<j})``;
   * ``k`` steps: ``P`` paths per draw (draws resampled by ``w``) simulated ``k - 1`` steps
     from ``z_j``, conditioned on the training and the earlier test rows (later rows are
     *parked* in an extra state that no input ever takes, so every start has the same
     shapes), and the Rao-Blackwellised mixture over paths of the last step's Gaussian
     ``N(μ, σ²)`` given the path (:func:`horizon_components`).

   Coverage of the central 50 / 80 / 95 % intervals is read from the mixture's PIT,
   ``u = Σ_c w_c Φ((y - μ_c)/σ_c)``: ``y`` lies in the central ``level`` interval iff
   ``|u - 1/2| <= level/2`` (exact for the mixture, no ensemble-quantile error).
   **Gate** ``coverage_<model>_<horizon>_<level>``: ``|coverage - level| <= z √(p(1-p)/n_eff)``
   (:func:`~bayes_gpdm.metrics.scoring.coverage_tolerance`) with
   ``z = Φ⁻¹(1 - α / (2 G))`` (Bonferroni over the ``G`` coverage gates) and
   ``n_eff = n / deff``: ``n`` the scored coordinates, ``deff >= 1`` the design effect of the
   inside/outside indicator (:func:`~bayes_gpdm.metrics.calibration.effective_sample_size`:
   its autocovariance across time up to lag ``k + 1`` and across the latent coordinates of one
   step, centred on the nominal ``p`` as under the null, pooled over independent replicates).
   Overlapping ``k``-step windows and coordinates of one step are correlated; the design
   effect pays for it.

3. **Held-out real clips**: train on the bundled ``walk`` (latent map, both models, posterior
   draws of θ from emcee, the ML or default-θ classifier) and predict the five ``walker/*``
   clips' latents one step and ``k`` steps ahead from every frame (from the walk's GP only;
   these clips are not conditioned on), and their foot heights. Foot **height** (world y) is
   scored because it depends on the pose alone: the decoded root height and joint angles,
   not the planar origin or heading that a ``k``-step prediction would otherwise have to
   integrate from the held-out clip's own past. The truth is the clip's own forward
   kinematics (latent reconstruction error included: it is part of the model). Scores:
   coverage (PIT for latents; ensemble quantiles of
   :func:`~bayes_gpdm.metrics.scoring.coverage` for feet), fair CRPS
   (:func:`~bayes_gpdm.metrics.scoring.crps_ensemble` on an ensemble drawn from the
   mixture), NLPD per transition (``-log`` of the Gaussian mixture, nats; the latent
   dimensions of one transition form one observation) and sharpness (mean central interval
   width of the ensemble). Real data need not be calibrated: no coverage gate. **Gate**
   ``regression_<score>``: CRPS and NLPD (latents, both horizons) and foot-height CRPS must
   not exceed the committed baseline (:data:`BASELINE_PATH`) by more than
   ``max(Z_REG · √(sd_new² + sd_base²), REL_TOL · |baseline|)``
   (:func:`~bayes_gpdm.metrics.calibration.regression_gate`) with ``sd`` the Monte Carlo sd
   of the score from :data:`MC_GROUPS` disjoint groups of posterior draws
   (``sd(group scores) / √G``, :func:`~bayes_gpdm.metrics.calibration.group_mc_sd`): a rerun
   with other random numbers lands within ``3 √2 sd`` with probability ≈ 0.997, and the
   relative floor absorbs platform rounding. A baseline of other settings is not compared
   (the gate reports ``skipped``).

4. **Samplers**: max R-hat, min bulk ESS and ESS per second (compilation excluded) of the walk
   posteriors of both models and of the simulated-data replicates.

The record (:func:`run_uncertainty_benchmark`) holds ``version``, ``commit``, ``date``,
``settings``, ``sbc``, ``simulated``, ``heldout``, ``samplers``, ``gates`` (each
``{"passed", "value", "threshold", ...}``) and ``passed``. ``--history FILE`` appends it to a
JSON Lines history (atomically: the whole new file to a temporary, then a rename);
``scripts/plot_bench_history.py`` plots the gated scores over runs.

The statistics are :mod:`bayes_gpdm.metrics.calibration`'s. Every random number comes from a
named stream of :class:`~bayes_gpdm.experiment.streams.Streams` (``--seed``): ``bench/sbc``
(model, replicate) for SBC data and ``bench/sbc/emcee`` for its posteriors,
``emcee/unswitched`` and ``emcee/switched`` for the walk posteriors (as the experiment's),
``bench/simulated`` and ``bench/simulated/emcee`` (model, replicate), and ``bench/heldout``
(model; JAX keys model and horizon).

The switched model's held-out one-step predictive integrates over the state of the (unlabelled)
held-out frame: ``Σ_s p(s | z_t) p(z_{t+1} | z_t, s)`` with the classifier's averaged
predictive probabilities, as the report's held-out density; its ``k``-step paths follow the
rollout rule (the mean-logit argmax at every step).

Not covered: the classifier's hyperparameter posterior (the switched model uses one
classifier) and NUTS (its compilation per SBC replicate does not fit the CI budget).
"""

from __future__ import annotations

import functools
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from scipy.special import logsumexp

from ..config import require_float64
from ..dynamics.gp import DEFAULT_JITTER
from ..dynamics.kernels import GPDM_PARAMS, gpdm_kernel
from ..dynamics.solver import factorize
from ..dynamics.theta import by_state
from ..errors import BayesGPDMError
from ..experiment import MODELS
from ..experiment.streams import Streams
from ..inference.priors import LogNormalPrior, log_prior
from ..metrics.calibration import (
    MixtureScores,
    bonferroni_z,
    coverage_gate,
    group_mc_sd,
    inside_from_pit,
    mixture_scores,
    rank_counts,
    rank_uniformity_pvalue,
    regression_gate,
    sbc_ranks,
    shrink_draws,
    spread_draws,
)
from ..metrics.scoring import DEFAULT_LEVELS, coverage, crps_ensemble, sharpness
from ..motion.deepmimic import WALK_CLIPS
from ..predictive.simulate import simulate
from ..predictive.transitions import TransitionSet, state_of, training_gram
from ..serialize import to_jsonable as _jsonable
from .table import fmt, show, write_file, write_json_atomic

#: Version of the record layout.
VERSION = 1
#: The models of every part.
#: Training clip of the real-data parts.
TRAIN_CLIP = "walk"
#: Held-out clips (same skeleton as the walk).
HELDOUT_CLIPS = tuple(c for c in WALK_CLIPS if c != TRAIN_CLIP)
#: Latent dimension of the PCA map.
LATENT_DIM = 3
#: Central interval levels.
LEVELS = tuple(float(v) for v in DEFAULT_LEVELS)
#: Family-wise level of the SBC tests and, separately, of the coverage gates.
FAMILY_ALPHA = 0.01
#: Shrink factor of the SBC negative control (draws pulled towards their mean).
SBC_SHRINK = 0.2  # 0.3 was rejected only at p ≈ 0.002 against 0.0025 at the quick size
#: Disjoint groups of posterior draws for the Monte Carlo sd of the held-out scores.
MC_GROUPS = 4
#: Fewest transitions a contact state needs for its own GP (as :class:`CompareSettings`).
MIN_TRANSITIONS = 4
#: Default ``--seed``.
DEFAULT_SEED = 0
#: The committed baseline and history (relative to the repository root).
BASELINE_PATH = "benchmarks/uncertainty_baseline.json"
HISTORY_PATH = "benchmarks/uncertainty_history.jsonl"

_SBC_PRIORS = {  # θ* is drawn in this order
    "log_rbf_variance": LogNormalPrior(0.0, 1.0),
    "log_noise_variance": LogNormalPrior(float(np.log(0.1)), 1.0),
}
_SBC_FIXED = {"log_lengthscale": 0.0, "log_linear_variance": float(np.log(0.2))}
_SBC_FREE = tuple(sorted(_SBC_PRIORS))  # ravel_pytree order of the sampled vector
_SBC_COLUMNS = 2
_SBC_JITTER = 1e-8


@dataclass(frozen=True)
class UncertaintySettings:
    """Sizes of one benchmark run.

    Attributes:
        name: ``"quick"`` or ``"full"`` (a baseline is only compared with the same name).
        sbc_replications: SBC replications ``R`` per sampler.
        sbc_transitions: simulated transitions per SBC data set (split over the states of the
            switched sampler).
        sbc_rank_draws: ``L`` posterior draws per rank (ranks ``0..L``).
        sbc_bins: chi-square bins (``(L + 1) / bins`` ranks each).
        sbc_max_steps: emcee steps per SBC posterior.
        sim_replications: simulated data sets per model.
        sim_train: simulated training transitions per replicate.
        sim_test: simulated test transitions per replicate.
        num_draws: posterior draws ``M`` of every predictive.
        paths_per_draw: ``P`` simulated paths per draw of the ``k``-step predictive.
        horizon: ``k`` of the ``k``-step predictive.
        ensemble_size: draws from each predictive mixture for CRPS, sharpness and feet.
        emcee_steps: steps per ensemble of the walk and replicate posteriors.
        emcee_ensembles: independent ensembles (R-hat chains) of those posteriors.
        fit_classifier: fit the classifier's θ by maximum likelihood (else its default θ).
    """

    name: str
    sbc_replications: int
    sbc_transitions: int
    sbc_rank_draws: int
    sbc_bins: int
    sbc_max_steps: int
    sim_replications: int
    sim_train: int
    sim_test: int
    num_draws: int
    paths_per_draw: int
    horizon: int
    ensemble_size: int
    emcee_steps: int
    emcee_ensembles: int
    fit_classifier: bool


#: The CI run (``--quick``).
QUICK = UncertaintySettings(
    name="quick",
    sbc_replications=30,
    sbc_transitions=16,
    sbc_rank_draws=19,
    sbc_bins=5,
    sbc_max_steps=400,
    sim_replications=3,
    sim_train=30,
    sim_test=30,
    num_draws=32,
    paths_per_draw=1,
    horizon=5,
    ensemble_size=128,
    emcee_steps=300,
    emcee_ensembles=2,
    fit_classifier=False,
)
#: The full run.
FULL = UncertaintySettings(
    name="full",
    sbc_replications=100,
    sbc_transitions=16,
    sbc_rank_draws=19,
    sbc_bins=5,
    sbc_max_steps=500,
    sim_replications=16,
    sim_train=40,
    sim_test=40,
    num_draws=64,
    paths_per_draw=4,
    horizon=5,
    ensemble_size=256,
    emcee_steps=1500,
    emcee_ensembles=4,
    fit_classifier=True,
)


# ----------------------------------------------------------------------------------------------
# GP pieces (pure JAX) and resampling
# ----------------------------------------------------------------------------------------------


def systematic_resample(log_weights, num: int, rng) -> np.ndarray:
    """``num`` indices drawn by systematic resampling with probabilities ``∝ exp(log_weights)``."""
    lw = np.asarray(log_weights, dtype=np.float64)
    w = np.exp(lw - logsumexp(lw))
    pos = (rng.random() + np.arange(num)) / num
    return np.minimum(np.searchsorted(np.cumsum(w), pos), lw.size - 1)


def prequential(theta_s, data: TransitionSet, jitter: float = DEFAULT_JITTER):
    """Each row's GP predictive given the rows before it, from one Cholesky factorisation.

    With ``K = L Lᵀ`` the block-diagonal Gram matrix of all rows (noise and jitter on the
    diagonal, :func:`~bayes_gpdm.predictive.transitions.training_gram`) and ``E = L⁻¹ Y``, row
    ``i`` given rows ``< i`` is ``N(μ_i, σ_i² I_d)`` with ``σ_i² = L_ii²`` and
    ``μ_i = y_i - L_ii E_i`` (``y_i = μ_i + L_ii E_i``, ``E_i ~ N(0, I)``); its log density is
    ``-1/2 Σ_c [log(2π σ_i²) + E_ic²]``; their sum is the block GP's log marginal likelihood
    (:func:`~bayes_gpdm.dynamics.gp.log_marginal_likelihood` per state). The factor is
    :func:`~bayes_gpdm.dynamics.solver.factorize`'s: where it fails every log density is
    ``-inf`` (no library function gives the per-row conditionals of one factorisation).

    Returns:
        ``(means (n, d), variances (n,), log_densities (n,))``.
    """
    solver = factorize(training_gram(theta_s, data, jitter))
    L, ok = solver.L, solver.ok
    E = solver.whiten(data.Y)
    dg = jnp.diagonal(L)
    var = dg**2
    mean = data.Y - dg[:, None] * E
    ll = -0.5 * (data.Y.shape[1] * jnp.log(2 * jnp.pi * var) + jnp.sum(E**2, axis=1))
    return mean, var, jnp.where(ok & jnp.isfinite(ll), ll, -jnp.inf)


def horizon_components(
    key,
    theta_s,
    X,
    Y,
    states,
    z0,
    y_obs,
    *,
    horizon: int,
    num_states: int,
    classify: Callable | None,
    cparams: Any,
    jitter: float = DEFAULT_JITTER,
):
    """One component of the ``k``-step predictive of ``y_obs = z_{t+k}`` from ``z0 = z_t``.

    Conditioning rows ``(X, Y, states)`` with ``num_states + 1`` states (the last one parks
    rows not to condition on: no input is ever assigned to it, so its block never meets the
    others). A path ``z_t .. z_{t+k-1}`` is simulated (function-consistent, process noise)
    from the GP given those rows; the component is the GP predictive of the next point given
    the rows and the path's ``k - 1`` transitions (:func:`prequential` of the last row), the
    Rao-Blackwellised last step. ``horizon = 1`` is the one-step predictive.

    Returns:
        ``(mean (d,), variance (), last point z_{t+k-1} (d,))``.
    """
    data = TransitionSet(X, Y, states, num_states + 1)
    if horizon > 1:
        path, pst = simulate(
            key, theta_s, data, z0, horizon, classify=classify, classifier_params=cparams,
            jitter=jitter,
        )  # fmt: skip
    else:
        path = z0[None]
        pst = state_of(classify, cparams, z0, num_states)[None]
    rows = TransitionSet(
        jnp.concatenate([X, path]),
        jnp.concatenate([Y, path[1:], y_obs[None]]),
        jnp.concatenate([states, pst]),
        num_states + 1,
    )
    mean, var, _ = prequential(theta_s, rows, jitter)
    return mean[-1], var[-1], path[-1]


@functools.partial(jax.jit, static_argnames=("horizon", "num_states", "classify", "batched_rows"))
def _components_batch(
    keys, theta_s, X, Y, states, z0s, ys, cparams, *, horizon, num_states, classify, batched_rows
):
    """``(num_starts, num_components)`` components: ``lax.map`` over starts, ``vmap`` over draws.

    ``keys (S, C)``, ``theta_s`` leaves ``(S, C, num_states + 1)``, ``z0s, ys (S, d)``; the
    conditioning states are ``(S, n)`` (per start, ``batched_rows``) or ``(n,)``.
    """

    def per_start(inp):
        k, th, st, z0, y = inp

        def one(kk, t):
            return horizon_components(
                kk, t, X, Y, st, z0, y, horizon=horizon, num_states=num_states,
                classify=classify, cparams=cparams,
            )  # fmt: skip

        return jax.vmap(one)(k, th)

    st = states if batched_rows else jnp.broadcast_to(states, (z0s.shape[0],) + states.shape)
    return jax.lax.map(per_start, (keys, theta_s, st, z0s, ys))


@functools.partial(jax.jit, static_argnames=("num_states",))
def _prequential_draws(theta_s, X, Y, states, *, num_states):
    """:func:`prequential` for each draw (``theta_s`` leaves ``(M, num_states + 1)``)."""
    data = TransitionSet(X, Y, states, num_states + 1)
    return jax.vmap(lambda t: prequential(t, data))(theta_s)


def block_log_posterior(theta, X, Y, states, priors, *, num_states: int):
    """GPDM log posterior of per-state GPs with one θ, as one block-diagonal GP.

    ``log p(θ | Z) = Σ_s log N(Y_s; 0, K_θ(X_s) + (σ² + jitter) I) + log p(θ)``: the joint
    Gaussian of all rows with ``K_ij = δ_{s_i s_j} k_θ(x_i, x_j)``
    (:func:`~bayes_gpdm.predictive.transitions.training_gram`), whose log density is the sum
    over states; equals :func:`~bayes_gpdm.inference.gpdm_log_posterior` of the per-state
    sets. The states are data (traced), so every split of a fixed number of rows shares one
    compilation. ``-inf`` where the Cholesky factorisation fails (:func:`prequential`).
    """
    th = by_state(theta, num_states)
    _, _, ll = prequential(th, TransitionSet(X, Y, states, num_states))
    value = jnp.sum(ll) + log_prior(theta, priors)
    return jnp.where(jnp.isfinite(value), value, -jnp.inf)


@functools.cache
def _block_target(num_states: int) -> Callable:
    """One function object per number of states (emcee's compilation cache keys on it)."""

    def target(theta, X, Y, states, priors):
        return block_log_posterior(theta, X, Y, states, priors, num_states=num_states)

    return target


# ----------------------------------------------------------------------------------------------
# 1. SBC
# ----------------------------------------------------------------------------------------------


def sbc_simulate(rng, num_sets: int, n: int):
    """θ* from the SBC prior, then per set ``X`` iid ``N(0, 1)``, ``Y[:, j] ~ N(0, K_θ*(X) + εI)``.

    ``θ*`` is drawn in the order of the prior's names, then the sets in turn; ``ε`` is the SBC
    jitter. Returns ``(θ* {name: float}, [(X (n, 1), Y (n, 2)), ...])``.
    """
    theta = {k: float(rng.normal(p.mean, p.sd)) for k, p in _SBC_PRIORS.items()}
    kern = gpdm_kernel({k: jnp.asarray(v) for k, v in {**_SBC_FIXED, **theta}.items()})
    sets = []
    for _ in range(num_sets):
        X = rng.normal(size=(n, 1))
        L = factorize(kern.gram(jnp.asarray(X)) + _SBC_JITTER * jnp.eye(n)).L  # K = L Lᵀ
        sets.append((X, np.asarray(L) @ rng.normal(size=(n, _SBC_COLUMNS))))
    return theta, sets


def sbc_posterior_draws(sampler: str, sets, *, seed, num_draws: int, **sampler_kw) -> np.ndarray:
    """``(L, 2)`` spread-out draws (:func:`~bayes_gpdm.metrics.calibration.spread_draws`) of one
    emcee ensemble of the SBC posterior, the library front end as a user calls it.

    ``sampler`` ``"unswitched"`` (:func:`~bayes_gpdm.inference.sample_gpdm` of all sets) or
    ``"switched"`` (:func:`~bayes_gpdm.inference.sample_switched`, shared θ, one state per
    set); ``sampler_kw`` (``max_steps``, ``check_every``) go to the sampler.
    """
    from ..inference import sample_gpdm, sample_switched

    kw = dict(priors=_SBC_PRIORS, fixed=_SBC_FIXED, jitter=_SBC_JITTER, num_ensembles=1)
    kw |= dict(seed=seed, warn=False, **sampler_kw)  # short chains by design: no τ warning
    if sampler == "unswitched":
        res = sample_gpdm(sets, **kw)
    else:
        res = sample_switched(sets, share_hyperparameters=True, **kw)
    if res.names != _SBC_FREE:
        raise BayesGPDMError(f"unexpected parameter order {res.names}")
    return spread_draws(res.chains[0], res.num_walkers, num_draws)


def run_sbc(settings: UncertaintySettings, *, seed: int, log: Callable[[str], None]) -> dict:
    """SBC of both samplers: p-values per hyperparameter and of the negative control."""
    streams = Streams(seed)
    out: dict[str, Any] = {}
    L, B = settings.sbc_rank_draws, settings.sbc_bins
    for i, sampler in enumerate(MODELS):
        num_sets = 1 if sampler == "unswitched" else 2
        n = settings.sbc_transitions // num_sets
        t0 = time.perf_counter()
        truths, draws = [], []
        for r in range(settings.sbc_replications):
            theta, sets = sbc_simulate(streams.rng("bench/sbc", i, r), num_sets, n)
            truths.append([theta[k] for k in _SBC_FREE])
            draws.append(
                sbc_posterior_draws(
                    sampler,
                    sets,
                    seed=streams.entropy("bench/sbc/emcee", i, r),
                    num_draws=L,
                    max_steps=settings.sbc_max_steps,
                    check_every=settings.sbc_max_steps,
                )  # fmt: skip
            )
        truths, draws = np.array(truths), np.stack(draws)
        ranks = sbc_ranks(truths, draws)
        shrunk = sbc_ranks(truths, shrink_draws(draws, SBC_SHRINK))
        out[sampler] = {
            "p_values": {
                k: rank_uniformity_pvalue(ranks[:, j], L, B) for j, k in enumerate(_SBC_FREE)
            },
            "negative_control_p_values": {
                k: rank_uniformity_pvalue(shrunk[:, j], L, B) for j, k in enumerate(_SBC_FREE)
            },
            "rank_counts": {
                k: rank_counts(ranks[:, j], L, B).tolist() for j, k in enumerate(_SBC_FREE)
            },
            "states": num_sets,
            "transitions_per_state": n,
            "wall_s": time.perf_counter() - t0,
        }
        log(f"sbc {sampler}: p = {out[sampler]['p_values']}")
    num_tests = sum(len(v["p_values"]) for v in out.values())
    out["design"] = {
        "replications": settings.sbc_replications,
        "rank_draws": L,
        "bins": B,
        "max_steps": settings.sbc_max_steps,
        "free": list(_SBC_FREE),
        "fixed": _SBC_FIXED,
        "num_tests": num_tests,
        "family_alpha": FAMILY_ALPHA,
        "per_test_alpha": FAMILY_ALPHA / num_tests,
        "negative_control_shrink": SBC_SHRINK,
    }
    return out


# ----------------------------------------------------------------------------------------------
# the walk: latent map, both models, posterior draws
# ----------------------------------------------------------------------------------------------


class WalkModels(NamedTuple):
    """Everything of the training clip the real-data parts need."""

    fit: Any  # the fit stage's FittedModels (latent map, latents, features, states)
    classifier: Any  # ClassifierParams
    data: dict  # model -> (X, Y, states) conditioning rows, numpy
    num_states: dict  # model -> S
    priors: Any
    results: dict  # model -> EnsembleResult
    theta_map: dict  # model -> θ dict (MAP)
    draws: dict  # model -> {name: (num_draws_total,)}
    foot_index: list[int]
    positions: Callable  # jitted feature_kinematics of the layout (compiled once per shape)


def _flat(result) -> dict[str, np.ndarray]:
    th = result.theta_draws()
    return {k: np.asarray(v).reshape(-1) for k, v in th.items()}


def fit_walk(settings: UncertaintySettings, *, seed: int, log: Callable[[str], None]) -> WalkModels:
    """The walk's fit stage (:func:`~bayes_gpdm.experiment.fit.fit_models`, as the report's: latent
    map, states with rare ones absorbed, classifier), then the emcee posteriors of both models.

    The classifier is the fit stage's (maximum likelihood) with ``settings.fit_classifier``,
    else the default θ on the same points and states.
    """
    from ..contacts import label_contacts
    from ..dynamics.model import close_cycles
    from ..experiment.fit import CompareSettings, fit_models
    from ..features.pose import feature_kinematics
    from ..inference import default_priors, sample_gpdm, sample_switched
    from ..kinematics.fk import point_index
    from ..motion.deepmimic import load_clip
    from ..switching.classifier import fit_classifier

    motion = load_clip(TRAIN_CLIP)
    # a fixed benchmark problem: the paper's unscaled 3-d PCA of the raw features
    cs = CompareSettings(
        latent_dim=LATENT_DIM,
        min_transitions=MIN_TRANSITIONS,
        feature_scaling="none",
        despike=False,
    )
    fm = fit_models(motion, label_contacts(motion), cs)
    sw = fm.switched
    seg, fs, S = close_cycles([fm.latents], fm.cyclic)[0], sw.frame_states[0], len(sw.alphabet)
    log(f"walk: {seg.shape[0] - 1} transitions, states {sw.alphabet}")
    clf = sw.classifier if settings.fit_classifier else fit_classifier(seg, fs, S, fit=False)
    X, Y, st = seg[:-1], seg[1:], fs[:-1].astype(np.int32)
    priors = default_priors(X, Y)
    kw = dict(
        priors=priors,
        num_ensembles=settings.emcee_ensembles,
        max_steps=settings.emcee_steps,
        check_every=settings.emcee_steps,
        warn=False,
    )
    log("walk posteriors (emcee)")
    streams = Streams(seed)
    results = {
        "unswitched": sample_gpdm([(X, Y)], seed=streams.entropy("emcee/unswitched"), **kw),
        "switched": sample_switched(
            sw.transitions, seed=streams.entropy("emcee/switched"), share_hyperparameters=True, **kw
        ),
    }
    draws = {m: _flat(r) for m, r in results.items()}
    theta_map = {m: {k: float(np.median(v)) for k, v in d.items()} for m, d in draws.items()}
    sk = fm.features.layout.skeleton
    return WalkModels(
        fm,
        clf.params,
        {"unswitched": (X, Y, np.zeros_like(st)), "switched": (X, Y, st)},
        {"unswitched": 1, "switched": S},
        priors,
        results,
        theta_map,
        draws,
        [point_index(sk, e) for e in fm.effectors],
        feature_kinematics(fm.features.layout),
    )


def _classify(model: str):
    from ..switching.classifier import state_logits_mean

    return state_logits_mean if model == "switched" else None


def _theta_rows(draws: Mapping[str, np.ndarray], idx, num_states: int) -> dict[str, jax.Array]:
    """θ draws ``idx`` (any shape) as per-state leaves ``idx.shape + (num_states + 1,)``."""
    return {
        k: jnp.broadcast_to(
            jnp.asarray(draws[k][idx])[..., None], np.shape(idx) + (num_states + 1,)
        )
        for k in GPDM_PARAMS
    }


def _pick(total: int, num: int, rng) -> np.ndarray:
    return np.sort(rng.choice(total, size=num, replace=num > total))


def _sampler_stats(result) -> dict[str, Any]:
    from ..inference import summarize

    s = summarize(result)
    rhat = [v["r_hat"] for v in s.table.values()]
    ess = [v["ess_bulk"] for v in s.table.values()]
    return {
        "max_rhat": float(np.nanmax(rhat)) if result.num_ensembles > 1 else None,
        "min_ess_bulk": float(np.nanmin(ess)),
        "ess_per_s": float(np.nanmin(ess) / result.wall_time) if result.wall_time > 0 else None,
        "wall_s": float(result.wall_time),
        "compile_s": float(result.compile_time),
        "steps": int(result.num_steps),
        "ensembles": int(result.num_ensembles),
        "walkers": int(result.num_walkers),
        "acceptance": float(np.mean(result.acceptance)),
        "max_tau": float(np.max(result.tau)),
    }


# ----------------------------------------------------------------------------------------------
# 2. simulated data
# ----------------------------------------------------------------------------------------------


def _simulate_dataset(walk: WalkModels, model: str, theta_star, key, z0, num_steps):
    S = walk.num_states[model]
    X, Y, st = walk.data[model]
    data = TransitionSet(jnp.asarray(X), jnp.asarray(Y), jnp.asarray(st), S)
    zs, ss = simulate(
        key,
        by_state(theta_star, S),
        data,
        jnp.asarray(z0),
        num_steps,
        classify=_classify(model),
        classifier_params=walk.classifier,
    )
    return np.asarray(zs), np.asarray(ss)


def run_simulated(
    walk: WalkModels, settings: UncertaintySettings, *, seed: int, log: Callable[[str], None]
) -> dict:
    """Coverage, CRPS, NLPD and sharpness of the prequential predictive on simulated data."""
    from ..inference import sample_hyperparameters

    k, M, P = settings.horizon, settings.num_draws, settings.paths_per_draw
    Ttr, Tte = settings.sim_train, settings.sim_test
    streams = Streams(seed)
    out: dict[str, Any] = {}
    for mi, model in enumerate(MODELS):
        S = walk.num_states[model]
        Xw, Yw, sw = walk.data[model]
        inside = {h: {lv: [] for lv in LEVELS} for h in (1, k)}
        crps, nlpd, width = ({h: [] for h in (1, k)} for _ in range(3))
        stats = []
        t0 = time.perf_counter()
        for r in range(settings.sim_replications):
            rng = streams.rng("bench/simulated", mi, r)
            k_data, k_paths = jax.random.split(streams.key("bench/simulated", mi, r))
            total = walk.draws[model][GPDM_PARAMS[0]].size
            j_star = int(rng.integers(total))
            theta_star = {n: float(v[j_star]) for n, v in walk.draws[model].items()}
            z0 = walk.fit.latents[int(rng.integers(walk.fit.latents.shape[0]))]
            zs, ss = _simulate_dataset(walk, model, theta_star, k_data, z0, Ttr + Tte + 1)
            Xs, Ys, Ss = zs[:-1], zs[1:], ss[:-1].astype(np.int32)
            Xtr = np.concatenate([Xw, Xs[:Ttr]])
            Ytr = np.concatenate([Yw, Ys[:Ttr]])
            Str = np.concatenate([sw, Ss[:Ttr]]).astype(np.int32)
            res = sample_hyperparameters(
                _block_target(S),
                theta_map=walk.theta_map[model],
                seed=streams.entropy("bench/simulated/emcee", mi, r),
                args=(Xtr, Ytr, Str, walk.priors),
                num_ensembles=settings.emcee_ensembles,
                max_steps=settings.emcee_steps,
                check_every=settings.emcee_steps,
                warn=False,
            )
            stats.append(_sampler_stats(res))
            flat = _flat(res)
            idx = _pick(flat[GPDM_PARAMS[0]].size, M, rng)
            # one step: prequential over [train; test], importance weights from the test prefix
            Xa = np.concatenate([Xtr, Xs[Ttr:]])
            Ya = np.concatenate([Ytr, Ys[Ttr:]])
            Sa = np.concatenate([Str, Ss[Ttr:]]).astype(np.int32)
            th = _theta_rows(flat, idx, S)
            mean, var, ll = (
                np.asarray(a) for a in _prequential_draws(th, Xa, Ya, Sa, num_states=S)
            )
            n0 = Xtr.shape[0]
            mean, var, ll = mean[:, n0:], var[:, n0:], ll[:, n0:]  # (M, Tte, ...)
            logw = np.concatenate([np.zeros((M, 1)), np.cumsum(ll, axis=1)[:, :-1]], axis=1)
            y1 = Ys[Ttr:]
            sc = mixture_scores(
                y1, mean.transpose(1, 0, 2), var.T, logw.T,
                ensemble_size=settings.ensemble_size, rng=rng,
            )  # fmt: skip
            _collect(sc, y1, 1, inside, crps, nlpd, width)
            # k steps from every test start j with j + k <= Tte, history = test rows < j
            starts = np.arange(Tte - k + 1)
            comp = np.stack([systematic_resample(logw[:, j], M * P, rng) for j in starts])
            park = np.broadcast_to(Sa, (starts.size, Sa.size)).copy()
            for a, j in enumerate(starts):
                park[a, n0 + j :] = S  # rows from j on are not yet observed
            keys = jax.random.split(k_paths, (starts.size, M * P))
            thk = _theta_rows(flat, idx[comp], S)
            yk = Ys[Ttr + starts + k - 1]
            mk, vk, _ = _components_batch(
                keys, thk, jnp.asarray(Xa), jnp.asarray(Ya), jnp.asarray(park),
                jnp.asarray(Xs[Ttr + starts]), jnp.asarray(yk), walk.classifier,
                horizon=k, num_states=S, classify=_classify(model), batched_rows=True,
            )  # fmt: skip
            sc = mixture_scores(
                yk, np.asarray(mk), np.asarray(vk), None,
                ensemble_size=settings.ensemble_size, rng=rng,
            )  # fmt: skip
            _collect(sc, yk, k, inside, crps, nlpd, width)
        out[model] = _simulated_summary(inside, crps, nlpd, width, k)
        out[model]["wall_s"] = time.perf_counter() - t0
        out[model]["replicate_samplers"] = _pool_stats(stats)
        log(f"simulated {model}: {_coverage_line(out[model])}")
    out["design"] = {
        "replications": settings.sim_replications,
        "train_transitions": Ttr,
        "test_transitions": Tte,
        "walk_transitions": int(walk.data["unswitched"][0].shape[0]),
        "horizon": k,
        "num_draws": M,
        "paths_per_draw": P,
        "family_alpha": FAMILY_ALPHA,
    }
    return out


def _collect(sc: MixtureScores, y, h, inside, crps, nlpd, width):
    for lv in LEVELS:
        inside[h][lv].append(inside_from_pit(sc.pit, lv))
    crps[h].append(crps_ensemble(sc.samples, y, fair=True))
    nlpd[h].append(sc.nlpd)
    width[h].append(sharpness(sc.samples, LEVELS))


def _simulated_summary(inside, crps, nlpd, width, k) -> dict:
    out = {}
    for h in (1, k):
        out[f"h{h}"] = {
            "coverage": {str(lv): float(np.mean(inside[h][lv])) for lv in LEVELS},
            "inside": {lv: np.stack(inside[h][lv]) for lv in LEVELS},  # (R, T, d), dropped later
            "crps": float(np.mean(crps[h])),
            "nlpd": float(np.mean(nlpd[h])),
            "sharpness": {str(lv): float(np.mean([w[lv] for w in width[h]])) for lv in LEVELS},
        }
    return out


def _pool_stats(stats: Sequence[dict]) -> dict:
    rh = [s["max_rhat"] for s in stats if s["max_rhat"] is not None]
    return {
        "max_rhat": float(max(rh)) if rh else None,
        "min_ess_bulk": float(min(s["min_ess_bulk"] for s in stats)),
        "mean_ess_per_s": float(np.mean([s["ess_per_s"] for s in stats])),
        "mean_wall_s": float(np.mean([s["wall_s"] for s in stats])),
        "replicates": len(stats),
    }


def _coverage_line(part: dict) -> str:
    return "; ".join(
        f"{h}: " + ", ".join(f"{float(lv):.2f}->{c:.3f}" for lv, c in v["coverage"].items())
        for h, v in part.items()
        if h.startswith("h")
    )


# ----------------------------------------------------------------------------------------------
# 3. held-out clips
# ----------------------------------------------------------------------------------------------


def _heldout_data(walk: WalkModels, clips: Sequence[str]):
    from ..features.pose import encode
    from ..latent.pca import project
    from ..motion.deepmimic import load_clip

    fk = walk.positions
    out = []
    for name in clips:
        f = encode(load_clip(name))
        if f.layout.columns != walk.fit.features.layout.columns:
            raise BayesGPDMError(f"held-out clip {name!r} has another skeleton or feature layout")
        Z = np.asarray(project(walk.fit.latent_map, jnp.asarray(f.values)))
        pos = np.asarray(fk(jnp.asarray(f.values), jnp.asarray(f.origin)))
        out.append((name, Z, pos[:, walk.foot_index, 1]))  # foot heights (num_frames, feet)
    return out


#: Points decoded per compiled call (the last call is padded to this size).
_DECODE_CHUNK = 4096


def _foot_heights(walk: WalkModels, latents: np.ndarray) -> np.ndarray:
    """Foot heights ``(..., feet)`` of latent points ``(..., d)``, each decoded as one frame.

    ``q = f⁻¹(z)``, then forward kinematics; the height (world y) depends on the pose alone
    (root height, root tilt and joint angles), not on the planar origin or heading.
    """
    from ..latent.pca import reconstruct

    flat = np.asarray(latents, dtype=np.float64).reshape(-1, latents.shape[-1])
    n = flat.shape[0]
    pad = -n % _DECODE_CHUNK
    flat = np.concatenate([flat, np.repeat(flat[-1:], pad, axis=0)])
    origin = jnp.zeros((_DECODE_CHUNK, 3))
    out = []
    for a in range(0, flat.shape[0], _DECODE_CHUNK):
        q = reconstruct(walk.fit.latent_map, jnp.asarray(flat[a : a + _DECODE_CHUNK]))[:, None, :]
        pos = np.asarray(walk.positions(q, origin))  # (chunk, 1, points, 3)
        out.append(pos[:, 0][:, walk.foot_index, 1])
    heights = np.concatenate(out)[:n]
    return heights.reshape(latents.shape[:-1] + (len(walk.foot_index),))


def run_heldout(
    walk: WalkModels, settings: UncertaintySettings, *, seed: int, log: Callable[[str], None]
) -> dict:
    """Scores of both models on the held-out clips, one step and ``k`` steps ahead."""
    k, M, P = settings.horizon, settings.num_draws, settings.paths_per_draw
    clips = _heldout_data(walk, HELDOUT_CLIPS)
    streams = Streams(seed)
    out: dict[str, Any] = {"clips": [c[0] for c in clips]}
    for mi, model in enumerate(MODELS):
        S = walk.num_states[model]
        X, Y, st = (jnp.asarray(a) for a in walk.data[model])
        rng = streams.rng("bench/heldout", mi)
        idx = _pick(walk.draws[model][GPDM_PARAMS[0]].size, M, rng)
        t0 = time.perf_counter()
        res = {}
        for h in (1, k):
            per = P if h > 1 else 1
            draw_of = np.repeat(np.arange(M), per)  # component -> draw
            z0s, ys, feet, group = [], [], [], []
            for _name, Z, heights in clips:
                t = np.arange(Z.shape[0] - h)
                z0s.append(Z[t])
                ys.append(Z[t + h])
                feet.append(heights[t + h])
            z0s, ys, feet = (np.concatenate(a) for a in (z0s, ys, feet))
            n = z0s.shape[0]
            thk = _theta_rows(walk.draws[model], np.broadcast_to(idx[draw_of], (n, M * per)), S)
            keys = jax.random.split(streams.key("bench/heldout", mi, h), (n, M * per))
            run = dict(horizon=h, num_states=S, batched_rows=False)
            args = (keys, thk, X, Y, st, jnp.asarray(z0s), jnp.asarray(ys))
            group = draw_of % MC_GROUPS  # disjoint groups of draws
            logw = None
            if h == 1 and S > 1:  # every state, weighed by the classifier's probabilities
                mk, vk, logw = one_step_state_mixture(walk, args, run)
                group = np.tile(group, S)
            else:  # the rollout rule: the classifier's mean-logit argmax at every step
                mk, vk, _ = _components_batch(
                    *args, walk.classifier, classify=_classify(model), **run
                )
            mk, vk = np.asarray(mk), np.asarray(vk)
            res[f"h{h}"] = _heldout_scores(walk, ys, feet, mk, vk, group, settings, rng, logw)
        log(
            f"held-out {model}: "
            + ", ".join(f"{h} CRPS {v['crps']:.4f} NLPD {v['nlpd']:.3f}" for h, v in res.items())
        )
        out[model] = {**res, "wall_s": time.perf_counter() - t0}
    out["design"] = {"horizon": k, "num_draws": M, "paths_per_draw": P, "mc_groups": MC_GROUPS}
    return out


def _given_state(onehot, z):
    """A "classifier" whose scores are ``onehot`` whatever ``z``: the state it names."""
    return onehot


def one_step_state_mixture(walk: WalkModels, args, run):
    """The switched model's one-step components for every state, and their log weights.

    A held-out transition has no contact label, so its one-step predictive is the mixture
    ``Σ_s p(s | z_t) p(z_{t+1} | z_t, s)`` over the states, weighed by the classifier's
    averaged predictive probabilities
    (:func:`~bayes_gpdm.switching.classifier.state_probabilities`), as the report's held-out
    density (:mod:`~bayes_gpdm.experiment.score`). Returns ``(means (n, S·C, d), variances
    (n, S·C), log weights (n, S·C))``, the ``C`` components of state ``s`` at ``s·C .. s·C +
    C - 1``; a state of probability 0 gets weight ``-inf``. ``args``: the positional
    arguments of :func:`_components_batch` before the classifier's (the starts ``z0s`` sixth),
    ``run``: its keywords but ``classify`` (``num_states`` among them).
    """
    from ..switching.classifier import state_probabilities

    z0s, num_states = args[5], run["num_states"]
    probs = np.asarray(state_probabilities(walk.classifier, jnp.asarray(z0s)))
    means, variances = [], []
    for s in range(num_states):
        onehot = jnp.asarray(np.eye(num_states)[s])
        mk, vk, _ = _components_batch(*args, onehot, classify=_given_state, **run)
        means.append(np.asarray(mk))
        variances.append(np.asarray(vk))
    num_components = means[0].shape[1]
    with np.errstate(divide="ignore"):
        logw = np.repeat(np.log(probs), num_components, axis=1)
    return np.concatenate(means, axis=1), np.concatenate(variances, axis=1), logw


def _heldout_scores(walk, ys, feet, mk, vk, group, settings, rng, log_weights=None) -> dict:
    """Scores of the full mixture (components weighed by ``log_weights``, ``(n, C)``; equal
    when ``None``) and their Monte Carlo sd from disjoint groups of draws.
    """

    def scores(sel):
        lw = None if log_weights is None else log_weights[:, sel]
        sc = mixture_scores(
            ys, mk[:, sel], vk[:, sel], lw, ensemble_size=settings.ensemble_size, rng=rng
        )
        fh = _foot_heights(walk, sc.samples)  # (E, n, feet)
        return (
            sc,
            fh,
            {
                "crps": float(np.mean(crps_ensemble(sc.samples, ys, fair=True))),
                "nlpd": float(np.mean(sc.nlpd)),
                "foot_crps": float(np.mean(crps_ensemble(fh, feet, fair=True))),
            },
        )

    sc, fh, full = scores(np.ones(mk.shape[1], bool))
    parts = [scores(group == g)[2] for g in range(MC_GROUPS)]
    mc_sd = {s: group_mc_sd([p[s] for p in parts]) for s in full}
    return {
        **full,
        "mc_sd": mc_sd,
        "coverage": {str(lv): float(np.mean(inside_from_pit(sc.pit, lv))) for lv in LEVELS},
        "sharpness": {str(lv): v for lv, v in sharpness(sc.samples, LEVELS).items()},
        "foot_coverage": {str(lv): v for lv, v in coverage(fh, feet, LEVELS).items()},
        "foot_sharpness": {str(lv): v for lv, v in sharpness(fh, LEVELS).items()},
        "num_points": int(ys.shape[0]),
        "num_components": int(mk.shape[1]),
    }


# ----------------------------------------------------------------------------------------------
# gates and the record
# ----------------------------------------------------------------------------------------------

#: Held-out scores under the regression gate (lower is better).
REGRESSION_SCORES = ("crps", "nlpd", "foot_crps")


def regression_scores(heldout: Mapping[str, Any]) -> dict[str, dict[str, float]]:
    """``{"<model>_<h>_<score>": {"value", "mc_sd"}}`` of the gated held-out scores."""
    out = {}
    for model in MODELS:
        for h, v in heldout[model].items():
            if not h.startswith("h"):
                continue
            for s in REGRESSION_SCORES:
                out[f"{model}_{h}_{s}"] = {"value": v[s], "mc_sd": v["mc_sd"][s]}
    return out


def compute_gates(
    sbc: Mapping[str, Any],
    simulated: Mapping[str, Any],
    heldout: Mapping[str, Any],
    baseline: Mapping[str, Any] | None,
    settings: UncertaintySettings,
) -> dict[str, dict[str, Any]]:
    """Every gate of the record (see the module docstring)."""
    gates: dict[str, dict[str, Any]] = {}
    tests = [(m, k, p) for m in MODELS for k, p in sbc[m]["p_values"].items()]
    level = FAMILY_ALPHA / len(tests)
    p_min = min(p for _, _, p in tests)
    gates["sbc_uniformity"] = {
        "passed": bool(p_min >= level),
        "value": p_min,
        "threshold": level,
        "note": f"min p over {len(tests)} chi-square tests >= {FAMILY_ALPHA} / {len(tests)}",
    }
    neg = max(p for m in MODELS for p in sbc[m]["negative_control_p_values"].values())
    gates["sbc_power"] = {
        "passed": bool(neg < level),
        "value": neg,
        "threshold": level,
        "note": f"draws shrunk by {SBC_SHRINK}: max p must fall below the per-test level",
    }
    k = settings.horizon
    cov_keys = [(m, h, lv) for m in MODELS for h in (1, k) for lv in LEVELS]
    z = bonferroni_z(FAMILY_ALPHA, len(cov_keys))
    for m, h, lv in cov_keys:
        g = coverage_gate(simulated[m][f"h{h}"]["inside"][lv], lv, z=z, max_lag=h + 1)
        gates[f"coverage_{m}_h{h}_{lv:g}"] = g
    base_scores = None
    reason = "no baseline file"
    if baseline is not None:
        if baseline.get("settings", {}).get("name") == settings.name:
            base_scores = baseline.get("scores", {})
        else:
            reason = f"baseline of settings {baseline.get('settings', {}).get('name')!r}"
    for name, s in regression_scores(heldout).items():
        b = base_scores.get(name) if base_scores is not None else None
        g = regression_gate(s["value"], s["mc_sd"], b)
        if g.get("skipped"):
            g["note"] = reason if base_scores is None else "score not in the baseline"
        gates[f"regression_{name}"] = g
    return gates


def _commit() -> str | None:
    try:
        r = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            cwd=os.path.dirname(os.path.abspath(__file__)),
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout.strip() or None if r.returncode == 0 else None


def _drop_indicators(simulated: dict) -> dict:
    """The simulated-data part without the per-point inside/outside indicators."""
    out = dict(simulated)
    for m in MODELS:
        out[m] = {
            h: ({k: v for k, v in p.items() if k != "inside"} if h.startswith("h") else p)
            for h, p in simulated[m].items()
        }
    return out


def load_baseline(path: str | os.PathLike | None) -> dict | None:
    """The baseline record (``None`` when ``path`` is ``None`` or does not exist)."""
    if path is None or not os.path.exists(path):
        return None
    with open(path) as f:
        return json.load(f)


def baseline_from_record(record: Mapping[str, Any]) -> dict:
    """The baseline file's content from a record: its settings and gated held-out scores."""
    return {
        "version": record["version"],
        "commit": record["commit"],
        "date": record["date"],
        "settings": record["settings"],
        "scores": regression_scores(record["heldout"]),
    }


def run_uncertainty_benchmark(
    *,
    quick: bool,
    seed: int,
    progress: bool,
    baseline: Mapping[str, Any] | None = None,
    settings: UncertaintySettings | None = None,
) -> dict[str, Any]:
    """Run the benchmark (see the module docstring); a JSON-ready record.

    Args:
        quick: :data:`QUICK` instead of :data:`FULL`.
        seed: seed of every random choice.
        progress: one line per stage on stderr.
        baseline: the baseline record (:func:`load_baseline`), or ``None``.
        settings: overrides ``quick`` (testing knob).
    """
    require_float64()
    settings = settings or (QUICK if quick else FULL)
    t_start = time.perf_counter()
    cpu_start = time.process_time()

    def log(message: str) -> None:
        if progress:
            print(
                f"[bench uncertainty {time.perf_counter() - t_start:7.1f}s] {message}",
                file=sys.stderr,
            )

    timing = {}
    t = time.perf_counter()
    log("SBC")
    sbc = run_sbc(settings, seed=seed, log=log)
    timing["sbc_s"] = time.perf_counter() - t
    t = time.perf_counter()
    walk = fit_walk(settings, seed=seed, log=log)
    timing["walk_s"] = time.perf_counter() - t
    t = time.perf_counter()
    simulated = run_simulated(walk, settings, seed=seed, log=log)
    timing["simulated_s"] = time.perf_counter() - t
    t = time.perf_counter()
    heldout = run_heldout(walk, settings, seed=seed, log=log)
    timing["heldout_s"] = time.perf_counter() - t
    gates = compute_gates(sbc, simulated, heldout, baseline, settings)
    samplers = {
        m: {
            "walk_posterior": _sampler_stats(walk.results[m]),
            "simulated_replicates": simulated[m]["replicate_samplers"],
        }
        for m in MODELS
    }
    timing["total_s"] = time.perf_counter() - t_start
    timing["process_cpu_s"] = time.process_time() - cpu_start  # CPU time of this process
    record = {
        "version": VERSION,
        "commit": _commit(),
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "settings": {**asdict(settings), "seed": int(seed), "levels": list(LEVELS)},
        "sbc": sbc,
        "simulated": _drop_indicators(simulated),
        "heldout": heldout,
        "samplers": samplers,
        "timing": timing,
        "machine": {
            "cpus": os.cpu_count(),
            "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
            "jax": jax.__version__,
        },
        "gates": gates,
        "passed": bool(all(g["passed"] for g in gates.values())),
    }
    log(f"done: passed {record['passed']}")
    return _jsonable(record)


# ----------------------------------------------------------------------------------------------
# output
# ----------------------------------------------------------------------------------------------


def append_history(record: Mapping[str, Any], path: str | os.PathLike) -> None:
    """Append ``record`` as one JSON line; the whole new file is written atomically."""
    old = Path(path).read_text() if os.path.exists(path) else ""
    if old and not old.endswith("\n"):
        old += "\n"
    write_file(path, old + json.dumps(record, allow_nan=False, separators=(",", ":")) + "\n")


def read_history(path: str | os.PathLike) -> list[dict]:
    """The records of a JSON Lines history (blank lines skipped)."""
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()]


def format_table(record: Mapping[str, Any]) -> str:
    """A plain-text report of a record: SBC p-values, coverage, scores, gates."""
    lines = [f"uncertainty benchmark ({record['settings']['name']}), commit {record['commit']}"]
    for m in MODELS:
        s = record["sbc"][m]
        lines.append(
            f"SBC {m:<10}: p "
            + ", ".join(f"{k} {v:.3g}" for k, v in s["p_values"].items())
            + "; negative control p "
            + ", ".join(f"{v:.2g}" for v in s["negative_control_p_values"].values())
        )
    lines.append("")
    lines.append(f"{'part':<10} {'model':<11} {'h':>3} {'cov50':>6} {'cov80':>6} {'cov95':>6} "
                 f"{'CRPS':>8} {'NLPD':>8} {'w80':>7}")  # fmt: skip
    for part in ("simulated", "heldout"):
        for m in MODELS:
            for h, v in record[part][m].items():
                if not h.startswith("h"):
                    continue
                c = v["coverage"]
                lines.append(
                    f"{part:<10} {m:<11} {h[1:]:>3} "
                    + " ".join(f"{c[str(lv)]:6.3f}" for lv in LEVELS)
                    + f" {v['crps']:8.4f} {v['nlpd']:8.3f} {v['sharpness']['0.8']:7.3f}"
                )
    lines.append("")
    for name, g in record["gates"].items():
        flag = "skip" if g.get("skipped") else ("ok" if g["passed"] else "FAIL")
        value, threshold = fmt(g.get("value"), ".4g"), fmt(g.get("threshold"), ".4g")
        lines.append(f"{flag:>4}  {name}: value {value}, threshold {threshold}")
    lines.append(f"passed: {record['passed']}  ({record['timing']['total_s']:.0f} s)")
    return "\n".join(lines)


def cmd_uncertainty(args) -> int:
    """Handler of ``bayes-gpdm bench uncertainty``: 1 when a gate fails, else 0."""
    baseline = None if args.baseline == "none" else load_baseline(args.baseline)
    record = run_uncertainty_benchmark(
        quick=args.quick, seed=args.seed, progress=not args.no_progress, baseline=baseline
    )
    if args.out:
        write_json_atomic(record, args.out)
    if args.history:
        append_history(record, args.history)
    if args.write_baseline:
        write_json_atomic(baseline_from_record(record), args.write_baseline)
    show(record, as_json=args.json, table=format_table)
    return 0 if record["passed"] else 1


def add_parser(subparsers):
    """Register ``uncertainty`` on the ``bench`` subparsers (``func``: :func:`cmd_uncertainty`)."""
    p = subparsers.add_parser(
        "uncertainty",
        help="calibration (SBC, coverage on simulated data) and held-out scores, with CI gates",
        description=(__doc__ or "").split("\n\n")[0],
    )
    p.add_argument("--quick", action="store_true", help="the CI-sized run (a few minutes)")
    p.add_argument("--json", action="store_true", help="print the record as JSON on stdout")
    p.add_argument("--out", metavar="FILE", help="also write the record to FILE (atomically)")
    p.add_argument("--history", metavar="FILE", help="append the record to a JSON Lines history")
    p.add_argument(
        "--baseline",
        metavar="FILE",
        default=BASELINE_PATH,
        help=f"baseline of the regression gates (default {BASELINE_PATH}; 'none' to skip)",
    )
    p.add_argument("--write-baseline", metavar="FILE", help="write this run as a baseline file")
    p.add_argument("--seed", type=int, default=DEFAULT_SEED, help=f"seed (default {DEFAULT_SEED})")
    p.add_argument("--no-progress", action="store_true", help="no stage lines on stderr")
    p.set_defaults(func=cmd_uncertainty)
    return p
