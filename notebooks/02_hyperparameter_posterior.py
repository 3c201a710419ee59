# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 02 · The posterior of the kernel hyperparameters, and what it does to the feet
#
# Notebook 01 fitted the GP dynamics with one value of the kernel hyperparameters
# $\theta = (\log a, \log \ell, \log b, \log \sigma^2)$ (RBF variance, RBF lengthscale, linear
# variance, noise variance), the one that maximises the marginal likelihood
# $p(Z_+ \mid Z_-, \theta)$. With 39 transitions that maximum is not sharp: a range of $\theta$
# explains the walk about as well, and different $\theta$ give different rollouts. Here we
#
# 1. put priors on $\theta$ and look at what they imply (a *prior predictive* check);
# 2. sample the posterior $p(\theta \mid Z) \propto p(\theta)\, p(Z_+ \mid Z_-, \theta)$ with
#    emcee, keeping the latent trajectory $Z$ fixed at its PCA values (notebook 03 lifts that);
# 3. check that the sampler has converged (R-hat, effective sample size, autocorrelation time);
# 4. draw the corner plot of the posterior;
# 5. roll the dynamics out under many posterior draws and show the spread of foot heights it
#    produces, as per-time quantile bands.
#
# **Why MCMC.** The posterior of four hyperparameters has no closed form, and it is neither
# Gaussian nor symmetric (variances are positive and their logs have long tails where the data
# say little). Markov chain Monte Carlo gives draws from it whatever its shape; every summary
# (means, intervals, predictive bands) is then an average over draws.

# %% [markdown]
# ## Preset
#
# `BAYES_GPDM_NOTEBOOK_PRESET` is read once, here. Unset (or `full`): 200 posterior predictive
# draws of 1,000 steps, and emcee runs until its autocorrelation-time rule says the chains are
# long enough (up to 20,000 steps). `ci`: a tiny run that only checks the notebook works; its
# chains are far too short and its diagnostics are expected to complain.

# %%
import os

import bayes_gpdm  # noqa: F401  (first: JAX float64 and the XLA flag the library needs)
from bayes_gpdm.errors import BayesGPDMError

PRESETS = {
    "full": {
        "num_draws": 200,
        "num_steps": 1000,
        "max_steps": 20_000,
        "check_every": 100,
        "prior_draws": 50,
    },
    "ci": {
        "num_draws": 8,
        "num_steps": 100,
        "max_steps": 200,
        "check_every": 100,
        "prior_draws": 8,
    },
}
PRESET = os.environ.get("BAYES_GPDM_NOTEBOOK_PRESET", "").strip().lower() or "full"
if PRESET not in PRESETS:
    raise BayesGPDMError(
        f"BAYES_GPDM_NOTEBOOK_PRESET={PRESET!r}; expected one of {sorted(PRESETS)} (unset: full)"
    )
P = PRESETS[PRESET]
print(f"preset {PRESET!r}:", P)

# %%
import tempfile
from pathlib import Path

import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from bayes_gpdm.contacts import contact_effectors, contact_signals
from bayes_gpdm.dynamics.kernels import GPDM_PARAMS
from bayes_gpdm.dynamics.model import close_cycles, fit_dynamics, stack_transitions
from bayes_gpdm.features.pose import encode
from bayes_gpdm.inference import (
    default_priors,
    prior_predictive_rollouts,
    sample_gpdm,
    sample_prior,
    save_netcdf,
    summarize,
)
from bayes_gpdm.kinematics.fk import point_index
from bayes_gpdm.latent.pca import fit_pca, project
from bayes_gpdm.metrics import foot_skating
from bayes_gpdm.motion.deepmimic import load_clip
from bayes_gpdm.predictive import rollouts_over_draws, transition_set
from bayes_gpdm.predictive.feet import decode_latents, foot_bands, posterior_summary
from bayes_gpdm.report.palette import (
    model_colours,
    neutral_colour,
    quantile_band_colours,
    state_colours,
)

SEED = 0  # every random step below derives from this seed

# %% [markdown]
# ## 1. The data: the walk's latent transitions
#
# As in notebook 01: pose features, a 3-component PCA, the latent trajectory $Z$, and its
# transitions $Z_- \to Z_+$ (39 of them, the cyclic clip's wrap transition included). We also
# fit the maximum-likelihood $\theta$ to mark it on the plots.

# %%
walk = load_clip("walk")
features = encode(walk)
lmap = fit_pca(features.values, 3)
Z = np.asarray(project(lmap, jnp.asarray(features.values)))
X, Y = stack_transitions(close_cycles([Z], walk.loop))
ml = fit_dynamics(X, Y)
print(f"{X.shape[0]} transitions in {X.shape[1]} latent dimensions")
print("maximum-likelihood theta:", {k: round(float(v), 3) for k, v in ml.theta.items()})

# %% [markdown]
# ## 2. Priors
#
# Each hyperparameter gets a normal prior on its log (a log-normal prior on the value). The GP
# likelihood does not change if the data and the variances are rescaled together, so a prior
# only makes sense relative to the data's scale: `default_priors` centres each prior on a
# data-driven value (the variances on the mean square of the targets, the lengthscale on the
# median distance between inputs, the noise at 1 % of the signal) with wide spreads (sd 2 on
# the log scale for the variances, a factor of about 50 either way at 95 %; sd 1.5 for the
# lengthscale).

# %%
priors = default_priors(X, Y)
pd.DataFrame(
    {
        name: {"prior mean (log)": p.mean, "prior sd (log)": p.sd, "ML value (log)": ml.theta[name]}
        for name, p in priors.items()
    }
).T.round(3)

# %% [markdown]
# **Prior predictive check.** What dynamics do these priors allow? For $\theta$ drawn from the
# prior, condition the GP on the walk's transitions and roll its mean out from the first frame.
# If most draws keep cycling near the data, the priors do not fight the data; draws that
# freeze or blow up show what else the prior allows.

# %%
key = jax.random.key(SEED)
prior_draws = sample_prior(priors, jax.random.fold_in(key, 0), 2000)
prior_rollouts = np.asarray(
    prior_predictive_rollouts(
        priors, jax.random.fold_in(key, 1), X, Y, Z[0], P["prior_draws"], P["num_steps"]
    )
)
dt = walk.frame_time
fig, axes = plt.subplots(1, 2, figsize=(11, 3.5))
t = np.arange(P["num_steps"]) * dt
for r in prior_rollouts:
    axes[0].plot(t, r[:, 0], lw=0.6, alpha=0.5, color=model_colours()["unswitched"])
axes[0].plot(np.arange(len(Z)) * dt, Z[:, 0], color="k", lw=2, label="training latents (one cycle)")
axes[0].set_xlabel("time (s)")
axes[0].set_ylabel("z1 (PCA units)")
axes[0].set_title(f"prior predictive mean rollouts ({P['prior_draws']} draws)")
axes[0].legend(fontsize=8)
for name, c in state_colours(GPDM_PARAMS).items():  # a categorical palette, any names
    axes[1].hist(
        np.asarray(prior_draws[name]), bins=40, histtype="step", lw=1.2, color=c, label=name
    )
axes[1].set_xlabel("log hyperparameter (log of variance in PCA units², or of length)")
axes[1].set_ylabel("prior draws (count)")
axes[1].legend(fontsize=7)
fig.tight_layout()

# %% [markdown]
# ## 3. Sampling the posterior with emcee
#
# emcee's affine-invariant ensemble sampler moves a set of *walkers* together (here 16: four
# per dimension); each proposal for one walker is a stretch along the line to another walker,
# so it adapts to correlated and badly scaled posteriors without tuning. Because the walkers
# of one ensemble are coupled, they are **not** independent chains. `sample_gpdm` therefore
# runs **four independent ensembles** (each from its own random ball around the MAP, each with
# its own seed) and treats each ensemble as one chain for R-hat. The four ensembles are one
# emcee sampler whose move draws each walker's partner from its own ensemble only, so every call
# of the log density evaluates half of all 64 walkers at once while the ensembles never mix.
#
# **How long to run.** Each run is measured by the integrated autocorrelation time $\tau$: the
# number of steps after which a walker has "forgotten" where it was. Sampling continues in
# chunks until, for every hyperparameter, R-hat over the ensembles is at most 1.01, the bulk
# ESS (each ensemble's walkers read one after another) is at least 400, $\tau$ has stabilised
# (within 5 % between checks) and the run is at least $10\,\tau$ long; then the first $2\tau$
# steps are discarded as burn-in and every $\tau/2$-th step is kept.

# %%
result = sample_gpdm(
    [(X, Y)],
    seed=SEED,
    priors=priors,
    num_ensembles=4,
    max_steps=P["max_steps"],
    check_every=P["check_every"],
    warn=False,
)
print(
    f"{result.num_ensembles} ensembles x {result.num_walkers} walkers, "
    f"{result.num_steps} steps each (burn {result.burn}, thin {result.thin}), "
    f"stopping rule met: {result.converged}; {result.chains.shape[1]} draws per ensemble kept"
)
print(f"sampling {result.wall_time:.1f} s, compiling {result.compile_time:.1f} s")

# %% [markdown]
# ## 4. Diagnostics
#
# * **R-hat** (rank-normalised split $\hat R$) compares the spread within each chain (here:
#   ensemble) with the spread between them. If all four ensembles sample the same distribution
#   it is 1; we ask for $\hat R < 1.01$.
# * **ESS** (effective sample size): how many *independent* draws the correlated draws are
#   worth, for the bulk of the distribution and for its tails. Posterior means are accurate to
#   about $\mathrm{sd}/\sqrt{\mathrm{ESS}}$ (the Monte Carlo standard error, `mcse_mean`); we
#   ask for ESS ≥ 400.
# * **τ** and `ess_tau`: emcee's own estimate, walkers × kept steps / τ over all ensembles.
# * **acceptance**: the fraction of accepted stretch moves per walker; near 0 means stuck
#   walkers, near 1 a flat posterior.
#
# `summarize` computes all of them (with arviz) and lists every failed check. The `ci` preset
# stops far too early, so expect warnings there; the full preset should list none.

# %%
summary = summarize(result)
print("warnings:", *(summary.warnings or ["none"]), sep="\n  ")
pd.DataFrame(summary.table).T.round(3)

# %%
fig, axes = plt.subplots(len(result.names), 1, figsize=(9, 1.8 * len(result.names)), sharex=True)
for j, (ax, name) in enumerate(zip(axes, result.names, strict=True)):
    for k, c in enumerate(
        state_colours([f"ensemble {k}" for k in range(result.num_ensembles)]).values()
    ):
        # one walker per ensemble, in kept-step order (draw = step * num_walkers + walker)
        ax.plot(result.chains[k, :: result.num_walkers, j], lw=0.8, color=c, label=f"ensemble {k}")
    ax.set_ylabel(f"{name}\n(log units)", fontsize=8)
axes[0].legend(fontsize=7, ncol=4)
axes[-1].set_xlabel("kept step (count, after burn-in and thinning)")
fig.suptitle("trace of walker 0 of every ensemble")
fig.tight_layout()

# %% [markdown]
# ## 5. Corner plot
#
# The diagonal shows each hyperparameter's marginal posterior (histogram) against its prior
# (line); the panels below the diagonal show pairs of draws, where correlations appear. The
# maximum-likelihood point is marked. A posterior much narrower than its prior means the data
# determine that hyperparameter; one that follows its prior means they do not.

# %%
draws = result.theta_draws()
flat = {k: np.asarray(v).ravel() for k, v in draws.items()}
names = list(GPDM_PARAMS)
n = len(names)
fig, axes = plt.subplots(n, n, figsize=(9, 9))
col = model_colours()["unswitched"]
for i, yi in enumerate(names):
    for j, xj in enumerate(names):
        ax = axes[i, j]
        if j > i:
            ax.set_axis_off()
            continue
        if i == j:
            ax.hist(flat[xj], bins=30, density=True, color=col, alpha=0.7)
            p = priors[xj]
            lo, hi = ax.get_xlim()
            grid = np.linspace(lo, hi, 200)
            dens = np.exp(-0.5 * ((grid - p.mean) / p.sd) ** 2) / (p.sd * np.sqrt(2 * np.pi))
            ax.plot(grid, dens, color=neutral_colour(), lw=1.2)
            ax.axvline(float(ml.theta[xj]), color="k", ls=":", lw=1)
            ax.set_yticks([])
        else:
            ax.plot(flat[xj], flat[yi], ".", ms=1.5, alpha=0.3, color=col)
            ax.plot(float(ml.theta[xj]), float(ml.theta[yi]), "x", color="k", ms=6)
        if i == n - 1:
            ax.set_xlabel(f"{xj} (log)", fontsize=8)
        if j == 0 and i > 0:
            ax.set_ylabel(f"{yi} (log)", fontsize=8)
fig.suptitle("posterior of the log hyperparameters (line: prior; x and dotted: ML)")
fig.tight_layout()

# %% [markdown]
# ## 6. Posterior predictive foot bands
#
# Pick `num_draws` posterior draws of $\theta$. For each one, generate a trajectory of
# `num_steps` steps from the first frame, in two ways:
#
# * **mean rollouts**, $z_{t+1} = \mu_\theta(z_t)$: the paper's generator under that draw's
#   $\theta$; the spread across draws is the *hyperparameter* uncertainty alone;
# * **simulations**: a draw of the dynamics *function* $g$ along the path, consistent with
#   itself (the value at a point the path revisits is nearly the same as before), plus the
#   process noise. Their spread adds the GP's own uncertainty about $g$ to that of $\theta$.
#
# Each trajectory is decoded to world feet, and at every time the 5/25/50/75/95 % quantiles
# over draws give the bands. A narrow band that repeats the training clip's step pattern is a
# confident, faithful generator; a band that widens or drifts shows where the model does not
# know.

# %%
rng = np.random.default_rng(SEED)
total = flat[names[0]].size
pick = rng.choice(total, size=P["num_draws"], replace=P["num_draws"] > total)
theta_draws = {k: v[pick] for k, v in flat.items()}
data = transition_set([(X, Y)])
kinds = {
    "mean rollouts": rollouts_over_draws(theta_draws, data, Z[0], P["num_steps"], kind="mean"),
    "simulations": rollouts_over_draws(
        theta_draws, data, Z[0], P["num_steps"], kind="simulate", key=jax.random.fold_in(key, 2)
    ),
}
effectors = contact_effectors(walk)
feet = {e: point_index(features.layout.skeleton, e) for e in ("left_foot", "right_foot")}
positions = {
    kind: decode_latents(lmap, features.layout, features.origin, pd_.latents)
    for kind, pd_ in kinds.items()
}
bands = {kind: foot_bands(pos, feet) for kind, pos in positions.items()}

# %%
band_col = quantile_band_colours()
ts = np.arange(P["num_steps"]) * dt
fig, axes = plt.subplots(2, 2, figsize=(11, 5.5), sharex=True)
for r, kind in enumerate(bands):
    for c, foot in enumerate(feet):
        ax = axes[r, c]
        q = bands[kind][foot]["height"]  # (5 quantiles, steps)
        ax.fill_between(ts, q[0], q[4], color=band_col["q05_q95"], label="5–95 %")
        ax.fill_between(ts, q[1], q[3], color=band_col["q25_q75"], label="25–75 %")
        ax.plot(ts, q[2], color=band_col["median"], lw=1.0, label="median")
        ax.set_ylim(-0.05, 0.4)  # a walking foot stays within this range; diverged draws leave it
        ax.set_title(f"{foot}: {kind}", fontsize=9)
        if c == 0:
            ax.set_ylabel("foot height (m)")
        if r == 1:
            ax.set_xlabel("time (s)")
axes[0, 0].legend(fontsize=7)
fig.suptitle(f"posterior predictive foot height, {P['num_draws']} draws of theta")
fig.tight_layout()
for kind, pos in positions.items():
    heights_k = pos[:, :, list(feet.values()), 1]
    gone = np.any((heights_k < -1.0) | (heights_k > 3.0), axis=(1, 2))
    print(f"{kind}: {int(gone.sum())} of {len(gone)} draws leave the floor's neighbourhood")

# %% [markdown]
# A draw whose foot ends up kilometres away has not found a strange gait: its trajectory left
# the region of the training data, where the linear part of the kernel extrapolates and the
# latent point runs off. Such draws are part of the posterior predictive (the data do not rule
# out those hyperparameters), and the quantile bands show them honestly as a widening 5–95 %
# band. Mean rollouts stay on the loop more often than simulations, which add noise at every
# step.

# %% [markdown]
# The same draws, summarised as numbers: per draw, the foot-skating ratio (as in notebook 01:
# fraction of transitions where a foot point within 5 cm of its resting height moves faster
# than 0.5 m/s), then its posterior mean, sd and central 50 % / 90 % intervals over draws.

# %%
heights, _ = contact_signals(walk, effectors)
rest = np.percentile(heights, 5.0, axis=0)  # resting heights of the training clip (m)
idx = [point_index(features.layout.skeleton, e) for e in effectors]
skating = {
    kind: foot_skating(pos[:, :, idx], dt, rest_heights=rest)["any_skating_ratio"]
    for kind, pos in positions.items()
}
pd.DataFrame({kind: posterior_summary(v) for kind, v in skating.items()}).T

# %% [markdown]
# ## 7. Keeping the chains
#
# The draws, their log densities and every diagnostic's inputs go into an arviz
# `InferenceData`, saved as NetCDF (atomically: a temporary file, then a rename). Any arviz
# tool reads it back.

# %%
out_dir = Path(tempfile.mkdtemp(prefix="bayes_gpdm_02_"))
save_netcdf(result.to_inference_data(), out_dir / "walk_unswitched_theta.nc")
print("saved", out_dir / "walk_unswitched_theta.nc")

# %% [markdown]
# ## Limitations
#
# * The latent trajectory is held at its PCA values, as if it were observed. It is not: it is
#   the projection of noisy poses through a lossy map. Notebook 03 samples it together with
#   $\theta$.
# * Bands are per time step: they say where a foot is likely to be at time $t$, not which
#   whole trajectories are likely (for those, look at individual draws).
# * With 39 frames, the priors matter for the poorly determined hyperparameters; compare the
#   corner plot's histograms with the prior curves before trusting a conclusion about them.
