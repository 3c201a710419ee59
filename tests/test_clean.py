"""The despike of the rate columns (bayes_gpdm.features.clean)."""

from dataclasses import replace

import numpy as np
import pytest

from bayes_gpdm.features import RATE_COLUMNS, despike, encode, hampel_outliers
from bayes_gpdm.latent import fit_pca, project
from bayes_gpdm.motion import rotations as rot
from bayes_gpdm.motion.deepmimic import list_clips, load_clip
from bayes_gpdm.motion.resample import resample

WALKS = ["walk"] + [c for c in list_clips() if c.startswith("walker/")]


def test_synthetic_spikes_are_found_and_replaced():
    """Known spikes on a smooth signal with noise: exactly those frames, back near the truth."""
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 4.0 * np.pi, 200)
    truth = np.sin(t) + 0.3 * np.cos(3.0 * t)
    x = truth + 0.01 * rng.normal(size=t.size)
    spikes = {20: 2.0, 91: -1.5, 150: 3.0}
    x[list(spikes)] += list(spikes.values())
    x[120] += 1.0  # a one-frame jitter of an integrated quantity: a +/- pair of its rate
    x[121] -= 1.0
    bad, m, _ = hampel_outliers(x)
    assert np.flatnonzero(bad).tolist() == [20, 91, 120, 121, 150]
    # a 5-frame median is off a smooth signal by at most about two frames' change (0.13 here)
    np.testing.assert_allclose(m[bad], truth[bad], atol=0.2)


def test_a_long_excursion_is_motion_not_a_glitch():
    x = np.zeros(60)
    x[30:34] = 5.0  # four frames: longer than max_run
    bad, _, _ = hampel_outliers(x)
    assert not bad.any()


def test_constant_signal_is_untouched():
    bad, _, _ = hampel_outliers(np.full(20, 0.7))
    assert not bad.any()


@pytest.mark.parametrize("name", [w for w in WALKS if w != "walk"])
def test_clean_clips_are_bit_identical(name):
    f = encode(load_clip(name))
    g, report = despike(f)
    assert report.num_replaced == 0
    assert g is f
    assert max(report.max_ratio.values()) < 6.0  # margin to the threshold 8


def test_clean_clip_at_120_hz_is_bit_identical():
    f = encode(resample(load_clip("walker/0walk_forward"), 120.0))
    g, report = despike(f)
    assert report.num_replaced == 0 and np.array_equal(g.values, f.values)


def _steps(values):
    lmap = fit_pca(values, 3)
    return np.linalg.norm(np.diff(np.asarray(project(lmap, values)), axis=0), axis=1)


def test_walk_frame_19_spike_no_longer_makes_a_latent_jump():
    f = encode(load_clip("walk"))
    hr = f.layout.column("heading_rate")
    assert f.values[19, hr] > 3.0  # the seam of the mirrored halves
    before = _steps(f.values)
    assert before[18:20].min() > 10 * np.median(before)  # the spike is a component
    g, report = despike(f)
    assert report.replaced["heading_rate"] == (19,)
    assert abs(g.values[19, hr]) < 0.6
    after = _steps(g.values)
    assert after[18:20].max() < 3 * np.median(after)
    # only the rate columns change
    others = [c for c in range(f.layout.pose_dim) if f.layout.columns[c] not in RATE_COLUMNS]
    assert np.array_equal(g.values[:, others], f.values[:, others])


def test_one_frame_yaw_jitter_at_120_hz_is_removed():
    """A 2 degree yaw error on one frame of a 120 Hz walk: a +/- 4 rad/s pair, removed."""
    clean = resample(load_clip("walker/0walk_forward"), 120.0)
    t = 60
    q = clean.rotations.copy()
    q[t, 0] = rot.multiply(rot.from_axis_angle(np.array([0.0, 1.0, 0.0]), np.deg2rad(2.0)), q[t, 0])
    jittered = replace(clean, rotations=q)
    f0, f = encode(clean), encode(jittered)
    hr = f.layout.column("heading_rate")
    assert abs(f.values[t, hr] - f0.values[t, hr]) > 3.5
    g, report = despike(f)
    assert report.replaced["heading_rate"] == (t, t + 1)
    err = np.abs(g.values[:, hr] - f0.values[:, hr])
    assert err.max() < 0.1  # the jitter was ~4.2 rad/s
    # and the first principal component is the gait again, not the jitter
    steps = _steps(g.values)
    assert steps[t - 2 : t + 2].max() < 3 * np.median(steps)
