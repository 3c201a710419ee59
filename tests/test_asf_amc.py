"""Tests of the Acclaim ASF/AMC reader.

Positions are checked against an independent forward kinematics written here with explicit
cos/sin rotation matrices and the Acclaim formulas (bone end = start + W_b d_b l_b with
W_b = W_parent C_b M_b C_b^-1), not with the library's rotations or scipy.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from bayes_gpdm.errors import BayesGPDMError, EndEffectorNotFoundError, MotionFileError
from bayes_gpdm.motion.asf_amc import (
    AcclaimBone,
    AcclaimSkeleton,
    read_amc,
    read_asf,
    read_asf_amc,
    skeleton_from_asf,
)

DATA = Path(__file__).parent / "data"
WALK_ASF = DATA / "acclaim_walk.asf"
WALK_AMC = DATA / "acclaim_walk.amc"
REST_AMC = DATA / "acclaim_rest.amc"
RAD_ASF = DATA / "acclaim_rad.asf"
RAD_AMC = DATA / "acclaim_rad.amc"

CMU_SCALE = 0.0254 / 0.45  # metres per unit with `length 0.45`
INCH = 0.0254  # metres per unit with `length 1.0`
ATOL = 1e-9


# --- Independent reference ------------------------------------------------------------------------


def rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


ROT = {"x": rot_x, "y": rot_y, "z": rot_z}


def fixed_axis(angles, axes, degrees):
    """Rotations about fixed axes, the first letter applied first: R = R_n ... R_2 R_1."""
    r = np.eye(3)
    for a, ax in zip(angles, axes.lower(), strict=True):
        r = ROT[ax](math.radians(a) if degrees else a) @ r
    return r


def split(tokens, values, kind):
    """Angles and axes of the rotation channels (kind 'r'), or the translation vector ('t')."""
    pairs = zip(tokens, values, strict=True)
    picked = [(v, t[1].lower()) for t, v in pairs if t[0].lower() == kind]
    if kind == "r":
        return [v for v, _ in picked], "".join(a for _, a in picked)
    t = np.zeros(3)
    for v, a in picked:
        t["xyz".index(a)] = v
    return t


def reference(bones, root, frame, *, scale, asf_degrees, amc_degrees):
    """Start and end (metres) of every bone of one frame; bones parents first."""
    values = frame.get("root", [0.0] * len(root["order"]))
    c = fixed_axis(root["orientation"], root["axis"], asf_degrees)
    m = fixed_axis(*split(root["order"], values, "r"), amc_degrees)
    p = (np.array(root["position"], dtype=float) + split(root["order"], values, "t")) * scale
    world = {"root": c @ m @ c.T}
    start, end = {"root": p}, {"root": p}
    for name, (parent, direction, length, axis, order, dof) in bones.items():
        values = frame.get(name, [0.0] * len(dof))
        c = fixed_axis(axis, order, asf_degrees)
        m = fixed_axis(*split(dof, values, "r"), amc_degrees)
        d = np.array(direction, dtype=float)
        d /= np.linalg.norm(d)
        start[name] = end[parent] + world[parent] @ c @ split(dof, values, "t") * scale
        world[name] = world[parent] @ c @ m @ c.T
        end[name] = start[name] + world[name] @ d * length * scale
    return start, end


def leaves(bones):
    return [n for n in bones if n not in {b[0] for b in bones.values()}]


def assert_matches_reference(motion, bones, root, frames, **kw):
    wp = motion.world_positions()
    sk = motion.skeleton
    assert motion.num_frames == len(frames)
    for t, frame in enumerate(frames):
        start, end = reference(bones, root, frame, **kw)
        np.testing.assert_allclose(wp[t, 0], start["root"], atol=ATOL, rtol=0)
        for name in bones:
            np.testing.assert_allclose(wp[t, sk.index(name)], start[name], atol=ATOL, rtol=0)
        for name in leaves(bones):
            np.testing.assert_allclose(wp[t, sk.index(f"{name}_end")], end[name], atol=ATOL, rtol=0)


R3 = ("rx", "ry", "rz")
# acclaim_walk.asf typed in again: name -> (parent, direction, length, axis, axis order, dof)
WALK_BONES = {
    "lhipjoint": ("root", (0.692024, -0.648617, 0.316857), 2.40734, (0, 0, -20), "XYZ", ()),
    "lfemur": ("lhipjoint", (0.34202, -0.939693, 0), 7.20042, (0, 0, 20), "XYZ", R3),
    "ltibia": ("lfemur", (0.34202, -0.939693, 0), 7.43, (0, 0, 20), "XYZ", ("rx",)),
    "lfoot": ("ltibia", (0.0, -0.25, 0.97), 2.2, (-90, 7, 20), "ZYX", ("rx", "rz")),
    "ltoes": ("lfoot", (0.1, -0.05, 0.99), 1.1, (-90, 7, 20), "XYZ", ("rx",)),
    "rhipjoint": ("root", (-0.687, -0.654, 0.316), 2.37, (0, 0, 20), "XYZ", ()),
    "rfemur": ("rhipjoint", (-0.34202, -0.939693, 0), 7.1, (0, 0, -20), "XYZ", R3),
    "rtibia": ("rfemur", (-0.34202, -0.939693, 0), 7.5, (0, 0, -20), "XYZ", ("rz",)),
    "rfoot": ("rtibia", (0, -0.3, 0.95), 2.3, (-90, -7, -20), "XYZ", ("rx", "rz")),
    "rtoes": ("rfoot", (0, 0, 1), 1.0, (-90, -7, -20), "XYZ", ("rx",)),
    "lowerback": ("root", (0.01, 0.99, -0.02), 2.05, (0, 0, 0), "XYZ", R3),
    "lhumerus": ("lowerback", (1, 0, 0), 5.0, (10, -30, 45), "YZX", R3),
    "lradius": ("lhumerus", (1, 0, 0), 3.7, (0, 0, 90), "XYZ", ("rx",)),
    "lwrist": ("lradius", (1, 0, 0), 1.85, (0, 0, 90), "XYZ", ("ry",)),
    "lhand": ("lwrist", (1, 0, 0), 0.72, (0, 0, 90), "XYZ", ("rz", "rx")),
}
WALK_ROOT = {
    "order": ("TX", "TY", "TZ", "RX", "RY", "RZ"),
    "axis": "XYZ",
    "position": (0, 0, 0),
    "orientation": (0, 0, 0),
}
# acclaim_walk.amc typed in again
WALK_FRAMES = [
    {
        "root": (1.5, 16.2, -3.0, -4.0, 12.0, 2.5),
        "lowerback": (5.0, -3.0, 2.0),
        "lhumerus": (-20.0, 35.0, 10.0),
        "lradius": (40.0,),
        "lwrist": (15.0,),
        "lhand": (-10.0, 20.0),
        "lfemur": (-25.0, 5.0, 8.0),
        "ltibia": (30.0,),
        "lfoot": (-12.0, 6.0),
        "ltoes": (10.0,),
        "rfemur": (15.0, -4.0, -6.0),
        "rtibia": (12.0,),
        "rfoot": (5.0, -3.0),
        "rtoes": (-8.0,),
    },
    {
        "root": (1.9, 16.0, -2.1, -3.5, 14.0, 1.0),
        "lowerback": (4.0, -2.5, 2.5),
        "lhumerus": (-18.0, 30.0, 12.0),
        "lradius": (45.0,),
        "lwrist": (0.0,),
        "lhand": (-5.0, 25.0),
        "lfemur": (-20.0, 4.0, 7.0),
        "ltibia": (35.0,),
        "lfoot": (-10.0, 8.0),
        "ltoes": (12.0,),
        "rfemur": (10.0, -3.0, -5.0),
        "rtibia": (20.0,),
        "rfoot": (8.0, -1.0),
        "rtoes": (-4.0,),
    },
    {
        "root": (2.4, 15.8, -1.2, -3.0, 16.5, -0.5),
        "lowerback": (3.0, -2.0, 3.0),
        "lhumerus": (-15.0, 25.0, 15.0),
        "lradius": (50.0,),
        "lwrist": (5.0,),
        "lhand": (0.0, 30.0),
        "lfemur": (-10.0, 3.0, 6.0),
        "ltibia": (40.0,),
        "lfoot": (-5.0, 10.0),
        "ltoes": (15.0,),
        "rfemur": (5.0, -2.0, -4.0),
        "rtibia": (30.0,),
        "rfoot": (10.0, 0.0),
        "rtoes": (0.0,),
    },
]
WALK = {"scale": CMU_SCALE, "asf_degrees": True, "amc_degrees": True}

# acclaim_rad.asf / .amc typed in again (radians, inches, interleaved root order)
RAD_BONES = {
    "lfemur": ("root", (0.2, -0.97, 0.1), 16.0, (0.0, 0.0, 0.35), "XYZ", R3),
    "lfoot": ("lfemur", (0, -0.2, 0.98), 6.0, (-1.57, 0.12, 0.35), "YXZ", ("ry", "rx")),
    "rfemur": ("root", (-0.2, -0.97, 0.1), 16.0, (0.0, 0.0, -0.35), "XYZ", ("rz", "ry", "rx")),
    "rfoot": ("rfemur", (0, -0.2, 0.98), 6.0, (-1.57, -0.12, -0.35), "XYZ", ("rz",)),
    "chest": ("root", (0, 1, 0), 10.0, (0.2, 0.1, 0.0), "ZYX", ("tx", "ty", "tz", "rx")),
}
RAD_ROOT = {
    "order": ("RZ", "TX", "RY", "TY", "RX", "TZ"),
    "axis": "ZXY",
    "position": (1.0, 30.0, -2.0),
    "orientation": (0.1, -0.2, 0.3),
}
RAD_FRAMES = [
    {
        "root": (0.1, 2.0, -0.3, 35.0, 0.2, -1.5),
        "lfemur": (-0.4, 0.1, 0.2),
        "lfoot": (0.3, -0.2),
        "rfemur": (0.2, -0.1, -0.3),
        "rfoot": (0.4,),
        "chest": (0.5, -0.25, 0.75, 0.3),
    },
    {
        "root": (0.15, 2.5, -0.2, 34.5, 0.25, -1.0),
        "lfemur": (-0.3, 0.15, 0.1),
        "lfoot": (0.2, -0.1),
        "rfemur": (0.1, -0.2, -0.2),
        "rfoot": (0.6,),
        "chest": (0.4, -0.5, 1.0, -0.2),
    },
]
RAD = {"scale": INCH, "asf_degrees": False, "amc_degrees": False}


def amc_text(frames, header=(":FULLY-SPECIFIED", ":DEGREES"), first=1):
    lines = list(header)
    for t, frame in enumerate(frames):
        lines.append(str(first + t))
        lines += [f"{n} {' '.join(repr(float(v)) for v in vals)}" for n, vals in frame.items()]
    return "\n".join(lines) + "\n"


def write(path, text):
    path.write_text(text)
    return path


def scaled_angles(frames, factor, bones, root):
    """Frames with every angle (the rotation channels of root and bones) times ``factor``."""
    channels = {"root": root["order"]} | {name: bone[5] for name, bone in bones.items()}
    out = []
    for frame in frames:
        new = {}
        for name, vals in frame.items():
            pairs = zip(channels[name], vals, strict=True)
            new[name] = [v * factor if t[0].lower() == "r" else v for t, v in pairs]
        out.append(new)
    return out


# --- Parsing the ASF ------------------------------------------------------------------------------


def test_read_asf_parses_the_cmu_style_skeleton():
    asf = read_asf(WALK_ASF)
    assert isinstance(asf, AcclaimSkeleton)
    assert asf.name == "VICON"
    assert asf.path == str(WALK_ASF)
    assert (asf.units.mass, asf.units.length, asf.units.angle) == (1.0, 0.45, "deg")
    assert asf.root.order == WALK_ROOT["order"]
    assert asf.root.axis == "XYZ"
    assert asf.bone_names == tuple(WALK_BONES)  # depth first in :hierarchy order
    for name, (parent, direction, length, axis, order, dof) in WALK_BONES.items():
        b = asf.bone(name)
        assert b.parent == parent
        np.testing.assert_allclose(b.direction, np.array(direction) / np.linalg.norm(direction))
        assert b.length == length
        assert b.axis == tuple(float(a) for a in axis)
        assert (b.axis_order, b.dof) == (order, dof)
    assert asf.bone("lfemur").limits == ((-160.0, 20.0), (-70.0, 70.0), (-60.0, 70.0))
    assert asf.bone("rfemur").limits == ((-160.0, 20.0), (-70.0, 70.0), (-70.0, 60.0))
    assert asf.bone("lhipjoint").limits == ()
    assert read_asf(WALK_ASF) == asf


def test_read_asf_other_exporter_style():
    asf = read_asf(RAD_ASF)  # CRLF, lower-case tokens, commas, infinite limits
    assert asf.name == "other exporter"
    assert (asf.units.length, asf.units.angle) == (1.0, "rad")
    assert asf.root.order == RAD_ROOT["order"]
    assert asf.root.axis == "ZXY"
    assert asf.root.position == (1.0, 30.0, -2.0)
    assert asf.root.orientation == (0.1, -0.2, 0.3)
    assert asf.bone("rfemur").axis_order == "XYZ"
    np.testing.assert_allclose(
        asf.bone("rfemur").direction, np.array([-0.2, -0.97, 0.1]) / math.hypot(0.2, 0.97, 0.1)
    )
    assert asf.bone("chest").limits == ((-np.inf, np.inf),) * 3 + ((-0.5, 0.5),)


def test_skeleton_joints_kinds_axes_and_offsets():
    asf = read_asf(WALK_ASF)
    sk = skeleton_from_asf(asf)
    assert sk.names[0] == "root" and sk.kinds[0] == "free"
    ends = [n for n in sk.names if n.endswith("_end")]
    assert sorted(ends) == sorted(f"{n}_end" for n in leaves(WALK_BONES))
    for name, (parent, _, _, axis, order, dof) in WALK_BONES.items():
        j = sk.index(name)
        assert sk.names[sk.parents[j]] == parent
        if parent == "root":
            np.testing.assert_array_equal(sk.offsets[j], 0.0)
        else:
            p_dir, p_len = WALK_BONES[parent][1], WALK_BONES[parent][2]
            expected = np.array(p_dir) / np.linalg.norm(p_dir) * p_len * CMU_SCALE
            np.testing.assert_allclose(sk.offsets[j], expected, atol=ATOL, rtol=0)
        kind = {0: "fixed", 1: "revolute", 2: "spherical", 3: "spherical"}[len(dof)]
        assert sk.kinds[j] == kind, name
        if kind == "revolute":
            e = np.eye(3)["xyz".index(dof[0][1])]
            expected_axis = fixed_axis(axis, order, True) @ e
            np.testing.assert_allclose(sk.axes[j], expected_axis, atol=1e-12, rtol=0)
    for name in leaves(WALK_BONES):
        j = sk.index(f"{name}_end")
        assert sk.kinds[j] == "fixed" and sk.names[sk.parents[j]] == name
        d, length = WALK_BONES[name][1], WALK_BONES[name][2]
        expected = np.array(d) / np.linalg.norm(d) * length * CMU_SCALE
        np.testing.assert_allclose(sk.offsets[j], expected, atol=ATOL, rtol=0)


# --- Positions against the reference --------------------------------------------------------------


def test_rest_pose_is_the_cumulative_bone_vectors():
    motion = read_amc(REST_AMC, read_asf(WALK_ASF))
    np.testing.assert_allclose(np.abs(motion.rotations[..., 0]), 1.0, atol=1e-12)
    wp = motion.world_positions()[0]
    sk = motion.skeleton
    end = {"root": np.zeros(3)}
    for name, (parent, direction, length, *_) in WALK_BONES.items():
        np.testing.assert_allclose(wp[sk.index(name)], end[parent], atol=ATOL, rtol=0)
        d = np.array(direction) / np.linalg.norm(direction)
        end[name] = end[parent] + d * length * CMU_SCALE
    for name in leaves(WALK_BONES):
        np.testing.assert_allclose(wp[sk.index(f"{name}_end")], end[name], atol=ATOL, rtol=0)


def test_walk_matches_reference():
    motion = read_amc(WALK_AMC, WALK_ASF)
    assert motion.joint_translations is None
    assert_matches_reference(motion, WALK_BONES, WALK_ROOT, WALK_FRAMES, **WALK)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_frames_match_reference(tmp_path, seed):
    rng = np.random.default_rng(seed)
    frames = []
    for _ in range(4):
        frame = {"root": [*rng.uniform(-50, 50, 3), *rng.uniform(-180, 180, 3)]}
        for name, (*_, dof) in WALK_BONES.items():
            if dof:
                frame[name] = rng.uniform(-180, 180, len(dof))
        frames.append(frame)
    amc = write(tmp_path / "random.amc", amc_text(frames))
    assert_matches_reference(read_amc(amc, WALK_ASF), WALK_BONES, WALK_ROOT, frames, **WALK)


def test_radians_crlf_interleaved_root_and_translation_dofs_match_reference():
    motion = read_asf_amc(RAD_ASF, RAD_AMC, require_feet=False)
    assert_matches_reference(motion, RAD_BONES, RAD_ROOT, RAD_FRAMES, **RAD)
    sk = motion.skeleton
    chest = sk.index("chest")
    assert motion.animated_translation_joints() == [chest]
    c = fixed_axis((0.2, 0.1, 0.0), "ZYX", False)
    for t, frame in enumerate(RAD_FRAMES):
        expected = c @ np.array(frame["chest"][:3]) * INCH  # offset zero: a child of the root
        np.testing.assert_allclose(motion.joint_translations[t, chest], expected, atol=ATOL)


# --- Units ----------------------------------------------------------------------------------------


def test_length_unit_scales_every_length(tmp_path):
    text = WALK_ASF.read_text().replace("length 0.45", "length 1.0")
    inches = write(tmp_path / "inches.asf", text)
    cmu = read_amc(WALK_AMC, WALK_ASF).world_positions()
    inch = read_amc(WALK_AMC, inches).world_positions()
    np.testing.assert_allclose(inch, cmu * 0.45, atol=ATOL, rtol=0)


def test_amc_radians_header(tmp_path):
    frames = scaled_angles(WALK_FRAMES, math.pi / 180, WALK_BONES, WALK_ROOT)
    amc = write(tmp_path / "walk_rad.amc", amc_text(frames, header=(":RADIANS",)))
    radians = read_amc(amc, WALK_ASF)
    np.testing.assert_allclose(
        radians.world_positions(), read_amc(WALK_AMC, WALK_ASF).world_positions(), atol=ATOL
    )
    assert_matches_reference(
        radians, WALK_BONES, WALK_ROOT, frames, scale=CMU_SCALE, asf_degrees=True, amc_degrees=False
    )


def test_amc_degrees_header_wins_over_asf_radians(tmp_path):
    frames = scaled_angles(RAD_FRAMES, 180 / math.pi, RAD_BONES, RAD_ROOT)
    amc = write(tmp_path / "rad_deg.amc", amc_text(frames, first=0))
    degrees = read_amc(amc, RAD_ASF, require_feet=False)
    expected = read_amc(RAD_AMC, RAD_ASF, require_feet=False).world_positions()
    np.testing.assert_allclose(degrees.world_positions(), expected, atol=ATOL, rtol=0)


def test_amc_without_unit_header_uses_the_asf_angle(tmp_path):
    amc = write(tmp_path / "noheader.amc", amc_text(WALK_FRAMES, header=()))
    expected = read_amc(WALK_AMC, WALK_ASF).world_positions()
    np.testing.assert_allclose(read_amc(amc, WALK_ASF).world_positions(), expected, atol=ATOL)


# --- Motion metadata and end effectors ------------------------------------------------------------


def test_frame_rate_name_and_asf_given_as_path():
    motion = read_amc(WALK_AMC, str(WALK_ASF))
    assert motion.frame_time == pytest.approx(1 / 120)
    assert motion.name == "acclaim_walk"
    assert motion.skeleton.name == "acclaim_walk"
    other = read_asf_amc(WALK_ASF, WALK_AMC, frame_rate=60.0, name="clip")
    assert other.frame_time == pytest.approx(1 / 60) and other.name == "clip"
    np.testing.assert_array_equal(other.world_positions(), motion.world_positions())


def test_cmu_feet_toes_and_hand_are_detected():
    sk = read_amc(WALK_AMC, WALK_ASF).skeleton
    found = {e.name: sk.names[e.joint] for e in sk.end_effectors}
    assert found["left_foot"] == "lfoot" and found["right_foot"] == "rfoot"
    assert found["left_toe"] == "ltoes" and found["right_toe"] == "rtoes"
    assert found["left_hand"] in ("lwrist", "lhand")
    assert "right_hand" not in found


# The 31-bone CMU skeleton (root and 30 bones): parent -> children
CMU_HIERARCHY = {
    "root": ["lhipjoint", "rhipjoint", "lowerback"],
    "lhipjoint": ["lfemur"],
    "lfemur": ["ltibia"],
    "ltibia": ["lfoot"],
    "lfoot": ["ltoes"],
    "rhipjoint": ["rfemur"],
    "rfemur": ["rtibia"],
    "rtibia": ["rfoot"],
    "rfoot": ["rtoes"],
    "lowerback": ["upperback"],
    "upperback": ["thorax"],
    "thorax": ["lowerneck", "lclavicle", "rclavicle"],
    "lowerneck": ["upperneck"],
    "upperneck": ["head"],
    "lclavicle": ["lhumerus"],
    "lhumerus": ["lradius"],
    "lradius": ["lwrist"],
    "lwrist": ["lhand", "lthumb"],
    "lhand": ["lfingers"],
    "rclavicle": ["rhumerus"],
    "rhumerus": ["rradius"],
    "rradius": ["rwrist"],
    "rwrist": ["rhand", "rthumb"],
    "rhand": ["rfingers"],
}


@pytest.mark.filterwarnings("ignore:.*frames lack bone lines")  # root-only AMC: zero-filled
def test_full_cmu_skeleton_names(tmp_path):
    bones = [b for kids in CMU_HIERARCHY.values() for b in kids]
    blocks = "".join(
        f"  begin\n    name {b}\n    direction 0 1 0\n    length 1\n    axis 0 0 0 XYZ\n"
        "    dof rx ry rz\n  end\n"
        for b in bones
    )
    hierarchy = "".join(f"    {p} {' '.join(kids)}\n" for p, kids in CMU_HIERARCHY.items())
    asf = write(
        tmp_path / "cmu.asf",
        ":units\n  length 0.45\n:root\n  order TX TY TZ RX RY RZ\n"
        f":bonedata\n{blocks}:hierarchy\n  begin\n{hierarchy}  end\n",
    )
    amc = write(tmp_path / "root.amc", "1\nroot 0 0 0 0 0 0\n")
    sk = read_amc(amc, asf, missing_bones="zero").skeleton
    leaf_bones = [b for b in bones if b not in CMU_HIERARCHY]
    assert len(bones) == 30 and sk.num_joints == 1 + 30 + len(leaf_bones)
    found = {e.name: sk.names[e.joint] for e in sk.end_effectors}
    assert {k: found[k] for k in ("left_foot", "right_foot", "left_toe", "right_toe")} == {
        "left_foot": "lfoot",
        "right_foot": "rfoot",
        "left_toe": "ltoes",
        "right_toe": "rtoes",
    }
    assert found["left_hand"] in ("lwrist", "lhand")
    assert found["right_hand"] in ("rwrist", "rhand")


@pytest.mark.filterwarnings("ignore:.*frames lack bone lines")  # root-only AMC: zero-filled
def test_cmu_hand_without_wrist(tmp_path):
    asf = write(tmp_path / "nowrist.asf", WALK_ASF.read_text().replace("lwrist", "lcarpus"))
    amc = write(tmp_path / "root.amc", "1\nroot 0 0 0 0 0 0\n")
    sk = read_amc(amc, asf, missing_bones="zero").skeleton
    assert sk.names[sk.end_effector("left_hand").joint] == "lhand"


@pytest.mark.filterwarnings("ignore:.*frames lack bone lines")  # root-only AMC: zero-filled
def test_missing_feet(tmp_path):
    asf = write(tmp_path / "paws.asf", WALK_ASF.read_text().replace("lfoot", "lpaw"))
    amc = write(tmp_path / "root.amc", "1\nroot 0 0 0 0 0 0\n")
    with pytest.raises(EndEffectorNotFoundError, match="left_foot"):
        read_amc(amc, asf, missing_bones="zero")
    assert (
        "left_foot"
        not in read_amc(
            amc, asf, missing_bones="zero", require_feet=False
        ).skeleton.end_effector_names
    )
    sk = read_amc(amc, asf, missing_bones="zero", end_effectors={"left_foot": "lpaw"}).skeleton
    assert sk.names[sk.end_effector("left_foot").joint] == "lpaw"


def test_a_frame_without_a_bone_line_is_an_error_naming_file_and_line(tmp_path):
    text = WALK_AMC.read_text().replace("lwrist 0.0\n", "")  # frame 2 loses its lwrist line
    amc = write(tmp_path / "partial.amc", text)
    line = text.splitlines().index("2") + 1
    with pytest.raises(MotionFileError) as err:
        read_amc(amc, WALK_ASF)
    assert err.value.line == line and err.value.frame == 1
    assert f"{amc}, line {line}, frame 1: frame 2 has no line for 'lwrist'" in str(err.value)
    assert "1 of 3 frames lack bone lines" in str(err.value)


def test_missing_bone_lines_zero_filled_on_request_with_a_count(tmp_path):
    frame = "root 0 0 0 0 0 0\nlfemur 0 0 0\n"
    amc = write(tmp_path / "partial.amc", f"1\n{frame}2\n{frame}")
    with pytest.warns(UserWarning, match=r"2 of 2 frames lack bone lines .*set to zero"):
        motion = read_amc(amc, WALK_ASF, missing_bones="zero")
    np.testing.assert_allclose(np.abs(motion.rotations[..., 0]), 1.0, atol=1e-12)
    with pytest.raises(BayesGPDMError, match="missing_bones must be one of"):
        read_amc(amc, WALK_ASF, missing_bones="ignore")


def test_bone_dataclass_vector():
    b = AcclaimBone("b", "root", (0.0, 0.6, 0.8), 2.0)
    np.testing.assert_allclose(b.vector, [0.0, 1.2, 1.6])


# --- Malformed input ------------------------------------------------------------------------------

MINI_ASF = """\
:version 1.10
:units
  length 0.45
  angle deg
:root
  order TX TY TZ RX RY RZ
  axis XYZ
  position 0 0 0
  orientation 0 0 0
:bonedata
  begin
    name lfemur
    direction 0 -1 0
    length 7.0
    axis 0 0 20 XYZ
    dof rx ry rz
    limits (-160 20)
           (-70 70)
           (-60 70)
  end
  begin
    name lfoot
    direction 0 0 1
    length 2.0
    axis -90 0 0 XYZ
    dof rx rz
  end
  begin
    name rfemur
    direction 0 -1 0
    length 7.5
    axis 0 0 -20 XYZ
    dof rz
  end
  begin
    name rfoot
    direction 0 0.1 1
    length 2.5
    axis -90 0 0 ZYX
  end
:hierarchy
  begin
    root lfemur rfemur
    lfemur lfoot
    rfemur rfoot
  end
"""

MINI_AMC = """\
#!OML:ASF mini.asf
:FULLY-SPECIFIED
:DEGREES
1
root 0 17 0 0 0 0
lfemur 10 0 0
lfoot 5 5
rfemur 3
2
root 0 17 0 0 0 0
lfemur 12 0 0
lfoot 6 5
rfemur 4
"""

END = None  # expected at the last line of the file


def line_containing(text, needle):
    """Number of the first line containing ``needle``."""
    for number, line in enumerate(text.splitlines(), start=1):
        if needle in line:
            return number
    raise AssertionError(f"{needle!r} not in the text")


def nth_line(text, content, nth=1):
    """Number of the ``nth`` line that is exactly ``content``."""
    numbers = [i for i, line in enumerate(text.splitlines(), start=1) if line == content]
    return numbers[nth - 1]


def sub(old, new):
    return lambda s: s.replace(old, new, 1)


ASF_ERRORS = [
    ("no root", lambda s: re.sub(r":root\n(?:  .*\n)+", "", s), END, 0, "no :root section"),
    ("no bonedata", sub(":bonedata\n", ""), END, 0, "no :bonedata section"),
    ("no hierarchy", lambda s: s.split(":hierarchy")[0], END, 0, "no :hierarchy section"),
    ("no direction", sub("    direction 0 0 1\n", ""), "name lfoot", -1, "has no direction"),
    ("no length", sub("    length 2.0\n", ""), "name lfoot", -1, "has no length"),
    ("no name", sub("    name rfoot\n", ""), "direction 0 0.1 1", -1, "has no name"),
    ("unknown parent", sub("lfemur lfoot", "lhip lfoot"), "lhip lfoot", 0, "unknown bone 'lhip'"),
    ("unknown child", sub("lfemur lfoot", "lfemur lfooot"), "lfooot", 0, "unknown bone 'lfooot'"),
    ("root as child", sub("lfemur lfoot", "lfemur root"), "lfemur root", 0, "root cannot"),
    (
        "two parents",
        sub("    rfemur rfoot\n", "    rfemur rfoot\n    lfoot rfoot\n"),
        "lfoot rfoot",
        0,
        "already has parent 'rfemur'",
    ),
    (
        "cycle",
        lambda s: s.replace("root lfemur rfemur", "root lfemur").replace(
            "    rfemur rfoot\n", "    rfemur rfoot\n    rfoot rfemur\n"
        ),
        "rfemur rfoot",
        0,
        "cycle in :hierarchy",
    ),
    ("not in hierarchy", sub("    rfemur rfoot\n", ""), ":hierarchy", 0, "'rfoot' is not in"),
    (
        # found reading the code while fuzzing: a bone hanging from a bone that hangs from
        # nothing, defined before it in :bonedata, raised KeyError
        "parent not in hierarchy",
        lambda s: s.replace("root lfemur rfemur", "root rfemur").replace(
            "lfemur lfoot", "lfoot lfemur"
        ),
        ":hierarchy",
        0,
        "bone 'lfoot' (the parent of 'lfemur') is not in :hierarchy",
    ),
    ("length dof", sub("dof rz", "dof rz l"), "dof rz l", 0, "length dofs"),
    ("bad dof", sub("dof rz", "dof rw"), "dof rw", 0, "dof must list"),
    ("repeated dof", sub("dof rz", "dof rz rz"), "dof rz rz", 0, "dof must list"),
    ("text for number", sub("length 7.0", "length seven"), "length seven", 0, "'seven'"),
    ("nan", sub("direction 0 0 1", "direction 0 nan 1"), "0 nan 1", 0, "not a finite number"),
    ("inf", sub("length 2.0", "length inf"), "length inf", 0, "not a finite number"),
    ("negative length", sub("length 2.0", "length -2"), "length -2", 0, "negative length"),
    ("short direction", sub("direction 0 0 1", "direction 0 1"), "direction 0 1", 0, "3 numbers"),
    ("zero direction", sub("direction 0 0 1", "direction 0 0 0"), "direction 0 0 0", 0, "zero"),
    ("axis order", sub("axis -90 0 0 XYZ", "axis -90 0 0 XYW"), "XYW", 0, "rotation order"),
    ("axis no order", sub("axis -90 0 0 XYZ", "axis -90 0 0"), "axis -90 0 0", 0, "axis needs"),
    ("limit count", sub("           (-60 70)\n", ""), "limits", 0, "2 limits for 3 dofs"),
    ("odd limits", sub("(-160 20)", "(-160)"), "(-160)", 0, "pairs"),
    ("bare numbers", sub("    length 2.0\n", "    length 2.0\n    1 2\n"), "    1 2", 0, "numbers"),
    ("no end", sub("ZYX\n  end\n", "ZYX\n"), "name rfoot", -1, "has no 'end'"),
    ("nested begin", sub("    name lfoot\n", "  begin\n"), "direction 0 0 1", -1, "inside"),
    ("end twice", sub("  end\n", "  end\n  end\n"), "name lfoot", -2, "'end' without 'begin'"),
    ("outside block", sub("  begin\n", "  name x\n  begin\n"), "name x", 0, "outside"),
    ("duplicate bone", sub("name rfoot", "name lfoot"), "direction 0 0.1 1", -2, "defined twice"),
    ("bone named root", sub("name rfoot", "name root"), "direction 0 0.1 1", -2, "'root'"),
    ("no root order", sub("  order TX TY TZ RX RY RZ\n", ""), ":root", 0, "no 'order'"),
    ("root order", sub("RZ\n", "RQ\n"), "RQ", 0, "root order"),
    ("root axis", sub("  axis XYZ\n", "  axis XY\n"), "axis XY", 0, "rotation order"),
    ("angle unit", sub("angle deg", "angle grad"), "angle grad", 0, "deg or rad"),
    ("zero length unit", sub("length 0.45", "length 0"), "length 0", 0, "positive"),
    # found reading the code while fuzzing: metres per unit were inf, and the Motion's check
    # of its root translation raised without naming the file or the line
    ("tiny length unit", sub("length 0.45", "length 1e-320"), "length 1e-320", 0, "too small"),
    ("second root", lambda s: s + ":root\n  order TX\n", END, -1, "second :root"),
    ("text first", lambda s: "hello\n" + s, "hello", 0, "before the first section"),
]


@pytest.mark.parametrize(
    ("mutate", "needle", "offset", "message"),
    [case[1:] for case in ASF_ERRORS],
    ids=[case[0] for case in ASF_ERRORS],
)
def test_malformed_asf(tmp_path, mutate, needle, offset, message):
    text = mutate(MINI_ASF)
    assert text != MINI_ASF
    path = write(tmp_path / "bad.asf", text)
    line = (len(text.splitlines()) if needle is END else line_containing(text, needle)) + offset
    with pytest.raises(MotionFileError) as err:
        read_asf(path)
    assert err.value.path == str(path)
    assert err.value.line == line
    assert f"{path}, line {line}" in str(err.value)
    assert message in str(err.value)


# (id, mutation, (the line where the error is, which occurrence) or END, message)
AMC_ERRORS = [
    ("unknown bone", sub("rfemur 3", "rknee 3"), ("rknee 3", 1), "unknown bone 'rknee'"),
    ("too few values", sub("lfemur 10 0 0", "lfemur 10 0"), ("lfemur 10 0", 1), "3 dofs (rx ry"),
    ("too many values", sub("rfemur 3", "rfemur 3 4"), ("rfemur 3 4", 1), "'rfemur' has 1 dofs"),
    ("values for no dof", sub("rfemur 3\n", "rfemur 3\nrfoot 1\n"), ("rfoot 1", 1), "0 dofs"),
    ("root values", sub("root 0 17 0 0 0 0", "root 0 17 0"), ("root 0 17 0", 1), "but 3 values"),
    ("text", sub("lfoot 5 5", "lfoot 5 five"), ("lfoot 5 five", 1), "'five' is not a number"),
    ("nan", sub("lfoot 5 5", "lfoot 5 nan"), ("lfoot 5 nan", 1), "not a finite number"),
    ("inf", sub("rfemur 3", "rfemur -inf"), ("rfemur -inf", 1), "not a finite number"),
    ("frame skipped", sub("\n2\n", "\n3\n"), ("3", 1), "frame number 3 out of sequence"),
    ("frame repeated", sub("\n2\n", "\n1\n"), ("1", 2), "(expected 2)"),
    ("truncated", lambda s: s.split("lfoot 6 5")[0], END, "truncated"),
    ("no frames", lambda s: s.split("1\n")[0], END, "no frames"),
    ("values first", sub("\n1\n", "\n"), ("root 0 17 0 0 0 0", 1), "before the first frame"),
    ("bone twice", sub("lfoot 5 5\n", "lfoot 5 5\nlfoot 1 1\n"), ("lfoot 1 1", 1), "twice"),
    ("header late", lambda s: s + ":RADIANS\n", (":RADIANS", 1), "after frame data"),
]


@pytest.mark.parametrize(
    ("mutate", "where", "message"),
    [case[1:] for case in AMC_ERRORS],
    ids=[case[0] for case in AMC_ERRORS],
)
def test_malformed_amc(tmp_path, mutate, where, message):
    asf = read_asf(write(tmp_path / "mini.asf", MINI_ASF))
    text = mutate(MINI_AMC)
    assert text != MINI_AMC
    path = write(tmp_path / "bad.amc", text)
    line = len(text.splitlines()) if where is END else nth_line(text, *where)
    with pytest.raises(MotionFileError) as err:
        read_amc(path, asf)
    assert err.value.path == str(path)
    assert err.value.line == line
    assert f"{path}, line {line}" in str(err.value)
    assert message in str(err.value)


def test_mini_files_are_valid(tmp_path):
    asf = read_asf(write(tmp_path / "mini.asf", MINI_ASF))
    motion = read_amc(write(tmp_path / "mini.amc", MINI_AMC), asf)
    assert motion.num_frames == 2
    assert motion.skeleton.kinds[motion.skeleton.index("rfoot")] == "fixed"


def test_bad_frame_rate():
    with pytest.raises(BayesGPDMError, match="frame_rate"):
        read_amc(WALK_AMC, WALK_ASF, frame_rate=0.0)


def test_defaults_without_units_and_axis(tmp_path):
    text = re.sub(r":units\n(?:  .*\n)+", "", MINI_ASF).replace("    axis 0 0 -20 XYZ\n", "")
    asf = read_asf(write(tmp_path / "plain.asf", text))
    assert (asf.units.length, asf.units.angle) == (1.0, "deg")
    assert asf.name == "plain"
    rfemur = asf.bone("rfemur")
    assert (rfemur.axis, rfemur.axis_order) == ((0.0, 0.0, 0.0), "XYZ")
    sk = skeleton_from_asf(asf)
    np.testing.assert_allclose(sk.offsets[sk.index("rfoot")], [0.0, -7.5 * INCH, 0.0])
    np.testing.assert_allclose(sk.axes[sk.index("rfemur")], [0.0, 0.0, 1.0])


def test_bone_name_clashing_with_an_end_joint(tmp_path):
    asf = read_asf(write(tmp_path / "clash.asf", MINI_ASF.replace("rfoot", "lfoot_end")))
    with pytest.raises(MotionFileError, match="clash"):
        skeleton_from_asf(asf)


def test_unknown_bone_lookup():
    with pytest.raises(KeyError, match="nose"):
        read_asf(WALK_ASF).bone("nose")


def test_a_huge_direction_is_normalised_not_zeroed(tmp_path):
    # found by fuzzing: |d|^2 overflowed past ~1e154 and the bone got direction (0, 0, 0)
    text = MINI_ASF.replace("direction 0 0 1", "direction 0 3e200 4e200", 1)
    asf = read_asf(write(tmp_path / "huge.asf", text))
    np.testing.assert_allclose(asf.bone("lfoot").direction, [0.0, 0.6, 0.8])
