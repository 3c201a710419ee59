import dataclasses
import json

import numpy as np
import pytest

from bayes_gpdm.errors import BayesGPDMError, MotionFileError, UnknownClipError
from bayes_gpdm.motion.deepmimic import (
    FRAME_JOINTS,
    clip_path,
    humanoid_skeleton,
    list_clips,
    load_clip,
    read_deepmimic,
)
from bayes_gpdm.motion.io import load_motion

# Frame counts and frame times from DATA.md (independent of the loader)
EXPECTED_FRAMES = {
    "walk": 39,
    "run": 25,
    "jump": 107,
    "crawl": 177,
    "cartwheel": 164,
    "roll": 121,
    "spin": 107,
    "spinkick": 78,
    "dance_a": 98,
    "dance_b": 153,
    "kick": 47,
    "punch": 65,
    "backflip": 29,
    "walker/0walk_forward": 38,
    "walker/turn_left0": 38,
}


def test_listing_has_every_humanoid_and_walker_clip():
    clips = list_clips()
    assert len(clips) == 20
    for name in EXPECTED_FRAMES:
        assert name in clips
    assert "laikago_walk" not in " ".join(clips)  # the quadruped is not ours


@pytest.mark.parametrize("name", sorted(EXPECTED_FRAMES))
def test_frame_counts(name, all_clips):
    assert all_clips[name].num_frames == EXPECTED_FRAMES[name]


def test_walk_facts(walk):
    assert walk.frame_rate == pytest.approx(30.0, rel=1e-3)
    assert walk.loop
    raw = json.loads(clip_path("walk").read_text())["Frames"]
    np.testing.assert_allclose(walk.root_translation, np.array(raw)[:, 1:4])
    # right knee angle sits at column 20 of a frame (after 1+3+4+4+4+4 values)
    sk = walk.skeleton
    j = sk.index("right_knee")
    ang = 2 * np.arctan2(walk.rotations[:, j, 3], walk.rotations[:, j, 0])
    np.testing.assert_allclose(ang, np.array(raw)[:, 20], atol=1e-12)


def test_skeleton_from_urdf_scaled():
    sk = humanoid_skeleton()
    assert sk.num_joints == 15
    hip, knee = sk.index("left_hip"), sk.index("left_knee")
    assert sk.parents[knee] == hip
    assert np.linalg.norm(sk.offsets[knee]) == pytest.approx(1.686184 * 0.25)
    assert sk.kinds[knee] == "revolute" and np.allclose(sk.axes[knee], [0, 0, 1])
    assert sk.kinds[sk.index("left_wrist")] == "fixed"
    for name in ("left_foot", "right_foot", "left_toe", "right_toe", "left_hand", "right_hand"):
        sk.end_effector(name)
    assert {n for n, _ in FRAME_JOINTS} <= set(sk.names)


def test_planted_sole_is_near_the_floor(walk):
    p = walk.world_positions()
    sk = walk.skeleton
    j = sk.num_joints + sk.end_effector_names.index("left_foot")
    assert -0.01 < p[:, j, 1].min() < 0.02  # the sole touches y = 0 when planted


def test_unknown_clip():
    with pytest.raises(UnknownClipError, match="walk"):
        load_clip("wlak")
    with pytest.raises(BayesGPDMError, match="neither a bundled clip"):
        load_motion("wlak")


def _write(tmp_path, doc, name="clip.txt"):
    p = tmp_path / name
    p.write_text(doc if isinstance(doc, str) else json.dumps(doc))
    return p


def _frames(n=3):
    f = json.loads(clip_path("walk").read_text())["Frames"][:n]
    return [list(x) for x in f]


def test_malformed_json(tmp_path):
    p = _write(tmp_path, '{"Loop": "wrap",\n "Frames": [[1, 2,\n')
    with pytest.raises(MotionFileError, match=r"clip.txt, line \d+: not valid JSON"):
        read_deepmimic(p)


def test_wrong_frame_length(tmp_path):
    fr = _frames()
    fr[1] = fr[1][:-3]
    with pytest.raises(MotionFileError, match=r"frame 1: expected 44 numbers per frame.*got 41"):
        read_deepmimic(_write(tmp_path, {"Loop": "none", "Frames": fr}))


def test_non_finite_value(tmp_path):
    fr = _frames()
    p = _write(
        tmp_path, json.dumps({"Loop": "none", "Frames": fr}).replace(str(fr[2][5]), "NaN", 1)
    )
    with pytest.raises(MotionFileError, match="non-finite"):
        read_deepmimic(p)


def test_huge_quaternion_components_give_unit_quaternions(tmp_path):
    # found by tests/test_fuzz_readers.py: a root quaternion w of 1.34e154 (finite, but its
    # square overflows) became the zero quaternion (q / inf) in a Motion that was returned
    fr = _frames()
    fr[1][4] = 1.3407807929942597e154
    m = read_deepmimic(_write(tmp_path, {"Loop": "none", "Frames": fr}))
    np.testing.assert_allclose(np.linalg.norm(m.rotations, axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(m.rotations[1, 0], [1.0, 0.0, 0.0, 0.0], atol=1e-12)


def test_json_numbers_and_nesting_beyond_what_python_reads(tmp_path):
    # a JSON integer too large for a float (fuzzing found OverflowError from numpy), one of more
    # digits than Python converts, and arrays nested past the recursion limit
    text = json.dumps({"Loop": "none", "Frames": _frames()})
    first = str(_frames()[0][0])
    p = _write(tmp_path, text.replace(first, "1" + "0" * 400, 1))
    with pytest.raises(MotionFileError, match=r"clip.txt, frame 0: value at position 0 is too"):
        read_deepmimic(p)
    p = _write(tmp_path, text.replace(first, "1" * 5000, 1))
    with pytest.raises(MotionFileError, match=r"clip.txt: not a DeepMimic motion: Exceeds"):
        read_deepmimic(p)
    p = _write(tmp_path, "[" * 100_000)
    with pytest.raises(MotionFileError, match=r"clip.txt: .*nested too deeply"):
        read_deepmimic(p)


def test_a_frame_duration_too_small_for_a_frame_rate(tmp_path):
    # found probing while fuzzing: a denormal duration gave a Motion with an infinite frame rate
    fr = _frames()
    for f in fr:
        f[0] = 1e-320
    with pytest.raises(MotionFileError, match=r"clip.txt: frame duration 1e-320 s is too small"):
        read_deepmimic(_write(tmp_path, {"Loop": "none", "Frames": fr}))
    with pytest.raises(BayesGPDMError, match=r"clip: frame time 1e-320 s is too small"):
        dataclasses.replace(load_clip("walk"), frame_time=1e-320, name="clip")


def test_missing_frames(tmp_path):
    with pytest.raises(MotionFileError, match="Frames"):
        read_deepmimic(_write(tmp_path, {"Loop": "none"}))
    with pytest.raises(MotionFileError, match="non-empty"):
        read_deepmimic(_write(tmp_path, {"Loop": "none", "Frames": []}))


def test_missing_file(tmp_path):
    with pytest.raises(MotionFileError, match="no such file"):
        load_motion(tmp_path / "absent.bvh")
