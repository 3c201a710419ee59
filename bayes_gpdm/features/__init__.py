"""Pose features q_t (root, heading-relative velocities, exp maps), their exact inverse, and the
robust despike of their rate columns applied before the models see them, and the seam of a clip
closed into a cycle (its closing step against its largest step).
"""

from .clean import RATE_COLUMNS, DespikeReport, despike, hampel_outliers
from .pose import (
    FeatureLayout,
    PoseFeatures,
    decode,
    decoder,
    encode,
    feature_kinematics,
    feature_layout,
)
from .seam import SEAM_FACTOR, Seam, SeamWarning, clip_seam

__all__ = [
    "RATE_COLUMNS",
    "DespikeReport",
    "despike",
    "hampel_outliers",
    "FeatureLayout",
    "PoseFeatures",
    "decode",
    "decoder",
    "encode",
    "feature_kinematics",
    "feature_layout",
    "SEAM_FACTOR",
    "Seam",
    "SeamWarning",
    "clip_seam",
]
