"""JAX twins of the rotation maps used on hot paths (decoding, kinematics).

Same conventions as :mod:`bayes_gpdm.motion.rotations`: scalar-first quaternions, column
vectors. Every function works on arbitrary leading batch dimensions and has finite gradients
everywhere, including the identity rotation (zero rotation vector).
"""

from __future__ import annotations

import jax.numpy as jnp

_SMALL = 1e-12  # squared angle below which the Taylor series is used


def quat_multiply(a, b):
    """Hamilton product ``a * b`` of ``(..., 4)`` quaternions (``b`` applied first)."""
    aw, ax, ay, az = jnp.moveaxis(a, -1, 0)
    bw, bx, by, bz = jnp.moveaxis(b, -1, 0)
    return jnp.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_to_matrix(q):
    """Rotation matrices ``(..., 3, 3)`` of unit quaternions ``(..., 4)`` (normalised here)."""
    q = q / jnp.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = jnp.moveaxis(q, -1, 0)
    return jnp.stack(
        [
            jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def exp_map(r):
    """Quaternion ``(cos(|r|/2), sin(|r|/2) r/|r|)`` of rotation vectors ``r`` (``(..., 3)``).

    Uses ``cos(t/2) ~ 1 - t^2/8`` and ``sin(t/2)/t ~ 1/2 - t^2/48`` near ``t = 0`` so that values
    and gradients stay finite at the identity.
    """
    t2 = jnp.sum(r * r, axis=-1, keepdims=True)
    small = t2 < _SMALL
    t = jnp.sqrt(jnp.where(small, 1.0, t2))
    c = jnp.where(small, 1.0 - t2 / 8.0, jnp.cos(0.5 * t))
    k = jnp.where(small, 0.5 - t2 / 48.0, jnp.sin(0.5 * t) / t)
    return jnp.concatenate([c, k * r], axis=-1)


def axis_angle(axis, angle):
    """Quaternion ``(..., 4)`` of a rotation by ``angle`` (``(...)``) about unit ``axis`` (3,)."""
    half = 0.5 * angle[..., None]
    return jnp.concatenate([jnp.cos(half), jnp.sin(half) * axis], axis=-1)


def yaw_quat(heading):
    """Quaternion of a rotation by ``heading`` (radians, ``(...)``) about the world y axis."""
    half = 0.5 * heading
    z = jnp.zeros_like(heading)
    return jnp.stack([jnp.cos(half), z, jnp.sin(half), z], axis=-1)


def rotate_planar(heading, vx, vz):
    """World x and z components of the heading-frame planar vector ``(vx, 0, vz)``.

    ``R_y(h) @ (vx, 0, vz) = (vx cos h + vz sin h, 0, -vx sin h + vz cos h)``.
    """
    c, s = jnp.cos(heading), jnp.sin(heading)
    return vx * c + vz * s, -vx * s + vz * c
