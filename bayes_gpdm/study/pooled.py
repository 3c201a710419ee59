"""The study's answer: per clip, switched − unswitched; over clips, a random-effects model.

**Per clip** (:func:`clip_effect`), for each effect of :data:`EFFECTS`:

* a metric of the posterior predictive (foot-skating ratio, cycle persistence) at the level the
  report's verdict reads: each cell's per-draw metrics of both models (InferenceData
  ``posterior_predictive["metrics_<level>"]``), differenced draw by draw (draws of the two
  models' independent posteriors paired by index: a draw of the difference's posterior), a
  pair dropped where either draw diverged; the cells of the clip's seeds pooled. The clip's
  estimate is the mean of those draws, its standard error their sd, its interval their 5 and 95 %
  quantiles.
* the held-out log density per transition: ``d_j = elpd_j(switched) − elpd_j(unswitched)`` over
  the held-out transitions ``j``; the estimate is their mean, its squared standard error
  ``var_j(d_j) / n`` (the between-transition error, which treats transitions along one
  trajectory as independent and is optimistic) plus both models' Monte-Carlo variance; over
  seeds the estimates are averaged and their spread added to the variance.

**Over clips** (:func:`random_effects`): ``y_c ~ N(δ_c, s_c²)``, ``δ_c ~ N(μ, τ²)`` with the
per-clip effects ``δ_c`` integrated out (``y_c ~ N(μ, s_c² + τ²)``; ``s_c`` at least
:data:`SE_FLOOR` ``· A``), priors ``μ ~ N(0, A²)`` and
``τ ~ HalfNormal(A)`` with ``A`` the effect's :data:`PRIOR_SCALE`, sampled in ``(μ, log τ)``
with the library's emcee ensembles
(:func:`~bayes_gpdm.inference.ensemble.sample_hyperparameters`) to its stopping rule. Reported:
the pooled effect ``μ``, the between-clip spread ``τ``, the effect on a new clip ``μ + τ ε``,
each as median and 90 % interval, and ``P(μ > 0)``. With one clip ``τ`` is its prior.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from ..experiment import MODELS

#: The effects pooled: key, label, unit, and which sign favours the switched model.
EFFECTS = {
    "foot_skating_ratio": ("foot-skating ratio", "", "lower"),
    "cycle_persistence": ("cycle persistence", "", "higher"),
    "heldout_lpd": ("held-out log density", "nats / transition", "higher"),
}
#: Scale ``A`` of the priors on the pooled effect and the between-clip spread, per effect: a
#: ratio's difference lies in [−1, 1]; held-out densities differ by a few nats per transition.
PRIOR_SCALE = {"foot_skating_ratio": 0.5, "cycle_persistence": 0.5, "heldout_lpd": 5.0}
#: Smallest standard error of a clip's estimate, as a fraction of the prior scale: a clip whose
#: draws of the difference are all equal (every draw skates alike, or a few draws) would
#: otherwise pin μ to its value and leave the sampler a ridge; 0.1 % of the scale is far below
#: any difference a reader would act on.
SE_FLOOR = 1e-3
#: Interval of every summary.
INTERVAL = (0.05, 0.95)


def _summary(x: np.ndarray) -> dict:
    x = np.asarray(x, dtype=np.float64)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"mean": None, "sd": None, "median": None, "q05": None, "q95": None, "n": 0}
    lo, hi = np.quantile(x, INTERVAL)
    return {
        "mean": float(x.mean()),
        "sd": float(x.std(ddof=1)) if x.size > 1 else 0.0,
        "median": float(np.median(x)),
        "q05": float(lo),
        "q95": float(hi),
        "n": int(x.size),
    }


def cell_metric_draws(folder: str | Path, metrics: Sequence[str]) -> dict[str, dict]:
    """``{metric: {model: (num_draws,)}}`` of ``metrics`` in a cell's report folder, at its
    verdict level (NaN for diverged draws); each model's InferenceData is read once.
    """
    from ..inference.ensemble import load_netcdf

    folder = Path(folder)
    summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    level = summary["settings"]["verdict_level"]
    out: dict[str, dict] = {k: {} for k in metrics}
    for m in MODELS:
        table = load_netcdf(folder / f"{m}.nc").posterior_predictive[f"metrics_{level}"]
        for k in metrics:
            out[k][m] = np.asarray(table.sel(metric=k).values, dtype=np.float64).reshape(-1)
    return out


def metric_difference(draws: Mapping[str, np.ndarray]) -> np.ndarray:
    """Switched − unswitched, draw by draw (index-paired), pairs with a missing draw dropped."""
    u, s = (np.asarray(draws[m], dtype=np.float64) for m in MODELS)
    n = min(u.size, s.size)
    d = s[:n] - u[:n]
    return d[np.isfinite(d)]


def heldout_difference(summary: Mapping) -> tuple[float, float] | None:
    """``(mean d_j, standard error)`` of the held-out density's per-transition difference in one
    cell's summary (see the module docstring), or None without held-out clips.
    """
    res = [(summary.get(m) or {}).get("heldout") for m in MODELS]
    if any(r is None for r in res):
        return None
    u, s = (np.asarray(r["per_transition"], dtype=np.float64) for r in res)
    d = s - u
    n = d.size
    if n == 0 or not np.all(np.isfinite(d)):
        return None
    mc = sum((float(r.get("mc_se") or 0.0) / n) ** 2 for r in res)
    var = (float(np.var(d, ddof=1)) / n if n > 1 else 0.0) + mc
    return float(d.mean()), float(np.sqrt(var))


def clip_effect(folders: Sequence[str | Path]) -> dict:
    """Every effect of :data:`EFFECTS` for one clip from its cells' folders (one per seed):
    ``{effect: {"estimate", "se", "median", "q05", "q95", "n", "seeds"}}``; an effect with no
    usable value (every draw diverged, no held-out clip) is ``None``.
    """
    summaries = [
        json.loads((Path(f) / "summary.json").read_text(encoding="utf-8")) for f in folders
    ]
    drawn = [k for k in EFFECTS if k != "heldout_lpd"]
    draws = [cell_metric_draws(f, drawn) for f in folders]
    out: dict = {}
    for metric in EFFECTS:
        if metric == "heldout_lpd":
            est = []
            for s in summaries:
                e = heldout_difference(s)
                if e is not None:
                    est.append(e)
            if not est:
                out[metric] = None
                continue
            mean = float(np.mean([e for e, _ in est]))
            var = float(np.mean([se**2 for _, se in est]))
            if len(est) > 1:
                var += float(np.var([e for e, _ in est], ddof=1))
            sd = float(np.sqrt(var))
            z = 1.6448536269514722  # the 95 % normal quantile: a 90 % interval
            out[metric] = {
                "estimate": mean,
                "se": sd,
                "median": mean,
                "q05": mean - z * sd,
                "q95": mean + z * sd,
                "n": len(est),
                "seeds": len(est),
            }
            continue
        d = np.concatenate([metric_difference(d[metric]) for d in draws])
        if d.size < 2:
            out[metric] = None
            continue
        s = _summary(d)
        out[metric] = {
            "estimate": s["mean"],
            "se": s["sd"],
            "median": s["median"],
            "q05": s["q05"],
            "q95": s["q95"],
            "n": s["n"],
            "seeds": len(folders),
        }
    return out


def random_effects_log_posterior(theta, y, s, scale):
    """Log posterior of ``(μ, log τ)`` of the random-effects model (module docstring), the
    per-clip effects integrated out; ``y``, ``s``: the clips' estimates and standard errors.
    """
    mu, log_tau = theta["mu"], theta["log_tau"]
    tau = jnp.exp(log_tau)
    v = s**2 + tau**2
    log_lik = -0.5 * jnp.sum(jnp.log(2.0 * jnp.pi * v) + (y - mu) ** 2 / v)
    log_prior_mu = -0.5 * (mu / scale) ** 2
    log_prior_tau = -0.5 * (tau / scale) ** 2 + log_tau  # half-normal, with the log Jacobian
    return log_lik + log_prior_mu + log_prior_tau


def random_effects(y: Sequence[float], s: Sequence[float], *, scale: float, seed: int = 0) -> dict:
    """Posterior of the pooled effect and the between-clip spread (module docstring).

    Returns:
        ``{"mu", "tau", "new_clip"}`` posterior summaries (median, 90 % interval, mean, sd),
        ``p_positive`` (``P(μ > 0)``), ``num_clips``, ``converged`` and the sampler's
        ``r_hat`` and ``ess_bulk`` per parameter.
    """
    from ..inference.diagnostics import summarize
    from ..inference.ensemble import sample_hyperparameters

    y = np.asarray(y, dtype=np.float64)
    s = np.maximum(np.asarray(s, dtype=np.float64), SE_FLOOR * scale)
    w = 1.0 / s**2
    start = {
        "mu": jnp.asarray(float(np.sum(w * y) / np.sum(w))),
        "log_tau": jnp.asarray(float(np.log(max(np.std(y), 0.1 * scale)))),
    }
    res = sample_hyperparameters(
        random_effects_log_posterior,
        theta_map=start,
        seed=seed,
        args=(jnp.asarray(y), jnp.asarray(s), jnp.asarray(float(scale))),
        warn=False,
    )
    flat = res.chains.reshape(-1, res.chains.shape[-1])
    names = list(res.names)
    mu = flat[:, names.index("mu")]
    tau = np.exp(flat[:, names.index("log_tau")])
    rng = np.random.default_rng(seed)
    new = mu + tau * rng.standard_normal(mu.size)
    diag = summarize(res).table
    return {
        "mu": _summary(mu),
        "tau": _summary(tau),
        "new_clip": _summary(new),
        "p_positive": float(np.mean(mu > 0)),
        "num_clips": int(y.size),
        "converged": bool(res.converged),
        "r_hat": {k: float(v["r_hat"]) for k, v in diag.items()},
        "ess_bulk": {k: float(v["ess_bulk"]) for k, v in diag.items()},
    }


def pooled_effects(per_clip: Mapping[str, Mapping], *, seed: int = 0) -> dict:
    """``{effect: random_effects(...) | {"clips": [...]}}`` over the clips with a value of it
    (``None`` where no clip has one).
    """
    out: dict = {}
    for metric in EFFECTS:
        clips = [c for c, e in per_clip.items() if e.get(metric) is not None]
        if not clips:
            out[metric] = None
            continue
        y = [per_clip[c][metric]["estimate"] for c in clips]
        s = [per_clip[c][metric]["se"] for c in clips]
        out[metric] = random_effects(y, s, scale=PRIOR_SCALE[metric], seed=seed) | {"clips": clips}
    return out


__all__ = [
    "EFFECTS",
    "PRIOR_SCALE",
    "cell_metric_draws",
    "clip_effect",
    "heldout_difference",
    "metric_difference",
    "pooled_effects",
    "random_effects",
    "random_effects_log_posterior",
]
