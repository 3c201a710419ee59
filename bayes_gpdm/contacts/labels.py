"""Contact labels: which end effectors touch the floor, and the contact state per frame.

An end effector ``e`` is a candidate for contact at frame ``t`` from two signals in physical units:

* height ``h_e(t) = y_e(t) - rest_e``, where ``rest_e`` is the effector's resting height: the
  ``rest_percentile``-th percentile of its height over the clip (each tracked point — ankle,
  toe, sole — touches the floor at a different height), or ``floor + clearance`` when the caller
  knows the floor height;
* horizontal speed ``v_e(t) = |d(x_e, z_e)/dt|`` by central differences.

With hysteresis, a point *enters* contact when ``h < height_on`` and ``v < speed_on`` and *stays*
in contact while ``h < height_off`` and ``v < speed_off``. Then contact runs shorter than
``min_contact`` seconds are dropped and gaps shorter than ``min_gap`` seconds between contacts are
filled. A side (left/right) is in contact when any of its tracked points is; the per-frame state
is ``left``, ``right``, ``both`` or ``none``. States can be renamed or merged (e.g. ``none`` ->
``flight`` for running), and read from or written to ``frame,state`` CSV files for hand labels.

Defaults (:class:`ContactThresholds`): ``height_on`` 5 cm, ``height_off`` 7 cm, ``speed_on``
0.4 m/s, ``speed_off`` 0.8 m/s, ``min_contact`` and ``min_gap`` 0.05 s, ``rest_percentile`` 5.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import BayesGPDMError, MotionFileError
from ..files import write_text
from ..kinematics.fk import motion_positions, point_index
from ..motion.motion import ContactLabels, Motion
from ..motion.skeleton import FOOT_EFFECTORS

#: The state alphabet of foot contact.
FOOT_STATES = ("left", "right", "both", "none")


@dataclass(frozen=True)
class ContactThresholds:
    """Thresholds of the contact detector, in metres, metres per second and seconds."""

    height_on: float = 0.05
    height_off: float = 0.07
    speed_on: float = 0.4
    speed_off: float = 0.8
    min_contact: float = 0.05
    min_gap: float = 0.05
    rest_percentile: float = 5.0

    def __post_init__(self):
        if not (0 < self.height_on <= self.height_off):
            raise BayesGPDMError("need 0 < height_on <= height_off")
        if not (0 < self.speed_on <= self.speed_off):
            raise BayesGPDMError("need 0 < speed_on <= speed_off")
        if self.min_contact < 0 or self.min_gap < 0:
            raise BayesGPDMError("minimum durations must be >= 0")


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


def contact_signals(motion: Motion, effectors=None, *, positions=None):
    """World heights ``(num_frames, E)`` and horizontal speeds ``(num_frames, E)`` of effectors."""
    effectors = tuple(effectors or contact_effectors(motion))
    if positions is None:
        positions = motion_positions(motion)
    idx = [point_index(motion.skeleton, n) for n in effectors]
    p = positions[:, idx]
    y = p[..., 1]
    if motion.num_frames > 1:
        v = np.linalg.norm(np.gradient(p[..., [0, 2]], motion.frame_time, axis=0), axis=-1)
    else:
        v = np.zeros_like(y)
    return y, v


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
):
    """Per-effector contact ``(num_frames, E)`` booleans and the effector names.

    Args:
        motion: the clip.
        effectors: end-effector names (default: the feet, toes and heels).
        thresholds: detector settings (defaults documented in the module docstring).
        floor: known floor height (m, world y); with it, ``rest_e = floor + clearance[e]``.
        clearance: per-effector height above the floor when planted (m), used with ``floor``;
            default 0.
        positions: precomputed kinematics ``(num_frames, J + E, 3)`` of the motion.

    """
    th = thresholds or ContactThresholds()
    effectors = tuple(effectors or contact_effectors(motion))
    y, v = contact_signals(motion, effectors, positions=positions)
    if floor is None:
        rest = np.percentile(y, th.rest_percentile, axis=0)
    else:
        clearance = clearance or {}
        rest = np.array([floor + clearance.get(n, 0.0) for n in effectors])
    h = y - rest[None]
    dt = motion.frame_time
    min_on = int(np.ceil(th.min_contact / dt - 1e-9))
    min_off = int(np.ceil(th.min_gap / dt - 1e-9))
    out = np.zeros(y.shape, dtype=bool)
    for k in range(len(effectors)):
        enter = (h[:, k] < th.height_on) & (v[:, k] < th.speed_on)
        stay = (h[:, k] < th.height_off) & (v[:, k] < th.speed_off)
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
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as e:
        raise MotionFileError(path, f"cannot read label file: {e.strerror}") from None
    rows = list(csv.reader(io.StringIO(text)))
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
