"""The paper's experiment: fit unswitched and switched GP dynamics to a clip, roll both out,
and measure them on equal terms.

Pipeline: motion -> pose features q_t (isolated one-frame glitches of the root's rates replaced
by :func:`~bayes_gpdm.features.clean.despike` unless ``despike=False``) -> PCA latent z_t (f) ->
GP dynamics (one GP, or one per contact state plus a GP classifier) fitted at the posterior mode
under the samplers' priors (``point_estimate="map"``, default) or by maximum likelihood (``"ml"``,
the paper's) -> mean rollouts ``z_t = μ(z_{t-1})`` from ``z_0 = f(q_0)`` -> decoded by f⁻¹ ->
integrated root path and kinematics -> metrics (:mod:`bayes_gpdm.metrics`).

Contacts on generated motion are judged with the *training clip's* resting heights, by height
alone for the foot-skating ratio (a point is in contact below 5 cm; a transition skates when the
point is in contact at both ends and moves horizontally faster than 0.5 m/s) and by the same
labeller as the data (height and speed with hysteresis) for contact-state durations.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

import jax
import jax.numpy as jnp
import numpy as np

from ..contacts import ContactCalibration, ContactThresholds, calibrate_contacts, label_contacts
from ..dynamics.gp import predict
from ..dynamics.model import DynamicsModel, close_cycles, fit_dynamics, stack_transitions
from ..dynamics.rollout import rollout_switched
from ..errors import BayesGPDMError
from ..features.clean import DespikeReport, despike
from ..features.pose import PoseFeatures, decode, encode, feature_kinematics
from ..inference.priors import default_priors
from ..kinematics.fk import point_index
from ..latent.pca import LatentMap, fit_pca, project, reconstruct
from ..latent.scaling import column_scales
from ..metrics import (
    cycle_persistence,
    distance_to_training_curve,
    duration_summary,
    foot_skating,
    one_step_log_density,
    side_skating_ratio,
    state_durations,
)
from ..motion.motion import ContactLabels, Motion
from ..switching.classifier import state_logits_mean
from ..switching.model import SwitchedDynamics, fit_switched, single_state
from . import MODELS

#: ``latent_dim="auto"``: the largest dimension tried (capped by the clip's frames and columns).
AUTO_MAX_LATENT_DIM = 10
#: ``latent_dim="auto"``: how much more the reconstruction may skate than the clip itself.
AUTO_SKATING_TOLERANCE = 0.1
#: ``latent_dim="auto"``: the least energy the components must capture.
AUTO_MIN_ENERGY = 0.9


@dataclass(frozen=True)
class CompareSettings:
    """Settings of :func:`compare` (the dynamics' defaults follow the paper).

    ``latent_dim`` is a number of components or ``"auto"`` (:func:`choose_latent_dim`; the
    fitted models' settings hold the number chosen). ``feature_scaling`` is one of
    :data:`~bayes_gpdm.latent.scaling.FEATURE_SCALINGS`: ``"feet"`` (the default) weights each
    column by how far it moves the feet, chosen because it is the scaling whose reconstruction
    skates like the clip at the smallest dimension on the bundled walks.
    """

    latent_dim: int | str = "auto"
    num_steps: int = 1000
    method: str = "scg"
    difference: bool = False
    feature_scaling: str = "feet"
    min_transitions: int = 4
    share_hyperparameters: bool = True
    cyclic: bool | None = None  # None: from the clip (DeepMimic "wrap")
    despike: bool = True  # replace isolated glitches of the root's rates (features.clean)
    thresholds: ContactThresholds = field(default_factory=ContactThresholds)
    point_estimate: str = "map"  # or "ml" (the paper's); see POINT_ESTIMATES


#: How :func:`fit_models` estimates θ: ``"map"``, the posterior mode under the default priors
#: (:func:`~bayes_gpdm.inference.priors.default_priors`, the priors the samplers use, whose
#: linear variance is held small so that the dynamics stay bounded); ``"ml"``, maximum
#: likelihood as in the paper (on the bundled walk almost linear, and its rollouts collapse).
POINT_ESTIMATES = ("map", "ml")


@dataclass(frozen=True)
class FittedModels:
    """Both models fitted to one clip, with what is needed to generate and judge motion.

    Both are switched GPDMs (:class:`~bayes_gpdm.switching.model.SwitchedDynamics`): the
    unswitched one has one state; :meth:`model` gives either by name.
    """

    motion: Motion
    labels: ContactLabels
    features: PoseFeatures
    latent_map: LatentMap
    latents: np.ndarray
    cyclic: bool
    unswitched: SwitchedDynamics
    switched: SwitchedDynamics
    effectors: tuple[str, ...]
    rest_heights: np.ndarray
    settings: CompareSettings
    contact_calibration: ContactCalibration | None = None
    despiked: DespikeReport | None = None
    latent_choice: dict | None = None

    def model(self, name: str) -> SwitchedDynamics:
        """The model called ``name`` (one of :data:`~bayes_gpdm.experiment.MODELS`)."""
        if name not in MODELS:
            raise BayesGPDMError(f"unknown model {name!r} (expected one of {MODELS})")
        return getattr(self, name)


@dataclass(frozen=True)
class Rollout:
    """A generated trajectory: latents, model states (switched only), features, world points."""

    latents: np.ndarray
    states: np.ndarray | None
    features: PoseFeatures
    positions: np.ndarray


def model_features(motion: Motion, settings: CompareSettings):
    """The features the models see: ``encode(motion)``, despiked when ``settings.despike``.

    Returns ``(features, report)``; the report is ``None`` when despiking is off.
    """
    f = encode(motion)
    if not settings.despike:
        return f, None
    return despike(f)


def skating_ratio(features: PoseFeatures, values, effectors, rest_heights, thresholds) -> float:
    """Foot-skating ratio of feature frames ``values`` decoded from ``features.origin``."""
    layout = features.layout
    pos = feature_kinematics(layout)(jnp.asarray(values), jnp.asarray(features.origin))
    idx = [point_index(layout.skeleton, e) for e in effectors]
    res = foot_skating(
        np.asarray(pos)[:, idx],
        layout.frame_time,
        rest_heights=rest_heights,
        height_threshold=thresholds.height_on,
    )
    return float(res["any_skating_ratio"])


def choose_latent_dim(
    features: PoseFeatures, scale, effectors, rest_heights, thresholds: ContactThresholds
) -> tuple[int, dict]:
    """The ``latent_dim="auto"`` rule: the smallest ``d`` whose reconstruction skates like the clip.

    ``d`` is the smallest of ``1 .. min(AUTO_MAX_LATENT_DIM, num_frames, pose_dim)`` with

    * ``skating(f⁻¹(f(Q))) <= skating(Q) + AUTO_SKATING_TOLERANCE`` (the clip through f and
      f⁻¹ at ``d``, judged as the rollouts are), and
    * ``energy(d) >= AUTO_MIN_ENERGY``;

    the largest tried when none qualifies. No latent dynamics can skate less than the
    reconstruction, so below this ``d`` the skating of the models measures the decoder.

    Returns:
        ``(d, {"rule", "clip_skating", "tried": [{"latent_dim", "energy",
        "reconstruction_skating"}...], "met"})``.
    """
    Q = np.asarray(features.values, dtype=np.float64)
    top = min(AUTO_MAX_LATENT_DIM, *Q.shape)
    full = fit_pca(Q, top, scale=scale)
    clip = skating_ratio(features, Q, effectors, rest_heights, thresholds)
    tried, chosen = [], None
    for d in range(1, top + 1):
        lm = full._replace(components=full.components[:d])
        rec = np.asarray(reconstruct(lm, project(lm, jnp.asarray(Q))))
        sk = skating_ratio(features, rec, effectors, rest_heights, thresholds)
        e = float(full.energy[d - 1])
        tried.append({"latent_dim": d, "energy": e, "reconstruction_skating": sk})
        if sk <= clip + AUTO_SKATING_TOLERANCE and e >= AUTO_MIN_ENERGY:
            chosen = d
            break
    info = {
        "rule": (
            f"smallest d <= {top} with reconstruction skating <= clip skating + "
            f"{AUTO_SKATING_TOLERANCE} and energy >= {AUTO_MIN_ENERGY}"
        ),
        "clip_skating": clip,
        "tried": tried,
        "met": chosen is not None,
    }
    return (top if chosen is None else chosen), info


def fit_models(motion: Motion, labels: ContactLabels, settings: CompareSettings) -> FittedModels:
    """Fit the latent map and both dynamics models to a clip with per-frame state labels."""
    if labels.num_frames != motion.num_frames:
        raise BayesGPDMError(
            f"{motion.name}: {labels.num_frames} labels for {motion.num_frames} frames"
        )
    if motion.num_frames < 2 * settings.min_transitions:
        raise BayesGPDMError(
            f"{motion.name}: {motion.num_frames} frames is too short to fit (need at least "
            f"{2 * settings.min_transitions})"
        )
    cyclic = motion.loop if settings.cyclic is None else settings.cyclic
    f, despiked = model_features(motion, settings)
    # the clip's contact calibration judges generated motion (and the latent dimension's
    # reconstruction) on the training clip's terms
    cal = calibrate_contacts(motion, thresholds=settings.thresholds)
    effectors, rest = cal.effectors, cal.rest_heights
    scale = column_scales(f, settings.feature_scaling, effectors)
    choice = None
    if settings.latent_dim == "auto":
        d, choice = choose_latent_dim(f, scale, effectors, rest, settings.thresholds)
        settings = replace(settings, latent_dim=d)
    elif not isinstance(settings.latent_dim, int | np.integer) or isinstance(
        settings.latent_dim, bool
    ):
        raise BayesGPDMError(f"latent_dim must be a number or 'auto', got {settings.latent_dim!r}")
    if settings.point_estimate not in POINT_ESTIMATES:
        raise BayesGPDMError(
            f"point_estimate must be one of {POINT_ESTIMATES}, got {settings.point_estimate!r}"
        )
    map_fit = settings.point_estimate == "map"
    lmap = fit_pca(f.values, int(settings.latent_dim), scale=scale)
    Z = np.asarray(project(lmap, jnp.asarray(f.values)))
    segs = close_cycles([Z], cyclic)
    X, Y = stack_transitions(segs, difference=settings.difference)
    pooled_priors = default_priors(X, Y) if map_fit else None
    unswitched = single_state(
        fit_dynamics(
            X, Y, difference=settings.difference, method=settings.method, priors=pooled_priors
        ),
        X,
        Y,
    )
    if not map_fit:
        switched_priors = None
    elif settings.share_hyperparameters:
        switched_priors = pooled_priors  # the shared θ's prior: all transitions, as sampled
    else:
        switched_priors = default_priors  # each state's own, as sampled
    states = close_cycles([labels.states], cyclic)
    switched = fit_switched(
        segs,
        [s.astype(int) for s in states],
        labels.alphabet,
        difference=settings.difference,
        method=settings.method,
        min_transitions=settings.min_transitions,
        share_hyperparameters=settings.share_hyperparameters,
        theta0=unswitched.models[0].theta,
        priors=switched_priors,
    )
    return FittedModels(
        motion,
        labels,
        f,
        lmap,
        Z,
        cyclic,
        unswitched,
        switched,
        effectors,
        rest,
        settings,
        cal,
        despiked,
        choice,
    )


def training_positions(fm: FittedModels) -> np.ndarray:
    """World points of the clip's own frames ``(num_frames, num_points, 3)``, through the same
    decoder as the rollouts (features -> integrated root -> kinematics).
    """
    fk = feature_kinematics(fm.features.layout)
    return np.asarray(fk(jnp.asarray(fm.features.values), jnp.asarray(fm.features.origin)))


def _decode_rollout(fm: FittedModels, zs, states) -> Rollout:
    values = np.asarray(reconstruct(fm.latent_map, jnp.asarray(zs)))
    feats = PoseFeatures(values, fm.features.origin, fm.features.layout)
    pos = feature_kinematics(fm.features.layout)(jnp.asarray(values), jnp.asarray(feats.origin))
    return Rollout(
        np.asarray(zs), None if states is None else np.asarray(states), feats, np.asarray(pos)
    )


def generate(fm: FittedModels, model: str, num_steps: int | None = None) -> Rollout:
    """Mean rollout of ``"unswitched"`` or ``"switched"`` from the clip's first frame."""
    sw = fm.model(model)
    one = sw.num_states == 1
    zs, ss = rollout_switched(
        sw.posteriors,
        None if one else sw.classifier.params,
        None if one else state_logits_mean,
        jnp.asarray(fm.latents[0]),
        num_steps or fm.settings.num_steps,
        fm.settings.difference,
    )
    return _decode_rollout(fm, zs, None if one else ss)


def _predict_fn(fm: FittedModels, model: str):
    """One-step predictive ``X -> (mean, var)``, each point by its state's GP."""
    sw, difference = fm.model(model), fm.settings.difference

    def predict_fn(X):
        X = jnp.asarray(X)
        if sw.num_states == 1:
            s = np.zeros(X.shape[0], dtype=int)
        else:
            logits = jax.vmap(state_logits_mean, in_axes=(None, 0))(sw.classifier.params, X)
            s = np.asarray(jnp.argmax(logits, axis=1))
        mean = np.zeros(X.shape)
        var = np.zeros(X.shape[0])
        for k, post in enumerate(sw.posteriors):
            idx = np.flatnonzero(s == k)
            if idx.size:
                m, v = predict(post, X[idx], include_noise=True, difference=difference)
                mean[idx], var[idx] = np.asarray(m), np.asarray(v)
        return mean, var

    return predict_fn


def rollout_metrics(fm: FittedModels, ro: Rollout) -> dict:
    """Every comparison metric of one rollout (see :mod:`bayes_gpdm.metrics` for definitions)."""
    sk = fm.features.layout.skeleton
    dt = fm.features.layout.frame_time
    idx = [point_index(sk, e) for e in fm.effectors]
    sk_res = foot_skating(
        ro.positions[:, idx],
        dt,
        rest_heights=fm.rest_heights,
        height_threshold=fm.settings.thresholds.height_on,
    )
    sides = side_skating_ratio(sk_res["skating"], fm.effectors)
    gen = decode(ro.features, name=f"{fm.motion.name}_rollout")
    # judged by the training clip's calibration (rest and contact heights), not its own
    if fm.contact_calibration is not None:
        judge = {"calibration": fm.contact_calibration}
    else:
        judge = {
            "floor": 0.0,
            "clearance": dict(zip(fm.effectors, fm.rest_heights.tolist(), strict=True)),
        }
    labels = label_contacts(
        gen, fm.effectors, thresholds=fm.settings.thresholds, positions=ro.positions, **judge
    )
    durs = state_durations(labels.states, dt, len(labels.alphabet))
    out = {
        "foot_skating_ratio": float(sk_res["any_skating_ratio"]),
        "foot_skating_ratio_by_side": {k: float(v) for k, v in sides.items()},
        "mean_contact_speed_m_s": float(sk_res["pooled_mean_contact_speed"]),
        "contact_state_fraction": {
            name: float(np.mean(labels.states == i)) for i, name in enumerate(labels.alphabet)
        },
        "contact_durations_s": {
            name: duration_summary(durs[i]) for i, name in enumerate(labels.alphabet)
        },
        "cycle_persistence": float(cycle_persistence(ro.latents, fm.latents)),
        "distance_to_training_curve": {
            k: float(v)
            for k, v in distance_to_training_curve(
                ro.latents, close_cycles([fm.latents], fm.cyclic)
            ).items()
            if k != "per_point"
        },
        "finite": bool(np.all(np.isfinite(ro.positions))),
    }
    if ro.states is not None:
        sw = fm.switched
        md = state_durations(ro.states, dt, sw.num_states)
        out["model_state_durations_s"] = {
            name: duration_summary(md[i]) for i, name in enumerate(sw.alphabet)
        }
        out["model_state_fraction"] = {
            name: float(np.mean(ro.states == i)) for i, name in enumerate(sw.alphabet)
        }
    return out


def heldout_latents(fm: FittedModels, heldout: Motion) -> np.ndarray:
    """A held-out clip's latents ``f(q_t)`` under the fitted map ``(num_frames, latent_dim)``."""
    f, _ = model_features(heldout, fm.settings)
    if f.layout.columns != fm.features.layout.columns:
        raise BayesGPDMError(
            f"held-out clip {heldout.name!r} has another skeleton or feature layout"
        )
    return np.asarray(project(fm.latent_map, jnp.asarray(f.values)))


def heldout_metrics(fm: FittedModels, heldout: Motion, model: str) -> dict:
    """One-step predictive log density (nats) of a held-out clip's latent transitions."""
    res = one_step_log_density(_predict_fn(fm, model), [heldout_latents(fm, heldout)])
    return {
        "clip": heldout.name,
        "one_step_log_density_per_transition": float(res["mean_per_transition"]),
        "one_step_log_density_total": float(res["total"]),
        "num_transitions": int(res["num_transitions"]),
    }


def _fit_summary(m: DynamicsModel) -> dict:
    return {
        "log_likelihood": m.log_likelihood,
        "theta": m.theta,
        "num_transitions": m.num_transitions,
        "converged": m.converged,
    }


def model_summary(fm: FittedModels, model: str) -> dict:
    """The point fit (MAP or ML) of a model: one state's fit, or every state's with the
    classifier's accuracy.
    """
    sw = fm.model(model)
    if sw.num_states == 1:
        return _fit_summary(sw.models[0])
    return {
        "states": list(sw.alphabet),
        "dropped_states": list(sw.dropped),
        "log_likelihood": sw.log_likelihood,
        "per_state": {n: _fit_summary(m) for n, m in zip(sw.alphabet, sw.models, strict=True)},
        "classifier_train_accuracy": sw.train_accuracy,
    }


def classifier_heldout_accuracy(fm: FittedModels, heldout: Motion, labels: ContactLabels):
    """Classifier accuracy on a held-out clip's frames whose state the model knows."""
    sw = fm.switched
    Z = heldout_latents(fm, heldout)
    names = [labels.alphabet[s] for s in labels.states]
    keep = np.array([n in sw.alphabet for n in names])
    if not keep.any():
        return None
    truth = np.array([sw.alphabet.index(n) for n, k in zip(names, keep, strict=True) if k])
    pred = sw.classifier.predict_state(Z[keep])
    return float(np.mean(pred == truth))


def compare(
    motion: Motion,
    labels: ContactLabels,
    settings: CompareSettings | None = None,
    *,
    heldout: Motion | None = None,
    heldout_labels: ContactLabels | None = None,
) -> dict:
    """Fit both models, roll them out and measure them; a JSON-ready dict.

    :func:`compare_fitted` of :func:`fit_models`. Keys: ``clip``, ``settings``, ``latent``
    (energy captured), ``despiked`` (frames replaced in each rate column, or ``None`` when
    despiking is off), two references -- ``training`` (the clip itself, as the models see it:
    despiked) and ``reconstruction``
    (the clip through f and f⁻¹, which bounds what any latent dynamics can do at this latent
    dimension) -- and ``unswitched`` / ``switched``, each with every metric.
    """
    settings = settings or CompareSettings()
    return compare_fitted(fit_models(motion, labels, settings), heldout, heldout_labels)


def compare_fitted(
    fm: FittedModels, heldout: Motion | None = None, heldout_labels: ContactLabels | None = None
) -> dict:
    """:func:`compare` of models already fitted."""
    motion, labels, settings = fm.motion, fm.labels, fm.settings
    train_ro = Rollout(fm.latents, None, fm.features, training_positions(fm))
    out = {
        "clip": motion.name,
        "frames": motion.num_frames,
        "frame_rate": motion.frame_rate,
        "states": list(labels.alphabet),
        "settings": {k: v for k, v in asdict(settings).items() if k != "thresholds"},
        "latent": {
            "latent_dim": fm.latent_map.latent_dim,
            "energy": float(fm.latent_map.energy[fm.latent_map.latent_dim - 1]),
            "feature_scaling": settings.feature_scaling,
            "auto": fm.latent_choice,
        },
        "cyclic": fm.cyclic,
        "despiked": None
        if fm.despiked is None
        else {k: list(v) for k, v in fm.despiked.replaced.items()},
        "training": rollout_metrics(fm, train_ro),
        "reconstruction": rollout_metrics(fm, _decode_rollout(fm, fm.latents, None)),
    }
    for model in MODELS:
        ro = generate(fm, model)
        res = {**model_summary(fm, model), **rollout_metrics(fm, ro)}
        if heldout is not None:
            res["heldout"] = heldout_metrics(fm, heldout, model)
        out[model] = res
    if heldout is not None and heldout_labels is not None:
        out["switched"]["classifier_heldout_accuracy"] = classifier_heldout_accuracy(
            fm, heldout, heldout_labels
        )
    return out
