from dataclasses import replace

import numpy as np
import pytest

from bayes_gpdm.contacts import label_contacts
from bayes_gpdm.errors import BayesGPDMError
from bayes_gpdm.motion import rotations as rot
from bayes_gpdm.motion.motion import Motion
from bayes_gpdm.motion.resample import resample


def test_same_rate_is_identity(walk):
    r = resample(walk, walk.frame_rate)
    assert r.num_frames == walk.num_frames
    np.testing.assert_allclose(r.world_positions(), walk.world_positions(), atol=1e-9)


def test_constant_angular_velocity_is_interpolated_exactly(walk):
    """Slerp between frames of a uniform rotation lands on the uniform rotation itself."""
    sk = walk.skeleton
    n = 121
    t = np.arange(n) / 120.0
    q = np.zeros((n, sk.num_joints, 4))
    q[..., 0] = 1.0
    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    j = sk.index("left_hip")
    q[:, j] = rot.from_axis_angle(axis, 3.0 * t)  # 3 rad/s
    root = np.stack([t, np.full(n, 0.9), 0 * t], axis=1)
    m = Motion(sk, 1 / 120, root, q, name="synthetic")
    r = resample(m, 50.0)
    tt = np.arange(r.num_frames) / 50.0
    expect = rot.from_axis_angle(axis, 3.0 * tt)
    np.testing.assert_allclose(rot.to_matrix(r.rotations[:, j]), rot.to_matrix(expect), atol=1e-12)
    np.testing.assert_allclose(r.root_translation[:, 0], tt, atol=1e-12)


def test_downsampling_recovers_original_frames(walk):
    walk = replace(walk, frame_time=1 / 30)  # the clip stores 0.033332 s; make 120 Hz align
    up = resample(walk, 120.0)
    assert up.num_frames == 4 * (walk.num_frames - 1) + 1
    down = resample(up, walk.frame_rate)
    np.testing.assert_allclose(down.world_positions(), walk.world_positions(), atol=1e-6)


def test_labels_follow_nearest_frame(walk):
    walk = replace(walk, frame_time=1 / 30)
    m = walk.with_contacts(label_contacts(walk))
    up = resample(m, 120.0)
    np.testing.assert_array_equal(up.contacts.states[::4], m.contacts.states)


def test_bad_rate(walk):
    with pytest.raises(BayesGPDMError):
        resample(walk, 0.0)
    with pytest.raises(BayesGPDMError, match="one frame"):
        resample(walk.slice(0, 2), 1.0)
