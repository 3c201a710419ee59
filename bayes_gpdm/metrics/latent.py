"""Latent-space metrics of dynamics rollouts: does a rollout keep cycling, and near the data?

Both metrics are in latent units (the units of ``z``) or ratios of them. A rollout is a latent
trajectory ``(num_steps, latent_dim)``; a batch of rollouts (e.g. one per posterior draw) is
``(..., num_steps, latent_dim)`` and every result then carries the leading ``...`` axes.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import BayesGPDMError

#: Most elements of the ``latent_dim`` arrays ``(block, num_segments)`` of one block of points
#: against segments in :func:`point_to_segments_distance` together: 8 MiB of float64, so that a
#: block's arrays stay in the cache. Larger blocks are several times slower per pair on CPU: at
#: the five walks' d = 10 and 185 segments, 100,000 points took 0.55-0.65 s in blocks of 128 to
#: 1,024 points and 2.5 s in blocks of 2,048 (a cap of 2^19 elements per coordinate array, the
#: rule before, gave those 2,048); at d = 3, 0.14 s at 1,024 (measured on 2 loaded cores).
_MAX_BLOCK = 1 << 20
#: About how many training frames give :func:`left_training_region` its upper bound on a
#: point's distance to the curve (every ``len // this``-th frame): with all 185 of the five
#: walks' frames the bound cost 1.5 s on 1.2 million points of d = 10, with 32 0.66 s, and
#: the points it leaves undecided stay few (measured on 2 cores).
_BOUND_FRAMES = 32


def _as_points(x, name: str, *, batch: bool) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if (x.ndim < 2 if batch else x.ndim != 2) or x.shape[-2] < 1:
        want = "(..., num_steps >= 1, latent_dim)" if batch else "(num_frames >= 1, latent_dim)"
        raise BayesGPDMError(f"{name} must be {want}, got shape {x.shape}")
    return x


def _as_segments(training) -> list[np.ndarray]:
    """One 2-D array, or a sequence of them, as a list of ``(num_frames_i, latent_dim)``."""
    if hasattr(training, "ndim") and np.ndim(training) == 2:
        training = [training]
    segs = [_as_points(s, f"training segment {i}", batch=False) for i, s in enumerate(training)]
    if not segs:
        raise BayesGPDMError("need at least one training segment")
    if len({s.shape[1] for s in segs}) != 1:
        raise BayesGPDMError(f"training segments differ in latent_dim: {[s.shape for s in segs]}")
    return segs


def _check_latent_dim(rollouts: np.ndarray, segs: list[np.ndarray]) -> None:
    """Rollouts and training clips in the same latent space, or a clear error."""
    if rollouts.shape[-1] != segs[0].shape[1]:
        raise BayesGPDMError(
            f"rollout latent_dim {rollouts.shape[-1]} != training latent_dim {segs[0].shape[1]}"
        )


def latent_amplitude(points: np.ndarray) -> np.ndarray:
    """RMS distance of points to their mean: ``sqrt(tr Cov)`` with the population covariance.

    ``A = sqrt(1/n sum_i ||z_i - z̄||²)`` with ``z̄ = 1/n sum_i z_i``, in latent units.

    Args:
        points: ``(..., n, latent_dim)``.

    Returns:
        ``(...)`` amplitudes (a float for a single set of points).
    """
    points = _as_points(points, "points", batch=True)
    centred = points - points.mean(axis=-2, keepdims=True)
    amp = np.sqrt(np.mean(np.sum(centred**2, axis=-1), axis=-1))
    return amp.item() if amp.ndim == 0 else amp


#: A rollout keeps walking when its :func:`cycle_persistence` is at least this; below it, the
#: motion has died down to a fraction of the training amplitude (a body coming to rest).
WALKING_PERSISTENCE = 0.9


def cycle_persistence(rollout: np.ndarray, training, *, window: int = 200):
    """Latent amplitude at the end of a rollout relative to the training curve's amplitude.

    ``P = A(z_{T-w+1} .. z_T) / A(training)`` with ``A`` the RMS distance to the mean
    (:func:`latent_amplitude`) and ``w = min(window, T)``: a rollout shorter than ``window``
    is judged over all of it. A rollout that collapses to a fixed point scores ≈ 0; one that keeps
    cycling with the training amplitude ≈ 1 (exactly 1 when the window holds a whole number of
    training cycles). The ratio is unitless; it does not check *where* the rollout cycles (see
    :func:`distance_to_training_curve`).

    Args:
        rollout: ``(..., num_steps, latent_dim)`` latent rollout(s).
        training: the training latent curve ``(num_frames, latent_dim)``, or a sequence of clips
            whose frames are pooled.
        window: number of final rollout steps judged, >= 2.

    Returns:
        ``P``, a float (or ``(...)`` array for a batch of rollouts).

    Raises:
        BayesGPDMError: bad shapes, different ``latent_dim``, ``window < 2`` or a training curve
            of zero amplitude.
    """
    rollout = _as_points(rollout, "rollout", batch=True)
    segs = _as_segments(training)
    _check_latent_dim(rollout, segs)
    if int(window) < 2:
        raise BayesGPDMError(f"window must be >= 2 steps, got {window}")
    reference = latent_amplitude(np.concatenate(segs, axis=0))
    if not reference > 0:
        raise BayesGPDMError("the training latent curve has zero amplitude")
    tail = rollout[..., -int(window) :, :]  # the whole rollout when it is shorter than window
    out = np.asarray(latent_amplitude(tail)) / reference
    return out.item() if out.ndim == 0 else out


def _polyline_segments(segs: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Start and end points of the polyline pieces within each clip (never across clips).

    A clip of one frame contributes a degenerate piece from that point to itself.
    """
    starts = [s[:-1] if len(s) > 1 else s for s in segs]
    ends = [s[1:] if len(s) > 1 else s for s in segs]
    return np.concatenate(starts, axis=0), np.concatenate(ends, axis=0)


@jax.jit
def _nearest_squared_distance(points, a, u, inv):
    """``min_segments ||p - a - s u||²`` of each point of a block (one compiled program per
    block and segment shape).
    """
    # one (block, num_segments) array per latent coordinate k: 1.5-2x faster on CPU than one
    # (block, num_segments, latent_dim) array reduced over its short last axis
    rel = [points[:, k, None] - a[None, :, k] for k in range(points.shape[1])]  # p - a
    s = jnp.clip(sum(r * u[None, :, k] for k, r in enumerate(rel)) * inv, 0.0, 1.0)
    gap2 = sum((r - s * u[None, :, k]) ** 2 for k, r in enumerate(rel))  # ||p - (a + s u)||²
    return jnp.min(gap2, axis=-1)


def point_to_segments_distance(
    points: np.ndarray, starts: np.ndarray, ends: np.ndarray
) -> np.ndarray:
    """Euclidean distance from each point to the nearest of a set of line segments.

    For a segment ``a -> b`` with ``u = b - a``, the closest point to ``p`` is
    ``a + s u`` with ``s = clip(((p - a)·u) / ||u||², 0, 1)`` (``s = 0`` when ``a = b``), and
    ``d(p) = min_segments ||p - a - s u||``. Exact (no expansion of squares), in float64, by one
    compiled JAX program over blocks of points of a power-of-two size (the last block padded),
    so that a predictive's 200,000 points take a fraction of a second and the number of
    programs stays small.

    Args:
        points: ``(n, latent_dim)``.
        starts: ``(num_segments, latent_dim)`` segment start points ``a``.
        ends: ``(num_segments, latent_dim)`` segment end points ``b``.

    Returns:
        ``(n,)`` distances, in latent units (``inf`` for a point too far for float64, as a
        diverged trajectory's, or with an infinite coordinate: the overflow is the answer,
        not a warning; ``nan`` for a point with a coordinate that is not a number).
    """
    points = np.asarray(points, dtype=np.float64)
    a = np.asarray(starts, dtype=np.float64)
    u = np.asarray(ends, dtype=np.float64) - a
    uu = np.sum(u * u, axis=-1)  # ||u||², (num_segments,)
    inv = np.divide(1.0, uu, out=np.zeros_like(uu), where=uu > 0)
    n = points.shape[0]
    if n == 0:
        return np.empty(0)
    most = max(1, _MAX_BLOCK // max(1, a.shape[0] * points.shape[1]))
    block = 1 << (min(most, n) - 1).bit_length()  # the power of two >= min(most, n)
    block = block if block <= most else block >> 1
    a, u, inv = jnp.asarray(a), jnp.asarray(u), jnp.asarray(inv)
    out = np.empty(n)
    for i in range(0, n, block):
        part = points[i : i + block]
        if len(part) < block:
            part = np.concatenate([part, np.zeros((block - len(part), points.shape[1]))])
        sq = np.asarray(_nearest_squared_distance(jnp.asarray(part), a, u, inv))
        out[i : i + block] = np.sqrt(sq[: min(block, n - i)])
    out[np.isinf(points).any(axis=1)] = np.inf  # infinitely far from every segment
    out[np.isnan(points).any(axis=1)] = np.nan
    return out


def distance_to_training_curve(rollout: np.ndarray, training_segments: Sequence[np.ndarray]):
    """Distance of rollout points to the training latent polyline(s).

    For each rollout point ``z``, ``d(z) = min ||z - c||`` over the points ``c`` of the piecewise
    linear curve through each training clip's consecutive latent frames; pieces join frames of the
    same clip only, never the last frame of one clip to the first of the next (a one-frame clip is
    a single point). See :func:`point_to_segments_distance` for the exact point-to-segment
    distance. Units: latent units.

    Args:
        rollout: ``(..., num_steps, latent_dim)`` latent rollout(s).
        training_segments: the training clips' latent curves, each ``(num_frames_i, latent_dim)``
            (a single 2-D array is one clip).

    Returns:
        ``{"mean", "max", "median"}`` of ``d`` over the rollout's points (floats, or ``(...)``
        arrays for a batch) and ``"per_point"``, ``(..., num_steps)`` distances.
    """
    rollout = _as_points(rollout, "rollout", batch=True)
    segs = _as_segments(training_segments)
    _check_latent_dim(rollout, segs)
    starts, ends = _polyline_segments(segs)
    flat = rollout.reshape(-1, rollout.shape[-1])
    d = point_to_segments_distance(flat, starts, ends).reshape(rollout.shape[:-1])

    def stat(fn):
        v = fn(d, axis=-1)
        return v.item() if np.ndim(v) == 0 else v

    return {
        "mean": stat(np.mean),
        "max": stat(np.max),
        "median": stat(np.median),
        "per_point": d,
    }


def _nearest_frame_distance(points: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """``(n,)`` distance of each point to its nearest frame, by ``||p||² - 2 p·v + ||v||²``
    (matrix products over blocks of points; centred inputs keep the expansion's rounding at
    ``ε ||p||²``): an upper bound in :func:`left_training_region`, never an answer by itself.
    """
    vv = np.sum(frames * frames, axis=1)
    out = np.empty(len(points))
    block = max(1, (1 << 22) // max(1, len(frames)))
    for i in range(0, len(points), block):
        p = points[i : i + block]
        d2 = np.sum(p * p, axis=1)[:, None] - 2.0 * (p @ frames.T) + vv
        out[i : i + block] = np.sqrt(np.maximum(np.min(d2, axis=1), 0.0))
    return out


def left_training_region(rollouts, training_segments: Sequence[np.ndarray], factor: float):
    """Whether each rollout leaves the region of the training data (a *diverged* trajectory).

    A rollout has left when some point is farther from the training latent curve
    (:func:`distance_to_training_curve`) than ``factor`` times the training amplitude ``A``
    (:func:`latent_amplitude` of the pooled training frames), or when a value is not finite.
    Far from the data the GP mean is its extrapolation (the linear kernel part, with no data to
    correct it), so what such a trajectory decodes to says nothing about the model's fit.

    Args:
        rollouts: ``(..., num_steps, latent_dim)``.
        training_segments: the training clips' latent curves.
        factor: distance threshold in training amplitudes, > 0.

    Returns:
        Booleans ``(...)`` (a bool for one rollout).

    >>> circle = np.stack([np.cos(np.linspace(0, 6.283, 40)), np.sin(np.linspace(0, 6.283, 40))], 1)
    >>> bool(left_training_region(0.9 * circle, circle, 2.0))  # near the curve
    False
    >>> bool(left_training_region(5.0 * circle, circle, 2.0))  # 4 units off; A = 1
    True
    """
    if not factor > 0:
        raise BayesGPDMError(f"factor must be > 0, got {factor}")
    rollouts = _as_points(rollouts, "rollouts", batch=True)
    segs = _as_segments(training_segments)
    _check_latent_dim(rollouts, segs)
    frames = np.concatenate(segs, axis=0)
    limit = factor * latent_amplitude(frames)
    finite = np.isfinite(rollouts).all(axis=(-2, -1))
    safe = np.where(np.isfinite(rollouts), rollouts, 0.0)
    # most points are decided by two bounds on their distance d to the curve, so that only
    # the rest need the exact point-to-segment distance (the same answer, 6-10x faster on a
    # predictive's million points): d <= the distance to the nearest of some training frames
    # (every frame lies on the curve), and d >= ||p - c|| - R, with c the frames' centroid
    # and R the largest ||frame - c|| (the curve lies in that ball, which is convex); a
    # relative margin keeps rounding at the limit out of the bounds' decisions
    centre = frames.mean(axis=0)
    frames_c = frames - centre
    radius = float(np.sqrt(np.max(np.sum(frames_c**2, axis=1))))
    with np.errstate(over="ignore", invalid="ignore"):  # a diverged point: inf, decided below
        flat_c = safe.reshape(-1, safe.shape[-1]) - centre
        lower = np.sqrt(np.sum(flat_c**2, axis=1)) - radius
        sub = frames_c[:: max(1, len(frames) // _BOUND_FRAMES)]
        upper = _nearest_frame_distance(flat_c, sub)
    beyond = (lower > limit * (1 + 1e-9)).reshape(safe.shape[:-1])  # certainly farther
    open_ = ~beyond & ~(upper < limit * (1 - 1e-9)).reshape(beyond.shape)  # neither decides
    open_ &= ~beyond.any(axis=-1, keepdims=True)  # a rollout already known to have left
    if np.any(open_):
        exact = np.zeros(beyond.shape)
        exact[open_] = point_to_segments_distance(safe[open_], *_polyline_segments(segs))
        beyond |= exact > limit
    far = beyond.any(axis=-1)
    out = ~finite | far
    return out.item() if out.ndim == 0 else out
