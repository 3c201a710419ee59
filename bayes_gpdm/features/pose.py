"""Pose features: the vector q_t the models work on, and its exact inverse back to a motion.

Layout of ``q_t`` (``pose_dim`` columns; :class:`FeatureLayout` names each one):

====================  =======  ===============================================================
columns               units    meaning
====================  =======  ===============================================================
``root_height``       m        root y (height above the world origin)
``root_tilt_x/_z``    rad      exp map of the root orientation without heading (the swing of
                               ``q_root = yaw(h) * tilt``; its y component is 0 by construction)
``heading_rate``      rad/s    ``wrap(h_t - h_{t-1}) / dt``, ``h`` the twist of q_root about y
``root_velocity_x/z`` m/s      ``R_y(h_t)^T (p_t - p_{t-1}) / dt``: planar root velocity in the
                               heading frame (x and z of the root position ``p``)
``<joint>_rx/_ry/_rz`` rad     each spherical joint's local rotation as an exp map, continuous
                               over time (no jumps at half turns)
``<joint>_angle``     rad      each revolute joint's angle about its axis
``<joint>_tx/_ty/_tz`` m       each non-root joint whose translation is animated (BVH position
                               channels), its local offset
====================  =======  ===============================================================

Joints appear in skeleton order; fixed joints have no columns.

Velocities are backward differences, so decoding needs the root's planar position and heading
one frame *before* the first: the ``origin`` ``(x, z, heading)``. Encoding a clip extrapolates it
(``p_{-1} = 2 p_0 - p_1``, likewise the heading), so the first frame's velocity equals the
second's. Decoding integrates::

    h_t = h_{-1} + dt * sum_{s<=t} heading_rate_s
    p_t = p_{-1} + dt * sum_{s<=t} R_y(h_s) (v_x, 0, v_z)_s

The pair (features, origin) and the motion determine each other exactly:
``encode(decode(F, o), origin=o) == F`` and ``decode(encode(M)) == M`` (positions to 1e-9 m),
for features whose exp maps at the first frame lie on the principal branch (norm <= pi),
which :func:`encode` always produces. Heading is singular where the root is rotated by a half
turn about a horizontal axis (upside down); clips pass through that point only momentarily.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache

import jax
import jax.numpy as jnp
import numpy as np

from ..config import require_float64
from ..errors import BayesGPDMError
from ..kinematics.fk import forward_kinematics
from ..kinematics.rotations_jax import axis_angle, exp_map, quat_multiply, rotate_planar, yaw_quat
from ..motion import rotations as rot
from ..motion.motion import Motion
from ..motion.skeleton import Skeleton

_Y = np.array([0.0, 1.0, 0.0])
ROOT_COLUMNS = (
    "root_height",
    "root_tilt_x",
    "root_tilt_z",
    "heading_rate",
    "root_velocity_x",
    "root_velocity_z",
)


@dataclass(frozen=True)
class FeatureLayout:
    """Which columns of ``q_t`` are which, for one skeleton and frame time.

    Equal (and of equal hash) when the skeleton is the same object and the frame time and the
    translated joints are equal, so the clips of one training set share one layout's compiled
    decoder and kinematics (:func:`decoder`, :func:`feature_kinematics` are cached on it).

    Attributes:
        skeleton: the skeleton the features decode to.
        frame_time: seconds per frame (velocities are per second).
        translated: non-root joints with animated translations (3 columns each, at the end).

    """

    skeleton: Skeleton
    frame_time: float
    translated: tuple[int, ...] = ()

    @cached_property
    def columns(self) -> tuple[str, ...]:
        cols = list(ROOT_COLUMNS)
        sk = self.skeleton
        for j in range(1, sk.num_joints):
            if sk.kinds[j] == "spherical":
                cols += [f"{sk.names[j]}_r{a}" for a in "xyz"]
            elif sk.kinds[j] == "revolute":
                cols.append(f"{sk.names[j]}_angle")
        for j in self.translated:
            cols += [f"{sk.names[j]}_t{a}" for a in "xyz"]
        return tuple(cols)

    @property
    def pose_dim(self) -> int:
        return len(self.columns)

    @cached_property
    def spherical(self) -> tuple[tuple[int, int], ...]:
        """``(joint, first column)`` of each spherical joint."""
        return tuple(
            (j, self.columns.index(f"{self.skeleton.names[j]}_rx"))
            for j in range(1, self.skeleton.num_joints)
            if self.skeleton.kinds[j] == "spherical"
        )

    @cached_property
    def revolute(self) -> tuple[tuple[int, int], ...]:
        """``(joint, column)`` of each revolute joint."""
        return tuple(
            (j, self.columns.index(f"{self.skeleton.names[j]}_angle"))
            for j in range(1, self.skeleton.num_joints)
            if self.skeleton.kinds[j] == "revolute"
        )

    def column(self, name: str) -> int:
        try:
            return self.columns.index(name)
        except ValueError:
            raise BayesGPDMError(f"no feature column {name!r}") from None


@dataclass(frozen=True, eq=False)
class PoseFeatures:
    """Feature frames and the integration origin.

    Attributes:
        values: ``(num_frames, pose_dim)``.
        origin: ``(3,)`` planar root position x, z (m) and heading (rad) one frame before the first.
        layout: the column layout.

    """

    values: np.ndarray
    origin: np.ndarray
    layout: FeatureLayout

    @property
    def num_frames(self) -> int:
        return int(self.values.shape[0])


def feature_layout(motion: Motion) -> FeatureLayout:
    """The layout that :func:`encode` uses for ``motion``."""
    return FeatureLayout(
        motion.skeleton, motion.frame_time, tuple(motion.animated_translation_joints())
    )


def encode(motion: Motion, origin: np.ndarray | None = None) -> PoseFeatures:
    """Pose features of a motion (see the module docstring for the layout).

    Args:
        motion: the clip.
        origin: planar position and heading one frame before the first, ``(x, z, heading)``;
            extrapolated from the first two frames when omitted.

    :func:`decode` inverts it exactly:

    >>> import numpy as np
    >>> from bayes_gpdm.kinematics import motion_positions
    >>> from bayes_gpdm.motion.deepmimic import load_clip
    >>> walk = load_clip("walk")
    >>> features = encode(walk)
    >>> features.values.shape  # (num_frames, pose_dim): the rows are q_t
    (39, 34)
    >>> back = decode(features)
    >>> bool(np.abs(motion_positions(back) - motion_positions(walk)).max() < 1e-9)
    True
    """
    layout = feature_layout(motion)
    sk, dt, n = motion.skeleton, motion.frame_time, motion.num_frames
    q = rot.make_continuous(motion.rotations)
    for j in range(1, sk.num_joints):
        if sk.kinds[j] == "fixed":
            dev = np.abs(np.abs(q[:, j, 0]) - 1.0).max()
            if dev > 1e-9:
                raise BayesGPDMError(
                    f"{motion.name}: fixed joint {sk.names[j]!r} is rotated in the clip"
                )
    # root: q_root = yaw(h) * tilt
    h = rot.twist_about(q[:, 0], _Y)
    yaw = rot.from_axis_angle(_Y, h)
    tilt = rot.multiply(rot.conjugate(yaw), q[:, 0])
    tilt_r = rot.continuous_log_map(tilt)
    p = motion.root_translation[:, [0, 2]]
    if origin is None:
        if n > 1:
            origin = np.array([*(2 * p[0] - p[1]), h[0] - rot.wrap_angle(h[1] - h[0])])
        else:
            origin = np.array([*p[0], h[0]])
    origin = np.asarray(origin, dtype=np.float64)
    if origin.shape != (3,):
        raise BayesGPDMError("origin must be (x, z, heading)")
    h_prev = np.concatenate([[origin[2]], h[:-1]])
    p_prev = np.concatenate([origin[None, :2], p[:-1]])
    heading_rate = rot.wrap_angle(h - h_prev) / dt
    d = (p - p_prev) / dt
    c, s = np.cos(h), np.sin(h)
    # R_y(h)^T (dx, 0, dz) = (dx c - dz s, 0, dx s + dz c)
    vx = d[:, 0] * c - d[:, 1] * s
    vz = d[:, 0] * s + d[:, 1] * c
    out = np.empty((n, layout.pose_dim))
    out[:, 0] = motion.root_translation[:, 1]
    out[:, 1] = tilt_r[:, 0]
    out[:, 2] = tilt_r[:, 2]
    out[:, 3] = heading_rate
    out[:, 4] = vx
    out[:, 5] = vz
    if layout.spherical:
        js = [j for j, _ in layout.spherical]
        logs = rot.continuous_log_map(q[:, js])
        for k, (_, c0) in enumerate(layout.spherical):
            out[:, c0 : c0 + 3] = logs[:, k]
    for j, c0 in layout.revolute:
        axis = sk.axes[j]
        ang = 2.0 * np.arctan2(q[:, j, 1:] @ axis, q[:, j, 0])
        resid = np.abs(rot.multiply(rot.conjugate(rot.from_axis_angle(axis, ang)), q[:, j])[:, 1:])
        if resid.max() > 1e-6:
            t = int(np.argmax(resid.max(axis=1)))
            raise BayesGPDMError(
                f"{motion.name}: frame {t}: revolute joint {sk.names[j]!r} rotates off its axis"
            )
        out[:, c0] = np.unwrap(ang)
    if layout.translated:
        c0 = len(layout.columns) - 3 * len(layout.translated)
        for k, j in enumerate(layout.translated):
            out[:, c0 + 3 * k : c0 + 3 * k + 3] = motion.joint_translations[:, j]
    return PoseFeatures(out, origin, layout)


def _decoder(layout: FeatureLayout):
    """Pure JAX map ``(values (..., F, D), origin (..., 3)) -> (root_t, quats, offsets)``."""
    sk, dt = layout.skeleton, layout.frame_time
    J = sk.num_joints
    sph_j = np.array([j for j, _ in layout.spherical], dtype=int)
    sph_c = np.array([c for _, c in layout.spherical], dtype=int)
    rev_j = np.array([j for j, _ in layout.revolute], dtype=int)
    rev_c = np.array([c for _, c in layout.revolute], dtype=int)
    rev_axes = jnp.asarray(sk.axes[rev_j]) if rev_j.size else None
    tr_j = np.array(layout.translated, dtype=int)
    tr_c0 = layout.pose_dim - 3 * len(layout.translated)
    rest = jnp.asarray(sk.offsets)

    def decode_arrays(values, origin):
        batch = values.shape[:-1]  # (..., F)
        h = origin[..., None, 2] + dt * jnp.cumsum(values[..., 3], axis=-1)
        tilt = jnp.stack([values[..., 1], jnp.zeros_like(values[..., 1]), values[..., 2]], axis=-1)
        root_q = quat_multiply(yaw_quat(h), exp_map(tilt))
        dx, dz = rotate_planar(h, values[..., 4], values[..., 5])
        x = origin[..., None, 0] + dt * jnp.cumsum(dx, axis=-1)
        z = origin[..., None, 1] + dt * jnp.cumsum(dz, axis=-1)
        root_t = jnp.stack([x, values[..., 0], z], axis=-1)
        quats = jnp.zeros((*batch, J, 4), dtype=values.dtype).at[..., 0].set(1.0)
        quats = quats.at[..., 0, :].set(root_q)
        if sph_j.size:
            cols = sph_c[:, None] + np.arange(3)[None, :]  # (Ns, 3)
            quats = quats.at[..., sph_j, :].set(exp_map(values[..., cols]))
        if rev_j.size:
            quats = quats.at[..., rev_j, :].set(axis_angle(rev_axes, values[..., rev_c]))
        offsets = jnp.broadcast_to(rest, (*batch, J, 3))
        if tr_j.size:
            cols = tr_c0 + 3 * np.arange(tr_j.size)[:, None] + np.arange(3)[None, :]
            offsets = offsets.at[..., tr_j, :].set(values[..., cols])
        return root_t, quats, offsets

    return decode_arrays


@lru_cache(maxsize=64)
def decoder(layout: FeatureLayout):
    """Jitted pure decoder for ``layout`` (see :func:`_decoder`); cached per layout."""
    require_float64()
    return jax.jit(_decoder(layout))


@lru_cache(maxsize=64)
def feature_kinematics(layout: FeatureLayout):
    """Jitted ``positions(values (..., F, D), origin (..., 3)) -> (..., F, J + E, 3)``.

    Decodes feature arrays and runs forward kinematics in one compiled function; vmappable and
    batched over any leading dimensions (posterior draws).
    """
    require_float64()
    dec = _decoder(layout)
    fk = forward_kinematics(layout.skeleton)

    @jax.jit
    def positions(values, origin):
        root_t, quats, offsets = dec(values, origin)
        return fk(root_t, quats, offsets)

    return positions


def decode(features: PoseFeatures, *, name: str = "decoded") -> Motion:
    """The motion that ``features`` describe (exact inverse of :func:`encode`)."""
    layout = features.layout
    values = np.asarray(features.values, dtype=np.float64)
    if values.ndim != 2 or values.shape[1] != layout.pose_dim:
        raise BayesGPDMError(
            f"features must be (num_frames, {layout.pose_dim}), got {values.shape}"
        )
    if not np.all(np.isfinite(values)):
        t = int(np.argwhere(~np.isfinite(values))[0][0])
        raise BayesGPDMError(f"features: frame {t}: non-finite value")
    root_t, quats, offsets = decoder(layout)(jnp.asarray(values), jnp.asarray(features.origin))
    return Motion(
        skeleton=layout.skeleton,
        frame_time=layout.frame_time,
        root_translation=np.asarray(root_t),
        rotations=np.asarray(quats),
        joint_translations=np.asarray(offsets) if layout.translated else None,
        name=name,
    )
