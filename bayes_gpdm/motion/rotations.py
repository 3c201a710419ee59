"""Rotation conventions and conversions (numpy side: loaders, encoders, resampling).

Conventions, used everywhere in bayes_gpdm:

* Quaternions are unit quaternions stored **scalar first**, ``(w, x, y, z)``, as in the DeepMimic
  clips. ``q`` and ``-q`` are the same rotation.
* Rotations act on column vectors: ``v_world = R(q) @ v_local``; composition ``q_a * q_b`` applies
  ``q_b`` first.
* The exponential map ``r = theta * axis`` (radians) is the rotation vector; ``exp(r)`` gives the
  quaternion ``(cos(theta/2), sin(theta/2) * axis)``.
* World frame: y up, metres.

The JAX twins needed on hot paths (exp map to matrices, quaternion to matrix) live in
:mod:`bayes_gpdm.kinematics.rotations_jax`.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

_EPS = 1e-12


def normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(..., 4)``; raises ``ValueError`` on a zero-norm quaternion."""
    q = np.asarray(q, dtype=np.float64)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n < _EPS):
        raise ValueError("zero-norm quaternion")
    return q / n


def multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` of ``(..., 4)`` scalar-first quaternions (``b`` applied first)."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a, dtype=np.float64), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, dtype=np.float64), -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def conjugate(q: np.ndarray) -> np.ndarray:
    """Inverse of unit quaternions ``(..., 4)``."""
    q = np.asarray(q, dtype=np.float64)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` of unit quaternions ``(..., 4)``."""
    q = normalize(q)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def from_matrix(m: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(..., 4)`` with ``w >= 0`` of rotation matrices ``(..., 3, 3)``."""
    m = np.asarray(m, dtype=np.float64)
    shape = m.shape[:-2]
    q = Rotation.from_matrix(m.reshape(-1, 3, 3)).as_quat(scalar_first=True)
    q = np.where(q[:, :1] < 0, -q, q)
    return q.reshape(*shape, 4)


def from_axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Quaternions of rotations by ``angle`` (radians, ``(...)``) about unit ``axis`` (..., 3)."""
    axis = np.asarray(axis, dtype=np.float64)
    angle = np.asarray(angle, dtype=np.float64)[..., None]
    return np.concatenate([np.cos(angle / 2), np.sin(angle / 2) * axis], axis=-1)


def exp_map(r: np.ndarray) -> np.ndarray:
    """Quaternions ``(..., 4)`` of rotation vectors ``r`` (..., 3): ``(cos(|r|/2), sinc * r)``."""
    r = np.asarray(r, dtype=np.float64)
    theta = np.linalg.norm(r, axis=-1, keepdims=True)
    half = 0.5 * theta
    # sin(theta/2)/theta, with its Taylor series near zero
    small = theta < 1e-6
    safe = np.where(small, 1.0, theta)
    k = np.where(small, 0.5 - theta**2 / 48.0, np.sin(half) / safe)
    return np.concatenate([np.cos(half), k * r], axis=-1)


def log_map(q: np.ndarray) -> np.ndarray:
    """Principal rotation vector ``(..., 3)`` of quaternions ``(..., 4)``, norm in ``[0, pi]``."""
    q = normalize(q)
    q = np.where(q[..., :1] < 0, -q, q)
    w = np.clip(q[..., :1], -1.0, 1.0)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    theta = 2.0 * np.arctan2(s, w)
    small = s < 1e-9
    k = np.where(small, 2.0 / np.maximum(w, _EPS), theta / np.where(small, 1.0, s))
    return k * v


def continuous_log_map(q: np.ndarray) -> np.ndarray:
    """Rotation vectors of quaternions ``(num_frames, ..., 4)``, continuous in time.

    The first frame takes the principal branch (norm <= pi). Every later frame takes, among the
    equivalent vectors ``r + 2*pi*k*r/|r|`` (k = -1, 0, 1, one full turn either way), the one
    closest to the previous frame's vector, so the series has no jump when a rotation passes
    through a half turn. ``exp_map`` of the result reproduces the rotations exactly.
    """
    q = normalize(q)
    principal = log_map(q)
    out = np.empty_like(principal)
    out[0] = principal[0]
    theta = np.linalg.norm(principal, axis=-1, keepdims=True)
    unit = np.where(theta > 1e-9, principal / np.where(theta > 1e-9, theta, 1.0), 0.0)
    for t in range(1, q.shape[0]):
        prev = out[t - 1]
        cands = np.stack(
            [principal[t], principal[t] - 2 * np.pi * unit[t], principal[t] + 2 * np.pi * unit[t]]
        )
        dist = np.linalg.norm(cands - prev[None], axis=-1)
        best = np.argmin(dist, axis=0)
        out[t] = np.take_along_axis(cands, best[None, ..., None], axis=0)[0]
    return out


def make_continuous(q: np.ndarray) -> np.ndarray:
    """Flip quaternion signs along axis 0 (time) so that consecutive frames have ``dot >= 0``."""
    q = np.array(q, dtype=np.float64, copy=True)
    for t in range(1, q.shape[0]):
        flip = np.sum(q[t] * q[t - 1], axis=-1, keepdims=True) < 0
        q[t] = np.where(flip, -q[t], q[t])
    return q


def twist_about(q: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Angle (radians, in ``(-pi, pi]``) of the twist of ``q`` about a unit ``axis``.

    With the swing-twist decomposition ``q = twist * swing`` (or ``swing * twist``), the twist is
    ``normalize(w, (v . axis) axis)``; its angle is ``2 atan2(v . axis, w)``. The decomposition is
    singular when the swing is a half turn (``w = v . axis = 0``); there the angle is 0.
    """
    q = normalize(q)
    w = q[..., 0]
    p = q[..., 1:] @ np.asarray(axis, dtype=np.float64)
    ang = 2.0 * np.arctan2(p, w)
    return wrap_angle(ang)


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to ``(-pi, pi]``."""
    a = np.asarray(a, dtype=np.float64)
    return np.pi - np.mod(np.pi - a, 2 * np.pi)


def from_euler(angles: np.ndarray, order: str, *, degrees: bool = True, intrinsic: bool = True):
    """Quaternions ``(..., 4)`` of Euler angles ``(..., len(order))`` about axes named in ``order``.

    ``order`` is a string over ``XYZ`` (case-insensitive), e.g. ``"ZXY"``, one angle per letter, in
    that order. ``intrinsic=True`` composes ``R = R_1 @ R_2 @ R_3`` (each rotation about the axis of
    the already-rotated frame: the BVH convention for a channel list). ``intrinsic=False`` composes
    ``R = R_3 @ R_2 @ R_1`` (fixed axes, first letter applied first: the Acclaim ASF/AMC
    convention).
    """
    angles = np.asarray(angles, dtype=np.float64)
    shape = angles.shape[:-1]
    flat = angles.reshape(-1, angles.shape[-1])
    seq = order.upper() if intrinsic else order.lower()
    rot = Rotation.from_euler(seq, flat, degrees=degrees)
    return rot.as_quat(scalar_first=True).reshape(*shape, 4)


def to_euler(q: np.ndarray, order: str, *, degrees: bool = True, intrinsic: bool = True):
    """Inverse of :func:`from_euler` for three distinct axes (``order`` a permutation of XYZ)."""
    q = normalize(q)
    shape = q.shape[:-1]
    seq = order.upper() if intrinsic else order.lower()
    rot = Rotation.from_quat(q.reshape(-1, 4), scalar_first=True)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # gimbal lock: scipy still returns a valid set
        e = rot.as_euler(seq, degrees=degrees)
    return e.reshape(*shape, 3)


def slerp(q0: np.ndarray, q1: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation between unit quaternions, ``u`` in [0, 1] (broadcast)."""
    q0 = normalize(q0)
    q1 = normalize(q1)
    d = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(d < 0, -q1, q1)
    d = np.abs(d)
    u = np.asarray(u, dtype=np.float64)[..., None]
    omega = np.arccos(np.clip(d, -1.0, 1.0))
    so = np.sin(omega)
    near = so < 1e-9
    safe = np.where(near, 1.0, so)
    a = np.where(near, 1.0 - u, np.sin((1.0 - u) * omega) / safe)
    b = np.where(near, u, np.sin(u * omega) / safe)
    return normalize(a * q0 + b * q1)
