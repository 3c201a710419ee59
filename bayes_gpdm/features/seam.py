"""The seam of a clip closed into a cycle: does its last frame lead into its first?

A clip marked cyclic (DeepMimic ``"Loop": "wrap"``, :attr:`~bayes_gpdm.motion.motion.Motion.loop`)
gets one more training transition, last frame -> first frame. That transition is only motion if
the clip ends where it began. :func:`clip_seam` measures it in the space the models see: the
*closing step* ``|(q_first - q_last) / c|`` against the clip's *largest step* inside the clip,
``max_t |(q_{t+1} - q_t) / c|``, with ``q`` the model's pose features (despiked) and ``c`` the
column scales of the latent map (1 when not given). The seam is a *jump* when the closing step
exceeds :data:`SEAM_FACTOR` times the largest step: no frame of the clip moves that far.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..errors import BayesGPDMError

#: A seam is a jump when its closing step is more than this many times the clip's largest step.
#: Measured on the bundled clips (despiked features under the default ``feet`` scaling, as the
#: models see them; the same alone and in the five training walks of ``make report``): the
#: closing transitions of ``walker/turn_right0`` (0.57 against a largest step of 0.25, 2.29x;
#: unscaled 2.30 against 0.93) and ``walker/turn_right1`` (1.62x; unscaled 1.33 against 0.68)
#: are the gross outliers of leave-one-out (elpd -17 to -192 nats against +26 for a typical
#: transition), and so is ``walker/turn_left1``'s (1.57x; unscaled 0.78x; -489 nats against
#: at worst -126 for its other transitions, trained alone on the quick preset), while the other
#: loops close within their steps: ``walk`` 0.85x (unscaled 0.874 against 0.797),
#: ``walker/0walk_forward`` 1.01x, ``walker/turn_left0`` 0.55x, ``run`` 0.86x, ``jump`` 1.38x.
#: 1.5 lies between the two groups.
SEAM_FACTOR = 1.5


class SeamWarning(UserWarning):
    """A clip marked cyclic whose seam is a jump was left open (or closed by request)."""


class Seam(NamedTuple):
    """A clip's seam (:func:`clip_seam`).

    Attributes:
        closing_step: the distance last frame -> first frame.
        max_step: the largest distance between consecutive frames inside the clip.
        factor: the threshold used (:data:`SEAM_FACTOR` by default).
    """

    closing_step: float
    max_step: float
    factor: float = SEAM_FACTOR

    @property
    def ratio(self) -> float:
        """``closing_step / max_step`` (``inf`` for a still clip that does not close, ``1`` for
        one that does).
        """
        if self.max_step > 0:
            return self.closing_step / self.max_step
        return float("inf") if self.closing_step > 0 else 1.0

    @property
    def is_jump(self) -> bool:
        """The closing step exceeds ``factor`` times the largest step inside the clip."""
        return bool(self.closing_step > self.factor * self.max_step)

    def describe(self) -> str:
        """``"its closing step 0.574 is 2.29x its largest step 0.25"``."""
        return (
            f"its closing step {self.closing_step:.3g} is {self.ratio:.3g}x its largest step "
            f"{self.max_step:.3g}"
        )


def clip_seam(values, scale=None, *, factor: float = SEAM_FACTOR) -> Seam:
    """The seam of one clip's feature frames ``values`` ``(num_frames, pose_dim)``.

    Args:
        values: the clip's pose features, as the models see them (despiked).
        scale: column scales ``c`` ``(pose_dim,)`` the differences are divided by (the latent
            map's; :func:`~bayes_gpdm.latent.scaling.column_scales`); ``None``: 1.
        factor: the seam is a jump above ``factor`` times the largest step.

    Raises:
        BayesGPDMError: fewer than 2 frames, or a scale of another shape or not positive.
    """
    q = np.asarray(values, dtype=np.float64)
    if q.ndim != 2 or q.shape[0] < 2:
        raise BayesGPDMError(f"a seam needs (num_frames >= 2, pose_dim) features, got {q.shape}")
    c = np.ones(q.shape[1]) if scale is None else np.asarray(scale, dtype=np.float64)
    if c.shape != (q.shape[1],) or not np.all(np.isfinite(c) & (c > 0)):
        raise BayesGPDMError(f"seam: scale must be ({q.shape[1]},) positive finite values")
    q = q / c
    steps = np.linalg.norm(np.diff(q, axis=0), axis=1)
    closing = float(np.linalg.norm(q[0] - q[-1]))
    return Seam(closing, float(steps.max()), float(factor))
