"""Switched GP dynamics: one GP per contact state and a GP classifier choosing the state.

Given latent trajectories and a state per frame, transition ``z_t -> z_{t+1}`` belongs to the
state of its *source* frame ``s_t``; each state's GP is conditioned on its own transitions only,
and the classifier maps ``z`` to ``s`` (Laplace GP classification, see
:mod:`bayes_gpdm.switching.classifier`). Given the labels, the dynamics and the classifier are
independent problems.

Hyperparameters. By default the states share one kernel θ, fitted to all states together,
``max_θ sum_s log p(Z₊^s | Z₋^s, θ) [+ log p(θ)]`` (maximum likelihood, or the posterior mode
given ``priors``), while each state keeps its own training
transitions (so its own predictive). A state seen for a few frames per cycle (double support:
about 10 transitions in the bundled walk) does not pin down four hyperparameters on its own:
independent maximum-likelihood fits then degenerate (an RBF variance driven to zero leaves a
contracting linear map) and mean rollouts collapse to a fixed point. ``share_hyperparameters=
False`` gives the independent per-state fits, the literal reading of the paper.

States with fewer than ``min_transitions`` source frames cannot carry a GP: each such run of
frames takes the state of the frame before it (the one after it at the start of a clip), and
the state is left out of the model's alphabet (:attr:`SwitchedDynamics.dropped`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from ..dynamics.gp import DEFAULT_JITTER, condition, log_marginal_likelihood
from ..dynamics.kernels import gpdm_kernel
from ..dynamics.model import (
    DynamicsModel,
    best_fit,
    fit_dynamics,
    initial_gpdm_theta,
    map_starts,
    prior_log_density,
)
from ..errors import BayesGPDMError
from ..optim.fit import fit_hyperparameters
from .classifier import GPClassifier, fit_classifier


@dataclass(frozen=True)
class SwitchedDynamics:
    """A fitted switched GPDM; the unswitched model is the case of one state
    (:func:`single_state`).

    Attributes:
        alphabet: names of the states the model uses (index = model state).
        models: one :class:`DynamicsModel` per model state.
        classifier: maps latent points to model states (``None`` with one state).
        dropped: state names of the labels too rare to model.
        train_accuracy: classifier accuracy on the training frames.
        transitions: the training transitions ``(X_s, Y_s)`` of each model state.
        frame_states: the model state of every frame, one array per segment (rare states
            absorbed).
    """

    alphabet: tuple[str, ...]
    models: tuple[DynamicsModel, ...]
    classifier: GPClassifier
    dropped: tuple[str, ...]
    train_accuracy: float
    transitions: tuple[tuple[np.ndarray, np.ndarray], ...] = ()
    frame_states: tuple[np.ndarray, ...] = ()

    @property
    def num_states(self) -> int:
        return len(self.alphabet)

    @property
    def posteriors(self):
        return tuple(m.posterior for m in self.models)

    @property
    def log_likelihood(self) -> float:
        """``Σ_s log p(Z₊^s | Z₋^s, θ_s)`` at the fitted θ (given the labels, states factorise)."""
        return float(sum(m.log_likelihood for m in self.models))


def single_state(model: DynamicsModel, X, Y) -> SwitchedDynamics:
    """The unswitched GPDM as the switched one with one state, ``"all"``, and no classifier."""
    return SwitchedDynamics(("all",), (model,), None, (), 1.0, ((np.asarray(X), np.asarray(Y)),))


def absorb_rare(states: list[np.ndarray], keep: set[int]) -> list[np.ndarray]:
    """Relabel frames of states not in ``keep`` with the previous (else next) kept state."""
    out = []
    for s in states:
        s = np.asarray(s).copy()
        for t in range(s.size):
            if s[t] not in keep and t > 0 and s[t - 1] in keep:
                s[t] = s[t - 1]
        for t in range(s.size - 2, -1, -1):
            if s[t] not in keep and s[t + 1] in keep:
                s[t] = s[t + 1]
        if np.any([x not in keep for x in s]):
            raise BayesGPDMError("a clip has no frame in any state with enough transitions")
        out.append(s)
    return out


def state_transitions(
    segments: Sequence[np.ndarray],
    state_segments: Sequence[np.ndarray],
    num_states: int,
    *,
    difference: bool = False,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per state, the transitions ``(X, Y)`` whose source frame is in that state.

    ``X`` and ``Y`` are that state's ``Z₋`` and ``Z₊`` (or differences with
    ``difference=True``); transition ``t`` takes the state ``s_t`` of its source frame.

    >>> import numpy as np
    >>> z = np.arange(12.0).reshape(6, 2)  # z_t = (2t, 2t + 1), t = 0 .. 5
    >>> per_state = state_transitions([z], [np.array([0, 0, 1, 1, 0, 0])], 2)
    >>> [X.shape for X, Y in per_state]  # sources 0, 1, 4 and 2, 3
    [(3, 2), (2, 2)]
    >>> X1, Y1 = per_state[1]
    >>> X1[:, 0].tolist(), Y1[:, 0].tolist()
    ([4.0, 6.0], [6.0, 8.0])
    """
    xs = [[] for _ in range(num_states)]
    ys = [[] for _ in range(num_states)]
    for z, s in zip(segments, state_segments, strict=True):
        z = np.asarray(z, dtype=np.float64)
        s = np.asarray(s)
        if z.shape[0] != s.shape[0]:
            raise BayesGPDMError(f"{z.shape[0]} latent frames but {s.shape[0]} state labels")
        for t in range(z.shape[0] - 1):
            xs[s[t]].append(z[t])
            ys[s[t]].append(z[t + 1] - z[t] if difference else z[t + 1])
    d = np.asarray(segments[0]).shape[1]
    return [
        (np.array(x).reshape(-1, d), np.array(y).reshape(-1, d))
        for x, y in zip(xs, ys, strict=True)
    ]


def neg_joint_log_likelihood(theta, data, jitter):
    """``-sum_s log p(Y_s | X_s, θ)`` for per-state transition sets ``data = ((X_s, Y_s), ...)``."""
    return -sum(log_marginal_likelihood(gpdm_kernel(theta), X, Y, jitter=jitter) for X, Y in data)


def neg_joint_log_posterior(theta, data, jitter, priors):
    """``-(sum_s log p(Y_s | X_s, θ) + log p(θ))``: the shared θ's posterior mode is its minimum."""
    return neg_joint_log_likelihood(theta, data, jitter) - prior_log_density(theta, priors)


def fit_shared(
    per_state,
    *,
    difference: bool,
    method: str,
    theta0: dict | None = None,
    priors=None,
    jitter: float = DEFAULT_JITTER,
    max_iter: int = 2000,
) -> tuple[DynamicsModel, ...]:
    """Per-state GPs with one θ fitted jointly (see the module docstring): by maximum likelihood,
    or at the posterior mode under ``priors`` (one prior per log hyperparameter).
    """
    data = tuple((jnp.asarray(X), jnp.asarray(Y)) for X, Y in per_state)
    X = jnp.concatenate([d[0] for d in data])
    Y = jnp.concatenate([d[1] for d in data])
    if theta0 is not None:
        starts = [theta0]
    elif priors is not None:
        starts = map_starts(X, Y, priors)  # both modes' basins (see there)
    else:
        starts = [initial_gpdm_theta(X, Y)]
    res = best_fit(
        fit_hyperparameters(
            neg_joint_log_likelihood if priors is None else neg_joint_log_posterior,
            {k: jnp.asarray(v) for k, v in start.items()},
            args=(data, jitter) if priors is None else (data, jitter, priors),
            method=method,
            max_iter=max_iter,
        )
        for start in starts
    )
    theta = {k: float(v) for k, v in res.theta.items()}
    kernel = gpdm_kernel(res.theta)
    return tuple(
        DynamicsModel(
            theta=theta,
            posterior=condition(kernel, Xs, Ys, jitter=jitter),
            difference=difference,
            log_likelihood=float(log_marginal_likelihood(kernel, Xs, Ys, jitter=jitter)),
            num_transitions=int(Xs.shape[0]),
            converged=bool(res.success),
        )
        for Xs, Ys in data
    )


def fit_switched(
    segments: Sequence[np.ndarray],
    state_segments: Sequence[np.ndarray],
    alphabet: Sequence[str],
    *,
    difference: bool = False,
    method: str = "scg",
    min_transitions: int = 4,
    share_hyperparameters: bool = True,
    theta0: dict | None = None,
    priors=None,
) -> SwitchedDynamics:
    """Fit one GP per state and the state classifier.

    Args:
        segments: latent trajectories, one ``(N_i, latent_dim)`` per clip (with the first frame
            appended for cyclic clips, see :func:`~bayes_gpdm.dynamics.model.close_cycles`).
        state_segments: the state index of every frame, ``(N_i,)`` per clip, into ``alphabet``.
        alphabet: state names.
        difference: GP targets are differences.
        method: hyperparameter optimiser, ``"scg"`` or ``"lbfgs"``.
        min_transitions: fewest source frames a state needs for its own GP.
        share_hyperparameters: one θ for all states (default) or one per state.
        theta0: starting hyperparameters of every fit, e.g. the unswitched model's optimum
            (per-state likelihoods of a few frames have a broad local optimum that explains
            everything as noise; starting from the pooled fit avoids it). Default: data-driven.
        priors: ``None`` (maximum likelihood), or priors of the log hyperparameters for the
            posterior mode: one set for the shared θ, or, with ``share_hyperparameters=False``,
            a callable ``(X_s, Y_s) -> priors`` giving each state's from its transitions.
    """
    alphabet = tuple(alphabet)
    counts = np.zeros(len(alphabet), dtype=int)
    for s in state_segments:
        counts += np.bincount(np.asarray(s)[:-1], minlength=len(alphabet))
    keep = {i for i in range(len(alphabet)) if counts[i] >= min_transitions}
    if not keep:
        raise BayesGPDMError(
            f"no state has {min_transitions} transitions or more (counts: "
            f"{dict(zip(alphabet, counts.tolist(), strict=True))}); the clip is too short to fit"
        )
    state_segments = absorb_rare(state_segments, keep)
    kept = sorted(keep)
    remap = np.full(len(alphabet), -1)
    remap[kept] = np.arange(len(kept))
    model_states = [remap[s] for s in state_segments]
    per_state = state_transitions(segments, model_states, len(kept), difference=difference)
    if share_hyperparameters:
        if callable(priors):
            raise BayesGPDMError("a shared θ takes one set of priors, not a callable")
        models = fit_shared(
            per_state, difference=difference, method=method, theta0=theta0, priors=priors
        )
    else:
        models = tuple(
            fit_dynamics(
                X,
                Y,
                difference=difference,
                method=method,
                theta0=theta0,
                priors=priors(X, Y) if callable(priors) else priors,
            )
            for X, Y in per_state
        )
    Z = np.concatenate([np.asarray(z) for z in segments])
    S = np.concatenate(model_states)
    clf = fit_classifier(Z, S, len(kept))
    acc = float(np.mean(clf.predict_state(Z) == S))
    return SwitchedDynamics(
        alphabet=tuple(alphabet[i] for i in kept),
        models=models,
        classifier=clf,
        dropped=tuple(alphabet[i] for i in range(len(alphabet)) if i not in keep and counts[i]),
        train_accuracy=acc,
        transitions=tuple((np.asarray(X), np.asarray(Y)) for X, Y in per_state),
        frame_states=tuple(np.asarray(s) for s in model_states),
    )
