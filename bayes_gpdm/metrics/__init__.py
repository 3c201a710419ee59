"""Metrics comparing dynamics rollouts: foot contact and skating, contact-state durations,
latent cycle persistence and distance to the data, and one-step predictive log density; proper
scores (:mod:`.scoring`) and calibration statistics (:mod:`.calibration`, imported from there).

Every metric is a pure function of arrays; units are metres, seconds and m/s (world y up) for
motion, latent units for latent curves, and nats for log densities.
"""

from .contact import (
    SIDES,
    duration_summary,
    foot_contact_mask,
    foot_skating,
    horizontal_speeds,
    longest_run,
    side_any,
    side_skating_ratio,
    state_durations,
    state_runs,
)
from .latent import (
    WALKING_PERSISTENCE,
    cycle_persistence,
    distance_to_training_curve,
    latent_amplitude,
    left_training_region,
    point_to_segments_distance,
)
from .predictive import gaussian_log_density, mixture_log_density, one_step_log_density
from .scoring import (
    DEFAULT_LEVELS,
    central_interval,
    coverage,
    coverage_tolerance,
    crps_ensemble,
    crps_gaussian,
    nlpd_gaussian,
    nlpd_mixture,
    sharpness,
)

__all__ = [
    "DEFAULT_LEVELS",
    "WALKING_PERSISTENCE",
    "central_interval",
    "coverage",
    "coverage_tolerance",
    "crps_ensemble",
    "crps_gaussian",
    "nlpd_gaussian",
    "nlpd_mixture",
    "sharpness",
    "SIDES",
    "cycle_persistence",
    "distance_to_training_curve",
    "duration_summary",
    "foot_contact_mask",
    "foot_skating",
    "gaussian_log_density",
    "mixture_log_density",
    "horizontal_speeds",
    "latent_amplitude",
    "left_training_region",
    "longest_run",
    "one_step_log_density",
    "point_to_segments_distance",
    "side_any",
    "side_skating_ratio",
    "state_durations",
    "state_runs",
]
