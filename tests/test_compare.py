import json

import numpy as np
import pytest

from bayes_gpdm.cli import main
from bayes_gpdm.contacts import (
    ContactThresholds,
    contact_effectors,
    contact_signals,
    label_contacts,
)
from bayes_gpdm.errors import BayesGPDMError
from bayes_gpdm.experiment.fit import (
    AUTO_MAX_LATENT_DIM,
    AUTO_SKATING_TOLERANCE,
    CompareSettings,
    choose_latent_dim,
    compare,
    fit_models,
    generate,
    model_features,
    rollout_metrics,
)
from bayes_gpdm.latent import column_scales
from bayes_gpdm.motion.deepmimic import WALK_CLIPS, list_clips, load_clip

WALKS = ["walk"] + [c for c in list_clips() if c.startswith("walker/")]

METRICS = (
    "foot_skating_ratio",
    "mean_contact_speed_m_s",
    "contact_durations_s",
    "contact_state_fraction",
    "cycle_persistence",
    "distance_to_training_curve",
)


@pytest.fixture(scope="module")
def walk_models(walk):
    return fit_models(walk, label_contacts(walk), CompareSettings(method="lbfgs"))


def test_training_clip_is_its_own_reference(walk_models):
    """Metrics of the clip itself: persistence 1, distance 0, states as labelled."""
    fm = walk_models
    from bayes_gpdm.experiment.fit import Rollout
    from bayes_gpdm.features import feature_kinematics

    pos = np.asarray(feature_kinematics(fm.features.layout)(fm.features.values, fm.features.origin))
    r = rollout_metrics(fm, Rollout(fm.latents, None, fm.features, pos))
    assert r["cycle_persistence"] == pytest.approx(1.0)
    assert r["distance_to_training_curve"]["max"] == pytest.approx(0.0, abs=1e-12)
    frac = r["contact_state_fraction"]
    assert frac["none"] == 0.0 and 0.1 < frac["both"] < 0.35


@pytest.mark.parametrize("model", ["unswitched", "switched"])
def test_rollouts_decode_to_finite_walking(walk_models, model):
    ro = generate(walk_models, model, 1000)
    assert ro.latents.shape == (1000, walk_models.latent_map.latent_dim)
    assert np.all(np.isfinite(ro.positions))
    # the root advances: rollouts integrate a world path
    root = ro.positions[:, 0]
    assert np.linalg.norm(root[-1, [0, 2]] - root[0, [0, 2]]) > 10.0
    if model == "switched":
        assert ro.states.shape == (1000,)


def test_compare_json_has_both_models_and_every_metric(walk, capsys):
    r = compare(
        walk, label_contacts(walk), CompareSettings(num_steps=300, method="lbfgs"), heldout=None
    )
    for model in ("unswitched", "switched"):
        for k in METRICS:
            assert k in r[model], (model, k)
    json.dumps(r)  # JSON-ready
    # the default latent dimension: the decoder skates like the clip (within the tolerance)
    assert r["latent"]["auto"]["met"]
    d = r["latent"]["latent_dim"]
    assert r["latent"]["auto"]["tried"][-1]["latent_dim"] == d == r["settings"]["latent_dim"]
    rec, clip = r["reconstruction"]["foot_skating_ratio"], r["training"]["foot_skating_ratio"]
    assert rec <= clip + AUTO_SKATING_TOLERANCE
    assert rec == pytest.approx(r["latent"]["auto"]["tried"][-1]["reconstruction_skating"])
    assert r["despiked"] == {"heading_rate": [19]}


@pytest.mark.parametrize("name", WALKS)
def test_default_latent_dim_reconstruction_skates_like_the_clip(name):
    """On every bundled walk, the default (auto, feet-scaled) decoder meets the skating rule."""
    m = load_clip(name)
    s = CompareSettings()
    f, _ = model_features(m, s)
    eff = contact_effectors(m)
    y, _ = contact_signals(m, eff)
    rest = np.percentile(y, ContactThresholds().rest_percentile, axis=0)
    d, info = choose_latent_dim(
        f, column_scales(f, s.feature_scaling, eff), eff, rest, s.thresholds
    )
    assert info["met"] and d <= AUTO_MAX_LATENT_DIM
    last = info["tried"][-1]
    assert last["reconstruction_skating"] <= info["clip_skating"] + AUTO_SKATING_TOLERANCE
    # the paper's d = 3 does not: the reason for the rule
    assert info["tried"][2]["reconstruction_skating"] > info["clip_skating"] + 0.2


def test_explicit_and_bad_latent_dim(walk):
    fm = fit_models(walk, label_contacts(walk), CompareSettings(latent_dim=3, method="lbfgs"))
    assert fm.latent_map.latent_dim == 3 and fm.latent_choice is None
    with pytest.raises(BayesGPDMError, match="latent_dim"):
        fit_models(walk, label_contacts(walk), CompareSettings(latent_dim="three"))


def test_cli_compare(capsys):
    assert main(["compare", "walk", "--steps", "250", "--method", "lbfgs", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert set(r) >= {"unswitched", "switched", "training", "reconstruction"}
    h = r["unswitched"]["heldout"]
    assert h["clip"] == "walker/0walk_forward" and np.isfinite(h["one_step_log_density_total"])
    assert 0.0 <= r["switched"]["classifier_heldout_accuracy"] <= 1.0
    assert r["switched"]["classifier_train_accuracy"] >= 0.95


def test_too_short_clip(walk):
    short = walk.slice(0, 5)
    with pytest.raises(BayesGPDMError, match="too short"):
        fit_models(short, label_contacts(short), CompareSettings())


def test_a_diverged_draw_counts_only_as_diverged(walk_models):
    """A trajectory that leaves the data (x20 the training curve) or overflows is excluded from
    every metric and counted in ``diverged``; the summary says how many were excluded."""
    from bayes_gpdm.experiment.predict import diverged_draws, metrics_over_draws
    from bayes_gpdm.experiment.summary import metric_summaries
    from bayes_gpdm.predictive.feet import decode_latents

    fm = walk_models
    Z = np.asarray(fm.latents)
    lat = np.stack([Z, 20.0 * Z, np.where(np.arange(len(Z))[:, None] > 30, np.nan, Z)])
    pos = decode_latents(fm.latent_map, fm.features.layout, fm.features.origin, lat)
    div = diverged_draws(fm, lat)
    assert div.tolist() == [False, True, True]
    m = metrics_over_draws(fm, lat, np.zeros(lat.shape[:2], int), pos, False, div)
    assert m["diverged"].tolist() == [0.0, 1.0, 1.0]
    for name, v in m.items():
        if name != "diverged":
            assert np.isnan(v[1:]).all(), name
    assert np.isfinite(m["foot_skating_ratio"][0]) and np.isfinite(m["cycle_persistence"][0])
    s = metric_summaries(m, div)
    assert s["foot_skating_ratio"]["num_diverged"] == 2
    assert s["foot_skating_ratio"]["num_missing"] == 2
    assert s["diverged"]["mean"] == 2 / 3 and "num_diverged" not in s["diverged"]


@pytest.mark.slow
@pytest.mark.parametrize("clip", WALK_CLIPS)
def test_both_models_keep_walking_for_1000_steps_at_the_point_fit(clip):
    """The paper's Fig. 2: at the default point fit (the posterior mode under the samplers'
    priors) both models' mean rollouts keep cycling with the training amplitude (persistence
    >= 0.9) for 1,000 steps inside the training region, and the switched one visits every state
    it was trained on (before the frame-19 glitch was treated it fell to a fixed point:
    persistence 2e-15; before the linear variance's prior the unswitched one collapsed). The
    paper's ML fit is the negative control, in tests/test_walks_keep_walking.py."""
    from bayes_gpdm.dynamics.model import close_cycles
    from bayes_gpdm.experiment.predict import DIVERGED_FACTOR
    from bayes_gpdm.metrics import left_training_region
    from bayes_gpdm.motion.deepmimic import load_clip

    motion = load_clip(clip)
    fm = fit_models(motion, label_contacts(motion), CompareSettings())
    training = close_cycles([fm.latents], fm.cyclic)
    for model in ("unswitched", "switched"):
        ro = generate(fm, model, 1000)
        r = rollout_metrics(fm, ro)
        assert r["cycle_persistence"] >= 0.9, (clip, model, r["cycle_persistence"])
        assert not np.any(left_training_region(ro.latents[None], training, DIVERGED_FACTOR))
    for state, frac in r["model_state_fraction"].items():
        assert frac > 0.05, (clip, state, r["model_state_fraction"])
