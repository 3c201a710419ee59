"""Stage 2, sample: the hyperparameter posteriors of every model, and the draws the predictive uses.

Both models are the switched GPDM (:mod:`bayes_gpdm.dynamics.theta`): the unswitched one has one
state and a shared θ, the switched one a state per contact state with θ shared by the states or
one per state (``share_hyperparameters``). For each, emcee samples
``p(θ | Z, s) ∝ p(θ) Π_s p(Z₊^s | Z₋^s, θ_s)`` (:func:`~bayes_gpdm.inference.ensemble.
sample_switched`); given the labels the classifier's θ_c is an independent problem,
``p(θ_dyn, θ_c | Z, s) = p(θ_dyn | Z, s) p(θ_c | Z, s)``, so dynamics and classifier draws are
paired independently. ``num_draws`` draws of each are picked (without replacement when there are
enough) for the predictive, from named random streams (:mod:`bayes_gpdm.experiment.streams`).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import BayesGPDMError
from ..inference import default_priors, sample_switched
from ..inference.diagnostics import ESS_MIN
from ..inference.ensemble import CHECK_EVERY, EnsembleResult
from ..predictive.pathwise import NUM_FREQUENCIES
from ..predictive.simulate import METHODS
from . import KINDS, LEARNED, MODELS
from .fit import CompareSettings, FittedModels
from .states import StatesSettings
from .streams import Streams, classifier_stream

#: Default of :attr:`PosteriorSettings.max_refits`: most points per model refitted by MCMC (the
#: largest-``k`` of those that importance sampling could not do, see
#: :func:`~bayes_gpdm.experiment.score.refit_loo`; all in one emcee run, minutes); any other
#: point above the threshold stays flagged and the LOO check fails.
MAX_REFITS = 8


@dataclass(frozen=True)
class PosteriorSettings:
    """Settings of the Bayesian experiment (defaults: a real run; :data:`QUICK` for CI).

    Attributes:
        fit: the paper's settings (latent dimension, optimiser, thresholds...).
        num_draws: posterior draws of the predictive (the issue's M).
        num_steps: rollout length (the paper's 1,000).
        num_ensembles: independent emcee ensembles ``K`` (R-hat chains), run as one emcee
            sampler whose move keeps them apart
            (:class:`~bayes_gpdm.inference.ensemble.GroupedStretchMove`).
        max_steps: most emcee steps (the stopping rule usually stops earlier).
        check_every: emcee steps between checks of the stopping rule
            (:func:`~bayes_gpdm.inference.ensemble.sample_hyperparameters`): a run stops at the
            first check where, for every parameter, split R-hat over the ensembles ``≤ 1.01``,
            the honest bulk ESS (each ensemble's walkers concatenated) and the τ-based ESS
            ``≥ ess_target``, τ changed by ``≤ 5 %`` since the previous check and the run is at
            least ``10 τ`` long; else at ``max_steps``.
        ess_target: the bulk ESS of every parameter the stopping rule asks for (default 400).
        sample_classifier: sample the classifier's hyperparameters (else the point-fitted
            classifier): ``True``, ``False`` or ``"auto"`` (default): sample when the classifier
            has at most :data:`CLASSIFIER_MAX_POINTS` training points. Each step of its emcee run
            finds a Laplace mode over every point and state, so its cost grows with the cube of
            the points: on the five training walks (191 points) it made 200 of its steps in
            12 minutes on two loaded cores, against about 1 minute for the whole run on one walk
            (39 points).
        process_noise: simulations add the GP noise at every step.
        simulation: how function draws are made, one of
            :data:`~bayes_gpdm.predictive.simulate.METHODS`: ``"pathwise"`` (the default,
            linear in the steps) or ``"exact"`` (sequential conditioning, the reference).
        num_frequencies: random Fourier frequencies of a pathwise function draw.
        classifier_max_steps: most emcee steps of the classifier posterior.
        max_refits: most MCMC leave-one-out refits per model, for the points where PSIS fails
            (Pareto ``k > 0.7``) that importance sampling cannot do either; points beyond it
            stay flagged.
        verdict_level: the predictive level (a kind of
            :data:`~bayes_gpdm.experiment.predict.KINDS`) whose metrics the verdict compares.
            Default ``"mean_rollouts"``: on one walk cycle the function-consistent draws of
            either model leave the walk (most frames without foot contact; measured in
            ``docs/predictive-levels.md``), while the per-draw mean rollouts walk like the
            clip; the page shows every level and says which one the verdict reads.
        inducing: the solver of the dynamics likelihood in every emcee run (the posterior and
            the LOO refits; :mod:`bayes_gpdm.dynamics.inducing`): ``"auto"`` (default: exact up
            to :data:`~bayes_gpdm.dynamics.inducing.FITC_THRESHOLD` transitions per state, FITC
            with :data:`~bayes_gpdm.dynamics.inducing.AUTO_INDUCING` inducing inputs past it), an
            integer ``M ≥ 1`` (FITC with ``M`` farthest-point inducing inputs where a state has
            more than ``M`` transitions) or ``0`` / ``None`` (exact). The predictive, LOO's
            pointwise densities and the ML fit stay exact.
        states: the learned-states stage (``report --states``,
            :class:`~bayes_gpdm.experiment.states.StatesSettings`); ``None`` (default): none.
    """

    fit: CompareSettings = field(default_factory=CompareSettings)
    num_draws: int = 200
    num_steps: int = 1000
    num_ensembles: int = 4
    max_steps: int = 20_000
    check_every: int = CHECK_EVERY
    ess_target: float = ESS_MIN
    sample_classifier: bool | str = "auto"
    process_noise: bool = True
    classifier_max_steps: int = 5_000
    max_refits: int = MAX_REFITS
    verdict_level: str = "mean_rollouts"
    simulation: str = "pathwise"
    num_frequencies: int = NUM_FREQUENCIES
    inducing: int | str | None = "auto"
    states: StatesSettings | None = None

    def __post_init__(self):
        if not (
            self.inducing is None
            or self.inducing == "auto"
            or (isinstance(self.inducing, int) and self.inducing >= 0)
        ):
            raise BayesGPDMError(
                f"inducing must be 'auto', an integer >= 0 or None, got {self.inducing!r}"
            )
        if self.sample_classifier not in (True, False, "auto"):
            raise BayesGPDMError(
                f"sample_classifier must be True, False or 'auto', got {self.sample_classifier!r}"
            )
        if self.simulation not in METHODS:
            raise BayesGPDMError(f"simulation must be one of {METHODS}, got {self.simulation!r}")
        if self.num_frequencies < 1:
            raise BayesGPDMError(f"num_frequencies must be >= 1, got {self.num_frequencies}")
        if not self.ess_target > 0:
            raise BayesGPDMError(f"ess_target must be > 0, got {self.ess_target}")
        if self.max_refits < 0:
            raise BayesGPDMError(f"max_refits must be >= 0, got {self.max_refits}")
        if self.verdict_level not in KINDS:
            raise BayesGPDMError(
                f"verdict_level must be one of {KINDS}, got {self.verdict_level!r}"
            )


#: ``sample_classifier="auto"`` samples the classifier's hyperparameters up to this many training
#: points (frames of the training clips), and keeps the point-fitted classifier past it.
CLASSIFIER_MAX_POINTS = 100


def samples_classifier(settings: PosteriorSettings, num_points: int) -> bool:
    """Whether the classifier's hyperparameters are sampled for ``num_points`` training points."""
    if settings.sample_classifier == "auto":
        return num_points <= CLASSIFIER_MAX_POINTS
    return bool(settings.sample_classifier)


#: The CI / smoke-test preset: a few minutes on two cores.
QUICK = PosteriorSettings(num_draws=40, num_steps=300, max_steps=2_000, classifier_max_steps=1_000)


@dataclass(frozen=True)
class ModelSpec:
    """One model of the experiment as the switched GPDM sees it.

    Attributes:
        name: a name of :data:`~bayes_gpdm.experiment.ALL_MODELS`.
        per_state: the training transitions ``(X_s, Y_s)`` of each state.
        state_names: one name per state.
        shared: one θ for every state (else ``(num_states,)`` leaves).
        pooled: all training transitions ``(X, Y)`` in clip order (a shared θ's prior is centred
            on them).
        classifier: the ML classifier choosing the state (``None`` with one state).
        clip_order: the index in ``pooled`` of each transition of ``per_state``, state after
            state (:func:`transition_clip_order`; ``None``: not known). Two models' pointwise
            densities over the same transitions are paired through it.
    """

    name: str
    per_state: tuple[tuple[np.ndarray, np.ndarray], ...]
    state_names: tuple[str, ...]
    shared: bool
    pooled: tuple[np.ndarray, np.ndarray]
    classifier: Any = None
    clip_order: np.ndarray | None = None

    @property
    def num_states(self) -> int:
        return len(self.per_state)


def transition_clip_order(sw, pooled: tuple[np.ndarray, np.ndarray]) -> np.ndarray | None:
    """The index among ``pooled`` (every training transition in clip order) of each of
    ``sw``'s per-state transitions, state after state: the state-major order of
    :func:`~bayes_gpdm.switching.model.state_transitions`, a stable sort of the transitions by
    the model state of their source frame (``sw.frame_states``; a model of one state without
    them keeps the clip order). ``None`` when its transitions are not ``pooled`` in that order
    or it has several states and no frame states.
    """
    X, Y = (np.asarray(a) for a in pooled)
    if sw.frame_states:
        states = np.concatenate([np.asarray(s)[:-1] for s in sw.frame_states])
    elif sw.num_states == 1:
        states = np.zeros(len(X), dtype=int)
    else:
        return None
    if states.size != len(X):
        return None
    order = np.argsort(states, kind="stable")
    Xs, Ys = (np.concatenate([np.asarray(t[j]) for t in sw.transitions]) for j in (0, 1))
    if not (np.array_equal(X[order], Xs) and np.array_equal(Y[order], Ys)):
        return None
    return order


def model_spec(fm: FittedModels, name: str, sw) -> ModelSpec:
    """The model ``sw`` (a :class:`~bayes_gpdm.switching.model.SwitchedDynamics` on ``fm``'s
    latents) as the experiment's model ``name``.
    """
    pooled = fm.unswitched.transitions[0]  # every transition, in clip order
    shared = sw.num_states == 1 or fm.settings.share_hyperparameters
    return ModelSpec(
        name,
        tuple(sw.transitions),
        tuple(sw.alphabet),
        shared,
        pooled,
        sw.classifier,
        transition_clip_order(sw, pooled),
    )


def model_specs(fm: FittedModels, learned: FittedModels | None = None) -> dict[str, ModelSpec]:
    """Both models of a fit, in :data:`~bayes_gpdm.experiment.MODELS` order, and with
    ``learned`` (``fm``'s training set fitted on learned states' labels,
    :func:`~bayes_gpdm.experiment.states.learned_fitted`) its switched model as
    :data:`~bayes_gpdm.experiment.LEARNED`.
    """
    specs = {m: model_spec(fm, m, fm.model(m)) for m in MODELS}
    if learned is not None:
        if not np.array_equal(learned.latents, fm.latents):
            raise BayesGPDMError("the learned states' fit has other latents than the fit's")
        specs[LEARNED] = model_spec(fm, LEARNED, learned.switched)
    return specs


@dataclass(frozen=True)
class ModelDraws:
    """One model's posterior and the draws of its predictive.

    Attributes:
        spec: the model.
        ensemble: the emcee run of its dynamics hyperparameters.
        theta_draws: ``num_draws`` picked draws, leaves ``(num_draws,)`` or
            ``(num_draws, num_states)``.
        median_theta: posterior median of each leaf over all draws (``()`` or ``(num_states,)``).
        classifier: the emcee run of the classifier's hyperparameters (``None``: ML classifier).
        classifier_params: the classifier parameters of the predictive, one per draw when
            ``batched_classifier``.
        batched_classifier: ``classifier_params`` has a leading ``num_draws`` axis.
    """

    spec: ModelSpec
    ensemble: EnsembleResult
    theta_draws: dict[str, np.ndarray]
    median_theta: dict[str, np.ndarray]
    classifier: EnsembleResult | None = None
    classifier_params: Any = None
    batched_classifier: bool = False


@dataclass(frozen=True)
class Posteriors:
    """The result of :func:`sample`: every model's posterior, in display order (``ALL_MODELS``)."""

    fitted: FittedModels
    settings: PosteriorSettings
    seed: int
    models: Mapping[str, ModelDraws]


def model_priors(spec: ModelSpec):
    """The model's θ prior: a shared θ's centred on all transitions, a per-state θ's on each
    state's own (:func:`~bayes_gpdm.inference.default_priors`).
    """
    if spec.shared:
        return default_priors(*spec.pooled)
    return [default_priors(X, Y) for X, Y in spec.per_state]


def emcee_options(settings: PosteriorSettings, backend_path=None, progress: bool = False) -> dict:
    """The keyword arguments of every emcee run of the experiment."""
    return dict(
        num_ensembles=settings.num_ensembles,
        max_steps=settings.max_steps,
        check_every=settings.check_every,
        ess_target=settings.ess_target,
        progress=progress,
        backend_path=backend_path,
        warn=False,
        inducing=settings.inducing,
    )


def flat_draws(result: EnsembleResult) -> dict[str, np.ndarray]:
    """All draws of an ensemble run, leaves ``(num_ensembles * num_draws, ...)``."""
    th = result.theta_draws()
    return {k: np.asarray(v).reshape(-1, *np.shape(v)[2:]) for k, v in th.items()}


def pick_draws(flat: dict[str, np.ndarray], num: int, rng: np.random.Generator) -> dict:
    """``num`` of the draws (without replacement when there are enough), in draw order."""
    total = len(next(iter(flat.values())))
    idx = np.sort(rng.choice(total, size=num, replace=num > total))
    return {k: v[idx] for k, v in flat.items()}


def _sample_classifier(spec: ModelSpec, settings, streams: Streams, emcee_kw: dict):
    from ..inference.classifier_posterior import (
        classifier_params_for_draws,
        sample_classifier_hyperparameters,
    )

    Zc, Sc = np.asarray(spec.classifier.Z), np.asarray(spec.classifier.states)
    prefix = "classifier/" if spec.name == "switched" else f"{spec.name}-classifier/"
    kw = {**emcee_kw, "max_steps": settings.classifier_max_steps, "backend_prefix": prefix}
    kw.pop("inducing", None)  # the classifier's GP is not the dynamics likelihood
    seed = streams.entropy(classifier_stream(spec.name, "emcee"))
    res = sample_classifier_hyperparameters(Zc, Sc, spec.num_states, seed=seed, **kw)
    rng = streams.rng(classifier_stream(spec.name, "draws"))
    picked = pick_draws(flat_draws(res), settings.num_draws, rng)
    return res, classifier_params_for_draws(Zc, Sc, spec.num_states, picked)


def sample_model(
    spec: ModelSpec, settings: PosteriorSettings, streams: Streams, emcee_kw: dict
) -> ModelDraws:
    """The posterior of one model (see the module docstring)."""
    ens = sample_switched(
        list(spec.per_state),
        seed=streams.entropy(f"emcee/{spec.name}"),
        share_hyperparameters=spec.shared,
        priors=model_priors(spec),
        backend_prefix=f"{spec.name}/",
        **emcee_kw,
    )
    flat = flat_draws(ens)
    picked = pick_draws(flat, settings.num_draws, streams.rng(f"draws/{spec.name}"))
    median = {k: np.median(v, axis=0) for k, v in flat.items()}
    if spec.classifier is None or spec.num_states == 1:
        return ModelDraws(spec, ens, picked, median)
    if not samples_classifier(settings, len(np.asarray(spec.classifier.Z))):
        return ModelDraws(spec, ens, picked, median, None, spec.classifier.params, False)
    clf, params = _sample_classifier(spec, settings, streams, emcee_kw)
    return ModelDraws(spec, ens, picked, median, clf, params, True)


def sample(
    fm: FittedModels,
    settings: PosteriorSettings,
    *,
    seed: int,
    backend_path: str | os.PathLike | None = None,
    progress: bool = False,
    learned: FittedModels | None = None,
) -> Posteriors:
    """Stage 2: sample every model's posterior (``backend_path``: HDF5 chains, resumable);
    ``learned``: the fit on learned states' labels, whose switched model is sampled too
    (:func:`model_specs`).
    """
    emcee_kw = emcee_options(settings, backend_path, progress)
    streams = Streams(seed)
    specs = model_specs(fm, learned)
    models = {m: sample_model(spec, settings, streams, emcee_kw) for m, spec in specs.items()}
    return Posteriors(fm, settings, seed, models)


__all__ = [
    "CLASSIFIER_MAX_POINTS",
    "MAX_REFITS",
    "QUICK",
    "ModelDraws",
    "ModelSpec",
    "PosteriorSettings",
    "Posteriors",
    "emcee_options",
    "flat_draws",
    "model_priors",
    "model_spec",
    "model_specs",
    "pick_draws",
    "sample",
    "samples_classifier",
    "sample_model",
    "transition_clip_order",
]
