"""The Bayesian experiment end to end: ``fit → sample → predict → score → summarise``.

>>> from bayes_gpdm.experiment.run import posterior_compare   # doctest: +SKIP
>>> pc = posterior_compare(motion, labels, QUICK, seed=0)      # doctest: +SKIP
>>> pc.summary["switched"]["metrics"]["simulations"]  # doctest: +SKIP

(minutes: not run as a doctest.)

Each stage returns a frozen result (:mod:`~bayes_gpdm.experiment.sample`,
:mod:`~bayes_gpdm.experiment.predict`, :mod:`~bayes_gpdm.experiment.score`,
:mod:`~bayes_gpdm.experiment.summary`); :func:`posterior_compare` joins them into one
:class:`PosteriorComparison` per training set (one clip or several), which the report reads and
never changes. The references a reader compares with (the training clips' own metrics, the
paper's Figure 1 data, the data overview) are computed here, not in the report. With several
training clips they are stated for the training set: the clips' own metrics pooled
(:func:`~bayes_gpdm.experiment.fit.pool_metrics`, each clip weighted by its transitions; each
clip's in ``References.per_clip``), Figure 1 over every clip's frames (one PCA, the foot errors
of all frames), the overview with every clip.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..latent import foot_error_by_dimension
from ..motion.motion import ContactLabels, Motion
from .fit import (
    FittedModels,
    clip_metrics,
    clip_weights,
    closure_record,
    fit_models,
    heldout_latents,
    pool_metrics,
)
from .predict import ModelPredictive, metric_row, predict
from .sample import ModelDraws, PosteriorSettings, sample
from .score import ModelScores, score
from .states import LearnedStates, learn_states
from .streams import Streams
from .summary import heldout_list, inference_data, summarise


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
    heldout_pit = property(lambda self: self.scores.heldout_pit)
    loo_pit = property(lambda self: self.scores.loo_pit)


@dataclass(frozen=True)
class References:
    """What a reader compares the models with, all from the data.

    Attributes:
        training: the training clips' own metrics, flattened as the per-draw metrics (several
            clips: pooled, each weighted by its transitions).
        figure1: the paper's Figure 1 data (foot error against latent dimension, every
            training clip's frames).
        overview: training-set facts (each clip's too), states and their fractions, latent
            energy.
        per_clip: ``{clip: metrics}``, each training clip's own (one entry for one clip).
    """

    training: dict
    figure1: dict
    overview: dict
    per_clip: dict = field(default_factory=dict)


@dataclass(frozen=True)
class PosteriorComparison:
    """Every model's posterior on a training set, with their summary (see
    :func:`posterior_compare`); ``models`` in display order (the two of
    :data:`~bayes_gpdm.experiment.MODELS`, and :data:`~bayes_gpdm.experiment.LEARNED` with
    learned states); ``heldout``: the held-out clips (a tuple, empty for none).
    """

    fitted: FittedModels
    settings: PosteriorSettings
    models: dict[str, ModelPosterior]
    summary: dict
    references: References
    heldout: tuple[Motion, ...] = ()
    stage_seconds: dict | None = None  # wall seconds of each stage, in order (not a result)
    learned: LearnedStates | None = None  # the learned-states stage (settings.states)


def references(fm: FittedModels) -> References:
    """The training clips' metrics, Figure 1 and the data overview (see :class:`References`)."""
    lab, d = fm.labels, fm.latent_map.latent_dim
    states = np.concatenate([c.labels.states for c in fm.clips])
    frames = int(sum(c.motion.num_frames for c in fm.clips))
    own = clip_metrics(fm)
    overview = {
        "clip": ", ".join(fm.clip_names),
        "clips": [
            {
                "name": c.name,
                "frames": int(c.motion.num_frames),
                "frame_rate": float(c.motion.frame_rate),
                **closure_record(c),
                "transitions": int(w),
            }
            for c, w in zip(fm.clips, clip_weights(fm), strict=True)
        ],
        "frames": frames,
        "frame_rate": float(fm.motion.frame_rate),
        "duration_s": float(sum(c.motion.num_frames / c.motion.frame_rate for c in fm.clips)),
        "cyclic": bool(all(c.cyclic for c in fm.clips)),
        "rollout_start": f"{fm.motion.name}, frame 0",
        "states": list(lab.alphabet),
        "state_fraction": {s: float(np.mean(states == i)) for i, s in enumerate(lab.alphabet)},
        "model_states": list(fm.switched.alphabet),
        "dropped_states": list(fm.switched.dropped),
        "end_effectors": list(fm.effectors),
        "pose_dim": int(fm.features.layout.pose_dim),
        "latent_dim": int(d),
        "energy": float(fm.latent_map.energy[d - 1]),
    }
    return References(
        training=metric_row(pool_metrics(own, clip_weights(fm))),
        figure1=foot_error_by_dimension(
            [c.features for c in fm.clips],
            effectors=tuple(fm.effectors),
            scale=np.asarray(fm.latent_map.scale),
        ),
        overview=overview,
        per_clip={c.name: metric_row(m) for c, m in zip(fm.clips, own, strict=True)},
    )


def assemble(post, predictive, scores, heldout=None) -> PosteriorComparison:
    """Join the stages' results into one :class:`PosteriorComparison` (stage 5 included);
    ``heldout``: the held-out clip or clips scored.
    """
    held = heldout_list(heldout)
    summary = summarise(post, predictive, scores, held)
    models = {
        m: ModelPosterior(
            m,
            post.models[m],
            predictive[m],
            scores[m],
            summary[m],
            inference_data(post, m, predictive[m], scores[m]),
        )
        for m in post.models
    }
    return PosteriorComparison(
        post.fitted, post.settings, models, summary, references(post.fitted), tuple(held)
    )


def posterior_compare(
    motion: Motion | Sequence[Motion],
    labels: ContactLabels | Sequence[ContactLabels],
    settings: PosteriorSettings | None = None,
    *,
    seed: int,
    heldout: Motion | Sequence[Motion] | None = None,
    backend_path: str | os.PathLike | None = None,
    progress: bool = False,
) -> PosteriorComparison:
    """Fit, sample, predict, score and summarise both models on a training set; with
    ``settings.states``, learn states without labels
    (:func:`~bayes_gpdm.experiment.states.learn_states`; ``summary["learned_states"]``) and
    run the switched model on their labels as the third model,
    :data:`~bayes_gpdm.experiment.LEARNED`, through every stage.

    Args:
        motion: the training clip, or a list of clips of one skeleton (one latent map, one
            segment per clip; :func:`~bayes_gpdm.experiment.fit.fit_models`).
        labels: its contact states (one per clip).
        settings: :class:`~bayes_gpdm.experiment.sample.PosteriorSettings` (default: a real run).
        seed: seed of every random choice (:mod:`~bayes_gpdm.experiment.streams`).
        heldout: a clip, or a list of clips, of the same skeleton for the held-out log
            predictive density (reported pooled and per clip).
        backend_path: HDF5 file for the emcee chains; an interrupted run resumes from it.
        progress: progress bars.
    """
    settings = settings or PosteriorSettings()
    clock = StageClock(progress)
    with clock("fit"):
        fm = fit_models(motion, labels, settings.fit)
        held = heldout_list(heldout)
        Zh = [heldout_latents(fm, h) for h in held] or None  # before sampling: fails early
    learned = None
    if settings.states is not None:  # before sampling: its fit is the third model's
        with clock("states"):
            streams = Streams(seed)
            learned = learn_states(
                fm,
                settings.states,
                seed=streams.entropy("states"),
                heldout=held or None,
                arhmm_seed=int(streams.rng("arhmm").integers(2**31 - 1)),
            )
    with clock("sample"):
        post = sample(
            fm,
            settings,
            seed=seed,
            backend_path=backend_path,
            progress=progress,
            learned=None if learned is None else learned.fitted,
        )
    with clock("predict"):
        pred = predict(post, progress=progress)
    with clock("score"):
        scores = score(post, Zh, backend_path=backend_path, progress=progress)
    with clock("summarise"):
        pc = assemble(post, pred, scores, held)
    if learned is not None:
        pc = dataclasses.replace(
            pc, learned=learned, summary=pc.summary | {"learned_states": learned.summary()}
        )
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
