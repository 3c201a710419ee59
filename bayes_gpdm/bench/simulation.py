"""Speed of function-consistent simulation: pathwise conditioning against exact conditioning.

The work of the report's predictive stage: ``num_draws`` trajectories of ``num_steps`` steps
per model (unswitched and switched, the experiment's default fit of the walk: latent dimension
``"auto"``, feet scaling), each a function-consistent GP draw with process noise, by
:func:`~bayes_gpdm.predictive.simulate.rollouts_over_draws` with ``method="pathwise"`` and
``method="exact"`` on the same draws. θ is the ML fit's for every draw (the cost does not depend
on θ's value). Each method runs twice: the first call's extra time is the compile time, the
second call's is the run time; draws/s is of the second call.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import jax
import numpy as np

from ..experiment import MODELS
from ..experiment.sample import model_specs
from ..experiment.streams import Streams
from ..predictive import METHODS, rollouts_over_draws, transition_set
from ..switching.classifier import state_logits_mean


def _theta_draws(sw, num_draws: int) -> dict[str, np.ndarray]:
    """The ML θ of every state, repeated ``num_draws`` times (leaves ``(num_draws, S)``)."""
    names = sw.models[0].theta
    return {
        k: np.repeat(np.array([[float(m.theta[k]) for m in sw.models]]), num_draws, axis=0)
        for k in names
    }


def time_simulations(
    fm, *, num_draws: int, num_steps: int, seed: int, log: Callable[[str], None] = lambda _: None
) -> dict[str, Any]:
    """``{model: {"num_transitions", method: {"compile_s", "run_s", "draws_per_s",
    "finite_fraction"}}}`` for fitted models ``fm`` (:func:`~bayes_gpdm.experiment.fit.fit_models`).
    """
    key = Streams(seed).key("bench/simulation")
    specs = model_specs(fm)
    out: dict[str, Any] = {}
    for name in MODELS:
        sw = fm.model(name)
        data = transition_set(specs[name].per_state)
        kw = {}
        if sw.num_states > 1:
            kw = dict(classify=state_logits_mean, classifier_params=sw.classifier.params)
        draws = _theta_draws(sw, num_draws)
        row: dict[str, Any] = {"num_transitions": int(data.X.shape[0])}
        for method in METHODS:
            times = []
            for _ in range(2):
                t0 = time.perf_counter()
                res = rollouts_over_draws(
                    draws, data, fm.latents[0], num_steps, kind="simulate", key=key,
                    method=method, **kw,
                )  # fmt: skip
                times.append(time.perf_counter() - t0)
            row[method] = {
                "compile_s": max(0.0, times[0] - times[1]),
                "run_s": times[1],
                "draws_per_s": num_draws / times[1],
                "finite_fraction": float(np.isfinite(res.latents).all(axis=(1, 2)).mean()),
            }
            compile_s = row[method]["compile_s"]
            log(f"simulation {name} {method}: {times[1]:.2f} s run, {compile_s:.1f} s compile")
        row["speedup"] = row["exact"]["run_s"] / row["pathwise"]["run_s"]
        out[name] = row
    return out


def simulation_benchmark(
    clip: str = "walk",
    *,
    num_draws: int,
    num_steps: int,
    seed: int = 0,
    log: Callable[[str], None] = lambda _: None,
) -> dict[str, Any]:
    """Fit the experiment's default models to ``clip`` and :func:`time_simulations`."""
    from ..contacts import label_contacts
    from ..experiment.fit import CompareSettings, fit_models
    from ..motion.io import load_motion

    motion = load_motion(clip)
    fm = fit_models(motion, label_contacts(motion), CompareSettings(num_steps=num_steps))
    res = time_simulations(fm, num_draws=num_draws, num_steps=num_steps, seed=seed, log=log)
    return {
        "clip": motion.name,
        "latent_dim": int(fm.latent_map.latent_dim),
        "num_draws": int(num_draws),
        "num_steps": int(num_steps),
        "jax_backend": jax.default_backend(),
        "models": res,
    }


def format_simulation(result: dict[str, Any]) -> str:
    """The simulation table of ``bench speed``."""
    head = (
        f"consistent simulation, {result['clip']} (d = {result['latent_dim']}): "
        f"{result['num_draws']} draws x {result['num_steps']} steps per model"
    )
    lines = [head, f"{'model':<11} {'N':>4}  {'method':<9} {'run s':>7} {'compile s':>9} "
             f"{'draws/s':>8} {'finite':>6}"]  # fmt: skip
    for model, row in result["models"].items():
        for method in METHODS:
            r = row[method]
            lines.append(
                f"{model:<11} {row['num_transitions']:>4}  {method:<9} {r['run_s']:>7.2f} "
                f"{r['compile_s']:>9.1f} {r['draws_per_s']:>8.1f} {r['finite_fraction']:>6.2f}"
            )
        lines.append(f"{'':<11} {'':>4}  pathwise is {row['speedup']:.1f}x faster than exact")
    return "\n".join(lines)
