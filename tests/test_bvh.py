"""BVH reader and writer: real-world-like files, hand-computed FK, round trips, errors."""

from __future__ import annotations

import itertools
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bayes_gpdm.errors import BayesGPDMError, EndEffectorNotFoundError, MotionFileError
from bayes_gpdm.motion import Motion, Skeleton
from bayes_gpdm.motion import rotations as rot
from bayes_gpdm.motion.bvh import UNITS, guess_bvh_scale, read_bvh, write_bvh

DATA = Path(__file__).parent / "data"
CMU = DATA / "bvh_cmu.bvh"
REVOLUTE = DATA / "bvh_revolute.bvh"
CMU_UNIT = 0.0254 / 0.45
ORDERS = ["".join(p) for p in itertools.permutations("XYZ")]


# --- An independent reference: rotation matrices written out by hand -----------------------------


def rx(deg):
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def ry(deg):
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rz(deg):
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def euler_matrix(order, angles):
    """BVH channel order: the rotations multiplied left to right in the listed order."""
    out = np.eye(3)
    for axis, angle in zip(order, angles, strict=True):
        out = out @ {"X": rx, "Y": ry, "Z": rz}[axis](angle)
    return out


def hand_fk(chain, scale):
    """World positions of ``(name, parent, translation, order, angles)`` rows, parents first."""
    frames = {}
    for name, parent, translation, order, angles in chain:
        r_parent, p_parent = frames.get(parent, (np.eye(3), np.zeros(3)))
        p = p_parent + r_parent @ (np.asarray(translation, dtype=float) * scale)
        frames[name] = (r_parent @ euler_matrix(order, angles), p)
    return {name: p for name, (_, p) in frames.items()}


def assert_matches_hand_fk(motion, frame, chain, scale):
    world = motion.world_positions()[frame]
    for name, expected in hand_fk(chain, scale).items():
        got = world[motion.skeleton.index(name)]
        np.testing.assert_allclose(got, expected, atol=1e-9, err_msg=name)


# --- CMU-style file: ZYX rotations, CMU units, 120 Hz, T-pose first frame ------------------------


def test_cmu_units_guessed_and_named():
    guessed = read_bvh(CMU)
    np.testing.assert_allclose(
        guessed.skeleton.offsets[2], np.array([1.36306, -1.79463, 0.83929]) * CMU_UNIT
    )
    for other in (read_bvh(CMU, units="cmu"), read_bvh(CMU, scale=CMU_UNIT)):
        np.testing.assert_allclose(other.world_positions(), guessed.world_positions())
    in_units = read_bvh(CMU, scale=1.0)
    guess = guess_bvh_scale(in_units.skeleton.offsets, in_units.skeleton.parents)
    assert guess.unit == "cmu" and guess.scale == pytest.approx(CMU_UNIT)
    assert 1.0 < guess.height < 2.2


def test_cmu_structure_frame_time_and_feet():
    m = read_bvh(CMU)
    sk = m.skeleton
    assert m.name == "bvh_cmu" and m.num_frames == 3
    assert m.frame_time == pytest.approx(0.0083333) and m.frame_rate == pytest.approx(120, rel=1e-4)
    assert sk.names[:7] == (
        "Hips", "LHipJoint", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "LeftToeBase_end"
    )
    assert sk.num_joints == 20 and sk.names[-1] == "Head_end"
    assert sk.kinds[0] == "free"
    assert [sk.names[j] for j, k in enumerate(sk.kinds) if k == "fixed"] == [
        "LeftToeBase_end", "RightToeBase_end", "Head_end"
    ]
    assert m.joint_translations is None
    effectors = {e.name: sk.names[e.joint] for e in sk.end_effectors}
    assert effectors == {
        "left_foot": "LeftFoot", "right_foot": "RightFoot",
        "left_toe": "LeftToeBase", "right_toe": "RightToeBase",
        # virtual heels on the ankles (skeleton.virtual_foot_points)
        "left_heel": "LeftFoot", "right_heel": "RightFoot",
    }


def test_cmu_t_pose_first_frame_dropped():
    full = read_bvh(CMU)
    np.testing.assert_allclose(np.abs(full.rotations[0, :, 0]), 1.0)  # T-pose: no rotation
    dropped = read_bvh(CMU, drop_first_frame=True)
    assert dropped.num_frames == 2
    np.testing.assert_allclose(dropped.rotations, full.rotations[1:])
    np.testing.assert_allclose(dropped.root_translation, full.root_translation[1:])


def test_cmu_world_positions_match_hand_computed_matrices():
    zyx = "ZYX"
    chain = [
        ("Hips", None, (9.5210, 17.8012, -16.9145), zyx, (-4.1021, -9.875, 2.0113)),
        ("LHipJoint", "Hips", (0, 0, 0), zyx, (0, 0, 0)),
        ("LeftUpLeg", "LHipJoint", (1.36306, -1.79463, 0.83929), zyx, (10.25, 15.5, -35.75)),
        ("LeftLeg", "LeftUpLeg", (2.44811, -6.72613, 0), zyx, (0, 0, 45.5)),
        ("LeftFoot", "LeftLeg", (2.56220, -7.03959, 0), zyx, (-12.25, 20.0, -30.0)),
        ("LeftToeBase", "LeftFoot", (0.15764, -0.43311, 2.32255), zyx, (5.0, -2.5, 15.0)),
        ("LeftToeBase_end", "LeftToeBase", (0, 0, 1.18188), "", ()),
        ("RHipJoint", "Hips", (0, 0, 0), zyx, (0, 0, 0)),
        ("RightUpLeg", "RHipJoint", (-1.30552, -1.79463, 0.83929), zyx, (-8.5, -4.0, -25.0)),
        ("RightLeg", "RightUpLeg", (-2.54253, -6.98555, 0), zyx, (0, 0, 20.0)),
        ("LowerBack", "Hips", (0, 0, 0), zyx, (2.0, 1.0, 5.0)),
        ("Spine", "LowerBack", (0.02827, 2.03559, -0.19338), zyx, (-1.0, 0.5, 6.0)),
        ("Spine1", "Spine", (0.05672, 2.04885, -0.04275), zyx, (0.6, -0.2, 2.2)),
        ("Neck", "Spine1", (0, 0, 0), zyx, (0, 0, 0)),
        ("Neck1", "Neck", (-0.05417, 1.74624, 0.17202), zyx, (-4.4, 3.0, -8.0)),
        ("Head", "Neck1", (0.10407, 1.76136, -0.12397), zyx, (6.6, -5.2, 15.4)),
        ("Head_end", "Head", (0, 1.8, 0), "", ()),
    ]
    m = read_bvh(CMU, units="cmu")
    assert_matches_hand_fk(m, 2, chain, CMU_UNIT)
    feet = m.world_positions()[2, m.skeleton.num_joints :]
    np.testing.assert_allclose(feet[0], m.world_positions()[2, m.skeleton.index("LeftFoot")])


# --- Studio-style file: 6 channels everywhere, cm, mixed orders, namespaces, CRLF ----------------


@pytest.fixture
def studio(tmp_path):
    """The studio file, with CRLF line endings whatever git did to the checked-out copy."""
    raw = (DATA / "bvh_studio.bvh").read_bytes().replace(b"\r\n", b"\n")
    path = tmp_path / "bvh_studio.bvh"
    path.write_bytes(raw.replace(b"\n", b"\r\n"))
    assert b"\t" in raw and b"\n\n" in raw
    return path


def studio_chain(leg_y):
    zxy, xyz, yxz = "ZXY", "XYZ", "YXZ"
    return [
        ("mixamorig:Hips", None, (1.5, 97.0, -3.0), zxy, (15.0, -10.0, 30.0)),
        ("mixamorig:Spine", "mixamorig:Hips", (0, 9.9, -1.2), yxz, (5.0, 10.0, -2.0)),
        ("mixamorig:Head", "mixamorig:Spine", (0, 50, 0), yxz, (-20.0, 15.0, 4.0)),
        ("mixamorig:Head_end", "mixamorig:Head", (0, 18, 0), "", ()),
        ("mixamorig:LeftUpLeg", "mixamorig:Hips", (9, -6.5, 0), zxy, (10.0, -30.0, 5.0)),
        ("mixamorig:LeftLeg", "mixamorig:LeftUpLeg", (0, leg_y, 0.5), zxy, (0, 45.0, 0)),
        ("mixamorig:LeftFoot", "mixamorig:LeftLeg", (0, -40, -2), zxy, (-5.0, -15.0, 2.0)),
        ("mixamorig:LeftToeBase", "mixamorig:LeftFoot", (0, -7, 12), zxy, (0, 20.0, 0)),
        ("mixamorig:LeftToe_End", "mixamorig:LeftToeBase", (0, 0, 8), zxy, (0, 0, 0)),
        ("mixamorig:RightUpLeg", "mixamorig:Hips", (-9, -6.5, 0), xyz, (25.0, -5.0, 3.0)),
        ("mixamorig:RightLeg", "mixamorig:RightUpLeg", (0, -42, 0.5), xyz, (30.0, 0, 0)),
        ("mixamorig:RightFoot", "mixamorig:RightLeg", (0, -40, -2), xyz, (-10.0, 8.0, 1.0)),
        ("mixamorig:RightToeBase", "mixamorig:RightFoot", (0, -7, 12), xyz, (15.0, 0, 0)),
    ]


def test_studio_file_matches_hand_computed_matrices(studio):
    m = read_bvh(studio)
    assert m.frame_time == pytest.approx(0.0333333)
    np.testing.assert_allclose(m.skeleton.offsets[1], [0.0, 0.099, -0.012])  # cm guessed
    assert_matches_hand_fk(m, 0, studio_chain(leg_y=-43.0), 0.01)
    np.testing.assert_allclose(m.root_translation[1], [0.0, 0.98, 0.0])


def test_studio_position_channels_replace_offsets(studio):
    m = read_bvh(studio)
    sk = m.skeleton
    leg = sk.index("mixamorig:LeftLeg")
    assert m.animated_translation_joints() == [leg]
    np.testing.assert_allclose(m.joint_translations[1], sk.offsets)
    np.testing.assert_allclose(m.joint_translations[0, leg], [0.0, -0.43, 0.005])
    relative = read_bvh(studio, position_channels="relative")
    np.testing.assert_allclose(relative.root_translation[0], [0.015, 1.95, -0.03])
    np.testing.assert_allclose(relative.joint_translations[1, 1:3], 2 * sk.offsets[1:3])


def test_studio_names_kinds_and_feet(studio):
    sk = read_bvh(studio).skeleton
    assert sk.names[:4] == (
        "mixamorig:Hips", "mixamorig:Spine", "mixamorig:Head", "mixamorig:Head_end"
    )
    assert "mixamorig:LeftToe_End_end" in sk.names
    assert set(sk.kinds[1:]) == {"spherical", "fixed"}
    effectors = {e.name: sk.names[e.joint] for e in sk.end_effectors}
    assert effectors["left_foot"] == "mixamorig:LeftFoot"
    assert effectors["right_toe"] == "mixamorig:RightToeBase"


# --- One, two and zero rotation channels ---------------------------------------------------------


def test_revolute_spherical_and_fixed_joints():
    m = read_bvh(REVOLUTE)
    sk = m.skeleton
    kinds = dict(zip(sk.names, sk.kinds, strict=True))
    assert kinds == {
        "pelvis": "free", "left_hip": "spherical", "left_knee": "revolute",
        "left_ankle": "fixed", "left_ankle_end": "fixed", "right_hip": "spherical",
        "right_knee": "revolute", "right_ankle": "fixed", "right_ankle_end": "fixed",
        "neck": "spherical", "neck_end": "fixed",
    }
    np.testing.assert_allclose(sk.axes[sk.index("left_knee")], [1, 0, 0])
    np.testing.assert_allclose(sk.axes[sk.index("right_knee")], [0, 0, 1])
    np.testing.assert_allclose(sk.axes[sk.index("left_hip")], 0)
    knee = rot.to_matrix(m.rotations[1, sk.index("left_knee")])
    np.testing.assert_allclose(knee, rx(60.0), atol=1e-12)
    np.testing.assert_allclose(np.abs(m.rotations[:, sk.index("left_ankle"), 0]), 1.0)


def test_revolute_file_matches_hand_computed_matrices():
    chain = [
        ("pelvis", None, (0.2, 0.9, -0.1), "YXZ", (30.0, 10.0, -5.0)),
        ("left_hip", "pelvis", (0.1, -0.05, 0), "ZX", (20.0, -40.0)),
        ("left_knee", "left_hip", (0, -0.42, 0), "X", (60.0,)),
        ("left_ankle", "left_knee", (0, -0.41, 0), "", ()),
        ("left_ankle_end", "left_ankle", (0, -0.05, 0.12), "", ()),
        ("right_hip", "pelvis", (-0.1, -0.05, 0), "XYZ", (-15.0, 25.0, 5.0)),
        ("right_knee", "right_hip", (0, -0.42, 0), "Z", (-50.0,)),
        ("right_ankle", "right_knee", (0, -0.41, 0), "", ()),
        ("neck", "pelvis", (0, 0.6, 0), "ZYX", (10.0, -20.0, 5.0)),
        ("neck_end", "neck", (0, 0.25, 0), "", ()),
    ]
    assert_matches_hand_fk(read_bvh(REVOLUTE), 1, chain, 1.0)


# --- Units ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("unit", sorted(UNITS))
def test_guess_picks_the_unit_of_a_human_sized_skeleton(unit):
    parents = np.array([-1, 0, 1, 0, 3])
    offsets = np.array([[0, 0, 0], [0, 0.5, 0], [0, 0.3, 0], [0.1, -0.9, 0], [0, -0.1, 0.1]])
    guess = guess_bvh_scale(offsets / UNITS[unit], parents)
    assert guess.unit == unit
    assert guess.height == pytest.approx(1.8)


def test_implausible_size_warns_and_scale_options_are_checked(tmp_path):
    path = tmp_path / "tiny.bvh"
    path.write_text(TEMPLATE)
    with pytest.warns(UserWarning, match="units="):
        read_bvh(path, require_feet=False)
    with pytest.raises(BayesGPDMError, match="not both"):
        read_bvh(path, scale=1.0, units="cm")
    with pytest.raises(BayesGPDMError, match="unknown units"):
        read_bvh(path, units="furlong")
    with pytest.raises(BayesGPDMError, match="positive"):
        read_bvh(path, scale=0.0)


# --- Round trips ---------------------------------------------------------------------------------

# name, parent, offset (m), kind; depth-first order, as the writer writes it
ROUND_TRIP_JOINTS = [
    ("hips", -1, (0.0, 0.0, 0.0), "free"),
    ("spine", 0, (0.0, 0.2, 0.01), "spherical"),
    ("head", 1, (0.0, 0.5, 0.0), "spherical"),
    ("head_end", 2, (0.0, 0.2, 0.05), "fixed"),
    ("left hip", 0, (0.1, -0.05, 0.0), "spherical"),
    ("left_knee", 4, (0.0, -0.42, 0.0), "revolute"),
    ("left_ankle", 5, (0.0, -0.41, 0.0), "fixed"),
    ("left_ankle_end", 6, (0.0, -0.05, 0.12), "fixed"),
    ("right_foot", 0, (-0.1, -0.9, 0.0), "spherical"),
]
SPHERICAL = [j for j, row in enumerate(ROUND_TRIP_JOINTS) if row[3] in ("free", "spherical")]


def round_trip_motion(spherical_rotations, knee_angles, root_translation, joint_translations=None):
    names, parents, offsets, kinds = zip(*ROUND_TRIP_JOINTS, strict=True)
    axes = np.zeros((len(names), 3))
    axes[5] = [0.0, 0.0, 1.0]
    sk = Skeleton(names, parents, offsets, kinds, axes)
    n = root_translation.shape[0]
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, len(names), 1))
    q[:, SPHERICAL] = spherical_rotations
    q[:, 5] = rot.from_matrix(np.stack([rz(a) for a in knee_angles]))
    return Motion(sk, 1 / 30, root_translation, q, joint_translations, name="rt")


def frame_values(path):
    lines = path.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("Frame Time:")) + 1
    return np.array([[float(v) for v in line.split()] for line in lines[start:]])


def same_names(name):
    return name.replace(" ", "_")


def assert_same_world_positions(original, reread, atol):
    names = [same_names(n) for n in original.skeleton.names]
    idx = [reread.skeleton.index(n) for n in names]
    got = reread.world_positions()[:, idx]
    np.testing.assert_allclose(got, original.world_positions()[:, : len(names)], atol=atol)


principal = st.tuples(
    st.floats(-179.0, 179.0), st.floats(-89.0, 89.0), st.floats(-179.0, 179.0)
)


@settings(max_examples=30, deadline=None)
@given(
    order=st.sampled_from(ORDERS),
    angles=st.lists(st.lists(principal, min_size=5, max_size=5), min_size=2, max_size=3),
    knee=st.floats(-85.0, 85.0),  # inside every order's principal range
    shift=st.floats(-5.0, 5.0),
    units=st.sampled_from(["m", "cm"]),
)
def test_round_trip_reproduces_angles_and_positions(
    tmp_path_factory, order, angles, knee, shift, units
):
    angles = np.array(angles)
    n = angles.shape[0]
    mats = [[euler_matrix(order, a) for a in frame] for frame in angles]
    root = np.array([[shift, 0.95, -shift]] * n) + np.arange(n)[:, None] * 0.01
    motion = round_trip_motion(rot.from_matrix(np.array(mats)), [knee] * n, root)
    folder = tmp_path_factory.mktemp("rt")
    path = folder / "rt.bvh"
    write_bvh(motion, path, rotation_order=order, scale=1 / UNITS[units])
    values = frame_values(path)
    written = values[:, 3:].reshape(n, -1, 3)  # per joint with rotation channels, in file order
    np.testing.assert_allclose(written[:, :3], angles[:, :3], atol=1e-6)  # hips, spine, head
    np.testing.assert_allclose(written[:, [3, 6]], angles[:, 3:], atol=1e-6)  # left hip, foot
    reread = read_bvh(path, units=units)
    assert reread.skeleton.names == tuple(same_names(n) for n in motion.skeleton.names)
    assert_same_world_positions(motion, reread, atol=1e-5)
    again = folder / "again.bvh"
    write_bvh(reread, again, rotation_order=order, scale=1 / UNITS[units])
    assert again.read_text() == path.read_text()


unit_quaternions = st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(
    lambda v: np.linalg.norm(v) > 0.1
)


@settings(max_examples=30, deadline=None)
@given(
    order=st.sampled_from(ORDERS),
    quats=st.lists(st.lists(unit_quaternions, min_size=5, max_size=5), min_size=2, max_size=2),
    stretch=st.floats(-0.2, 0.2),
    mode=st.sampled_from(["absolute", "relative"]),
)
def test_round_trip_of_any_rotation_and_animated_translation(
    tmp_path_factory, order, quats, stretch, mode
):
    q = rot.normalize(np.array(quats))
    root = np.array([[0.3, 0.9, -1.0], [0.35, 0.92, -0.9]])
    offsets = np.array([row[2] for row in ROUND_TRIP_JOINTS])
    jt = np.tile(offsets, (2, 1, 1))
    jt[1, 5, 1] += stretch  # a stretched knee
    jt[:, 0] = root
    motion = round_trip_motion(q, [10.0, -20.0], root, jt)
    path = tmp_path_factory.mktemp("any") / "any.bvh"
    write_bvh(motion, path, rotation_order=order, scale=100.0, position_channels=mode)
    reread = read_bvh(path, units="cm", position_channels=mode)
    assert_same_world_positions(motion, reread, atol=1e-5)
    got = rot.to_matrix(reread.rotations[:, SPHERICAL])
    np.testing.assert_allclose(got, rot.to_matrix(q), atol=1e-6)
    if abs(stretch) > 1e-6:
        assert reread.animated_translation_joints() == [reread.skeleton.index("left_knee")]


def test_written_file_layout(tmp_path):
    motion = round_trip_motion(
        np.tile([1.0, 0.0, 0.0, 0.0], (1, 5, 1)), [0.0], np.array([[0.0, 1.0, 0.0]])
    )
    path = tmp_path / "layout.bvh"
    write_bvh(motion, path, rotation_order="zyx", scale=100.0, precision=3)
    text = path.read_text()
    assert text.startswith("HIERARCHY\nROOT hips\n{\n\tOFFSET 0.000 0.000 0.000\n")
    assert "CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation" in text
    assert "JOINT left_hip" in text and text.count("End Site") == 2
    assert "\nFrames: 1\nFrame Time: 0.03333333333333333\n" in text
    assert text.endswith("0.000 100.000 0.000" + " 0.000" * 21 + "\n")
    assert "-0.000" not in text


def test_write_leaves_no_temporary_file(tmp_path):
    motion = read_bvh(REVOLUTE)
    path = tmp_path / "out.bvh"
    write_bvh(motion, path)
    write_bvh(motion, path, rotation_order="XYZ")  # overwrite
    assert [p.name for p in tmp_path.iterdir()] == ["out.bvh"]
    assert "Xrotation Yrotation Zrotation" in path.read_text()


def test_failed_write_leaves_nothing(tmp_path):
    motion = read_bvh(REVOLUTE)
    target = tmp_path / "taken.bvh"
    target.mkdir()  # os.replace onto a directory fails after the temporary file is written
    with pytest.raises(OSError):
        write_bvh(motion, target)
    assert [p.name for p in tmp_path.iterdir()] == ["taken.bvh"]
    assert list(target.iterdir()) == []
    with pytest.raises(BayesGPDMError, match="permutation"):
        write_bvh(motion, tmp_path / "bad.bvh", rotation_order="XXY")
    with pytest.raises(BayesGPDMError, match="positive"):
        write_bvh(motion, tmp_path / "bad.bvh", scale=-1.0)
    assert not (tmp_path / "bad.bvh").exists()


# --- Malformed input -----------------------------------------------------------------------------

TEMPLATE = """\
HIERARCHY
ROOT Hips
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT LeftFoot
\t{
\t\tOFFSET 0.1 -0.1 0
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0 -0.1 0
\t\t}
\t}
\tJOINT RightFoot
\t{
\t\tOFFSET -0.1 -0.1 0
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t}
}
MOTION
Frames: 2
Frame Time: 0.5
0 1 0 0 0 0 0 0 0 0 0 0
0 1 0 10 0 0 0 0 0 0 0 0
"""


def edited(**lines):
    """The template with 1-based lines replaced (``l9="..."``); ``None`` deletes a line."""
    rows = TEMPLATE.splitlines()
    for key, text in sorted(lines.items(), key=lambda kv: -int(kv[0][1:])):
        k = int(key[1:]) - 1
        if text is None:
            del rows[k]
        else:
            rows[k] = text
    return "\n".join(rows) + "\n"


MALFORMED = {
    "no_hierarchy": (edited(l1="HIERARCHIE"), 1, "expected HIERARCHY"),
    "empty": ("", 1, "expected HIERARCHY"),
    "no_root": (edited(l2="JOINT Hips"), 2, "expected ROOT"),
    "no_motion": ("\n".join(TEMPLATE.splitlines()[:20]) + "\n", 20, "no MOTION"),
    "unknown_keyword": (edited(l9="\t\tCHANNEL 3 Zrotation Xrotation Yrotation"), 9, "unknown"),
    "channel_count": (edited(l9="\t\tCHANNELS 3 Zrotation Xrotation"), 9, "declares 3"),
    "channel_count_word": (edited(l9="\t\tCHANNELS three Zrotation"), 9, "channel count"),
    "unknown_channel": (edited(l9="\t\tCHANNELS 3 Zrotation Xrot Yrotation"), 9, "'Xrot'"),
    "channel_twice": (edited(l9="\t\tCHANNELS 3 Zrotation Xrotation Xrotation"), 9, "twice"),
    "offset_two_numbers": (edited(l8="\t\tOFFSET 0.1 -0.1"), 8, "3 numbers, got 2"),
    "offset_not_number": (edited(l8="\t\tOFFSET 0.1 abc 0"), 8, "OFFSET value 2"),
    "offset_nan": (edited(l8="\t\tOFFSET 0.1 nan 0"), 8, "not finite"),
    "no_offset": (edited(l8=""), 6, "no OFFSET"),
    "end_site_without_offset": (edited(l12=""), 10, "End Site has no OFFSET"),
    "end_without_site": (edited(l10="\t\tEnd"), 10, "End Site"),
    "missing_close": (edited(l14=""), 21, "opened at line 2 is not closed"),
    "missing_open": (edited(l7=""), 8, "expected '{'"),
    "extra_close": (edited(l20="}}"), 20, "closes nothing"),
    "second_root": (edited(l21="ROOT Other", l22="{", l23="}"), 21, "second ROOT"),
    "no_frames_line": (edited(l22=""), 24, "'Frames:'"),
    "bad_frames_line": (edited(l22="Frame: 2"), 22, "'Frames:'"),
    "frames_not_integer": (edited(l22="Frames: 2.5"), 22, "whole number"),
    "zero_frames": (edited(l22="Frames: 0"), 22, "no frames"),
    "no_frame_time": (edited(l23=""), 24, "'Frame Time:'"),
    "file_ends_before_frame_time": (edited(l23=None, l24=None, l25=None), 22, "missing"),
    "frame_time_zero": (edited(l23="Frame Time: 0"), 23, "positive"),
    "frame_time_negative": (edited(l23="Frame Time: -0.01"), 23, "positive"),
    "frame_time_not_number": (edited(l23="Frame Time: fast"), 23, "not a number"),
    # found probing while fuzzing: a denormal frame time gave a Motion with an infinite rate
    "frame_time_tiny": (edited(l23="Frame Time: 1e-320"), 23, "too small (infinite frame rate)"),
    "value_not_number": (edited(l25="0 1 0 10 x 0 0 0 0 0 0 0"), 25, "value 5 (Hips Xrotation)"),
    "value_nan": (edited(l24="0 1 0 0 0 0 0 0 NaN 0 0 0"), 24, "value 9 (LeftFoot Yrotation)"),
    "value_inf": (edited(l25="0 1 0 10 0 0 0 0 0 0 0 -inf"), 25, "not finite"),
    "too_few_values": (edited(l25="0 1 0 10 0 0 0 0 0 0 0"), 25, "expected 12 values"),
    "too_many_values": (edited(l24="0 1 0 0 0 0 0 0 0 0 0 0 0"), 24, "got 13"),
    "truncated": (edited(l25=None), 24, "1 frame lines found, 'Frames:' (line 22) declares 2"),
    "extra_frame": (TEMPLATE + "0 1 0 0 0 0 0 0 0 0 0 0\n", 26, "more frame lines"),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_file_names_file_and_line(tmp_path, case):
    text, line, fragment = MALFORMED[case]
    path = tmp_path / f"bad_{case}.bvh"
    path.write_text(text)
    with pytest.raises(MotionFileError) as info:
        read_bvh(path, scale=1.0)
    message = str(info.value)
    assert path.name in message
    assert re.search(rf"line {line}[:,]", message)
    assert info.value.line == line
    assert fragment in message


def test_wrong_value_count_names_the_frame(tmp_path):
    path = tmp_path / "short.bvh"
    path.write_text(edited(l25="0 1 0"))
    with pytest.raises(MotionFileError, match=r"line 25, frame 1: expected 12 values .* got 3"):
        read_bvh(path, scale=1.0)


def test_dropping_the_only_frame_is_an_error(tmp_path):
    path = tmp_path / "one.bvh"
    path.write_text(edited(l22="Frames: 1", l25=None))
    assert read_bvh(path, scale=1.0).num_frames == 1
    with pytest.raises(MotionFileError, match="no frames"):
        read_bvh(path, scale=1.0, drop_first_frame=True)


def test_duplicate_joint_names_get_a_suffix(tmp_path):
    path = tmp_path / "dup.bvh"
    path.write_text(edited(l15="\tJOINT LeftFoot"))
    with pytest.warns(UserWarning, match=r"line 15: duplicate joint name 'LeftFoot'"):
        m = read_bvh(path, scale=1.0, require_feet=False)
    assert m.skeleton.names == ("Hips", "LeftFoot", "LeftFoot_end", "LeftFoot_2")


def test_lenient_syntax_variants(tmp_path):
    text = edited(
        l5="\tCHANNELS 6 XPOSITION yposition Zposition zrotation Xrotation Yrotation",
        l10="\t\tEND SITE tip",
        l6="\tJOINT Left Foot{",
        l7="",
    )
    path = tmp_path / "lenient.bvh"
    path.write_bytes(("\ufeff" + text).replace("\n", "\r").encode())
    m = read_bvh(path, scale=1.0, end_effectors={"left_foot": "Left Foot"}, name="x")
    assert m.name == "x"
    assert m.skeleton.names == ("Hips", "Left Foot", "Left Foot_end", "RightFoot")
    assert m.skeleton.end_effector("left_foot").joint == 1


def test_feet_are_required_unless_told_otherwise(tmp_path):
    path = tmp_path / "nofeet.bvh"
    path.write_text(re.sub(r"(Left|Right)Foot", r"\1Thing", TEMPLATE))
    with pytest.raises(EndEffectorNotFoundError, match="nofeet.bvh"):
        read_bvh(path, scale=1.0)
    assert read_bvh(path, scale=1.0, require_feet=False).skeleton.end_effectors == ()
