"""FITC against the exact GP in the hyperparameter posterior, and FITC's time to convergence.

Run as ``python -m bayes_gpdm.bench.inducing [--size six_walks|all_clips] [--inducing M]
[--seed N] [--ess N] [--json FILE]``; the data are :mod:`bayes_gpdm.bench.speed`'s problems
(:func:`~bayes_gpdm.bench.speed.load_problem`: 3-D PCA latents of the size's clips pooled,
transitions within each clip only, cyclic clips closed).

* :func:`compare_exact_fitc`: ``p(θ | Z)`` sampled twice with
  :func:`~bayes_gpdm.inference.sample_gpdm` (the same default priors, seed and stopping rule),
  once with the exact likelihood and once with FITC (``M`` farthest-point inducing inputs),
  and the difference of the posterior means in units of the exact posterior sd,
  ``δ_j = (mean_fitc_j - mean_exact_j) / sd_exact_j``. The same seed gives both runs the same
  random numbers (common random numbers: starting-ball offsets, stretch factors, acceptance
  draws), so where the two targets are close the chains stay close and ``δ`` measures the
  approximation rather than Monte Carlo noise. ``delta_se`` is the Monte Carlo standard error
  ``δ`` would have from two *independent* runs, ``√(1/ESS_exact_j + sd_fitc_j² / (sd_exact_j²
  ESS_fitc_j))``: the scale a test with different seeds would have to beat.
* :func:`time_to_convergence`: one FITC run to the stopping rule (split R-hat ``≤ 1.01``, bulk
  ESS ``≥ 400``, τ stable), wall time of the MAP fit, the compilation and the sampling.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import numpy as np

from ..inference import default_priors, sample_gpdm
from ..inference.diagnostics import ESS_MIN, rhat_ess
from .speed import load_problem, size_clips

#: Inducing inputs of the comparison (the issue's ``M = 64``).
NUM_INDUCING = 64


def _run(X, Y, priors, *, inducing, seed: int, ess_target: float, max_steps: int) -> dict:
    """One :func:`sample_gpdm` run to its stopping rule; means, sds, diagnostics and times."""
    t0 = time.perf_counter()
    res = sample_gpdm(
        [(X, Y)],
        seed=seed,
        priors=priors,
        inducing=inducing,
        ess_target=ess_target,
        max_steps=max_steps,
        warn=False,
    )
    total = time.perf_counter() - t0
    r_hat, ess = rhat_ess(res.chains, res.num_walkers)
    flat = res.chains.reshape(-1, res.chains.shape[-1])
    return {
        "names": list(res.names),
        "mean": flat.mean(axis=0),
        "sd": flat.std(axis=0, ddof=1),
        "r_hat": r_hat,
        "ess_bulk": ess,
        "converged": bool(res.converged),
        "num_steps": int(res.num_steps),
        "num_walkers": int(res.num_walkers),
        "num_ensembles": int(res.num_ensembles),
        "sampling_s": float(res.wall_time),
        "compile_s": float(res.compile_time),
        "total_s": float(total),  # MAP fit, compilation and sampling
    }


def compare_exact_fitc(
    X: np.ndarray,
    Y: np.ndarray,
    *,
    num_inducing: int = NUM_INDUCING,
    seed: int,
    ess_target: float = ESS_MIN,
    max_steps: int = 20_000,
) -> dict[str, Any]:
    """Exact against FITC posterior of θ on one transition set (module docstring).

    Returns:
        ``{"exact": run, "fitc": run, "delta_sd": (dim,), "delta_se": (dim,), ...}``; each run a
        dict of means, sds, R-hat, bulk ESS and times.
    """
    priors = default_priors(X, Y)
    kw = dict(seed=seed, ess_target=ess_target, max_steps=max_steps)
    exact = _run(X, Y, priors, inducing=None, **kw)
    fitc = _run(X, Y, priors, inducing=num_inducing, **kw)
    sd = exact["sd"]
    delta = (fitc["mean"] - exact["mean"]) / sd
    se = np.sqrt(1.0 / exact["ess_bulk"] + (fitc["sd"] / sd) ** 2 / fitc["ess_bulk"])
    return {
        "num_transitions": int(X.shape[0]),
        "num_inducing": int(num_inducing),
        "exact": exact,
        "fitc": fitc,
        "delta_sd": delta,
        "delta_se": se,
        "max_abs_delta_sd": float(np.max(np.abs(delta))),
    }


def time_to_convergence(
    X: np.ndarray,
    Y: np.ndarray,
    *,
    num_inducing: int = NUM_INDUCING,
    seed: int,
    ess_target: float = ESS_MIN,
    max_steps: int = 20_000,
) -> dict[str, Any]:
    """One FITC run of ``p(θ | Z)`` to the stopping rule: diagnostics and seconds."""
    run = _run(
        X,
        Y,
        default_priors(X, Y),
        inducing=num_inducing,
        seed=seed,
        ess_target=ess_target,
        max_steps=max_steps,
    )
    return {"num_transitions": int(X.shape[0]), "num_inducing": int(num_inducing), "fitc": run}


def main(argv=None) -> int:
    """Command line (module docstring)."""
    p = argparse.ArgumentParser(prog="python -m bayes_gpdm.bench.inducing")
    p.add_argument("--size", choices=("six_walks", "all_clips"), default="six_walks")
    p.add_argument("--inducing", type=int, default=NUM_INDUCING)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--ess", type=float, default=ESS_MIN, help="bulk ESS of the stopping rule")
    p.add_argument("--json", metavar="FILE", help="write the result as JSON")
    args = p.parse_args(argv)
    prob = load_problem(size_clips(args.size))
    kw = dict(num_inducing=args.inducing, seed=args.seed, ess_target=args.ess)
    if args.size == "six_walks":
        out = compare_exact_fitc(prob.X, prob.Y, **kw)
    else:
        out = time_to_convergence(prob.X, prob.Y, **kw)
    text = json.dumps(out, default=lambda a: np.asarray(a).tolist(), indent=1)
    if args.json:
        with open(args.json, "w") as f:
            f.write(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
