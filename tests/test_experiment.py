"""The experiment's stages end to end with one θ per state (a tiny preset on the walk).

The default (shared θ) run is covered by the report tests; this one follows the per-state θ
convention (``(num_states,)`` leaves) through every stage: one emcee run with a state axis, the
predictive, LOO and held-out scores, the summary and the InferenceData, and the figures.
"""

import numpy as np
import pytest

import bayes_gpdm  # noqa: F401
from bayes_gpdm.contacts import label_contacts
from bayes_gpdm.experiment import MODELS
from bayes_gpdm.experiment.fit import CompareSettings
from bayes_gpdm.experiment.run import posterior_compare
from bayes_gpdm.experiment.sample import PosteriorSettings
from bayes_gpdm.motion.deepmimic import load_clip
from bayes_gpdm.report import figures

pytestmark = pytest.mark.slow

PER_STATE = PosteriorSettings(
    fit=CompareSettings(num_steps=30, share_hyperparameters=False),
    num_draws=6,
    num_steps=30,
    num_ensembles=2,
    max_steps=200,
    check_every=100,
    sample_classifier=False,
)


@pytest.fixture(scope="module")
def pc():
    walk = load_clip("walk")
    labels = label_contacts(walk)
    heldout = load_clip("walker/0walk_forward")
    return posterior_compare(walk.with_contacts(labels), labels, PER_STATE, seed=2, heldout=heldout)


def test_per_state_theta_has_a_state_axis_in_every_stage(pc):
    sw = pc.fitted.switched
    S, M = sw.num_states, PER_STATE.num_draws
    mp = pc.models["switched"]
    assert all(np.shape(v) == (M, S) for v in mp.theta_draws.values())
    assert all(np.shape(v) == (S,) for v in mp.draws.median_theta.values())
    # one run: chains, draws and diagnostics shared by the states
    post = mp.idata.posterior
    assert post["log_lengthscale"].dims == ("chain", "draw", "state")
    assert list(post["state"].values) == list(sw.alphabet)
    assert "sample_stats" in mp.idata.groups()
    # the states' posteriors are their own
    ls = post["log_lengthscale"].values.reshape(-1, S)
    assert np.ptp(np.median(ls, axis=0)) > 0
    # LOO at every draw, one value per training transition; held out at the predictive draws
    n = sum(len(X) for X, _ in sw.transitions)
    assert mp.loo_pointwise.shape == (post.sizes["chain"], post.sizes["draw"], n)
    assert mp.heldout_pointwise.shape[0] == M and np.isfinite(mp.heldout_pointwise).all()
    # the summary: one entry per state
    theta = pc.summary["switched"]["theta_posterior"]["log_lengthscale"]
    assert isinstance(theta, list) and len(theta) == S
    assert pc.summary["schema_version"] >= 1
    for m in MODELS:
        assert pc.models[m].sim_latents.shape == (M, PER_STATE.num_steps, 3)


def test_per_state_figures_show_one_group_per_state(pc):
    groups = figures.theta_groups(pc)
    labels = [label for model, label, _, _ in groups if model == "switched"]
    assert labels == [f"switched: {s}" for s in pc.fitted.switched.alphabet]
    tr = figures.traces(pc, "switched")
    assert len([a for a in tr.axes if a.get_visible()]) == 4 * pc.fitted.switched.num_states
