"""Skeletons: joints in a tree, their rest offsets and kinds, and named end effectors.

A :class:`Skeleton` has ``num_joints`` joints in topological order (every parent before its
children); joint 0 is the root. Joint ``j`` sits at ``offsets[j]`` (metres) in the frame of its
parent ``parents[j]`` in the rest pose. Its kind says how it may rotate:

* ``"free"``: the root only; 3 translations and 3 rotations.
* ``"spherical"``: any rotation (a ball joint; BVH joints with 2 or 3 rotation channels).
* ``"revolute"``: rotation about ``axes[j]`` (unit, in the parent frame) only.
* ``"fixed"``: no rotation (URDF fixed joints, BVH End Sites, bones without degrees of freedom).

An :class:`EndEffector` is a named point rigidly attached to a joint's frame (a foot's sole, a toe,
a hand). Names follow one vocabulary: ``left_foot``, ``right_foot``, ``left_toe``, ``right_toe``,
``left_heel``, ``right_heel``, ``left_hand``, ``right_hand``; a skeleton may have others.

Skeletons read from files have joints only, and a foot usually has two: the ankle (``left_foot``)
and the ball of the foot (``left_toe``, CMU ``LeftToeBase``/``ltoes``), or the ankle alone. A heel
strike with the toes up leaves both above a contact height, so :func:`detect_end_effectors` adds
*virtual* points rigidly attached to the ankle joint (:func:`virtual_foot_points`): a heel, and a
toe where the foot has none. They come from the foot's own rest geometry, in the rest pose (every
joint frame aligned with the world, y up) with adult proportions (Winter, *Biomechanics and Motor
Control of Human Movement*, 4th ed., fig. 4.1: foot length ``0.152 H``, ankle height
``0.039 H``, knee-to-ankle ``0.246 H``):

* foot length ``l``: twice the horizontal ankle-to-toe distance (the ball of the foot is about
  half a foot length ahead of the ankle), or ``0.62`` times the knee-to-ankle length without a toe;
* forward ``f``: the horizontal ankle-to-toe direction, or without a toe the direction the rest
  pose faces (``up x (right ankle - left ankle)``);
* heel = ankle ``- 0.25 l f - 0.26 l up`` (the back of the heel, a quarter foot length behind the
  ankle, at the sole: ankle height / foot length = 0.039 / 0.152 = 0.26);
* virtual toe = ankle ``+ 0.5 l f - 0.26 l up`` (the ball of the foot, at the sole).

For a CMU foot (ankle to ball 13.1 cm horizontally) the heel sits 6.6 cm behind and 6.7 cm
below the ankle.
"""

from __future__ import annotations

import fnmatch
import re
from dataclasses import dataclass, field

import numpy as np

from ..errors import BayesGPDMError, EndEffectorNotFoundError, UnknownJointError

JOINT_KINDS = ("free", "spherical", "revolute", "fixed")

#: Names of the end effectors used for contact (feet and toes) and for hands.
FOOT_EFFECTORS = ("left_foot", "right_foot", "left_toe", "right_toe")
HAND_EFFECTORS = ("left_hand", "right_hand")


@dataclass(frozen=True, eq=False)
class EndEffector:
    """A point at ``offset`` (metres) in the frame of joint ``joint`` (an index)."""

    name: str
    joint: int
    offset: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @property
    def side(self) -> str | None:
        """``"left"`` or ``"right"`` from the name's prefix, else ``None``."""
        for s in ("left", "right"):
            if self.name.startswith(s + "_"):
                return s
        return None


@dataclass(frozen=True, eq=False)
class Skeleton:
    """A kinematic tree. Hash and equality are by identity (it keys compiled kinematics).

    Attributes:
        names: joint names, ``(num_joints,)``.
        parents: parent index per joint, ``-1`` for the root (joint 0).
        offsets: rest offset of each joint in its parent's frame, ``(num_joints, 3)``, metres.
        kinds: one of :data:`JOINT_KINDS` per joint.
        axes: unit rotation axis of each revolute joint in its parent frame (zeros otherwise).
        end_effectors: named points attached to joints.
        name: a label for the skeleton (e.g. ``"deepmimic_humanoid"``).

    """

    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    kinds: tuple[str, ...]
    axes: np.ndarray
    end_effectors: tuple[EndEffector, ...] = ()
    name: str = "skeleton"

    def __post_init__(self):
        n = len(self.names)
        parents = np.asarray(self.parents, dtype=np.int64)
        offsets = np.asarray(self.offsets, dtype=np.float64)
        axes = np.asarray(self.axes, dtype=np.float64)
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "kinds", tuple(self.kinds))
        object.__setattr__(self, "parents", parents)
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "axes", axes)
        object.__setattr__(self, "end_effectors", tuple(self.end_effectors))
        if n == 0:
            raise BayesGPDMError("a skeleton needs at least one joint")
        if parents.shape != (n,) or offsets.shape != (n, 3) or axes.shape != (n, 3):
            raise BayesGPDMError(
                f"skeleton arrays disagree: {n} names, parents {parents.shape}, "
                f"offsets {offsets.shape}, axes {axes.shape}"
            )
        if len(self.kinds) != n:
            raise BayesGPDMError(f"skeleton has {n} joints but {len(self.kinds)} kinds")
        if len(set(self.names)) != n:
            dup = sorted({x for x in self.names if self.names.count(x) > 1})
            raise BayesGPDMError(f"duplicate joint names: {dup}")
        if parents[0] != -1:
            raise BayesGPDMError("joint 0 must be the root (parent -1)")
        for j in range(1, n):
            if not 0 <= parents[j] < j:
                raise BayesGPDMError(
                    f"joint {self.names[j]!r}: parent index {parents[j]} is not an earlier joint"
                )
        for j, k in enumerate(self.kinds):
            if k not in JOINT_KINDS:
                raise BayesGPDMError(f"joint {self.names[j]!r}: unknown kind {k!r}")
            if (k == "free") != (j == 0):
                raise BayesGPDMError("the root, and only the root, is a 'free' joint")
            if k == "revolute" and not np.isclose(np.linalg.norm(axes[j]), 1.0):
                raise BayesGPDMError(f"revolute joint {self.names[j]!r} needs a unit axis")
        seen = set()
        for e in self.end_effectors:
            if not 0 <= e.joint < n:
                raise BayesGPDMError(f"end effector {e.name!r}: joint index {e.joint} out of range")
            if e.name in seen:
                raise BayesGPDMError(f"duplicate end effector {e.name!r}")
            seen.add(e.name)

    @property
    def num_joints(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """Index of the joint called ``name``."""
        try:
            return self.names.index(name)
        except ValueError:
            raise UnknownJointError(
                f"no joint {name!r} in skeleton {self.name!r}; joints are: {', '.join(self.names)}"
            ) from None

    def children(self, j: int) -> list[int]:
        return [int(c) for c in np.nonzero(self.parents == j)[0]]

    def end_effector(self, name: str) -> EndEffector:
        for e in self.end_effectors:
            if e.name == name:
                return e
        have = ", ".join(e.name for e in self.end_effectors) or "none"
        raise UnknownJointError(f"no end effector {name!r} in skeleton {self.name!r} (has: {have})")

    @property
    def end_effector_names(self) -> tuple[str, ...]:
        return tuple(e.name for e in self.end_effectors)

    def with_end_effectors(self, end_effectors) -> Skeleton:
        """The same skeleton with another set of end effectors."""
        return Skeleton(
            self.names,
            self.parents,
            self.offsets,
            self.kinds,
            self.axes,
            tuple(end_effectors),
            self.name,
        )


# --- Finding feet, toes and hands by the usual joint names -------------------------------------

# Patterns are matched case-insensitively against joint names with separators removed; the first
# pattern list that matches exactly one joint wins. Covers CMU BVH (LeftFoot, LeftToeBase,
# LeftHand), CMU ASF (lfoot, ltoes, lhand, lwrist), Mixamo (mixamorig:LeftFoot), many studio
# rigs (L_Ankle, Ankle_L, LAnkle, l_toe, LeftToe_End) and DeepMimic names (left_ankle).
_SIDE = {"left": ("left", "l"), "right": ("right", "r")}
_PART_PATTERNS = {
    "foot": (["{s}foot", "{s}ankle"], ["*{s}foot", "*{s}ankle", "{s}foot*", "{s}ankle*"]),
    "toe": (["{s}toebase", "{s}toe", "{s}toes", "{s}ball"], ["*{s}toe*", "*{s}ball*"]),
    "hand": (["{s}hand", "{s}wrist"], ["*{s}hand", "*{s}wrist", "{s}hand*", "{s}wrist*"]),
}


#: The order of the named end effectors on a skeleton (others follow in their own order).
EFFECTOR_ORDER = (
    "left_foot",
    "right_foot",
    "left_toe",
    "right_toe",
    "left_heel",
    "right_heel",
    "left_hand",
    "right_hand",
)


def _canonical(name: str) -> str:
    name = name.split(":")[-1]  # namespaces such as mixamorig:
    return re.sub(r"[^a-z0-9]", "", name.lower())


def _side_swapped_forms(name: str) -> list[str]:
    """Forms of a name with a trailing side marker moved to the front ("Ankle_L" -> "lankle")."""
    raw = name.split(":")[-1]
    m = re.match(r"^(.*?)[_\.\s-]?(left|right|l|r)$", raw, flags=re.IGNORECASE)
    forms = [_canonical(raw)]
    if m and m.group(1):
        forms.append(_canonical(m.group(2) + m.group(1)))
    return forms


def find_joint(skeleton: Skeleton, side: str, part: str) -> int | None:
    """Index of the ``side`` (left/right) ``part`` (foot/toe/hand) joint, or ``None``.

    Patterns are tried in order of preference (``LeftHand`` before ``LeftWrist``, exact names
    before loose ones); among several joints matching the same pattern the one closest to the
    root wins (``LeftFoot`` over ``LeftFoot_End``).
    """
    exact, loose = _PART_PATTERNS[part]
    forms = [(j, _side_swapped_forms(n)) for j, n in enumerate(skeleton.names)]
    for pat in (*exact, *loose):
        hits = [
            j
            for j, fs in forms
            if any(fnmatch.fnmatchcase(f, pat.format(s=s)) for s in _SIDE[side] for f in fs)
        ]
        ends = ("_end", "end", "site")
        hits = [h for h in hits if not skeleton.names[h].lower().endswith(ends)] or hits
        if hits:
            return min(hits, key=lambda h: _depth(skeleton, h))
    return None


def _depth(skeleton: Skeleton, j: int) -> int:
    d = 0
    while skeleton.parents[j] >= 0:
        j = int(skeleton.parents[j])
        d += 1
    return d


def detect_end_effectors(
    skeleton: Skeleton,
    names: dict[str, str] | None = None,
    *,
    source: str | None = None,
    require_feet: bool = True,
) -> Skeleton:
    """Attach the standard end effectors to a skeleton read from a file.

    Feet, toes and hands are found by the usual joint names (see :func:`find_joint`); ``names``
    maps an end-effector name (``left_foot``, ``right_toe``, ...) to a joint name to override or
    complete the search. Each end effector sits at its joint's origin; when both feet are
    found, virtual ``{side}_heel`` points (and ``{side}_toe`` for a foot without a toe joint)
    are added on the ankle joints (:func:`virtual_foot_points`) unless ``names`` names them. Raises
    :class:`EndEffectorNotFoundError` naming the joints when no left or right foot is found and
    ``require_feet`` is true.
    """
    names = dict(names or {})
    found: dict[str, int] = {}
    for key, joint_name in names.items():
        if key not in EFFECTOR_ORDER:
            raise BayesGPDMError(
                f"unknown end effector {key!r}; expected one of {', '.join(EFFECTOR_ORDER)}"
            )
        found[key] = skeleton.index(joint_name)
    for side in ("left", "right"):
        for part in ("foot", "toe", "hand"):
            key = f"{side}_{part}"
            if key not in found:
                j = find_joint(skeleton, side, part)
                if j is not None:
                    found[key] = j
    # a toe search that fell back to the foot joint itself is no toe
    for side in ("left", "right"):
        if found.get(f"{side}_toe") is not None and found.get(f"{side}_toe") == found.get(
            f"{side}_foot"
        ):
            del found[f"{side}_toe"]
    missing = [k for k in ("left_foot", "right_foot") if k not in found]
    if missing and require_feet:
        where = f" in {source}" if source else ""
        raise EndEffectorNotFoundError(
            f"could not find {' and '.join(missing)}{where} by the usual joint names "
            "(LeftFoot/lfoot/*Ankle*...). Name them yourself, e.g. "
            "end_effectors={'left_foot': 'JointName', 'right_foot': 'OtherJoint'}; "
            f"joints are: {', '.join(skeleton.names)}"
        )
    effs = {k: EndEffector(k, j, np.zeros(3)) for k, j in found.items()}
    if "left_foot" in effs and "right_foot" in effs:
        for e in virtual_foot_points(skeleton, effs):
            effs.setdefault(e.name, e)
    keys = [k for k in EFFECTOR_ORDER if k in effs] + [k for k in effs if k not in EFFECTOR_ORDER]
    return skeleton.with_end_effectors([effs[k] for k in keys])


# --- Virtual heel and toe points (module docstring: proportions and their source) ---------------

#: Foot length per knee-to-ankle length, 0.152 H / 0.246 H (Winter, fig. 4.1).
FOOT_PER_SHANK = 0.152 / 0.246
#: Ankle height above the sole per foot length, 0.039 H / 0.152 H.
ANKLE_HEIGHT_PER_FOOT = 0.039 / 0.152
#: Back of the heel behind the ankle, and ball of the foot ahead of it, per foot length.
HEEL_BEHIND_PER_FOOT = 0.25
BALL_AHEAD_PER_FOOT = 0.5


def rest_points(skeleton: Skeleton, end_effectors) -> dict[str, np.ndarray]:
    """World positions (m) of end effectors in the rest pose (every joint rotation identity)."""
    world = np.zeros((skeleton.num_joints, 3))
    for j in range(1, skeleton.num_joints):
        world[j] = world[skeleton.parents[j]] + skeleton.offsets[j]
    return {e.name: world[e.joint] + e.offset for e in end_effectors}


def _horizontal(v: np.ndarray) -> np.ndarray:
    return np.array([v[0], 0.0, v[2]])


def virtual_foot_points(skeleton: Skeleton, effectors: dict[str, EndEffector]):
    """A heel per foot, and a toe where a foot has none, on the ankle joint (module docstring).

    Args:
        skeleton: the skeleton (rest pose upright, y up).
        effectors: the end effectors found so far by name; needs ``left_foot`` and
            ``right_foot`` (the ankles), uses ``left_toe``/``right_toe`` when present.

    Returns:
        ``EndEffector`` points named ``{side}_heel`` (and ``{side}_toe``), offsets in the ankle
        joint's frame (which the rest pose aligns with the world). None for a degenerate foot
        (toe straight below the ankle, or feet at one place).

    """
    rest = rest_points(skeleton, effectors.values())
    up = np.array([0.0, 1.0, 0.0])
    out = []
    for side in ("left", "right"):
        foot = effectors[f"{side}_foot"]
        toe = effectors.get(f"{side}_toe")
        if toe is not None:
            ahead = _horizontal(rest[toe.name] - rest[foot.name])
            length = 2.0 * np.linalg.norm(ahead)
        else:
            ahead = np.cross(up, rest["right_foot"] - rest["left_foot"])
            parent = int(skeleton.parents[foot.joint])
            shank = 0.0 if parent < 0 else np.linalg.norm(skeleton.offsets[foot.joint])
            length = FOOT_PER_SHANK * shank
        norm = np.linalg.norm(ahead)
        if norm < 1e-9 or length < 1e-9:
            continue
        f = ahead / norm
        sole = -ANKLE_HEIGHT_PER_FOOT * length * up
        out.append(
            EndEffector(
                f"{side}_heel", foot.joint, foot.offset + sole - HEEL_BEHIND_PER_FOOT * length * f
            )
        )
        if toe is None:
            out.append(
                EndEffector(
                    f"{side}_toe", foot.joint, foot.offset + sole + BALL_AHEAD_PER_FOOT * length * f
                )
            )
    return out
