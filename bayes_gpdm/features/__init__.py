"""Pose features q_t (root, heading-relative velocities, exp maps), their exact inverse, and the
robust despike of their rate columns applied before the models see them.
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
]
