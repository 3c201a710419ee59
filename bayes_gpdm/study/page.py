"""The study page: the pooled answer first, a forest plot per variant, every cell in a table.

Self-contained like the report's page (figures embedded as PNG, the report's palette and CSS,
:func:`~bayes_gpdm.report.page.page_css`); its only links are to the cells' own report pages,
inside the study's folder.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..report.page import data_uri, esc, html_table, num, page_css
from .pooled import EFFECTS


def _label(effect: str) -> str:
    label, unit, _ = EFFECTS[effect]
    return f"{label} ({unit})" if unit else label


def forest_figure(variant: Mapping) -> bytes:
    """PNG of one variant's forest plot: per clip the switched − unswitched estimate with its
    90 % interval, the pooled effect μ and the effect on a new clip, one panel per effect.
    """
    from ..report.figures import figure_png, new_figure
    from ..report.palette import model_colours, neutral_colour

    clips = list(variant["clips"])
    effects = list(EFFECTS)
    rows = len(clips) + 2
    fig = new_figure(1.2 + 0.32 * rows)
    axes = fig.subplots(1, len(effects), sharey=True)
    grey, pooled_colour = neutral_colour(), model_colours()["switched"]
    ys = np.arange(rows)[::-1]
    labels = [*clips, "pooled μ", "new clip"]
    for ax, effect in zip(axes, effects, strict=True):
        for y, clip in zip(ys[: len(clips)], clips, strict=True):
            e = variant["clips"][clip].get(effect)
            if e is None:
                continue
            ax.plot([e["q05"], e["q95"]], [y, y], color="#333333", lw=1.4)
            ax.plot([e["estimate"]], [y], "o", color="#333333", ms=4)
        p = (variant.get("pooled") or {}).get(effect)
        if p is not None:
            for y, part, marker in ((ys[-2], "mu", "D"), (ys[-1], "new_clip", "s")):
                q = p[part]
                ax.plot([q["q05"], q["q95"]], [y, y], color=pooled_colour, lw=2.2)
                ax.plot([q["median"]], [y], marker, color=pooled_colour, ms=5)
        ax.axvline(0.0, color=grey, lw=1.0, zorder=0)
        ax.set_xlabel(f"switched − unswitched\n{_label(effect)}", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(axis="x", color=grey, alpha=0.4, lw=0.5)
    axes[0].set_yticks(ys, labels, fontsize=7)
    axes[0].set_ylim(-0.7, rows - 0.3)
    return figure_png(fig)


def _pooled_sentence(effect: str, p: Mapping | None) -> str:
    label, unit, better = EFFECTS[effect]
    if p is None:
        return f"<li>{esc(label)}: no clip has a value.</li>"
    mu, tau = p["mu"], p["tau"]
    u = f" {unit}" if unit else ""
    favour = p["p_positive"] if better == "higher" else 1.0 - p["p_positive"]
    flag = "" if p["converged"] else " ⚠ the sampler did not meet its stopping rule"
    return (
        f"<li><b>{esc(label)}</b>: pooled switched − unswitched {num(mu['median'])}{esc(u)} "
        f"[90 % {num(mu['q05'])}, {num(mu['q95'])}] over {p['num_clips']} clip(s); "
        f"between-clip spread τ {num(tau['median'])} [{num(tau['q05'])}, {num(tau['q95'])}]; "
        f"a new clip {num(p['new_clip']['q05'])} to {num(p['new_clip']['q95'])}. "
        f"P(switching is better: {esc(better)}) = {num(favour, 2)}.{esc(flag)}</li>"
    )


def _variant_name(v: Mapping) -> str:
    return ", ".join(f"{k} {v2}" for k, v2 in v.items())


def _seconds(c: Mapping):
    """A cell's run time: now, or (finished before) its report's wall time."""
    return c.get("report_wall_s") if c["status"] == "skipped" else c.get("seconds")


def _cells_table(cells) -> str:
    rows = []
    for c in cells:
        link = (
            f'<a href="{esc(c["folder"])}/index.html">{esc(c["name"])}</a>'
            if c["status"] in ("done", "skipped")
            else esc(c["name"])
        )
        checks = c.get("failed_checks")
        if c["status"] == "error":
            flags = f'<td class="fail">⚠ {esc(c.get("error"))}</td>'
        elif checks:
            flags = f'<td class="fail">⚠ {esc("; ".join(checks))}</td>'
        else:
            flags = "<td>every check passed</td>"
        rows.append(
            f"<tr><td>{link}</td><td>{esc(c['clip'])}</td><td>{esc(c['grid_point']['seed'])}</td>"
            f"<td>{esc(c['status'])}</td><td>{num(_seconds(c))}</td>{flags}</tr>"
        )
    return html_table(["cell", "clip", "seed", "status", "seconds", "checks"], rows, "cells")


def render_study_page(study: Mapping) -> str:
    """The HTML page of ``study.json``'s document (:func:`~bayes_gpdm.study.run.study_summary`)."""
    n_err = sum(c["status"] == "error" for c in study["cells"])
    n_flag = sum(bool(c.get("failed_checks")) for c in study["cells"])
    head = [
        f"<p>{len(study['cells'])} cells ({len(study['clips'])} clips × "
        f"{len(study['cells']) // max(len(study['clips']), 1)} grid points), "
        f"{n_err} failed, {n_flag} with a failed check; config {esc(study['config'])}.</p>"
    ]
    if n_err:
        head.append(
            '<p class="status fail">⚠ Cells that failed are not in the pooled answer; their '
            "errors are in the table below and in cells/&lt;name&gt;.error.json.</p>"
        )
    parts = []
    for i, v in enumerate(study["variants"]):
        name = _variant_name(v["variant"])
        items = "".join(_pooled_sentence(e, (v.get("pooled") or {}).get(e)) for e in EFFECTS)
        img = data_uri(forest_figure(v), "image/png")
        parts.append(
            f'<section id="variant-{i}"><h2>{esc(name)}</h2><ul class="models">{items}</ul>'
            f'<figure><img src="{img}" alt="forest plot: {esc(name)}">'
            "<figcaption>Per clip, the posterior of the switched − unswitched difference "
            "(dot: mean of the difference's draws, seeds pooled; line: 90 % interval); pooled "
            "μ (diamond) and a new clip μ + τε (square) from the random-effects model, median "
            "and 90 % interval. Metrics at the verdict's predictive level; held-out density per "
            "transition with its between-transition and Monte-Carlo error.</figcaption>"
            "</figure></section>"
        )
    cells = f'<section id="cells"><h2>Cells</h2>{_cells_table(study["cells"])}</section>'
    title = f"Study: switched vs unswitched GPDM on {len(study['clips'])} clip(s)"
    return (
        "<!DOCTYPE html>\n"
        '<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{esc(title)}</title><style>{page_css()}</style></head><body>"
        f"<h1>{esc(title)}</h1>" + "".join(head) + "".join(parts) + cells + "</body></html>\n"
    )


__all__ = ["forest_figure", "render_study_page"]
