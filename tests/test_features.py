import subprocess
import sys

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from bayes_gpdm.features import decode, encode, feature_kinematics
from bayes_gpdm.features.pose import ROOT_COLUMNS, PoseFeatures
from bayes_gpdm.kinematics import motion_positions
from bayes_gpdm.motion import rotations as rot
from bayes_gpdm.motion.deepmimic import list_clips


@pytest.mark.parametrize("name", list_clips())
def test_motion_features_motion_reproduces_world_positions(name, all_clips):
    m = all_clips[name]
    m2 = decode(encode(m))
    assert np.abs(motion_positions(m2) - motion_positions(m)).max() < 1e-6


@pytest.mark.parametrize("name", list_clips())
def test_features_motion_features_is_identity(name, all_clips):
    f = encode(all_clips[name])
    f2 = encode(decode(f), origin=f.origin)
    assert np.abs(f2.values - f.values).max() < 1e-9


@settings(max_examples=15)
@given(st.integers(0, 2**31 - 1))
@example(1868)
def test_random_features_round_trip(walk, seed):
    """Smooth random feature trajectories (not from any clip) survive decode -> encode."""
    layout = encode(walk).layout
    rng = np.random.default_rng(seed)
    n = 30
    t = np.linspace(0, 1, n)[:, None]
    coef = rng.normal(size=(3, layout.pose_dim))
    values = coef[0] + np.sin(2 * np.pi * t * (1 + rng.integers(0, 3))) * coef[1] + t * coef[2]
    values[:, 3] *= 0.5  # heading rate up to a few rad/s at 30 Hz: |step| < pi
    origin = rng.normal(size=3)
    f = PoseFeatures(values, origin, layout)
    # rotation columns on the principal branch at the first frame, as encode produces: every
    # joint's rotation vector and the root's tilt (columns root_tilt_x, root_tilt_z; hypothesis
    # found seed 1868, a first tilt of norm 3.15 that encode writes as its antipode)
    tilt = layout.columns.index("root_tilt_x")
    assert layout.columns[tilt + 1] == "root_tilt_z"
    blocks = [(c, c + 3) for _, c in layout.spherical] + [(tilt, tilt + 2)]
    for a, b in blocks:
        r = values[0, a:b]
        if np.linalg.norm(r) > np.pi:
            values[:, a:b] *= 0.9 * np.pi / np.linalg.norm(r)
    f2 = encode(decode(f), origin=origin)
    np.testing.assert_allclose(f2.values, values, atol=1e-9)


def test_layout_columns(walk):
    f = encode(walk)
    cols = f.layout.columns
    assert cols[:6] == ROOT_COLUMNS
    assert f.values.shape == (walk.num_frames, len(cols))
    sk = walk.skeleton
    n_sph = sum(k == "spherical" for k in sk.kinds)
    n_rev = sum(k == "revolute" for k in sk.kinds)
    assert len(cols) == 6 + 3 * n_sph + n_rev
    assert "left_knee_angle" in cols and "left_hip_rx" in cols and "left_wrist_rx" not in cols
    # columns mean what the layout says
    np.testing.assert_allclose(f.values[:, 0], walk.root_translation[:, 1])
    j = sk.index("left_knee")
    knee = 2 * np.arctan2(walk.rotations[:, j, 3], walk.rotations[:, j, 0])
    np.testing.assert_allclose(f.values[:, f.layout.column("left_knee_angle")], knee, atol=1e-12)


def test_velocity_columns_are_heading_frame_velocities(walk):
    """Walking forward: the forward velocity is the planar root speed, and it is positive."""
    f = encode(walk)
    p = walk.root_translation[:, [0, 2]]
    speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / walk.frame_time
    planar = np.linalg.norm(f.values[1:, 4:6], axis=1)
    np.testing.assert_allclose(planar, speed, atol=1e-12)
    assert abs(f.values[:, 4].mean()) > 0.8  # about 1.2 m/s along the facing axis


def test_exp_maps_are_continuous_over_time(all_clips):
    for m in all_clips.values():
        f = encode(m)
        for _, c in f.layout.spherical:
            step = np.linalg.norm(np.diff(f.values[:, c : c + 3], axis=0), axis=1)
            # a branch jump would show as a step near 2*pi; real motion moves less per frame
            assert step.max() < np.pi, (m.name, f.layout.columns[c])


def test_feature_kinematics_matches_decoded_motion_and_batches(walk):
    f = encode(walk)
    pos = feature_kinematics(f.layout)
    ref = motion_positions(decode(f))
    np.testing.assert_allclose(
        np.asarray(pos(jnp.asarray(f.values), jnp.asarray(f.origin))), ref, atol=1e-12
    )
    batch = jnp.stack([f.values, f.values + 0.01])
    origins = jnp.stack([f.origin, f.origin])
    out = pos(batch, origins)
    assert out.shape == (2, walk.num_frames, ref.shape[1], 3)
    np.testing.assert_allclose(out[0], ref, atol=1e-12)


def test_clips_of_one_skeleton_and_rate_share_one_compiled_decoder():
    """Two takes of one skeleton at one frame rate have equal layouts, so a training set's clips
    share one compiled kinematics function (a layout keyed by identity compiled it per clip);
    another frame rate is another layout."""
    from bayes_gpdm.features.pose import decoder
    from bayes_gpdm.motion.deepmimic import load_clip

    clips = ("walker/turn_left0", "walker/turn_right0", "walk")
    a, b, other = (encode(load_clip(c)) for c in clips)
    assert a.layout is not b.layout and a.layout == b.layout and hash(a.layout) == hash(b.layout)
    assert feature_kinematics(a.layout) is feature_kinematics(b.layout)
    assert decoder(a.layout) is decoder(b.layout)
    assert a.layout.frame_time != other.layout.frame_time and a.layout != other.layout
    assert feature_kinematics(a.layout) is not feature_kinematics(other.layout)


def test_tilt_has_no_heading_component(walk):
    f = encode(walk)
    q = walk.rotations[:, 0]
    h = np.cumsum(f.values[:, 3]) * walk.frame_time + f.origin[2]
    tilt = np.stack([f.values[:, 1], np.zeros(len(h)), f.values[:, 2]], axis=1)
    rebuilt = rot.multiply(rot.from_axis_angle(np.array([0, 1.0, 0]), h), rot.exp_map(tilt))
    np.testing.assert_allclose(rot.to_matrix(rebuilt), rot.to_matrix(q), atol=1e-10)


def test_float64_is_checked():
    code = (
        "import bayes_gpdm, jax\n"
        "jax.config.update('jax_enable_x64', False)\n"
        "from bayes_gpdm.features import encode, feature_kinematics\n"
        "from bayes_gpdm.motion.deepmimic import load_clip\n"
        "from bayes_gpdm.errors import Float64Required\n"
        "try:\n"
        "    feature_kinematics(encode(load_clip('walk')).layout)\n"
        "except Float64Required as e:\n"
        "    print('raised', e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "raised" in out.stdout and "float64" in out.stdout
