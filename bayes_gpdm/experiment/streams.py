"""Named random streams: every seed and PRNG key of a run derived from one seed and a name.

A stream is ``(name, *index)``. Its numpy entropy is ``[seed, STREAMS[name], *index]`` (a
:class:`numpy.random.SeedSequence`), its JAX key ``fold_in(key(seed), STREAMS[name])`` folded
with each index. Stream numbers are fixed here, once, so adding a stream never moves another and
the numbers of a seed stay reproducible across versions.

Samplers append their own ensemble index ``k`` to a stream's entropy
(:func:`bayes_gpdm.inference.ensemble.sample_hyperparameters`), so the ensembles of one stream
are ``[seed, id, *index, k]``.

NumPy pads entropy with zeros (``SeedSequence([s, 6])`` equals ``SeedSequence([s, 6, 0])``), so
two streams collide when their entropies agree after dropping trailing zeros; give each name one
index arity and they cannot (:func:`canonical_entropy` is what the collision test compares).

>>> streams = Streams(7)
>>> streams.entropy("draws/switched")
[7, 6]
>>> again = Streams(7).rng("draws/unswitched").random()
>>> float(streams.rng("draws/unswitched").random()) == float(again)
True
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import jax
import numpy as np

from ..errors import BayesGPDMError

#: Stream name -> its fixed number. The first seven are the experiment's (their numbers are
#: those of earlier versions, so a seed gives the numbers it gave); the rest the benchmarks'.
STREAMS: dict[str, int] = {
    "emcee/unswitched": 0,  # hyperparameter posterior of the unswitched model (+ ensemble)
    "emcee/switched": 1,  # ... of the switched model (+ ensemble; per-state θ is one run)
    "emcee/classifier": 2,  # the classifier's hyperparameter posterior (+ ensemble)
    "predictive": 3,  # JAX key of the stochastic simulations (folded with the draw index)
    "draws/classifier": 4,  # which classifier draws enter the predictive
    "draws/unswitched": 5,  # which θ draws enter the predictive, unswitched
    "draws/switched": 6,  # ... switched
    "bench/sbc": 7,  # simulation-based calibration (+ model, + replicate)
    "bench/simulated": 8,  # simulated-data calibration (+ model, + replicate)
    "bench/heldout": 9,  # held-out predictive of the benchmarks (+ model; JAX keys + horizon)
    "bench/speed": 10,  # sampler speed benchmark (+ size, + repeat)
    "bench/sbc/emcee": 11,  # posteriors of the SBC replicates (+ model, + replicate, + ensemble)
    "bench/simulated/emcee": 12,  # ... of the simulated-data replicates (same indices)
    "report/corner": 13,  # which draws the report's pair (corner) plot scatters
    "predictive/functions": 14,  # JAX key of the function draws without process noise
    "loo/unswitched": 15,  # exact LOO refits of the unswitched model (+ point, + ensemble)
    "loo/switched": 16,  # ... of the switched model
    "bench/simulation": 17,  # JAX key of the simulation speed benchmark
    "loo-importance/unswitched": 18,  # proposal draws of the importance-sampled LOO refits
    "loo-importance/switched": 19,  # ... of the switched model
    "states": 20,  # the learned-states sampler of report --states (its chains spawn from it)
    # the third model of report --states, the switched model on the learned states' labels:
    # its streams as the switched model's
    "emcee/learned": 21,
    "draws/learned": 22,
    "emcee/learned/classifier": 23,
    "draws/learned/classifier": 24,
    "loo/learned": 25,
    "loo-importance/learned": 26,
    "arhmm": 27,  # the EM restarts of the AR-HMM baseline beside the learned states
}


def classifier_stream(model: str, kind: str) -> str:
    """The stream of a model's classifier: ``kind`` (``emcee``, ``draws``) + ``/classifier``
    for the switched model (the names of earlier versions), ``kind/model/classifier`` for the
    others.

    >>> classifier_stream("switched", "emcee"), classifier_stream("learned", "draws")
    ('emcee/classifier', 'draws/learned/classifier')
    """
    return f"{kind}/classifier" if model == "switched" else f"{kind}/{model}/classifier"


def canonical_entropy(entropy: Sequence[int]) -> tuple[int, ...]:
    """The entropy as NumPy uses it: trailing zeros do not change a :class:`SeedSequence`."""
    e = list(entropy)
    while len(e) > 1 and e[-1] == 0:
        e.pop()
    return tuple(e)


@dataclass(frozen=True)
class Streams:
    """Every random stream of a run, from the user's ``seed``."""

    seed: int

    def entropy(self, name: str, *index: int) -> list[int]:
        """``[seed, STREAMS[name], *index]``."""
        if name not in STREAMS:
            raise BayesGPDMError(f"unknown random stream {name!r}; known: {sorted(STREAMS)}")
        return [int(self.seed), STREAMS[name], *(int(i) for i in index)]

    def rng(self, name: str, *index: int) -> np.random.Generator:
        """A NumPy generator of the stream."""
        return np.random.default_rng(self.entropy(name, *index))

    def key(self, name: str, *index: int) -> jax.Array:
        """A JAX key of the stream: ``fold_in(key(seed), id)`` folded with each index."""
        _, sid, *rest = self.entropy(name, *index)
        k = jax.random.fold_in(jax.random.key(int(self.seed)), sid)
        for i in rest:
            k = jax.random.fold_in(k, i)
        return k


__all__ = ["STREAMS", "Streams", "canonical_entropy", "classifier_stream"]
