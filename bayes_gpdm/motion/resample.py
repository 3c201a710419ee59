"""Resampling a motion to another frame rate.

New frames sit at ``t_k = k / rate`` for every ``t_k`` within the clip's duration. Root
translations and animated joint offsets are interpolated linearly; rotations by spherical linear
interpolation (slerp) between the two neighbouring frames, on the shorter arc. Contact labels,
if any, take the state of the nearest original frame.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..errors import BayesGPDMError
from . import rotations as rot
from .motion import ContactLabels, Motion


def resample(motion: Motion, rate: float) -> Motion:
    """``motion`` resampled to ``rate`` frames per second (e.g. 120 Hz mocap to 30 Hz)."""
    if not np.isfinite(rate) or rate <= 0:
        raise BayesGPDMError(f"frame rate must be positive, got {rate}")
    n = motion.num_frames
    dst_t = np.arange(0.0, motion.duration + 1e-9 * motion.frame_time, 1.0 / rate)
    if dst_t.size < 2 and n >= 2:
        raise BayesGPDMError(
            f"{motion.name}: resampling {motion.duration:.3f} s to {rate} Hz leaves one frame"
        )
    # position of each new frame between original frames i and i + 1, fraction u
    x = np.clip(dst_t / motion.frame_time, 0.0, n - 1)
    i = np.minimum(np.floor(x).astype(int), max(n - 2, 0))
    u = x - i
    i1 = np.minimum(i + 1, n - 1)

    def lerp(a):
        shape = (-1,) + (1,) * (a.ndim - 1)
        return a[i] * (1 - u).reshape(shape) + a[i1] * u.reshape(shape)

    q = rot.slerp(motion.rotations[i], motion.rotations[i1], u[:, None])
    contacts = None
    if motion.contacts is not None:
        nearest = np.clip(np.rint(dst_t / motion.frame_time).astype(int), 0, n - 1)
        c = motion.contacts
        contacts = ContactLabels(
            c.end_effectors, c.in_contact[nearest], c.states[nearest], c.alphabet
        )
    return replace(
        motion,
        frame_time=1.0 / rate,
        root_translation=lerp(motion.root_translation),
        rotations=q,
        joint_translations=None
        if motion.joint_translations is None
        else lerp(motion.joint_translations),
        contacts=contacts,
    )
