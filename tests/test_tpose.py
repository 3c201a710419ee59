"""The T-pose first frame: detected from the clip, dropped with a warning, reported by inspect."""

import json
import warnings
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bayes_gpdm.cli import main
from bayes_gpdm.motion.bvh import write_bvh
from bayes_gpdm.motion.deepmimic import list_clips, load_clip
from bayes_gpdm.motion.io import TPoseWarning, load_motion
from bayes_gpdm.motion.resample import resample
from bayes_gpdm.motion.tpose import TPOSE_FACTOR, first_frame_check, joint_steps_deg


def test_joint_steps_are_the_summed_relative_rotation_angles():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(5, 4, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    q[2, 1] *= -1  # the same rotation with the other sign
    got = joint_steps_deg(q)
    r = [Rotation.from_quat(q[t][:, [1, 2, 3, 0]]) for t in range(5)]  # scipy: x, y, z, w
    ref = [np.degrees((r[t].inv() * r[t + 1]).magnitude()[1:]).sum() for t in range(4)]
    np.testing.assert_allclose(got, ref, atol=1e-6)


@pytest.mark.parametrize("clip", list_clips())
def test_no_bundled_clip_starts_with_a_tpose(clip):
    check = first_frame_check(load_clip(clip))
    assert not check.is_tpose and check.ratio < 1.0, check.describe()


def with_rest_frame(motion):
    """``motion`` with a rest-pose frame (every rotation the identity) put in front."""
    q = np.zeros_like(motion.rotations[:1])
    q[..., 0] = 1.0
    return replace(
        motion,
        root_translation=np.concatenate([motion.root_translation[:1], motion.root_translation]),
        rotations=np.concatenate([q, motion.rotations]),
        loop=False,
    )


@pytest.fixture(scope="module")
def tpose_file(tmp_path_factory, walk):
    walk120 = resample(walk, 120.0)
    path = tmp_path_factory.mktemp("tpose") / "take.bvh"
    write_bvh(with_rest_frame(walk120), path, scale=0.45 / 0.0254)  # CMU units
    return path, walk120


def test_a_tpose_first_frame_is_dropped_with_a_warning_naming_the_file(tpose_file):
    path, walk120 = tpose_file
    with pytest.warns(TPoseWarning, match=r"take\.bvh: the first frame is a T-pose") as rec:
        m = load_motion(path)
    assert "times the largest step" in str(rec[0].message)
    assert m.num_frames == walk120.num_frames
    assert m.first_frame.startswith("dropped: a T-pose")
    np.testing.assert_allclose(m.root_translation, walk120.root_translation, atol=1e-4)
    assert first_frame_check(load_motion(path, drop_first_frame=False)).ratio > TPOSE_FACTOR


def test_keep_and_drop_are_obeyed_without_a_warning(tpose_file):
    path, walk120 = tpose_file
    with warnings.catch_warnings():
        warnings.simplefilter("error", TPoseWarning)
        kept = load_motion(path, drop_first_frame=False)
        dropped = load_motion(path, drop_first_frame=True)
        real = load_motion("walk")  # a clip without a T-pose: nothing dropped, no warning
    assert kept.num_frames == walk120.num_frames + 1 and kept.first_frame == ""
    assert dropped.num_frames == walk120.num_frames and dropped.first_frame == "dropped (as asked)"
    assert real.num_frames == 39 and real.loop and real.first_frame == ""


def test_a_still_clip_is_not_a_tpose(walk):
    still = replace(
        walk,
        rotations=np.repeat(walk.rotations[:1], 10, axis=0),
        root_translation=np.repeat(walk.root_translation[:1], 10, axis=0),
    )
    still = replace(still, rotations=still.rotations.copy())
    still.rotations[0, 3] = [1.0, 0.0, 0.0, 0.0]
    still.rotations[1:, 3] = Rotation.from_euler("x", 5, degrees=True).as_quat()[[3, 0, 1, 2]]
    check = first_frame_check(still)  # 5 degrees once, then nothing: under the floor
    assert check.first_step_deg == pytest.approx(5.0) and not check.is_tpose


def test_inspect_reports_the_guessed_unit_and_the_dropped_frame(tpose_file, capsys):
    path, walk120 = tpose_file
    with pytest.warns(TPoseWarning):
        assert main(["inspect", str(path), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["frames"] == walk120.num_frames
    assert s["first_frame"].startswith("dropped: a T-pose")
    u = s["length_unit"]
    assert (
        u["unit"] == "cmu" and u["guessed"] and u["metres_per_unit"] == pytest.approx(0.0254 / 0.45)
    )
    assert main(["inspect", str(path), "--keep-first-frame", "--units", "cmu"]) == 0
    out = capsys.readouterr().out
    assert "length unit: cmu (0.05644 m per unit, given" in out and "first frame: kept" in out
