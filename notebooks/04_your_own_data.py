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
# # 04 · Your own data: a BVH file, hand labels with your own states, and the report
#
# This notebook is the template for running `bayes_gpdm` on a motion of your own:
#
# 1. read a motion capture file (BVH here; CMU ASF/AMC works the same way through
#    `load_motion(amc_path, asf=asf_path)`);
# 2. read your hand labels from a `frame,state` CSV file, with states named as you like;
# 3. run the paper's comparison (unswitched vs switched GP dynamics, maximum likelihood);
# 4. write the full Bayesian report (hyperparameter posteriors, posterior predictive foot
#    bands, held-out scores, a verdict in words) to a folder with an HTML page.
#
# So that it runs anywhere, the "files of your own" are made here from bundled clips: the walk
# is written as a BVH file in centimetres (as most mocap software exports), and a second walk
# as a held-out take. Replace the two paths with yours.
#
# **The story of the labels.** Suppose the motion were a rowing or cart-pushing task and you had
# labelled its phases by hand in a spreadsheet: `push`, `pull`, `pause`. The switched model
# does not care what the states mean; it needs one state per frame and enough frames of each.
# To have labels that fit the walk, we derive them from the foot contacts (left foot down →
# `push`, right foot down → `pull`, both or none → `pause`), write them to a CSV file as you
# would, and read that file back.

# %% [markdown]
# ## Preset
#
# `BAYES_GPDM_NOTEBOOK_PRESET` is read once, here. Unset (or `full`): 1,000-step rollouts and
# the report's default settings (200 posterior predictive draws of 1,000 steps, emcee by its
# stopping rule, leave-one-out recomputed where PSIS fails; this takes a while on a
# laptop). `ci`: a tiny report that only checks the notebook runs; its numbers and its verdict
# are not meant to be read.

# %%
import os

import bayes_gpdm  # noqa: F401  (first: JAX float64 and the XLA flag the library needs)
from bayes_gpdm.experiment.fit import CompareSettings
from bayes_gpdm.errors import BayesGPDMError
from bayes_gpdm.experiment.sample import PosteriorSettings

PRESET = os.environ.get("BAYES_GPDM_NOTEBOOK_PRESET", "").strip().lower() or "full"
if PRESET == "full":
    NUM_STEPS = 1000
    REPORT_SETTINGS = PosteriorSettings(fit=CompareSettings(cyclic=True))
elif PRESET == "ci":
    NUM_STEPS = 100
    REPORT_SETTINGS = PosteriorSettings(
        fit=CompareSettings(cyclic=True, num_steps=NUM_STEPS),
        num_draws=6,
        num_steps=NUM_STEPS,
        num_ensembles=2,
        max_steps=100,
        check_every=100,
        classifier_max_steps=100,
        max_refits=1,  # MCMC LOO refits where PSIS and importance sampling fail: 1 here, 8 by default
    )
else:
    raise BayesGPDMError(
        f"BAYES_GPDM_NOTEBOOK_PRESET={PRESET!r}; expected 'full' or 'ci' (unset: full)"
    )
print(
    f"preset {PRESET!r}: rollouts of {NUM_STEPS} steps; report with "
    f"{REPORT_SETTINGS.num_draws} draws x {REPORT_SETTINGS.num_steps} steps, "
    f"{REPORT_SETTINGS.num_ensembles} ensembles of at most {REPORT_SETTINGS.max_steps} steps"
)

# %%
import json
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from IPython.display import Image, Markdown, display

from bayes_gpdm.experiment.fit import compare
from bayes_gpdm.contacts import (
    label_contacts,
    read_labels_csv,
    rename_states,
    state_summary,
    write_labels_csv,
)
from bayes_gpdm.motion.bvh import write_bvh
from bayes_gpdm.motion.deepmimic import load_clip
from bayes_gpdm.motion.io import load_motion
from bayes_gpdm.report.build import build_report
from bayes_gpdm.report.palette import state_colours

work = Path(tempfile.mkdtemp(prefix="bayes_gpdm_04_"))
print("working folder:", work)

# %% [markdown]
# ## 1. The motion file
#
# Two takes as BVH files in centimetres: `take1.bvh` (the one we model) and `take2.bvh` (a
# different walk of the same skeleton, held out to score the models on motion they have not
# seen). With your data, set `take1` and `take2` to your files.

# %%
take1, take2 = work / "take1.bvh", work / "take2.bvh"
write_bvh(load_clip("walk"), take1, scale=100.0)  # scale: file units per metre
write_bvh(load_clip("walker/0walk_forward"), take2, scale=100.0)
print("".join(take1.read_text().splitlines(keepends=True)[:12]), "...")

# %% [markdown]
# `load_motion` reads any supported file into the same `Motion`: metres, seconds, radians,
# y up. Give the length unit when you know it (`bvh_units="cm"`); otherwise it is guessed from
# the skeleton's height and the guess is logged. Feet, toes and hands are found by the usual
# joint names; if yours are unusual, map them with
# `end_effectors={"left_foot": "MyLeftAnkle", ...}`.

# %%
motion = load_motion(take1, bvh_units="cm")
heldout = load_motion(take2, bvh_units="cm")
for m in (motion, heldout):
    print(
        f"{m.name}: {m.num_frames} frames at {m.frame_rate:.1f} fps, "
        f"{m.skeleton.num_joints} joints; end effectors: "
        + ", ".join(f"{e.name}->{m.skeleton.names[e.joint]}" for e in m.skeleton.end_effectors)
    )

# %% [markdown]
# ## 2. Hand labels with your own states
#
# The label file has a header `frame,state` and one row per frame, in order; yours would come
# from a spreadsheet or an annotation tool. Hand labels come from a person watching the
# motion, not from the file's joints, and that matters here: a BVH file keeps only the
# *joints*, so the toe and heel points the bundled skeleton tracks are gone and the ankle alone
# represents each foot. The automatic contact detector run on the BVH take therefore misses
# double support (the back ankle lifts while its toes are still down):

# %%
pd.DataFrame(state_summary(label_contacts(motion), motion.frame_time, cyclic=True)).T

# %% [markdown]
# To imitate an annotator who sees the toes, we label each take from the contacts of the
# original clip (ankles, toes and heels), rename the states to the story's phases, and write
# the CSV files. Then we read them back as you would read yours: `read_labels_csv` checks every
# row (a missing frame, a frame out of order or an unknown state name is reported with its line
# number) and, given `alphabet`, fixes the order of the states.

# %%
to_phases = {"left": "push", "right": "pull", "both": "pause", "none": "pause"}
for clip, csv_name in (("walk", "take1_labels.csv"), ("walker/0walk_forward", "take2_labels.csv")):
    annotated = rename_states(label_contacts(load_clip(clip)), to_phases)
    write_labels_csv(annotated, work / csv_name)
print("".join((work / "take1_labels.csv").read_text().splitlines(keepends=True)[:6]), "...")

alphabet = ("push", "pull", "pause")
labels = read_labels_csv(work / "take1_labels.csv", motion.num_frames, alphabet=alphabet)
heldout_labels = read_labels_csv(work / "take2_labels.csv", heldout.num_frames, alphabet=alphabet)
pd.DataFrame(state_summary(labels, motion.frame_time, cyclic=True)).T

# %%
colours = state_colours(alphabet)
t = np.arange(motion.num_frames) * motion.frame_time
fig, ax = plt.subplots(figsize=(8, 1.6))
for s, name in enumerate(alphabet):
    on = labels.states == s
    ax.bar(t[on], 1.0, width=motion.frame_time, align="edge", color=colours[name], label=name)
ax.set_yticks([])
ax.set_xlabel("time (s)")
ax.set_title("hand labels of take 1")
ax.legend(fontsize=8, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.55), frameon=False)
fig.tight_layout()

# %% [markdown]
# **How many frames per state is enough?** Each state's GP learns that state's dynamics from
# its own transitions. A state with fewer than 4 transitions (`min_transitions`) is dropped
# from the model and its frames join the state before them; a state with a handful is
# learned poorly. With one take, `pause` has only 9 frames. If you can, give the model several
# cycles (concatenate takes, or record longer).
#
# A BVH file does not say whether the take loops. This one does (one gait cycle whose last
# frame leads into its first), so we set `cyclic=True`: the GP then also learns the wrap
# transition. Leave it at `None` (from the file: not cyclic for BVH) for a take that does not
# loop.

# %% [markdown]
# ## 3. The comparison (maximum likelihood, as in the paper)
#
# `compare` fits both models, rolls each out for `NUM_STEPS` steps from the first frame and
# measures them: foot skating, cycle persistence, distance to the training curve, and the
# held-out one-step log density of take 2 (how well each model predicts every next latent point
# of the other walk; higher is better). The `reconstruction` row is the bound set by the
# 3-dimensional latent space.

# %%
result = compare(
    motion,
    labels,
    CompareSettings(num_steps=NUM_STEPS, cyclic=True),
    heldout=heldout,
    heldout_labels=heldout_labels,
)
rows = {}
for name in ("training", "reconstruction", "unswitched", "switched"):
    r = result[name]
    rows[name] = {
        "foot skating ratio": r["foot_skating_ratio"],
        "mean speed in contact (m/s)": r["mean_contact_speed_m_s"],
        "cycle persistence": r["cycle_persistence"],
        "held-out log density (nats / transition)": r.get("heldout", {}).get(
            "one_step_log_density_per_transition"
        ),
    }
print(
    "model states:", result["switched"]["states"], "dropped:", result["switched"]["dropped_states"]
)
print("classifier accuracy on take 2:", result["switched"].get("classifier_heldout_accuracy"))
pd.DataFrame(rows).T

# %% [markdown]
# ## 4. The report
#
# `build_report` runs the Bayesian version of the comparison
# (`bayes_gpdm.experiment.run.posterior_compare`): emcee posteriors of both models'
# hyperparameters and of the classifier's, posterior predictive rollouts and simulations
# decoded to foot bands, every metric as a posterior, held-out densities and PSIS-LOO, then
# draws the figures and writes the folder:
#
# * `index.html`: a self-contained page (figures embedded, no network needed);
# * `summary.json`: every number on the page;
# * `unswitched.nc`, `switched.nc`: arviz InferenceData of each model (NetCDF);
# * `<clip>_unswitched.bvh`, `<clip>_switched.bvh`: the rollouts at the posterior median,
#   for any mocap viewer; `animation.gif`: both side by side;
# * `labels.csv`: the labels used.
#
# It writes into a temporary folder renamed over `out` only once complete, and keeps the emcee
# chains in a work folder until then: rerunning the same call after an interruption resumes
# the chains. The same `seed` gives the same numbers.

# %%
index = build_report(
    motion,
    labels,
    work / "report",
    seed=0,
    settings=REPORT_SETTINGS,
    heldout=heldout,
    preset=PRESET,
)
print("report:", index)
print("files:", ", ".join(sorted(p.name for p in index.parent.iterdir())))
display(Markdown(f"Open the report: [{index}]({index.as_uri()})"))

# %% [markdown]
# The verdict, in words generated from the numbers (every sentence takes its direction from
# the numbers it quotes), the sections of `summary.json` and the first lines of its data
# overview:

# %%
summary = json.loads((index.parent / "summary.json").read_text())
for sentence in summary["verdict"]:
    print("•", sentence)
print()
print("sections of summary.json:", ", ".join(summary))
print("\n".join(json.dumps(summary["overview"], indent=2).splitlines()[:30]), "\n...")

# %%
display(Image(filename=str(index.parent / summary["report"]["files"]["animation"])))

# %% [markdown]
# ## Checklist for your own data
#
# * **Units and frame rate.** Check the printed frame rate and that the skeleton's height is
#   human (a wrong unit makes every threshold, 5 cm contacts and 0.5 m/s skating, meaningless).
#   Resample very high frame rates (`bayes_gpdm.motion.resample.resample`): the dynamics of
#   consecutive frames at 120 fps are nearly the identity.
# * **Labels.** One row per frame; every state with enough frames; a T-pose first frame
#   dropped (`drop_first_frame=True`) in both the motion and the labels.
# * **Cyclic or not.** `cyclic=True` only for a take whose end leads into its start.
# * **Diagnostics.** Read the report's diagnostics section before its conclusions: failed
#   R-hat, ESS or τ checks mean the posterior numbers are not yet reliable.
# * **Limitations.** The latent space is a 3-dimensional PCA, so the reconstruction itself
#   skates; a state seen in a few frames is learned from a few transitions; the latent
#   trajectory is held at its PCA values in the report (notebook 03 shows what sampling it
#   changes).
#
# The report from the command line (which treats a BVH take as not cyclic):
# `bayes-gpdm report take1.bvh --units cm --labels take1_labels.csv --heldout take2.bvh`.
