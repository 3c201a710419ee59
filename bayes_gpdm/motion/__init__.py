"""Motion data: skeletons, clips, rotations, and the file formats they come in."""

from .motion import ContactLabels, Motion
from .skeleton import EndEffector, Skeleton, detect_end_effectors

__all__ = ["ContactLabels", "EndEffector", "Motion", "Skeleton", "detect_end_effectors"]
