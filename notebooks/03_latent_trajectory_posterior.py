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
# # 03 · The posterior of the latent trajectory, with NUTS
#
# Notebooks 01 and 02 treated the latent trajectory $Z$ as known: the PCA projection of the
# poses. It is not observed; it is the model's explanation of the poses. The GPDM read as a
# probabilistic model (Wang, Fleet & Hertzmann) has the poses observed through the latent map
# with noise, and the latent points tied together by the GP dynamics:
#
# $$
# q_t = f^{-1}(z_t) + \varepsilon_t,\quad \varepsilon_t \sim N(0, \sigma_q^2 I),\qquad
# p(Z \mid \theta) = N(z_1; 0, I)\; p(Z_+ \mid Z_-, \theta).
# $$
#
# Here the map $f^{-1}$ stays **fixed** at the PCA (so the latent space cannot rotate or
# rescale; the posterior has no symmetries to wander along) and we sample everything else
# jointly: the 39 × 3 latent coordinates $Z$, the four kernel hyperparameters $\theta$ and the
# observation noise $\log \sigma_q^2$, 122 numbers in all.
#
# **Why NUTS here, and not emcee.** An ensemble sampler needs many more walkers than
# dimensions and its moves become inefficient in a hundred dimensions. The No-U-Turn Sampler
# (Hamiltonian Monte Carlo with an adaptive path length) uses the *gradient* of the log
# density, which JAX gives us exactly, and scales to this size. We then ask two questions:
# how uncertain is the latent trajectory, and what does that uncertainty do to the feet?

# %% [markdown]
# ## Preset
#
# `BAYES_GPDM_NOTEBOOK_PRESET` is read once, here. Unset (or `full`): 4 chains of 1,000 warmup
# and 1,000 kept NUTS steps, 200 posterior predictive draws of 1,000 steps, and an emcee run
# of the fixed-latent posterior by its stopping rule. `ci`: tiny chains that only check the
# notebook runs; their diagnostics are expected to fail.

# %%
import os

import bayes_gpdm  # noqa: F401  (first: JAX float64 and the XLA flag the library needs)
from bayes_gpdm.errors import BayesGPDMError

PRESETS = {
    "full": {
        "num_warmup": 1000,
        "num_samples": 1000,
        "max_num_doublings": 10,
        "map_max_iter": 2000,
        "num_draws": 200,
        "num_steps": 1000,
        "emcee_max_steps": 20_000,
    },
    "ci": {
        "num_warmup": 100,
        "num_samples": 50,
        "max_num_doublings": 6,
        "map_max_iter": 100,
        "num_draws": 8,
        "num_steps": 100,
        "emcee_max_steps": 200,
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
import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from IPython.display import display

from bayes_gpdm.contacts import contact_effectors, contact_signals
from bayes_gpdm.dynamics.model import close_cycles, stack_transitions
from bayes_gpdm.features.pose import encode, feature_kinematics
from bayes_gpdm.inference import LogNormalPrior, default_priors, log_prior, sample_gpdm, summarize
from bayes_gpdm.inference.latent import (
    latent_map_point,
    make_latent_logdensity,
    sample_latent_posterior,
)
from bayes_gpdm.kinematics.fk import point_index
from bayes_gpdm.latent.pca import fit_pca, project, reconstruct
from bayes_gpdm.metrics import foot_skating
from bayes_gpdm.motion.deepmimic import load_clip
from bayes_gpdm.dynamics.theta import by_state
from bayes_gpdm.predictive import mean_rollout, rollouts_over_draws, transition_set
from bayes_gpdm.predictive.feet import decode_latents, foot_bands, posterior_summary
from bayes_gpdm.report.palette import (
    model_colours,
    neutral_colour,
    quantile_band_colours,
    state_colours,
)

SEED = 0  # every random step below derives from this seed

# %% [markdown]
# ## 1. The model and its priors
#
# The hyperparameter priors are those of notebook 02 (`default_priors`, centred on the scales
# of the PCA transitions). The observation noise $\log \sigma_q^2$ gets a normal prior centred
# on the log of the PCA's mean squared residual (how far the poses are from their 3-component
# reconstruction) with sd 2: a factor of $e^{\pm 4}$ either way at 95 %.
# `make_latent_logdensity` returns the joint log density as a pure JAX function of a position
# `{"Z", "theta", "log_obs_noise"}` (it returns $-\infty$, never NaN, where a Cholesky
# factorisation fails) and a starting position at the PCA latents.

# %%
walk = load_clip("walk")
features = encode(walk)
Q = features.values
lmap = fit_pca(Q, 3)
Z = np.asarray(project(lmap, jnp.asarray(Q)))  # the PCA latents: the fixed Z of notebook 02
X_pca, Y_pca = stack_transitions(close_cycles([Z], walk.loop))
priors = default_priors(X_pca, Y_pca)
residual = Q - np.asarray(reconstruct(lmap, jnp.asarray(Z)))
noise_prior = LogNormalPrior(float(np.log(np.mean(residual**2))), 2.0)
print(f"observation-noise prior: log sigma_q^2 ~ N({noise_prior.mean:.2f}, {noise_prior.sd}^2)")

logdensity, initial = make_latent_logdensity(
    Q,
    lmap,
    cyclic=walk.loop,
    log_prior_theta=lambda theta: log_prior(theta, priors),
    log_prior_noise=noise_prior.log_prob,
)

# %% [markdown]
# ## 2. The MAP point, and why the chains do not start there
#
# The classical GPDM is the *maximum a posteriori* (MAP) point of this density, found by
# L-BFGS. Watch the dynamics noise $\log\sigma^2$ (`log_noise_variance`) at the MAP against
# its value with the latents held at the PCA (about −4.6 in notebook 02): with the latent
# points free to move, the GP can bend the trajectory so that every transition is explained
# with almost no noise, and the density keeps rising as the noise shrinks. This is the GPDM's
# well-known tendency to overfit (Wang, Fleet & Hertzmann; their "balanced" GPDM reweights the
# dynamics term to counter it). Averaging over the posterior instead of maximising is the
# Bayesian answer, but it means the MAP is a poor start for sampling: it sits in a corner of
# extreme curvature, where NUTS needs tiny steps and very long trajectories.

# %%
map_point = latent_map_point(logdensity, initial, max_iter=P["map_max_iter"])
print(
    f"MAP: log density {map_point.log_density:.1f} (PCA start: {float(logdensity(initial)):.1f}) "
    f"after {map_point.nit} L-BFGS iterations (converged: {map_point.success})"
)
print("MAP theta:", {k: round(float(v), 2) for k, v in map_point.position["theta"].items()})

# %% [markdown]
# **NUTS.** Each of the four chains starts at the PCA latents (with the data-driven $\theta$
# and the residual's $\sigma_q$) plus a little jitter, adapts its step size and a diagonal
# mass matrix during warmup (Stan's window adaptation), then keeps `num_samples` draws. A
# trajectory doubles at most `max_num_doublings` times ($2^{10}$ leapfrog steps by default).
# The four chains are independent, so R-hat between them is meaningful.

# %%
posterior = sample_latent_posterior(
    logdensity,
    initial,
    key=jax.random.key(SEED),
    num_chains=4,
    num_warmup=P["num_warmup"],
    num_samples=P["num_samples"],
    max_num_doublings=P["max_num_doublings"],
)
print(
    f"NUTS: 4 chains x ({P['num_warmup']} warmup + {P['num_samples']} draws) in "
    f"{posterior.wall_time_s:.1f} s (of which compiling {posterior.compile_time_s:.1f} s)"
)

# %% [markdown]
# ## 3. Diagnostics
#
# NUTS has two diagnostics of its own, per chain:
#
# * **divergences**: transitions where the numerical integration of the Hamiltonian blew up,
#   a sign of curvature the step size cannot follow (e.g. a funnel between a variance and the
#   values it scales). Any divergence after warmup means the draws may be biased near there.
# * **E-BFMI** (energy Bayesian fraction of missing information): how well resampling the
#   momentum explores the energy levels; below 0.3 the chain moves between levels too slowly.
#
# Then the general ones, over all 122 coordinates: R-hat (< 1.01) and bulk / tail ESS
# (≥ 400), from `summarize`, exactly as for emcee in notebook 02. The table lists $\theta$ and
# $\log\sigma_q^2$, and the worst values over the 117 latent coordinates.

# %%
stats = posterior.stats
pd.DataFrame(
    {
        "divergent (sampling)": stats.num_divergent,
        "divergent (warmup)": stats.num_warmup_divergent,
        "acceptance": stats.acceptance_rate,
        "leapfrog steps (mean)": stats.mean_num_steps,
        "step size": stats.step_size,
        "E-BFMI": stats.ebfmi,
    },
    index=[f"chain {c}" for c in range(len(stats.ebfmi))],
).round(3)

# %%
summary = summarize(posterior.to_inference_data())
table = pd.DataFrame(summary.table).T
is_x = table.index.str.startswith("Z[")
worst_x = pd.DataFrame(
    {
        "max r_hat over Z": [table.loc[is_x, "r_hat"].max()],
        "min ess_bulk over Z": [table.loc[is_x, "ess_bulk"].min()],
        "min ess_tail over Z": [table.loc[is_x, "ess_tail"].min()],
    }
)
print("failed checks:", len(summary.warnings))
for w in summary.warnings:
    print("  -", w if len(w) < 240 else w[:240] + " ...")
display(table.loc[~is_x, ["mean", "sd", "r_hat", "ess_bulk", "ess_tail", "mcse_mean"]].round(3))
worst_x.round(3)

# %% [markdown]
# ## 4. How uncertain is the latent trajectory?
#
# Each posterior draw is a whole latent trajectory. Below, the first two coordinates of a few
# dozen draws, over the PCA latents. The spread is the model's statement of how well the poses
# and the dynamics together determine where the walk is in latent space.

# %%
Z_draws = np.asarray(posterior.samples["Z"]).reshape(-1, *Z.shape)  # (chains * draws, N, 3)
theta_post = {k: np.asarray(v).ravel() for k, v in posterior.samples["theta"].items()}
rng = np.random.default_rng(SEED)
fig, axes = plt.subplots(1, 2, figsize=(10, 4))
col = model_colours()["unswitched"]
for m in rng.choice(len(Z_draws), size=min(40, len(Z_draws)), replace=False):
    axes[0].plot(Z_draws[m, :, 0], Z_draws[m, :, 1], lw=0.5, alpha=0.4, color=col)
axes[0].plot(Z[:, 0], Z[:, 1], "o-", ms=3, lw=1, color="k", label="PCA latents")
axes[0].set_xlabel("z1 (PCA units)")
axes[0].set_ylabel("z2 (PCA units)")
axes[0].legend(fontsize=8)
axes[0].set_title("posterior draws of the latent trajectory")
sd = Z_draws.std(axis=0)  # (N, 3)
for j, c in enumerate(state_colours(("z1", "z2", "z3")).values()):
    axes[1].plot(np.arange(len(Z)) * walk.frame_time, sd[:, j], color=c, label=f"z{j + 1}")
axes[1].set_xlabel("time in the clip (s)")
axes[1].set_ylabel("posterior sd (PCA units)")
axes[1].legend(fontsize=8)
axes[1].set_title("posterior sd of each latent coordinate")
fig.tight_layout()

# %% [markdown]
# ## 5. How it changes the foot spread
#
# **The reconstruction spread.** Decode each posterior draw of $Z$ through $f^{-1}$ and
# kinematics: the spread of the feet across draws at each frame is the uncertainty about the
# pose the model *attributes* to the clip. It is to be read against the gap between the clip
# and its PCA reconstruction (the feet of a 3-component reconstruction are already a few
# centimetres off).

# %%
layout, origin = features.layout, features.origin
dt = walk.frame_time
feet = {e: point_index(layout.skeleton, e) for e in ("left_foot", "right_foot")}
recon_draws = decode_latents(lmap, layout, origin, Z_draws)  # (draws, N, points, 3)
truth = np.asarray(feature_kinematics(layout)(jnp.asarray(Q), jnp.asarray(origin)))
pca_rec = decode_latents(lmap, layout, origin, Z[None])[0]
band_col = quantile_band_colours()
t = np.arange(len(Z)) * dt
fig, axes = plt.subplots(1, 2, figsize=(11, 3.5), sharey=True)
for ax, (foot, i) in zip(axes, feet.items(), strict=True):
    q = foot_bands(recon_draws, {foot: i})[foot]["height"]
    ax.fill_between(t, q[0], q[4], color=band_col["q05_q95"], label="posterior 5–95 %")
    ax.fill_between(t, q[1], q[3], color=band_col["q25_q75"], label="posterior 25–75 %")
    ax.plot(t, truth[:, i, 1], color="k", lw=1.5, label="clip")
    ax.plot(t, pca_rec[:, i, 1], "--", color=neutral_colour(), lw=1.5, label="PCA reconstruction")
    ax.set_title(foot, fontsize=9)
    ax.set_xlabel("time in the clip (s)")
axes[0].set_ylabel("foot height (m)")
axes[0].legend(fontsize=7)
fig.suptitle("reconstruction spread: the clip's feet under posterior draws of Z")
fig.tight_layout()
spread_cm = 100 * recon_draws[:, :, list(feet.values())].std(axis=0)  # (N, 2 feet, 3) in cm
print(f"mean posterior sd of a foot coordinate over the clip: {spread_cm.mean():.2f} cm")

# %% [markdown]
# **The rollout spread.** Now generate new motion. For each posterior draw $m$ take its
# latent trajectory $Z^{(m)}$ (the GP is conditioned on *its* transitions), its
# hyperparameters $\theta^{(m)}$, and start the mean rollout at its own first point
# $z_1^{(m)}$. We compare this with the fixed-latent posterior of notebook 02: $\theta$ from
# emcee with $Z$ held at the PCA latents, every rollout from the same start. Both use mean
# rollouts, so the difference between the two bands is exactly the effect of no longer
# pretending the latent trajectory is known.
#
# Each draw has its own training set, so we vmap the library's pure `mean_rollout` over draws
# of (θ, transitions, start) ourselves: one compiled call for all draws.

# %%
pick = rng.choice(len(Z_draws), size=P["num_draws"], replace=P["num_draws"] > len(Z_draws))
per_draw = [
    transition_set([stack_transitions(close_cycles([Z_draws[m]], walk.loop))]) for m in pick
]
data_batch = jax.tree_util.tree_map(lambda *leaves: jnp.stack(leaves), *per_draw)
theta_batch = {k: jnp.asarray(v[pick]) for k, v in theta_post.items()}
starts = jnp.asarray(Z_draws[pick, 0])


@jax.jit
def joint_rollouts(theta, data, z0):
    def one(th, d, z):
        return mean_rollout(by_state(th, 1), d, z, P["num_steps"])[0]

    return jax.vmap(one)(theta, data, z0)


latents_joint = np.asarray(joint_rollouts(theta_batch, data_batch, starts))

fixed = sample_gpdm(
    [(X_pca, Y_pca)],
    seed=SEED,
    priors=priors,
    max_steps=P["emcee_max_steps"],
    warn=False,
)
flat = {k: np.asarray(v).ravel() for k, v in fixed.theta_draws().items()}
take = rng.choice(flat["log_noise_variance"].size, size=P["num_draws"], replace=False)
latents_fixed = rollouts_over_draws(
    {k: v[take] for k, v in flat.items()},
    transition_set([(X_pca, Y_pca)]),
    Z[0],
    P["num_steps"],
    kind="mean",
).latents
positions = {
    "fixed latents (θ posterior, notebook 02)": decode_latents(lmap, layout, origin, latents_fixed),
    "latent posterior (Z, θ, σ_q jointly)": decode_latents(lmap, layout, origin, latents_joint),
}

# %%
ts = np.arange(P["num_steps"]) * dt
fig, axes = plt.subplots(2, 1, figsize=(10, 5.5), sharex=True)
foot, i = "left_foot", feet["left_foot"]
for ax, (name, pos) in zip(axes, positions.items(), strict=True):
    q = foot_bands(pos, {foot: i})[foot]["height"]
    ax.fill_between(ts, q[0], q[4], color=band_col["q05_q95"], label="5–95 %")
    ax.fill_between(ts, q[1], q[3], color=band_col["q25_q75"], label="25–75 %")
    ax.plot(ts, q[2], color=band_col["median"], lw=1.2, label="median")
    ax.set_ylim(-0.05, 0.4)  # a walking foot stays within this range; diverged draws leave it
    ax.set_title(name, fontsize=9)
    ax.set_ylabel("left foot height (m)")
axes[0].legend(fontsize=7)
axes[-1].set_xlabel("time (s)")
fig.suptitle(f"mean rollouts under {P['num_draws']} posterior draws")
fig.tight_layout()

# %% [markdown]
# The same comparison in numbers: the width of the 5–95 % band of foot height (its median
# over time and both feet, so that a few diverging draws do not dominate it), and the
# posterior of the foot-skating ratio.

# %%
effectors = contact_effectors(walk)
heights, _ = contact_signals(walk, effectors)
rest = np.percentile(heights, 5.0, axis=0)  # resting heights of the training clip (m)
idx = [point_index(layout.skeleton, e) for e in effectors]
rows = {}
for name, pos in positions.items():
    q = np.percentile(pos[:, :, list(feet.values()), 1], [5, 95], axis=0)
    skate = foot_skating(pos[:, :, idx], dt, rest_heights=rest)["any_skating_ratio"]
    s = posterior_summary(skate)
    rows[name] = {
        "foot height band 5–95 % (cm, median over time)": 100 * float(np.median(q[1] - q[0])),
        "foot skating ratio, posterior mean": s["mean"],
        "foot skating ratio, 90 % interval": s["ci90"],
    }
pd.DataFrame(rows).T

# %% [markdown]
# ## What to take from this
#
# Two effects pull in opposite directions, and the table says which one wins on this clip:
#
# * **uncertainty about the latents widens the bands.** Each draw conditions its GP on a
#   different trajectory and starts from a different $z_1$; if the fixed-latent band is the
#   narrower one, notebook 02 was overconfident by treating the PCA latents as data;
# * **free latents shrink the dynamics noise.** The posterior of `log_noise_variance` sits
#   below its fixed-latent value (the overfitting seen at the MAP, tempered by averaging), so
#   each draw's GP is more certain about its own trajectory, which narrows the bands.
#
# The dynamics noise under both posteriors:

# %%
pd.DataFrame(
    {
        "fixed latents (emcee)": posterior_summary(flat["log_noise_variance"]),
        "latent posterior (NUTS)": posterior_summary(theta_post["log_noise_variance"]),
    }
).T[["mean", "sd", "median", "ci90"]]

# %% [markdown]
# ## Limitations
#
# * The latent map stays fixed at the PCA. Learning it too (the full GPDM) brings back
#   rotations and scalings of the latent space that make the posterior much harder to sample.
# * A 3-dimensional latent space loses information: the PCA reconstruction already skates.
# * One clip of 39 frames. More cycles (or several walks, see `bayes_gpdm.bench`) shrink the
#   spread; one cycle is the hardest case for the dynamics.
# * Switched dynamics work the same way (`make_latent_logdensity(..., states=labels.states)`
#   with fixed labels); this notebook keeps to the unswitched model to stay short.
