"""The Bayesian version of the paper's experiment: posteriors, posterior predictive, comparison.

Pipeline (one clip, its state labels, optionally a held-out clip):

1. the paper's fit (:func:`~bayes_gpdm.compare.fit_models`): latent map f, ML dynamics of both
   models, the classifier, the rare-state absorption;
2. the hyperparameter posteriors with emcee (:mod:`bayes_gpdm.inference.ensemble`): the
   unswitched θ, the switched model's θ (shared by the states, or one per state), and, given the
   labels, the classifier's θ_c (the posterior factorises:
   ``p(θ_dyn, θ_c | Z, s) = p(θ_dyn | Z, s) p(θ_c | Z, s)``, so dynamics and classifier draws are
   paired independently);
3. the posterior predictive (:mod:`bayes_gpdm.predictive`): for ``num_draws`` draws, a mean
   rollout and a function-consistent stochastic simulation of ``num_steps`` steps from the
   clip's first latent point, the same draws count and PRNG keys for both models; decoded to
   world feet, per-time quantile bands, and every metric of
   :func:`~bayes_gpdm.compare.rollout_metrics` per draw, summarised as posteriors;
4. model comparison: held-out one-step log predictive density with its Monte-Carlo error, and
   PSIS-LOO on the exact GP leave-one-out densities of the training transitions;
5. one :class:`arviz.InferenceData` per model (posterior, sample_stats, observed_data,
   log_likelihood, posterior_predictive).

Every number of :attr:`PosteriorComparison.summary` is JSON-ready.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .compare import (
    CompareSettings,
    FittedModels,
    Rollout,
    fit_models,
    heldout_latents,
    rollout_metrics,
)
from .dynamics.model import close_cycles, stack_transitions
from .errors import BayesGPDMError
from .features.pose import PoseFeatures
from .inference import default_priors, sample_gpdm, sample_switched, summarize
from .inference.ensemble import EnsembleResult
from .kinematics.fk import point_index
from .latent.pca import reconstruct
from .motion.motion import ContactLabels, Motion
from .predictive import rollouts_over_draws, transition_set
from .predictive.feet import decode_latents, foot_bands, posterior_summary
from .serialize import to_jsonable
from .switching.classifier import state_logits_mean

MODELS = ("unswitched", "switched")
#: A trajectory has diverged when a latent coordinate is this many training radii from the
#: training centre (the fraction of diverged draws is the ``diverged`` metric's mean).
DIVERGED_FACTOR = 10.0


@dataclass(frozen=True)
class PosteriorSettings:
    """Settings of :func:`posterior_compare` (defaults: a real run; :data:`QUICK` for CI).

    Attributes:
        fit: the paper's settings (latent dimension, optimiser, thresholds...).
        num_draws: posterior draws of the predictive (the issue's M).
        num_steps: rollout length (the paper's 1,000).
        num_ensembles: independent emcee ensembles (R-hat chains).
        max_steps: most emcee steps per ensemble (the τ rule usually stops earlier).
        check_every: emcee steps between τ checks.
        sample_classifier: sample the classifier's hyperparameters (else the ML classifier).
        process_noise: simulations add the GP noise at every step.
        classifier_max_steps: most emcee steps of the classifier posterior.
    """

    fit: CompareSettings = field(default_factory=CompareSettings)
    num_draws: int = 200
    num_steps: int = 1000
    num_ensembles: int = 4
    max_steps: int = 20_000
    check_every: int = 100
    sample_classifier: bool = True
    process_noise: bool = True
    classifier_max_steps: int = 5_000


#: The CI / smoke-test preset: a few minutes on two cores.
QUICK = PosteriorSettings(
    num_draws=40, num_steps=300, max_steps=2_000, check_every=100, classifier_max_steps=1_000
)


@dataclass
class ModelPosterior:
    """One model's posterior, predictive and scores (arrays, for figures and files)."""

    name: str
    ensemble: EnsembleResult | list
    theta_draws: dict[str, np.ndarray]  # (num_draws,) or (num_draws, num_states)
    mean_latents: np.ndarray  # (num_draws, num_steps, latent_dim)
    mean_states: np.ndarray
    sim_latents: np.ndarray
    sim_states: np.ndarray
    mean_positions: np.ndarray  # (num_draws, num_steps, num_points, 3)
    sim_positions: np.ndarray
    median_theta: dict  # posterior median of each log hyperparameter
    median_latents: np.ndarray  # (num_steps, latent_dim): mean rollout at median θ
    median_states: np.ndarray
    median_positions: np.ndarray  # (num_steps, num_points, 3)
    bands: dict
    metric_draws: dict  # {"mean_rollouts" | "simulations": {metric: (num_draws,)}}
    loo_pointwise: np.ndarray  # (num_chains, num_chain_draws, num_transitions)
    heldout_pointwise: np.ndarray | None  # (num_draws, num_heldout_transitions)
    classifier: Any = None
    idata: Any = None
    summary: dict = field(default_factory=dict)


@dataclass
class PosteriorComparison:
    fitted: FittedModels
    settings: PosteriorSettings
    models: dict[str, ModelPosterior]
    summary: dict
    heldout: Motion | None = None


# ------------------------------------------------------------------------------- helpers


def _flat_draws(result: EnsembleResult) -> dict[str, np.ndarray]:
    """All draws of an ensemble run, ``{name: (num_ensembles * num_draws, ...)}``."""
    th = result.theta_draws()
    return {k: np.asarray(v).reshape(-1, *np.shape(v)[2:]) for k, v in th.items()}


def _pick_draws(flat: dict[str, np.ndarray], num: int, rng: np.random.Generator) -> dict:
    """``num`` of the draws (without replacement when there are enough), in draw order."""
    total = len(next(iter(flat.values())))
    idx = np.sort(rng.choice(total, size=num, replace=num > total))
    return {k: v[idx] for k, v in flat.items()}


def _metric_row(metrics: dict) -> dict[str, float]:
    """The scalar metrics of one rollout, flattened to ``name -> float``."""
    row = {
        "foot_skating_ratio": metrics["foot_skating_ratio"],
        "mean_contact_speed_m_s": metrics["mean_contact_speed_m_s"],
        "cycle_persistence": metrics["cycle_persistence"],
        "distance_to_training_curve": metrics["distance_to_training_curve"].get("mean", np.nan),
    }
    for state, s in metrics["contact_durations_s"].items():
        row[f"contact_duration_mean_s.{state}"] = (
            np.nan if s.get("mean") is None else float(s["mean"])
        )
    for state, v in metrics["contact_state_fraction"].items():
        row[f"contact_state_fraction.{state}"] = v
    return {k: float(np.nan if v is None else v) for k, v in row.items()}


def _metrics_over_draws(fm: FittedModels, latents, states, positions, switched) -> dict:
    centre = fm.latents.mean(axis=0)
    radius = float(np.max(np.abs(fm.latents - centre)))
    rows = []
    names = None
    for m in range(latents.shape[0]):
        if not (np.isfinite(latents[m]).all() and np.isfinite(positions[m]).all()):
            rows.append(None)  # overflowed: every metric is missing, and the draw diverged
            continue
        values = np.asarray(reconstruct(fm.latent_map, jnp.asarray(latents[m])))
        ro = Rollout(
            latents[m],
            states[m] if switched else None,
            PoseFeatures(values, fm.features.origin, fm.features.layout),
            positions[m],
        )
        row = _metric_row(rollout_metrics(fm, ro))
        # a trajectory that leaves the training region for good (the linear kernel part
        # extrapolates): its latents exceed DIVERGED_FACTOR x the training amplitude
        row["diverged"] = float(np.max(np.abs(latents[m] - centre)) > DIVERGED_FACTOR * radius)
        rows.append(row)
        names = names or list(row)
    if names is None:
        raise BayesGPDMError("every predictive trajectory overflowed: no metric can be computed")
    nan_row = {k: np.nan for k in names} | {"diverged": 1.0}
    rows = [nan_row if r is None else r for r in rows]
    return {k: np.array([r.get(k, np.nan) for r in rows]) for k in names}


# ------------------------------------------------------------------------------- main


def posterior_compare(
    motion: Motion,
    labels: ContactLabels,
    settings: PosteriorSettings | None = None,
    *,
    seed: int,
    heldout: Motion | None = None,
    backend_path: str | os.PathLike | None = None,
    progress: bool = False,
) -> PosteriorComparison:
    """Fit, sample and compare both models on one clip (see the module docstring).

    Args:
        motion: the training clip.
        labels: its contact states.
        settings: :class:`PosteriorSettings` (default: the real-run defaults).
        seed: seed of every random choice (same seed, same numbers).
        heldout: a clip of the same skeleton for the held-out log predictive density.
        backend_path: HDF5 file for the emcee chains; an interrupted run resumes from it.
        progress: progress bars.
    """
    from .inference.classifier_posterior import (
        classifier_params_for_draws,
        sample_classifier_hyperparameters,
    )
    from .inference.comparison import (
        elpd_heldout,
        heldout_pointwise,
        heldout_pointwise_switched,
        loo_pointwise,
        loo_pointwise_switched,
        pointwise_over_draws,
        psis_loo,
    )

    settings = settings or PosteriorSettings()
    fm = fit_models(motion, labels, settings.fit)
    diff = settings.fit.difference
    segs = close_cycles([fm.latents], fm.cyclic)
    X, Y = stack_transitions(segs, difference=diff)
    sw = fm.switched
    per_state = list(sw.transitions)
    emcee_kw = dict(
        num_ensembles=settings.num_ensembles,
        max_steps=settings.max_steps,
        check_every=settings.check_every,
        progress=progress,
        backend_path=backend_path,
        warn=False,
    )
    rng = np.random.default_rng([seed, 4])
    M, T = settings.num_draws, settings.num_steps
    z0 = fm.latents[0]
    key = jax.random.fold_in(jax.random.key(seed), 3)  # the same key for both models
    Zh = heldout_latents(fm, heldout) if heldout is not None else None
    if Zh is not None:
        Xh, Yh = stack_transitions([Zh], difference=diff)

    # --- hyperparameter posteriors ---
    ens_u = sample_gpdm(
        [(X, Y)],
        seed=[seed, 0],
        priors=default_priors(X, Y),
        backend_prefix="unswitched/",
        **emcee_kw,
    )
    ens_s = _sample_switched(per_state, seed, settings, X, Y, emcee_kw)

    clf_res, clf_params, batched = None, sw.classifier.params, False
    if settings.sample_classifier and sw.num_states > 1:
        Zc = np.asarray(sw.classifier.Z)
        Sc = np.asarray(sw.classifier.states)
        clf_res = sample_classifier_hyperparameters(
            Zc,
            Sc,
            sw.num_states,
            seed=[seed, 2],
            **{
                **emcee_kw,
                "max_steps": settings.classifier_max_steps,
                "backend_prefix": "classifier/",
            },
        )
        clf_params = classifier_params_for_draws(
            Zc, Sc, sw.num_states, _pick_draws(_flat_draws(clf_res), M, rng)
        )
        batched = True

    # --- pick the predictive draws (and the posterior medians) ---
    flat_u = _flat_draws(ens_u)
    th_u = _pick_draws(flat_u, M, np.random.default_rng([seed, 5]))
    if isinstance(ens_s, list):  # one θ_s per state: pick from each state's own posterior
        flat_states = [_flat_draws(r) for r in ens_s]
        picked = [
            _pick_draws(f, M, np.random.default_rng([seed, 6, s]))
            for s, f in enumerate(flat_states)
        ]
        th_s = {k: np.stack([p[k] for p in picked], axis=1) for k in picked[0]}
        # each state's own posterior median, as one (1, num_states) draw
        median_s = {k: np.stack([np.median(f[k]) for f in flat_states])[None] for k in th_s}
    else:
        flat_s = _flat_draws(ens_s)
        th_s = _pick_draws(flat_s, M, np.random.default_rng([seed, 6]))
        median_s = flat_s

    data = {"unswitched": transition_set([(X, Y)]), "switched": transition_set(per_state)}
    medians_from = {"unswitched": flat_u, "switched": median_s}
    thetas = {"unswitched": th_u, "switched": th_s}
    clf_kw = {
        "unswitched": {},
        "switched": dict(
            classify=state_logits_mean, classifier_params=clf_params, batched_classifier=batched
        ),
    }
    idx_feet = {e: point_index(fm.features.layout.skeleton, e) for e in fm.effectors}
    layout, origin = fm.features.layout, fm.features.origin

    out: dict[str, ModelPosterior] = {}
    for name in MODELS:
        common = dict(difference=diff, progress=progress, **clf_kw[name])
        mean = rollouts_over_draws(
            thetas[name], data[name], z0, T, kind="mean", desc=f"{name} mean rollouts", **common
        )
        sim = rollouts_over_draws(
            thetas[name],
            data[name],
            z0,
            T,
            kind="simulate",
            key=key,
            process_noise=settings.process_noise,
            desc=f"{name} simulations",
            **common,
        )
        mpos = decode_latents(fm.latent_map, layout, origin, mean.latents)
        # the representative rollout (animation, BVH): the mean rollout at the posterior
        # median of θ, with the ML classifier
        med_kw = dict(common, classifier_params=sw.classifier.params, batched_classifier=False)
        if name == "unswitched":
            med_kw = common
        med = rollouts_over_draws(
            {k: np.median(v, axis=0)[None] for k, v in medians_from[name].items()},
            data[name],
            z0,
            T,
            kind="mean",
            **{**med_kw, "progress": False},
        )
        med_pos = decode_latents(fm.latent_map, layout, origin, med.latents)
        spos = decode_latents(fm.latent_map, layout, origin, sim.latents)
        switched = name == "switched"
        metric_draws = {
            "mean_rollouts": _metrics_over_draws(fm, mean.latents, mean.states, mpos, switched),
            "simulations": _metrics_over_draws(fm, sim.latents, sim.states, spos, switched),
        }
        # pointwise log-likelihoods: LOO on all posterior draws, held out on the M draws
        ens = ens_u if name == "unswitched" else ens_s
        if name == "unswitched":
            loo = pointwise_over_draws(loo_pointwise, ens_u.theta_draws(), X, Y)
        else:
            loo = _switched_loo(ens_s, per_state, loo_pointwise_switched, pointwise_over_draws)
        held = None
        if Zh is not None:
            if name == "unswitched":
                held = pointwise_over_draws(heldout_pointwise, th_u, X, Y, Xh, Yh, difference=diff)
            else:
                held = _switched_heldout(
                    th_s,
                    per_state,
                    Xh,
                    Yh,
                    clf_params,
                    batched,
                    diff,
                    heldout_pointwise_switched,
                )
        out[name] = ModelPosterior(
            name=name,
            ensemble=ens,
            theta_draws={k: np.asarray(v) for k, v in thetas[name].items()},
            mean_latents=mean.latents,
            mean_states=mean.states,
            sim_latents=sim.latents,
            sim_states=sim.states,
            mean_positions=mpos,
            sim_positions=spos,
            median_theta={k: np.median(v, axis=0).tolist() for k, v in medians_from[name].items()},
            median_latents=med.latents[0],
            median_states=med.states[0],
            median_positions=med_pos[0],
            bands={
                "mean_rollouts": foot_bands(mpos, idx_feet),
                "simulations": foot_bands(spos, idx_feet),
            },
            metric_draws=metric_draws,
            loo_pointwise=np.asarray(loo),
            heldout_pointwise=None if held is None else np.asarray(held),
            classifier=clf_res if switched else None,
        )

    summary = to_jsonable(_summary(fm, settings, out, heldout, seed, elpd_heldout, psis_loo))
    for name, mp in out.items():
        mp.summary = summary[name]
        mp.idata = _inference_data(fm, mp, X, Y, idx_feet)
    return PosteriorComparison(fm, settings, out, summary, heldout)


def _sample_switched(per_state, seed, settings, X, Y, emcee_kw):
    kw = dict(emcee_kw)
    if settings.fit.share_hyperparameters:
        return sample_switched(
            per_state,
            seed=[seed, 1],
            share_hyperparameters=True,
            priors=default_priors(X, Y),
            backend_prefix="switched/",
            **kw,
        )
    # one θ per state: each state's prior is centred on its own transitions
    return sample_switched(
        per_state,
        seed=[seed, 1],
        share_hyperparameters=False,
        priors=[default_priors(Xs, Ys) for Xs, Ys in per_state],
        **kw,
    )


def _switched_loo(ens_s, per_state, loo_sw, over_draws):
    data = [(np.asarray(Xs), np.asarray(Ys)) for Xs, Ys in per_state]
    if isinstance(ens_s, list):
        # one θ_s per state, sampled independently: transition i of state s depends on θ_s only
        parts = [
            np.asarray(over_draws(loo_sw, r.theta_draws(), [pair]))
            for r, pair in zip(ens_s, data, strict=True)
        ]
        D = min(p.shape[1] for p in parts)
        return np.concatenate([p[:, :D] for p in parts], axis=-1)
    return np.asarray(over_draws(loo_sw, ens_s.theta_draws(), data))


def _switched_heldout(th_s, per_state, Xh, Yh, clf_params, batched, diff, held_sw):
    """Held-out log densities per draw; each source's state from that draw's classifier."""
    logits = jax.vmap(state_logits_mean, in_axes=(None, 0))  # (params, (n, d)) -> (n, S)
    if batched:  # one classifier per draw
        logits = jax.vmap(logits, in_axes=(0, None))
    states = np.asarray(jnp.argmax(logits(clf_params, jnp.asarray(Xh)), axis=-1))
    num_draws = len(next(iter(th_s.values())))
    states = np.broadcast_to(states, (num_draws, len(Xh)))
    data = [(jnp.asarray(Xs), jnp.asarray(Ys)) for Xs, Ys in per_state]
    rows = []
    for m in range(states.shape[0]):
        th = {k: jnp.asarray(v[m]) for k, v in th_s.items()}
        rows.append(
            np.asarray(
                held_sw(
                    th,
                    data,
                    jnp.asarray(Xh),
                    jnp.asarray(Yh),
                    jnp.asarray(states[m]),
                    difference=diff,
                )
            )
        )
    return np.stack(rows)


def _summary(fm, settings, out, heldout, seed, elpd_heldout, psis_loo) -> dict:
    s = {
        "clip": fm.motion.name,
        "frames": fm.motion.num_frames,
        "frame_rate": fm.motion.frame_rate,
        "seed": seed,
        "settings": _settings_dict(settings),
        "heldout_clip": None if heldout is None else heldout.name,
    }
    for name, mp in out.items():
        ens = mp.ensemble
        diag = (
            [summarize(r).to_dict() for r in ens]
            if isinstance(ens, list)
            else summarize(ens).to_dict()
        )
        res = {
            "diagnostics": diag,
            "theta_posterior": _theta_summary(mp.theta_draws),
            "metrics": {
                kind: {k: posterior_summary(v) for k, v in d.items()}
                for kind, d in mp.metric_draws.items()
            },
            "loo": psis_loo(mp.loo_pointwise),
        }
        if mp.classifier is not None:
            res["classifier_diagnostics"] = summarize(mp.classifier).to_dict()
        if mp.heldout_pointwise is not None:
            res["heldout"] = elpd_heldout(mp.heldout_pointwise)
            res["heldout"].pop("draw_weights", None)  # one weight per draw: in the arrays
            res["heldout"]["per_draw_mean_per_transition"] = posterior_summary(
                mp.heldout_pointwise.mean(axis=1)
            )
        s[name] = res
    return s


def _theta_summary(draws: dict) -> dict:
    out = {}
    for k, v in draws.items():
        v = np.asarray(v)
        if v.ndim == 1:
            out[k] = posterior_summary(v)
        else:
            out[k] = [posterior_summary(v[:, j]) for j in range(v.shape[1])]
    return out


def _settings_dict(settings: PosteriorSettings) -> dict:
    d = asdict(settings)
    d["fit"].pop("thresholds", None)
    return d


def _inference_data(fm, mp: ModelPosterior, X, Y, idx_feet):
    """Posterior, sample_stats, observed_data, log_likelihood and posterior_predictive."""
    import arviz as az

    ens = mp.ensemble
    idata = (ens[0] if isinstance(ens, list) else ens).to_inference_data()
    if isinstance(ens, list):  # per-state θ: one variable per state, named theta.state
        post = {}
        for s, r in enumerate(ens):
            for j, n in enumerate(r.names):
                post[f"{n}.{s}"] = r.chains[..., j]
        D = min(v.shape[1] for v in post.values())
        idata = az.from_dict(posterior={k: v[:, :D] for k, v in post.items()})
    feet = list(idx_feet)
    ii = list(idx_feet.values())
    pp = {
        "latents": mp.sim_latents[None],
        "foot_height": mp.sim_positions[None][..., ii, 1],
        "foot_x": mp.sim_positions[None][..., ii, 0],
        "foot_z": mp.sim_positions[None][..., ii, 2],
        "mean_rollout_latents": mp.mean_latents[None],
        "mean_rollout_foot_height": mp.mean_positions[None][..., ii, 1],
    }
    dims = {
        "latents": ["step", "latent"],
        "mean_rollout_latents": ["step", "latent"],
        **{k: ["step", "foot"] for k in pp if "foot" in k},
    }
    extra = az.from_dict(
        posterior_predictive=pp,
        observed_data={"latents": fm.latents, "transition_source": X, "transition_target": Y},
        dims={
            **dims,
            "transition_source": ["transition", "latent"],
            "transition_target": ["transition", "latent"],
        },
        coords={"foot": feet},
    )
    idata.extend(extra)
    loo = mp.loo_pointwise
    C = idata.posterior.sizes["chain"]
    D = idata.posterior.sizes["draw"]
    if loo.shape[:2] == (C, D):
        idata.add_groups(
            log_likelihood={"transition": loo}, dims={"transition": ["transition_index"]}
        )
    return idata


__all__ = [
    "MODELS",
    "QUICK",
    "ModelPosterior",
    "PosteriorComparison",
    "PosteriorSettings",
    "posterior_compare",
]
