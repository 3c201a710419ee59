"""Forward kinematics in JAX: local joint rotations to world positions of joints and effectors.

For a skeleton with parents ``p(j)`` (topological order) and a frame with root translation ``t``,
local rotation matrices ``L_j`` and local offsets ``o_j``::

    R_0 = L_0,  x_0 = t
    R_j = R_p(j) @ L_j,  x_j = x_p(j) + R_p(j) @ o_j
    e   = x_j(e) + R_j(e) @ o_e          (end effector e on joint j(e))

The joint loop is unrolled at trace time (the tree is static), so one compiled function serves
any batch shape ``(..., num_frames)``: posterior draws, frames, both at once. Functions are
cached per skeleton; calling them again with the same shapes does not recompile.
"""

from __future__ import annotations

from functools import lru_cache

import jax
import jax.numpy as jnp
import numpy as np

from ..config import require_float64
from ..motion.motion import Motion
from ..motion.skeleton import Skeleton
from .rotations_jax import quat_to_matrix


def _chain(skeleton: Skeleton):
    parents = tuple(int(p) for p in skeleton.parents)
    eff_joint = tuple(e.joint for e in skeleton.end_effectors)
    eff_off = np.stack([e.offset for e in skeleton.end_effectors]) if eff_joint else None

    def positions(root_translation, local_rotmats, offsets):
        """World positions ``(..., num_joints + num_effectors, 3)``.

        Args:
            root_translation: ``(..., 3)``.
            local_rotmats: ``(..., num_joints, 3, 3)``.
            offsets: ``(..., num_joints, 3)`` (broadcastable).

        """
        offsets = jnp.broadcast_to(offsets, (*local_rotmats.shape[:-2], 3))
        R = [local_rotmats[..., 0, :, :]]
        x = [root_translation]
        for j in range(1, len(parents)):
            p = parents[j]
            x.append(x[p] + jnp.einsum("...ab,...b->...a", R[p], offsets[..., j, :]))
            R.append(R[p] @ local_rotmats[..., j, :, :])
        pts = x
        if eff_joint:
            eo = jnp.asarray(eff_off)
            pts = x + [
                x[j] + jnp.einsum("...ab,b->...a", R[j], eo[i]) for i, j in enumerate(eff_joint)
            ]
        return jnp.stack(pts, axis=-2)

    return positions


@lru_cache(maxsize=64)
def forward_kinematics(skeleton: Skeleton):
    """Jitted ``fk(root_translation, local_quats, offsets=None) -> positions`` for ``skeleton``.

    Args of the returned function:
        root_translation: ``(..., num_frames, 3)`` metres.
        local_quats: ``(..., num_frames, num_joints, 4)`` scalar-first local rotations.
        offsets: optional ``(..., num_frames, num_joints, 3)`` animated offsets; rest offsets if
            omitted.

    Returns ``(..., num_frames, num_joints + num_effectors, 3)``: joints in skeleton order, then
    end effectors in ``skeleton.end_effectors`` order.
    """
    require_float64()
    chain = _chain(skeleton)
    rest = jnp.asarray(skeleton.offsets)

    @jax.jit
    def fk(root_translation, local_quats, offsets=None):
        off = rest if offsets is None else offsets
        return chain(root_translation, quat_to_matrix(local_quats), off)

    return fk


def motion_positions(motion: Motion) -> np.ndarray:
    """World positions ``(num_frames, num_joints + num_effectors, 3)`` of a motion (JAX FK).

    >>> from bayes_gpdm.motion.deepmimic import load_clip
    >>> walk = load_clip("walk")
    >>> P = motion_positions(walk)
    >>> P.shape  # 15 joints, then 8 end effectors
    (39, 23, 3)
    >>> foot_height = P[:, point_index(walk.skeleton, "left_foot"), 1]  # world y is up
    >>> bool(foot_height.min() < 0.1 < foot_height.max())  # the foot is planted, then swings
    True
    """
    fk = forward_kinematics(motion.skeleton)
    off = None if motion.joint_translations is None else jnp.asarray(motion.joint_translations)
    return np.asarray(fk(jnp.asarray(motion.root_translation), jnp.asarray(motion.rotations), off))


def point_index(skeleton: Skeleton, name: str) -> int:
    """Row of joint or end effector ``name`` in the output of the kinematics functions."""
    names = skeleton.end_effector_names
    if name in names:
        return skeleton.num_joints + names.index(name)
    return skeleton.index(name)
