"""Both models' mean rollouts keep cycling on the bundled walks (issue 11, item 4).

At the point fit of the default settings (the posterior mode under the samplers' priors), the
mean rollout ``z_t = μ(z_{t-1})`` of each model stays on a cycle of the training amplitude for
1,000 steps (cycle persistence ≥ 0.9, :func:`~bayes_gpdm.metrics.cycle_persistence`, an
amplitude ratio, so a fixed point scores ≈ 0) without leaving the training region. The
maximum-likelihood fit of the paper is the negative control: on the walk it is almost linear
and both of its mean rollouts collapse, so the test can tell the two apart.
"""

import numpy as np
import pytest

import bayes_gpdm  # noqa: F401
from bayes_gpdm.contacts import label_contacts
from bayes_gpdm.dynamics.model import close_cycles
from bayes_gpdm.experiment import MODELS
from bayes_gpdm.experiment.fit import CompareSettings, fit_models, generate
from bayes_gpdm.experiment.predict import DIVERGED_FACTOR
from bayes_gpdm.metrics import cycle_persistence, left_training_region
from bayes_gpdm.motion.deepmimic import load_clip

pytestmark = pytest.mark.slow

WALKS = ("walk", "walker/turn_left1")  # the five walker/ clips are one subject, alike
STEPS = 1000


def _persistence(fm, model):
    ro = generate(fm, model, STEPS)
    training = close_cycles([fm.latents], fm.cyclic)
    left = bool(
        np.asarray(left_training_region(ro.latents[None], training, DIVERGED_FACTOR)).reshape(-1)[0]
    )
    return float(cycle_persistence(ro.latents, fm.latents)), left


@pytest.mark.parametrize("clip", WALKS)
def test_mean_rollouts_of_the_point_fit_keep_walking(clip):
    motion = load_clip(clip)
    fm = fit_models(motion, label_contacts(motion), CompareSettings())
    for model in MODELS:
        p, left = _persistence(fm, model)
        assert p >= 0.9 and not left, (clip, model, p, left)


def test_the_maximum_likelihood_fit_collapses_on_the_walk():
    """The negative control: the paper's ML fit, the same clip and settings otherwise."""
    motion = load_clip("walk")
    fm = fit_models(motion, label_contacts(motion), CompareSettings(point_estimate="ml"))
    assert fm.unswitched.models[0].theta["log_linear_variance"] > -5.0  # almost linear
    assert _persistence(fm, "unswitched")[0] < 0.5
