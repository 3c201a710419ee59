"""Contact labels that hold on any skeleton: bare ankles, ankle + toe joints, 120 Hz with jitter.

The reference is the labelling of the bundled clips on their own skeleton, whose feet carry the
URDF foot box's sole, toe and heel points. The same motion written to BVH keeps only the joints
(bare ankles for DeepMimic, or ankle + toe joints when we give it CMU-style toe joints); its labels
must agree with the reference on at least 90 % of frames, and walking must keep its gait facts
(DATA.md: no flight, double support about 20 %), running its flight phases.
"""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from bayes_gpdm.contacts import (
    FOOT_STATES,
    ContactThresholds,
    calibrate_contacts,
    contact_effectors,
    detect_contacts,
    label_contacts,
)
from bayes_gpdm.contacts.labels import (
    calibrate_heights,
    smoothed_heights_and_speeds,
    smoothing_frames,
)
from bayes_gpdm.kinematics.fk import motion_positions, point_index
from bayes_gpdm.motion.bvh import read_bvh, write_bvh
from bayes_gpdm.motion.deepmimic import WALK_CLIPS
from bayes_gpdm.motion.resample import resample
from bayes_gpdm.motion.skeleton import Skeleton

DATA = Path(__file__).parent / "data"

WALKS = list(WALK_CLIPS)
BOTH, NONE = FOOT_STATES.index("both"), FOOT_STATES.index("none")
#: Frame-to-frame positional noise added at 120 Hz (m, per point and axis): the order of a
#: joint centre solved from markers.
JITTER = 0.005


def _with_toe_joints(motion):
    """The clip with a CMU-style toe joint (ball of the foot, with an End Site) on each ankle."""
    sk = motion.skeleton
    names, parents = list(sk.names), list(sk.parents)
    offsets, kinds, axes = list(sk.offsets), list(sk.kinds), list(sk.axes)
    for side in ("left", "right"):
        names += [f"{side}_toe_base", f"{side}_toe_tip"]
        parents += [sk.index(f"{side}_ankle"), len(names) - 2]
        # ball 11 cm ahead of the ankle and 2 cm above the sole; the toe tip 3 cm further
        offsets += [[0.11, -0.03, 0.0], [0.03, -0.01, 0.0]]
        kinds += ["fixed", "fixed"]
        axes += [np.zeros(3), np.zeros(3)]
    skel = Skeleton(names, parents, offsets, kinds, axes, sk.end_effectors, sk.name)
    identity = np.zeros((motion.num_frames, 4, 4))
    identity[..., 0] = 1.0
    return replace(
        motion, skeleton=skel, rotations=np.concatenate([motion.rotations, identity], axis=1)
    )


def _through_bvh(motion, path):
    write_bvh(motion, path)
    return read_bvh(path)


def _nearest(fine, coarse):
    """Index of the nearest ``coarse`` frame of each ``fine`` frame."""
    t = np.arange(fine.num_frames) * fine.frame_time
    return np.clip(np.rint(t / coarse.frame_time).astype(int), 0, coarse.num_frames - 1)


class Version:
    """One version of a clip: the motion, its world points and its default labels."""

    def __init__(self, motion, positions=None):
        self.motion = motion
        self.positions = motion_positions(motion) if positions is None else positions
        self.labels = label_contacts(motion, positions=self.positions)

    def label(self, effectors=None, **kwargs):
        return label_contacts(self.motion, effectors, positions=self.positions, **kwargs)


@pytest.fixture(scope="module")
def versions(all_clips, tmp_path_factory):
    """Per clip: the original, its BVH round trip, the CMU-style round trip, 120 Hz + jitter."""
    d = tmp_path_factory.mktemp("bvh")
    shared = {}  # one skeleton object per kind, so kinematics compile once per kind and length

    def bvh(motion, kind, path):
        m = _through_bvh(motion, path)
        sk = shared.setdefault(kind, m.skeleton)
        assert sk.names == m.skeleton.names and np.array_equal(sk.offsets, m.skeleton.offsets)
        return replace(m, skeleton=sk)

    out = {}
    for k, name in enumerate([*WALKS, "run"]):
        m = all_clips[name]
        hz = bvh(resample(m, 120.0), "hz", d / f"{k}_120.bvh")
        p = motion_positions(hz)
        noisy = p + np.random.default_rng(k).normal(0.0, JITTER, p.shape)
        out[name] = {
            "orig": Version(m),
            "bvh": Version(bvh(m, "bvh", d / f"{k}.bvh")),
            "toes": Version(bvh(_with_toe_joints(m), "toes", d / f"{k}_toes.bvh")),
            "hz": Version(hz, noisy),
        }
    return out


def _agreement(labels, reference, index=None):
    ref = reference.states if index is None else reference.states[index]
    return float(np.mean(labels.states == ref))


# --- the virtual foot points -------------------------------------------------------------------


def test_virtual_feet_of_bare_ankles_sit_near_the_urdf_foot_box(versions):
    orig, bvh = versions["walk"]["orig"], versions["walk"]["bvh"]
    assert set(contact_effectors(bvh.motion)) == {
        f"{s}_{p}" for s in ("left", "right") for p in ("foot", "toe", "heel")
    }
    for name in ("left_heel", "right_heel", "left_toe", "right_toe"):
        a = orig.positions[:, point_index(orig.motion.skeleton, name)]
        b = bvh.positions[:, point_index(bvh.motion.skeleton, name)]
        # adult proportions vs DeepMimic's 17.7 cm foot box: within 2.5 cm on every frame
        assert np.linalg.norm(a - b, axis=-1).max() < 0.025, name


def test_cmu_heel_is_below_and_behind_the_ankle():
    m = read_bvh(DATA / "bvh_cmu.bvh")
    sk = m.skeleton
    for side in ("left", "right"):
        heel = sk.end_effector(f"{side}_heel")
        ankle = sk.end_effector(f"{side}_foot")
        assert heel.joint == ankle.joint
        toe_dir = sk.offsets[sk.end_effector(f"{side}_toe").joint] * [1, 0, 1]
        toe_dir /= np.linalg.norm(toe_dir)
        # adult ankle height 0.039 H = 6.8 cm at 1.75 m; the heel's back some 5 cm behind
        assert 0.05 < -heel.offset[1] < 0.09
        assert 0.04 < -heel.offset @ toe_dir < 0.09
    # names given by the caller win over the virtual points
    given = read_bvh(DATA / "bvh_cmu.bvh", end_effectors={"left_heel": "LeftToeBase"})
    assert given.skeleton.names[given.skeleton.end_effector("left_heel").joint] == "LeftToeBase"
    lab = label_contacts(m)  # three frames of a T-pose: labelled without error
    assert lab.states.shape == (3,)


# --- (a) BVH round trips keep the labels -------------------------------------------------------


@pytest.mark.parametrize("name", [*WALKS, "run"])
@pytest.mark.parametrize("kind", ["bvh", "toes"])
def test_round_trip_keeps_the_labels(versions, name, kind):
    v = versions[name]
    assert _agreement(v[kind].labels, v["orig"].labels) >= 0.9


def test_bare_ankles_alone_lose_the_labels(versions):
    """Negative control: the ankle joints alone (the labeller before virtual points) fail."""
    agree = [
        _agreement(
            versions[n]["bvh"].label(("left_foot", "right_foot")), versions[n]["orig"].labels
        )
        for n in WALKS
    ]
    assert np.mean(agree) < 0.9


# --- (b, c) gait facts -------------------------------------------------------------------------

# DATA.md: double support about 20 % of a walking cycle. These slow walks (about 1 m/s) sit at
# 23-29 %; 10-35 % rejects both the bare-ankle failure (0-11 % measured) and stance phases merged.


@pytest.mark.parametrize("name", WALKS)
@pytest.mark.parametrize("kind", ["orig", "bvh", "toes", "hz"])
def test_walks_have_no_flight_and_about_a_fifth_double_support(versions, name, kind):
    lab = versions[name][kind].labels
    # at most the clip seam's frame or two (one frame is 2.6 % of a 39-frame cycle)
    assert np.mean(lab.states == NONE) <= 0.05
    assert 0.10 <= np.mean(lab.states == BOTH) <= 0.35


@pytest.mark.parametrize("kind", ["orig", "bvh", "toes", "hz"])
def test_running_keeps_its_flight_phases(versions, kind):
    lab = versions["run"][kind].labels
    assert np.mean(lab.states == NONE) > 0.3  # about half the cycle airborne (48 % measured)
    assert np.mean(lab.states == BOTH) <= 0.05


# --- (d) 120 Hz with jitter ----------------------------------------------------------------------


@pytest.mark.parametrize("name", [*WALKS, "run"])
def test_120_hz_with_jitter_keeps_the_labels(versions, name):
    hz, orig = versions[name]["hz"], versions[name]["orig"]
    assert _agreement(hz.labels, orig.labels, _nearest(hz.motion, orig.motion)) >= 0.9


def test_unsmoothed_speeds_break_at_120_hz(versions):
    """Negative control: raw central differences of the jittered 120 Hz points fail."""
    raw = ContactThresholds(smoothing=0.0)
    agree = []
    for n in WALKS:
        hz, orig = versions[n]["hz"], versions[n]["orig"]
        lab = hz.label(thresholds=raw)
        agree.append(_agreement(lab, orig.labels, _nearest(hz.motion, orig.motion)))
    assert min(agree) < 0.9


# --- smoothing and calibration on known signals -------------------------------------------------


def test_smoothing_window_and_its_derivative():
    assert smoothing_frames(0.1, 1 / 30, 39) == 3
    assert smoothing_frames(0.1, 1 / 120, 150) == 13
    assert smoothing_frames(0.1, 1 / 120, 8) == 7
    assert smoothing_frames(0.1, 1 / 120, 2) == 0
    dt = 1 / 120
    t = np.arange(40) * dt
    # a quadratic path: the quadratic filter's velocity is exact, at the ends too
    pts = np.zeros((40, 1, 3))
    pts[:, 0, 0] = 0.3 * t + 2.0 * t**2
    pts[:, 0, 2] = -0.4 * t
    pts[:, 0, 1] = 0.05 + t**2
    y, v = smoothed_heights_and_speeds(pts, dt, 13)
    np.testing.assert_allclose(y[:, 0], 0.05 + t**2, atol=1e-12)
    np.testing.assert_allclose(v[:, 0], np.hypot(0.3 + 4.0 * t, 0.4), atol=1e-9)
    # a 3-frame window is numpy's central difference inside the clip
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(20, 2, 3))
    _, v3 = smoothed_heights_and_speeds(pts, dt, 3)
    ref = np.linalg.norm(np.gradient(pts[..., [0, 2]], dt, axis=0), axis=-1)
    np.testing.assert_allclose(v3[1:-1], ref[1:-1], atol=1e-9)


def test_calibration_scales_with_the_planted_spread():
    th = ContactThresholds()
    n = 200
    rng = np.random.default_rng(0)
    slow = np.arange(n) < 120
    y = np.empty((n, 3))
    # a rocking ankle: 8 cm of heights while planted, then swinging at 30 cm
    y[:, 0] = np.where(slow, 0.06 + 0.08 * rng.uniform(size=n), 0.3)
    # a still toe: 1 cm of heights while planted
    y[:, 1] = np.where(slow, 0.02 + 0.01 * rng.uniform(size=n), 0.3)
    # a foot held slowly in the air half the time (the top of a jump)
    y[:, 2] = np.where(np.arange(n) < 100, 0.0, 0.6)
    v = np.where(slow, 0.1, 2.0)[:, None].repeat(3, axis=1)
    v[:, 2] = 0.1
    rest, on, off = calibrate_heights(y, v, th)
    assert rest[0] == pytest.approx(0.06, abs=0.01)  # swing frames do not set the rest
    assert 0.065 < on[0] < 0.08  # covers the planted rocking, not a fixed 5 cm
    assert on[1] == th.height_on  # never below the fixed threshold
    assert on[2] == th.height_max  # capped: a foot 60 cm up is not planted
    np.testing.assert_allclose(off - on, th.height_off - th.height_on)


def test_generated_motion_is_judged_by_the_training_calibration(walk):
    cal = calibrate_contacts(walk)
    pos = motion_positions(walk)
    raised = pos + [0.0, 0.2, 0.0]  # the same motion floating 20 cm up
    own, _ = detect_contacts(walk, positions=raised)
    np.testing.assert_array_equal(own, label_contacts(walk).in_contact)  # its own rest floats
    judged, effectors = detect_contacts(walk, positions=raised, calibration=cal)
    assert effectors == cal.effectors and not judged.any()
    same, _ = detect_contacts(walk, positions=pos, calibration=cal)
    np.testing.assert_array_equal(same, label_contacts(walk).in_contact)
