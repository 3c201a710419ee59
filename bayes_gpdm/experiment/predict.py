"""Stage 3, predict: the posterior predictive of every model, decoded to world feet and measured.

For the ``num_draws`` draws of :mod:`~bayes_gpdm.experiment.sample`, trajectories of
``num_steps`` steps from the first training clip's first latent point at each level of
:data:`KINDS` (θ alone, θ and the dynamics function, the full process with noise;
:func:`~bayes_gpdm.predictive.simulate.rollouts_over_draws`), with the same draw count and PRNG
keys (streams ``predictive/functions`` and ``predictive``) for both models; the representative
rollout is the mean rollout at the posterior median θ with the ML classifier. Every trajectory is
decoded to world points; one that leaves the training region is *diverged*
(:data:`DIVERGED_FACTOR`) and counts only in the ``diverged`` fraction; the others are summarised
as per-time quantile bands of the feet and measured by every metric of
:func:`~bayes_gpdm.experiment.fit.rollout_metrics`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from ..features.pose import PoseFeatures
from ..kinematics.fk import point_index
from ..latent.pca import reconstruct
from ..metrics import left_training_region
from ..predictive import rollouts_over_draws, transition_set
from ..predictive.feet import decode_latents, foot_bands
from ..switching.classifier import state_logits_mean
from . import KINDS
from .fit import FittedModels, Rollout, rollout_metrics, training_positions
from .sample import ModelDraws, Posteriors
from .streams import Streams

#: A trajectory has diverged when it goes farther from the training latent curve than this many
#: training amplitudes (:func:`~bayes_gpdm.metrics.left_training_region`); the fraction of
#: diverged draws is the ``diverged`` metric, and a diverged draw is excluded from every other
#: metric and from the foot bands.
DIVERGED_FACTOR = 3.0
# The levels of the posterior predictive (KINDS, from the package); each adds a source of
# uncertainty:
# * mean_rollouts: θ alone -- the mean rollout z_{t+1} = μ_θ(z_t) of each θ draw;
# * functions: θ and the dynamics function -- a function-consistent GP draw of f along the path,
#   without the process noise;
# * simulations: the full generative process -- the same with the noise ε_t at each step.
#: What each level of :data:`~bayes_gpdm.experiment.KINDS` is called in figures and tables.
KIND_LABELS = {
    "mean_rollouts": "θ draws (mean rollouts)",
    "functions": "function draws (no process noise)",
    "simulations": "full process (function draws with process noise)",
}


@dataclass(frozen=True)
class Trajectories:
    """Trajectories of one kind: ``latents (num_draws, num_steps, latent_dim)``, ``states
    (num_draws, num_steps)``, world ``positions (num_draws, num_steps, num_points, 3)``.
    """

    latents: np.ndarray
    states: np.ndarray
    positions: np.ndarray


@dataclass(frozen=True)
class ModelPredictive:
    """One model's posterior predictive.

    Attributes:
        levels: ``{kind: Trajectories}`` for every kind of :data:`KINDS`.
        median: the mean rollout at the posterior median θ (one draw).
        bands: ``{kind: foot bands}`` (:func:`~bayes_gpdm.predictive.feet.foot_bands`) over the
            draws that did not diverge.
        metric_draws: ``{kind: {metric: (num_draws,)}}``.
        diverged: ``{kind: (num_draws,) booleans}``, the draws excluded as diverged.
    """

    levels: dict
    median: Trajectories
    bands: dict
    metric_draws: dict
    diverged: dict

    @property
    def mean(self) -> Trajectories:
        """The mean rollouts per draw (``levels["mean_rollouts"]``)."""
        return self.levels["mean_rollouts"]

    @property
    def sim(self) -> Trajectories:
        """The full-process simulations per draw (``levels["simulations"]``)."""
        return self.levels["simulations"]


def metric_row(metrics: dict) -> dict[str, float]:
    """The scalar metrics of one rollout, flattened to ``name -> float``."""
    row = {
        "foot_skating_ratio": metrics["foot_skating_ratio"],
        "mean_contact_speed_m_s": metrics["mean_contact_speed_m_s"],
        "cycle_persistence": metrics["cycle_persistence"],
        "distance_to_training_curve": metrics["distance_to_training_curve"].get("mean", np.nan),
    }
    for state, s in metrics["contact_durations_s"].items():
        row[f"contact_duration_mean_s.{state}"] = (
            np.nan if s.get("mean") is None else float(s["mean"])
        )
    for state, v in metrics["contact_state_fraction"].items():
        row[f"contact_state_fraction.{state}"] = v
    return {k: float(np.nan if v is None else v) for k, v in row.items()}


def diverged_draws(fm: FittedModels, latents) -> np.ndarray:
    """``(num_draws,)`` booleans: the draw's trajectory left the training region (or overflowed)."""
    return np.asarray(
        left_training_region(latents, fm.segments, DIVERGED_FACTOR),  # every training clip
        dtype=bool,
    ).reshape(-1)


def metrics_over_draws(fm: FittedModels, latents, states, positions, switched, diverged) -> dict:
    """``{metric: (num_draws,)}`` of trajectories, ``diverged`` 0/1 for every draw and every
    other metric ``NaN`` (missing) for a diverged draw: a trajectory that left the data's region
    counts only in the diverged fraction (when every draw diverged, every other metric is
    missing).
    """
    rows = []
    names = None
    for m in range(latents.shape[0]):
        if diverged[m]:
            rows.append(None)
            continue
        values = np.asarray(reconstruct(fm.latent_map, jnp.asarray(latents[m])))
        ro = Rollout(
            latents[m],
            states[m] if switched else None,
            PoseFeatures(values, fm.features.origin, fm.features.layout),
            positions[m],
        )
        row = metric_row(rollout_metrics(fm, ro)) | {"diverged": 0.0}
        rows.append(row)
        names = names or list(row)
    if names is None:  # every draw diverged: the metrics' names from the first clip's own
        c = fm.clips[0]
        own = Rollout(c.latents, None, c.features, training_positions(fm, 0))
        names = list(metric_row(rollout_metrics(fm, own)) | {"diverged": 0.0})
    nan_row = {k: np.nan for k in names} | {"diverged": 1.0}
    rows = [nan_row if r is None else r for r in rows]
    return {k: np.array([r.get(k, np.nan) for r in rows]) for k in names}


def foot_indices(fm: FittedModels) -> dict[str, int]:
    """World-point index of each contact effector."""
    return {e: point_index(fm.features.layout.skeleton, e) for e in fm.effectors}


def predict_model(
    fm: FittedModels, draws: ModelDraws, settings, streams: Streams, progress: bool = False
) -> ModelPredictive:
    """The posterior predictive of one model at every level of :data:`KINDS`."""
    spec = draws.spec
    data = transition_set(spec.per_state)
    common = dict(
        difference=fm.settings.difference,
        progress=progress,
        method=settings.simulation,
        num_frequencies=settings.num_frequencies,
    )
    if spec.num_states > 1:
        common["classify"] = state_logits_mean
    run = dict(
        theta_draws=draws.theta_draws, data=data, z0=fm.latents[0], num_steps=settings.num_steps
    )
    clf = dict(
        classifier_params=draws.classifier_params, batched_classifier=draws.batched_classifier
    )
    how = {
        "mean_rollouts": dict(kind="mean"),
        "functions": dict(
            kind="simulate", key=streams.key("predictive/functions"), process_noise=False
        ),
        "simulations": dict(
            kind="simulate", key=streams.key("predictive"), process_noise=settings.process_noise
        ),
    }
    runs = {
        k: rollouts_over_draws(**run, **how[k], desc=f"{spec.name} {k}", **common, **clf)
        for k in KINDS
    }
    ml = {} if spec.classifier is None else {"classifier_params": spec.classifier.params}
    med = rollouts_over_draws(
        **{**run, "theta_draws": {k: v[None] for k, v in draws.median_theta.items()}},
        kind="mean",
        **{**common, "progress": False},
        **ml,
    )
    layout, origin = fm.features.layout, fm.features.origin
    traj = {
        k: Trajectories(
            r.latents, r.states, decode_latents(fm.latent_map, layout, origin, r.latents)
        )
        for k, r in runs.items()
    }
    med_pos = decode_latents(fm.latent_map, layout, origin, med.latents)
    feet = foot_indices(fm)
    switched = spec.num_states > 1
    div = {k: diverged_draws(fm, t.latents) for k, t in traj.items()}
    return ModelPredictive(
        levels=traj,
        median=Trajectories(med.latents[0], med.states[0], med_pos[0]),
        bands={
            k: foot_bands(np.where(div[k][:, None, None, None], np.nan, t.positions), feet)
            for k, t in traj.items()
        },
        metric_draws={
            k: metrics_over_draws(fm, t.latents, t.states, t.positions, switched, div[k])
            for k, t in traj.items()
        },
        diverged=div,
    )


def predict(post: Posteriors, *, progress: bool = False) -> Mapping[str, ModelPredictive]:
    """Stage 3: the posterior predictive of every model (same draws count and keys for all)."""
    streams = Streams(post.seed)
    return {
        m: predict_model(post.fitted, d, post.settings, streams, progress)
        for m, d in post.models.items()
    }


__all__ = [
    "DIVERGED_FACTOR",
    "KINDS",
    "KIND_LABELS",
    "ModelPredictive",
    "Trajectories",
    "diverged_draws",
    "foot_indices",
    "metric_row",
    "metrics_over_draws",
    "predict",
    "predict_model",
]
