"""A short verdict in words, generated from the numbers of a posterior comparison's summary.

Every sentence takes its direction from the numbers it quotes, never from an expectation. The
comparisons are made for each pair of models of :data:`PAIRS` the summary has: unswitched
against switched, and, with learned states (``report --states``), the switched model on the
contact states against the same model on the learned states:

* **metrics** (foot-skating ratio, cycle persistence) at the predictive level
  ``settings.verdict_level`` (:func:`verdict_level`): the posterior medians with their 90 %
  central credible intervals ``[q₀.₀₅, q₀.₉₅]`` over the draws that did not diverge; when the
  two intervals overlap, the sentence says the data do not distinguish the models on that metric,
  and when the medians differ by less than :data:`PRACTICAL_DIFFERENCE` (both metrics are
  ratios) it says the difference is of no practical size, however narrow the intervals;
  numbers are quoted with as many decimals (up to 4) as it takes to tell the medians apart;
* **held-out log density** (nats per transition): ``elpd / n`` of each model with its Monte-Carlo
  error ``mc_se / n``; the difference ``Δ = (elpd_s - elpd_u) / n`` is called decisive when
  ``|Δ| > 2 σ_Δ`` with ``σ_Δ² = dse² + mc_se_u² + mc_se_s²`` (all per transition), ``dse`` the
  paired between-transition standard error ``√n · sd_j(ℓ_s,j - ℓ_u,j) / n`` when both pointwise
  vectors are present (else the unpaired ``√(se_u² + se_s²) / n``);
* **PSIS-LOO**: ``elpd_loo`` of each model with its standard error; the models are ranked only
  when ``|Δ| > 2 se_Δ``, ``se_Δ = √n sd_j(elpd_s,j - elpd_u,j)`` paired over the training
  transitions ``j`` (both models score the same transitions; each model's ``loo.clip_order``
  puts its state-by-state values in clip order; Vehtari, Gelman & Gabry 2017, sec. 5.2), else
  the unpaired ``√(se_u² + se_s²)``; the sentence says whether every Pareto ``k`` is below
  ArviZ's threshold;
* **rollouts that stop**: when more than :data:`MAX_STOPPED` of a model's draws at that level
  stop walking (``fraction_stopped``: cycle persistence below
  :data:`~bayes_gpdm.metrics.WALKING_PERSISTENCE`), a sentence says so: the skating and contact
  metrics of a body coming to rest are not those of a walk;
* **checks**: every failed check is named -- each sampler's convergence checks, PSIS-LOO's Pareto
  ``k`` and more than :data:`MAX_DIVERGED` diverged draws; the summaries are called trustworthy
  only when none failed.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence

import numpy as np

from ..errors import BayesGPDMError
from ..experiment import LEARNED, MODELS, models_of
from ..experiment.predict import KIND_LABELS
from ..experiment.summary import model_section
from ..metrics import WALKING_PERSISTENCE

#: Multiple of the standard error beyond which a difference is called decisive.
DECISIVE_SE = 2.0
#: Largest fraction of diverged predictive draws a model may have and still pass its checks.
MAX_DIVERGED = 0.02
#: Smallest difference of two models' median foot-skating ratio or cycle persistence (both
#: ratios) that the verdict calls a difference: two points of a ratio. Below it, intervals that do
#: not overlap only say the posterior is precise (e.g. persistence 0.998 against 0.997).
PRACTICAL_DIFFERENCE = 0.02
#: Largest share of a model's draws whose rollouts may stop walking before the verdict says so:
#: the issue's criterion, a model walks when at least 90 % of its posterior draws keep cycling.
MAX_STOPPED = 0.10


def fmt(x, digits: int = 2, *, signed: bool = False) -> str:
    """A number for prose: ``digits`` decimals, a true minus sign, ``"n/a"`` when missing."""
    if x is None or not np.isfinite(float(x)):
        return "n/a"
    x = float(x)
    ax = abs(x)
    if ax != 0 and (ax >= 1e4 or ax < 10 ** (-digits)):
        s = f"{x:.{max(digits - 1, 1)}e}"
    else:
        s = f"{x:.{digits}f}"
    if signed and x >= 0:
        s = "+" + s
    return s.replace("-", "−")


def _interval(ci, digits: int = 2) -> str:
    if ci is None or len(ci) != 2:
        return "n/a"
    return f"{fmt(ci[0], digits)}–{fmt(ci[1], digits)}"


def verdict_level(summary: Mapping) -> str:
    """The predictive level the verdict reads (``settings.verdict_level``; ``"simulations"`` in
    summaries written before the setting existed).
    """
    return (summary.get("settings") or {}).get("verdict_level", "simulations")


def _metric(summary: Mapping, model: str, name: str):
    # a missing key fails loudly
    m = model_section(summary, model, "metrics", verdict_level(summary), name)
    if m is None or m.get("median") is None or m.get("ci90") is None:
        return None
    return m


def _overlap(a: Sequence[float], b: Sequence[float]) -> bool:
    return max(a[0], b[0]) <= min(a[1], b[1])


#: The models with a classifier and the name of its sampler in the checks (and the page's
#: diagnostics table).
CLASSIFIERS = (("switched", "classifier"), (LEARNED, f"{LEARNED} classifier"))
#: The pairs of models the verdict compares, with the change that leads from the first to the
#: second in prose: switching on the contact states, and (with learned states) learning the
#: states instead of taking the contact states.
PAIRS = {
    MODELS: "Switching",
    ("switched", LEARNED): "Learning the states instead of taking the contact states",
}


def _metric_sentence(
    summary: Mapping, name: str, label: str, better: str, pair: tuple[str, str] = MODELS
) -> str | None:
    """One sentence comparing a metric's posterior between the two models of ``pair``.

    Args:
        summary: the comparison summary.
        name: metric key in ``summary[model]["metrics"][level]`` (:func:`verdict_level`).
        label: the metric's name in prose.
        better: ``"lower"`` (smaller is better) or ``"one"`` (closer to 1 is better).
        pair: the models compared, a key of :data:`PAIRS` (the change from first to second).
    """
    a, b = pair
    u, s = (_metric(summary, m, name) for m in pair)
    if u is None or s is None:
        return None
    mu, ms = u["median"], s["median"]
    d = 2
    while d < 4 and ms != mu and fmt(mu, d) == fmt(ms, d):
        d += 1
    quote = (
        f"from {fmt(mu, d)} [90 % CI {_interval(u['ci90'], d)}] ({a}) "
        f"to {fmt(ms, d)} [{_interval(s['ci90'], d)}] ({b}) over the "
        f"{KIND_LABELS.get(verdict_level(summary), verdict_level(summary))}"
    )
    change = PAIRS[pair]
    if ms == mu:
        head = f"{change} leaves the {label} unchanged, {quote}"
    else:
        verb = "lowers" if ms < mu else "raises"
        head = f"{change} {verb} the {label} {quote}"
    if _overlap(u["ci90"], s["ci90"]):
        tail = "; the 90 % intervals overlap, so the data do not distinguish the models on it."
    elif abs(ms - mu) < PRACTICAL_DIFFERENCE:
        dd = d  # enough decimals that the difference does not print as the threshold itself
        while dd < 6 and round(abs(ms - mu), dd) >= PRACTICAL_DIFFERENCE:
            dd += 1
        tail = (
            f"; the intervals do not overlap, but the medians differ by "
            f"{fmt(abs(ms - mu), dd)}, less than {PRACTICAL_DIFFERENCE}: no practical difference."
        )
    else:
        if better == "lower":
            good = b if ms < mu else a
        else:
            good = b if abs(ms - 1) < abs(mu - 1) else a
        aim = "lower is better" if better == "lower" else "1 means the training amplitude"
        tail = f"; the intervals do not overlap, in favour of the {good} model ({aim})."
    return head + tail


def _stopped_sentence(summary: Mapping) -> str | None:
    """Which models' rollouts stop walking at the verdict's level, when one's share of stopping
    draws is above :data:`MAX_STOPPED` (``fraction_stopped``, schema 7; older summaries lack it).
    """
    level = verdict_level(summary)
    share = {}
    for m in models_of(summary):
        p = model_section(summary, m, "metrics", level, "cycle_persistence")
        if p is not None and p.get("fraction_stopped") is not None:
            share[m] = float(p["fraction_stopped"])
    if not share or max(share.values()) <= MAX_STOPPED:
        return None
    each = ", ".join(f"{100 * v:.0f} % ({m})" for m, v in share.items())
    return (
        f"Rollouts that stop walking: of the {KIND_LABELS.get(level, level)}, {each} come to "
        f"rest (cycle persistence below {WALKING_PERSISTENCE}); a body at rest does not walk, so "
        "for such a model the foot-skating and contact numbers above say little about its walk."
    )


def _per_transition(res: Mapping):
    n = res.get("num_transitions")
    if not n:
        return None
    return float(res["elpd"]) / n, float(res.get("mc_se", float("nan"))) / n, int(n)


def _paired_se(res_u: Mapping, res_s: Mapping) -> float | None:
    a, b = res_u.get("per_transition"), res_s.get("per_transition")
    if a is None or b is None:
        return None
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.shape != b.shape or a.ndim != 1 or not a.size:
        return None
    d = b - a
    return float(np.sqrt(d.size * np.var(d)))


def _heldout_sentence(summary: Mapping, pair: tuple[str, str] = MODELS) -> str | None:
    """The held-out log densities of ``pair``'s models and their difference (second − first);
    without a held-out clip, a sentence that says so for the first pair and none for the others.
    """
    a, b = pair
    res = {m: (summary.get(m) or {}).get("heldout") for m in pair}
    if any(r is None for r in res.values()):
        if pair != MODELS:
            return None
        return "No held-out clip was scored, so the held-out log density is not available."
    (pu, mcu, n), (ps, mcs, ns) = (_per_transition(res[m]) for m in pair)
    clip = summary.get("heldout_clip")
    where = f" on {clip}" if clip else ""
    dse = _paired_se(res[a], res[b])
    how = "paired"
    if dse is None or n != ns:
        dse = math.hypot(
            float(res[a].get("se_points", 0.0)),
            float(res[b].get("se_points", 0.0)),
        )
        how = "unpaired"
    diff = ps - pu
    sigma = math.sqrt((dse / n) ** 2 + mcu**2 + mcs**2)
    quote = (
        f"Held-out log density{where}: {a} {fmt(pu, signed=True)} ± {fmt(mcu, 3)} vs "
        f"{b} {fmt(ps, signed=True)} ± {fmt(mcs, 3)} nats per transition (± Monte-Carlo "
        f"error); the difference {b} − {a} is {fmt(diff, signed=True)} ± "
        f"{fmt(sigma, 3)} ({how} between-transition and Monte-Carlo error)"
    )
    if abs(diff) > DECISIVE_SE * sigma:
        best = b if diff > 0 else a
        return quote + f", so the held-out transitions favour the {best} model."
    return quote + ", within its error: the held-out data do not distinguish the models."


def _in_clip_order(res: Mapping) -> np.ndarray | None:
    """A model's LOO ``per_transition`` put in clip order by its ``clip_order`` (``None``
    without them, or when the order is not a permutation of the values).
    """
    v, o = res.get("per_transition"), res.get("clip_order")
    if v is None or o is None:
        return None
    v, o = np.asarray(v, float), np.asarray(o, int)
    if v.ndim != 1 or o.shape != v.shape or not np.array_equal(np.sort(o), np.arange(v.size)):
        return None
    out = np.empty_like(v)
    out[o] = v
    return out


def _paired_loo_se(res_u: Mapping, res_s: Mapping) -> float | None:
    """:func:`_paired_se` of two models' LOO values over the training transitions, each put in
    clip order (:func:`_in_clip_order`); ``None`` without the orders.
    """
    a, b = _in_clip_order(res_u), _in_clip_order(res_s)
    if a is None or b is None:
        return None
    return _paired_se({"per_transition": a}, {"per_transition": b})


def _loo_sentence(summary: Mapping, pair: tuple[str, str] = MODELS) -> str | None:
    a, b = pair
    res = {m: model_section(summary, m, "loo") for m in pair}
    u, s = res[a], res[b]
    diff = float(s["elpd"]) - float(u["elpd"])
    se, how = _paired_loo_se(u, s), "paired over the training transitions"
    if se is None:
        se, how = math.hypot(float(u["se"]), float(s["se"])), "unpaired"
    quote = (
        f"elpd_loo {fmt(u['elpd'], 1)} ± {fmt(u['se'], 1)} ({a}) vs "
        f"{fmt(s['elpd'], 1)} ± {fmt(s['se'], 1)} ({b}), difference "
        f"{fmt(diff, 1, signed=True)} ± {fmt(se, 1)} ({how})"
    )
    if abs(diff) > DECISIVE_SE * se:
        head = f"PSIS-LOO favours the {b if diff > 0 else a} model ({quote})"
    else:
        head = f"PSIS-LOO does not distinguish the models ({quote})"
    maxk = max(float(u["max_k"]), float(s["max_k"]))
    bad = [m for m in pair if not res[m].get("reliable", True)]
    if bad:
        tail = (
            f"; the estimate is unreliable for the {' and '.join(bad)} model"
            f"{'s' if len(bad) > 1 else ''} (max Pareto k {fmt(maxk)}, above the threshold "
            f"{fmt(min(float(res[m]['good_k']) for m in bad))})."
        )
    else:
        tail = f"; every Pareto k is below the threshold (max {fmt(maxk)}), so it is reliable."
    return head + tail


def _warnings(entry) -> list[str]:
    if entry is None:
        return []
    if isinstance(entry, Mapping):
        return list(entry.get("warnings", []))
    return [w for e in entry for w in _warnings(e)]


def diagnostic_failures(summary: Mapping) -> dict[str, list[str]]:
    """``{model | "classifier" | "learned classifier" | "learned states": [warning, ...]}`` of
    every failed check (every model of the summary, :func:`~bayes_gpdm.experiment.models_of`,
    and with ``report --states`` the learned states' sampler).
    """
    out = {}
    for m in models_of(summary):
        out[m] = _warnings(model_section(summary, m, "diagnostics"))
    for m, name in CLASSIFIERS:
        if m not in summary:
            continue
        clf = model_section(summary, m).get("classifier_diagnostics")  # only when sampled
        if clf is not None:
            out[name] = _warnings(clf)
    states = summary.get("learned_states")
    if isinstance(states, Mapping) and "warnings" in states:  # the labels' Gibbs sampler
        out["learned states"] = list(states["warnings"])
    return out


def failed_checks(summary: Mapping) -> list[str]:
    """Every check of the posterior comparison that failed, in words (empty when all passed).

    The checks: each sampler's convergence checks (:func:`diagnostic_failures`), PSIS-LOO's
    Pareto ``k`` of each model (every ``k`` at most ArviZ's ``good_k``), and the fraction of
    diverged predictive draws of each model at the verdict's level (at most
    :data:`MAX_DIVERGED`).
    """
    kind = verdict_level(summary)
    out = []
    for k, v in diagnostic_failures(summary).items():
        if v:
            first = re.split(r" \(|: ", v[0], maxsplit=1)[0]
            n = f"{len(v)} convergence check{'s' if len(v) > 1 else ''}"
            out.append(f"{n} of the {k} posterior (e.g. “{first}”)")
    for m in models_of(summary):
        loo = model_section(summary, m, "loo")
        if not loo.get("reliable", True):
            out.append(
                f"PSIS-LOO of the {m} model (max Pareto k {fmt(loo.get('max_k'))} above "
                f"{fmt(loo.get('good_k'))})"
            )
    for m in models_of(summary):
        d = model_section(summary, m, "metrics", kind, "diverged")
        if d is not None and d.get("mean") is not None and float(d["mean"]) > MAX_DIVERGED:
            out.append(
                f"{100 * float(d['mean']):.0f} % of the {m} model's draws diverged "
                f"(at most {100 * MAX_DIVERGED:.0f} %)"
            )
    return out


def _other_levels_sentence(summary: Mapping) -> str | None:
    """The diverged fractions of the levels the verdict does not read, when any is above
    :data:`MAX_DIVERGED` (they are on the page, not compared).
    """
    level, parts = verdict_level(summary), []
    for kind, label in KIND_LABELS.items():
        if kind == level:
            continue
        fr = {}
        for m in models_of(summary):
            d = ((summary.get(m) or {}).get("metrics") or {}).get(kind, {}).get("diverged")
            if d is not None and d.get("mean") is not None:
                fr[m] = float(d["mean"])
        if fr and max(fr.values()) > MAX_DIVERGED:
            each = ", ".join(f"{100 * v:.0f} % ({m})" for m, v in fr.items())
            parts.append(f"{label}: {each}")
    if not parts:
        return None
    return (
        f"At the levels the verdict does not compare, draws diverged (left the training "
        f"region): {'; '.join(parts)}. The data do not determine the dynamics function away from "
        "the training curve, so those levels are shown but not compared."
    )


def _checks_sentence(summary: Mapping) -> str:
    fails = failed_checks(summary)
    if not fails:
        return (
            "Every check passed: each sampler's convergence checks (R-hat, ESS, run length "
            "against τ and acceptance), every PSIS-LOO Pareto k, and at most "
            f"{100 * MAX_DIVERGED:.0f} % diverged draws per model at the verdict's level "
            f"({KIND_LABELS.get(verdict_level(summary), verdict_level(summary))}); the posterior "
            "summaries can be trusted to their stated Monte-Carlo error."
        )
    return (
        f"Failed checks: {'; '.join(fails)}. Treat the affected numbers as provisional: rerun "
        "with more steps for a convergence failure, and read a model's metrics with its "
        "diverged draws in mind."
    )


def verdict(summary: Mapping) -> list[str]:
    """3-8 plain sentences quoting the summary's numbers and their uncertainty.

    Args:
        summary: :attr:`~bayes_gpdm.experiment.run.PosteriorComparison.summary` (or the same
            dict read back from ``summary.json``).

    Raises:
        BayesGPDMError: the summary lacks a model.
    """
    return [s for s, _ in verdict_items(summary)]


#: What the verdict's sentences are about (:func:`verdict_items`): the evidence a reader checks
#: each against.
TOPICS = ("metrics", "heldout", "loo", "levels", "checks")


def verdict_items(summary: Mapping) -> list[tuple[str, str]]:
    """The sentences of :func:`verdict`, each with its topic of :data:`TOPICS`.

    In order: the metrics of each pair of :data:`PAIRS` the summary has (the learned states'
    only with the third model), the rollouts that stop, the held-out density and PSIS-LOO of
    each pair, the other levels' diverged draws, the checks.

    Raises:
        BayesGPDMError: the summary lacks a model.
    """
    if not isinstance(summary, Mapping) or any(m not in summary for m in MODELS):
        raise BayesGPDMError(
            f"verdict needs a summary with {MODELS} entries; got "
            f"{sorted(summary) if isinstance(summary, Mapping) else type(summary).__name__}"
        )
    pairs = [p for p in PAIRS if all(m in summary for m in p)]
    metrics = [
        _metric_sentence(summary, name, label, better, pair)
        for pair in pairs
        for name, label, better in (
            ("foot_skating_ratio", "foot-skating ratio", "lower"),
            ("cycle_persistence", "cycle persistence", "one"),
        )
    ]
    out = [
        *[(s, "metrics") for s in metrics],
        (_stopped_sentence(summary), "metrics"),
        *[(_heldout_sentence(summary, pair), "heldout") for pair in pairs],
        *[(_loo_sentence(summary, pair), "loo") for pair in pairs],
        (_other_levels_sentence(summary), "levels"),
        (_checks_sentence(summary), "checks"),
    ]
    return [(s, topic) for s, topic in out if s]


__all__ = [
    "CLASSIFIERS",
    "DECISIVE_SE",
    "MAX_DIVERGED",
    "MAX_STOPPED",
    "PAIRS",
    "TOPICS",
    "diagnostic_failures",
    "failed_checks",
    "fmt",
    "verdict",
    "verdict_items",
    "verdict_level",
]
