"""Contact metrics of generated motion: foot contact, foot skating and contact-state durations.

Units: metres, seconds, metres per second; world y up, so a point's height is its y coordinate
and its horizontal motion is in (x, z).

Generated motion has no labels, so contact on it is judged from height alone
(:func:`foot_contact_mask`): effector ``e`` is in contact at frame ``t`` when
``y_e(t) - rest_e < height_threshold``. The resting heights ``rest_e`` come from the *training*
clip (for example the labeller's ``rest_percentile``-th percentile of each effector's height, see
:mod:`bayes_gpdm.contacts.labels`), so every generated motion is judged against the same floor.

Foot skating (:func:`foot_skating`) is the ratio common in motion synthesis: a transition
``t -> t+1`` skates for effector ``e`` when ``e`` is in contact at both ``t`` and ``t+1`` and its
horizontal speed ``|(x, z)_e(t+1) - (x, z)_e(t)| / dt`` exceeds ``speed_threshold`` (0.5 m/s).

The foot metrics are vectorised over any leading axes (e.g. ``num_draws``): ``positions`` may be
``(..., num_frames, num_effectors, 3)`` and every per-motion result then carries the leading
``...`` axes. Scalar results of a single motion are returned as Python floats and ints.

State durations (:func:`state_durations`) work on one integer state sequence at a time (runs are
ragged across draws); loop over draws, they are cheap.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import BayesGPDMError

#: The sides an effector name can start with (``left_...``, ``right_...``).
SIDES = ("left", "right")


def _scalar_or_array(x: np.ndarray):
    """A 0-d array as a Python scalar; any other array unchanged."""
    x = np.asarray(x)
    return x.item() if x.ndim == 0 else x


def _check_frame_time(frame_time: float) -> float:
    frame_time = float(frame_time)
    if not (np.isfinite(frame_time) and frame_time > 0):
        raise BayesGPDMError(f"frame_time must be a positive number of seconds, got {frame_time}")
    return frame_time


def foot_contact_mask(
    heights: np.ndarray, *, rest_heights: np.ndarray, height_threshold: float = 0.05
) -> np.ndarray:
    """Height-only foot contact of (generated) motion.

    ``in_contact[..., t, e] = heights[..., t, e] - rest_heights[e] < height_threshold``: a point
    is in contact when it is less than ``height_threshold`` metres above its resting height. A
    point below its resting height (penetrating the floor) is in contact.

    Args:
        heights: world heights (y, metres) ``(..., num_frames, num_effectors)``.
        rest_heights: resting height of each effector (metres) ``(num_effectors,)``, taken from
            the training clip so every generated motion is judged against the same floor.
        height_threshold: contact threshold above the resting height (metres), > 0.

    Returns:
        ``(..., num_frames, num_effectors)`` booleans.

    Raises:
        BayesGPDMError: ``heights`` has fewer than two axes, ``rest_heights`` does not have one
            entry per effector, or the threshold is not positive.
    """
    heights = np.asarray(heights, dtype=float)
    rest_heights = np.asarray(rest_heights, dtype=float)
    if heights.ndim < 2:
        raise BayesGPDMError(
            f"heights must be (..., num_frames, num_effectors), got shape {heights.shape}"
        )
    if rest_heights.shape != heights.shape[-1:]:
        raise BayesGPDMError(
            f"rest_heights must be (num_effectors,) = {heights.shape[-1:]}, "
            f"got {rest_heights.shape}"
        )
    if not height_threshold > 0:
        raise BayesGPDMError(f"height_threshold must be > 0 m, got {height_threshold}")
    return heights - rest_heights < height_threshold


def horizontal_speeds(positions: np.ndarray, frame_time: float) -> np.ndarray:
    """Horizontal speed of each transition by forward differences, in m/s.

    ``v[..., t, e] = |(x, z)[..., t+1, e] - (x, z)[..., t, e]| / frame_time`` for
    ``t = 0 .. num_frames - 2`` (world y up: the horizontal plane is x, z).

    Args:
        positions: world positions (metres) ``(..., num_frames, num_effectors, 3)``.
        frame_time: seconds between frames.

    Returns:
        ``(..., num_frames - 1, num_effectors)`` speeds.
    """
    positions = np.asarray(positions, dtype=float)
    if positions.ndim < 3 or positions.shape[-1] != 3:
        raise BayesGPDMError(
            f"positions must be (..., num_frames, num_effectors, 3), got shape {positions.shape}"
        )
    frame_time = _check_frame_time(frame_time)
    step = np.diff(positions[..., [0, 2]], axis=-3)  # Δ(x, z) between frames t and t+1
    return np.linalg.norm(step, axis=-1) / frame_time


def foot_skating(
    positions: np.ndarray,
    frame_time: float,
    *,
    rest_heights: np.ndarray,
    height_threshold: float = 0.05,
    speed_threshold: float = 0.5,
) -> dict:
    """Foot-skating ratio and horizontal speed in contact of (generated) motion.

    With ``c[t, e]`` the height-only contact of :func:`foot_contact_mask` and
    ``v[t, e] = |Δ(x, z)| / dt`` the horizontal speed of transition ``t -> t+1``
    (:func:`horizontal_speeds`):

    * ``both[t, e] = c[t, e] and c[t+1, e]`` (in contact at both ends of the transition);
    * ``skating[t, e] = both[t, e] and v[t, e] > speed_threshold``;
    * ``skating_ratio[e] = sum_t skating[t, e] / (num_frames - 1)``: skating transitions over
      *all* transitions (not only those in contact);
    * ``any_skating_ratio = sum_t any_e skating[t, e] / (num_frames - 1)``;
    * ``mean_contact_speed[e] = sum_t both[t, e] v[t, e] / contact_transitions[e]`` (m/s), with
      ``contact_transitions[e] = sum_t both[t, e]``; 0 when the count is 0 (never NaN);
    * ``pooled_mean_contact_speed``: the same over all effectors' contact transitions together
      (``sum_{t,e} both v / sum_{t,e} both``), 0 when there are none.

    Args:
        positions: world positions (metres, y up) ``(..., num_frames, num_effectors, 3)``;
            leading axes (e.g. ``num_draws``) are batch axes.
        frame_time: seconds between frames.
        rest_heights: resting height of each effector (metres) ``(num_effectors,)``, from the
            training clip.
        height_threshold: contact threshold above the resting height (metres).
        speed_threshold: horizontal speed above which a transition in contact skates (m/s).

    Returns:
        A dict; shapes for one motion, with the leading batch axes prepended otherwise
        (per-motion scalars are Python numbers for a single motion):

        * ``in_contact``: ``(num_frames, num_effectors)`` booleans;
        * ``skating``: ``(num_frames - 1, num_effectors)`` booleans, per transition;
        * ``speed``: ``(num_frames - 1, num_effectors)`` horizontal speeds (m/s);
        * ``skating_ratio``: ``(num_effectors,)``; ``any_skating_ratio``: scalar;
        * ``mean_contact_speed``: ``(num_effectors,)`` m/s;
        * ``contact_transitions``: ``(num_effectors,)`` ints;
        * ``pooled_mean_contact_speed``: scalar m/s; ``pooled_contact_transitions``: scalar int;
        * ``num_transitions``: ``num_frames - 1``.

    Raises:
        BayesGPDMError: ``positions`` is not ``(..., num_frames >= 2, num_effectors, 3)``, or a
            bad threshold, frame time or ``rest_heights`` shape.

    One foot sliding 1 m along the ground in ten frames of 0.1 s skates on every transition:

    >>> x = np.linspace(0.0, 1.0, 11)
    >>> positions = np.stack([x, np.zeros(11), np.zeros(11)], axis=1)[:, None, :]
    >>> positions.shape  # (num_frames, num_effectors, 3)
    (11, 1, 3)
    >>> out = foot_skating(positions, 0.1, rest_heights=np.zeros(1))
    >>> out["skating_ratio"].tolist(), round(float(out["pooled_mean_contact_speed"]), 6)
    ([1.0], 1.0)
    """
    positions = np.asarray(positions, dtype=float)
    if positions.ndim < 3 or positions.shape[-1] != 3 or positions.shape[-3] < 2:
        raise BayesGPDMError(
            "positions must be (..., num_frames >= 2, num_effectors, 3), "
            f"got shape {positions.shape}"
        )
    if not speed_threshold > 0:
        raise BayesGPDMError(f"speed_threshold must be > 0 m/s, got {speed_threshold}")
    contact = foot_contact_mask(
        positions[..., 1], rest_heights=rest_heights, height_threshold=height_threshold
    )
    speed = horizontal_speeds(positions, frame_time)
    both = contact[..., :-1, :] & contact[..., 1:, :]  # in contact at t and at t+1
    skating = both & (speed > speed_threshold)
    num_transitions = positions.shape[-3] - 1
    count = both.sum(axis=-2)
    speed_sum = np.where(both, speed, 0.0).sum(axis=-2)
    pooled_count = count.sum(axis=-1)
    pooled_sum = speed_sum.sum(axis=-1)
    return {
        "in_contact": contact,
        "skating": skating,
        "speed": speed,
        "skating_ratio": skating.sum(axis=-2) / num_transitions,
        "any_skating_ratio": _scalar_or_array(skating.any(axis=-1).sum(axis=-1) / num_transitions),
        "mean_contact_speed": speed_sum / np.maximum(count, 1),
        "contact_transitions": count,
        "pooled_mean_contact_speed": _scalar_or_array(pooled_sum / np.maximum(pooled_count, 1)),
        "pooled_contact_transitions": _scalar_or_array(pooled_count),
        "num_transitions": num_transitions,
    }


def side_any(values: np.ndarray, effectors: Sequence[str]) -> dict[str, np.ndarray]:
    """Reduce per-effector booleans to sides: a side is true when any of its effectors is.

    ``out[side][...] = any_{e : name_e starts with side + "_"} values[..., e]`` for ``side`` in
    ``left``, ``right``. Effectors whose names start with neither are ignored; a side with no
    effector is left out of the result.

    Args:
        values: ``(..., num_effectors)`` booleans (e.g. ``foot_skating(...)["skating"]`` or
            ``["in_contact"]``).
        effectors: the effector names, in the order of the last axis.

    Returns:
        ``{side: (...) booleans}``.

    Raises:
        BayesGPDMError: the names do not match the last axis, or no name has a side prefix.
    """
    values = np.asarray(values, dtype=bool)
    effectors = tuple(effectors)
    if values.ndim < 1 or values.shape[-1] != len(effectors):
        raise BayesGPDMError(
            f"values have shape {values.shape}; expected a last axis of {len(effectors)} "
            f"effectors {list(effectors)}"
        )
    out = {}
    for side in SIDES:
        cols = [k for k, n in enumerate(effectors) if n.startswith(side + "_")]
        if cols:
            out[side] = values[..., cols].any(axis=-1)
    if not out:
        raise BayesGPDMError(f"no effector name starts with left_ or right_: {list(effectors)}")
    return out


def side_skating_ratio(skating: np.ndarray, effectors: Sequence[str]) -> dict:
    """Skating ratio per side: a side skates on a transition when any of its points skates.

    ``ratio[side] = sum_t any_{e in side} skating[t, e] / (num_frames - 1)``.

    Args:
        skating: per-transition skating booleans ``(..., num_frames - 1, num_effectors)``, the
            ``"skating"`` entry of :func:`foot_skating`.
        effectors: the effector names (``left_...`` / ``right_...``), in column order.

    Returns:
        ``{side: ratio}``, a float per side for one motion, a ``(...)`` array for a batch.
    """
    skating = np.asarray(skating, dtype=bool)
    if skating.ndim < 2 or skating.shape[-2] < 1:
        raise BayesGPDMError(
            f"skating must be (..., num_transitions >= 1, num_effectors), got {skating.shape}"
        )
    return {
        side: _scalar_or_array(m.mean(axis=-1)) for side, m in side_any(skating, effectors).items()
    }


# --- contact-state durations --------------------------------------------------------------------


def _check_states(states: np.ndarray, num_states: int | None = None) -> np.ndarray:
    states = np.asarray(states)
    if states.ndim != 1:
        raise BayesGPDMError(f"states must be (num_frames,), got shape {states.shape}")
    if states.size and not np.issubdtype(states.dtype, np.integer):
        if not np.all(states == np.round(states)):
            raise BayesGPDMError("states must be integer state indices")
    states = states.astype(np.int64)
    if num_states is not None and states.size and (states.min() < 0 or states.max() >= num_states):
        raise BayesGPDMError(f"a state index is outside 0 .. {num_states - 1}")
    return states


def state_runs(states: np.ndarray, *, cyclic: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Run-length encoding of a state sequence: the state and the length (frames) of each run.

    With ``cyclic`` (a looping sequence) a run that crosses the end into the start is one run:
    when there are at least two runs and the first and last have the same state, the last run's
    length is added to the first and the last is dropped. A sequence of a single state is one run
    of ``num_frames`` frames either way.

    Args:
        states: ``(num_frames,)`` integer states.
        cyclic: treat the sequence as a loop.

    Returns:
        ``(values, lengths)``, both ``(num_runs,)`` ints, in order of their start frames (the
        merged run of a cyclic sequence comes first). Empty for an empty sequence.
    """
    states = _check_states(states)
    if states.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    starts = np.concatenate([[0], np.flatnonzero(np.diff(states)) + 1])
    lengths = np.diff(np.concatenate([starts, [states.size]]))
    values = states[starts]
    if cyclic and values.size > 1 and values[0] == values[-1]:
        lengths = np.concatenate([[lengths[0] + lengths[-1]], lengths[1:-1]])
        values = values[:-1]
    return values, lengths


def state_durations(
    states: np.ndarray, frame_time: float, num_states: int, *, cyclic: bool = False
) -> dict[int, np.ndarray]:
    """Durations (seconds) of the runs of each contact state.

    A run is a maximal stretch of consecutive frames with the same state; its duration is
    ``length_in_frames * frame_time`` (a run of one frame lasts one frame time). With ``cyclic``
    a run crossing the end into the start counts once (see :func:`state_runs`).

    Args:
        states: ``(num_frames,)`` integer states in ``0 .. num_states - 1``.
        frame_time: seconds between frames.
        num_states: size of the state alphabet; every state gets an entry.
        cyclic: treat the sequence as a loop.

    Returns:
        ``{state: (num_runs_of_state,) float array of durations in seconds}``, for every state
        ``0 .. num_states - 1``; states that never occur get an empty array.
    """
    frame_time = _check_frame_time(frame_time)
    states = _check_states(states, num_states)
    values, lengths = state_runs(states, cyclic=cyclic)
    return {k: lengths[values == k] * frame_time for k in range(int(num_states))}


def duration_summary(durations: np.ndarray) -> dict:
    """Summary statistics of a set of run durations (seconds).

    ``count`` (int), ``mean``, ``std`` (population standard deviation, ``ddof = 0``),
    ``median``, ``p05`` and ``p95`` (5th and 95th percentiles, linear interpolation) and ``max``,
    all in the units of ``durations`` (seconds). With no durations, ``count`` is 0 and every other
    value is 0.0 (never NaN): weight by ``count`` when pooling summaries over draws.

    Args:
        durations: ``(num_runs,)`` durations, e.g. one entry of :func:`state_durations`.

    Returns:
        A dict with the keys above; values are Python numbers.
    """
    d = np.asarray(durations, dtype=float).ravel()
    if d.size == 0:
        return {"count": 0, **dict.fromkeys(("mean", "std", "median", "p05", "p95", "max"), 0.0)}
    p05, median, p95 = np.percentile(d, [5.0, 50.0, 95.0])
    return {
        "count": int(d.size),
        "mean": float(d.mean()),
        "std": float(d.std()),
        "median": float(median),
        "p05": float(p05),
        "p95": float(p95),
        "max": float(d.max()),
    }


def longest_run(states: np.ndarray, state: int, frame_time: float, *, cyclic: bool = False):
    """Duration (seconds) of the longest run of ``state``; 0.0 when the state never occurs.

    ``max_r length_r * frame_time`` over the runs ``r`` of ``state`` (:func:`state_runs`), e.g.
    the pause between pushes. With ``cyclic`` a run crossing the end into the start counts once.

    Args:
        states: ``(num_frames,)`` integer states.
        state: the state index.
        frame_time: seconds between frames.
        cyclic: treat the sequence as a loop.

    Returns:
        Seconds, a float.
    """
    frame_time = _check_frame_time(frame_time)
    values, lengths = state_runs(states, cyclic=cyclic)
    runs = lengths[values == state]
    return float(runs.max() * frame_time) if runs.size else 0.0
