import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation, Slerp

from bayes_gpdm.kinematics import rotations_jax as rj
from bayes_gpdm.motion import rotations as rot

finite = st.floats(-1.0, 1.0, allow_nan=False)
quats = arrays(np.float64, (4,), elements=finite).filter(lambda q: np.linalg.norm(q) > 0.1)
vecs = arrays(np.float64, (3,), elements=st.floats(-3.0, 3.0, allow_nan=False))


def _scipy(q):
    return Rotation.from_quat(q, scalar_first=True)


@given(quats)
def test_to_matrix_matches_scipy(q):
    np.testing.assert_allclose(rot.to_matrix(q), _scipy(q).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(np.asarray(rj.quat_to_matrix(q)), _scipy(q).as_matrix(), atol=1e-12)


@given(quats, quats)
def test_multiply_is_matrix_product(a, b):
    m = rot.to_matrix(rot.multiply(a, b))
    np.testing.assert_allclose(m, rot.to_matrix(a) @ rot.to_matrix(b), atol=1e-12)
    np.testing.assert_allclose(np.asarray(rj.quat_multiply(a, b)), rot.multiply(a, b), atol=1e-12)


@given(vecs)
def test_exp_map_matches_scipy_rotvec(r):
    np.testing.assert_allclose(
        rot.to_matrix(rot.exp_map(r)), Rotation.from_rotvec(r).as_matrix(), atol=1e-12
    )
    np.testing.assert_allclose(np.asarray(rj.exp_map(r)), rot.exp_map(r), atol=1e-12)


@given(quats)
def test_log_exp_round_trip(q):
    r = rot.log_map(q)
    assert np.linalg.norm(r) <= np.pi + 1e-12
    q2 = rot.exp_map(r)
    qn = q / np.linalg.norm(q)
    assert min(np.abs(q2 - qn).max(), np.abs(q2 + qn).max()) < 1e-10
    np.testing.assert_allclose(
        np.abs(np.dot(r, Rotation.from_quat(qn, scalar_first=True).as_rotvec())),
        np.linalg.norm(r) ** 2,
        atol=1e-8,
    )


def test_exp_map_gradient_finite_at_identity():
    import jax
    import jax.numpy as jnp

    g = jax.jacobian(rj.exp_map)(jnp.zeros(3))
    assert np.all(np.isfinite(np.asarray(g)))
    np.testing.assert_allclose(np.asarray(g)[1:], 0.5 * np.eye(3), atol=1e-12)


@settings(max_examples=30)
@given(vecs, st.floats(0.05, 0.3))
def test_continuous_log_map_has_no_jumps_through_half_turn(axis_raw, step):
    axis = axis_raw / max(np.linalg.norm(axis_raw), 1e-3)
    if np.linalg.norm(axis_raw) < 1e-3:
        axis = np.array([0.0, 0.0, 1.0])
    angles = np.arange(0, 3 * np.pi, step)  # passes pi and 2 pi
    q = rot.from_axis_angle(axis, angles)
    q[1::2] *= -1  # random-looking sign flips, as in real files
    r = rot.continuous_log_map(rot.make_continuous(q))
    jumps = np.linalg.norm(np.diff(r, axis=0), axis=1)
    assert jumps.max() < step + 1e-9
    np.testing.assert_allclose(rot.to_matrix(rot.exp_map(r)), rot.to_matrix(q), atol=1e-10)


@given(st.floats(-np.pi + 1e-6, np.pi), vecs)
def test_twist_about_y_recovers_heading(h, tilt_raw):
    tilt = np.array([tilt_raw[0], 0.0, tilt_raw[2]]) * 0.5  # swing about a horizontal axis
    q = rot.multiply(rot.from_axis_angle(np.array([0.0, 1.0, 0.0]), h), rot.exp_map(tilt))
    assert abs(rot.wrap_angle(rot.twist_about(q, np.array([0.0, 1.0, 0.0])) - h)) < 1e-9


def _hand_matrix(axis, a):
    c, s = np.cos(a), np.sin(a)
    return {
        "X": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
        "Y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
        "Z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]),
    }[axis]


@given(
    st.sampled_from(["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"]),
    arrays(np.float64, (3,), elements=st.floats(-180, 180)),
)
def test_euler_conventions_against_hand_built_matrices(order, deg):
    a = np.radians(deg)
    m = [_hand_matrix(ax, v) for ax, v in zip(order, a, strict=True)]
    intrinsic = m[0] @ m[1] @ m[2]  # BVH: channels applied left to right
    fixed = m[2] @ m[1] @ m[0]  # Acclaim: first letter applied first about fixed axes
    np.testing.assert_allclose(rot.to_matrix(rot.from_euler(deg, order)), intrinsic, atol=1e-12)
    np.testing.assert_allclose(
        rot.to_matrix(rot.from_euler(deg, order, intrinsic=False)), fixed, atol=1e-12
    )
    back = rot.to_euler(rot.from_euler(deg, order), order)
    np.testing.assert_allclose(rot.to_matrix(rot.from_euler(back, order)), intrinsic, atol=1e-10)


@given(quats, quats, st.floats(0.0, 1.0))
def test_slerp_matches_scipy(a, b, u):
    key = Rotation.from_quat(np.stack([a, b]), scalar_first=True)
    ref = Slerp([0.0, 1.0], key)([u]).as_matrix()[0]
    np.testing.assert_allclose(rot.to_matrix(rot.slerp(a, b, u)), ref, atol=1e-9)
