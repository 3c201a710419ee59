"""Convergence diagnostics of MCMC runs, shared by the ensemble (emcee) and NUTS samplers.

:func:`summarize` reads an :class:`arviz.InferenceData` (or anything with
``to_inference_data()``) and reports per parameter the posterior mean and sd, the rank-normalised
split R-hat (Vehtari et al. 2021, :func:`arviz.rhat`), bulk and tail effective sample sizes
(:func:`arviz.ess`) and the Monte Carlo standard error of the mean; for emcee runs also the
integrated autocorrelation time τ and the acceptance fraction, for NUTS runs E-BFMI and
divergences. :func:`diagnostic_warnings` turns a plain dict of such statistics into messages, so
that any sampler can reuse the checks.

ESS of emcee runs. An ensemble's draws are stored step by step, the walkers of one step side by
side (:class:`~bayes_gpdm.inference.ensemble.EnsembleResult`). Read as one time series, that
order puts nearly independent walkers next to each other, and arviz's estimator, which reads
the autocorrelation of neighbouring draws, then finds almost none: on an AR(1) target it reports
several times the true ESS (tests/test_ensemble.py). Every ESS and MCSE here is therefore
computed on the draws in walker-major order (:func:`walker_major`: each walker's kept steps one
after another, the walkers of an ensemble concatenated), where neighbours are successive states
of one walker. This treats the walkers of an ensemble as the dependent series they are; it is
the estimator one gets by giving arviz each ensemble as one chain of concatenated walkers.
R-hat stays on the stored order: each half of a split chain is then a stretch of steps of
all its walkers, so split R-hat still detects drift over the run.

=====================  ==========================================  =========================
check                  fails when                                   default threshold
=====================  ==========================================  =========================
R-hat                  ``r_hat > rhat_max``                         1.01
bulk ESS               ``ess_bulk < ess_min``                       400
ESS from τ (emcee)     ``ess_tau < ess_min``                        400
run length             ``chain_length < tau_factor · τ``            10
acceptance (emcee)     outside ``acceptance_band``                  [0.1, 0.8]
E-BFMI (NUTS)          ``ebfmi < ebfmi_min``                        0.3
divergences (NUTS)     ``divergences > 0``                          0
=====================  ==========================================  =========================
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np

from ..errors import BayesGPDMError
from ..serialize import to_jsonable

RHAT_MAX = 1.01
ESS_MIN = 400.0
#: Shortest run in autocorrelation times. emcee's advice of 50 τ is for τ from one walker; τ
#: here averages the autocorrelation of every walker of every ensemble (64-128 series), and
#: the run is judged by R-hat and the bulk ESS besides (the stopping rule of
#: :func:`~bayes_gpdm.inference.ensemble.sample_hyperparameters`), so 10 τ suffices for a
#: stable estimate; the rule also asks τ to have settled (:data:`TAU_RTOL`).
TAU_FACTOR = 10.0
#: Largest relative change of τ between two checks of the stopping rule.
TAU_RTOL = 0.05
#: emcee's stretch move: Foreman-Mackey et al. (2013) quote 0.2-0.5 as a rule of thumb for
#: moderate dimensions, but on a well-behaved target of a few dimensions (the GPDM's four log
#: hyperparameters) healthy runs accept 0.55-0.7; only fractions near 0 (stuck walkers) or 1
#: (a flat target) signal trouble, so the band is wider.
ACCEPTANCE_BAND = (0.1, 0.8)
EBFMI_MIN = 0.3


class ConvergenceWarning(UserWarning):
    """A sampler's output failed a convergence diagnostic."""


class Summary(NamedTuple):
    """Result of :func:`summarize`.

    Attributes:
        table: ``{parameter: {"mean", "sd", "r_hat", "ess_bulk", "ess_tail", "mcse_mean"[,
            "tau", "ess_tau"]}}``.
        stats: the statistics :func:`diagnostic_warnings` checks (see there).
        warnings: one message per failed check (empty when all pass).
    """

    table: dict[str, dict[str, float]]
    stats: dict[str, Any]
    warnings: list[str]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready ``{"table", "stats", "warnings", "ok"}`` (numpy scalars as floats)."""
        return {
            "table": to_jsonable(self.table),
            "stats": to_jsonable(self.stats),
            "warnings": list(self.warnings),
            "ok": not self.warnings,
        }


def diagnostic_warnings(
    stats: Mapping[str, Any],
    *,
    rhat_max: float = RHAT_MAX,
    ess_min: float = ESS_MIN,
    tau_factor: float = TAU_FACTOR,
    acceptance_band: tuple[float, float] = ACCEPTANCE_BAND,
    ebfmi_min: float = EBFMI_MIN,
) -> list[str]:
    """Messages for the failed checks of a dict of sampler statistics; every key is optional.

    Args:
        stats: any of

            * ``"r_hat"``: ``{name: value}``;
            * ``"ess_bulk"``: ``{name: value}``;
            * ``"ess_tau"``: ``{name: value}``, emcee's ESS ``walkers · kept steps / τ`` (checked
              like ``ess_bulk``);
            * ``"tau"``: ``{name: value}`` (steps; for emcee pooled over ensembles) with
              ``"chain_length"``
              (steps per chain, burn-in included);
            * ``"acceptance"``: one acceptance fraction per chain (checked against
              ``acceptance_band``: meant for emcee's stretch move, not for tuned NUTS rates);
            * ``"ebfmi"``: one E-BFMI per chain;
            * ``"divergences"``: total number of divergent transitions.
        rhat_max: largest acceptable R-hat.
        ess_min: smallest acceptable bulk ESS.
        tau_factor: a chain must be at least ``tau_factor · τ`` long.
        acceptance_band: acceptable ``(low, high)`` acceptance fractions.
        ebfmi_min: smallest acceptable E-BFMI.

    Returns:
        One message per failed check, naming the parameters or chains concerned.
    """
    out = []
    bad = {n: v for n, v in stats.get("r_hat", {}).items() if not v <= rhat_max}
    if bad:
        out.append(
            f"R-hat > {rhat_max} for {_fmt(bad)}: the chains disagree; run longer or check for "
            "multiple modes"
        )
    bad = {n: v for n, v in stats.get("ess_bulk", {}).items() if not v >= ess_min}
    if bad:
        out.append(f"bulk ESS < {ess_min:g} for {_fmt(bad, '.0f')}: too few effective draws")
    bad = {n: v for n, v in stats.get("ess_tau", {}).items() if not v >= ess_min}
    if bad:
        out.append(
            f"ESS from τ (walkers x kept steps / τ) < {ess_min:g} for {_fmt(bad, '.0f')}: too "
            "few effective draws"
        )
    if "tau" in stats and "chain_length" in stats:
        length = stats["chain_length"]
        bad = {n: v for n, v in stats["tau"].items() if not length >= tau_factor * v}
        if bad:
            out.append(
                f"chain of {length} steps is shorter than {tau_factor:g} autocorrelation times "
                f"(τ: {_fmt(bad, '.1f')}): τ and the posterior are not reliably estimated; "
                "increase max_steps"
            )
    if "acceptance" in stats:
        low, high = acceptance_band
        acc = np.atleast_1d(np.asarray(stats["acceptance"], dtype=float))
        bad = {f"chain {i}": a for i, a in enumerate(acc) if not low <= a <= high}
        if bad:
            out.append(
                f"acceptance fraction outside [{low}, {high}] for {_fmt(bad, '.2f')}: the "
                "sampler mixes poorly (multimodal or badly scaled target?)"
            )
    if "ebfmi" in stats:
        e = np.atleast_1d(np.asarray(stats["ebfmi"], dtype=float))
        bad = {f"chain {i}": v for i, v in enumerate(e) if not v >= ebfmi_min}
        if bad:
            out.append(
                f"E-BFMI < {ebfmi_min} for {_fmt(bad, '.2f')}: the momentum resampling explores "
                "the energy poorly (heavy tails?); reparameterise"
            )
    if int(stats.get("divergences", 0)) > 0:
        out.append(
            f"{int(stats['divergences'])} divergent transitions: the posterior has regions of "
            "high curvature the sampler cannot follow; draws may be biased"
        )
    return out


def _fmt(values: Mapping[str, float], spec: str = ".3f") -> str:
    return ", ".join(f"{n} ({v:{spec}})" for n, v in values.items())


def _flat(dataset) -> dict[str, float]:
    """``{name or name[i, ...]: value}`` from a per-variable arviz result (an xarray Dataset)."""
    out = {}
    for name, da in dataset.data_vars.items():
        values = np.asarray(da.values, dtype=float)
        if values.ndim == 0:
            out[name] = float(values)
        else:
            for idx in np.ndindex(values.shape):
                out[f"{name}[{', '.join(map(str, idx))}]"] = float(values[idx])
    return out


def walker_major(draws, num_walkers: int):
    """Reorder an ensemble's draws from step-major to walker-major along the ``draw`` axis.

    ``draws``: an array ``(num_chains, num_draws, ...)`` or an :class:`xarray.Dataset` with
    ``chain`` and ``draw`` dimensions, in which ``draw = step * num_walkers + walker``. Returns
    the same values with ``draw = walker * num_steps + step`` (each walker's steps contiguous).
    """
    w = int(num_walkers)
    is_dataset = hasattr(draws, "data_vars")  # an xarray Dataset (e.g. idata.posterior)
    n = draws.sizes["draw"] if is_dataset else np.shape(draws)[1]
    if w < 1 or n % w:
        raise BayesGPDMError(f"{n} draws are not a whole number of steps of {w} walkers")
    order = np.arange(n).reshape(n // w, w).T.ravel()  # walker 0's steps, walker 1's, ...
    if is_dataset:
        return draws.isel(draw=order).assign_coords(draw=np.arange(n))
    return np.asarray(draws)[:, order]


def rhat_ess(draws: np.ndarray, num_walkers: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Rank-normalised split R-hat and bulk ESS per coordinate of ``(num_chains, num_draws, dim)``.

    The estimators of :func:`summarize` (:func:`arviz.rhat`, :func:`arviz.ess`) on an array: R-hat
    on the stored order, the ESS on the walker-major order (:func:`walker_major`) when
    ``num_walkers > 1`` (ensemble draws, ``draw = step * num_walkers + walker``).

    Returns:
        ``(r_hat, ess_bulk)``, each ``(dim,)``.
    """
    import arviz as az

    draws = np.asarray(draws, dtype=np.float64)
    r_hat = az.rhat(az.convert_to_dataset(draws), method="rank")["x"].values
    series = walker_major(draws, num_walkers) if num_walkers > 1 else draws
    ess = az.ess(az.convert_to_dataset(series), method="bulk")["x"].values
    return np.asarray(r_hat, dtype=np.float64), np.asarray(ess, dtype=np.float64)


def ess_evolution(obj, *, num_points: int = 20):
    """Bulk and tail ESS of the start of the run, at ``num_points`` growing lengths.

    The ESS of :func:`summarize` (:func:`arviz.ess`; for emcee runs on the walker-major order,
    :func:`walker_major`) of the first ``k`` kept steps of every chain, for ``k`` evenly spaced
    up to all of them (whole steps of all walkers, as ArviZ's ``plot_ess(kind="evolution")``
    takes the first draws). Given arviz the whole run at once, its evolution plot would read
    the stored, interleaved order of an ensemble (see the module docstring), or with one chain
    per walker split chains of a few draws, whose ESS is noise.

    Args:
        obj: an :class:`arviz.InferenceData` (or an object with ``to_inference_data()``) as for
            :func:`summarize`.
        num_points: how many lengths (fewer when the run has fewer kept steps).

    Returns:
        ``(num_draws, bulk, tail)``: ``num_draws (n,)`` the draws (all chains and walkers) of
        each length; ``bulk`` and ``tail`` the posterior's variables with a leading dimension
        ``length`` of size ``n``. The last entry is :func:`summarize`'s ``ess_bulk`` and
        ``ess_tail``.
    """
    import arviz as az
    import xarray as xr

    idata = obj.to_inference_data() if hasattr(obj, "to_inference_data") else obj
    post = idata.posterior
    ss = idata.get("sample_stats")
    walkers = int(ss.attrs["num_walkers"]) if ss is not None and "num_walkers" in ss.attrs else 0
    w = max(walkers, 1)
    steps = post.sizes["draw"] // w
    lengths = np.unique(np.linspace(steps / num_points, steps, num_points).astype(int))
    lengths = lengths[lengths * w >= 4]  # arviz's shortest chain
    bulk, tail = [], []
    for k in lengths:
        head = post.isel(draw=slice(0, int(k) * w))
        series = walker_major(head, walkers) if walkers > 1 else head
        bulk.append(az.ess(series, method="bulk"))
        tail.append(az.ess(series, method="tail"))
    num_draws = lengths * w * post.sizes["chain"]
    return num_draws, xr.concat(bulk, dim="length"), xr.concat(tail, dim="length")


def summarize(obj, **thresholds) -> Summary:
    """Posterior summary and convergence checks of an MCMC run.

    Args:
        obj: an :class:`arviz.InferenceData` with a ``posterior`` (chains = independent chains
            or ensembles) or an object with ``to_inference_data()`` (e.g. an
            :class:`~bayes_gpdm.inference.ensemble.EnsembleResult`). emcee runs carry
            ``tau_<name>``, ``num_steps``, ``burn`` and ``num_walkers`` in
            ``sample_stats.attrs`` and an ``acceptance`` variable; NUTS runs may carry
            ``diverging`` and ``energy`` (arviz's names).
        **thresholds: keyword arguments of :func:`diagnostic_warnings`.

    Returns:
        A :class:`Summary`.
    """
    import arviz as az

    idata = obj.to_inference_data() if hasattr(obj, "to_inference_data") else obj
    post = idata.posterior
    mean = _flat(post.mean(dim=("chain", "draw")))
    sd = _flat(post.std(dim=("chain", "draw"), ddof=1))
    r_hat = _flat(az.rhat(idata, method="rank"))
    ss = idata.get("sample_stats")
    walkers = int(ss.attrs["num_walkers"]) if ss is not None and "num_walkers" in ss.attrs else 0
    series = walker_major(post, walkers) if walkers > 1 else post  # see the module docstring
    ess_bulk = _flat(az.ess(series, method="bulk"))
    ess_tail = _flat(az.ess(series, method="tail"))
    mcse = _flat(az.mcse(series, method="mean"))
    table = {
        n: {
            "mean": mean[n],
            "sd": sd[n],
            "r_hat": r_hat[n],
            "ess_bulk": ess_bulk[n],
            "ess_tail": ess_tail[n],
            "mcse_mean": mcse[n],
        }
        for n in mean
    }
    stats: dict[str, Any] = {"r_hat": r_hat, "ess_bulk": ess_bulk}
    if ss is not None:
        attrs = ss.attrs
        taus = {n: float(attrs[f"tau_{n}"]) for n in table if f"tau_{n}" in attrs}
        if taus and "num_steps" in attrs:
            stats["tau"] = taus
            stats["chain_length"] = int(attrs["num_steps"])
            for n, t in taus.items():
                table[n]["tau"] = t
            if "num_walkers" in attrs and "burn" in attrs:
                kept = int(attrs["num_steps"]) - int(attrs["burn"])
                total = post.sizes["chain"] * int(attrs["num_walkers"]) * kept
                stats["ess_tau"] = {n: total / t for n, t in taus.items()}
                for n, e in stats["ess_tau"].items():
                    table[n]["ess_tau"] = e
        if "acceptance" in ss:
            stats["acceptance"] = np.asarray(ss["acceptance"].mean(dim="draw").values).tolist()
        if "diverging" in ss:
            stats["divergences"] = int(np.asarray(ss["diverging"].values).sum())
        if "energy" in ss:
            stats["ebfmi"] = np.asarray(az.bfmi(idata)).tolist()
    return Summary(table, stats, diagnostic_warnings(stats, **thresholds))
