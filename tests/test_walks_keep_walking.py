"""The negative control of the walking test (issue 11, item 4): the paper's ML fit collapses.

The positive half, on every bundled walk, is
``tests/test_compare.py::test_both_models_keep_walking_for_1000_steps_at_the_point_fit``.

On the walk the maximum-likelihood fit is almost linear and its mean rollout falls to a fixed
point (cycle persistence, :func:`~bayes_gpdm.metrics.cycle_persistence`, an amplitude ratio, near
0), while the default point fit keeps cycling, so the positive test can tell the two apart.
"""

import pytest

import bayes_gpdm  # noqa: F401
from bayes_gpdm.contacts import label_contacts
from bayes_gpdm.experiment.fit import CompareSettings, fit_models, generate
from bayes_gpdm.metrics import cycle_persistence
from bayes_gpdm.motion.deepmimic import load_clip

pytestmark = pytest.mark.slow

STEPS = 1000


def test_the_maximum_likelihood_fit_collapses_on_the_walk():
    """The negative control: the paper's ML fit, the same clip and settings otherwise."""
    motion = load_clip("walk")
    fm = fit_models(motion, label_contacts(motion), CompareSettings(point_estimate="ml"))
    assert fm.unswitched.models[0].theta["log_linear_variance"] > -5.0  # almost linear
    ro = generate(fm, "unswitched", STEPS)
    assert cycle_persistence(ro.latents, fm.latents) < 0.5
