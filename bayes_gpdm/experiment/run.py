"""The Bayesian experiment end to end: ``fit → sample → predict → score → summarise``.

>>> from bayes_gpdm.experiment.run import posterior_compare   # doctest: +SKIP
>>> pc = posterior_compare(motion, labels, QUICK, seed=0)      # doctest: +SKIP
>>> pc.summary["switched"]["metrics"]["simulations"]  # doctest: +SKIP

(minutes: not run as a doctest.)

Each stage returns a frozen result (:mod:`~bayes_gpdm.experiment.sample`,
:mod:`~bayes_gpdm.experiment.predict`, :mod:`~bayes_gpdm.experiment.score`,
:mod:`~bayes_gpdm.experiment.summary`); :func:`posterior_compare` joins them into one
:class:`PosteriorComparison` per clip, which the report reads and never changes. The references
a reader compares with (the clip's own metrics, the paper's Figure 1 data, the data overview)
are computed here, not in the report.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import sys
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..latent import foot_error_by_dimension
from ..motion.motion import ContactLabels, Motion
from . import MODELS
from .fit import (
    FittedModels,
    Rollout,
    fit_models,
    heldout_latents,
    rollout_metrics,
    training_positions,
)
from .predict import ModelPredictive, metric_row, predict
from .sample import ModelDraws, PosteriorSettings, sample
from .score import ModelScores, score
from .summary import inference_data, summarise


@dataclass(frozen=True)
class ModelPosterior:
    """One model's posterior, predictive, scores, summary and InferenceData (for the report)."""

    name: str
    draws: ModelDraws
    predictive: ModelPredictive
    scores: ModelScores
    summary: dict
    idata: Any = field(repr=False)

    # the names the report reads
    ensemble = property(lambda self: self.draws.ensemble)
    theta_draws = property(lambda self: self.draws.theta_draws)
    median_theta = property(
        lambda self: {k: np.asarray(v).tolist() for k, v in self.draws.median_theta.items()}
    )
    classifier = property(lambda self: self.draws.classifier)
    mean_latents = property(lambda self: self.predictive.mean.latents)
    mean_states = property(lambda self: self.predictive.mean.states)
    mean_positions = property(lambda self: self.predictive.mean.positions)
    sim_latents = property(lambda self: self.predictive.sim.latents)
    sim_states = property(lambda self: self.predictive.sim.states)
    sim_positions = property(lambda self: self.predictive.sim.positions)
    median_latents = property(lambda self: self.predictive.median.latents)
    median_states = property(lambda self: self.predictive.median.states)
    median_positions = property(lambda self: self.predictive.median.positions)
    bands = property(lambda self: self.predictive.bands)
    metric_draws = property(lambda self: self.predictive.metric_draws)
    loo_pointwise = property(lambda self: self.scores.loo_pointwise)
    heldout_pointwise = property(lambda self: self.scores.heldout_pointwise)


@dataclass(frozen=True)
class References:
    """What a reader compares the models with, all from the data.

    Attributes:
        training: the clip's own metrics, flattened as the per-draw metrics.
        figure1: the paper's Figure 1 data (foot error against latent dimension).
        overview: clip facts, states and their fractions, latent energy.
    """

    training: dict
    figure1: dict
    overview: dict


@dataclass(frozen=True)
class PosteriorComparison:
    """Both models' posteriors on one clip, with their summary (see :func:`posterior_compare`)."""

    fitted: FittedModels
    settings: PosteriorSettings
    models: dict[str, ModelPosterior]
    summary: dict
    references: References
    heldout: Motion | None = None
    stage_seconds: dict | None = None  # wall seconds of each stage, in order (not a result)


def references(fm: FittedModels) -> References:
    """The clip's metrics, Figure 1 and the data overview (see :class:`References`)."""
    ro = Rollout(fm.latents, None, fm.features, training_positions(fm))
    lab, d = fm.labels, fm.latent_map.latent_dim
    overview = {
        "clip": fm.motion.name,
        "frames": int(fm.motion.num_frames),
        "frame_rate": float(fm.motion.frame_rate),
        "duration_s": float(fm.motion.num_frames / fm.motion.frame_rate),
        "cyclic": bool(fm.cyclic),
        "states": list(lab.alphabet),
        "state_fraction": {s: float(np.mean(lab.states == i)) for i, s in enumerate(lab.alphabet)},
        "model_states": list(fm.switched.alphabet),
        "dropped_states": list(fm.switched.dropped),
        "end_effectors": list(fm.effectors),
        "pose_dim": int(fm.features.layout.pose_dim),
        "latent_dim": int(d),
        "energy": float(fm.latent_map.energy[d - 1]),
    }
    return References(
        training=metric_row(rollout_metrics(fm, ro)),
        figure1=foot_error_by_dimension(
            [fm.features], effectors=tuple(fm.effectors), scale=np.asarray(fm.latent_map.scale)
        ),
        overview=overview,
    )


def assemble(post, predictive, scores, heldout=None) -> PosteriorComparison:
    """Join the stages' results into one :class:`PosteriorComparison` (stage 5 included)."""
    summary = summarise(post, predictive, scores, heldout)
    models = {
        m: ModelPosterior(
            m,
            post.models[m],
            predictive[m],
            scores[m],
            summary[m],
            inference_data(post, m, predictive[m], scores[m]),
        )
        for m in MODELS
    }
    return PosteriorComparison(
        post.fitted, post.settings, models, summary, references(post.fitted), heldout
    )


def posterior_compare(
    motion: Motion,
    labels: ContactLabels,
    settings: PosteriorSettings | None = None,
    *,
    seed: int,
    heldout: Motion | None = None,
    backend_path: str | os.PathLike | None = None,
    progress: bool = False,
) -> PosteriorComparison:
    """Fit, sample, predict, score and summarise both models on one clip.

    Args:
        motion: the training clip.
        labels: its contact states.
        settings: :class:`~bayes_gpdm.experiment.sample.PosteriorSettings` (default: a real run).
        seed: seed of every random choice (:mod:`~bayes_gpdm.experiment.streams`).
        heldout: a clip of the same skeleton for the held-out log predictive density.
        backend_path: HDF5 file for the emcee chains; an interrupted run resumes from it.
        progress: progress bars.
    """
    settings = settings or PosteriorSettings()
    clock = StageClock(progress)
    with clock("fit"):
        fm = fit_models(motion, labels, settings.fit)
        Zh = heldout_latents(fm, heldout) if heldout is not None else None  # before sampling
    with clock("sample"):
        post = sample(fm, settings, seed=seed, backend_path=backend_path, progress=progress)
    with clock("predict"):
        pred = predict(post, progress=progress)
    with clock("score"):
        scores = score(post, Zh, backend_path=backend_path, progress=progress)
    with clock("summarise"):
        pc = assemble(post, pred, scores, heldout)
    return dataclasses.replace(pc, stage_seconds=dict(clock.seconds))


class StageClock:
    """Wall time of each stage (``with clock("name"): ...``), one line per stage on stderr when
    ``progress``.
    """

    def __init__(self, progress: bool = False):
        self.progress = progress
        self.seconds: dict[str, float] = {}

    @contextlib.contextmanager
    def __call__(self, name: str):
        t0 = time.perf_counter()
        yield
        self.seconds[name] = round(time.perf_counter() - t0, 2)
        if self.progress:
            print(f"stage {name}: {self.seconds[name]:.1f} s", file=sys.stderr, flush=True)


__all__ = [
    "ModelPosterior",
    "PosteriorComparison",
    "References",
    "StageClock",
    "assemble",
    "posterior_compare",
    "references",
]
