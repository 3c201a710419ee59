"""Contact labels: which end effectors touch the floor, and the contact state per frame.

The tracked points are the foot-like end effectors (:func:`contact_effectors`): ankle
(``left_foot``), toe and heel. Skeletons read from files carry virtual heels, and toes where a
foot has none, on the ankle joints (:func:`~bayes_gpdm.motion.skeleton.virtual_foot_points`), so
a heel strike with the toes up, or a push-off on the ball of the foot, has a point on the floor.

An end effector ``e`` is a candidate for contact at frame ``t`` from two signals in physical units,
both from its positions smoothed over ``smoothing`` seconds (a quadratic Savitzky-Golay filter,
``scipy.signal.savgol_filter``; 0.075 s is 3 frames at 30 Hz, which is the central difference,
and 9 frames at 120 Hz, where frame-to-frame jitter would otherwise break contacts: with 5 mm of
noise on every point the raw central difference has a standard error of 0.42 m/s per axis,
above the speed to enter contact, the 9-frame fit 0.08 m/s):

* height ``h_e(t) = y_e(t) - rest_e`` above the effector's resting height;
* horizontal speed ``v_e(t) = |d(x_e, z_e)/dt|``.

Calibration (:func:`calibrate_contacts`), per effector from the clip itself: over the frames where
the point is *slow* (``v_e < speed_on``; a flying foot cannot set its rest), ``rest_e = P_p`` and
``spread_e = P_(100-p) - P_p`` of its heights, ``p = rest_percentile``; the point's contact height
is ``on_e = clip(spread_gain * spread_e, height_on, height_max)`` and its release height ``off_e =
on_e + (height_off - height_on)``. A point that rocks while planted (a CMU ankle is about 8 cm
above the floor at heel strike, a few cm above its flat-foot rest) gets a margin that covers its
own planted range instead of one fixed 5 cm; the cap keeps a foot held slowly in the air (the top
of a backflip: 57 cm of slow toe heights) from counting as planted. On the bundled walks every
spread is under 6 cm (``on_e`` 5-6.1 cm); some points of crawl, the get-ups, dance_b, spin and
backflip reach the 10 cm cap. A caller that knows the floor passes ``floor`` (``rest_e = floor +
clearance_e``, fixed thresholds), and generated motion is judged with the calibration of its
training clip (``calibration=``), not its own.

With hysteresis, a point *enters* contact when ``h < on_e`` and ``v < speed_on`` and *stays*
in contact while ``h < off_e`` and ``v < speed_off``. Then contact runs shorter than
``min_contact`` seconds are dropped and gaps shorter than ``min_gap`` seconds between contacts are
filled. A side (left/right) is in contact when any of its tracked points is; the per-frame state
is ``left``, ``right``, ``both`` or ``none``. States can be renamed or merged (e.g. ``none`` ->
``flight`` for running), and read from or written to ``frame,state`` CSV files for hand labels.

Defaults (:class:`ContactThresholds`): ``height_on`` 5 cm, ``height_off`` 7 cm, ``height_max``
10 cm, ``spread_gain`` 1, ``speed_on`` 0.4 m/s, ``speed_off`` 0.8 m/s, ``min_contact`` and
``min_gap`` 0.05 s, ``rest_percentile`` 5, ``smoothing`` 0.075 s (a longer window shortens
each contact at both ends: 0.1 s took the 120 Hz walk's double support from 23 % to 14 %).

Measured on the bundled clips (state fractions left/right/both/none; agreement = frames with the
state of the clip's own labels, on its URDF sole/toe/heel points):

* walk: 0.36/0.41/0.23/0.00 before and after. Written to BVH and read back (bare ankles):
  0.49/0.51/0.00/0.00 before (agreement 77 %), now 0.36/0.41/0.23/0.00 (100 %).
* the five walker clips through BVH: 5-11 % double support before (82-84 %), 24-29 % now
  (95-100 %); 0walk_forward on its own skeleton lost its 5 % seam "flight".
* resampled to 120 Hz, through BVH, with 5 mm of noise on every point: the six walks agreed on
  23-64 % of frames before (34-70 % "none"), 94-99 % now, with no "none" and 20-28 % double
  support.
* run: 0.24/0.28/0.00/0.48 on its skeleton, the same through BVH (0.64 "none" before) and 46 %
  flight at 120 Hz with noise.
"""

from __future__ import annotations

import csv
import io
import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.signal import savgol_filter

from ..errors import BayesGPDMError, MotionFileError
from ..files import read_input_text, write_text
from ..kinematics.fk import motion_positions, point_index
from ..motion.motion import ContactLabels, Motion
from ..motion.skeleton import FOOT_EFFECTORS

#: The state alphabet of foot contact.
FOOT_STATES = ("left", "right", "both", "none")


@dataclass(frozen=True)
class ContactThresholds:
    """Thresholds of the contact detector, in metres, metres per second and seconds.

    ``height_on``/``height_off``: the least contact and release heights above rest; per point
    they grow with its planted height spread times ``spread_gain``, up to ``height_max``.
    ``speed_on``/``speed_off``: horizontal speeds to enter and to stay in contact.
    ``min_contact``/``min_gap``: shortest contact kept and shortest gap kept open.
    ``rest_percentile``: percentile of a point's slow-frame heights taken as its rest.
    ``smoothing``: duration of the Savitzky-Golay window for heights and speeds.
    """

    height_on: float = 0.05
    height_off: float = 0.07
    speed_on: float = 0.4
    speed_off: float = 0.8
    min_contact: float = 0.05
    min_gap: float = 0.05
    rest_percentile: float = 5.0
    spread_gain: float = 1.0
    height_max: float = 0.1
    smoothing: float = 0.075

    def __post_init__(self):
        if not (0 < self.height_on <= self.height_off):
            raise BayesGPDMError("need 0 < height_on <= height_off")
        if not (0 < self.speed_on <= self.speed_off):
            raise BayesGPDMError("need 0 < speed_on <= speed_off")
        if self.min_contact < 0 or self.min_gap < 0:
            raise BayesGPDMError("minimum durations must be >= 0")
        if not 0 <= self.rest_percentile < 50:
            raise BayesGPDMError("need 0 <= rest_percentile < 50")
        if self.spread_gain < 0 or self.smoothing < 0:
            raise BayesGPDMError("spread_gain and smoothing must be >= 0")
        if self.height_max < self.height_on:
            raise BayesGPDMError("need height_on <= height_max")


@dataclass(frozen=True)
class ContactCalibration:
    """Per end effector: resting height and contact heights (m), calibrated on one clip.

    Computed by :func:`calibrate_contacts` on a training clip and passed to
    :func:`detect_contacts` to judge other motion (a generated one) by the same standard.
    """

    effectors: tuple[str, ...]
    rest_heights: np.ndarray
    height_on: np.ndarray
    height_off: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "effectors", tuple(self.effectors))
        for name in ("rest_heights", "height_on", "height_off"):
            a = np.asarray(getattr(self, name), dtype=np.float64)
            if a.shape != (len(self.effectors),):
                raise BayesGPDMError(
                    f"{name} must be ({len(self.effectors)},) for {len(self.effectors)} "
                    f"effectors, got {a.shape}"
                )
            object.__setattr__(self, name, a)

    def take(self, effectors) -> ContactCalibration:
        """The calibration of ``effectors`` (a subset, in that order)."""
        missing = [n for n in effectors if n not in self.effectors]
        if missing:
            raise BayesGPDMError(
                f"no contact calibration for {missing}; calibrated: {list(self.effectors)}"
            )
        k = [self.effectors.index(n) for n in effectors]
        return ContactCalibration(
            tuple(effectors), self.rest_heights[k], self.height_on[k], self.height_off[k]
        )


def contact_effectors(motion: Motion) -> tuple[str, ...]:
    """The foot-like end effectors of a skeleton (feet, toes, heels), in skeleton order."""
    names = [
        e.name
        for e in motion.skeleton.end_effectors
        if e.name in FOOT_EFFECTORS or e.name.endswith(("_heel", "_toe", "_foot"))
    ]
    if not names:
        raise BayesGPDMError(
            f"{motion.name}: the skeleton has no foot end effectors to label contacts with"
        )
    return tuple(names)


def smoothing_frames(smoothing: float, frame_time: float, num_frames: int) -> int:
    """Savitzky-Golay window (frames): the odd number nearest above ``smoothing / frame_time``.

    At least 3 and at most ``num_frames`` (the largest odd number not above it); 0 when the clip
    has fewer than 3 frames (no filter). 0.075 s: 3 frames at 30 Hz, 9 at 120 Hz.
    """
    w = max(3, int(round(smoothing / frame_time)))
    w += 1 - w % 2
    if w > num_frames:
        w = num_frames - (1 - num_frames % 2)
    return w if w >= 3 else 0


def smoothed_heights_and_speeds(points: np.ndarray, frame_time: float, window: int):
    """Heights ``y`` and horizontal speeds ``|d(x, z)/dt|`` of ``(num_frames, E, 3)`` points.

    A quadratic Savitzky-Golay filter of ``window`` frames (``scipy.signal.savgol_filter``, the
    ends fitted by the edge window) gives the height and the velocity; a 3-frame window is
    exactly the central difference. ``window`` 0: raw heights and ``np.gradient`` velocities.
    """
    if points.shape[0] < 2:
        return points[..., 1].copy(), np.zeros(points.shape[:2])
    if window >= 3:
        y = savgol_filter(points[..., 1], window, 2, axis=0, mode="interp")
        vel = savgol_filter(
            points[..., [0, 2]], window, 2, deriv=1, delta=frame_time, axis=0, mode="interp"
        )
    else:
        y = points[..., 1].copy()
        vel = np.gradient(points[..., [0, 2]], frame_time, axis=0)
    return y, np.linalg.norm(vel, axis=-1)


def contact_signals(
    motion: Motion,
    effectors=None,
    *,
    positions=None,
    smoothing: float = ContactThresholds.smoothing,
):
    """World heights ``(num_frames, E)`` and horizontal speeds ``(num_frames, E)`` of effectors.

    Both from positions smoothed over ``smoothing`` seconds (:func:`smoothed_heights_and_speeds`
    with :func:`smoothing_frames`); at 30 Hz the 0.075 s default is the 3-frame central
    difference, at 120 Hz a 9-frame quadratic fit.
    """
    effectors = tuple(effectors or contact_effectors(motion))
    if positions is None:
        positions = motion_positions(motion)
    idx = [point_index(motion.skeleton, n) for n in effectors]
    window = smoothing_frames(smoothing, motion.frame_time, motion.num_frames)
    return smoothed_heights_and_speeds(positions[:, idx], motion.frame_time, window)


#: A clip whose lowest foot rests further than this (m) from the world floor ``y = 0`` warns.
FLOOR_DISTANCE_WARNING = 1.0


def calibrate_heights(y: np.ndarray, v: np.ndarray, thresholds: ContactThresholds):
    """Rest heights and contact heights ``(E,)`` of each point from its own heights ``(T, E)``.

    Per point, over its *slow* frames (``v < speed_on``; all frames if fewer than 3 are slow):
    ``rest = P_p(y)`` and ``spread = P_(100-p)(y) - P_p(y)`` with ``p = rest_percentile``, then
    ``height_on = clip(spread_gain * spread, height_on, height_max)``, and ``height_off`` larger
    by the same margin as the fixed thresholds (``height_off - height_on``).

    Contacts are relative to each point's own rest, so they are found whatever the floor's
    height; when the lowest rest is more than :data:`FLOOR_DISTANCE_WARNING` from ``y = 0`` (a
    clip lifted 28 m, a wrong length unit) a warning says so.
    """
    th = thresholds
    p = th.rest_percentile
    rest = np.empty(y.shape[1])
    spread = np.empty(y.shape[1])
    for k in range(y.shape[1]):
        slow = y[v[:, k] < th.speed_on, k]
        if slow.size < 3:
            slow = y[:, k]
        lo, hi = np.percentile(slow, [p, 100 - p])
        rest[k], spread[k] = lo, hi - lo
    on = np.clip(th.spread_gain * spread, th.height_on, th.height_max)
    lowest = float(rest.min()) if rest.size else 0.0
    if abs(lowest) > FLOOR_DISTANCE_WARNING:
        warnings.warn(
            f"the lowest foot point rests {lowest:+.2f} m from the floor y = 0 (more than "
            f"{FLOOR_DISTANCE_WARNING:g} m): contacts are found relative to each foot's own "
            "resting height; check the clip's length unit and root height",
            stacklevel=2,
        )
    return rest, on, on + (th.height_off - th.height_on)


def calibrate_contacts(
    motion: Motion, effectors=None, *, thresholds: ContactThresholds | None = None, positions=None
) -> ContactCalibration:
    """Rest and contact heights of each effector calibrated on ``motion`` itself.

    See :func:`calibrate_heights`; pass the result to :func:`detect_contacts` (``calibration``)
    to label another motion of the same skeleton (a generated one) by this clip's standard.
    """
    th = thresholds or ContactThresholds()
    effectors = tuple(effectors or contact_effectors(motion))
    y, v = contact_signals(motion, effectors, positions=positions, smoothing=th.smoothing)
    return ContactCalibration(effectors, *calibrate_heights(y, v, th))


def _runs(mask: np.ndarray):
    """``(start, stop, value)`` of each run of equal values in a boolean vector."""
    change = np.flatnonzero(np.diff(mask.astype(np.int8))) + 1
    starts = np.concatenate([[0], change])
    stops = np.concatenate([change, [mask.size]])
    return [(int(a), int(b), bool(mask[a])) for a, b in zip(starts, stops, strict=True)]


def hysteresis(enter: np.ndarray, stay: np.ndarray) -> np.ndarray:
    out = np.zeros(enter.shape, dtype=bool)
    on = False
    for t in range(enter.size):
        on = enter[t] or (on and stay[t])
        out[t] = on
    return out


def min_durations(mask: np.ndarray, min_on: int, min_off: int) -> np.ndarray:
    mask = mask.copy()
    for a, b, val in _runs(mask):
        if val and b - a < min_on:
            mask[a:b] = False
    for a, b, val in _runs(mask):
        if not val and b - a < min_off and a > 0 and b < mask.size:
            mask[a:b] = True
    return mask


def detect_contacts(
    motion: Motion,
    effectors=None,
    *,
    thresholds: ContactThresholds | None = None,
    floor: float | None = None,
    clearance: dict[str, float] | None = None,
    positions=None,
    calibration: ContactCalibration | None = None,
):
    """Per-effector contact ``(num_frames, E)`` booleans and the effector names.

    Args:
        motion: the clip.
        effectors: end-effector names (default: the feet, toes and heels; with ``calibration``,
            its effectors).
        thresholds: detector settings (defaults documented in the module docstring).
        floor: known floor height (m, world y); with it, ``rest_e = floor + clearance[e]`` and
            the fixed ``height_on``/``height_off`` apply to every effector.
        clearance: per-effector height above the floor when planted (m), used with ``floor``;
            default 0.
        positions: precomputed kinematics ``(num_frames, J + E, 3)`` of the motion.
        calibration: rest and contact heights from another clip (:func:`calibrate_contacts`),
            e.g. the training clip of a generated motion. Default: calibrated on ``motion``.

    """
    th = thresholds or ContactThresholds()
    if calibration is not None and floor is not None:
        raise BayesGPDMError("give a floor height or a calibration, not both")
    if effectors is None and calibration is not None:
        effectors = calibration.effectors
    effectors = tuple(effectors or contact_effectors(motion))
    y, v = contact_signals(motion, effectors, positions=positions, smoothing=th.smoothing)
    if calibration is not None:
        cal = calibration.take(effectors)
        rest, on, off = cal.rest_heights, cal.height_on, cal.height_off
    elif floor is not None:
        clearance = clearance or {}
        rest = np.array([floor + clearance.get(n, 0.0) for n in effectors])
        on = np.full(len(effectors), th.height_on)
        off = np.full(len(effectors), th.height_off)
    else:
        rest, on, off = calibrate_heights(y, v, th)
    h = y - rest[None]
    dt = motion.frame_time
    min_on = int(np.ceil(th.min_contact / dt - 1e-9))
    min_off = int(np.ceil(th.min_gap / dt - 1e-9))
    out = np.zeros(y.shape, dtype=bool)
    for k in range(len(effectors)):
        enter = (h[:, k] < on[k]) & (v[:, k] < th.speed_on)
        stay = (h[:, k] < off[k]) & (v[:, k] < th.speed_off)
        out[:, k] = min_durations(hysteresis(enter, stay), min_on, min_off)
    return out, effectors


def side_states(in_contact: np.ndarray, effectors) -> np.ndarray:
    """Foot state per frame (index into :data:`FOOT_STATES`) from per-effector contact."""
    left = np.array([n.startswith("left_") for n in effectors])
    right = np.array([n.startswith("right_") for n in effectors])
    if not left.any() or not right.any():
        raise BayesGPDMError(
            f"foot states need left_* and right_* end effectors, got {list(effectors)}"
        )
    lc = in_contact[:, left].any(axis=1)
    rc = in_contact[:, right].any(axis=1)
    states = np.full(in_contact.shape[0], FOOT_STATES.index("none"))
    states[lc & ~rc] = FOOT_STATES.index("left")
    states[rc & ~lc] = FOOT_STATES.index("right")
    states[lc & rc] = FOOT_STATES.index("both")
    return states


def label_contacts(motion: Motion, effectors=None, **kwargs) -> ContactLabels:
    """Automatic contact labels with the foot alphabet (keywords as :func:`detect_contacts`).

    >>> from bayes_gpdm.motion.deepmimic import load_clip
    >>> labels = label_contacts(load_clip("walk"))
    >>> labels.alphabet
    ('left', 'right', 'both', 'none')
    >>> labels.states.shape  # (num_frames,), indices into the alphabet
    (39,)
    >>> sorted({labels.alphabet[s] for s in labels.states})  # a walk is never airborne
    ['both', 'left', 'right']
    """
    in_contact, effectors = detect_contacts(motion, effectors, **kwargs)
    return ContactLabels(effectors, in_contact, side_states(in_contact, effectors), FOOT_STATES)


def rename_states(labels: ContactLabels, mapping: dict[str, str]) -> ContactLabels:
    """Rename or merge states: ``mapping`` old name -> new name (several olds may share a new).

    States not in ``mapping`` keep their names. The new alphabet keeps first-appearance order.
    """
    unknown = set(mapping) - set(labels.alphabet)
    if unknown:
        raise BayesGPDMError(
            f"cannot rename unknown states {sorted(unknown)}; states are {list(labels.alphabet)}"
        )
    new_names = [mapping.get(s, s) for s in labels.alphabet]
    alphabet = tuple(dict.fromkeys(new_names))
    remap = np.array([alphabet.index(n) for n in new_names])
    return replace(labels, states=remap[labels.states], alphabet=alphabet)


def stance_fraction(labels: ContactLabels) -> dict[str, float]:
    """Fraction of frames each tracked effector is in contact, and each side (left/right)."""
    out = {n: float(labels.in_contact[:, k].mean()) for k, n in enumerate(labels.end_effectors)}
    for side in ("left", "right"):
        cols = [k for k, n in enumerate(labels.end_effectors) if n.startswith(side + "_")]
        if cols:
            out[side] = float(labels.in_contact[:, cols].any(axis=1).mean())
    return out


def state_summary(
    labels: ContactLabels, frame_time: float, *, cyclic: bool = False
) -> dict[str, dict[str, float]]:
    """Per state: frames, fraction of frames, number of runs and mean run duration (s).

    With ``cyclic`` (a looping clip), a run that crosses the end of the clip into its start
    counts once.
    """
    out = {}
    n = labels.num_frames
    for i, name in enumerate(labels.alphabet):
        mask = labels.states == i
        runs = [(a, b) for a, b, v in _runs(mask) if v] if n else []
        if cyclic and len(runs) > 1 and runs[0][0] == 0 and runs[-1][1] == n:
            last = runs.pop()
            runs[0] = (last[0] - n, runs[0][1])
        out[name] = {
            "frames": int(mask.sum()),
            "fraction": float(mask.mean()) if n else 0.0,
            "runs": len(runs),
            "mean_duration_s": float(np.mean([b - a for a, b in runs]) * frame_time)
            if runs
            else 0.0,
        }
    return out


# --- CSV label files ----------------------------------------------------------------------------


def read_labels_csv(path: str | Path, num_frames: int, alphabet=None) -> ContactLabels:
    """Hand labels from a ``frame,state`` CSV with one row per frame ``0 .. num_frames - 1``.

    Args:
        path: the CSV file (header ``frame,state``).
        num_frames: frames of the motion the labels belong to.
        alphabet: allowed state names in order; default: the names in order of first appearance.

    The returned labels track no end effectors (``in_contact`` has zero columns).

    """
    path = Path(path)
    text = read_input_text(path, "a frame,state label CSV")
    # newline="": a lone CR ends a line, as LF and CRLF do (csv raises on one inside a field)
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        rows = list(reader)
    except csv.Error as e:  # a field over csv.field_size_limit(), an unterminated quote...
        raise MotionFileError(path, f"not a CSV file: {e}", line=reader.line_num) from None
    if not rows or [c.strip().lower() for c in rows[0]] != ["frame", "state"]:
        raise MotionFileError(path, "expected the header 'frame,state'", line=1)
    states: list[str] = []
    for lineno, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != 2:
            raise MotionFileError(
                path, f"expected 2 fields 'frame,state', got {len(row)}", line=lineno
            )
        f, s = row[0].strip(), row[1].strip()
        try:
            frame = int(f)
        except ValueError:
            raise MotionFileError(path, f"frame {f!r} is not an integer", line=lineno) from None
        if frame != len(states):
            raise MotionFileError(
                path,
                f"expected frame {len(states)} (one row per frame, in order), got {frame}",
                line=lineno,
            )
        if not s:
            raise MotionFileError(path, "empty state name", line=lineno)
        if alphabet is not None and s not in alphabet:
            raise MotionFileError(
                path, f"unknown state {s!r}; expected one of {list(alphabet)}", line=lineno
            )
        states.append(s)
    if len(states) != num_frames:
        raise MotionFileError(
            path, f"label file has {len(states)} frames, the motion has {num_frames}"
        )
    alphabet = tuple(alphabet) if alphabet is not None else tuple(dict.fromkeys(states))
    idx = np.array([alphabet.index(s) for s in states], dtype=np.int64)
    return ContactLabels((), np.zeros((num_frames, 0), dtype=bool), idx, alphabet)


def write_labels_csv(labels: ContactLabels, path: str | Path) -> Path:
    """Write ``frame,state`` rows atomically (:func:`~bayes_gpdm.files.write_text`)."""
    path = Path(path)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["frame", "state"])
    for t, s in enumerate(labels.states):
        w.writerow([t, labels.alphabet[s]])
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text(path, buf.getvalue())
    return path
