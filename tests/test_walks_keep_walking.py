"""The negative control of the walking test (issue 11, item 4): the paper's ML fit collapses.

The positive half, on every bundled walk, is
``tests/test_compare.py::test_both_models_keep_walking_for_1000_steps_at_the_point_fit``.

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
from bayes_gpdm.experiment.fit import CompareSettings, fit_models, generate
from bayes_gpdm.experiment.predict import DIVERGED_FACTOR
from bayes_gpdm.metrics import cycle_persistence, left_training_region
from bayes_gpdm.motion.deepmimic import load_clip

pytestmark = pytest.mark.slow

STEPS = 1000


def _persistence(fm, model):
    ro = generate(fm, model, STEPS)
    training = close_cycles([fm.latents], fm.cyclic)
    left = bool(
        np.asarray(left_training_region(ro.latents[None], training, DIVERGED_FACTOR)).reshape(-1)[0]
    )
    return float(cycle_persistence(ro.latents, fm.latents)), left


def test_the_maximum_likelihood_fit_collapses_on_the_walk():
    """The negative control: the paper's ML fit, the same clip and settings otherwise."""
    motion = load_clip("walk")
    fm = fit_models(motion, label_contacts(motion), CompareSettings(point_estimate="ml"))
    assert fm.unswitched.models[0].theta["log_linear_variance"] > -5.0  # almost linear
    assert _persistence(fm, "unswitched")[0] < 0.5
