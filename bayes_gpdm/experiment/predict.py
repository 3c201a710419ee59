"""Stage 3, predict: the posterior predictive of every model, decoded to world feet and measured.

For the ``num_draws`` draws of :mod:`~bayes_gpdm.experiment.sample`, a mean rollout and a
function-consistent stochastic simulation of ``num_steps`` steps from the clip's first latent
point (:func:`~bayes_gpdm.predictive.simulate.rollouts_over_draws`), with the same draw count and
PRNG keys (stream ``predictive``) for both models; the representative rollout is the mean rollout
at the posterior median θ with the ML classifier. Every trajectory is decoded to world points,
summarised as per-time quantile bands of the feet, and measured by every metric of
:func:`~bayes_gpdm.experiment.fit.rollout_metrics` per draw.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from ..errors import BayesGPDMError
from ..features.pose import PoseFeatures
from ..kinematics.fk import point_index
from ..latent.pca import reconstruct
from ..predictive import rollouts_over_draws, transition_set
from ..predictive.feet import decode_latents, foot_bands
from ..switching.classifier import state_logits_mean
from .fit import FittedModels, Rollout, rollout_metrics
from .sample import ModelDraws, Posteriors
from .streams import Streams

#: A trajectory has diverged when a latent coordinate is this many training radii from the
#: training centre (the fraction of diverged draws is the ``diverged`` metric's mean).
DIVERGED_FACTOR = 10.0
#: The two kinds of predictive trajectory, in display order.
KINDS = ("mean_rollouts", "simulations")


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
        mean: mean rollouts per draw.
        sim: stochastic simulations per draw.
        median: the mean rollout at the posterior median θ (one draw).
        bands: ``{kind: foot bands}`` (:func:`~bayes_gpdm.predictive.feet.foot_bands`).
        metric_draws: ``{kind: {metric: (num_draws,)}}``.
    """

    mean: Trajectories
    sim: Trajectories
    median: Trajectories
    bands: dict
    metric_draws: dict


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


def metrics_over_draws(fm: FittedModels, latents, states, positions, switched) -> dict:
    """``{metric: (num_draws,)}`` of trajectories; an overflowed one is missing and diverged."""
    centre = fm.latents.mean(axis=0)
    radius = float(np.max(np.abs(fm.latents - centre)))
    rows = []
    names = None
    for m in range(latents.shape[0]):
        if not (np.isfinite(latents[m]).all() and np.isfinite(positions[m]).all()):
            rows.append(None)  # overflowed: every metric is missing, and the draw diverged
            continue
        values = np.asarray(reconstruct(fm.latent_map, jnp.asarray(latents[m])))
        ro = Rollout(
            latents[m],
            states[m] if switched else None,
            PoseFeatures(values, fm.features.origin, fm.features.layout),
            positions[m],
        )
        row = metric_row(rollout_metrics(fm, ro))
        # a trajectory that leaves the training region for good (the linear kernel part
        # extrapolates): its latents exceed DIVERGED_FACTOR x the training amplitude
        row["diverged"] = float(np.max(np.abs(latents[m] - centre)) > DIVERGED_FACTOR * radius)
        rows.append(row)
        names = names or list(row)
    if names is None:
        raise BayesGPDMError("every predictive trajectory overflowed: no metric can be computed")
    nan_row = {k: np.nan for k in names} | {"diverged": 1.0}
    rows = [nan_row if r is None else r for r in rows]
    return {k: np.array([r.get(k, np.nan) for r in rows]) for k in names}


def foot_indices(fm: FittedModels) -> dict[str, int]:
    """World-point index of each contact effector."""
    return {e: point_index(fm.features.layout.skeleton, e) for e in fm.effectors}


def predict_model(
    fm: FittedModels, draws: ModelDraws, settings, streams: Streams, progress: bool = False
) -> ModelPredictive:
    """The posterior predictive of one model (see the module docstring)."""
    spec = draws.spec
    data = transition_set(spec.per_state)
    common = dict(difference=fm.settings.difference, progress=progress)
    if spec.num_states > 1:
        common["classify"] = state_logits_mean
    run = dict(
        theta_draws=draws.theta_draws, data=data, z0=fm.latents[0], num_steps=settings.num_steps
    )
    clf = dict(
        classifier_params=draws.classifier_params, batched_classifier=draws.batched_classifier
    )
    mean = rollouts_over_draws(
        **run, kind="mean", desc=f"{spec.name} mean rollouts", **common, **clf
    )
    sim = rollouts_over_draws(
        **run,
        kind="simulate",
        key=streams.key("predictive"),
        process_noise=settings.process_noise,
        desc=f"{spec.name} simulations",
        **common,
        **clf,
    )
    ml = {} if spec.classifier is None else {"classifier_params": spec.classifier.params}
    med = rollouts_over_draws(
        **{**run, "theta_draws": {k: v[None] for k, v in draws.median_theta.items()}},
        kind="mean",
        **{**common, "progress": False},
        **ml,
    )
    layout, origin = fm.features.layout, fm.features.origin
    traj = {
        kind: Trajectories(
            r.latents, r.states, decode_latents(fm.latent_map, layout, origin, r.latents)
        )
        for kind, r in zip(KINDS, (mean, sim), strict=True)
    }
    med_pos = decode_latents(fm.latent_map, layout, origin, med.latents)
    feet = foot_indices(fm)
    switched = spec.num_states > 1
    return ModelPredictive(
        mean=traj["mean_rollouts"],
        sim=traj["simulations"],
        median=Trajectories(med.latents[0], med.states[0], med_pos[0]),
        bands={k: foot_bands(t.positions, feet) for k, t in traj.items()},
        metric_draws={
            k: metrics_over_draws(fm, t.latents, t.states, t.positions, switched)
            for k, t in traj.items()
        },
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
    "ModelPredictive",
    "Trajectories",
    "foot_indices",
    "metric_row",
    "metrics_over_draws",
    "predict",
    "predict_model",
]
