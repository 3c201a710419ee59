"""A converter's T-pose first frame: detected from the clip itself.

Converters (the widely used CMU BVH conversions among them) often put the skeleton's rest pose,
a T-pose, in front of the take as frame 0. It is not motion: the step from it to frame 1 is a jump
of the arms and legs that no real frame-to-frame step comes near, and kept, it is labelled as a
flight frame and drags the floor estimate down. :func:`first_frame_check` measures that step: the
summed rotation angle of every non-root joint from frame 0 to frame 1, against the largest such
step anywhere else in the clip. The first frame is a T-pose when its step is more than
:data:`TPOSE_FACTOR` times that largest step and at least :data:`TPOSE_MIN_STEP_DEG` degrees.

The rule is the clip's own: it does not depend on the skeleton's joint names, the frame rate or
the rest pose (a converter's rest pose need not be all-zero rotations). On the 20 bundled clips
the first step is at most 0.79 times the largest other step (run; ``tests/test_tpose.py``).

>>> import numpy as np
>>> from bayes_gpdm.motion.deepmimic import load_clip
>>> walk = load_clip("walk")
>>> first_frame_check(walk).is_tpose
False
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .motion import Motion

#: The first step is a T-pose jump when it exceeds this many times the clip's largest other step.
TPOSE_FACTOR = 3.0
#: ... and is at least this many degrees, summed over the non-root joints (a still clip's
#: first step is not a jump, however small its other steps are).
TPOSE_MIN_STEP_DEG = 20.0


class FirstFrameCheck(NamedTuple):
    """The first frame's step against the clip's others.

    Attributes:
        first_step_deg: rotation from frame 0 to frame 1, summed over the non-root joints, degrees.
        largest_other_deg: the largest such step between any later pair of frames.
        is_tpose: the first frame is a T-pose by the module's rule.
    """

    first_step_deg: float
    largest_other_deg: float
    is_tpose: bool

    @property
    def ratio(self) -> float:
        """``first_step_deg / largest_other_deg`` (``inf`` when the others are all zero)."""
        if self.largest_other_deg > 0:
            return self.first_step_deg / self.largest_other_deg
        return float("inf") if self.first_step_deg > 0 else 0.0

    def describe(self) -> str:
        """One sentence with both numbers, for warnings and ``inspect``."""
        return (
            f"the step from frame 0 to frame 1 turns the joints by {self.first_step_deg:.0f}° "
            f"in all, {self.ratio:.1f} times the largest step between any later frames "
            f"({self.largest_other_deg:.1f}°)"
        )


def joint_steps_deg(rotations: np.ndarray) -> np.ndarray:
    """Summed rotation angle of the non-root joints between consecutive frames, degrees.

    Args:
        rotations: ``(num_frames, num_joints, 4)`` unit quaternions (w, x, y, z).

    Returns:
        ``(num_frames - 1,)``: step ``t`` is from frame ``t`` to frame ``t + 1``.
    """
    q = np.asarray(rotations, dtype=np.float64)[:, 1:]
    dot = np.abs(np.sum(q[1:] * q[:-1], axis=-1))  # |cos(angle / 2)|, q and -q alike
    angle = 2.0 * np.arccos(np.clip(dot, 0.0, 1.0))
    return np.degrees(angle).sum(axis=-1)


def first_frame_check(motion: Motion) -> FirstFrameCheck:
    """Whether ``motion``'s first frame is a converter's T-pose (see the module docstring).

    A clip of fewer than three frames, or with one joint, has no later step to compare with and
    is never a T-pose.
    """
    if motion.num_frames < 3 or motion.skeleton.num_joints < 2:
        return FirstFrameCheck(0.0, 0.0, False)
    steps = joint_steps_deg(motion.rotations)
    first, other = float(steps[0]), float(steps[1:].max())
    jump = first >= TPOSE_MIN_STEP_DEG and first > TPOSE_FACTOR * other
    return FirstFrameCheck(first, other, bool(jump))


__all__ = [
    "TPOSE_FACTOR",
    "TPOSE_MIN_STEP_DEG",
    "FirstFrameCheck",
    "first_frame_check",
    "joint_steps_deg",
]
