"""Metrics on hand-built trajectories with known answers (closed forms, scipy, brute force)."""

import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats
from hypothesis import given
from hypothesis import strategies as st

from bayes_gpdm.contacts import state_summary
from bayes_gpdm.errors import BayesGPDMError
from bayes_gpdm.metrics import (
    cycle_persistence,
    distance_to_training_curve,
    duration_summary,
    foot_contact_mask,
    foot_skating,
    gaussian_log_density,
    latent_amplitude,
    left_training_region,
    longest_run,
    mixture_log_density,
    one_step_log_density,
    side_any,
    side_skating_ratio,
    state_durations,
    state_runs,
)
from bayes_gpdm.motion.motion import ContactLabels

DT = 1.0 / 30.0
REST = 0.035  # resting height of a planted foot centre, m


def _track(velocities, heights, dt=DT, start=(0.0, 0.0)):
    """Positions ``(T, 3)`` of a point with horizontal velocity ``(T-1, 2)`` (vx, vz), m/s,
    and height above rest ``(T,)``, m."""
    v = np.asarray(velocities, dtype=float).reshape(-1, 2)
    xz = np.concatenate([[start], np.asarray(start) + np.cumsum(v * dt, axis=0)])
    y = REST + np.asarray(heights, dtype=float)
    return np.stack([xz[:, 0], y, xz[:, 1]], axis=-1)


def _slide(speed, height, num_frames=31):
    """One effector sliding along x at ``speed`` m/s, ``height`` m above rest: ``(T, 1, 3)``."""
    v = np.tile([speed, 0.0], (num_frames - 1, 1))
    return _track(v, np.full(num_frames, height))[:, None, :]


def _skate(positions, **kw):
    rest = np.full(positions.shape[-2], REST)
    return foot_skating(positions, DT, rest_heights=rest, **kw)


# --- foot contact and skating -------------------------------------------------------------------


def test_contact_mask_is_height_above_rest_below_threshold():
    heights = np.array([[0.0, 0.10], [0.049, 0.149], [0.051, 0.151], [-0.02, 0.08]])
    rest = np.array([0.0, 0.10])
    mask = foot_contact_mask(heights, rest_heights=rest)
    np.testing.assert_array_equal(mask, [[1, 1], [1, 1], [0, 0], [1, 1]])
    batch = foot_contact_mask(np.stack([heights, heights + 1.0]), rest_heights=rest)
    np.testing.assert_array_equal(batch[0], mask)
    assert not batch[1].any()


def test_sliding_at_one_metre_per_second_on_the_floor_skates_every_transition():
    r = _skate(_slide(1.0, 0.0))
    assert r["num_transitions"] == 30
    np.testing.assert_array_equal(r["skating_ratio"], [1.0])
    assert r["any_skating_ratio"] == 1.0
    np.testing.assert_allclose(r["mean_contact_speed"], [1.0], rtol=1e-12)
    np.testing.assert_array_equal(r["contact_transitions"], [30])
    assert r["pooled_mean_contact_speed"] == pytest.approx(1.0, rel=1e-12)
    assert r["pooled_contact_transitions"] == 30


def test_sliding_slowly_does_not_skate():
    r = _skate(_slide(0.3, 0.0))
    np.testing.assert_array_equal(r["skating_ratio"], [0.0])
    assert r["any_skating_ratio"] == 0.0
    np.testing.assert_allclose(r["mean_contact_speed"], [0.3], rtol=1e-12)
    np.testing.assert_array_equal(r["contact_transitions"], [30])


def test_lifted_foot_moving_fast_is_not_in_contact_and_does_not_skate():
    r = _skate(_slide(2.0, 0.20))
    assert not r["in_contact"].any()
    np.testing.assert_array_equal(r["skating_ratio"], [0.0])
    np.testing.assert_array_equal(r["contact_transitions"], [0])
    np.testing.assert_array_equal(r["mean_contact_speed"], [0.0])  # no contact: 0, not NaN
    assert r["pooled_mean_contact_speed"] == 0.0
    assert r["pooled_contact_transitions"] == 0


def test_foot_standing_then_lifted():
    # frames 0..14 planted and still; frame 15 on: 20 cm up and moving at 2 m/s (the lift
    # transition 14 -> 15 jumps horizontally too, but frame 15 is out of contact)
    T = 30
    heights = np.r_[np.zeros(15), np.full(15, 0.20)]
    v = np.r_[np.zeros((14, 2)), np.tile([2.0, 0.0], (15, 1))]
    r = _skate(_track(v, heights)[:, None, :])
    np.testing.assert_array_equal(r["in_contact"][:, 0], np.arange(T) < 15)
    np.testing.assert_array_equal(r["contact_transitions"], [14])
    np.testing.assert_array_equal(r["skating_ratio"], [0.0])
    np.testing.assert_array_equal(r["mean_contact_speed"], [0.0])


def test_horizontal_speed_combines_x_and_z_and_ignores_height():
    # 0.36 m/s in x and 0.48 m/s in z: 0.6 m/s horizontally, above the 0.5 m/s threshold
    diag = _track(np.tile([0.36, 0.48], (20, 1)), np.zeros(21))
    # no horizontal motion, bobbing by 4 cm each frame (1.2 m/s vertically) inside the band
    bob = _track(np.zeros((20, 2)), 0.04 * (np.arange(21) % 2))
    r = _skate(np.stack([diag, bob], axis=1))
    np.testing.assert_allclose(r["skating_ratio"], [1.0, 0.0])
    np.testing.assert_allclose(r["mean_contact_speed"], [0.6, 0.0], atol=1e-12)
    np.testing.assert_array_equal(r["contact_transitions"], [20, 20])


def test_thresholds_are_respected():
    pos = _slide(1.0, 0.08)
    assert not _skate(pos)["in_contact"].any()
    r = _skate(pos, height_threshold=0.10, speed_threshold=1.5)
    assert r["in_contact"].all()
    np.testing.assert_array_equal(r["skating_ratio"], [0.0])


def _mixed():
    """Three effectors on the floor over 20 transitions, moving at 1 m/s only on some of them."""
    names = ("left_toe", "left_heel", "right_toe")
    moving = [range(0, 5), range(3, 8), range(10, 12)]
    T = 21
    tracks = []
    for k, frames in enumerate(moving):
        v = np.zeros((T - 1, 2))
        v[list(frames), 0] = 1.0
        tracks.append(_track(v, np.zeros(T), start=(k, 0.0)))
    return np.stack(tracks, axis=1), names


def test_mixed_effectors_any_effector_and_sides():
    pos, names = _mixed()
    r = _skate(pos)
    np.testing.assert_allclose(r["skating_ratio"], [5 / 20, 5 / 20, 2 / 20])
    assert r["any_skating_ratio"] == pytest.approx(10 / 20)  # transitions 0..7 and 10..11
    np.testing.assert_allclose(r["mean_contact_speed"], [5 / 20, 5 / 20, 2 / 20], rtol=1e-12)
    assert r["pooled_mean_contact_speed"] == pytest.approx(12 / 60, rel=1e-12)
    sides = side_skating_ratio(r["skating"], names)
    assert sides == {"left": pytest.approx(8 / 20), "right": pytest.approx(2 / 20)}
    contact = side_any(r["in_contact"], names)
    assert contact["left"].all() and contact["right"].all()


def test_foot_skating_is_batched_over_draws():
    pos, names = _mixed()
    draws = np.stack(
        [pos, _slide(1.0, 0.0, 21).repeat(3, axis=1), _slide(2.0, 0.2, 21).repeat(3, 1)]
    )
    r = _skate(draws)
    assert r["skating"].shape == (3, 20, 3)
    np.testing.assert_allclose(r["any_skating_ratio"], [0.5, 1.0, 0.0])
    np.testing.assert_array_equal(r["pooled_contact_transitions"], [60, 60, 0])
    for i in range(3):
        single = _skate(draws[i])
        for key in ("skating_ratio", "mean_contact_speed", "contact_transitions", "skating"):
            np.testing.assert_array_equal(r[key][i], single[key])
    sides = side_skating_ratio(r["skating"], names)
    np.testing.assert_allclose(sides["left"], [0.4, 1.0, 0.0])
    np.testing.assert_allclose(sides["right"], [0.1, 1.0, 0.0])


def test_foot_metric_input_errors():
    with pytest.raises(BayesGPDMError):
        _skate(_slide(1.0, 0.0, num_frames=1))
    with pytest.raises(BayesGPDMError):
        foot_skating(_slide(1.0, 0.0), DT, rest_heights=np.zeros(2))
    with pytest.raises(BayesGPDMError):
        foot_skating(_slide(1.0, 0.0), 0.0, rest_heights=np.zeros(1))
    with pytest.raises(BayesGPDMError):
        side_any(np.zeros((3, 2), bool), ["left_toe"])
    with pytest.raises(BayesGPDMError):
        side_any(np.zeros((3, 1), bool), ["toe"])


# --- state durations ----------------------------------------------------------------------------

PUSH, PAUSE, PULL, UNUSED = 0, 1, 2, 3


def _push_pause_pull(repeats=4):
    return np.tile(np.r_[[PUSH] * 10, [PAUSE] * 7, [PULL] * 12], repeats)


def test_pause_durations_are_known():
    d = state_durations(_push_pause_pull(), DT, 4)
    assert set(d) == {0, 1, 2, 3}
    np.testing.assert_allclose(d[PAUSE], np.full(4, 7 / 30))
    np.testing.assert_allclose(d[PUSH], np.full(4, 10 / 30))
    np.testing.assert_allclose(d[PULL], np.full(4, 12 / 30))
    assert d[UNUSED].shape == (0,)
    s = duration_summary(d[PAUSE])
    assert s["count"] == 4
    for key in ("mean", "median", "p05", "p95", "max"):
        assert s[key] == pytest.approx(7 / 30)
    assert s["std"] == pytest.approx(0.0, abs=1e-15)
    assert longest_run(_push_pause_pull(), PAUSE, DT) == pytest.approx(7 / 30)


def test_cyclic_runs_merge_across_the_end():
    states = np.roll(_push_pause_pull(), -3)  # starts 3 frames into a push, ends with 3 of it
    open_ = state_durations(states, DT, 4)
    np.testing.assert_allclose(open_[PUSH] * 30, [7, 10, 10, 10, 3])
    loop = state_durations(states, DT, 4, cyclic=True)
    np.testing.assert_allclose(loop[PUSH] * 30, [10, 10, 10, 10])
    np.testing.assert_allclose(loop[PAUSE] * 30, [7, 7, 7, 7])
    split_pause = np.r_[[PAUSE] * 4, [PUSH] * 10, [PAUSE] * 3]
    assert longest_run(split_pause, PAUSE, DT) == pytest.approx(4 / 30)
    assert longest_run(split_pause, PAUSE, DT, cyclic=True) == pytest.approx(7 / 30)
    # a single state filling the loop is one run either way
    values, lengths = state_runs(np.full(9, PULL), cyclic=True)
    np.testing.assert_array_equal(values, [PULL])
    np.testing.assert_array_equal(lengths, [9])


def test_empty_states_and_absent_state():
    d = state_durations(np.zeros(0, dtype=int), DT, 3)
    assert all(v.shape == (0,) for v in d.values()) and set(d) == {0, 1, 2}
    s = duration_summary(d[0])
    zeros = dict.fromkeys(("mean", "std", "median", "p05", "p95", "max"), 0.0)
    assert s == {"count": 0, **zeros}
    assert longest_run(np.zeros(0, dtype=int), 0, DT) == 0.0
    assert longest_run(_push_pause_pull(), UNUSED, DT) == 0.0


def test_duration_summary_closed_form():
    s = duration_summary([4.0, 1.0, 3.0, 2.0])
    assert s["count"] == 4
    assert s["mean"] == pytest.approx(2.5)
    assert s["std"] == pytest.approx(np.sqrt(1.25))  # population standard deviation
    assert s["median"] == pytest.approx(2.5)
    assert s["p05"] == pytest.approx(1.0 + 0.05 * 3)  # linear interpolation between order stats
    assert s["p95"] == pytest.approx(1.0 + 0.95 * 3)
    assert s["max"] == 4.0


def test_state_errors():
    with pytest.raises(BayesGPDMError):
        state_durations(np.array([0, 1, 3]), DT, 3)
    with pytest.raises(BayesGPDMError):
        state_durations(np.zeros((2, 2), dtype=int), DT, 3)
    with pytest.raises(BayesGPDMError):
        state_durations(np.array([0, 1]), -DT, 3)


@given(
    st.lists(st.integers(0, 2), min_size=0, max_size=40),
    st.booleans(),
)
def test_durations_agree_with_the_labeller_summary(states, cyclic):
    states = np.array(states, dtype=np.int64)
    d = state_durations(states, DT, 3, cyclic=cyclic)
    labels = ContactLabels((), np.zeros((states.size, 0), bool), states, ("a", "b", "c"))
    summary = state_summary(labels, DT, cyclic=cyclic)
    for k, name in enumerate(("a", "b", "c")):
        assert d[k].size == summary[name]["runs"]
        assert d[k].sum() == pytest.approx(summary[name]["frames"] * DT)
        assert duration_summary(d[k])["mean"] == pytest.approx(summary[name]["mean_duration_s"])


# --- latent metrics -----------------------------------------------------------------------------


def _circle(radius=2.0, n=40, centre=(1.0, -3.0)):
    a = 2 * np.pi * np.arange(n) / n
    return np.asarray(centre) + radius * np.stack([np.cos(a), np.sin(a)], axis=-1)


def test_latent_amplitude_is_rms_distance_to_mean():
    assert latent_amplitude(_circle(radius=2.0)) == pytest.approx(2.0)
    square = np.array([[1.0, 1.0], [1.0, -1.0], [-1.0, 1.0], [-1.0, -1.0]]) + 5.0
    assert latent_amplitude(square) == pytest.approx(np.sqrt(2.0))


def test_cycle_persistence_known_answers():
    train = _circle()
    repeated = np.tile(train, (10, 1))  # 400 steps; the last 200 are 5 whole cycles
    assert cycle_persistence(repeated, train, window=200) == pytest.approx(1.0, abs=1e-2)
    t = np.arange(400)[:, None]
    decaying = np.array([1.0, -3.0]) + np.exp(-t / 30.0) * (repeated - [1.0, -3.0])
    assert cycle_persistence(decaying, train) < 0.05
    assert cycle_persistence(np.tile([1.0, -3.0], (400, 1)), train) == 0.0
    half = np.tile(_circle(radius=1.0, centre=(7.0, 2.0)), (10, 1))  # half radius, elsewhere
    assert cycle_persistence(half, train) == pytest.approx(0.5, abs=1e-12)
    # shorter than the window: the whole rollout (2 cycles) is judged
    assert cycle_persistence(repeated[:80], train, window=200) == pytest.approx(1.0, abs=1e-12)
    batch = cycle_persistence(np.stack([repeated, decaying, half]), [train[:20], train[20:]])
    assert batch.shape == (3,)
    np.testing.assert_allclose(batch[[0, 2]], [1.0, 0.5], atol=1e-12)
    assert batch[1] < 0.05


def test_cycle_persistence_errors():
    with pytest.raises(BayesGPDMError):
        cycle_persistence(np.zeros((10, 3)), _circle())
    with pytest.raises(BayesGPDMError):
        cycle_persistence(_circle(), np.zeros((10, 2)))
    with pytest.raises(BayesGPDMError):
        cycle_persistence(_circle(), _circle(), window=1)


SQUARE = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.0, 0.0]])


def test_distance_to_square_polyline_closed_form():
    points = np.array(
        [
            [0.5, -0.3],  # below the bottom edge: 0.3 (the nearest vertex is sqrt(0.34) away)
            [0.5, 0.5],  # centre: 0.5
            [1.2, 1.4],  # outside the corner (1, 1): sqrt(0.2)
            [0.3, 0.1],  # inside near the bottom edge: 0.1
            [0.25, 0.0],  # on the curve: 0
            [-0.4, 0.7],  # left of the left edge: 0.4
        ]
    )
    want = [0.3, 0.5, np.sqrt(0.2), 0.1, 0.0, 0.4]
    r = distance_to_training_curve(points, [SQUARE])
    np.testing.assert_allclose(r["per_point"], want, atol=1e-14)
    assert r["mean"] == pytest.approx(np.mean(want))
    assert r["max"] == pytest.approx(0.5)
    assert r["median"] == pytest.approx(np.median(want))


def test_no_segment_joins_two_clips():
    clip_a = np.array([[0.0, 0.0], [1.0, 0.0]])
    clip_b = np.array([[3.0, 0.0], [4.0, 0.0]])
    r = distance_to_training_curve(np.array([[2.0, 0.0], [2.0, 0.5]]), [clip_a, clip_b])
    np.testing.assert_allclose(r["per_point"], [1.0, np.sqrt(1.25)])
    # joined into one clip, the midpoint is on the curve: the clip boundary is what matters
    joined = distance_to_training_curve(np.array([[2.0, 0.0]]), np.r_[clip_a, clip_b])
    assert joined["max"] == pytest.approx(0.0)
    # a one-frame clip is a point
    point = distance_to_training_curve(np.array([[3.0, 4.0]]), [np.zeros((1, 2))])
    assert point["mean"] == pytest.approx(5.0)


def test_distance_matches_brute_force_in_3d():
    rng = np.random.default_rng(7)
    clips = [rng.normal(size=(6, 3)), rng.normal(size=(4, 3))]
    rollout = rng.normal(size=(2, 25, 3)) * 1.5
    r = distance_to_training_curve(rollout, clips)
    s = np.linspace(0.0, 1.0, 4001)[:, None]  # spacing <= |b - a| / 4000 along each segment
    dense = np.concatenate(
        [a + s * (b - a) for c in clips for a, b in zip(c[:-1], c[1:], strict=True)]
    )
    brute = np.min(np.linalg.norm(rollout[..., None, :] - dense, axis=-1), axis=-1)
    assert np.all(r["per_point"] <= brute + 1e-12)  # exact distance is a lower bound of samples
    np.testing.assert_allclose(r["per_point"], brute, atol=1e-3)
    assert r["mean"].shape == (2,)
    np.testing.assert_allclose(r["max"], brute.max(axis=-1), atol=1e-3)


def test_distance_over_many_blocks_and_points_that_are_not_numbers():
    """Points split into many compiled blocks (the last one padded) give numpy's closest-point
    projection; an infinite coordinate is infinitely far, a NaN one is NaN."""
    from bayes_gpdm.metrics.latent import point_to_segments_distance

    rng = np.random.default_rng(11)
    curve = np.cumsum(rng.normal(size=(3001, 3)) * 0.05, axis=0)  # 3,000 segments: blocks of 128
    a, b = curve[:-1], curve[1:]
    points = rng.normal(size=(1001, 3))
    points[7], points[8] = [np.inf, 0.0, 0.0], [0.0, np.nan, 1.0]
    d = point_to_segments_distance(points, a, b)
    finite = np.isfinite(points).all(axis=1)
    p = points[finite][:, None, :]
    u = b - a
    s = np.clip(np.sum((p - a) * u, axis=-1) / np.sum(u * u, axis=-1), 0.0, 1.0)
    want = np.sqrt(np.min(np.sum((p - a - s[..., None] * u) ** 2, axis=-1), axis=-1))
    np.testing.assert_allclose(d[finite], want, rtol=1e-12)
    assert d[7] == np.inf and np.isnan(d[8])


# --- predictive metrics -------------------------------------------------------------------------


def test_gaussian_log_density_matches_scipy():
    rng = np.random.default_rng(3)
    n, d = 6, 3
    y, mean = rng.normal(size=(n, d)), rng.normal(size=(n, d))
    var = rng.uniform(0.1, 2.0, size=n)
    got = gaussian_log_density(y, mean, var)
    want = scipy.stats.norm.logpdf(y, mean, np.sqrt(var)[:, None]).sum(axis=1)
    np.testing.assert_allclose(got, want, rtol=1e-12)
    cov = [np.diag(np.full(d, v)) for v in var]
    mvn = [
        scipy.stats.multivariate_normal(m, c).logpdf(x)
        for x, m, c in zip(y, mean, cov, strict=True)
    ]
    np.testing.assert_allclose(got, mvn, rtol=1e-12)
    var_nd = rng.uniform(0.1, 2.0, size=(n, d))
    np.testing.assert_allclose(
        gaussian_log_density(y, mean, var_nd),
        scipy.stats.norm.logpdf(y, mean, np.sqrt(var_nd)).sum(axis=1),
        rtol=1e-12,
    )


@pytest.mark.parametrize(
    "y, mean, var",
    [
        (np.zeros((3, 2)), np.zeros((3, 2)), np.array([1.0, 0.0, 1.0])),
        (np.zeros((3, 2)), np.zeros((3, 2)), np.array([1.0, np.nan, 1.0])),
        (np.zeros((3, 2)), np.zeros((3, 2)), -np.ones((3, 2))),
        (np.zeros((3, 2)), np.zeros((2, 2)), np.ones(3)),
        (np.zeros((3, 2)), np.zeros((3, 2)), np.ones(2)),
        (np.zeros(3), np.zeros(3), np.ones(3)),
    ],
)
def test_gaussian_log_density_validates(y, mean, var):
    with pytest.raises(BayesGPDMError):
        gaussian_log_density(y, mean, var)


def _linear_segments(A, lengths, rng):
    segs = []
    for n in lengths:
        z = [rng.normal(size=A.shape[0])]
        for _ in range(n - 1):
            z.append(A @ z[-1])
        segs.append(np.array(z))
    return segs


def test_one_step_log_density_of_a_perfect_linear_predictor():
    rng = np.random.default_rng(11)
    th = 0.3
    A = 0.98 * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    segs = _linear_segments(A, [20, 15, 1], rng)  # the one-frame segment has no transition
    var = 1e-4
    calls = []

    def predict_fn(X):
        calls.append(X.shape)
        return X @ A.T, np.full(len(X), var)

    r = one_step_log_density(predict_fn, segs)
    n, d = 19 + 14, 2
    assert calls == [(n, d)]  # one call; no transition joins two segments
    assert r["num_transitions"] == n
    assert r["total"] == pytest.approx(-n * d / 2 * np.log(2 * np.pi * var), rel=1e-10)
    assert r["mean_per_transition"] == pytest.approx(-d / 2 * np.log(2 * np.pi * var), rel=1e-10)
    assert r["per_transition"].shape == (n,)


def test_one_step_log_density_with_jax_predictor_and_per_dim_variance():
    rng = np.random.default_rng(5)
    A = np.array([[0.9, 0.1], [-0.2, 0.95]])
    segs = _linear_segments(A, [8, 5], rng)
    B = np.array([[1.0, 0.0], [0.0, 0.8]])  # a wrong model: errors are nonzero

    def predict_fn(X):
        return jnp.asarray(X) @ B.T, jnp.tile(jnp.array([0.5, 2.0]), (X.shape[0], 1))

    r = one_step_log_density(predict_fn, segs)
    X = np.r_[segs[0][:-1], segs[1][:-1]]
    Y = np.r_[segs[0][1:], segs[1][1:]]
    want = scipy.stats.norm.logpdf(Y, X @ B.T, np.sqrt([0.5, 2.0])).sum(axis=1)
    np.testing.assert_allclose(r["per_transition"], want, rtol=1e-12)
    assert r["total"] == pytest.approx(want.sum())


def test_one_step_log_density_of_a_mixture_predictor():
    """Two components weighed per point (a switched model's states by its classifier): the
    density of the scipy mixture; a component of zero weight may have NaN moments."""
    rng = np.random.default_rng(6)
    A = np.array([[0.9, 0.1], [-0.2, 0.95]])
    segs = _linear_segments(A, [9], rng)
    X, Y = segs[0][:-1], segs[0][1:]
    w = rng.dirichlet([1.0, 1.0], size=len(X))
    w[0] = [1.0, 0.0]
    means = np.stack([X @ A.T, 0.5 * X], axis=1)  # (n, 2, d)
    var = np.stack([np.full(len(X), 0.3), np.full(len(X), 1.7)], axis=1)
    want = np.log(
        sum(
            w[:, s] * scipy.stats.norm.pdf(Y, means[:, s], np.sqrt(var[:, s, None])).prod(1)
            for s in (0, 1)
        )
    )
    means[0, 1], var[0, 1] = np.nan, np.nan
    r = one_step_log_density(lambda _: (means, var, w), segs)
    np.testing.assert_allclose(r["per_transition"], want, rtol=1e-12)
    np.testing.assert_allclose(mixture_log_density(Y, w, means, var), want, rtol=1e-12)
    with pytest.raises(BayesGPDMError, match="sum to one"):
        mixture_log_density(Y, 2 * w, means, var)
    with pytest.raises(BayesGPDMError, match="finite and > 0"):
        mixture_log_density(Y, w[::-1], means, var)  # the NaN component now weighed


def test_one_step_log_density_needs_a_transition():
    with pytest.raises(BayesGPDMError):
        one_step_log_density(lambda X: (X, np.ones(len(X))), [np.zeros((1, 2))])


def test_a_diverged_point_is_infinitely_far_without_a_warning():
    """A trajectory that overflowed float64 is at distance inf; numpy's overflow is the answer."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        d = distance_to_training_curve(
            np.array([[1e200, 1e200], [0.5, 0.1]]), [np.array([[0.0, 0.0], [1.0, 0.0]])]
        )
    assert d["per_point"][0] == np.inf and d["per_point"][1] == pytest.approx(0.1)


def test_quantile_bands_equal_numpys_nanpercentile_with_missing_draws():
    """The fast path (whole draws missing) and the general one (scattered non-finite values)
    give numpy's nanpercentile numbers exactly; a draw left in would change them."""
    from bayes_gpdm.predictive.feet import BAND_QUANTILES, quantile_bands

    rng = np.random.default_rng(3)
    x = rng.normal(size=(60, 40, 2))
    x[[4, 17]] = np.nan  # diverged draws, as the report masks them
    ref = np.nanpercentile(x, list(BAND_QUANTILES), axis=0)
    np.testing.assert_array_equal(quantile_bands(x), ref)
    assert not np.array_equal(np.percentile(np.nan_to_num(x), list(BAND_QUANTILES), axis=0), ref)
    x[9, 5, 1] = np.inf  # one overflowed value: left out at that time only
    ref = np.nanpercentile(np.where(np.isfinite(x), x, np.nan), list(BAND_QUANTILES), axis=0)
    np.testing.assert_array_equal(quantile_bands(x), ref)


def _brute_force_far(rollouts, clips, factor):
    """Whether each rollout has a point farther than ``factor`` amplitudes from the clips'
    polylines: every point against every piece, in plain numpy."""
    frames = np.concatenate(clips)
    limit = factor * np.sqrt(np.mean(np.sum((frames - frames.mean(0)) ** 2, axis=1)))
    a = np.concatenate([c[:-1] if len(c) > 1 else c for c in clips])
    b = np.concatenate([c[1:] if len(c) > 1 else c for c in clips])
    p = rollouts.reshape(-1, 1, rollouts.shape[-1])
    u = b - a
    uu = np.sum(u * u, axis=1)
    s = np.clip(np.sum((p - a) * u, axis=-1) / np.where(uu > 0, uu, 1.0), 0.0, 1.0)
    d = np.sqrt(np.min(np.sum((p - a - s[..., None] * u) ** 2, axis=-1), axis=1))
    return (d.reshape(rollouts.shape[:-1]) > limit).any(axis=-1)


@pytest.mark.parametrize("dim", [2, 5])
def test_left_training_region_equals_every_point_against_every_piece(dim):
    """The bounds that decide most points leave the answer of the exact distances unchanged:
    rollouts inside, far outside, and wandering about the limit (some of them past it),
    against three clips, one of a single frame."""
    rng = np.random.default_rng(dim)
    clips = [np.cumsum(3 * rng.normal(size=(n, dim)), axis=0) for n in (14, 9, 1)]
    frames = np.concatenate(clips)
    amp = np.sqrt(np.mean(np.sum((frames - frames.mean(0)) ** 2, axis=1)))
    factor = 1.0
    near = frames[rng.integers(len(frames), size=(40, 80))]  # rollouts through the frames
    wander = near + rng.normal(size=near.shape) * rng.uniform(0.0, 0.6, (40, 1, 1)) * amp
    out = frames.mean(0) + rng.normal(size=(8, 80, dim)) * 20 * amp
    rollouts = np.concatenate([near, wander, out])
    want = _brute_force_far(rollouts, clips, factor)
    assert 0 < want.sum() < len(want)  # some of each
    assert want[40:80].sum() >= 4 and not want[40:80].all()  # the wandering ones split
    np.testing.assert_array_equal(left_training_region(rollouts, clips, factor), want)


def test_left_training_region_measures_to_the_pieces_not_the_frames():
    """A point beside the middle of a long piece: 15 from it, 18.0 from its nearest frame, with
    the limit (one amplitude) at 16.3: inside, where the frames alone would call it far; at 17
    from the piece it is outside."""
    clips = [np.array([[-10.0, 0.0], [10.0, 0.0]]), np.array([[0.0, 30.0]])]
    assert latent_amplitude(np.concatenate(clips)) == pytest.approx(np.sqrt(800 / 3))
    rollouts = np.array([[[0.0, -15.0], [0.0, 0.0]], [[0.0, -17.0], [0.0, 0.0]]])
    np.testing.assert_array_equal(left_training_region(rollouts, clips, 1.0), [False, True])
    import warnings

    with warnings.catch_warnings():  # a point past float64's squares: far, without a warning
        warnings.simplefilter("error")
        assert left_training_region(np.array([[0.0, 0.0], [1e200, -1e200]]), clips, 1.0)
