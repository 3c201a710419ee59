"""Forward kinematics in JAX (float64, jit-compiled, vmappable over posterior draws)."""

from .fk import forward_kinematics, motion_positions, point_index

__all__ = ["forward_kinematics", "motion_positions", "point_index"]
