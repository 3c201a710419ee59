"""Posterior predictive: trajectories under posterior draws, decoded to feet, and their bands.

* :mod:`.transitions`: the dynamics GP's training transitions, Gram matrix and states;
* :mod:`.simulate`: mean rollouts and function-consistent GP simulation per draw;
* :mod:`.pathwise`: the function drawn whole by pathwise conditioning (linear cost);
* :mod:`.feet`: decoding to poses and world foot positions, per-time quantile bands.
"""

from .pathwise import simulate_pathwise
from .simulate import (
    METHODS,
    PredictiveDraws,
    draw_along_path,
    mean_rollout,
    rollouts_over_draws,
    simulate,
)
from .transitions import TransitionSet, transition_set

__all__ = [
    "METHODS",
    "PredictiveDraws",
    "TransitionSet",
    "draw_along_path",
    "mean_rollout",
    "rollouts_over_draws",
    "simulate",
    "simulate_pathwise",
    "transition_set",
]
