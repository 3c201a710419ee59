"""Posterior predictive: trajectories under posterior draws, decoded to feet, and their bands.

* :mod:`.simulate`: mean rollouts and function-consistent GP simulation per draw;
* :mod:`.feet`: decoding to poses and world foot positions, per-time quantile bands.
"""

from .simulate import (
    PredictiveDraws,
    TransitionSet,
    draw_along_path,
    mean_rollout,
    rollouts_over_draws,
    simulate,
    transition_set,
)

__all__ = [
    "PredictiveDraws",
    "TransitionSet",
    "draw_along_path",
    "mean_rollout",
    "rollouts_over_draws",
    "simulate",
    "transition_set",
]
