"""Stage 4, score: pointwise predictive log densities of every model.

* **Leave-one-out** on the training transitions, at every posterior draw: the exact GP
  conditional ``log p(y_i | y_-i, θ)`` of each state's GP
  (:func:`~bayes_gpdm.inference.comparison.loo_pointwise_switched`; one state unswitched), for
  PSIS-LOO.
  Where PSIS fails (Pareto ``k`` above :data:`REFIT_K`), the point's density is averaged over
  the θ posterior without that transition (:func:`refit_loo`): by importance sampling from one
  wide proposal (:mod:`~bayes_gpdm.inference.loo_importance`) where its own ``k`` allows, else
  by sampling that posterior again, as :func:`arviz.reloo` does.
* **Held out**, at the ``num_draws`` predictive draws: the one-step density of each transition
  of one or more held-out clips (each clip's own transitions, none across clips): the mixture
  of the states' GPs weighed by that draw's classifier's predictive probabilities of the source
  point's state (:func:`~bayes_gpdm.inference.comparison.heldout_over_draws`; the state is not
  known on a new take, so it is integrated over, as an HMM's filter does), and the probability
  integral transform of each held-out next point under the mixture over the draws (its
  calibration).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from ..dynamics.inducing import inducing_sets
from ..dynamics.model import stack_transitions
from ..inference.comparison import (
    heldout_over_draws,
    loo_pit,
    loo_pointwise_switched,
    loo_terms_switched,
    pointwise_over_draws,
    psis_loo,
)
from ..inference.ensemble import sample_loo_folds
from ..inference.loo_importance import importance_loo
from ..switching.classifier import state_probabilities
from .sample import (
    MAX_REFITS,
    ModelDraws,
    ModelSpec,
    Posteriors,
    emcee_options,
    model_priors,
)
from .streams import Streams

#: Pareto ``k`` above which PSIS-LOO's estimate of a point is replaced (:func:`refit_loo`)
#: (Vehtari, Gelman & Gabry 2017: above 0.7 the importance-sampling error is large).
REFIT_K = 0.7


@dataclass(frozen=True)
class ModelScores:
    """Pointwise log densities of one model (nats).

    Attributes:
        loo_pointwise: ``(num_chains, num_chain_draws, num_transitions)``, in state-major order.
        heldout_pointwise: ``(num_draws, num_heldout_transitions)``, the held-out clips'
            transitions one clip after another, or ``None``.
        loo: PSIS-LOO (:func:`~bayes_gpdm.inference.comparison.psis_loo`), with the exact refits
            of :func:`refit_loo` when they were asked for; ``None`` with a single draw.
        heldout_sizes: transitions of each held-out clip, in order (they split the columns of
            ``heldout_pointwise``).
        heldout_pit: ``(num_heldout_transitions, latent_dim)`` probability integral transform
            of each held-out next point's coordinate under the posterior predictive
            (:func:`heldout_draws`), or ``None``.
        loo_pit: ``(num_transitions, latent_dim)`` LOO-PIT of each training target's
            coordinate (:func:`~bayes_gpdm.inference.comparison.loo_pit`, PSIS weights), in
            state-major order.
    """

    loo_pointwise: np.ndarray
    heldout_pointwise: np.ndarray | None
    loo: dict | None = None
    heldout_sizes: tuple[int, ...] | None = None
    heldout_pit: np.ndarray | None = None
    loo_pit: np.ndarray | None = None


def heldout_state_probabilities(draws: ModelDraws, Xh: np.ndarray) -> np.ndarray:
    """Each draw's classifier's predictive state probabilities at every held-out source point
    (:func:`~bayes_gpdm.switching.classifier.state_probabilities`), ``(M, n, num_states)``;
    all mass on the one state unswitched.
    """
    M = len(next(iter(draws.theta_draws.values())))
    S = draws.spec.num_states
    if S == 1:
        return np.ones((M, len(Xh), 1))
    Xh = jnp.asarray(Xh, jnp.float64)
    if not draws.batched_classifier:  # one classifier for every draw
        one = np.asarray(_probabilities(draws.classifier_params, Xh))
        return np.broadcast_to(one, (M, *one.shape))
    mapped = jax.lax.map(lambda p: _probabilities(p, Xh), draws.classifier_params, batch_size=16)
    return np.asarray(mapped)


_probabilities = jax.jit(state_probabilities)


def heldout_draws(draws: ModelDraws, Xh, Yh, difference: bool) -> tuple[np.ndarray, np.ndarray]:
    """Held-out one-step log densities ``(num_draws, n)`` and the held-out next points' PIT
    ``(n, d)`` (:func:`~bayes_gpdm.inference.comparison.heldout_over_draws`), each draw's states
    weighed by its classifier's predictive probabilities (:func:`heldout_state_probabilities`).
    """
    probs = heldout_state_probabilities(draws, Xh)
    return heldout_over_draws(
        draws.theta_draws, draws.spec.per_state, Xh, Yh, probs, difference=difference
    )


def without_transition(spec: ModelSpec, i: int):
    """The per-state transitions without transition ``i`` (state-major order), its state ``s``,
    source ``x_i`` and next point ``z_{t+1}``.
    """
    sizes = [len(X) for X, _ in spec.per_state]
    s = int(np.searchsorted(np.cumsum(sizes), i, side="right"))
    j = i - int(np.sum(sizes[:s]))
    X, Y = (np.asarray(a) for a in spec.per_state[s])
    keep = np.arange(len(X)) != j
    per = [(np.asarray(a), np.asarray(b)) for a, b in spec.per_state]
    per[s] = (X[keep], Y[keep])
    return per, s, X[j : j + 1], Y[j : j + 1]


def refit_loo(
    draws: ModelDraws,
    loo: dict,
    difference: bool,
    emcee_kw: dict,
    streams: Streams,
    *,
    k_thresh: float = REFIT_K,
    max_refits: int = MAX_REFITS,
    importance: bool = True,
) -> dict:
    """PSIS-LOO with every point of Pareto ``k > k_thresh`` computed from ``p(θ | y_-i)`` itself.

    For such a transition ``i``, ``elpd_i = log E_{p(θ | y_-i)} p(y_i | y_-i, θ)``, the GP's
    exact one-step density (the leave-one-out conditional of
    :func:`~bayes_gpdm.inference.comparison.loo_pointwise_switched`) averaged over the
    posterior without ``i``, in two ways:

    1. ``importance`` (default): importance sampling from one wide Student-t proposal shared by
       every such point (:func:`~bayes_gpdm.inference.loo_importance.importance_loo`, stream
       ``loo-importance/<model>``), each point with its own Pareto ``k``; used where that ``k``
       is at most :data:`~bayes_gpdm.inference.loo_importance.IMPORTANCE_K` (``importance``
       lists them). Seconds, and with no limit on the number of points.
    2. For the points left (or all, ``importance=False``), at most ``max_refits`` of them (those
       of largest ``k``): sample ``p(θ | y_-i)`` again by emcee (same prior, sampler settings and
       stopping rule; stream ``loo/<model>`` with index ``i``), as :func:`arviz.reloo` does. The
       folds are one emcee run (:func:`~bayes_gpdm.inference.ensemble.sample_loo_folds`: one
       compiled density, every fold's walkers in each call, each fold stopped by the rule),
       started about the full posterior's median.

    ``elpd_loo``, its ``se`` (``√(n var_i elpd_i)``) and ``p_loo`` are recomputed as
    :func:`arviz.reloo` does; ``refitted`` lists every point whose value was replaced (their
    PSIS ``k`` is kept for the record), ``importance`` those done by importance sampling (with
    ``importance_k`` their ``k``), and ``reliable`` then asks that every *other* point's ``k`` is
    at most ``good_k``.
    """
    k = np.asarray(loo["pareto_k"], dtype=np.float64)
    bad = [int(i) for i in np.argsort(-k) if k[i] > k_thresh]
    if not bad:
        return loo | {"refitted": [], "importance": [], "importance_k": []}
    spec = draws.spec
    loo_i = np.array(loo["per_transition"], dtype=np.float64)
    lppd = float(loo["p_loo"]) + float(loo["elpd"])
    data = [(np.asarray(X), np.asarray(Y)) for X, Y in spec.per_state]
    ens = draws.ensemble
    flat = ens.chains.reshape(-1, ens.chains.shape[-1])
    by_is, is_k = [], []
    exact = inducing_sets(data, emcee_kw.get("inducing", "auto")) is None
    if importance and exact:
        res = importance_loo(
            flat,
            ens.unravel,
            data,
            bad,
            priors=model_priors(spec),
            seed=streams.entropy(f"loo-importance/{spec.name}"),
        )
        for i, value, ki, ok in zip(bad, res.elpd, res.pareto_k, res.reliable, strict=True):
            if ok:
                loo_i[i] = float(value)
                by_is.append(i)
                is_k.append(float(ki))
    rest = [i for i in bad if i not in by_is][: max(0, int(max_refits))]
    if rest:
        _mcmc_refits(loo_i, draws, data, rest, flat, emcee_kw, streams)
    done = by_is + rest
    n = loo_i.size
    elpd = float(loo_i.sum())
    others = np.ones(n, dtype=bool)
    others[done] = False
    return loo | {
        "elpd": elpd,
        "se": float(np.sqrt(n * np.var(loo_i))),
        "p_loo": lppd - elpd,
        "per_transition": loo_i,
        "refitted": sorted(done, key=lambda i: -k[i]),
        "importance": by_is,
        "importance_k": is_k,
        "reliable": bool(np.all(k[others] <= float(loo["good_k"]))),
        "max_k": float(k[others].max()) if others.any() else 0.0,
        "num_k_above_0_7": int(np.sum(k[others] > 0.7)),
    }


def _mcmc_refits(loo_i, draws: ModelDraws, data, points, flat, emcee_kw, streams) -> None:
    """``loo_i[i]`` for each of ``points`` from an emcee run on ``p(θ | y_-i)`` (in place)."""
    from scipy.special import logsumexp

    spec, ens = draws.spec, draws.ensemble
    centre = ens.unravel(jnp.asarray(np.median(flat, 0)))
    fits = sample_loo_folds(
        data,
        points,
        seeds=[streams.entropy(f"loo/{spec.name}", i) for i in points],
        theta_centre=centre,
        priors=model_priors(spec),
        **{**emcee_kw, "backend_prefix": f"loo/{spec.name}/"},
    )
    # every fold's draws in one call; log p(y_i | y_-i, θ) whether targets are next points or
    # differences (the shift by x_i has a unit Jacobian)
    folds = [
        {k: np.asarray(v).reshape(-1, *np.shape(v)[2:]) for k, v in f.theta_draws().items()}
        for f in fits
    ]
    sizes = np.cumsum([0] + [len(next(iter(d.values()))) for d in folds])
    lls = pointwise_over_draws(
        loo_pointwise_switched,
        {k: np.concatenate([d[k] for d in folds]) for k in folds[0]},
        data,
        draw_axes=1,
    )
    for g, i in enumerate(points):
        ll = lls[sizes[g] : sizes[g + 1], i]
        loo_i[i] = float(logsumexp(ll) - np.log(ll.size))


def _segments(heldout_latents) -> list[np.ndarray] | None:
    """Held-out latents as a list of clips: ``None``, one ``(num_frames, latent_dim)`` array or
    a sequence of them (an empty sequence is ``None``).
    """
    if heldout_latents is None:
        return None
    if isinstance(heldout_latents, np.ndarray) and heldout_latents.ndim == 2:
        return [heldout_latents]
    segs = [np.asarray(z) for z in heldout_latents]
    return segs or None


def score_model(
    draws: ModelDraws,
    heldout_latents: np.ndarray | list[np.ndarray] | None,
    difference: bool,
    refit: tuple[dict, Streams] | None = None,
    max_refits: int = MAX_REFITS,
):
    """LOO at every posterior draw (exact refits where PSIS fails, when ``refit`` gives the
    emcee options and streams), and the held-out densities at the predictive draws.
    """
    data = [(np.asarray(X), np.asarray(Y)) for X, Y in draws.spec.per_state]
    theta = draws.ensemble.theta_draws()
    # column 0: log p(y_i | y_-i, θ); the rest: standardised LOO residuals (for LOO-PIT)
    terms = np.asarray(pointwise_over_draws(loo_terms_switched, theta, data, draw_axes=2))
    loo_pw = np.ascontiguousarray(terms[..., 0])
    loo = pit = None  # with one draw there is no PSIS (and the summary says so)
    if loo_pw[..., 0].size > 1:
        loo = psis_loo(loo_pw, num_walkers=draws.ensemble.num_walkers)
        pit, _ = loo_pit(loo_pw, terms[..., 1:], reff=loo["reff"])
        if refit is not None:
            loo = refit_loo(draws, loo, difference, *refit, max_refits=max_refits)
    held = sizes = held_pit = None
    segs = _segments(heldout_latents)
    if segs is not None:
        # test targets are next points z_{t+1} whatever the training targets: a difference
        # model predicts z_t + μ(z_t) (scoring differences here was a bug with --difference)
        Xh, Yh = stack_transitions(segs)  # each clip's own transitions
        held, held_pit = heldout_draws(draws, Xh, Yh, difference)
        sizes = tuple(max(len(z) - 1, 0) for z in segs)
    return ModelScores(loo_pw, held, loo, sizes, held_pit, pit)


def score(
    post: Posteriors,
    heldout_latents: np.ndarray | list[np.ndarray] | None = None,
    *,
    refit: bool = True,
    backend_path=None,
    progress: bool = False,
) -> Mapping[str, ModelScores]:
    """Stage 4: every model's pointwise scores (held out when held-out latents are given: one
    clip's array or a list, one per clip);
    ``refit``: exact LOO refits where PSIS fails (emcee chains in ``backend_path``, resumable).
    """
    diff = post.fitted.settings.difference
    how = (emcee_options(post.settings, backend_path, progress), Streams(post.seed))
    return {
        m: score_model(d, heldout_latents, diff, how if refit else None, post.settings.max_refits)
        for m, d in post.models.items()
    }


__all__ = [
    "MAX_REFITS",
    "REFIT_K",
    "ModelScores",
    "heldout_draws",
    "heldout_state_probabilities",
    "refit_loo",
    "without_transition",
    "score",
    "score_model",
]
