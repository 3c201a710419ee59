"""Robust treatment of one-frame glitches in the rate columns of q_t, before the models see them.

The rate columns (``heading_rate``, ``root_velocity_x/_z``) are backward differences divided by
the frame time, so a one-frame error of the root's yaw or position by ``ε`` becomes a rate error
of ``ε / dt`` at that frame and ``-ε / dt`` at the next: a 2° yaw jitter at 120 Hz is a 4 rad/s
pair against a walk's |heading rate| of a few tenths. Left in, such a pair is the largest
variance of the clip and becomes a principal component of its own. Bundled example: the
DeepMimic ``walk`` joins its mirrored second half at frame 19 with a yaw jump of 0.123 rad in
one frame (heading rate 3.70 rad/s against |0.1-0.6| elsewhere).

:func:`despike` is a Hampel filter with a clip-wide robust scale. For one column ``x_t``:

* ``m_t = median(x_{t-k} .. x_{t+k})`` (the window shrinks at the clip's ends);
* ``σ_Δ = 1.4826 * median_t |Δx_t - median(Δx)|`` with ``Δx_t = x_{t+1} - x_t``: the robust
  spread of the frame-to-frame change over the whole clip (floored at ``1e-9``), which a few
  glitches do not move;
* frame ``t`` is an outlier when ``|x_t - m_t| > n_sigma * σ_Δ``; outliers in runs of at most
  ``max_run`` consecutive frames (an isolated spike, or the ``+ε/dt, -ε/dt`` pair of a one-frame
  jitter) are replaced by ``m_t``. Longer runs are motion, not glitches, and are kept.

Defaults ``k = 2``, ``n_sigma = 8``, ``max_run = 2``, set by measurement on the bundled walks:
the largest ``|x_t - m_t| / σ_Δ`` of their rate columns is 4.7 at 30 Hz and 6.6 after resampling
to 120 Hz (interpolation leaves kinks at the original frames), while the walk's frame-19 heading
spike is 17.8 and a 2° one-frame yaw jitter at 120 Hz is above 10⁴ (smooth motion changes little
per frame, so ``σ_Δ`` shrinks with ``dt`` while a jitter's rate error grows as ``1/dt``). The
walk's ``root_velocity_z`` at frame 19 (ratio 7.6) stays: it is within the spread of real
motion by this rule, and small next to the heading spike. A clip with no outlier comes
back unchanged, bit for bit.

The treatment is separate from :func:`~bayes_gpdm.features.pose.encode` and
:func:`~bayes_gpdm.features.pose.decode`, which stay exact inverses; decoding despiked features
gives the clip without the glitch (its root path differs from the raw clip's after a glitch).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import BayesGPDMError
from .pose import PoseFeatures

#: The columns :func:`despike` treats by default: the per-second rates of the root.
RATE_COLUMNS = ("heading_rate", "root_velocity_x", "root_velocity_z")
_MAD_TO_SD = 1.4826  # 1 / Φ⁻¹(3/4): MAD of a normal sample -> its standard deviation


@dataclass(frozen=True)
class DespikeReport:
    """What :func:`despike` replaced: ``{column: frames}``, and the ratios that decided it.

    Attributes:
        replaced: column name -> frame indices replaced by their local median.
        max_ratio: column name -> the largest ``|x_t - m_t| / σ_Δ`` of the column.
    """

    replaced: dict[str, tuple[int, ...]]
    max_ratio: dict[str, float]

    @property
    def num_replaced(self) -> int:
        return sum(len(v) for v in self.replaced.values())


def local_median(x: np.ndarray, half_width: int) -> np.ndarray:
    """``m_t = median(x[max(0, t-k) : t+k+1])`` for each ``t`` (``k = half_width``)."""
    x = np.asarray(x, dtype=np.float64)
    n = x.shape[0]
    return np.array([np.median(x[max(0, t - half_width) : t + half_width + 1]) for t in range(n)])


def hampel_outliers(
    x: np.ndarray, *, half_width: int = 2, n_sigma: float = 8.0, max_run: int = 2
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Isolated outliers of one signal (see the module docstring for the rule).

    Args:
        x: ``(num_frames,)`` signal.
        half_width: ``k``, the local median's window is ``2k + 1`` frames.
        n_sigma: threshold on ``|x_t - m_t| / σ_Δ``.
        max_run: longest run of consecutive outliers still treated as a glitch.

    Returns:
        ``(outlier (num_frames,) bool, m (num_frames,) local medians, ratio |x - m| / σ_Δ)``.

    >>> x = np.sin(np.linspace(0.0, 6.0, 40))
    >>> x[17] += 3.0
    >>> bad, m, _ = hampel_outliers(x)
    >>> np.flatnonzero(bad).tolist()
    [17]
    """
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 1:
        raise BayesGPDMError(f"hampel_outliers expects a 1-D signal, got shape {x.shape}")
    if half_width < 1 or max_run < 1 or not n_sigma > 0:
        raise BayesGPDMError("hampel_outliers: half_width, max_run >= 1 and n_sigma > 0")
    n = x.shape[0]
    if n < 3:
        return np.zeros(n, dtype=bool), x.copy(), np.zeros(n)
    m = local_median(x, half_width)
    dx = np.diff(x)
    scale = max(_MAD_TO_SD * float(np.median(np.abs(dx - np.median(dx)))), 1e-9)
    ratio = np.abs(x - m) / scale
    flagged = ratio > n_sigma
    out = np.zeros(n, dtype=bool)
    t = 0
    while t < n:
        if flagged[t]:
            end = t
            while end + 1 < n and flagged[end + 1]:
                end += 1
            if end - t + 1 <= max_run:
                out[t : end + 1] = True
            t = end + 1
        else:
            t += 1
    return out, m, ratio


def despike(
    features: PoseFeatures,
    columns: tuple[str, ...] = RATE_COLUMNS,
    *,
    half_width: int = 2,
    n_sigma: float = 8.0,
    max_run: int = 2,
) -> tuple[PoseFeatures, DespikeReport]:
    """Features with isolated outliers of ``columns`` replaced by their local median.

    Args:
        features: encoded clip (:func:`~bayes_gpdm.features.pose.encode`).
        columns: names of the columns to treat (default: the root's rates).
        half_width: as :func:`hampel_outliers`.
        n_sigma: as :func:`hampel_outliers`.
        max_run: as :func:`hampel_outliers`.

    Returns:
        ``(treated features, report)``; the features are ``features`` itself (same object,
        values untouched) when nothing is replaced.
    """
    values = features.values
    new = None
    replaced, ratios = {}, {}
    for name in columns:
        c = features.layout.column(name)
        bad, m, ratio = hampel_outliers(
            values[:, c], half_width=half_width, n_sigma=n_sigma, max_run=max_run
        )
        ratios[name] = float(ratio.max()) if ratio.size else 0.0
        if bad.any():
            if new is None:
                new = np.array(values, dtype=np.float64, copy=True)
            new[bad, c] = m[bad]
            replaced[name] = tuple(int(t) for t in np.flatnonzero(bad))
    report = DespikeReport(replaced, ratios)
    if new is None:
        return features, report
    return PoseFeatures(new, features.origin, features.layout), report
