"""Column scales ``c`` of the pose features before PCA (``f(q) = ((q - m) / c) @ W.T``).

The columns of q_t mix metres, radians and per-second rates, so the plain PCA of
``Q - m`` ranks directions by numbers whose units differ. Three choices:

``none``
    ``c = 1``: the paper's PCA of the raw features.
``std``
    ``c`` = each column's standard deviation: every column counts the same.
``feet``
    ``c = 1 / w`` with ``w`` the *foot lever* of each column: per unit change of the column,
    the displacement of the foot points in the root's heading frame (root-sum-square over the
    points, root-mean-square over the clip's frames; metres per radian for a leg angle, 0 for an
    arm or the root's height). The rates (heading rate,
    root velocities) move the feet by ``dt`` per unit per frame (times the feet's mean horizontal
    distance from the root for the heading rate). Every weight is floored at 5 % of the largest,
    so that the arms and the rates still have a scale. PCA then keeps what moves the feet: its
    error is close to the error of the feet's positions, which decides foot skating.

Measured on the bundled walks (despiked features through f and f⁻¹, judged as rollouts are):
the smallest latent dimension whose reconstruction skates at most 0.1 more than the clip is
8, 5, 5, 7, 7, 5 with ``feet`` (walk, walker/0walk_forward, turn_left0, turn_left1, turn_right0,
turn_right1), 11, 6, 8, 10, 10, 9 with ``none`` and 11-12 or never (up to 12) with ``std``. At
``d = 3`` every scaling skates on 59-100 % of the transitions against 30-38 % for the clips.
Energies under ``feet`` are fractions of the weighted variance, so they run higher than the
unscaled ones.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..errors import BayesGPDMError
from ..features.clean import RATE_COLUMNS
from ..features.pose import PoseFeatures, feature_kinematics
from ..kinematics.fk import point_index
from .figure1 import heading_frame_points

#: The feature scalings :func:`column_scales` knows.
FEATURE_SCALINGS = ("none", "std", "feet")
#: The smallest foot weight, as a fraction of the largest (``feet`` scaling).
FOOT_WEIGHT_FLOOR = 0.05


def foot_weights(features: PoseFeatures, effectors, *, eps: float = 1e-5) -> np.ndarray:
    """Foot lever ``w`` of each column ``(pose_dim,)`` (see the module docstring), unfloored.

    Computed by finite differences: every frame's column moved by ``eps``, the feet's positions
    in the heading frame compared.
    """
    lay = features.layout
    if not effectors:
        raise BayesGPDMError("feet scaling needs at least one foot (end effector)")
    fk = feature_kinematics(lay)
    idx = [point_index(lay.skeleton, e) for e in effectors]
    V = np.asarray(features.values, dtype=np.float64)
    o = jnp.asarray(features.origin)

    def feet(values):
        return heading_frame_points(values, features.origin, lay, fk(jnp.asarray(values), o), idx)

    base = feet(V)
    rate_cols = [lay.column(c) for c in RATE_COLUMNS]
    w = np.zeros(lay.pose_dim)
    for c in range(lay.pose_dim):
        if c in rate_cols:
            continue
        P = V.copy()
        P[:, c] += eps
        moved = np.sum((feet(P) - base) ** 2, axis=-1).sum(axis=-1)  # (num_frames,)
        w[c] = np.sqrt(np.mean(moved)) / eps
    dt = lay.frame_time
    reach = float(np.mean(np.linalg.norm(base[..., [0, 2]], axis=-1)))
    w[lay.column("heading_rate")] = dt * reach
    w[lay.column("root_velocity_x")] = w[lay.column("root_velocity_z")] = dt
    return w


def column_scales(features: PoseFeatures, scaling: str, effectors=()) -> np.ndarray:
    """Column scales ``c`` ``(pose_dim,)`` of ``scaling`` (one of :data:`FEATURE_SCALINGS`)."""
    V = np.asarray(features.values, dtype=np.float64)
    if scaling == "none":
        return np.ones(V.shape[1])
    if scaling == "std":
        sd = V.std(axis=0)
        return np.where(sd > 1e-12, sd, 1.0)
    if scaling == "feet":
        w = foot_weights(features, effectors)
        w = np.maximum(w, FOOT_WEIGHT_FLOOR * w.max())
        return 1.0 / w
    raise BayesGPDMError(
        f"unknown feature scaling {scaling!r} (expected one of {FEATURE_SCALINGS})"
    )
