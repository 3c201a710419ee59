"""End to end on a file shaped like the CMU BVH conversions: CMU joint names, CMU length units,
ZYX channels, 120 Hz and a converter's T-pose first frame, made from the bundled walk."""

from dataclasses import replace

import numpy as np
import pytest

from bayes_gpdm.cli import main
from bayes_gpdm.contacts import label_contacts, stance_fraction
from bayes_gpdm.motion.bvh import read_bvh, write_bvh
from bayes_gpdm.motion.io import load_motion
from bayes_gpdm.motion.resample import resample

CMU_NAMES = {
    "root": "Hips",
    "chest": "Spine",
    "neck": "Neck",
    "right_shoulder": "RightArm",
    "right_elbow": "RightForeArm",
    "right_wrist": "RightHand",
    "left_shoulder": "LeftArm",
    "left_elbow": "LeftForeArm",
    "left_wrist": "LeftHand",
    "right_hip": "RightUpLeg",
    "right_knee": "RightLeg",
    "right_ankle": "RightFoot",
    "left_hip": "LeftUpLeg",
    "left_knee": "LeftLeg",
    "left_ankle": "LeftFoot",
}


@pytest.fixture(scope="module")
def cmu_like_file(tmp_path_factory, walk):
    sk = walk.skeleton
    named = replace(sk, names=tuple(CMU_NAMES[n] for n in sk.names))
    walk120 = resample(replace(walk, skeleton=named), 120.0)
    tpose = walk120.slice(0, 1)
    q = np.zeros_like(tpose.rotations)
    q[..., 0] = 1.0
    tpose = replace(tpose, rotations=q)
    both = replace(
        walk120,
        root_translation=np.concatenate([tpose.root_translation, walk120.root_translation]),
        rotations=np.concatenate([tpose.rotations, walk120.rotations]),
    )
    path = tmp_path_factory.mktemp("cmu") / "07_01.bvh"
    write_bvh(both, path, rotation_order="ZYX", scale=0.45 / 0.0254)  # CMU units per metre
    return path, walk120


def test_cmu_like_file_reads_back(cmu_like_file):
    path, walk120 = cmu_like_file
    text = path.read_text()
    assert "CHANNELS 3 Zrotation Yrotation Xrotation" in text and "Frame Time:" in text
    m = read_bvh(path, drop_first_frame=True)  # units guessed
    assert m.num_frames == walk120.num_frames
    assert m.frame_rate == pytest.approx(120.0)
    # the wrists are fixed leaves, which BVH stores as End Sites of the forearms
    ends = {"RightHand": "RightForeArm_end", "LeftHand": "LeftForeArm_end"}
    idx = [m.skeleton.index(ends.get(n, n)) for n in walk120.skeleton.names]
    ref = list(range(walk120.skeleton.num_joints))
    err = np.abs(m.world_positions()[:, idx] - walk120.world_positions()[:, ref])
    assert err.max() < 1e-4  # the unit was guessed right (CMU units), angles survived
    names = {e.name: m.skeleton.names[e.joint] for e in m.skeleton.end_effectors}
    assert names["left_foot"] == "LeftFoot" and names["right_foot"] == "RightFoot"


def test_cmu_like_file_contacts_match_the_clip(cmu_like_file, walk):
    path, _ = cmu_like_file
    m = resample(load_motion(path, drop_first_frame=True), 30.0)
    ours = stance_fraction(label_contacts(m))
    # the file has only ankle points (no sole/toe offsets): stance is close to the clip's
    ref = stance_fraction(label_contacts(walk))
    assert abs(ours["left"] - ref["left"]) < 0.15 and abs(ours["right"] - ref["right"]) < 0.15
    assert 0.45 < ours["left"] < 0.75


def test_cli_inspect_cmu_like_file(cmu_like_file, capsys):
    path, _ = cmu_like_file
    assert main(["inspect", str(path), "--drop-first-frame", "--fps", "30", "--json"]) == 0
    out = capsys.readouterr().out
    assert '"left_foot"' in out
