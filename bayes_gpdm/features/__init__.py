"""Pose features q_t (root, heading-relative velocities, exp maps) and their exact inverse."""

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
    "FeatureLayout",
    "PoseFeatures",
    "decode",
    "decoder",
    "encode",
    "feature_kinematics",
    "feature_layout",
]
