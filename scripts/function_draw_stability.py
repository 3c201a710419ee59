"""Why function draws leave the training curve (docs/predictive-levels.md): a probe.

Usage: ``python scripts/function_draw_stability.py [CLIP ...]`` (default: ``make report``'s five
training walks).

Fits the unswitched model at its posterior mode (``fit_models``, default settings), then prints

* the function's posterior sd at the training inputs and at inputs moved off them, against the
  noise sd;
* the stability of the mean dynamics' limit cycle: the Floquet multipliers of one return of
  the mean rollout, and the largest singular value of products of step Jacobians along it
  (transient amplification);
* for 40 function draws (pathwise and exact sequential conditioning, no process noise): the
  diverged fraction (:data:`~bayes_gpdm.experiment.predict.DIVERGED_FACTOR` amplitudes) and
  the step at which each first goes 0.5 latent units from the training curve.

About 3 minutes on 2 cores for the five walks.
"""

from __future__ import annotations

import sys

import jax
import jax.numpy as jnp
import numpy as np

from bayes_gpdm.contacts import label_contacts
from bayes_gpdm.dynamics.gp import predict
from bayes_gpdm.experiment.fit import CompareSettings, fit_models
from bayes_gpdm.experiment.predict import DIVERGED_FACTOR
from bayes_gpdm.metrics import distance_to_training_curve, left_training_region
from bayes_gpdm.motion.deepmimic import load_clip
from bayes_gpdm.predictive import rollouts_over_draws, transition_set

WALKS = (
    "walk",
    "walker/turn_left0",
    "walker/turn_left1",
    "walker/turn_right0",
    "walker/turn_right1",
)
DRAWS, STEPS, OFF = 40, 1000, 0.5


def limit_cycle(step, z0, burn: int = 1000, search: int = 300):
    """Points of one return of the mean rollout after ``burn`` steps, and the return distance."""
    path = [np.asarray(z0)]
    for _ in range(burn + search):
        path.append(np.asarray(step(jnp.asarray(path[-1]))))
    path = np.array(path)
    d = np.linalg.norm(path[burn + 10 : burn + search] - path[burn], axis=1)
    period = int(np.argmin(d)) + 10
    return path[burn : burn + period], float(d.min())


def main(clips=WALKS) -> None:
    motions = [load_clip(c) for c in clips]
    fm = fit_models(motions, [label_contacts(m) for m in motions], CompareSettings())
    sw = fm.unswitched
    post, theta = sw.posteriors[0], sw.models[0].theta
    X, _ = sw.transitions[0]
    noise_sd = float(np.exp(0.5 * theta["log_noise_variance"]))
    rng = np.random.default_rng(0)
    print(f"{', '.join(clips)}: d = {X.shape[1]}, {X.shape[0]} transitions; θ {theta}")
    for eps in (0.0, 0.03, 0.1):
        Xp = X + eps * rng.standard_normal(X.shape) / np.sqrt(X.shape[1])
        _, v = predict(post, jnp.asarray(Xp))
        print(f"  function sd {eps:.2f} off the inputs: median {np.median(np.sqrt(v)):.4f} "
              f"(noise sd {noise_sd:.4f})")  # fmt: skip

    def mean_step(z):
        return predict(post, z[None])[0][0]

    step, jac = jax.jit(mean_step), jax.jit(jax.jacfwd(mean_step))
    cycle, gap = limit_cycle(step, fm.latents[0])
    M, growth = np.eye(X.shape[1]), []
    for z in cycle:
        M = np.asarray(jac(jnp.asarray(z))) @ M
        growth.append(np.linalg.svd(M, compute_uv=False)[0])
    mult = np.sort(np.abs(np.linalg.eigvals(M)))[::-1]
    print(f"  mean rollout: returns after {len(cycle)} steps (to {gap:.3f}); Floquet "
          f"|multipliers| {np.round(mult[:5], 3).tolist()}; largest transient amplification "
          f"{max(growth):.1f}x (step {int(np.argmax(growth)) + 1})")  # fmt: skip
    draws = {k: jnp.full((DRAWS,), float(v)) for k, v in theta.items()}
    for method in ("pathwise", "exact"):
        out = rollouts_over_draws(
            draws, transition_set(sw.transitions), fm.latents[0], STEPS, kind="simulate",
            key=jax.random.key(1), process_noise=False, method=method,
        )  # fmt: skip
        lat = np.nan_to_num(out.latents, nan=1e6, posinf=1e6, neginf=-1e6)
        diverged = left_training_region(lat, fm.segments, DIVERGED_FACTOR).mean()
        far = [distance_to_training_curve(z, fm.segments)["per_point"] > OFF for z in lat]
        first = sorted(int(np.argmax(f)) for f in far if f.any())
        print(f"  function draws ({method}): {diverged:.0%} diverged; {len(first)}/{DRAWS} go "
              f"{OFF} off the curve, at steps {first[:: max(1, len(first) // 8)]}")  # fmt: skip


if __name__ == "__main__":
    main(tuple(sys.argv[1:]) or WALKS)
