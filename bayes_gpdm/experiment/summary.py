"""Stage 5, summarise: every number of the experiment as one JSON-ready document, and one
:class:`arviz.InferenceData` per model.

Schema of the summary (``schema_version`` :data:`SCHEMA_VERSION`; ``summary.json`` of a report
adds ``report`` (preset, seed, package ``version``, the command's ``inputs``, files, wall time),
``overview``, ``figure1``, ``training`` and ``verdict``)::

    schema_version   int
    clip             the training clips' names, joined by ", " (one clip: its name)
    clips            [{name, frames, frame_rate, cyclic, seam_step, max_step, closure}] of each
                     training clip (since schema 4; cyclic as used, the seam's steps and why:
                     closure_record, since schema 5)
    frames           training frames, all clips together; frame_rate: the first clip's
    seed
    heldout_clip     the held-out clips' names, joined by ", ", or None
    heldout_clips    [name] of each held-out clip, in order (since schema 4)
    settings         every field of the PosteriorSettings used, ``fit`` with its contact
                     ``thresholds`` (since schema 3)
    <model>          for each model of the run (MODELS, and with ``settings.states`` LEARNED,
                     the switched model on the learned states' labels, since schema 8):
        diagnostics            summarize(ensemble).to_dict() (R-hat, ESS, τ, acceptance...)
        classifier_diagnostics (switched, when its θ_c is sampled)
        theta_posterior        {name: posterior_summary} (a list, one per state, when per state)
        metrics                {kind: {metric: posterior_summary}}, kind in KINDS; ``diverged``
                               is the fraction of draws that left the training region, and
                               every other metric is over the rest (``num_diverged`` excluded);
                               ``cycle_persistence`` adds ``fraction_stopped``, the share of
                               those draws below WALKING_PERSISTENCE (since schema 7)
        loo                    psis_loo(...) of the LOO pointwise densities; the points of
                               Pareto k > 0.7 computed from p(θ | y_-i) (``refitted``: their
                               indices; ``importance``: those by importance sampling, with
                               ``importance_k`` their k; the rest by MCMC refits);
                               ``calibration``: pit_calibration(...) of the LOO-PIT of the
                               training targets whose k <= 0.7 (``num_points_left_out`` the
                               others; since schema 6); ``clip_order``: the index, among the
                               training transitions in clip order, of each entry of
                               ``per_transition`` (state after state; since schema 9)
        heldout                elpd_heldout(...) + per_draw_mean_per_transition over every
                               held-out transition (with held-out clips), and ``per_clip``
                               {name: the same of that clip's transitions} (since schema 4);
                               ``calibration``: pit_calibration(...) of the held-out next
                               points' probability integral transforms, pooled over their
                               coordinates (coverage of the 50/80/95 % central predictive
                               intervals, KS distance; since schema 6)

With ``settings.states`` (``report --states``), ``learned_states`` holds the learned states'
summary (:meth:`~bayes_gpdm.experiment.states.LearnedStates.summary`: per state its match and
fraction, R-hat and τ, the failed convergence checks (``warnings``, since schema 8), the
agreement with the contact labels, the sweep time, the held-out
density of their posterior, and ``switched_on_learned``, the switched model fitted on their
posterior mode; since schema 7).

A ``posterior_summary`` is ``{mean, sd, median, q05, q95, ...}`` of the finite draws
(:func:`~bayes_gpdm.predictive.feet.posterior_summary`). Readers use :func:`model_section`, which
fails loudly on a missing key instead of reading around it.
"""

from __future__ import annotations

from dataclasses import asdict

import numpy as np

from ..errors import BayesGPDMError
from ..inference import summarize
from ..inference.comparison import elpd_heldout, psis_loo
from ..metrics import WALKING_PERSISTENCE
from ..metrics.calibration import pit_calibration
from ..predictive.feet import posterior_summary
from ..serialize import to_jsonable
from .fit import closure_record
from .predict import ModelPredictive, foot_indices
from .sample import ModelDraws, Posteriors
from .score import ModelScores

#: Version of the summary schema above; bump it with any change of keys. 3: ``settings.fit``
#: keeps its ``thresholds``; a report adds ``report.version`` and ``report.inputs``. 4: training
#: sets of several clips (``clips``, ``heldout_clips``, ``heldout.per_clip``). 5: each clip's seam
#: (``clips[].seam_step``, ``max_step``, ``closure``; a cyclic clip whose seam is a jump is open).
#: 6: ``heldout.calibration`` and ``loo.calibration`` (PIT coverage of the held-out predictive
#: and LOO-PIT of the training targets). 7: ``metrics.<kind>.cycle_persistence.fraction_stopped``
#: and, with ``report --states``, ``learned_states``. 8: with ``report --states``, the third
#: model ``learned`` (the switched model on the learned states' labels) beside the other two.
#: 9: ``loo.clip_order`` (the verdict pairs two models' PSIS-LOO through it).
SCHEMA_VERSION = 9


def theta_summary(draws: dict) -> dict:
    """``{name: posterior_summary}``, a list over states for a per-state leaf."""
    out = {}
    for k, v in draws.items():
        v = np.asarray(v)
        out[k] = (
            posterior_summary(v)
            if v.ndim == 1
            else [posterior_summary(v[:, j]) for j in range(v.shape[1])]
        )
    return out


def fraction_stopped(persistence) -> float | None:
    """The share of the finite cycle persistences below :data:`~bayes_gpdm.metrics.
    WALKING_PERSISTENCE` (rollouts that stop walking); ``None`` without any finite one.
    """
    v = np.asarray(persistence, dtype=np.float64).ravel()
    v = v[np.isfinite(v)]
    return float(np.mean(v < WALKING_PERSISTENCE)) if v.size else None


def metric_summaries(metric_draws: dict, diverged: np.ndarray) -> dict:
    """``{metric: posterior_summary}``; every metric but ``diverged`` is over the draws that did
    not diverge, and says how many were excluded (``num_diverged``, within ``num_missing``);
    ``cycle_persistence`` also its :func:`fraction_stopped`.
    """
    n = int(np.sum(diverged))
    out = {
        k: posterior_summary(v) | ({} if k == "diverged" else {"num_diverged": n})
        for k, v in metric_draws.items()
    }
    if "cycle_persistence" in out:
        out["cycle_persistence"]["fraction_stopped"] = fraction_stopped(
            metric_draws["cycle_persistence"]
        )
    return out


def settings_dict(settings) -> dict:
    """Every field of the :class:`PosteriorSettings` used, nested dataclasses included."""
    return asdict(settings)


def heldout_summary(pointwise: np.ndarray) -> dict:
    """:func:`~bayes_gpdm.inference.comparison.elpd_heldout` of ``(num_draws, n)`` held-out
    densities with the posterior of their per-draw mean per transition.
    """
    res = elpd_heldout(pointwise)
    res.pop("draw_weights", None)  # one weight per draw: in the arrays
    res["per_draw_mean_per_transition"] = posterior_summary(pointwise.mean(axis=1))
    return res


def model_summary(
    draws: ModelDraws,
    pred: ModelPredictive,
    scores: ModelScores,
    heldout_names: list[str] | None = None,
) -> dict:
    """One model's section of the summary (see the module docstring); ``heldout_names`` name
    the held-out clips whose transitions split ``scores.heldout_pointwise``
    (``scores.heldout_sizes``).
    """
    res = {
        "diagnostics": summarize(draws.ensemble).to_dict(),
        "theta_posterior": theta_summary(draws.theta_draws),
        "metrics": {
            kind: metric_summaries(d, pred.diverged[kind]) for kind, d in pred.metric_draws.items()
        },
        "loo": (
            psis_loo(scores.loo_pointwise, num_walkers=draws.ensemble.num_walkers)
            if scores.loo is None
            else scores.loo
        ),
    }
    if draws.spec.clip_order is not None:  # pairs two models' pointwise densities
        res["loo"] = {**res["loo"], "clip_order": [int(i) for i in draws.spec.clip_order]}
    if scores.loo_pit is not None:  # LOO-PIT of the points PSIS handles (k <= 0.7)
        k = np.asarray(res["loo"]["pareto_k"], dtype=np.float64)
        cal = pit_calibration(np.asarray(scores.loo_pit)[k <= 0.7])
        cal["num_points_left_out"] = int(np.sum(k > 0.7))
        res["loo"] = {**res["loo"], "calibration": cal}
    if draws.classifier is not None:
        res["classifier_diagnostics"] = summarize(draws.classifier).to_dict()
    if scores.heldout_pointwise is not None:
        pw = np.asarray(scores.heldout_pointwise)
        res["heldout"] = heldout_summary(pw)
        sizes = scores.heldout_sizes or (pw.shape[1],)
        res["heldout"]["per_clip"] = heldout_by_clip(pw, sizes, heldout_names)
        res["heldout"]["calibration"] = pit_calibration(scores.heldout_pit)
    return res


def heldout_by_clip(pointwise: np.ndarray, sizes, names=None) -> dict:
    """``{clip: heldout_summary}`` of each held-out clip's columns of ``pointwise``
    ``(num_draws, Σ sizes)`` (clip after clip, ``sizes`` transitions each); clips without a
    transition are left out, unnamed clips are ``clip 1``, ``clip 2``...
    """
    names = list(names or [])
    if len(names) != len(sizes):
        names = [f"clip {i + 1}" for i in range(len(sizes))]
    cuts = np.cumsum([0, *sizes])
    return {
        n: heldout_summary(pointwise[:, a:b])
        for n, a, b in zip(names, cuts[:-1], cuts[1:], strict=True)
        if b > a
    }


def heldout_list(heldout) -> list:
    """``None``, one clip or a sequence of clips as a list of clips."""
    if heldout is None:
        return []
    return list(heldout) if isinstance(heldout, list | tuple) else [heldout]


def summarise(post: Posteriors, predictive: dict, scores: dict, heldout=None) -> dict:
    """Stage 5: the JSON-ready summary of the experiment (schema in the module docstring);
    ``heldout``: the held-out clip, or a list of them, whose latents were scored.
    """
    fm = post.fitted
    held = [h.name for h in heldout_list(heldout)]
    s = {
        "schema_version": SCHEMA_VERSION,
        "clip": ", ".join(fm.clip_names),
        "clips": [
            {
                "name": c.name,
                "frames": c.motion.num_frames,
                "frame_rate": c.motion.frame_rate,
                **closure_record(c),
            }
            for c in fm.clips
        ],
        "frames": sum(c.motion.num_frames for c in fm.clips),
        "frame_rate": fm.motion.frame_rate,
        "seed": post.seed,
        "settings": settings_dict(post.settings),
        "heldout_clip": ", ".join(held) if held else None,
        "heldout_clips": held,
    }
    for name, draws in post.models.items():
        s[name] = model_summary(draws, predictive[name], scores[name], held)
    return to_jsonable(s)


def model_section(summary: dict, model: str, *path: str):
    """``summary[model][path...]``, with an error naming the missing key (never a silent gap).

    A value of ``None`` at the end of the path is returned (a metric without a value); a missing
    key, or ``None`` on the way, is an error.
    """
    node, where = summary, []
    for key in (model, *path):
        if not isinstance(node, dict) or key not in node:
            raise BayesGPDMError(
                f"summary has no {'/'.join([*where, key])} (schema {SCHEMA_VERSION})"
            )
        node = node[key]
        where.append(key)
    return node


def _metric_names(metric_draws: dict) -> list[str]:
    """The metric names of the first level (every level has the same)."""
    return list(next(iter(metric_draws.values())))


def _metric_matrix(draws: dict, names: list[str]) -> np.ndarray:
    """``{metric: (num_draws,)}`` as ``(num_draws, len(names))`` float64, in ``names``' order."""
    return np.stack([np.asarray(draws[n], dtype=np.float64) for n in names], axis=-1)


def inference_data(post: Posteriors, name: str, pred: ModelPredictive, scores: ModelScores):
    """Posterior (a ``state`` dim for per-state θ), sample_stats, observed_data, log_likelihood
    and posterior_predictive of one model; ``posterior_predictive["metrics_<level>"]`` holds
    each draw's metrics (``metric`` coordinate; NaN for a diverged draw) at every level.
    """
    import arviz as az

    fm, draws = post.fitted, post.models[name]
    X, Y = draws.spec.pooled
    idata = draws.ensemble.to_inference_data(state_names=draws.spec.state_names)
    feet = foot_indices(fm)
    ii = list(feet.values())
    sim, mean, func = pred.sim, pred.mean, pred.levels["functions"]
    names = _metric_names(pred.metric_draws)
    pp = {
        "latents": sim.latents[None],
        "foot_height": sim.positions[None][..., ii, 1],
        "foot_x": sim.positions[None][..., ii, 0],
        "foot_z": sim.positions[None][..., ii, 2],
        "mean_rollout_latents": mean.latents[None],
        "mean_rollout_foot_height": mean.positions[None][..., ii, 1],
        "function_latents": func.latents[None],
        "function_foot_height": func.positions[None][..., ii, 1],
        **{f"diverged_{k}": v[None] for k, v in pred.diverged.items()},
        # each draw's metrics at every level (NaN where the draw diverged): what a study pools
        **{f"metrics_{k}": _metric_matrix(v, names)[None] for k, v in pred.metric_draws.items()},
    }
    dims = {
        "latents": ["step", "latent"],
        "mean_rollout_latents": ["step", "latent"],
        "function_latents": ["step", "latent"],
        "latents_clip": ["step"],
        **{k: ["step", "foot"] for k in pp if "foot" in k},
        **{f"metrics_{k}": ["metric"] for k in pred.metric_draws},
        "transition_source": ["transition", "latent"],
        "transition_target": ["transition", "latent"],
    }
    idata.extend(
        az.from_dict(
            posterior_predictive=pp,
            observed_data={
                # every training clip's latents, one after another; latents_clip: whose
                "latents": np.concatenate(fm.training_latents, axis=0),
                "latents_clip": np.concatenate(
                    [np.full(len(z), i) for i, z in enumerate(fm.training_latents)]
                ),
                "transition_source": X,
                "transition_target": Y,
            },
            dims=dims,
            coords={"foot": list(feet), "metric": names},
        )
    )
    loo = scores.loo_pointwise
    if loo.shape[:2] == (idata.posterior.sizes["chain"], idata.posterior.sizes["draw"]):
        idata.add_groups(
            log_likelihood={"transition": loo}, dims={"transition": ["transition_index"]}
        )
    return idata


__all__ = [
    "SCHEMA_VERSION",
    "fraction_stopped",
    "inference_data",
    "metric_summaries",
    "model_section",
    "model_summary",
    "heldout_by_clip",
    "heldout_list",
    "heldout_summary",
    "settings_dict",
    "summarise",
    "theta_summary",
]
