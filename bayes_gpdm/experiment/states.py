"""Contact states learned without labels, on a fitted training set (the paper's future work).

:func:`infer_states` samples the unsupervised switched GPDM (:mod:`bayes_gpdm.inference.states`,
:func:`~bayes_gpdm.inference.state_sampler.sample_states`) on the training set's latent segments
(the latent map of :func:`~bayes_gpdm.experiment.fit.fit_models`, each cyclic clip closed), aligns
the state names of every draw (:func:`~bayes_gpdm.inference.state_labels.align_result`), names
each inferred state by its best-matching contact state and scores the agreement with the contact
labels (matched accuracy, adjusted Rand index). The labels' mixing is stated as split R-hat over
the chains and the integrated autocorrelation time (in sweeps) of the state fractions.
:func:`mode_labels` turns the posterior mode of each transition into per-frame labels that
``report --labels`` takes, so the switched model can be fitted on learned states.

The known baseline beside it, :func:`arhmm_baseline`: a ``K``-state Gaussian autoregressive HMM
(:mod:`bayes_gpdm.inference.arhmm`, dynamax's) fitted by EM to the same latent segments, its
Viterbi states named and scored by the same functions, and its one-step predictive density of
held-out clips' latent transitions in the units of the GP models' (:func:`~bayes_gpdm.experiment.
fit.heldout_metrics`).

The learned states' held-out one-step density (:func:`learned_one_step_log_density`) is the
posterior predictive of each held-out transition given the clip's past, averaged over the
sampler's draws of labels, θ and ``P``, in the units of the GP models' and the AR-HMM's. The
switched-by-inference model in the report (its rollouts, foot bands, LOO) is not built here yet.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import arviz as az
import emcee
import numpy as np
from scipy.special import logsumexp

from ..dynamics.model import close_cycles
from ..errors import BayesGPDMError
from ..inference.arhmm import ARHMMFit, fit_arhmm
from ..inference.diagnostics import RHAT_MAX, TAU_FACTOR
from ..inference.hmm import one_step_log_densities
from ..inference.state_labels import (
    StateNames,
    align_result,
    name_states,
    state_fractions,
    transition_labels,
)
from ..inference.state_sampler import StatesResult, sample_states
from ..inference.states import DEFAULT_ALPHA, DEFAULT_KAPPA, state_predictive, states_problem
from ..metrics.predictive import gaussian_log_density
from ..motion.motion import ContactLabels, Motion
from .fit import FittedModels, heldout_table, model_record, refit_switched


@dataclass(frozen=True)
class InferredStates:
    """The posterior of learned states on a training set (:func:`infer_states`).

    Attributes:
        result: the sampler's draws with aligned state names.
        names: each inferred state's best-matching contact state and the agreement per draw.
        fractions: state fractions per draw ``(num_chains, num_draws, K)``.
        r_hat: split R-hat of each state's fraction over the chains ``(K,)``.
        tau: integrated autocorrelation time of each state's fraction, in sweeps ``(K,)``.
        alphabet: the contact labels' state names.
        lengths: transitions per clip (the model's order).
        heldout: the held-out one-step log density (:func:`learned_one_step_log_density`), the
            keys of :func:`~bayes_gpdm.experiment.fit.heldout_table` (``None``: no held-out
            clip).
    """

    result: StatesResult
    names: StateNames
    fractions: np.ndarray
    r_hat: np.ndarray
    tau: np.ndarray
    alphabet: tuple[str, ...]
    lengths: tuple[int, ...]
    heldout: dict | None = None

    @property
    def num_states(self) -> int:
        return int(self.fractions.shape[-1])

    def summary(self) -> dict:
        """JSON-ready: per state its name and fraction, the agreement, the mixing and the cost."""
        frac = self.fractions.reshape(-1, self.num_states)
        sweeps = self.result.sweep_seconds
        return {
            "num_states": self.num_states,
            "chains": int(self.result.states.shape[0]),
            "draws_per_chain": int(self.result.states.shape[1]),
            "states": [
                {
                    "state": k,
                    "matches": self.names.names[k],
                    "fraction": {
                        "mean": float(frac[:, k].mean()),
                        "q05": float(np.quantile(frac[:, k], 0.05)),
                        "q95": float(np.quantile(frac[:, k], 0.95)),
                    },
                    "empty": bool(frac[:, k].max() == 0),
                    "r_hat": None if np.isnan(self.r_hat[k]) else float(self.r_hat[k]),
                    "tau_sweeps": None if np.isnan(self.tau[k]) else float(self.tau[k]),
                }
                for k in range(self.num_states)
            ],
            "agreement": self.names.summary(),
            "sweep_ms": {
                "median": float(np.median(sweeps) * 1e3),
                "max": float(np.max(sweeps) * 1e3),
            },
            "acceptance": {k: float(v) for k, v in self.result.acceptance.items()},
            "heldout": self.heldout,
            "warnings": self.warnings(),
        }

    def warnings(self) -> list[str]:
        """The sampler's failed convergence checks, as the emcee samplers' read: a state
        fraction's R-hat over the chains above ``RHAT_MAX`` or chains no longer than
        ``TAU_FACTOR`` τ (thresholds of :mod:`bayes_gpdm.inference.diagnostics`). A fraction
        that is the same in every draw has neither (nothing to disagree on).
        """
        length = int(self.result.states.shape[1])
        out = []
        for k in range(self.num_states):
            r, tau = self.r_hat[k], self.tau[k]
            if np.isfinite(r) and not r <= RHAT_MAX:
                out.append(
                    f"R-hat > {RHAT_MAX} for the fraction of state{k} ({r:.2f}): the chains "
                    "disagree"
                )
            if np.isfinite(tau) and not length > TAU_FACTOR * tau:
                out.append(
                    f"chains of {length} sweeps are not longer than {TAU_FACTOR:g} τ for the "
                    f"fraction of state{k} (τ {tau:.1f} sweeps)"
                )
        return out


def transition_contact_states(fm: FittedModels) -> np.ndarray:
    """The contact state of every training transition, in the model's order (its source frame's
    state; a cyclic clip's closing transition has its last frame's).
    """
    states = close_cycles([c.labels.states for c in fm.clips], [c.cyclic for c in fm.clips])
    return transition_labels(states)


def infer_states(
    fm: FittedModels,
    num_states: int,
    *,
    num_sweeps: int = 400,
    num_chains: int = 4,
    seed: int | Sequence[int] = 0,
    kappa: float = DEFAULT_KAPPA,
    alpha: float = DEFAULT_ALPHA,
    heldout: Motion | Sequence[Motion] | None = None,
) -> InferredStates:
    """Sample learned states on ``fm``'s training set and compare them with its contact labels.

    Args:
        fm: the fitted training set (its latent map, segments and labels are used; its dynamics
            are not: the learned model has its own hyperparameter posterior).
        num_states: ``K``.
        num_sweeps: kept sweeps per chain (as many again are warm-up).
        num_chains: independent chains (for R-hat).
        seed: the sampler's seed (or a seed sequence's entropy).
        kappa: the sticky Dirichlet prior's extra weight on staying in a state.
        alpha: the Dirichlet prior's weight on every state.
        heldout: clips of the same skeleton, mapped by ``fm``'s latent map, for the held-out
            one-step density (:func:`learned_one_step_log_density`).
    """
    problem = states_problem(
        fm.segments,
        num_states,
        alpha=alpha,
        kappa=kappa,
        share_hyperparameters=fm.settings.share_hyperparameters,
        difference=fm.settings.difference,
    )
    raw = sample_states(
        problem, num_sweeps=num_sweeps, seed=seed, num_chains=num_chains, num_warmup=num_sweeps
    )
    result, _ = align_result(raw)
    alphabet = tuple(fm.labels.alphabet)
    names = name_states(
        result.states, transition_contact_states(fm), alphabet, num_states=num_states
    )
    fractions = state_fractions(result.states, num_states)
    # a state whose fraction never changes (empty, or the same in every draw) has no R-hat or
    # autocorrelation time: NaN, shown as such
    moves = fractions.reshape(-1, num_states).std(axis=0) > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        r_hat = np.array(
            [
                float(az.rhat(fractions[..., k], method="rank")) if moves[k] else np.nan
                for k in range(num_states)
            ]
        )
        # emcee's estimator: steps first, the chains as walkers (averaged), one series a state
        tau = np.full(num_states, np.nan)
        if moves.any():
            series = np.swapaxes(fractions[..., moves], 0, 1)
            tau[moves] = emcee.autocorr.integrated_time(series, quiet=True)
    lengths = tuple(int(s.shape[0] - 1) for s in fm.segments if s.shape[0] >= 2)
    none = heldout is None or (not isinstance(heldout, Motion) and not list(heldout))
    held = None
    if not none:
        difference = fm.settings.difference
        held = heldout_table(
            fm, heldout, lambda zs: learned_one_step_log_density(result, zs, difference=difference)
        )
    return InferredStates(result, names, fractions, r_hat, tau, alphabet, lengths, held)


#: Posterior draws of the learned states (evenly spaced over every chain's) that score held-out
#: clips: each costs one factorisation per state.
HELDOUT_DRAWS = 200


def state_log_densities(mean: np.ndarray, var: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """``e_tk = log N(y_t; μ_k(x_t), σ²_k(x_t) I)`` from every state's moments ``(K, n, d)``,
    ``(K, n)``, as ``(n, K)``; ``-inf`` for a state whose predictive failed (NaN moments).
    """
    out = np.full((Y.shape[0], mean.shape[0]), -np.inf)
    for k in range(mean.shape[0]):
        if np.isfinite(var[k]).all() and np.isfinite(mean[k]).all():
            out[:, k] = gaussian_log_density(Y, mean[k], var[k])
    return out


def learned_one_step_log_density(
    result: StatesResult,
    segments: Sequence[np.ndarray],
    *,
    difference: bool = False,
    max_draws: int = HELDOUT_DRAWS,
) -> dict:
    """The learned states' one-step predictive density of held-out latent segments.

    For each of ``M`` posterior draws ``(s, θ, P)`` (at most ``max_draws``, evenly spaced over
    the chains), each state's GP conditioned on that draw's labels
    (:func:`~bayes_gpdm.inference.states.state_predictive`) gives every held-out transition's
    density ``e_tk`` under state ``k``, and the forward filter over ``P``
    (:func:`~bayes_gpdm.inference.hmm.one_step_log_densities`; the first state from ``P``'s
    stationary distribution) gives ``ℓ_mt = log p_m(z_{t+1} | z_1 .. z_t)``. A transition
    scores the posterior predictive ``ℓ_t = log (1/M) Σ_m exp ℓ_mt``. Each segment is its own
    (no transition joins two). The GP models' ``log p(z_{t+1} | z_t)`` is this quantity for a
    model that is Markov in ``z_t``; the AR-HMM's is the same filter at its MAP fit.

    Returns:
        ``{"total", "mean_per_transition", "per_transition" (n,), "num_transitions",
        "num_draws"}`` (the keys of :func:`~bayes_gpdm.metrics.one_step_log_density`, and
        ``M``).
    """
    segs = [np.asarray(z, dtype=np.float64) for z in segments]
    segs = [z for z in segs if z.ndim == 2 and z.shape[0] >= 2]
    if not segs:
        raise BayesGPDMError("no held-out transition: every segment needs two frames or more")
    problem = result.problem
    if segs[0].shape[1] != problem.X.shape[1]:
        raise BayesGPDMError(
            f"held-out latents have d = {segs[0].shape[1]}, the model {problem.X.shape[1]}"
        )
    K, T = problem.num_states, problem.num_transitions
    states = result.states.reshape(-1, T)
    total = states.shape[0]
    pick = np.unique(np.linspace(0, total - 1, min(total, int(max_draws))).round().astype(int))
    theta = {n: np.asarray(v).reshape(total, *np.shape(v)[2:]) for n, v in result.theta.items()}
    P = np.asarray(result.transition_matrix).reshape(total, K, K)
    X = np.concatenate([z[:-1] for z in segs])
    Y = np.concatenate([z[1:] for z in segs])
    bounds = np.cumsum([0] + [z.shape[0] - 1 for z in segs])
    ell = np.empty((pick.size, X.shape[0]))
    for i, m in enumerate(pick):
        mean, var = state_predictive(
            problem, states[m], {n: v[m] for n, v in theta.items()}, X, difference=difference
        )
        e = state_log_densities(mean, var, Y)
        spans = zip(bounds[:-1], bounds[1:], strict=True)
        ell[i] = np.concatenate([one_step_log_densities(e[a:b], P[m]) for a, b in spans])
    per = logsumexp(ell, axis=0) - np.log(pick.size)
    return {
        "total": float(per.sum()),
        "mean_per_transition": float(per.mean()),
        "per_transition": per,
        "num_transitions": int(per.size),
        "num_draws": int(pick.size),
    }


def mode_labels(inferred: InferredStates, fm: FittedModels) -> list[ContactLabels]:
    """Per-frame labels of every training clip from the posterior mode of each transition.

    A frame gets the mode of the transition it starts; an open clip's last frame (which starts
    none) gets its previous frame's. States are named ``state0 .. state{K-1}`` with the contact
    state each matches, e.g. ``state1_left``, so that the labels read as what they are.
    """
    K = inferred.num_states
    flat = inferred.result.states.reshape(-1, inferred.result.states.shape[-1])
    counts = np.stack([(flat == k).sum(0) for k in range(K)])
    mode = np.argmax(counts, axis=0)
    alphabet = tuple(
        f"state{k}" if n is None else f"state{k}_{n}" for k, n in enumerate(inferred.names.names)
    )
    out, start = [], 0
    clips = [c for c in fm.clips if c.latents.shape[0] + int(c.cyclic) >= 2]
    for clip, n in zip(clips, inferred.lengths, strict=True):
        s = mode[start : start + n]
        start += n
        frames = clip.latents.shape[0]
        states = s[:frames] if clip.cyclic else np.append(s, s[-1])
        lab = clip.labels
        out.append(ContactLabels(lab.end_effectors, lab.in_contact, states, alphabet))
    return out


def learned_fitted(fm: FittedModels, inferred: InferredStates) -> FittedModels:
    """``fm``'s training set fitted again with the learned states' posterior-mode labels
    (:func:`mode_labels`) in place of the contact states: its ``switched`` model is the switched
    GPDM *by inference* (one GP per learned state, a classifier of them), everything else
    (latent map, unswitched model, contacts) as ``fm``'s. The labels are a plug-in: their
    posterior spread is in ``inferred``, not in this model.
    """
    return refit_switched(fm, mode_labels(inferred, fm))


def parse_states_option(text: str) -> int:
    """``K`` of a ``--states`` value: ``infer`` (``0``: as many states as the switched model
    keeps) or ``infer:K`` with ``K >= 1``.

    >>> parse_states_option("infer"), parse_states_option("infer:3")
    (0, 3)
    """
    head, sep, k = str(text).partition(":")
    if head == "infer" and (not sep or k.isdigit() and int(k) >= 1):
        return int(k) if sep else 0
    raise BayesGPDMError(f"expected infer or infer:K with K >= 1, got {text!r}")


@dataclass(frozen=True)
class StatesSettings:
    """The learned-states stage of a report (``report --states infer[:K]``; :func:`learn_states`).

    Attributes:
        num_states: ``K``; ``0`` (default) as many as the switched model keeps.
        num_sweeps: kept sweeps per chain (as many again are warm-up).
        num_chains: independent chains (for R-hat).
        kappa: the sticky Dirichlet prior's extra weight on staying.
        arhmm_restarts: EM restarts of the AR-HMM baseline beside them (:func:`arhmm_baseline`,
            with the same ``K`` and ``kappa``); ``0``: no baseline.
        arhmm_covariance: the baseline's noise covariance per state, ``"full"`` or
            ``"diagonal"``.
    """

    num_states: int = 0
    num_sweeps: int = 400
    num_chains: int = 4
    kappa: float = DEFAULT_KAPPA
    arhmm_restarts: int = 8
    arhmm_covariance: str = "full"


@dataclass(frozen=True)
class LearnedStates:
    """The learned states of a training set and the switched model fitted on them
    (:func:`learn_states`).

    Attributes:
        inferred: the states' posterior (:func:`infer_states`).
        fitted: the training set fitted on the posterior mode's labels (:func:`learned_fitted`).
        metrics: the mean rollout's metrics of that switched model and its held-out density,
            as ``compare`` gives them (:func:`~bayes_gpdm.experiment.fit.model_record`).
        seconds: wall time of the sampler and the fit.
        baseline: the AR-HMM with as many states on the same latents
            (:func:`arhmm_baseline`; ``None``: not fitted).
    """

    inferred: InferredStates
    fitted: FittedModels
    metrics: dict
    seconds: float
    baseline: ARHMMBaseline | None = None

    def summary(self) -> dict:
        """JSON-ready: :meth:`InferredStates.summary`, ``switched_on_learned`` (the metrics) and
        ``arhmm`` (:meth:`ARHMMBaseline.summary`, or ``None``).
        """
        return self.inferred.summary() | {
            "switched_on_learned": self.metrics,
            "seconds": self.seconds,
            "arhmm": None if self.baseline is None else self.baseline.summary(),
        }


def learn_states(
    fm: FittedModels,
    settings: StatesSettings,
    *,
    seed: int | Sequence[int],
    heldout: Motion | Sequence[Motion] | None = None,
    arhmm_seed: int = 0,
) -> LearnedStates:
    """Learn states on ``fm``'s training set (:func:`infer_states`) and fit and measure the
    switched model on their posterior mode (:func:`learned_fitted`), as ``compare --states``
    does; with ``settings.arhmm_restarts``, fit the AR-HMM baseline with as many states beside
    them (:func:`arhmm_baseline`, its restarts seeded by ``arhmm_seed``).
    """
    t0 = time.perf_counter()
    inf = infer_states(
        fm,
        settings.num_states or fm.switched.num_states,
        num_sweeps=settings.num_sweeps,
        num_chains=settings.num_chains,
        seed=seed,
        kappa=settings.kappa,
        heldout=heldout,
    )
    learned = learned_fitted(fm, inf)
    metrics = model_record(learned, "switched", heldout)
    seconds = time.perf_counter() - t0
    baseline = None
    if settings.arhmm_restarts:
        baseline = arhmm_baseline(
            fm,
            inf.num_states,
            heldout,
            kappa=settings.kappa,
            num_restarts=settings.arhmm_restarts,
            seed=arhmm_seed,
            covariance=settings.arhmm_covariance,
        )
    return LearnedStates(inf, learned, metrics, seconds, baseline)


def state_probabilities(inferred: InferredStates) -> np.ndarray:
    """``p(s_t = k | data)`` of every training transition over every draw, ``(T, K)``."""
    flat = inferred.result.flat_states()
    return np.stack([(flat == k).mean(axis=0) for k in range(inferred.num_states)], axis=1)


@dataclass(frozen=True)
class ARHMMBaseline:
    """The AR-HMM baseline on a training set (:func:`arhmm_baseline`).

    Attributes:
        fit: the fitted AR-HMM (its Viterbi states, parameters and log likelihood).
        names: each AR-HMM state's best-matching contact state and the agreement of the Viterbi
            states (one "draw").
        heldout: the held-out one-step log density, the keys of
            :func:`~bayes_gpdm.experiment.fit.heldout_metrics` (``None``: no held-out clip).
    """

    fit: ARHMMFit
    names: StateNames
    heldout: dict | None

    def summary(self) -> dict:
        """JSON-ready: the fit, per state its name and fraction, the agreement, held-out."""
        f = self.fit
        n = f.states.size
        return {
            "model": "arhmm",
            "num_states": f.num_states,
            "stickiness": f.stickiness,
            "prior_weight": f.prior_weight,
            "covariance": f.covariance,
            "restarts": int(f.restart_log_posteriors.size),
            "restart_log_posteriors": [float(v) for v in f.restart_log_posteriors],
            "log_likelihood": f.log_likelihood,
            "log_likelihood_per_transition": f.log_likelihood / n,
            "log_posterior": f.log_posterior,
            "em_iterations": f.iterations,
            "converged": f.converged,
            "states": [
                {
                    "state": k,
                    "matches": self.names.names[k],
                    "fraction": float(np.mean(f.states == k)),
                    "stay_probability": float(f.transition_matrix[k, k]),
                }
                for k in range(f.num_states)
            ],
            "agreement": {
                "names": list(self.names.names),
                "accuracy": float(self.names.accuracy[0]),
                "ari": float(self.names.ari[0]),
            },
            "heldout": self.heldout,
            "viterbi_states": [int(k) for k in f.states],
        }


def arhmm_baseline(
    fm: FittedModels,
    num_states: int,
    heldout: Motion | Sequence[Motion] | None = None,
    *,
    kappa: float = DEFAULT_KAPPA,
    num_restarts: int = 8,
    seed: int = 0,
    covariance: str = "full",
) -> ARHMMBaseline:
    """Fit the ``K``-state AR-HMM to ``fm``'s latent segments (each clip its own, a cyclic clip
    closed) and score it as the learned states are scored.

    Args:
        fm: the fitted training set (its latent segments and labels).
        num_states: ``K``.
        heldout: clips of the same skeleton, mapped by ``fm``'s latent map, each its own segment
            (none closed), for the one-step predictive density.
        kappa: the sticky Dirichlet's extra weight on staying (as the learned states').
        num_restarts: EM restarts (the best log posterior kept).
        seed: seeds the restarts.
        covariance: each state's noise covariance, ``"full"`` or ``"diagonal"``
            (:func:`~bayes_gpdm.inference.arhmm.fit_arhmm`).
    """
    fit = fit_arhmm(
        fm.segments,
        num_states,
        stickiness=kappa,
        num_restarts=num_restarts,
        seed=seed,
        covariance=covariance,
    )
    names = name_states(
        fit.states[None],
        transition_contact_states(fm),
        tuple(fm.labels.alphabet),
        num_states=num_states,
    )
    none = heldout is None or (not isinstance(heldout, Motion) and not list(heldout))
    held = None if none else heldout_table(fm, heldout, fit.one_step_log_density)
    return ARHMMBaseline(fit, names, held)


__all__ = [
    "ARHMMBaseline",
    "parse_states_option",
    "HELDOUT_DRAWS",
    "arhmm_baseline",
    "InferredStates",
    "LearnedStates",
    "StatesSettings",
    "infer_states",
    "learn_states",
    "learned_fitted",
    "learned_one_step_log_density",
    "mode_labels",
    "state_log_densities",
    "state_probabilities",
    "transition_contact_states",
]
