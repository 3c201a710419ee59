"""The paper's experiment: fit unswitched and switched GP dynamics to a training set of one or
more clips, roll both out, and measure them on equal terms.

Pipeline: motion -> pose features q_t (isolated one-frame glitches of the root's rates replaced
by :func:`~bayes_gpdm.features.clean.despike` unless ``despike=False``) -> PCA latent z_t (f) ->
GP dynamics (one GP, or one per contact state plus a GP classifier) fitted at the posterior mode
under the samplers' priors (``point_estimate="map"``, default) or by maximum likelihood (``"ml"``,
the paper's) -> mean rollouts ``z_t = μ(z_{t-1})`` from ``z_0 = f(q_0)`` -> decoded by f⁻¹ ->
integrated root path and kinematics -> metrics (:mod:`bayes_gpdm.metrics`).

Contacts on generated motion are judged with the *training set's* resting heights, by height
alone for the foot-skating ratio (a point is in contact below 5 cm; a transition skates when the
point is in contact at both ends and moves horizontally faster than 0.5 m/s) and by the same
labeller as the data (height and speed with hysteresis) for contact-state durations.

**A training set of several clips** (:func:`fit_models` with a list of motions; one
:class:`Motion` is a set of one). The clips must share one skeleton (joint names, parents, kinds,
rest offsets, end effectors) and frame rate (:func:`check_same_skeleton`). What is pooled and
what is per clip:

* one latent map f for the set: the feature scaling, PCA and the ``latent_dim="auto"`` rule
  are fitted to all clips' feature frames together (the rule's skating is pooled over the clips'
  transitions, each clip decoded from its own origin);
* one latent segment and one label segment per clip, each closed into a cycle or not by its own
  flag (``Motion.loop`` unless ``CompareSettings.cyclic`` overrides it), so no transition
  crosses a clip boundary (:attr:`FittedModels.segments`); a clip whose own flag says cyclic
  but whose seam is a jump (its closing step last -> first, in the scaled features, more than
  :data:`~bayes_gpdm.features.seam.SEAM_FACTOR` times its largest step) is left open with a
  :class:`~bayes_gpdm.features.seam.SeamWarning` (:func:`resolve_cyclic`);
* one contact calibration for the set, from all clips' foot heights and speeds pooled
  (:func:`calibrate_training_set`);
* the rollouts start from the *first* clip's first latent point and decode from its origin
  (``FittedModels.motion`` / ``latents`` / ``features`` are the first clip's); cycle
  persistence and the distance to the training curve compare with every clip's latents.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace

import jax.numpy as jnp
import numpy as np

from ..contacts import ContactCalibration, ContactThresholds, label_contacts, rename_states
from ..contacts.labels import calibrate_heights, contact_effectors, contact_signals
from ..dynamics.gp import predict
from ..dynamics.model import DynamicsModel, close_cycles, fit_dynamics, stack_transitions
from ..dynamics.rollout import rollout_switched
from ..errors import BayesGPDMError
from ..features.clean import DespikeReport, despike
from ..features.pose import PoseFeatures, decode, encode, feature_kinematics
from ..features.seam import Seam, SeamWarning, clip_seam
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
    skates like the clip at the smallest dimension on the bundled walks. ``rename`` holds the
    state renames ``(old, new)`` given for the training labels (``--rename none=flight``); the
    contact states that the metrics find on generated motion and on the clips get them too, so
    that a renamed state has one name everywhere.
    """

    latent_dim: int | str = "auto"
    num_steps: int = 1000
    method: str = "scg"
    difference: bool = False
    feature_scaling: str = "feet"
    min_transitions: int = 4
    share_hyperparameters: bool = True
    cyclic: bool | None = None  # None: each clip's own (Motion.loop, DeepMimic "wrap")
    despike: bool = True  # replace isolated glitches of the root's rates (features.clean)
    thresholds: ContactThresholds = field(default_factory=ContactThresholds)
    point_estimate: str = "map"  # or "ml" (the paper's); see POINT_ESTIMATES
    rename: tuple[tuple[str, str], ...] = ()

    def __post_init__(self):
        pairs = self.rename.items() if isinstance(self.rename, Mapping) else self.rename
        object.__setattr__(self, "rename", tuple((str(a), str(b)) for a, b in pairs))


#: How :func:`fit_models` estimates θ: ``"map"``, the posterior mode under the default priors
#: (:func:`~bayes_gpdm.inference.priors.default_priors`, the priors the samplers use, whose
#: linear variance is held small so that the dynamics stay bounded); ``"ml"``, maximum
#: likelihood as in the paper (on the bundled walk almost linear, and its rollouts collapse).
POINT_ESTIMATES = ("map", "ml")


@dataclass(frozen=True)
class TrainingClip:
    """One clip of a training set as the models see it.

    Attributes:
        motion: the clip.
        labels: its states, in the training set's alphabet.
        features: its pose features ``q_t`` (despiked when the settings say so).
        latents: ``f(q_t)`` under the set's latent map ``(num_frames, latent_dim)``.
        cyclic: its last frame leads into its first (adds the wrap transition), as used.
        despiked: what despiking replaced (``None`` when off).
        seam: its closing step and largest step in the scaled features
            (:func:`~bayes_gpdm.features.seam.clip_seam`; ``None`` when not measured).
        closure: why it is closed or open, with the seam's numbers (:func:`resolve_cyclic`).
    """

    motion: Motion
    labels: ContactLabels
    features: PoseFeatures
    latents: np.ndarray
    cyclic: bool
    despiked: DespikeReport | None = None
    seam: Seam | None = None
    closure: str = ""

    @property
    def name(self) -> str:
        return self.motion.name


@dataclass(frozen=True)
class FittedModels:
    """Both models fitted to a training set, with what is needed to generate and judge motion.

    Both are switched GPDMs (:class:`~bayes_gpdm.switching.model.SwitchedDynamics`): the
    unswitched one has one state; :meth:`model` gives either by name. ``clips`` holds every
    training clip (:class:`TrainingClip`); ``motion``, ``labels``, ``features``, ``latents``,
    ``cyclic`` and ``despiked`` are the *first* clip's (the rollouts start from its first frame
    and decode from its origin). Left empty, ``clips`` is that one clip.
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
    clips: tuple[TrainingClip, ...] = ()

    def __post_init__(self):
        if not self.clips:
            one = TrainingClip(
                self.motion, self.labels, self.features, self.latents, self.cyclic, self.despiked
            )
            object.__setattr__(self, "clips", (one,))
        object.__setattr__(self, "clips", tuple(self.clips))

    @property
    def clip_names(self) -> tuple[str, ...]:
        """The training clips' names, in training order."""
        return tuple(c.name for c in self.clips)

    @property
    def training_latents(self) -> list[np.ndarray]:
        """Every training clip's latents ``[(num_frames_i, latent_dim)]`` (not closed)."""
        return [c.latents for c in self.clips]

    @property
    def segments(self) -> list[np.ndarray]:
        """The training latent segments, one per clip, each cyclic one closed by its first frame
        (:func:`~bayes_gpdm.dynamics.model.close_cycles`): the transitions never cross clips.
        """
        return close_cycles(self.training_latents, [c.cyclic for c in self.clips])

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


def pooled_skating_ratio(
    features: Sequence[PoseFeatures], values: Sequence, effectors, rest_heights, thresholds
) -> float:
    """Foot-skating ratio of several clips together: each clip's frames ``values[i]`` decoded
    from its own ``features[i].origin``, the skating transitions of all clips over all their
    transitions, ``Σ_i r_i (n_i - 1) / Σ_i (n_i - 1)`` (no transition across clips).
    """
    n = np.array([len(v) - 1 for v in values], dtype=np.float64)
    r = np.array(
        [
            skating_ratio(f, v, effectors, rest_heights, thresholds)
            for f, v in zip(features, values, strict=True)
        ]
    )
    return float(np.sum(r * n) / np.sum(n))


def choose_latent_dim(
    features: PoseFeatures | Sequence[PoseFeatures],
    scale,
    effectors,
    rest_heights,
    thresholds: ContactThresholds,
) -> tuple[int, dict]:
    """The ``latent_dim="auto"`` rule: the smallest ``d`` whose reconstruction skates like the clip.

    ``features`` is one clip's or a training set's (a list; PCA on all frames together and the
    skating pooled by :func:`pooled_skating_ratio`). ``d`` is the smallest of
    ``1 .. min(AUTO_MAX_LATENT_DIM, num_frames, pose_dim)`` with

    * ``skating(f⁻¹(f(Q))) <= skating(Q) + AUTO_SKATING_TOLERANCE`` (the clip through f and
      f⁻¹ at ``d``, judged as the rollouts are), and
    * ``energy(d) >= AUTO_MIN_ENERGY``;

    the largest tried when none qualifies. No latent dynamics can skate less than the
    reconstruction, so below this ``d`` the skating of the models measures the decoder.

    Returns:
        ``(d, {"rule", "clip_skating", "tried": [{"latent_dim", "energy",
        "reconstruction_skating"}...], "met"})``.
    """
    feats = [features] if isinstance(features, PoseFeatures) else list(features)
    Qs = [np.asarray(f.values, dtype=np.float64) for f in feats]
    top = min(AUTO_MAX_LATENT_DIM, sum(len(q) for q in Qs), Qs[0].shape[1])
    full = fit_pca(Qs, top, scale=scale)
    clip = pooled_skating_ratio(feats, Qs, effectors, rest_heights, thresholds)
    tried, chosen = [], None
    for d in range(1, top + 1):
        lm = full._replace(components=full.components[:d])
        rec = [np.asarray(reconstruct(lm, project(lm, jnp.asarray(q)))) for q in Qs]
        sk = pooled_skating_ratio(feats, rec, effectors, rest_heights, thresholds)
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


#: Frame rates of a training set's clips may differ by this relative amount (30 vs 30.0012 Hz).
FRAME_RATE_RTOL = 1e-3
#: Rest offsets of a training set's skeletons may differ by this much (m): 0.1 mm, the rounding of
#: a file's offsets, not another body.
OFFSET_ATOL = 1e-4


def skeleton_mismatch(motion: Motion, reference: Motion) -> str | None:
    """What differs between two clips' skeletons and frame rates (``None``: nothing).

    Compared: joint names, parents, kinds, rest offsets (within :data:`OFFSET_ATOL` m), end
    effectors (names, joints, offsets) and frame rates (within :data:`FRAME_RATE_RTOL`).
    """
    a, b = motion.skeleton, reference.skeleton
    if tuple(a.names) != tuple(b.names):
        extra = [n for n in a.names if n not in b.names][:3]
        missing = [n for n in b.names if n not in a.names][:3]
        what = f"{len(a.names)} joints against {len(b.names)}"
        if extra or missing:
            what += f" (has {extra}, lacks {missing})"
        else:
            what += " (same joints in another order)"
        return f"other joints: {what}"
    if tuple(a.parents) != tuple(b.parents):
        j = next(i for i, (p, q) in enumerate(zip(a.parents, b.parents, strict=True)) if p != q)
        return f"joint {a.names[j]!r} has another parent"
    if tuple(a.kinds) != tuple(b.kinds):
        j = next(i for i, (p, q) in enumerate(zip(a.kinds, b.kinds, strict=True)) if p != q)
        return f"joint {a.names[j]!r} is {a.kinds[j]}, not {b.kinds[j]}"
    diff = np.abs(np.asarray(a.offsets) - np.asarray(b.offsets)).max(axis=1)
    if diff.max() > OFFSET_ATOL:
        j = int(np.argmax(diff))
        return f"other bone lengths (joint {a.names[j]!r} offset differs by {diff[j]:.3g} m)"
    ea, eb = a.end_effectors, b.end_effectors
    if [(e.name, e.joint) for e in ea] != [(e.name, e.joint) for e in eb]:
        return f"other end effectors ({[e.name for e in ea]} against {[e.name for e in eb]})"
    for e, f in zip(ea, eb, strict=True):
        if np.abs(np.asarray(e.offset) - np.asarray(f.offset)).max() > OFFSET_ATOL:
            return f"end effector {e.name!r} sits elsewhere on its joint"
    ra, rb = float(motion.frame_rate), float(reference.frame_rate)
    if abs(ra - rb) > FRAME_RATE_RTOL * rb:
        return f"frame rate {ra:.4g} Hz against {rb:.4g} Hz (resample with --fps)"
    return None


def check_same_skeleton(motions: Sequence[Motion]) -> None:
    """Every clip of a training set has the first clip's skeleton and frame rate.

    Raises:
        BayesGPDMError: naming the first clip that differs and what differs.
    """
    for m in motions[1:]:
        why = skeleton_mismatch(m, motions[0])
        if why is not None:
            raise BayesGPDMError(
                f"training clip {m.name!r} does not match {motions[0].name!r}: {why}; the clips "
                "of a training set must share one skeleton and frame rate"
            )


def merge_alphabets(labels: Sequence[ContactLabels]) -> list[ContactLabels]:
    """The clips' labels in one alphabet: the union of theirs, in order of first appearance."""
    alphabet: list[str] = []
    for lab in labels:
        alphabet += [a for a in lab.alphabet if a not in alphabet]
    out = []
    for lab in labels:
        remap = np.array([alphabet.index(a) for a in lab.alphabet], dtype=np.int64)
        states = remap[lab.states] if lab.states.size else lab.states
        out.append(ContactLabels(lab.end_effectors, lab.in_contact, states, tuple(alphabet)))
    return out


def calibrate_training_set(
    motions: Sequence[Motion], thresholds: ContactThresholds
) -> ContactCalibration:
    """One contact calibration for a training set: every clip's foot heights and (smoothed)
    speeds pooled frame by frame, then :func:`~bayes_gpdm.contacts.labels.calibrate_heights`
    (one clip: :func:`~bayes_gpdm.contacts.calibrate_contacts` of it). Speeds are computed
    within each clip, never across a boundary.
    """
    effectors = contact_effectors(motions[0])
    sig = [contact_signals(m, effectors, smoothing=thresholds.smoothing) for m in motions]
    y = np.concatenate([a for a, _ in sig], axis=0)
    v = np.concatenate([b for _, b in sig], axis=0)
    return ContactCalibration(effectors, *calibrate_heights(y, v, thresholds))


def resolve_cyclic(
    name: str, loop: bool, seam: Seam, cyclic: bool | None = None, *, stacklevel: int = 2
) -> tuple[bool, str]:
    """Whether a training clip is closed into a cycle, and why: ``(closed, closure)``.

    * ``cyclic=None`` (each clip's own): the clip's flag ``loop`` (``Motion.loop``), except that
      a clip marked cyclic whose seam is a jump (``seam.is_jump``) is left **open**, with a
      :class:`~bayes_gpdm.features.seam.SeamWarning` naming it and both numbers;
    * ``cyclic=True`` (``--cyclic``): closed, whatever the seam (a ``SeamWarning`` when it is a
      jump);
    * ``cyclic=False`` (``--no-cyclic``): open.

    ``closure`` says it in words, e.g. ``"open: its closing step 0.574 is 2.29x its largest step
    0.25, more than 1.5x"``; ``stacklevel`` is the warning's, as in :func:`warnings.warn` from
    here (2: the caller).
    """
    numbers = seam.describe()
    if cyclic is False:
        return False, f"open (--no-cyclic); {numbers}"
    if cyclic:
        if seam.is_jump:
            warnings.warn(
                f"training clip {name!r} is closed into a cycle as asked (--cyclic), although "
                f"its seam is a jump: {numbers} (more than {seam.factor:g}x)",
                SeamWarning,
                stacklevel=stacklevel,
            )
        return True, f"cyclic (--cyclic); {numbers}"
    if not loop:
        return False, f"open (not marked cyclic); {numbers}"
    if seam.is_jump:
        warnings.warn(
            f"training clip {name!r} is marked cyclic but its last frame does not lead into its "
            f"first: {numbers} (more than {seam.factor:g}x), so it is left open (no transition "
            "last -> first); --cyclic (cyclic=True) forces it closed",
            SeamWarning,
            stacklevel=stacklevel,
        )
        return False, f"open: {numbers}, more than {seam.factor:g}x"
    return True, f"cyclic: {numbers}"


def closure_record(clip: TrainingClip) -> dict:
    """What the summaries record of a clip's closing: ``cyclic`` as used, the seam's
    ``seam_step`` (last -> first) and ``max_step`` (largest inside the clip; both ``None`` when
    not measured) and ``closure``, why (:func:`resolve_cyclic`).
    """
    sm = clip.seam
    return {
        "cyclic": bool(clip.cyclic),
        "seam_step": None if sm is None else float(sm.closing_step),
        "max_step": None if sm is None else float(sm.max_step),
        "closure": clip.closure or ("cyclic" if clip.cyclic else "open"),
    }


def _as_list(x, kind):
    return [x] if isinstance(x, kind) else list(x)


def fit_models(
    motion: Motion | Sequence[Motion],
    labels: ContactLabels | Sequence[ContactLabels],
    settings: CompareSettings,
) -> FittedModels:
    """Fit the latent map and both dynamics models to a training set with per-frame labels.

    ``motion`` is one clip or a list of clips (``labels`` then one per clip); see the module
    docstring for what is pooled over the clips and what is per clip.
    """
    motions = _as_list(motion, Motion)
    labs = _as_list(labels, ContactLabels)
    if not motions:
        raise BayesGPDMError("a training set needs at least one clip")
    if len(labs) != len(motions):
        raise BayesGPDMError(f"{len(labs)} label sets for {len(motions)} training clips")
    for m, lab in zip(motions, labs, strict=True):
        if lab.num_frames != m.num_frames:
            raise BayesGPDMError(f"{m.name}: {lab.num_frames} labels for {m.num_frames} frames")
        if m.num_frames < 2:
            raise BayesGPDMError(f"{m.name}: {m.num_frames} frame(s), a clip needs two to fit")
    total = sum(m.num_frames for m in motions)
    if total < 2 * settings.min_transitions:
        what = motions[0].name if len(motions) == 1 else f"{len(motions)} clips"
        raise BayesGPDMError(
            f"{what}: {total} frames is too short to fit (need at least "
            f"{2 * settings.min_transitions})"
        )
    check_same_skeleton(motions)
    labs = merge_alphabets(labs)
    feats, despiked = zip(*(model_features(m, settings) for m in motions), strict=True)
    # the training set's contact calibration judges generated motion (and the latent
    # dimension's reconstruction) on the training data's terms
    cal = calibrate_training_set(motions, settings.thresholds)
    effectors, rest = cal.effectors, cal.rest_heights
    # one PoseFeatures of every frame: the scales are per-frame averages (no integration)
    pooled = PoseFeatures(
        np.concatenate([f.values for f in feats], axis=0), feats[0].origin, feats[0].layout
    )
    scale = column_scales(pooled, settings.feature_scaling, effectors)
    # each clip's seam in the space the latent map sees (the set's column scales)
    seams = [clip_seam(f.values, scale) for f in feats]
    cyclic, closures = [], []
    for m, sm in zip(motions, seams, strict=True):
        closed, why = resolve_cyclic(m.name, m.loop, sm, settings.cyclic, stacklevel=3)
        cyclic.append(closed)
        closures.append(why)
    choice = None
    if settings.latent_dim == "auto":
        d, choice = choose_latent_dim(list(feats), scale, effectors, rest, settings.thresholds)
        settings = replace(settings, latent_dim=d)
    elif not isinstance(settings.latent_dim, int | np.integer) or isinstance(
        settings.latent_dim, bool
    ):
        raise BayesGPDMError(f"latent_dim must be a number or 'auto', got {settings.latent_dim!r}")
    if settings.point_estimate not in POINT_ESTIMATES:
        raise BayesGPDMError(
            f"point_estimate must be one of {POINT_ESTIMATES}, got {settings.point_estimate!r}"
        )
    lmap = fit_pca([f.values for f in feats], int(settings.latent_dim), scale=scale)
    Zs = [np.asarray(project(lmap, jnp.asarray(f.values))) for f in feats]
    segs = close_cycles(Zs, cyclic)  # one segment per clip: no transition across clips
    X, Y = stack_transitions(segs, difference=settings.difference)
    unswitched = single_state(
        fit_dynamics(
            X,
            Y,
            difference=settings.difference,
            method=settings.method,
            priors=_pooled_priors(X, Y, settings),
        ),
        X,
        Y,
    )
    switched = _fit_switched_model(segs, labs, cyclic, settings, unswitched)
    clips = tuple(
        TrainingClip(m, lab, f, Z, c, dsp, sm, why)
        for m, lab, f, Z, c, dsp, sm, why in zip(
            motions, labs, feats, Zs, cyclic, despiked, seams, closures, strict=True
        )
    )
    first = clips[0]
    return FittedModels(
        first.motion,
        first.labels,
        first.features,
        lmap,
        first.latents,
        first.cyclic,
        unswitched,
        switched,
        effectors,
        rest,
        settings,
        cal,
        first.despiked,
        choice,
        clips,
    )


def _pooled_priors(X, Y, settings: CompareSettings):
    """The hyperparameter prior of a MAP fit on all transitions (``None`` for ML)."""
    return default_priors(X, Y) if settings.point_estimate == "map" else None


def _fit_switched_model(segs, labs, cyclic, settings: CompareSettings, unswitched):
    """The switched model of :func:`fit_models` on latent segments ``segs`` with per-clip
    labels ``labs`` (one alphabet), started from ``unswitched``'s θ.
    """
    if settings.point_estimate != "map":
        priors = None
    elif settings.share_hyperparameters:  # the shared θ's prior: all transitions, as sampled
        priors = _pooled_priors(*stack_transitions(segs, difference=settings.difference), settings)
    else:
        priors = default_priors  # each state's own, as sampled
    states = close_cycles([lab.states for lab in labs], cyclic)
    return fit_switched(
        segs,
        [s.astype(int) for s in states],
        labs[0].alphabet,
        difference=settings.difference,
        method=settings.method,
        min_transitions=settings.min_transitions,
        share_hyperparameters=settings.share_hyperparameters,
        theta0=unswitched.models[0].theta,
        priors=priors,
    )


def refit_switched(
    fm: FittedModels, labels: ContactLabels | Sequence[ContactLabels]
) -> FittedModels:
    """``fm`` with its switched model fitted again on other per-frame labels of the same
    training clips (one per clip): the latent map, the unswitched model and the contacts are
    ``fm``'s, so this equals :func:`fit_models` on the same clips with ``labels`` without
    fitting them all again.
    """
    labs = _as_list(labels, ContactLabels)
    if len(labs) != len(fm.clips):
        raise BayesGPDMError(f"{len(labs)} label sets for {len(fm.clips)} training clips")
    for c, lab in zip(fm.clips, labs, strict=True):
        if lab.num_frames != c.motion.num_frames:
            raise BayesGPDMError(
                f"{c.name}: {lab.num_frames} labels for {c.motion.num_frames} frames"
            )
    labs = merge_alphabets(labs)
    cyclic = [c.cyclic for c in fm.clips]
    segs = close_cycles([c.latents for c in fm.clips], cyclic)
    switched = _fit_switched_model(segs, labs, cyclic, fm.settings, fm.unswitched)
    clips = tuple(replace(c, labels=lab) for c, lab in zip(fm.clips, labs, strict=True))
    return replace(fm, labels=clips[0].labels, switched=switched, clips=clips)


def training_positions(fm: FittedModels, clip: int = 0) -> np.ndarray:
    """World points of training clip ``clip``'s own frames ``(num_frames, num_points, 3)``,
    through the same decoder as the rollouts (features -> integrated root -> kinematics).
    """
    f = fm.clips[clip].features
    fk = feature_kinematics(f.layout)
    return np.asarray(fk(jnp.asarray(f.values), jnp.asarray(f.origin)))


def _decode_rollout(fm: FittedModels, zs, states, origin=None) -> Rollout:
    """Latents decoded by f⁻¹ from ``origin`` (default: the first training clip's)."""
    values = np.asarray(reconstruct(fm.latent_map, jnp.asarray(zs)))
    origin = fm.features.origin if origin is None else origin
    feats = PoseFeatures(values, origin, fm.features.layout)
    pos = feature_kinematics(fm.features.layout)(jnp.asarray(values), jnp.asarray(feats.origin))
    return Rollout(
        np.asarray(zs), None if states is None else np.asarray(states), feats, np.asarray(pos)
    )


def generate(fm: FittedModels, model: str, num_steps: int | None = None) -> Rollout:
    """Mean rollout of ``"unswitched"`` or ``"switched"`` from the first training clip's first
    frame.
    """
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
    """One-step predictive ``X -> (mean, var)`` unswitched; switched, every state's GP weighed
    by the classifier's predictive probabilities, ``X -> (mean (n, S, d), var (n, S), weights
    (n, S))`` (the state of a new point is not known: it is integrated over).
    """
    sw, difference = fm.model(model), fm.settings.difference

    def predict_fn(X):
        X = jnp.asarray(X)
        if sw.num_states == 1:
            m, v = predict(sw.posteriors[0], X, include_noise=True, difference=difference)
            return np.asarray(m), np.asarray(v)
        weights = sw.classifier.predict_proba(np.asarray(X))
        mean = np.full((X.shape[0], sw.num_states, X.shape[1]), np.nan)
        var = np.full((X.shape[0], sw.num_states), np.nan)
        for k, post in enumerate(sw.posteriors):
            if np.any(weights[:, k] > 0):
                m, v = predict(post, X, include_noise=True, difference=difference)
                mean[:, k], var[:, k] = np.asarray(m), np.asarray(v)
        return mean, var, weights

    return predict_fn


def renamed(labels: ContactLabels, rename) -> ContactLabels:
    """``labels`` with the renames ``(old, new)`` of states it has (the others do not apply)."""
    mapping = {a: b for a, b in rename if a in labels.alphabet}
    return rename_states(labels, mapping) if mapping else labels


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
    # judged by the training set's calibration (rest and contact heights), not its own
    if fm.contact_calibration is not None:
        judge = {"calibration": fm.contact_calibration}
    else:
        judge = {
            "floor": 0.0,
            "clearance": dict(zip(fm.effectors, fm.rest_heights.tolist(), strict=True)),
        }
    labels = renamed(
        label_contacts(
            gen, fm.effectors, thresholds=fm.settings.thresholds, positions=ro.positions, **judge
        ),
        fm.settings.rename,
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
        "cycle_persistence": float(cycle_persistence(ro.latents, fm.training_latents)),
        "distance_to_training_curve": {
            k: float(v)
            for k, v in distance_to_training_curve(ro.latents, fm.segments).items()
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


def pool_metrics(metrics: Sequence[dict], weights: Sequence[float]) -> dict:
    """Several clips' metric dicts (:func:`rollout_metrics`) as one: every number the weighted
    mean of the clips' finite values (``None`` when none is), ``finite`` true when every clip's
    is, other values the first clip's. One clip: its metrics unchanged.
    """
    if len(metrics) == 1:
        return metrics[0]
    w = np.asarray(weights, dtype=np.float64)

    def pool(values):
        first = values[0]
        if isinstance(first, dict):
            keys = [k for k in first if all(isinstance(v, dict) and k in v for v in values)]
            return {k: pool([v[k] for v in values]) for k in keys}
        if isinstance(first, bool | np.bool_):
            return bool(all(values))
        if all(v is None or isinstance(v, int | float | np.number) for v in values):
            x = np.array([np.nan if v is None else float(v) for v in values])
            ok = np.isfinite(x)
            return float(np.sum(w[ok] * x[ok]) / np.sum(w[ok])) if ok.any() else None
        return first

    return pool(list(metrics))


def clip_metrics(fm: FittedModels, reconstruction: bool = False) -> list[dict]:
    """:func:`rollout_metrics` of each training clip's own frames (``reconstruction``: of the
    clip through f and f⁻¹), each decoded from its own origin.
    """
    out = []
    for i, c in enumerate(fm.clips):
        if reconstruction:
            ro = _decode_rollout(fm, c.latents, None, origin=c.features.origin)
        else:
            ro = Rollout(c.latents, None, c.features, training_positions(fm, i))
        out.append(rollout_metrics(fm, ro))
    return out


def clip_weights(fm: FittedModels) -> list[int]:
    """Each training clip's transitions (its weight when metrics are pooled)."""
    return [len(s) - 1 for s in fm.segments]


def heldout_latents(fm: FittedModels, heldout: Motion) -> np.ndarray:
    """A held-out clip's latents ``f(q_t)`` under the fitted map ``(num_frames, latent_dim)``.

    Raises:
        BayesGPDMError: the clip's skeleton or frame rate is not the training set's.
    """
    why = skeleton_mismatch(heldout, fm.motion)
    f, _ = model_features(heldout, fm.settings)
    if why is None and f.layout.columns != fm.features.layout.columns:
        why = "another feature layout"
    if why is not None:
        raise BayesGPDMError(
            f"held-out clip {heldout.name!r} does not match the training clip "
            f"{fm.motion.name!r}: {why}"
        )
    return np.asarray(project(fm.latent_map, jnp.asarray(f.values)))


def heldout_metrics(fm: FittedModels, heldout: Motion | Sequence[Motion], model: str) -> dict:
    """One-step predictive log density (nats) of held-out clips' latent transitions (each clip's
    own, none across clips): pooled, and ``per_clip`` when there are several.
    """
    fn = _predict_fn(fm, model)
    return heldout_table(fm, heldout, lambda zs: one_step_log_density(fn, zs))


def heldout_table(fm: FittedModels, heldout: Motion | Sequence[Motion], score) -> dict:
    """The held-out clips' one-step log density under ``score`` (latent segments -> the dict of
    :func:`~bayes_gpdm.metrics.one_step_log_density`, and ``num_draws`` when the score averages
    over posterior draws), pooled over every clip and, when there are several, ``per_clip``; each
    clip's latents by :func:`heldout_latents`.
    """
    clips = _as_list(heldout, Motion)
    Zs = [heldout_latents(fm, h) for h in clips]

    def row(name, zs):
        res = score(zs)
        return {
            "clip": name,
            "one_step_log_density_per_transition": float(res["mean_per_transition"]),
            "one_step_log_density_total": float(res["total"]),
            "num_transitions": int(res["num_transitions"]),
        } | ({"num_draws": int(res["num_draws"])} if "num_draws" in res else {})

    out = row(", ".join(h.name for h in clips), Zs)
    if len(clips) > 1:
        out["per_clip"] = {h.name: row(h.name, [z]) for h, z in zip(clips, Zs, strict=True)}
    return out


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


def classifier_heldout_accuracy(
    fm: FittedModels,
    heldout: Motion | Sequence[Motion],
    labels: ContactLabels | Sequence[ContactLabels],
):
    """Classifier accuracy on held-out clips' frames whose state the model knows (pooled)."""
    sw = fm.switched
    clips, labs = _as_list(heldout, Motion), _as_list(labels, ContactLabels)
    Z = np.concatenate([heldout_latents(fm, h) for h in clips], axis=0)
    names = [lab.alphabet[s] for lab in labs for s in lab.states]
    keep = np.array([n in sw.alphabet for n in names])
    if not keep.any():
        return None
    truth = np.array([sw.alphabet.index(n) for n, k in zip(names, keep, strict=True) if k])
    pred = sw.classifier.predict_state(Z[keep])
    return float(np.mean(pred == truth))


def compare(
    motion: Motion | Sequence[Motion],
    labels: ContactLabels | Sequence[ContactLabels],
    settings: CompareSettings | None = None,
    *,
    heldout: Motion | Sequence[Motion] | None = None,
    heldout_labels: ContactLabels | Sequence[ContactLabels] | None = None,
) -> dict:
    """Fit both models, roll them out and measure them; a JSON-ready dict.

    :func:`compare_fitted` of :func:`fit_models` (``motion``: one clip or a training set).
    Keys: ``clip`` (the training clips' names, joined), ``clips`` (one entry per training clip:
    ``name``, ``frames`` and :func:`closure_record`'s ``cyclic``, ``seam_step``, ``max_step``,
    ``closure``),
    ``settings``, ``latent`` (energy captured), ``despiked`` (frames replaced in each rate
    column, per clip when several, or ``None`` when despiking is off), two references --
    ``training`` (the clips themselves, as the models see them: despiked) and
    ``reconstruction`` (the clips through f and f⁻¹, which bounds what any latent dynamics can
    do at this latent dimension), each pooled over the clips by :func:`pool_metrics` weighted by
    transitions, with ``training_per_clip`` -- and ``unswitched`` / ``switched``, each with
    every metric.
    """
    settings = settings or CompareSettings()
    return compare_fitted(fit_models(motion, labels, settings), heldout, heldout_labels)


def model_record(
    fm: FittedModels, model: str, heldout: Motion | Sequence[Motion] | None = None
) -> dict:
    """One model's entry of :func:`compare_fitted`: its fit (:func:`model_summary`), its mean
    rollout's metrics (:func:`rollout_metrics`) and, with held-out clips, their one-step
    density (:func:`heldout_metrics`).
    """
    res = {**model_summary(fm, model), **rollout_metrics(fm, generate(fm, model))}
    if heldout is not None and len(_as_list(heldout, Motion)):
        res["heldout"] = heldout_metrics(fm, heldout, model)
    return res


def compare_fitted(
    fm: FittedModels,
    heldout: Motion | Sequence[Motion] | None = None,
    heldout_labels: ContactLabels | Sequence[ContactLabels] | None = None,
) -> dict:
    """:func:`compare` of models already fitted."""
    motion, labels, settings = fm.motion, fm.labels, fm.settings
    w = clip_weights(fm)
    own = clip_metrics(fm)
    despiked = [
        None if c.despiked is None else {k: list(v) for k, v in c.despiked.replaced.items()}
        for c in fm.clips
    ]
    out = {
        "clip": ", ".join(fm.clip_names),
        "clips": [
            {"name": c.name, "frames": c.motion.num_frames, **closure_record(c)} for c in fm.clips
        ],
        "frames": sum(c.motion.num_frames for c in fm.clips),
        "frame_rate": motion.frame_rate,
        "states": list(labels.alphabet),
        "settings": {k: v for k, v in asdict(settings).items() if k != "thresholds"},
        "latent": {
            "latent_dim": fm.latent_map.latent_dim,
            "energy": float(fm.latent_map.energy[fm.latent_map.latent_dim - 1]),
            "feature_scaling": settings.feature_scaling,
            "auto": fm.latent_choice,
        },
        "cyclic": fm.cyclic if len(fm.clips) == 1 else [c.cyclic for c in fm.clips],
        "despiked": despiked[0]
        if len(fm.clips) == 1
        else dict(zip(fm.clip_names, despiked, strict=True)),
        "training": pool_metrics(own, w),
        "training_per_clip": dict(zip(fm.clip_names, own, strict=True)),
        "reconstruction": pool_metrics(clip_metrics(fm, reconstruction=True), w),
    }
    for model in MODELS:
        out[model] = model_record(fm, model, heldout)
    if heldout is not None and heldout_labels is not None and len(_as_list(heldout, Motion)):
        out["switched"]["classifier_heldout_accuracy"] = classifier_heldout_accuracy(
            fm, heldout, heldout_labels
        )
    return out
