"""Bundled clips written to BVH and read back through the generic loader keep their poses."""

import numpy as np
import pytest

from bayes_gpdm.cli import main
from bayes_gpdm.motion.bvh import write_bvh
from bayes_gpdm.motion.io import load_motion

CLIPS = ["walk", "run", "cartwheel", "walker/turn_left0"]


@pytest.mark.parametrize("name", CLIPS)
@pytest.mark.parametrize(("order", "units", "scale"), [("ZXY", "cm", 100.0), ("XYZ", "m", 1.0)])
def test_bvh_round_trip_of_bundled_clip(tmp_path, all_clips, name, order, units, scale):
    m = all_clips[name]
    p = tmp_path / "clip.bvh"
    write_bvh(m, p, rotation_order=order, scale=scale)
    back = load_motion(p, bvh_units=units)
    assert back.num_frames == m.num_frames
    assert back.frame_time == pytest.approx(m.frame_time, rel=1e-6)
    # joints keep their names except fixed leaves, which BVH stores as End Sites
    rename = {"left_wrist": "left_elbow_end", "right_wrist": "right_elbow_end"}
    idx = [back.skeleton.index(rename.get(n, n)) for n in m.skeleton.names]
    err = np.abs(back.world_positions()[:, idx] - m.world_positions()[:, : m.skeleton.num_joints])
    assert err.max() < 1e-5
    assert back.skeleton.end_effector("left_foot").joint == back.skeleton.index("left_ankle")


def test_inspect_reads_a_bvh_file(tmp_path, walk, capsys):
    p = tmp_path / "walk.bvh"
    write_bvh(walk, p, scale=100.0)
    assert main(["inspect", str(p), "--units", "cm", "--json"]) == 0
    out = capsys.readouterr().out
    assert '"frames": 39' in out and "left_foot" in out
