"""A motion clip: a skeleton and, per frame, the root's placement and every joint's rotation.

Units and frames: metres, seconds, radians; world y up. ``rotations[t, j]`` is joint ``j``'s local
rotation (scalar-first unit quaternion) relative to its parent's frame; ``rotations[t, 0]`` is the
root's world orientation. Joint ``j``'s world frame at frame ``t``::

    R_j = R_parent @ R(rotations[t, j])
    p_j = p_parent + R_parent @ offset_j(t)

with ``offset_j(t) = joint_translations[t, j]`` when the clip animates that joint's translation
(BVH position channels on a non-root joint) and the skeleton's rest offset otherwise, and
``p_root = root_translation[t]``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from ..errors import BayesGPDMError
from . import rotations as rot
from .skeleton import Skeleton


@dataclass(frozen=True, eq=False)
class ContactLabels:
    """Per-frame contact of end effectors and the discrete contact state.

    Attributes:
        end_effectors: names of the end effectors whose contact is tracked, ``(num_effectors,)``.
        in_contact: ``(num_frames, num_effectors)`` booleans.
        states: ``(num_frames,)`` integer state per frame, an index into ``alphabet``.
        alphabet: state names, e.g. ``("left", "right", "both", "none")``.

    """

    end_effectors: tuple[str, ...]
    in_contact: np.ndarray
    states: np.ndarray
    alphabet: tuple[str, ...]

    def __post_init__(self):
        object.__setattr__(self, "end_effectors", tuple(self.end_effectors))
        object.__setattr__(self, "alphabet", tuple(self.alphabet))
        object.__setattr__(self, "in_contact", np.asarray(self.in_contact, dtype=bool))
        object.__setattr__(self, "states", np.asarray(self.states, dtype=np.int64))
        if self.in_contact.ndim != 2 or self.in_contact.shape[1] != len(self.end_effectors):
            raise BayesGPDMError("in_contact must be (num_frames, num_effectors)")
        if self.states.shape != (self.in_contact.shape[0],):
            raise BayesGPDMError("states must have one entry per frame")
        if self.states.size and (self.states.min() < 0 or self.states.max() >= len(self.alphabet)):
            raise BayesGPDMError("a state index is outside the alphabet")

    @property
    def num_frames(self) -> int:
        return int(self.states.shape[0])

    @property
    def state_names(self) -> list[str]:
        return [self.alphabet[s] for s in self.states]

    def take(self, frames: np.ndarray) -> ContactLabels:
        frames = np.asarray(frames)
        return ContactLabels(
            self.end_effectors, self.in_contact[frames], self.states[frames], self.alphabet
        )


class LengthUnit(NamedTuple):
    """A file's length unit.

    Attributes:
        unit: its name (``"m"``, ``"cm"``, ``"cmu"``, ...), or ``"scale"`` for a factor given as
            a number.
        metres_per_unit: the factor to metres.
        guessed: the unit was guessed from the rest skeleton's size, not given.
        rest_size_m: the rest skeleton's largest extent in metres at that unit.
    """

    unit: str
    metres_per_unit: float
    guessed: bool
    rest_size_m: float


@dataclass(frozen=True, eq=False)
class Motion:
    """A clip. See the module docstring for conventions.

    Attributes:
        skeleton: the kinematic tree.
        frame_time: seconds between frames.
        root_translation: ``(num_frames, 3)`` world position of the root joint, metres.
        rotations: ``(num_frames, num_joints, 4)`` local joint rotations (w, x, y, z).
        joint_translations: optional ``(num_frames, num_joints, 3)`` animated local offsets.
        contacts: optional per-frame contact labels.
        name: a label (clip name or file stem).
        loop: whether the clip is cyclic (DeepMimic ``"wrap"``).
        length_unit: the file's length unit and whether it was guessed (BVH, ASF; ``None``
            for sources in metres).
        first_frame: what the loader did with the file's first frame: ``""`` (kept) or why it
            was dropped (:func:`~bayes_gpdm.motion.io.load_motion`).

    """

    skeleton: Skeleton
    frame_time: float
    root_translation: np.ndarray
    rotations: np.ndarray
    joint_translations: np.ndarray | None = None
    contacts: ContactLabels | None = None
    name: str = "motion"
    loop: bool = False
    length_unit: LengthUnit | None = None
    first_frame: str = ""

    def __post_init__(self):
        sk = self.skeleton
        rt = np.asarray(self.root_translation, dtype=np.float64)
        rq = np.asarray(self.rotations, dtype=np.float64)
        object.__setattr__(self, "root_translation", rt)
        object.__setattr__(self, "frame_time", float(self.frame_time))
        if not np.isfinite(self.frame_time) or self.frame_time <= 0:
            raise BayesGPDMError(f"{self.name}: frame time must be positive, got {self.frame_time}")
        if not np.isfinite(1.0 / self.frame_time):
            raise BayesGPDMError(
                f"{self.name}: frame time {self.frame_time} s is too small (infinite frame rate)"
            )
        if rt.ndim != 2 or rt.shape[1] != 3:
            raise BayesGPDMError(f"{self.name}: root_translation must be (num_frames, 3)")
        n = rt.shape[0]
        if rq.shape != (n, sk.num_joints, 4):
            raise BayesGPDMError(
                f"{self.name}: rotations must be ({n}, {sk.num_joints}, 4), got {rq.shape}"
            )
        _check_finite(self.name, "root translation", rt)
        _check_finite(self.name, "rotation", rq)
        with np.errstate(over="ignore"):
            norms = np.linalg.norm(rq, axis=-1)
        bad = np.argwhere(norms < 1e-8)
        if bad.size:
            t, j = bad[0]
            raise BayesGPDMError(f"{self.name}: frame {t}, joint {sk.names[j]!r}: zero quaternion")
        huge = ~np.isfinite(norms)
        if huge.any():
            # |q|^2 overflows for finite components over ~1e154, and q / inf would be a zero
            # quaternion: those are normalised once scaled to a largest component of 1
            q = rq[huge] / np.abs(rq[huge]).max(axis=-1, keepdims=True)
            rq = rq.copy()
            rq[huge] = q
            norms = np.where(huge, np.linalg.norm(rq, axis=-1), norms)
        object.__setattr__(self, "rotations", rq / norms[..., None])
        if self.joint_translations is not None:
            jt = np.asarray(self.joint_translations, dtype=np.float64)
            if jt.shape != (n, sk.num_joints, 3):
                raise BayesGPDMError(
                    f"{self.name}: joint_translations must be ({n}, {sk.num_joints}, 3)"
                )
            _check_finite(self.name, "joint translation", jt)
            object.__setattr__(self, "joint_translations", jt)
        if self.contacts is not None and self.contacts.num_frames != n:
            raise BayesGPDMError(
                f"{self.name}: contact labels have {self.contacts.num_frames} frames, "
                f"the motion has {n}"
            )

    @property
    def num_frames(self) -> int:
        return int(self.root_translation.shape[0])

    @property
    def frame_rate(self) -> float:
        return 1.0 / self.frame_time

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return (self.num_frames - 1) * self.frame_time

    @property
    def root_rotation(self) -> np.ndarray:
        """``(num_frames, 4)`` world orientation of the root."""
        return self.rotations[:, 0]

    def local_offsets(self) -> np.ndarray:
        """``(num_frames, num_joints, 3)`` offsets, animated ones where present."""
        if self.joint_translations is not None:
            return self.joint_translations
        return np.broadcast_to(
            self.skeleton.offsets, (self.num_frames, *self.skeleton.offsets.shape)
        )

    def animated_translation_joints(self, atol: float = 1e-9) -> list[int]:
        """Non-root joints whose local offset moves in the clip or differs from the rest offset."""
        if self.joint_translations is None:
            return []
        dev = np.abs(self.joint_translations - self.skeleton.offsets[None]).max(axis=(0, 2))
        return [j for j in range(1, self.skeleton.num_joints) if dev[j] > atol]

    def with_contacts(self, contacts: ContactLabels | None) -> Motion:
        return replace(self, contacts=contacts)

    def slice(self, start: int | None = None, stop: int | None = None) -> Motion:
        """Frames ``start:stop`` as a new motion."""
        s = np.arange(self.num_frames)[start:stop]
        if s.size == 0:
            raise BayesGPDMError(f"{self.name}: empty frame range {start}:{stop}")
        return replace(
            self,
            root_translation=self.root_translation[s],
            rotations=self.rotations[s],
            joint_translations=None
            if self.joint_translations is None
            else self.joint_translations[s],
            contacts=None if self.contacts is None else self.contacts.take(s),
        )

    def world_positions(self) -> np.ndarray:
        """``(num_frames, num_joints + num_effectors, 3)`` world positions (numpy reference FK).

        A plain loop over joints, independent of the JAX kinematics (which tests compare to it).
        """
        sk = self.skeleton
        n, J = self.num_frames, sk.num_joints
        mats = rot.to_matrix(self.rotations)
        offs = self.local_offsets()
        wr = np.empty((n, J, 3, 3))
        wp = np.empty((n, J, 3))
        wr[:, 0] = mats[:, 0]
        wp[:, 0] = self.root_translation
        for j in range(1, J):
            p = sk.parents[j]
            wp[:, j] = wp[:, p] + np.einsum("nab,nb->na", wr[:, p], offs[:, j])
            wr[:, j] = wr[:, p] @ mats[:, j]
        eff = [wp[:, e.joint] + wr[:, e.joint] @ e.offset for e in sk.end_effectors]
        if eff:
            return np.concatenate([wp, np.stack(eff, axis=1)], axis=1)
        return wp


def _check_finite(name: str, what: str, a: np.ndarray) -> None:
    bad = np.argwhere(~np.isfinite(a))
    if bad.size:
        raise BayesGPDMError(f"{name}: frame {bad[0][0]}: non-finite {what} value")
