"""The report's figures, one function per figure, each a pure-ish function of the result.

Every function takes a :class:`~bayes_gpdm.experiment.run.PosteriorComparison` ``pc`` and
returns a :class:`matplotlib.figure.Figure` built with the object-oriented API (``Figure()``, no
pyplot state, safe under the Agg backend), sized for a 1000-pixel-wide page at 100 dpi. Every axis
is labelled with its unit: seconds (s), metres (m), centimetres (cm), nats, PCA units for the
latent coordinates, draws (count) for histograms; log hyperparameters in their log units.

Colours all come from :mod:`bayes_gpdm.report.palette`: a state has the colour
``state_colours(label alphabet)[state]`` in every figure, including states the switched model
dropped (its own alphabet ``pc.fitted.switched.alphabet`` is mapped to the label alphabet by
name); the two models have :func:`~bayes_gpdm.report.palette.model_colours`; bands are the
3-step sequential ramp of :func:`~bayes_gpdm.report.palette.quantile_band_colours` at each model's
hue (5-95 %, 25-75 %, median: light to dark); the chains of a rank plot are steps of
:func:`~bayes_gpdm.report.palette.sequential_ramp`; reference lines (the training clip) are a dark
neutral grey from a chroma-0 ramp.

The standard MCMC plots (rank plots, the pair plot, ESS evolution, Pareto ``k``) are ArviZ's,
drawn on this module's figures with the same colours (:func:`arviz_style`); our own figures are
those ArviZ has no counterpart for (contacts, rollouts, foot bands, metrics, held-out scores).

Shapes follow ``docs/notation.md``: quantile bands are ``(5, num_steps)`` at the percent levels
``BAND_QUANTILES = (5, 25, 50, 75, 95)``; posterior variables of a per-state θ are named
``name.s`` (``s`` the switched model's state index).
"""

from __future__ import annotations

import contextlib
import io
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from ..errors import BayesGPDMError
from ..experiment import LEARNED, MODELS, models_of
from ..experiment.predict import KIND_LABELS, KINDS
from ..experiment.streams import Streams
from .latent_plot import draw_latent_states, latent_pairs
from .palette import (
    colour_hue,
    model_colours,
    neutral_colour,
    quantile_band_colours,
    sequential_ramp,
    state_colours,
)

#: Figure width in inches (1000 px at :data:`DPI`).
WIDTH_IN = 10.0
#: Resolution of :func:`figure_png`.
DPI = 100
#: Units of the GPDM log hyperparameters (latent coordinates are in PCA units).
THETA_UNITS = {
    "log_rbf_variance": "log PCA units²",
    "log_lengthscale": "log PCA units",
    "log_linear_variance": "log units",
    "log_noise_variance": "log PCA units²",
}
#: Short symbols of the GPDM log hyperparameters on axes (the captions name them in full).
THETA_SYMBOLS = {
    "log_rbf_variance": "log σ²_rbf",
    "log_lengthscale": "log ℓ",
    "log_linear_variance": "log σ²_lin",
    "log_noise_variance": "log σ²_noise",
}
#: Units of the per-draw metrics of :func:`metric_posteriors`, by name prefix.
METRIC_UNITS = {
    "foot_skating_ratio": ("foot-skating ratio", "fraction of transitions"),
    "contact_duration_mean_s": ("mean contact duration", "s"),
    "cycle_persistence": ("cycle persistence", "amplitude ratio"),
    "mean_contact_speed_m_s": ("mean contact speed", "m/s"),
    "distance_to_training_curve": ("distance to training curve", "PCA units"),
    "contact_state_fraction": ("state fraction", "fraction of frames"),
}
#: Largest number of points of one group drawn in a pair-plot scatter.
MAX_CORNER_POINTS = 1500


# --------------------------------------------------------------------------- helpers


def reference_colour() -> str:
    """Dark neutral grey of reference lines (the training clip): a chroma-0 ramp's dark end."""
    return sequential_ramp(2, chroma=0.0, lightness=(84.0, 25.0))[1]


def band_colours(model: str) -> dict[str, str]:
    """The 3-step band ramp at the hue of ``model``'s colour (light 5-95, mid 25-75, dark 50)."""
    return quantile_band_colours(hue=colour_hue(model_colours()[model]))


def label_colours(pc) -> dict[str, str]:
    """``{state: hex}`` over the *label* alphabet, so a dropped state keeps its colour."""
    return state_colours(tuple(pc.fitted.labels.alphabet))


def switched_state_colours(pc) -> list[str]:
    """One colour per switched-model state index, looked up by name in the label alphabet."""
    by_name = label_colours(pc)
    return [by_name.get(name, neutral_colour()) for name in pc.fitted.switched.alphabet]


def learned_state_colours(pc) -> list[str]:
    """One colour per learned state ``k`` (``report --states``): the colour of the contact
    state it matches (the matching is one to one), or one of its own when it matches none.
    """
    contact = label_colours(pc)
    names = pc.learned.inferred.names.names
    extra = state_colours(tuple(f"state{k}" for k in range(len(names))))
    return [contact.get(m) or extra[f"state{k}"] for k, m in enumerate(names)]


def model_state_colours(pc, model: str) -> list[str]:
    """One colour per state index of ``model``: the switched model's by contact state
    (:func:`switched_state_colours`), the learned model's by learned state
    (:func:`learned_state_colours`, looked up by the name its labels give the state).
    """
    if model != LEARNED:
        return switched_state_colours(pc)
    by_name = dict(zip(pc.learned.fitted.labels.alphabet, learned_state_colours(pc), strict=True))
    return [by_name.get(n, neutral_colour()) for n in pc.models[LEARNED].draws.spec.state_names]


def frame_time(pc) -> float:
    """Seconds per frame of the clip (and of every rollout step)."""
    return float(pc.fitted.features.layout.frame_time)


def new_figure(height_in: float, width_in: float = WIDTH_IN) -> Figure:
    """An Agg-safe :class:`Figure` (no pyplot) with constrained layout."""
    return Figure(figsize=(width_in, height_in), layout="constrained")


def figure_png(fig: Figure, *, dpi: int = DPI, close: bool = True) -> bytes:
    """PNG bytes of ``fig`` (``savefig`` into memory at ``dpi``).

    With ``close`` the figure is cleared afterwards, releasing its artists (an OO figure is
    not registered with pyplot, so there is nothing else to close).
    """
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    if close:
        fig.clf()
    return buf.getvalue()


def feet(pc, feet: Sequence[str] | None = None) -> tuple[str, ...]:
    """The effectors drawn as feet: given, else those named ``*_foot``, else all of them."""
    effectors = tuple(pc.fitted.effectors)
    if feet is not None:
        unknown = [f for f in feet if f not in effectors]
        if unknown:
            raise BayesGPDMError(f"unknown feet {unknown}; the clip's effectors are {effectors}")
        return tuple(feet)
    named = tuple(e for e in effectors if e.endswith("_foot"))
    return named or effectors


def training_positions(pc) -> np.ndarray:
    """World points ``(num_frames, num_points, 3)`` of the clip decoded from its features
    (:func:`bayes_gpdm.experiment.fit.training_positions`: the rollouts' decoder).
    """
    from ..experiment.fit import training_positions as positions

    return positions(pc.fitted)


def _point(pc, name: str) -> int:
    from ..kinematics.fk import point_index

    return point_index(pc.fitted.features.layout.skeleton, name)


def training_metrics(pc) -> dict[str, float]:
    """The clip's own metrics, flattened as the per-draw metrics (computed by the pipeline)."""
    return pc.references.training


def _spans(states: np.ndarray) -> list[tuple[int, int, int]]:
    """Runs ``(state, start, length)`` of an integer sequence."""
    states = np.asarray(states)
    out = []
    start = 0
    for t in range(1, states.size + 1):
        if t == states.size or states[t] != states[start]:
            out.append((int(states[start]), start, t - start))
            start = t
    return out


def draw_state_strip(
    ax, states, colours: Sequence[str], dt: float, *, y=(0.0, 1.0), names=(), transform=None
):
    """One ``broken_barh`` per state (facecolour = that state's colour) over time in seconds.

    Args:
        ax: axis; ``y`` is in its data coordinates unless the caller passes a blended transform.
        states: state index per frame/step.
        colours: colour per state index.
        dt: seconds per frame.
        y: ``(bottom, height)`` of the strip.
        names: state names, for legend labels.
        transform: e.g. ``ax.get_xaxis_transform()`` for ``y`` in axes fractions.
    """
    extra = {} if transform is None else {"transform": transform}
    runs = _spans(states)
    by_state: dict[int, list] = {}
    for s, start, length in runs:
        by_state.setdefault(s, []).append((start * dt, length * dt))
    for s in sorted(by_state):
        ax.broken_barh(
            by_state[s],
            y,
            facecolors=colours[s],
            edgecolor="none",
            label=names[s] if s < len(names) else None,
            **extra,
        )


def _count_axis(ax) -> None:
    """Integer ticks, none below zero (room under a histogram holds its interval bars)."""
    from matplotlib.ticker import FixedLocator, MaxNLocator

    lo, hi = ax.get_ylim()
    ticks = MaxNLocator(nbins=5, integer=True).tick_values(0, hi)
    ax.yaxis.set_major_locator(FixedLocator([t for t in ticks if 0 <= t <= hi]))


def robust_limits(core: Sequence[np.ndarray], full: Sequence[np.ndarray], *, factor: float = 3.0):
    """y-limits ``(lo, hi)`` and whether they clip: the range of ``full`` when it is at most
    ``factor`` times the range of ``core``, else ``core``'s range widened by half its span.

    Keeps a few exploding draws (5-95 % bands of tens of metres) from flattening every panel.
    """
    c = np.concatenate([np.ravel(a) for a in core])
    f = np.concatenate([np.ravel(a) for a in full] + [c])
    c, f = c[np.isfinite(c)], f[np.isfinite(f)]
    if not c.size:
        return (-1.0, 1.0), False
    clo, chi = float(c.min()), float(c.max())
    span = max(chi - clo, 1e-3)
    flo, fhi = float(f.min()), float(f.max())
    if fhi - flo <= factor * span:
        pad = 0.05 * (fhi - flo + 1e-9)
        return (flo - pad, fhi + pad), False
    return (clo - 0.5 * span, chi + 0.5 * span), True


def _set_labels(ax, xlabel: str, ylabel: str, title: str | None = None) -> None:
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title, fontsize=10)


# --------------------------------------------------------------------------- figures


def contact_timeline(pc) -> Figure:
    """Foot heights of the clip over time (top) and its contact states per frame (bottom).

    The bottom panel has one row per tracked end effector (in contact: dark grey) under the
    state row, whose bars take the state colours of the label alphabet.
    """
    fm = pc.fitted
    dt = frame_time(pc)
    labels = fm.labels
    alphabet = tuple(labels.alphabet)
    colours = label_colours(pc)
    pos = training_positions(pc)
    t = np.arange(labels.num_frames) * dt
    fig = new_figure(4.6)
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=[2.0, 1.4])
    ramp = sequential_ramp(max(len(fm.effectors), 2), lightness=(75.0, 30.0))
    for k, e in enumerate(fm.effectors):
        ls = "--" if e.startswith("right") else "-"
        top.plot(t, pos[:, _point(pc, e), 1], color=ramp[k], lw=1.4, ls=ls, label=e)
    top.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    _set_labels(top, "time (s)", "height (m)", f"{fm.motion.name}: foot heights and contacts")
    top.xaxis.label.set_visible(False)
    rows = list(labels.end_effectors)
    for r, _e in enumerate(rows):
        on = labels.in_contact[:, r].astype(int)
        runs = [(start * dt, n * dt) for s, start, n in _spans(on) if s == 1]
        if runs:
            bottom.broken_barh(runs, (r + 1.1, 0.8), facecolors=reference_colour())
    draw_state_strip(
        bottom,
        labels.states,
        [colours[s] for s in alphabet],
        dt,
        y=(0.0, 1.0),
        names=alphabet,
    )
    bottom.set_yticks(np.arange(len(rows) + 1) + 0.5, ["state", *rows], fontsize=8)
    bottom.set_ylim(0, len(rows) + 1)
    bottom.set_xlim(0, labels.num_frames * dt)
    bottom.invert_yaxis()
    bottom.legend(
        fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False, title="state"
    )
    _set_labels(bottom, "time (s)", "state / contact (per frame)")
    return fig


def learned_state_timeline(pc) -> Figure:
    """The learned states over the training transitions (``report --states``).

    Top: the posterior probability of each learned state at every transition, stacked (the
    share of the sampler's draws in that state), in the colour of the contact state it matches;
    bottom: the contact state of each transition (its source frame's). The clips follow one
    another in training order, a dashed line between two.
    """
    from ..experiment.states import state_probabilities, transition_contact_states

    inf = pc.learned.inferred
    probs = state_probabilities(inf)
    T = probs.shape[0]
    colour = learned_state_colours(pc)
    labels = [
        f"state{k} ≈ {m}" if m else f"state{k} (no match)" for k, m in enumerate(inf.names.names)
    ]
    x = np.arange(T + 1)
    fig = new_figure(3.6)
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=[2.4, 0.8])
    top.stackplot(
        x, np.vstack([probs, probs[-1:]]).T, colors=colour, labels=labels, step="post",
    )  # fmt: skip
    for edge in np.cumsum(inf.lengths)[:-1]:
        for ax in (top, bottom):
            ax.axvline(edge, color=neutral_colour(), lw=0.8, ls="--")
    top.set_ylim(0, 1)
    top.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    _set_labels(top, "training transition (index)", "p(state) (probability)", "learned states")
    top.xaxis.label.set_visible(False)
    alphabet = tuple(inf.alphabet)
    draw_state_strip(
        bottom,
        transition_contact_states(pc.fitted),
        [label_colours(pc).get(a, neutral_colour()) for a in alphabet],
        1.0,
        y=(0.0, 1.0),
        names=alphabet,
    )
    bottom.set_yticks([])
    bottom.set_ylim(0, 1)
    bottom.set_xlim(0, T)
    bottom.legend(
        fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.3), frameon=False, title="contact"
    )
    _set_labels(bottom, "training transition (index; clips in order)", "contact (state)")
    return fig


def figure1(pc, data: Mapping | None = None) -> Figure:
    """The paper's Figure 1: energy captured and foot error against latent dimension.

    Args:
        pc: the comparison (its clip and chosen ``latent_dim``).
        data: :func:`~bayes_gpdm.latent.foot_error_by_dimension` output (``dims``, ``energy``,
            ``mean_cm``, ``two_sd_cm``); computed from the clip's features, with the fitted
            map's column scales, when ``None``.
    """
    if data is None:
        from ..latent import foot_error_by_dimension

        eff = [e for e in pc.fitted.effectors if e.endswith("_foot")] or list(pc.fitted.effectors)
        data = foot_error_by_dimension(
            [c.features for c in pc.fitted.clips],
            effectors=tuple(eff),
            scale=np.asarray(pc.fitted.latent_map.scale),
        )
    d = np.asarray(data["dims"])
    chosen = pc.fitted.latent_map.latent_dim
    dark = sequential_ramp(3)[2]
    fig = new_figure(3.4)
    a, b = fig.subplots(1, 2)
    a.plot(d, data["energy"], "o-", color=dark, lw=1.5, ms=4)
    b.errorbar(
        d, data["mean_cm"], yerr=data["two_sd_cm"], fmt="o-", color=dark, ms=4, capsize=3, lw=1.5
    )
    for ax in (a, b):
        ax.axvline(chosen, color=reference_colour(), ls="--", lw=1, label=f"chosen d = {chosen}")
        ax.set_xticks(d)
        ax.legend(fontsize=8, loc="center right")
    _set_labels(a, "latent dimension d (count)", "energy captured (fraction)", "PCA energy")
    _set_labels(
        b, "latent dimension d (count)", "foot error (cm)", "foot error, mean ± 2 sd over frames"
    )
    a.set_ylim(min(0.0, float(np.min(data["energy"]))), 1.02)
    b.set_ylim(bottom=0)
    return fig


def latent_trajectory(pc) -> Figure:
    """Latent projections of the clip coloured by state, with every model's median-θ rollout."""
    fm = pc.fitted
    d = fm.latents.shape[1]
    n = len(latent_pairs(d))
    fig = new_figure(3.8)
    axes = np.atleast_1d(fig.subplots(1, n))
    rollouts = {m: pc.models[m].median_latents for m in models_of(pc.models)}
    draw_latent_states(
        axes, fm.latents, fm.labels.states, fm.labels.alphabet, rollouts=rollouts, legend=False
    )
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=len(labels), fontsize=8)
    fig.suptitle(f"{fm.motion.name}: latent trajectory by state, mean rollouts at median θ")
    return fig


def mean_rollouts(pc, *, max_dims: int = 3) -> Figure:
    """Mean rollouts over time: median-θ rollout and the spread of per-draw mean rollouts.

    One row per latent coordinate (up to ``max_dims``), one column per model (unswitched,
    switched, and learned with learned states) with shared y-limits; bands are the 5-95 % and
    25-75 % of the per-draw mean rollouts that did not diverge, the line is the mean rollout at
    the posterior median θ, the dark grey line the clip itself; a strip at the foot of a
    switched model's panels shows the median rollout's model state in state colours.
    """
    fm = pc.fitted
    dt = frame_time(pc)
    d = min(fm.latents.shape[1], max_dims)
    models = models_of(pc.models)
    fig = new_figure(1.9 * d + 0.8)
    axes = np.asarray(fig.subplots(d, len(models), sharex=True, sharey="row", squeeze=False))
    state_handles = {}  # legend entry of each model state, by name (the first drawn)
    for c, m in enumerate(models):
        mp = pc.models[m]
        lat = np.asarray(mp.mean_latents)[~mp.predictive.diverged["mean_rollouts"]]
        if not lat.size:  # every draw diverged: no band to draw
            lat = np.full((1, *np.shape(mp.mean_latents)[1:]), np.nan)
        T = lat.shape[1]
        t = np.arange(T) * dt
        q = np.percentile(lat, [5, 25, 50, 75, 95], axis=0)
        bc = band_colours(m)
        for i in range(d):
            ax = axes[i, c]
            ax.fill_between(t, q[0, :, i], q[4, :, i], color=bc["q05_q95"], lw=0, label="5–95 %")
            ax.fill_between(t, q[1, :, i], q[3, :, i], color=bc["q25_q75"], lw=0, label="25–75 %")
            ax.plot(
                t,
                mp.median_latents[:, i],
                color=model_colours()[m],
                lw=1.2,
                label="mean rollout at median θ",
            )
            n = fm.latents.shape[0]
            ax.plot(
                np.arange(n) * dt, fm.latents[:, i], color=reference_colour(), lw=1.0, ls="--",
                label="training clip",
            )  # fmt: skip
            _set_labels(ax, "time (s)" if i == d - 1 else "", f"z{i + 1} (PCA units)")
            if i == 0:
                ax.set_title(f"{m}: per-draw mean rollouts", fontsize=10)
        names = tuple(mp.draws.spec.state_names)
        if len(names) > 1:
            for i in range(d):
                ax = axes[i, c]
                draw_state_strip(
                    ax,
                    mp.median_states,
                    model_state_colours(pc, m),
                    dt,
                    y=(0.0, 0.05),
                    names=names,
                    transform=ax.get_xaxis_transform(),
                )
            for h in axes[0, c].collections:
                if h.get_label() in names:
                    state_handles.setdefault(h.get_label(), h)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    for ax in axes[:-1].ravel():
        ax.set_xlabel("time (s)")
        ax.xaxis.label.set_visible(False)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    handles += list(state_handles.values())
    labels += [f"model state: {n}" for n in state_handles]
    fig.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), 4), fontsize=8)
    return fig


def foot_bands(
    pc,
    *,
    kind: str | None = None,
    feet_names: Sequence[str] | None = None,
    horizontal: Sequence[str] = ("x",),
    max_seconds: float | None = None,
) -> Figure:
    """Posterior predictive bands of foot height and horizontal position over time.

    For each foot, one row per quantity (height, then each of ``horizontal``), one column per
    model (unswitched, switched, learned with learned states) with the same y-limits; bands
    5-95 % and 25-75 %, the median line, and the training clip's own values over its duration
    (dark grey). A row's y-limits come from :func:`robust_limits`: when a few draws explode,
    the 5-95 % band is clipped (and the panel says so) rather than flattening the 25-75 % band
    and the training curve.

    Args:
        pc: the comparison.
        kind: a predictive level of :data:`~bayes_gpdm.experiment.predict.KINDS` (default the
            verdict's, ``pc.settings.verdict_level``).
        feet_names: effectors drawn (default :func:`feet`).
        horizontal: horizontal coordinates drawn, of ``"x"`` and ``"z"``.
        max_seconds: crop the time axis (``None``: the whole rollout).
    """
    kind = kind or pc.settings.verdict_level
    if kind not in KINDS:
        raise BayesGPDMError(f"kind must be one of {KINDS}, got {kind!r}")
    bad = [h for h in horizontal if h not in ("x", "z")]
    if bad:
        raise BayesGPDMError(f"horizontal coordinates must be 'x' or 'z', got {bad}")
    names = feet(pc, feet_names)
    quantities = [("height", "height (m)")] + [(h, f"{h} position (m)") for h in horizontal]
    dt = frame_time(pc)
    pos = training_positions(pc)
    rows = [(f, q, lab) for f in names for q, lab in quantities]
    models = models_of(pc.models)
    fig = new_figure(1.6 * len(rows) + 0.8)
    axes = np.asarray(
        fig.subplots(len(rows), len(models), sharex=True, sharey="row", squeeze=False)
    )
    axis_of = {"height": 1, "x": 0, "z": 2}
    for c, m in enumerate(models):
        bands = pc.models[m].bands[kind]
        bc = band_colours(m)
        for r, (f, q, lab) in enumerate(rows):
            ax = axes[r, c]
            b = np.asarray(bands[f][q])
            t = np.arange(b.shape[1]) * dt
            ax.fill_between(t, b[0], b[4], color=bc["q05_q95"], lw=0, label="5–95 %")
            ax.fill_between(t, b[1], b[3], color=bc["q25_q75"], lw=0, label="25–75 %")
            ax.plot(t, b[2], color=bc["median"], lw=1.0, label="median")
            tr = pos[:, _point(pc, f), axis_of[q]]
            ax.plot(
                np.arange(tr.size) * dt, tr, color=reference_colour(), lw=1.0, ls="--",
                label="training clip",
            )  # fmt: skip
            _set_labels(ax, "time (s)", f"{f}\n{lab}")
            if r == 0:
                ax.set_title(f"{m}: {KIND_LABELS[kind]}", fontsize=10)
            if max_seconds is not None:
                ax.set_xlim(0, max_seconds)
    for r, (f, q, _) in enumerate(rows):
        tr = pos[:, _point(pc, f), axis_of[q]]
        b = [np.asarray(pc.models[m].bands[kind][f][q]) for m in models]
        (lo, hi), clipped = robust_limits([x[1:4] for x in b] + [tr], [x[[0, 4]] for x in b])
        for c in range(len(models)):
            axes[r, c].set_ylim(lo, hi)
            if clipped:
                axes[r, c].text(
                    0.01, 0.04, "5–95 % band clipped", transform=axes[r, c].transAxes,
                    fontsize=7, va="bottom",
                )  # fmt: skip
    for ax in axes[:-1].ravel():
        ax.xaxis.label.set_visible(False)
    fig.legend(
        *axes[0, 0].get_legend_handles_labels(), loc="outside upper center", ncol=4, fontsize=8
    )
    return fig


def _metric_label(name: str) -> str:
    """The axis label of a metric: its name (and state) over its unit, on two lines so that
    three panels fit the page's width.
    """
    base, _, state = name.partition(".")
    text, unit = METRIC_UNITS.get(base, (base.replace("_", " "), "units of the metric"))
    return f"{text}{' (' + state + ')' if state else ''}\n({unit})"


def _draws(n: int) -> str:
    return f"{n} draw{'' if n == 1 else 's'}"


def metric_names(pc, kind: str | None = None) -> list[str]:
    """The metrics :func:`metric_posteriors` draws: foot-skating ratio, each label state's
    mean contact duration (present in either model), cycle persistence.
    """
    kind = kind or pc.settings.verdict_level
    keys = set()
    for m in models_of(pc.models):
        keys |= set(pc.models[m].metric_draws[kind])
    out = ["foot_skating_ratio"] if "foot_skating_ratio" in keys else []
    out += [
        f"contact_duration_mean_s.{s}"
        for s in pc.fitted.labels.alphabet
        if f"contact_duration_mean_s.{s}" in keys
    ]
    out += ["cycle_persistence"] if "cycle_persistence" in keys else []
    return out


def metric_posteriors(
    pc, *, kind: str | None = None, reference: Mapping[str, float] | None = None
) -> Figure:
    """Posterior distributions of per-draw metrics, the models overlaid, 90 % CIs marked.

    Histograms of the finite draws of each metric of :func:`metric_names` in the model colours;
    the 90 % central interval of each model is a bar under the histogram; the training clip's
    value (``reference``, default :func:`training_metrics`) a dashed dark-grey line. A panel's
    small right-hand title counts each model's draws left out (diverged, or without a value),
    and those beyond a clipped axis.
    """
    kind = kind or pc.settings.verdict_level
    names = metric_names(pc, kind)
    if not names:
        raise BayesGPDMError(f"no metrics to draw in metric_draws[{kind!r}]")
    ref = training_metrics(pc) if reference is None else reference
    ncol = 3
    nrow = -(-len(names) // ncol)
    fig = new_figure(2.6 * nrow + 0.3)
    axes = np.asarray(fig.subplots(nrow, ncol, squeeze=False)).ravel()
    colours = model_colours()
    models = models_of(pc.models)
    for ax, name in zip(axes, names, strict=False):
        vals = {m: np.asarray(pc.models[m].metric_draws[kind].get(name, []), float) for m in models}
        finite = {m: v[np.isfinite(v)] for m, v in vals.items()}
        pooled = np.concatenate([v for v in finite.values()] + [np.zeros(0)])
        r = ref.get(name)
        outside = 0
        if pooled.size:
            core = [np.quantile(pooled, [0.1, 0.9])]
            if r is not None and np.isfinite(r):
                core.append(np.array([r]))
            (lo, hi), clipped = robust_limits(core, [pooled], factor=5.0)
            if clipped:  # a few exploding draws: histogram the bulk, count the rest
                lo, hi = max(lo, float(pooled.min())), min(hi, float(pooled.max()))
                if r is not None and np.isfinite(r):
                    lo, hi = min(lo, r), max(hi, r)
                outside = int(np.sum((pooled < lo) | (pooled > hi)))
            if hi - lo < 1e-9:
                lo, hi = lo - 0.5 * max(abs(lo), 1e-3), hi + 0.5 * max(abs(hi), 1e-3)
            bins = np.linspace(lo, hi, 21)
        ymax = 1.0
        for m in models:
            v = finite[m]
            if outside:
                v = v[(v >= bins[0]) & (v <= bins[-1])]
            if not v.size:
                continue
            counts, _, _ = ax.hist(
                v, bins=bins, color=colours[m], alpha=0.45, label=m, histtype="stepfilled"
            )
            ax.hist(v, bins=bins, color=colours[m], histtype="step", lw=1.2)
            ymax = max(ymax, float(counts.max()))
        for k, m in enumerate(models):
            v = finite[m]
            if v.size:
                lo90, hi90 = np.quantile(v, [0.05, 0.95])
                yy = -0.08 * ymax * (k + 1)
                ax.plot([lo90, hi90], [yy, yy], color=colours[m], lw=3, solid_capstyle="butt")
                ax.plot([np.median(v)], [yy], "o", color=colours[m], ms=4)
        if r is not None and np.isfinite(r):
            ax.axvline(r, color=reference_colour(), ls="--", lw=1.2, label="training clip")
        lines = []
        for m in models:  # as the metrics table counts them: diverged, then without a value
            div = np.asarray(pc.models[m].predictive.diverged[kind], bool)
            nan = ~np.isfinite(vals[m])
            n_div = int(np.sum(nan & div)) if div.shape == nan.shape else 0
            n_nan = int(np.sum(nan)) - n_div
            parts = [f"{n_div} diverged"] * bool(n_div) + [f"{n_nan} without a value"] * bool(n_nan)
            if parts:
                lines.append(f"{m}: {' + '.join(parts)} of {_draws(vals[m].size)}")
        if outside:
            lines.append(f"{_draws(outside)} beyond the axis")
        if lines:  # as the panel's title: the layout keeps it clear of the other panels
            ax.set_title("\n".join(lines), fontsize=7, loc="right")
        if not pooled.size:
            ax.text(0.5, 0.5, "no finite draws", transform=ax.transAxes, ha="center")
        ax.set_ylim(-0.08 * ymax * (len(models) + 0.8), ymax * 1.15)
        if pooled.size:  # interval bars of exploding draws must not stretch the axis
            pad = 0.03 * (bins[-1] - bins[0])
            ax.set_xlim(bins[0] - pad, bins[-1] + pad)
        _count_axis(ax)
        _set_labels(ax, _metric_label(name), "draws (count)")
    for ax in axes[len(names) :]:
        ax.set_visible(False)
    handles, labels = [], []
    for ax in axes[: len(names)]:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="outside lower center", ncol=len(labels), fontsize=8)
    fig.suptitle(
        f"posterior of per-draw metrics ({KIND_LABELS[kind]}); bars under each histogram: "
        "90 % CI, dot: median",
        fontsize=10,
    )
    return fig


# --------------------------------------------------------------------------- MCMC diagnostics
# Drawn by ArviZ on axes of our own Figure (no pyplot figure), in the palette's colours; ArviZ's
# default colours ("C0", "C1"...) resolve to the palette inside :func:`arviz_style`.


@contextlib.contextmanager
def arviz_style():
    """Within the block, matplotlib's colour cycle is the two model colours then the neutral
    grey, ArviZ's ``plot.matplotlib.show`` is off, and matplotlib's deprecation warning about
    ArviZ 0.23's own keyword handling (``normalize_kwargs``) is silenced; all are restored on
    exit (no global state changes on import or after).
    """
    import arviz as az
    import matplotlib as mpl
    from cycler import cycler

    cycle = [*model_colours().values(), reference_colour()]
    with contextlib.ExitStack() as stack:
        stack.enter_context(mpl.rc_context({"axes.prop_cycle": cycler(color=cycle)}))
        stack.enter_context(az.rc_context({"plot.matplotlib.show": False}))
        stack.enter_context(warnings.catch_warnings())
        warnings.filterwarnings("ignore", message="Passing a dict or None as alias_mapping")
        yield


def model_idata(pc, model: str):
    """``pc.models[model].idata``, checked to hold a posterior."""
    if model not in pc.models:
        raise BayesGPDMError(f"unknown model {model!r}; expected one of {tuple(pc.models)}")
    idata = pc.models[model].idata
    if idata is None or "posterior" not in idata.groups():
        raise BayesGPDMError(f"model {model!r} has no posterior draws (idata is None)")
    return idata


def theta_label(name: str, sep: str = " ") -> str:
    """Axis label of a log hyperparameter: its symbol and unit (``sep`` between them)."""
    return f"{THETA_SYMBOLS.get(name, name)}{sep}({THETA_UNITS.get(name, 'log units')})"


def _theta_grid(pc, height_per_row: float):
    """A figure with one row per θ variable and one column per model, a per-state θ one column
    per state, and its used cells ``(ax, model, posterior, variable, state or None)``.

    A variable shared by the states of a per-state model is drawn in that model's first
    column; cells without a variable are hidden.
    """
    cols = []
    for m in models_of(pc.models):
        post = model_idata(pc, m).posterior
        states = list(post.coords["state"].values) if "state" in post.dims else [None]
        cols += [(m, post, s, k == 0) for k, s in enumerate(states)]
    names = list(dict.fromkeys(n for _, post, _, _ in cols for n in post.data_vars))
    fig = new_figure(height_per_row * len(names) + 0.7)
    axes = np.asarray(fig.subplots(len(names), len(cols), squeeze=False))
    cells = []
    for r, n in enumerate(names):
        for c, (m, post, s, first) in enumerate(cols):
            per_state = n in post.data_vars and "state" in post[n].dims
            if n not in post.data_vars or not (per_state or first):
                axes[r, c].set_visible(False)
                continue
            cells.append((axes[r, c], m, post, n, s if per_state else None))
    return fig, cells


def _cell_data(post, name: str, state):
    """The variable ``name`` of ``post`` (one state's when ``state`` is given) as a Dataset."""
    data = post[[name]]
    return data if state is None else data.sel(state=state)


def _label_cells(fig, cells, xlabel: str, ylabel: str) -> None:
    """Title (model, state, variable and unit; on two lines with more than two columns) and
    axis labels of every cell of a :func:`_theta_grid`; x labels on the bottom panel of each
    column only.
    """
    bottom = {}
    sep = "\n" if fig.axes[0].get_gridspec().ncols > 2 else " "  # per-state: two lines
    for ax, m, _, name, s in cells:
        where = m if s is None else f"{m}: {s}"
        ax.set_title(f"{where}:{sep}{theta_label(name)}", fontsize=9)
        ax.set_xlabel(xlabel, fontsize=8)
        ax.set_ylabel(ylabel, fontsize=8)
        ax.tick_params(labelsize=7)
        bottom[ax.get_subplotspec().colspan.start] = ax
    for ax, *_ in cells:
        ax.xaxis.label.set_visible(ax in bottom.values())


def rank_plot(pc) -> Figure:
    """Rank plots (Vehtari et al. 2021, :func:`arviz.plot_rank`) of every model's θ.

    One row per log hyperparameter, one column per model (a per-state θ one per state); in
    each panel one bar histogram per chain, a chain being one emcee ensemble (its walkers
    together: ranks do not depend on the order of the draws), of the ranks of its draws among
    all ensembles' draws. Chains that sample the same distribution give flat histograms at the
    dashed mean.
    """
    import arviz as az

    fig, cells = _theta_grid(pc, 1.6)
    with arviz_style():
        for ax, _, post, name, s in cells:
            num_chains = post.sizes["chain"]
            ramp = sequential_ramp(max(num_chains, 2), lightness=(78.0, 30.0))[:num_chains]
            az.plot_rank(
                _cell_data(post, name, s),
                ax=np.array([ax]),
                colors=list(ramp),
                ref_line_kwargs={"color": reference_colour(), "linestyle": "--"},
            )
    _label_cells(fig, cells, "rank among all draws (count)", "ensemble (index)")
    return fig


def ess_evolution_plot(pc) -> Figure:
    """Bulk and tail ESS against the number of draws kept, of each θ coordinate of both
    models: ArviZ's ESS evolution plot (Vehtari et al. 2021) with the library's estimator.

    The values are :func:`~bayes_gpdm.inference.diagnostics.ess_evolution`'s: the ESS of the
    diagnostics table (each emcee ensemble one chain of its walkers concatenated) of the first
    kept steps of every walker, so the last point is the table's. They are drawn here, as
    :func:`arviz.plot_ess` draws them (bulk and tail, ESS needed as a dashed line), because that
    function computes them itself on the stored order, where an ensemble's walkers are
    interleaved and the ESS is several times too high. Rows and columns as :func:`rank_plot`.
    """
    from matplotlib.lines import Line2D

    from ..inference.diagnostics import ESS_MIN, ess_evolution

    fig, cells = _theta_grid(pc, 1.7)
    evolution = {m: ess_evolution(model_idata(pc, m)) for m in models_of(pc.models)}
    for ax, m, _, name, s in cells:
        num_draws, bulk, tail = evolution[m]
        colour = model_colours()[m]
        b, t = (np.asarray(_cell_data(e, name, s)[name].values) for e in (bulk, tail))
        ax.plot(num_draws, b, "o-", color=colour, ms=4, lw=1.2)
        ax.plot(num_draws, t, "o-", color=colour, mfc="white", ms=4, lw=1.0, alpha=0.8)
        ax.axhline(ESS_MIN, color=reference_colour(), ls="--", lw=1)
        ax.set_ylim(bottom=0)
    _label_cells(fig, cells, "draws kept, all walkers (count)", "ESS (draws)")
    grey = reference_colour()
    handles = [
        Line2D([], [], color=grey, marker="o", ms=4, label="bulk ESS"),
        Line2D([], [], color=grey, marker="o", mfc="white", ms=4, label="tail ESS"),
        Line2D([], [], color=grey, ls="--", label=f"ESS needed ({ESS_MIN:g})"),
    ]
    fig.legend(handles=handles, loc="outside upper center", ncol=3, fontsize=8)
    return fig


def theta_groups(pc) -> list[tuple[str, str, str, Any]]:
    """``(model, group label, colour, posterior)`` of every θ posterior: a model whose θ has no
    per-state variable is one group in the model's colour, one with a ``state`` dimension one
    group per state (its own θ with the shared ones) in that state's colour.
    """
    out = []
    for m in models_of(pc.models):
        idata = pc.models[m].idata
        if idata is None or "posterior" not in idata.groups():
            continue
        post = idata.posterior
        if "state" not in post.dims:
            out.append((m, m, model_colours()[m], post))
            continue
        state_colours_m = model_state_colours(pc, m)
        for s, name in enumerate(post.coords["state"].values):
            colour = state_colours_m[s] if s < len(state_colours_m) else neutral_colour()
            out.append((m, f"{m}: {name}", colour, post.isel(state=s, drop=True)))
    return out


def pair_plot(pc, *, seed: int, max_points: int = MAX_CORNER_POINTS) -> Figure:
    """Pair plot of the log hyperparameter posteriors (:func:`arviz.plot_pair`), every model
    overlaid, a per-state θ one group per state (:func:`theta_groups`).

    Diagonal: each group's marginal density (kde); below: scatter of a random subset of each
    group's draws (``max_points``, all chains pooled, from the stream ``report/corner`` of
    ``seed``). Axes are shared by column (and by row below the diagonal); limits are the
    0.1-99.9 % quantiles of all groups' draws.
    """
    import arviz as az
    from matplotlib.patches import Patch

    groups = theta_groups(pc)
    if not groups:
        raise BayesGPDMError("no hyperparameter posterior in pc.models[*].idata")
    names = [n for n in groups[0][3].data_vars if all(n in g for *_, g in groups)]
    k = len(names)
    rng = Streams(seed).rng("report/corner")
    side = min(WIDTH_IN, 2.2 * k + 0.6)
    fig = new_figure(side, side)
    axes = np.asarray(fig.subplots(k, k, squeeze=False, sharex="col"))
    for j in range(2, k):
        for i in range(1, j):
            axes[j, i].sharey(axes[j, 0])
    values = {}
    for _, label, _, post in groups:
        flat = {n: np.asarray(post[n].values).reshape(-1) for n in names}
        size = next(iter(flat.values())).size
        pick = rng.choice(size, size=min(max_points, size), replace=False)
        values[label] = {n: v[pick][None] for n, v in flat.items()}
    with arviz_style():
        for _, label, colour, _ in groups:
            az.plot_pair(
                values[label],
                var_names=names,
                kind="scatter",
                marginals=True,
                ax=axes,
                scatter_kwargs={"color": colour, "alpha": 0.35, "s": 2, "lw": 0},
                marginal_kwargs={"color": colour, "fill_kwargs": {"alpha": 0.2}},
            )
    for i, n in enumerate(names):
        v = np.concatenate([np.asarray(post[n].values).ravel() for *_, post in groups])
        lo, hi = np.quantile(v, [0.001, 0.999])
        pad = 0.05 * (hi - lo + 1e-9)
        axes[-1, i].set_xlim(lo - pad, hi + pad)
        if i:
            axes[i, 0].set_ylim(lo - pad, hi + pad)
        axes[i, i].set_yticks([])
        axes[i, i].set_ylim(bottom=0)
    for j in range(k):
        for i in range(j + 1):
            ax = axes[j, i]
            ax.set_xlabel(theta_label(names[i]) if j == k - 1 else "", fontsize=7)
            ylabel = "density (no unit)" if i == j else theta_label(names[j])
            ax.set_ylabel(ylabel if i == 0 else "", fontsize=7)
            ax.tick_params(labelsize=6)
    handles = [Patch(color=c, label=label) for _, label, c, _ in groups]
    fig.legend(handles=handles, loc="upper right", fontsize=8, frameon=False)
    fig.suptitle("hyperparameter posterior (all chains pooled)", fontsize=10)
    return fig


def khat_plot(pc) -> Figure:
    """Pareto shape ``k`` of each training transition's PSIS-LOO weights
    (:func:`arviz.plot_khat`, the summary's values), one panel per model.

    Lines at 0, ArviZ's ``good_k`` and 1; the points above 0.7 were computed again from the
    posterior without them (the summary's ``loo.refitted``); their PSIS ``k`` is drawn.
    """
    import arviz as az
    import xarray as xr

    fig = new_figure(3.0)
    axes = np.atleast_1d(fig.subplots(1, len(models_of(pc.models)), sharey=True))
    with arviz_style():
        for ax, m in zip(axes, models_of(pc.models), strict=True):
            loo = (pc.summary.get(m) or {}).get("loo") or {}
            k = np.asarray(loo.get("pareto_k", []), dtype=np.float64)
            if not k.size:
                ax.text(0.5, 0.5, "no PSIS-LOO", transform=ax.transAxes, ha="center")
            else:
                good_k = float(loo.get("good_k", 0.7))
                elpd = az.ELPDData(
                    data=[xr.DataArray(k, dims=["transition"]), good_k],
                    index=["pareto_k", "good_k"],
                )
                az.plot_khat(
                    elpd,
                    ax=ax,
                    textsize=8,
                    color=model_colours()[m],
                    show_hlines=True,
                    hlines_kwargs={"color": reference_colour()},
                )
            above = int(np.sum(k > 0.7))
            ax.set_xlabel("training transition (index)", fontsize=9)
            ax.set_ylabel("Pareto k (no unit)", fontsize=9)
            ax.set_title(f"{m}: {k.size} transitions, {above} with k > 0.7", fontsize=9)
    axes[-1].yaxis.label.set_visible(False)
    return fig


def heldout(pc) -> Figure:
    """Per-draw held-out mean log density per transition (nats), the models overlaid."""
    fig = new_figure(3.0)
    ax = fig.subplots()
    colours = model_colours()
    draws = {
        m: np.asarray(pc.models[m].heldout_pointwise).mean(axis=1)
        for m in models_of(pc.models)
        if pc.models[m].heldout_pointwise is not None
    }
    draws = {m: v[np.isfinite(v)] for m, v in draws.items()}
    draws = {m: v for m, v in draws.items() if v.size}
    if draws:
        pooled = np.concatenate(list(draws.values()))
        lo, hi = float(pooled.min()), float(pooled.max())
        if hi - lo < 1e-9:
            lo, hi = lo - 0.5, hi + 0.5
        bins = np.linspace(lo, hi, 31)
        for m, v in draws.items():
            ax.hist(v, bins=bins, color=colours[m], alpha=0.5, label=m, histtype="stepfilled")
            ax.axvline(np.median(v), color=colours[m], lw=1.2, label=f"{m} median")
        ax.legend(fontsize=8)
        _count_axis(ax)
    else:
        ax.text(
            0.5, 0.5, "no held-out clip was scored", transform=ax.transAxes, ha="center",
            va="center",
        )  # fmt: skip
    clip = pc.summary.get("heldout_clip") if isinstance(pc.summary, Mapping) else None
    _set_labels(
        ax,
        "held-out mean log density per transition (nats)",
        "draws (count)",
        f"held-out one-step log density{' on ' + clip if clip else ''} per posterior draw",
    )
    return fig


def _pit_panel(ax, u, colour: str, title: str) -> None:
    """The ECDF of PIT values ``u`` less the uniform's, with ArviZ's 95 % simultaneous band."""
    import arviz as az
    from scipy.stats import uniform

    u = np.asarray([] if u is None else u, dtype=np.float64).ravel()
    u = u[np.isfinite(u)]
    if u.size < 2:
        ax.text(0.5, 0.5, "no values", transform=ax.transAxes, ha="center", va="center")
    else:
        az.plot_ecdf(
            u,
            cdf=uniform(0, 1).cdf,
            difference=True,
            confidence_bands=True,
            ci_prob=0.95,
            ax=ax,
            plot_kwargs={"color": colour},
            fill_kwargs={"color": reference_colour(), "alpha": 0.25},
            random_state=0,
        )
        ax.axhline(0.0, color=reference_colour(), lw=0.8)
    ax.set_xlabel("PIT value u (no unit)", fontsize=9)
    ax.set_ylabel("ECDF(u) − u", fontsize=9)
    ax.set_title(title, fontsize=9)


def _coverage_title(model: str, calibration) -> str:
    from ..metrics.calibration import coverage_text

    return f"{model}: coverage {coverage_text(calibration)} at 50/80/95 %"


def heldout_pit(pc) -> Figure:
    """Calibration of the held-out one-step predictive: the empirical CDF of the held-out next
    points' PIT values less the uniform's (:func:`arviz.plot_ecdf` with ``difference=True``
    and its 95 % simultaneous band for independent uniforms), one panel per model, with the
    coverage of the 50 / 80 / 95 % central intervals in the title (the summary's).
    """
    fig = new_figure(3.0)
    axes = np.atleast_1d(fig.subplots(1, len(models_of(pc.models)), sharey=True))
    with arviz_style():
        for ax, m in zip(axes, models_of(pc.models), strict=True):
            cal = ((pc.summary.get(m) or {}).get("heldout") or {}).get("calibration")
            _pit_panel(ax, pc.models[m].heldout_pit, model_colours()[m], _coverage_title(m, cal))
    axes[-1].yaxis.label.set_visible(False)
    return fig


def loo_pit(pc) -> Figure:
    """LOO-PIT of the training targets (the points whose Pareto ``k`` is at most 0.7), drawn as
    :func:`heldout_pit`, one panel per model.
    """
    fig = new_figure(3.0)
    axes = np.atleast_1d(fig.subplots(1, len(models_of(pc.models)), sharey=True))
    with arviz_style():
        for ax, m in zip(axes, models_of(pc.models), strict=True):
            loo = (pc.summary.get(m) or {}).get("loo") or {}
            u = pc.models[m].loo_pit
            if u is not None:
                k = np.asarray(loo.get("pareto_k", np.zeros(len(u))), dtype=np.float64)
                u = np.asarray(u)[k <= 0.7]
            _pit_panel(ax, u, model_colours()[m], _coverage_title(m, loo.get("calibration")))
    axes[-1].yaxis.label.set_visible(False)
    return fig


__all__ = [
    "DPI",
    "METRIC_UNITS",
    "MODELS",
    "THETA_UNITS",
    "WIDTH_IN",
    "arviz_style",
    "band_colours",
    "contact_timeline",
    "draw_state_strip",
    "ess_evolution_plot",
    "feet",
    "figure1",
    "figure_png",
    "foot_bands",
    "heldout",
    "heldout_pit",
    "loo_pit",
    "khat_plot",
    "label_colours",
    "latent_trajectory",
    "learned_state_timeline",
    "mean_rollouts",
    "metric_names",
    "metric_posteriors",
    "model_idata",
    "new_figure",
    "pair_plot",
    "rank_plot",
    "reference_colour",
    "switched_state_colours",
    "theta_groups",
    "theta_label",
    "training_metrics",
    "training_positions",
]
