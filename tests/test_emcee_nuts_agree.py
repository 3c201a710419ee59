"""emcee and NUTS, sharing nothing but the log density, agree on the walk's θ posterior."""

import jax
import numpy as np
import pytest

import bayes_gpdm  # noqa: F401
from bayes_gpdm.dynamics.model import close_cycles, stack_transitions
from bayes_gpdm.features.pose import encode
from bayes_gpdm.inference import default_priors, map_hyperparameters, sample_gpdm, summarize
from bayes_gpdm.inference.nuts import sample_gpdm_nuts
from bayes_gpdm.latent.pca import fit_pca, project

pytestmark = pytest.mark.slow


def test_emcee_and_nuts_agree_on_the_walk(walk):
    f = encode(walk)
    Z = np.asarray(project(fit_pca(f.values, 3), f.values))
    X, Y = stack_transitions(close_cycles([Z], True))
    priors = default_priors(X, Y)
    theta_map = map_hyperparameters([(X, Y)], priors)
    ens = sample_gpdm(
        [(X, Y)], seed=[11], priors=priors, theta_map=theta_map, max_steps=3000, warn=False
    )
    nuts = sample_gpdm_nuts(
        [(X, Y)],
        key=jax.random.key(12),
        priors=priors,
        theta_map=theta_map,
        num_warmup=300,
        num_samples=500,
    )
    se, sn = summarize(ens), summarize(nuts.to_inference_data())
    assert int(nuts.stats.num_divergent.sum()) == 0
    for name, a in se.table.items():
        b = sn.table[name]
        assert a["r_hat"] < 1.01 and b["r_hat"] < 1.02, (name, a["r_hat"], b["r_hat"])
        assert b["ess_bulk"] > 300, (name, b["ess_bulk"])
        # emcee's MCSE from its τ-based ESS (the bulk ESS of interleaved walkers runs high)
        mcse_e = a["sd"] / np.sqrt(a["ess_tau"])
        z = (a["mean"] - b["mean"]) / np.hypot(mcse_e, b["mcse_mean"])
        assert abs(z) < 4.0, (name, a["mean"], b["mean"], z)
        # posterior sds agree within the sampling error of two sds (~5 % at these ESS)
        assert 0.8 < a["sd"] / b["sd"] < 1.25, (name, a["sd"], b["sd"])
