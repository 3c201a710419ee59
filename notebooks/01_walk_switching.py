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
# # 01 · The walk: contacts, a latent space, and switched vs unswitched GP dynamics
#
# This notebook reproduces the core experiment of Rémillard & Kry, *Modeling Human Motion and
# Contact with Gaussian Processes*, on the walk clip bundled with pybullet, with the maximum
# likelihood (point-estimate) fits. Notebooks 02 and 03 then put posteriors on what is fitted
# here; notebook 04 runs everything on a file of your own.
#
# **What a GPDM is.** A Gaussian-process dynamical model describes a motion in three pieces:
#
# 1. a *pose vector* $q_t$ per frame (joint angles, root height and root velocities: 34 numbers
#    for this humanoid);
# 2. a *latent map* $f$ from poses to a low-dimensional latent point $z_t = f(q_t)$ and back,
#    $q_t \approx f^{-1}(z_t)$. Here $f$ is PCA with $d = 3$ components, as in the paper: the
#    walk is nearly a closed loop in three dimensions;
# 3. *latent dynamics* $z_{t+1} = g(z_t) + \varepsilon_t$, where the unknown function $g$ has a
#    Gaussian-process prior with an RBF + linear kernel and $\varepsilon_t$ is white noise. Given
#    the training transitions $z_t \to z_{t+1}$ (the inputs $Z_-$ and targets $Z_+$ of
#    `docs/notation.md`), the GP posterior mean $\mu(z)$ predicts the next latent point from
#    any point $z$.
#
# New motion is *generated* by a mean rollout, $z_{t+1} = \mu(z_t)$ from the first frame,
# decoded by $f^{-1}$ to poses, and the root velocities are integrated into a path in the world.
#
# **Why switching.** Walking alternates between contact states: left foot down, right foot down,
# both down (double support). One smooth GP has to blend the dynamics of all of them, and the
# blend is where feet slide along the floor (*foot skating*). The switched model fits one GP
# per contact state and a GP *classifier* that says, from $z_t$ alone, which state the motion is
# in; the rollout then uses the GP of the predicted state at every step.

# %% [markdown]
# ## Preset
#
# Every notebook of this folder reads the environment variable `BAYES_GPDM_NOTEBOOK_PRESET`
# once, here. Unset (or `full`) gives the researcher's setting: the paper's 1,000-step
# rollouts. `ci` is a tiny setting that only checks the notebook runs end to end (the
# continuous-integration tests use it); its numbers are not meant to be read.

# %%
import os

import bayes_gpdm  # noqa: F401  (first: JAX float64 and the XLA flag the library needs)
from bayes_gpdm.errors import BayesGPDMError

PRESETS = {
    "full": {"num_steps": 1000},
    "ci": {"num_steps": 120},
}
PRESET = os.environ.get("BAYES_GPDM_NOTEBOOK_PRESET", "").strip().lower() or "full"
if PRESET not in PRESETS:
    raise BayesGPDMError(
        f"BAYES_GPDM_NOTEBOOK_PRESET={PRESET!r}; expected one of {sorted(PRESETS)} (unset: full)"
    )
NUM_STEPS = PRESETS[PRESET]["num_steps"]
print(f"preset {PRESET!r}: rollouts of {NUM_STEPS} steps")

# %%
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from bayes_gpdm.experiment.fit import CompareSettings, Rollout, fit_models, generate, rollout_metrics
from bayes_gpdm.contacts import contact_signals, label_contacts, state_summary
from bayes_gpdm.features.pose import PoseFeatures, encode, feature_kinematics
from bayes_gpdm.kinematics.fk import point_index
from bayes_gpdm.latent.figure1 import foot_error_by_dimension
from bayes_gpdm.latent.pca import fit_pca, project, reconstruct
from bayes_gpdm.motion.deepmimic import load_clip
from bayes_gpdm.predictive.feet import decode_latents
from bayes_gpdm.report.palette import model_colours, neutral_colour, state_colours

# %% [markdown]
# ## 1. The clip
#
# `load_clip("walk")` reads the DeepMimic walk from the installed pybullet package: one gait
# cycle (two steps) at 30 frames per second, marked as cyclic, so its last frame leads back to
# its first. All lengths are in metres, times in seconds, angles in radians, and y is up.

# %%
walk = load_clip("walk")
dt = walk.frame_time
print(
    f"{walk.name}: {walk.num_frames} frames at {walk.frame_rate:.1f} fps "
    f"({walk.num_frames * dt:.2f} s), cyclic: {walk.loop}"
)
print("joints:", ", ".join(walk.skeleton.names))
print("end effectors:", ", ".join(e.name for e in walk.skeleton.end_effectors))

# %% [markdown]
# ## 2. Contacts
#
# A foot point (ankle, toe, heel) is in contact when it is near its resting height *and* nearly
# still horizontally, with hysteresis (enter below 5 cm and 0.4 m/s, stay below 7 cm and
# 0.8 m/s) and minimum durations of 0.05 s. A side is down when any of its points is; the state
# of a frame is `left`, `right`, `both` or `none`.

# %%
labels = label_contacts(walk)
heights, _ = contact_signals(walk, labels.end_effectors)
colours = state_colours(labels.alphabet)  # one colour per state, the same in every figure
pd.DataFrame(state_summary(labels, dt, cyclic=True)).T

# %%
t = np.arange(walk.num_frames) * dt
fig, (ax, strip) = plt.subplots(
    2, 1, figsize=(8, 4), sharex=True, gridspec_kw={"height_ratios": [3, 1]}
)
for k, name in enumerate(labels.end_effectors):
    if name.endswith("_foot"):
        side = "left" if name.startswith("left") else "right"
        ls = "-" if side == "left" else "--"
        ax.plot(t, heights[:, k], lw=1.5, ls=ls, color=colours[side], label=name)
ax.set_ylabel("foot height (m)")
ax.set_title("walk: foot heights and contact states")
ax.legend(fontsize=8)
for s, name in enumerate(labels.alphabet):
    on = labels.states == s
    if on.any():
        strip.bar(t[on], 1.0, width=dt, align="edge", color=colours[name], label=name)
strip.set_yticks([])
strip.set_xlabel("time (s)")
strip.legend(fontsize=8, ncol=4, loc="upper center", bbox_to_anchor=(0.5, -0.6), frameon=False)
fig.tight_layout()

# %% [markdown]
# Double support (`both`) lasts about 0.15 s per step: 9 of the 39 frames. Keep that number in
# mind: the switched model has to learn the `both` dynamics from 9 transitions.

# %% [markdown]
# ## 3. Pose features and the latent space
#
# `encode` turns the motion into pose features $q_t$: the root height, tilt, heading rate and
# horizontal velocity in the root's own frame, and every joint's rotation as a rotation vector.
# They are exactly invertible (`decode`), so anything generated in feature space can be turned
# back into a motion.
#
# How many latent dimensions? The paper's Figure 1 reconstructs every frame from $d$ PCA
# components and measures how far the feet land from where they were (in the root's heading
# frame, so drift of the root path does not count).

# %%
features = encode(walk)
print("pose_dim:", features.layout.pose_dim)
print("first columns:", ", ".join(features.layout.columns[:8]), "...")
fig1 = foot_error_by_dimension([features])
pd.DataFrame(fig1).set_index("dims").round(3)

# %%
fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.2))
a.plot(fig1["dims"], fig1["energy"], "o-", color=neutral_colour())
a.set_xlabel("latent dimension d (count)")
a.set_ylabel("energy captured (fraction)")
b.errorbar(
    fig1["dims"],
    fig1["mean_cm"],
    yerr=fig1["two_sd_cm"],
    fmt="o-",
    capsize=3,
    color=neutral_colour(),
)
b.set_xlabel("latent dimension d (count)")
b.set_ylabel("foot error (cm), mean ± 2 sd")
for ax in (a, b):
    ax.axvline(3, ls=":", color="k", lw=1)
fig.suptitle("PCA reconstruction of the walk (Figure 1 of the paper)")
fig.tight_layout()

# %% [markdown]
# Three components keep most of the energy (the `energy` column), but the feet of the
# reconstructed poses are still centimetres off (`mean_cm`): **any** dynamics in a
# 3-dimensional PCA space inherits this error. Its effect on foot skating appears in the
# table at the end, as the `reconstruction` reference.

# %%
lmap = fit_pca(features.values, 3)
Z = np.asarray(project(lmap, jnp.asarray(features.values)))
pairs = [(0, 1), (0, 2), (1, 2)]
fig, axes = plt.subplots(1, 3, figsize=(12, 3.8))
for ax, (i, j) in zip(axes, pairs, strict=True):
    ax.plot(Z[:, i], Z[:, j], color=neutral_colour(), lw=0.8, zorder=1)
    for s, name in enumerate(labels.alphabet):
        on = labels.states == s
        if on.any():
            ax.scatter(Z[on, i], Z[on, j], s=20, color=colours[name], label=name, zorder=2)
    ax.set_xlabel(f"z{i + 1} (PCA units)")
    ax.set_ylabel(f"z{j + 1} (PCA units)")
axes[0].legend(fontsize=8)
fig.suptitle("latent trajectory of the walk, coloured by contact state")
fig.tight_layout()

# %% [markdown]
# The contact states occupy separate arcs of the loop: a classifier can tell them apart from
# $z$, which is what the switched model relies on.
#
# ## 4. Fitting both models
#
# `fit_models` does the whole fit of the paper: the PCA map, the unswitched GP (one set of
# kernel hyperparameters $\theta$ by maximum likelihood, with scaled conjugate gradients), and
# the switched model: one GP per state, each conditioned on its own transitions (by default the
# states share one $\theta$, fitted on all states together: with 9 transitions, `both` cannot
# pin down four hyperparameters alone) and a Laplace GP classifier from $z$ to the state.
# Transition $z_t \to z_{t+1}$ belongs to the state of its source frame $t$; the cyclic clip
# also gets the wrap transition from its last frame to its first.

# %%
settings = CompareSettings(num_steps=NUM_STEPS)
fm = fit_models(walk, labels, settings)
sw = fm.switched  # both models are switched GPDMs; the unswitched one has one state, "all"
print(f"unswitched: log-likelihood {fm.unswitched.log_likelihood:.1f}")
print(f"switched states {sw.alphabet}, dropped (too rare) {sw.dropped}")
print(
    f"switched: log-likelihood {sw.log_likelihood:.1f}, "
    f"classifier training accuracy {sw.train_accuracy:.2f}"
)
pd.DataFrame(
    {
        f"{name} ({state})": fit.theta
        for name in ("unswitched", "switched")
        for state, fit in zip(fm.model(name).alphabet, fm.model(name).models, strict=True)
    }
).round(3)

# %% [markdown]
# ## 5. Rollouts
#
# Both models start from the clip's first latent point and follow their GP mean for
# `NUM_STEPS` steps (1,000 in the full preset, 33 s of motion, about 26 gait cycles). A good
# generator stays on the loop; a poor one spirals in to a fixed point (the motion freezes) or
# drifts away.

# %%
rollouts = {m: generate(fm, m, NUM_STEPS) for m in ("unswitched", "switched")}
mcol = model_colours()
fig, axes = plt.subplots(1, 3, figsize=(12, 3.8))
for ax, (i, j) in zip(axes, pairs, strict=True):
    ax.plot(Z[:, i], Z[:, j], "o", ms=3, color=neutral_colour(), label="training frames")
    for (name, ro), ls in zip(rollouts.items(), ("-", "--"), strict=True):
        ax.plot(ro.latents[:, i], ro.latents[:, j], ls, lw=0.8, color=mcol[name], label=name)
    ax.set_xlabel(f"z{i + 1} (PCA units)")
    ax.set_ylabel(f"z{j + 1} (PCA units)")
axes[0].legend(fontsize=8)
fig.suptitle(f"mean rollouts of {NUM_STEPS} steps over the training loop")
fig.tight_layout()

# %% [markdown]
# Decoded, the rollouts are world motions. The left foot's height over the first seconds
# shows whether steps keep their shape; below it, the state the switched model's classifier
# chose at every step.

# %%
foot = point_index(fm.features.layout.skeleton, "left_foot")
show = min(NUM_STEPS, 150)
ts = np.arange(show) * dt
fig, (ax, strip) = plt.subplots(
    2, 1, figsize=(9, 4), sharex=True, gridspec_kw={"height_ratios": [3, 1]}
)
repeats = int(np.ceil(show / walk.num_frames))
train_h = np.tile(heights[:, labels.end_effectors.index("left_foot")], repeats)[:show]
ax.plot(ts, train_h, color=neutral_colour(), lw=2, label="training clip (repeated)")
for (name, ro), ls in zip(rollouts.items(), ("-", "--"), strict=True):
    ax.plot(ts, ro.positions[:show, foot, 1], ls, color=mcol[name], lw=1.3, label=name)
ax.set_ylabel("left foot height (m)")
ax.legend(fontsize=8)
st = rollouts["switched"].states[:show]
scol = state_colours(sw.alphabet)
for s, name in enumerate(sw.alphabet):
    on = st == s
    if on.any():
        strip.bar(ts[on], 1.0, width=dt, align="edge", color=scol[name], label=name)
strip.set_yticks([])
strip.set_xlabel("time (s)")
strip.legend(fontsize=8, ncol=4, loc="upper center", bbox_to_anchor=(0.5, -0.6), frameon=False)
fig.tight_layout()

# %% [markdown]
# ## 6. Foot skating and the other metrics
#
# Contacts on generated motion are judged against the *training clip's* resting heights: a
# foot point is in contact below 5 cm, and a transition skates when the point is in contact at
# both ends and moves horizontally faster than 0.5 m/s. The **foot-skating ratio** is the
# fraction of transitions in which any foot point skates. Two references frame the numbers:
#
# * `training`: the clip itself (the floor of what real motion scores);
# * `reconstruction`: the clip through $f$ and $f^{-1}$, i.e. the best any dynamics in this
#   3-dimensional latent space can do.
#
# `cycle_persistence` is how much of the training loop's extent the rollout keeps (near 1: it
# keeps cycling; near 0: it froze), and `distance_to_training_curve` how far its latent points
# stray from the training loop (PCA units).

# %%
layout, origin = fm.features.layout, fm.features.origin
rec_values = np.asarray(reconstruct(fm.latent_map, jnp.asarray(fm.latents)))
rows = {
    "training": Rollout(
        fm.latents,
        None,
        fm.features,
        np.asarray(
            feature_kinematics(layout)(jnp.asarray(fm.features.values), jnp.asarray(origin))
        ),
    ),
    "reconstruction": Rollout(
        fm.latents,
        None,
        PoseFeatures(rec_values, origin, layout),
        decode_latents(fm.latent_map, layout, origin, fm.latents[None])[0],
    ),
    **rollouts,
}
metrics = {name: rollout_metrics(fm, ro) for name, ro in rows.items()}
table = pd.DataFrame(
    {
        name: {
            "foot skating ratio": m["foot_skating_ratio"],
            "mean speed in contact (m/s)": m["mean_contact_speed_m_s"],
            "cycle persistence": m["cycle_persistence"],
            "distance to training curve (mean)": m["distance_to_training_curve"]["mean"],
            **{f"fraction '{s}'": v for s, v in m["contact_state_fraction"].items()},
        }
        for name, m in metrics.items()
    }
)
table.round(3)

# %% [markdown]
# How to read the table: compare each model with both references, not with zero. The clip
# itself scores above zero (toes and heels roll and pivot while near the floor), and whatever
# the dynamics, the poses pass through 3 PCA components: the `reconstruction` column shows how
# much that alone makes planted feet move. A model cannot be expected to beat the
# reconstruction; it can be expected not to be worse, while its cycle persistence stays near 1
# and its contact-state fractions stay near the clip's. Beware of rollouts that collapse to a
# fixed point: the pose freezes but the root keeps its velocity, so the frozen feet slide and
# skate at nearly every step.
#
# ## Limitations, and where the next notebooks go
#
# * **The latent space is lossy.** With $d = 3$ the reconstruction already skates; a larger
#   $d$ makes the feet more accurate but the dynamics harder to learn from one cycle.
# * **Few frames per state.** The walk has 39 frames, 9 of them in double support. Each
#   state's GP is learned from a handful of transitions, which is why the states share their
#   hyperparameters by default.
# * **Point estimates.** Everything above uses one maximum-likelihood $\theta$ and the PCA
#   latents as if they were exact. With this little data, other hyperparameters explain the
#   clip almost as well and give different rollouts. Notebook 02 samples the posterior of
#   $\theta$ and shows the spread it puts on the feet; notebook 03 also samples the latent
#   trajectory itself.
