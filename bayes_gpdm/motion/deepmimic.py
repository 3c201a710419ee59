"""The bundled real mocap: DeepMimic humanoid clips shipped in the ``pybullet_data`` package.

The clips (``data/motions/humanoid3d_<name>.txt`` and ``data/motions/walker/<name>.txt``) are read
from the installed package, never copied. Each frame holds: frame duration (s), root position
(x, y, z; y up; metres), root rotation (w, x, y, z), then per joint the local rotation in this
order: chest, neck, right_hip, right_knee, right_ankle, right_shoulder, right_elbow, left_hip,
left_knee, left_ankle, left_shoulder, left_elbow; spherical joints as quaternions (w, x, y, z),
knees and elbows as one angle (radians) about their z axis.

The skeleton is parsed from ``humanoid/humanoid.urdf`` at the DeepMimic scale of 0.25. End
effectors: the centre of each foot box's sole (``left_foot``/``right_foot``), the middle of its
front and back bottom edges (``left_toe``/``left_heel``...), and the wrists (``left_hand``...).
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import MotionFileError, UnknownClipError
from ..files import read_input_text
from .motion import Motion
from .rotations import from_axis_angle
from .skeleton import EFFECTOR_ORDER, EndEffector, Skeleton
from .urdf import read_urdf

#: DeepMimic humanoid global scale (URDF units to metres).
HUMANOID_SCALE = 0.25

#: Joints in the order their values appear in a frame, with the number of values of each.
FRAME_JOINTS = (
    ("chest", 4),
    ("neck", 4),
    ("right_hip", 4),
    ("right_knee", 1),
    ("right_ankle", 4),
    ("right_shoulder", 4),
    ("right_elbow", 1),
    ("left_hip", 4),
    ("left_knee", 1),
    ("left_ankle", 4),
    ("left_shoulder", 4),
    ("left_elbow", 1),
)
FRAME_SIZE = 1 + 3 + 4 + sum(n for _, n in FRAME_JOINTS)  # 44


#: Each bundled walk's partner: another bundled walk of the same skeleton, its held-out clip by
#: default (``report``, ``compare``, a study's source without ``heldout``).
PARTNER_WALK = {
    "walk": "walker/0walk_forward",
    **{
        f"walker/{w}": "walk"
        for w in ("0walk_forward", "turn_left0", "turn_left1", "turn_right0", "turn_right1")
    },
}


def data_path() -> Path:
    """The installed ``pybullet_data`` folder."""
    try:
        import pybullet_data
    except ImportError as e:  # pragma: no cover - pybullet is a hard dependency
        raise UnknownClipError(
            "the bundled clips come from the 'pybullet' package, which is not installed"
        ) from e
    return Path(pybullet_data.getDataPath())


def _clip_files() -> dict[str, Path]:
    mdir = data_path() / "data" / "motions"
    files = {p.stem[len("humanoid3d_") :]: p for p in sorted(mdir.glob("humanoid3d_*.txt"))}
    for p in sorted((mdir / "walker").glob("*.txt")):
        files[f"walker/{p.stem}"] = p
    return files


def list_clips() -> list[str]:
    """Names of the bundled clips: humanoid clips (``walk``, ``run``...) and ``walker/<name>``."""
    return list(_clip_files())


#: The bundled walking clips: the humanoid walk and the five ``walker/`` walks (one gait cycle
#: each, the same skeleton).
WALK_CLIPS = (
    "walk",
    "walker/0walk_forward",
    "walker/turn_left0",
    "walker/turn_left1",
    "walker/turn_right0",
    "walker/turn_right1",
)


def clip_path(name: str) -> Path:
    """File of a bundled clip."""
    files = _clip_files()
    if name not in files:
        raise UnknownClipError(
            f"unknown bundled clip {name!r}; bundled clips are: {', '.join(files)}"
        )
    return files[name]


@lru_cache(maxsize=1)
def humanoid_skeleton() -> Skeleton:
    """The DeepMimic humanoid from ``humanoid/humanoid.urdf`` (scale 0.25) with end effectors."""
    sk, geom = read_urdf(
        data_path() / "humanoid" / "humanoid.urdf", scale=HUMANOID_SCALE, name="deepmimic_humanoid"
    )
    effs = []
    for side in ("left", "right"):
        ankle = f"{side}_ankle"
        box = geom[ankle]
        centre, (sx, sy, _) = box.origin, box.size
        sole = centre - np.array([0.0, sy / 2, 0.0])
        effs.append(EndEffector(f"{side}_foot", sk.index(ankle), sole))
        effs.append(EndEffector(f"{side}_toe", sk.index(ankle), sole + [sx / 2, 0.0, 0.0]))
        effs.append(EndEffector(f"{side}_heel", sk.index(ankle), sole - [sx / 2, 0.0, 0.0]))
    for side in ("left", "right"):
        effs.append(EndEffector(f"{side}_hand", sk.index(f"{side}_wrist"), np.zeros(3)))
    effs.sort(key=lambda e: EFFECTOR_ORDER.index(e.name))
    return sk.with_end_effectors(effs)


def read_deepmimic(path: str | Path, *, name: str | None = None) -> Motion:
    """Read a DeepMimic humanoid motion file (JSON with ``Loop`` and ``Frames``)."""
    path = Path(path)
    text = read_input_text(path, "a DeepMimic motion (JSON with Loop and Frames)")
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise MotionFileError(path, f"not valid JSON: {e.msg}", line=e.lineno) from None
    except ValueError as e:  # an integer of more digits than sys.get_int_max_str_digits()
        raise MotionFileError(path, f"not a DeepMimic motion: {e}") from None
    except RecursionError:
        raise MotionFileError(path, "not a DeepMimic motion: JSON nested too deeply") from None
    if not isinstance(doc, dict) or "Frames" not in doc:
        raise MotionFileError(path, "expected a JSON object with a 'Frames' list")
    frames = doc["Frames"]
    if not isinstance(frames, list) or not frames:
        raise MotionFileError(path, "'Frames' must be a non-empty list")
    for t, f in enumerate(frames):
        if not isinstance(f, list) or len(f) != FRAME_SIZE:
            got = len(f) if isinstance(f, list) else type(f).__name__
            raise MotionFileError(
                path, f"expected {FRAME_SIZE} numbers per frame (humanoid), got {got}", frame=t
            )
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in f):
            raise MotionFileError(path, "frame values must be numbers", frame=t)
    try:
        a = np.asarray(frames, dtype=np.float64)
    except OverflowError:  # JSON integers have no bound; a float64 has
        t, k = next(
            (t, k) for t, f in enumerate(frames) for k, v in enumerate(f) if not _fits_float(v)
        )
        digits = len(str(abs(frames[t][k])))
        raise MotionFileError(
            path, f"value at position {k} is too large ({digits} digits)", frame=t
        ) from None
    bad = np.argwhere(~np.isfinite(a))
    if bad.size:
        raise MotionFileError(
            path, f"non-finite value at position {bad[0][1]}", frame=int(bad[0][0])
        )
    durations = a[:, 0]
    # the last frame's duration is not used by a clip; the frame time is that of the others
    dt = float(np.median(durations[:-1] if len(durations) > 1 else durations))
    if dt <= 0:
        raise MotionFileError(path, f"frame duration must be positive, got {dt}")
    if not np.isfinite(1.0 / dt):
        raise MotionFileError(path, f"frame duration {dt} s is too small (infinite frame rate)")
    sk = humanoid_skeleton()
    n = a.shape[0]
    quats = np.zeros((n, sk.num_joints, 4))
    quats[..., 0] = 1.0
    quats[:, 0] = a[:, 4:8]
    col = 8
    for jn, size in FRAME_JOINTS:
        j = sk.index(jn)
        if size == 4:
            quats[:, j] = a[:, col : col + 4]
        else:
            quats[:, j] = from_axis_angle(sk.axes[j], a[:, col])
        col += size
    with np.errstate(over="ignore"):  # huge finite components: Motion normalises them
        norms = np.linalg.norm(quats, axis=-1)
    bad = np.argwhere(norms < 1e-8)
    if bad.size:
        raise MotionFileError(
            path, f"zero quaternion for joint {sk.names[bad[0][1]]!r}", frame=int(bad[0][0])
        )
    return Motion(
        skeleton=sk,
        frame_time=dt,
        root_translation=a[:, 1:4],
        rotations=quats,
        name=name or path.stem,
        loop=doc.get("Loop") == "wrap",
    )


def _fits_float(value: int | float) -> bool:
    try:
        float(value)
    except OverflowError:
        return False
    return True


def load_clip(name: str) -> Motion:
    """A bundled clip by name, e.g. ``load_clip("walk")`` or ``load_clip("walker/turn_left0")``.

    >>> walk = load_clip("walk")
    >>> walk.num_frames, walk.skeleton.num_joints, round(1 / walk.frame_time)
    (39, 15, 30)
    >>> walk.skeleton.end_effector_names[:2]
    ('left_foot', 'right_foot')
    >>> "walker/turn_left0" in list_clips()
    True
    """
    return read_deepmimic(clip_path(name), name=name)
