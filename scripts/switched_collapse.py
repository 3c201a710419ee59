"""Why the switched model's posterior mean rollouts stop cycling (issue 11 item 4): a probe.

Usage: ``python scripts/switched_collapse.py [CLIP] [SEED]`` (default ``walker/0walk_forward``, 0).

Samples both posteriors on the clip with the quick preset, then rolls out the switched model's
mean dynamics for every θ draw twice: with that draw's classifier draw (as the report's θ
level does) and with the point-fitted classifier. Prints the fraction of rollouts that stop
cycling in each case and, for the draws that stop, which training frames their classifier puts
in another state than the contact labels (the boundary frames: a state's GP has a near fixed
point just past the end of its own transitions, so a boundary frame kept in the old state holds
the rollout there). Minutes on 2 cores.
"""

from __future__ import annotations

import sys

import jax
import numpy as np

from bayes_gpdm.contacts import label_contacts
from bayes_gpdm.experiment.fit import fit_models
from bayes_gpdm.experiment.sample import QUICK, sample
from bayes_gpdm.motion.deepmimic import load_clip
from bayes_gpdm.predictive import rollouts_over_draws, transition_set
from bayes_gpdm.switching.classifier import state_logits_mean

#: A rollout stops cycling when its last 100 steps move less than this share of the clip.
STOPPED = 0.5


def motion_share(latents: np.ndarray, Z: np.ndarray) -> np.ndarray:
    """Per rollout: the summed sd of its last 100 points over the training latents' summed sd."""
    return np.array([z[-100:].std(0).sum() for z in latents]) / Z.std(0).sum()


def main(clip: str = "walker/0walk_forward", seed: int = 0) -> None:
    motion = load_clip(clip)
    labels = label_contacts(motion)
    fm = fit_models(motion.with_contacts(labels), labels, QUICK.fit)
    draws = sample(fm, QUICK, seed=seed).models["switched"]
    spec = draws.spec
    common = dict(
        theta_draws=draws.theta_draws,
        data=transition_set(spec.per_state),
        z0=fm.latents[0],
        num_steps=300,
        kind="mean",
        classify=state_logits_mean,
        difference=fm.settings.difference,
    )
    own = rollouts_over_draws(
        **common,
        classifier_params=draws.classifier_params,
        batched_classifier=draws.batched_classifier,
    )
    point = rollouts_over_draws(**common, classifier_params=spec.classifier.params)
    Z = np.asarray(fm.latents)
    stopped_own = motion_share(own.latents, Z) < STOPPED
    stopped_point = motion_share(point.latents, Z) < STOPPED
    print(f"{clip}: {len(stopped_own)} switched θ draws, 300-step mean rollouts")
    print(f"  stop cycling with their own classifier draw: {stopped_own.mean():.0%}")
    print(f"  stop cycling with the point-fitted classifier: {stopped_point.mean():.0%}")
    if draws.batched_classifier:
        logits = jax.vmap(jax.vmap(state_logits_mean, in_axes=(None, 0)), in_axes=(0, None))(
            draws.classifier_params, Z
        )
        truth = np.asarray(fm.switched.frame_states[0])[: Z.shape[0]]
        wrong = np.asarray(logits).argmax(-1) != truth[None]
        for name, mask in (("stopped", stopped_own), ("cycling", ~stopped_own)):
            frames = sorted(
                {int(f) for d in np.flatnonzero(mask) for f in np.flatnonzero(wrong[d])}
            )
            print(f"  {name} draws: training frames their classifier gets wrong: {frames}")


if __name__ == "__main__":
    args = sys.argv[1:]
    main(args[0] if args else "walker/0walk_forward", int(args[1]) if len(args) > 1 else 0)
