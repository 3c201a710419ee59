"""Inducing inputs of the FITC dynamics likelihood, and when to use them.

The rule (:func:`inducing_inputs`): **greedy farthest-point selection** over the training
inputs ``X = Z₋``. The first inducing input is the training input nearest the mean of ``X``;
each next one is the training input farthest (Euclidean) from all chosen so far, ties to the
lowest index. The ``M`` chosen rows of ``X`` cover the latent trajectories evenly (a
2-approximation of the ``M``-centre problem, Gonzalez 1985), never repeat a point (no
duplicated rows, so ``K_UU`` stays as well conditioned as the data allow), and are a
deterministic function of ``X`` alone: no random seed, and computed once, before sampling, from
the fixed latents, so the sampled target ``p(θ | Z)`` does not move with θ or with the chain.

When (:func:`resolve_inducing`): ``"auto"`` uses FITC with :data:`AUTO_INDUCING` inducing
inputs for a transition set of more than :data:`FITC_THRESHOLD` transitions and the exact GP
otherwise; an integer ``M`` asks for FITC with ``M`` inducing inputs wherever a set has more
than ``M`` transitions (with ``M ≥ N`` FITC would be the exact GP, so the exact solver is used);
``None`` (or ``0``) is the exact GP everywhere.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import BayesGPDMError

#: Transition sets larger than this use FITC under ``inducing="auto"``. The exact Cholesky is
#: ``O(N³)`` per evaluation, FITC ``O(N M²)``: measured on 2 shared cores, one batch of 32
#: walkers took 52 ms exact and 24 ms FITC (M = 64) on the six walks (N = 229), and 140-200 ms
#: FITC on all bundled clips (N = 1806), where the exact solver would be ``(1806/229)³ ≈ 490``
#: times the six walks' cost. Every bundled single clip stays exact.
FITC_THRESHOLD = 1000
#: Inducing inputs of ``inducing="auto"`` (the issue's ``M = 64``).
AUTO_INDUCING = 64


def inducing_inputs(X: np.ndarray, num_inducing: int) -> np.ndarray:
    """``num_inducing`` rows of ``X`` by greedy farthest-point selection (module docstring).

    Args:
        X: training inputs ``(num_transitions, latent_dim)``.
        num_inducing: ``M ≥ 1``; ``M ≥ N`` returns every row of ``X`` (in selection order).

    Returns:
        ``U``, ``(min(M, N), latent_dim)``, float64 rows of ``X``.

    >>> X = np.array([[0.0, 0.0], [1.0, 0.0], [0.1, 0.0], [5.0, 0.0]])
    >>> inducing_inputs(X, 3).tolist()  # nearest the mean (1.525, 0) first, then farthest
    [[1.0, 0.0], [5.0, 0.0], [0.0, 0.0]]
    """
    X = np.atleast_2d(np.asarray(X, dtype=np.float64))
    if num_inducing < 1:
        raise BayesGPDMError(f"num_inducing must be >= 1, got {num_inducing}")
    n = X.shape[0]
    m = min(int(num_inducing), n)
    chosen = np.empty(m, dtype=np.intp)
    chosen[0] = int(np.argmin(np.sum((X - X.mean(axis=0)) ** 2, axis=1)))
    dist = np.sum((X - X[chosen[0]]) ** 2, axis=1)  # squared distance to the chosen set
    for i in range(1, m):
        chosen[i] = int(np.argmax(dist))  # first index among ties
        dist = np.minimum(dist, np.sum((X - X[chosen[i]]) ** 2, axis=1))
    return X[chosen].copy()


def resolve_inducing(sizes: Sequence[int], inducing: int | str | None) -> tuple[int | None, ...]:
    """Inducing inputs per transition set: ``M`` (FITC) or ``None`` (exact), by the module's rule.

    Args:
        sizes: transitions of each set.
        inducing: ``"auto"``, an integer ``M ≥ 1``, or ``None`` / ``0`` (exact).

    >>> resolve_inducing([229, 1806], "auto")
    (None, 64)
    >>> resolve_inducing([229, 40], 64)
    (64, None)
    """
    if inducing is None or (not isinstance(inducing, str) and int(inducing) == 0):
        return tuple(None for _ in sizes)
    if isinstance(inducing, str):
        if inducing != "auto":
            raise BayesGPDMError(f"inducing must be 'auto', an integer or None; got {inducing!r}")
        return tuple(AUTO_INDUCING if n > FITC_THRESHOLD else None for n in sizes)
    m = int(inducing)
    if m < 0:
        raise BayesGPDMError(f"inducing must be >= 0, got {m}")
    return tuple(m if n > m else None for n in sizes)


def inducing_sets(
    data: Sequence[tuple[np.ndarray, np.ndarray]], inducing: int | str | None
) -> tuple[np.ndarray | None, ...] | None:
    """``U_s`` per transition set ``(X_s, Y_s)`` (``None``: exact), or ``None`` if all exact."""
    ms = resolve_inducing([int(np.shape(X)[0]) for X, _ in data], inducing)
    if all(m is None for m in ms):
        return None
    return tuple(
        None if m is None else inducing_inputs(np.asarray(X), m)
        for m, (X, _) in zip(ms, data, strict=True)
    )


__all__ = [
    "AUTO_INDUCING",
    "FITC_THRESHOLD",
    "inducing_inputs",
    "inducing_sets",
    "resolve_inducing",
]
