"""The report page: one self-contained HTML5 document (inline CSS, images as data URIs).

:func:`render_page` turns a :class:`~bayes_gpdm.experiment.run.PosteriorComparison` and its
rendered figures into a complete page with the sections of the report issue, in its order
(:data:`SECTIONS`): the summary (the answer first: the verdict, each sentence linked to its
evidence, the convergence status, the models compared, the training and held-out clips), data
overview, Figure 1, latent trajectory, mean rollouts, foot bands, metric posteriors,
hyperparameter posterior, diagnostics, model comparison, animation, downloads and a
colour-accessibility note. The page computes no number: every one comes from the summary
(``summary.json``) or the pipeline's typed results. Nothing is fetched: no scripts, fonts or style
sheets; figures are ``data:image/png;base64,`` URIs; the animation is embedded too unless it is
larger than ``embed_limit`` bytes, in which case it is linked by its bare file name (to be
copied beside ``index.html``). Every text from the data is HTML-escaped.

Diagnostics cells fail, and are flagged with ``class="fail"`` and a visible ``⚠``, by the
thresholds of :mod:`bayes_gpdm.inference.diagnostics`: ``R-hat > RHAT_MAX``, bulk ESS or ESS
from τ ``< ESS_MIN``, chain length ``≤ TAU_FACTOR · τ``, acceptance outside
``ACCEPTANCE_BAND``, any divergence; PSIS-LOO is flagged when some Pareto ``k`` exceeds ArviZ's
``good_k``.
"""

from __future__ import annotations

import base64
import html
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from ..errors import BayesGPDMError
from ..experiment import LEARNED, models_of
from ..experiment.predict import KIND_LABELS, KINDS
from ..inference.diagnostics import ACCEPTANCE_BAND, ESS_MIN, RHAT_MAX, TAU_FACTOR
from ..metrics.calibration import coverage_text
from .palette import (
    VISIONS,
    cvd_report,
    model_colours,
    neutral_colour,
    sequential_ramp,
    state_colours,
)
from .verdict import (
    CLASSIFIERS,
    diagnostic_failures,
    failed_checks,
    verdict_items,
    verdict_level,
)

#: The sections holding the evidence of each verdict topic (:data:`.verdict.TOPICS`).
EVIDENCE = {
    "metrics": ("metrics", "foot-bands"),
    "heldout": ("comparison",),
    "loo": ("comparison",),
    "levels": ("metrics", "foot-bands"),
    "checks": ("diagnostics", "comparison"),
}

#: ``(id, heading, figure-key prefixes)`` of the page's sections, in order.
SECTIONS = (
    ("summary", "Summary", ()),
    ("overview", "Data overview", ("contact_timeline",)),
    ("figure1", "Figure 1: latent dimension", ("figure1",)),
    ("latent", "Latent trajectory", ("latent_trajectory",)),
    ("rollouts", "Mean rollouts", ("mean_rollouts",)),
    ("foot-bands", "Posterior predictive foot bands", ("foot_bands",)),
    ("metrics", "Metric posteriors", ("metric_posteriors",)),
    ("hyperparameters", "Hyperparameter posterior", ("pair",)),
    ("diagnostics", "Sampler diagnostics", ("rank", "ess_evolution")),
    ("comparison", "Model comparison", ("heldout", "loo_pit", "khat")),
    ("learned-states", "Learned states", ("learned_states",)),
    ("animation", "Animation", ()),
    ("downloads", "Downloads", ()),
    ("accessibility", "Colour accessibility", ()),
)
#: Largest animation embedded as a data URI (bytes); larger ones are linked by file name.
EMBED_LIMIT = 4_000_000
#: Marker of a failed check.
FLAG = "⚠"


# --------------------------------------------------------------------------- formatting


def esc(x) -> str:
    """HTML-escaped text of anything."""
    return html.escape(str(x), quote=True)


def num(x, digits: int = 3) -> str:
    """A number for a table: ``digits`` significant figures, ``n/a`` for missing or non-finite."""
    if x is None:
        return "n/a"
    try:
        v = float(x)
    except (TypeError, ValueError):
        return esc(x)
    if not math.isfinite(v):
        return "n/a" if math.isnan(v) else ("∞" if v > 0 else "−∞")
    if v == 0:
        return "0"
    mag = math.floor(math.log10(abs(v)))
    if mag >= 5 or mag < -3:
        s = f"{v:.{max(digits - 1, 0)}e}"
    else:
        s = f"{v:.{max(digits - 1 - mag, 0)}f}"
    return s.replace("-", "−")


def _interval(ci, digits: int = 3) -> str:
    if ci is None:
        return "n/a"
    return f"[{num(ci[0], digits)}, {num(ci[1], digits)}]"


def _cell(text: str, fail: bool = False, *, title: str = "", rowspan: int = 1) -> str:
    t = f' title="{esc(title)}"' if title else ""
    if rowspan > 1:
        t += f' rowspan="{rowspan}"'

    if fail:
        return f'<td class="fail"{t}>{FLAG} {text}</td>'
    return f"<td{t}>{text}</td>"


def html_table(header: Sequence[str], rows: Sequence[str], cls: str = "") -> str:
    c = f' class="{cls}"' if cls else ""
    head = "".join(f"<th>{h}</th>" for h in header)
    return f"<table{c}><thead><tr>{head}</tr></thead><tbody>{''.join(rows)}</tbody></table>"


def data_uri(data: bytes, mime: str) -> str:
    return f"data:{mime};base64,{base64.b64encode(data).decode('ascii')}"


def _image_bytes(image) -> bytes:
    if isinstance(image, bytes | bytearray):
        return bytes(image)
    p = Path(image)
    if not p.is_file():
        raise BayesGPDMError(f"figure image {p} does not exist (expected PNG bytes or a file)")
    return p.read_bytes()


def _mime(data: bytes) -> str:
    if data.startswith(b"\x89PNG"):
        return "image/png"
    if data[:6] in (b"GIF87a", b"GIF89a"):
        return "image/gif"
    if data[:3] == b"\xff\xd8\xff":
        return "image/jpeg"
    if data.lstrip().startswith(b"<svg") or b"<svg" in data[:200]:
        return "image/svg+xml"
    raise BayesGPDMError("figure image is not PNG, GIF, JPEG or SVG")


def _check_relative(name: str) -> str:
    n = str(name)
    if (
        not n
        or "://" in n
        or n.startswith(("/", "\\"))
        or ".." in Path(n).parts
        or os.path.isabs(n)
        or n.lower().startswith(("javascript:", "data:", "file:"))
    ):
        raise BayesGPDMError(
            f"download {name!r} must be a relative file name beside index.html (no URL, no "
            "absolute path, no '..')"
        )
    return n


# --------------------------------------------------------------------------- sections


def _figures_html(figures: Mapping, prefixes: Sequence[str], used: set) -> str:
    out = []
    for key, value in figures.items():
        if key in used or not any(key.startswith(p) for p in prefixes):
            continue
        used.add(key)
        image, caption = value
        data = _image_bytes(image)
        out.append(
            f'<figure id="fig-{esc(key)}"><img src="{data_uri(data, _mime(data))}" '
            f'alt="{esc(caption)}"><figcaption>{esc(caption)}</figcaption></figure>'
        )
    return "".join(out)


def _swatch(colour: str) -> str:
    return f'<span class="swatch" style="background:{esc(colour)}"></span>'


def _seam_note(c) -> str:
    """Why a training clip marked cyclic is open, or why one is closed over a jump: ``"open: its
    closing step 0.574 is 2.29x its largest step 0.25"`` (empty when its seam is smooth or it was
    never marked cyclic).
    """
    sm = c.seam
    if sm is None or not sm.is_jump:
        return ""
    if c.cyclic:
        return f"closed as asked, although {sm.describe()}"
    return f"open: {sm.describe()}" if c.motion.loop else ""


def _closing(c) -> str:
    """``", cyclic"``, ``", open: ..."`` or nothing, after a clip's frames."""
    note = esc(_seam_note(c))
    if c.cyclic:
        return ", cyclic" + (f" ({note})" if note else "")
    return f", {note}" if note else ""


def _overview(pc) -> str:
    fm = pc.fitted
    s = pc.summary
    labels = fm.labels
    d = fm.latent_map.latent_dim
    energy = float(np.asarray(fm.latent_map.energy)[d - 1])
    frames = int(s.get("frames", fm.motion.num_frames))
    rate = float(s.get("frame_rate", fm.motion.frame_rate))
    colours = state_colours(tuple(labels.alphabet))
    every = np.concatenate([c.labels.states for c in fm.clips])  # every training frame
    states = "".join(
        f"<li>{_swatch(colours[n])}{esc(n)}: {100 * np.mean(every == k):.0f} % of frames</li>"
        for k, n in enumerate(labels.alphabet)
    )
    sw = fm.switched
    dropped = f" (dropped as too rare: {esc(', '.join(sw.dropped))})" if sw.dropped else ""
    st = s.get("settings", {})
    clips = fm.clips
    if len(clips) == 1:
        train = [("clip", esc(s.get("clip", fm.motion.name))), ("frames", f"{frames}")]
        note = _seam_note(clips[0])
        cyclic = [("cyclic", ("yes" if fm.cyclic else "no") + (f" ({esc(note)})" if note else ""))]
    else:
        items = "".join(
            f"<li>{esc(c.name)}: {c.motion.num_frames} frames{_closing(c)}</li>" for c in clips
        )
        train = [
            (f"training clips ({len(clips)})", f'<ul class="clips">{items}</ul>'),
            ("frames", f"{frames}, all training clips together"),
        ]
        cyclic = [("rollouts start from", f"{esc(fm.motion.name)}, frame 0")]
    rows = [
        *train,
        ("frame rate", f"{num(rate)} frames/s"),
        ("duration", f"{num(frames / rate)} s"),
        *cyclic,
        ("latent dimension", f"{d}"),
        ("energy captured", f"{100 * energy:.1f} %"),
        ("states (labels)", f'<ul class="states">{states}</ul>'),
        ("switched model states", esc(", ".join(sw.alphabet)) + dropped),
        (
            "held-out clips" if len(s.get("heldout_clips") or []) > 1 else "held-out clip",
            esc(s.get("heldout_clip") or "none"),
        ),
        ("posterior draws (predictive)", esc(st.get("num_draws", "n/a"))),
        ("rollout steps", esc(st.get("num_steps", "n/a"))),
        ("seed", esc(s.get("seed", "n/a"))),
    ]
    body = "".join(f"<tr><th>{k}</th><td>{v}</td></tr>" for k, v in rows)
    return f'<table class="facts"><tbody>{body}</tbody></table>'


def _section_link(sid: str) -> str:
    heading = next(h for i, h, _ in SECTIONS if i == sid)
    return f'<a href="#{sid}">{esc(heading)}</a>'


def summary_html(pc) -> str:
    """The answer first: the convergence status (every failed check, listed), the verdict (each
    sentence with links to its evidence; the sentence on the checks is the status row), the
    models compared and the clips, all read from ``pc.summary``.
    """
    s = pc.summary
    items = "".join(
        f'<li>{esc(text)} <span class="evidence">Evidence: '
        + ", ".join(_section_link(sid) for sid in EVIDENCE[topic])
        + "</span></li>"
        for text, topic in verdict_items(s)
        if topic != "checks"
    )
    checks = next(text for text, topic in verdict_items(s) if topic == "checks")
    per = diagnostic_failures(s)
    samplers = ", ".join(
        f"{esc(k)} {'passed' if not v else f'{FLAG} {len(v)} failed'}" for k, v in per.items()
    )
    links = f"{_section_link('diagnostics')}, {_section_link('comparison')}"
    n = len(failed_checks(s))
    head = f"{FLAG} {n} check{'s' if n > 1 else ''} failed. " if n else ""
    status = (
        f'<p class="status {"fail" if n else "ok"}">{head}{esc(checks)}</p>'
        f'<p class="note">Convergence checks per sampler: {samplers}. Evidence: {links}</p>'
    )
    fm = pc.fitted
    sw = fm.switched
    st = s.get("settings", {})
    level = verdict_level(s)
    dropped = f"; too rare, absorbed: {', '.join(sw.dropped)}" if sw.dropped else ""
    models = (
        f"<li>{_swatch(model_colours()['unswitched'])}<b>unswitched</b>: one GP dynamics for "
        "every frame</li>"
        f"<li>{_swatch(model_colours()['switched'])}<b>switched</b>: one GP dynamics per contact "
        f"state ({esc(', '.join(sw.alphabet))}{esc(dropped)})"
        + (" and a classifier of the state from the latent point" if sw.classifier else "")
        + "</li>"
    )
    if LEARNED in pc.models:
        names = pc.models[LEARNED].draws.spec.state_names
        models += (
            f"<li>{_swatch(model_colours()[LEARNED])}<b>{LEARNED}</b>: the switched model on "
            f"states learned without labels ({esc(', '.join(names))}; "
            f"{_section_link('learned-states')}), one GP dynamics per learned state and a "
            "classifier of the state</li>"
        )
    frames, rate = s.get("frames"), s.get("frame_rate")
    held = s.get("heldout_clip")
    n_held = ((s.get("unswitched") or {}).get("heldout") or {}).get("num_transitions")
    several = len(s.get("heldout_clips") or []) > 1
    if len(fm.clips) == 1:
        training = (
            "training clip",
            f"{esc(s.get('clip', fm.motion.name))}: {esc(frames)} frames at {num(rate)} "
            f"frames/s{_closing(fm.clips[0])} ({_section_link('overview')})",
        )
    else:
        training = (
            f"training clips ({len(fm.clips)})",
            ", ".join(f"{esc(c.name)} ({c.motion.num_frames}{_closing(c)})" for c in fm.clips)
            + f": {esc(frames)} frames at {num(rate)} frames/s, one latent map, no transition "
            f"across clips; rollouts start from {esc(fm.motion.name)}'s first frame "
            f"({_section_link('overview')})",
        )
    rows = [
        ("checks", status),
        ("verdict", f'<ol class="verdict" id="verdict">{items}</ol>'),
        ("models compared", f'<ul class="models">{models}</ul>'),
        training,
        (
            "held-out clips" if several else "held-out clip",
            f"{esc(held)}: {esc(n_held)} transitions scored ({_section_link('comparison')})"
            if held
            else "none (no held-out score)",
        ),
        (
            "posterior predictive",
            f"{esc(st.get('num_draws', 'n/a'))} posterior draws, rollouts of "
            f"{esc(st.get('num_steps', 'n/a'))} steps; the verdict reads the "
            f"{esc(KIND_LABELS.get(level, level))}",
        ),
    ]
    body = "".join(f"<tr><th>{k}</th><td>{v}</td></tr>" for k, v in rows)
    return f'<table class="facts glance"><tbody>{body}</tbody></table>'


def _diverged_note(summary: Mapping, kind: str) -> str:
    """How many draws of each model diverged and were left out of the other metrics."""
    parts = []
    for m in models_of(summary):
        d = (summary.get(m, {}).get("metrics", {}).get(kind) or {}).get("diverged")
        if d is None or d.get("mean") is None:
            continue
        n = int(d.get("num_draws", 0)) - int(d.get("num_missing", 0))
        k = round(float(d["mean"]) * n)
        parts.append(f"{m} {k} of {n}")
    if not parts:
        return ""
    return (
        '<p class="note">Diverged draws (their trajectory left the training region: farther '
        "from the training latent curve than a few training amplitudes), excluded from every "
        f"metric below except <code>diverged</code> and from the foot bands: {'; '.join(parts)}."
        "</p>"
    )


def _metrics_table(summary: Mapping, kind: str, reference: Mapping | None) -> str:
    names: list[str] = []
    for m in models_of(summary):
        for k in summary.get(m, {}).get("metrics", {}).get(kind) or {}:
            if k not in names:
                names.append(k)
    rows = []
    models = models_of(summary)
    span = len(models)
    for name in names:
        for i, m in enumerate(models):
            r = (summary.get(m, {}).get("metrics", {}).get(kind) or {}).get(name)
            if r is None:
                continue
            first = f'<th rowspan="{span}">{esc(name)}</th>' if i == 0 else ""
            ref = reference.get(name) if reference else None
            ref_cell = f'<td rowspan="{span}">{num(ref)}</td>' if i == 0 and reference else ""
            div = int(r.get("num_diverged", 0))
            miss = int(r.get("num_missing", 0)) - div
            used = int(r.get("num_draws", 0)) - div - miss
            rows.append(
                f'<tr>{first}<td class="model">{_swatch(model_colours()[m])}{m}</td>'
                f"<td>{num(r.get('mean'))}"
                f"</td><td>{num(r.get('median'))}</td>"
                f'<td class="model">{_interval(r.get("ci90"))}</td>'
                f"<td>{num(r.get('sd'))}</td><td>{used}</td><td>{div}</td><td>{miss}</td>"
                f"{ref_cell}</tr>"
            )
    header = [
        "metric", "model", "mean", "median", "90 % CI", "sd", "draws used",
        "excluded: diverged", "draws without value",
    ]  # fmt: skip
    if reference:
        several = len(summary.get("clips") or []) > 1
        header.append("training clips (pooled)" if several else "training clip")
    return _diverged_note(summary, kind) + html_table(header, rows, "metrics")


def metrics_html(summary: Mapping, reference: Mapping | None = None) -> str:
    """The metric tables: the verdict's predictive level first, the other levels folded."""
    level = verdict_level(summary)
    kinds = [level] + [k for k in KINDS if k != level]
    out = []
    for k in kinds:
        if not any((summary.get(m, {}).get("metrics") or {}).get(k) for m in models_of(summary)):
            continue
        note = (
            f'<p class="note">Per-draw metrics of the {esc(KIND_LABELS[k])}, one trajectory per '
            "posterior draw" + (": the level the verdict reads.</p>" if k == level else ".</p>")
        )
        table = note + _metrics_table(summary, k, reference)
        if k == level:
            out.append(f"<h3>{esc(KIND_LABELS[k])}</h3>" + table)
        else:
            out.append(f"<details><summary>{esc(KIND_LABELS[k])}</summary>{table}</details>")
    return "".join(out)


def _diag_entries(summary: Mapping, pc=None) -> list[tuple[str, Mapping]]:
    out = []
    for m in models_of(summary):
        d = summary.get(m, {}).get("diagnostics")
        if isinstance(d, Mapping):
            out.append((m, d))
        elif isinstance(d, Sequence):
            names = [] if pc is None else list(pc.models[m].draws.spec.state_names)
            for s, ds in enumerate(d):
                label = names[s] if s < len(names) else f"state {s}"
                out.append((f"{m}: {label}", ds))
    for m, label in CLASSIFIERS:
        c = summary.get(m, {}).get("classifier_diagnostics")
        if isinstance(c, Mapping):
            out.append((label, c))
    return out


def _learned_states_rows(summary: Mapping) -> list[str]:
    """The learned states' Gibbs sampler in the diagnostics table (``report --states``): per
    state, the R-hat over chains and τ (sweeps) of its fraction, the ESS from τ, the range of
    the moves' acceptance, and the time of one sweep.
    """
    ls = summary.get("learned_states")
    if not isinstance(ls, Mapping):
        return []
    states = ls.get("states") or []
    n, length = len(states), int(ls.get("draws_per_chain", 0))
    chains = int(ls.get("chains", 0))
    # a move that made no proposal has no rate (NaN, None in summary.json)
    acc = [a for a in (ls.get("acceptance") or {}).values() if a is not None and a == a]
    acc_txt = f"{num(min(acc), 2)}–{num(max(acc), 2)} (moves)" if acc else "n/a"
    sweep = (ls.get("sweep_ms") or {}).get("median")
    label = "learned states (Gibbs" + (f"; {sweep:.1f} ms per sweep)" if sweep else ")")
    rows = []
    for i, st in enumerate(states):
        rh, tau = st.get("r_hat"), st.get("tau_sweeps")
        etau = None if not tau else chains * length / tau
        head = f'<th rowspan="{n}">{esc(label)}</th>' if i == 0 else ""
        tail = _cell(acc_txt, rowspan=n) + _cell("n/a", rowspan=n) if i == 0 else ""
        rows.append(
            f"<tr>{head}<td>fraction of state{st.get('state', i)}</td>"
            + _cell(num(rh, 4), rh is not None and not rh <= RHAT_MAX, title=f"≤ {RHAT_MAX}")
            + "<td>n/a</td><td>n/a</td>"
            + _cell(num(tau), tau is not None and not length > TAU_FACTOR * tau,
                    title=f"chain > {TAU_FACTOR:g} τ (sweeps)")
            + _cell(num(etau))
            + tail
            + "</tr>"
        )  # fmt: skip
    return rows


def diagnostics_html(summary: Mapping, pc=None) -> str:
    """The diagnostics table (one row per sampler and parameter) and the list of warnings."""
    rows = []
    warnings = []
    for label, d in _diag_entries(summary, pc):
        table = d.get("table", {})
        stats = d.get("stats", {})
        length = stats.get("chain_length")
        acc = stats.get("acceptance")
        acc = None if acc is None else np.atleast_1d(np.asarray(acc, float))
        lo, hi = ACCEPTANCE_BAND
        acc_fail = acc is not None and bool(np.any((acc < lo) | (acc > hi)))
        acc_txt = "n/a" if acc is None else f"{num(acc.min(), 2)}–{num(acc.max(), 2)}"
        div = stats.get("divergences")
        div_fail = div is not None and int(div) > 0
        div_txt = "n/a" if div is None else str(int(div))
        for i, (p, row) in enumerate(table.items()):
            rh, eb, et = row.get("r_hat"), row.get("ess_bulk"), row.get("ess_tail")
            tau, etau = row.get("tau"), row.get("ess_tau")
            tau_fail = tau is not None and length is not None and not length > TAU_FACTOR * tau
            n = len(table)
            head = f'<th rowspan="{n}">{esc(label)}</th>' if i == 0 else ""
            tail = (
                _cell(acc_txt, acc_fail, title=f"band {lo}–{hi}", rowspan=n)
                + _cell(div_txt, div_fail, rowspan=n)
                if i == 0
                else ""
            )
            rows.append(
                f"<tr>{head}<td>{esc(p)}</td>"
                + _cell(num(rh, 4), rh is None or not rh <= RHAT_MAX, title=f"≤ {RHAT_MAX}")
                + _cell(num(eb), eb is None or not eb >= ESS_MIN, title=f"≥ {ESS_MIN:g}")
                + _cell(num(et), et is not None and not et >= ESS_MIN, title=f"≥ {ESS_MIN:g}")
                + _cell(num(tau), tau_fail, title=f"chain > {TAU_FACTOR:g} τ")
                + _cell(num(etau), etau is not None and not etau >= ESS_MIN)
                + tail
                + "</tr>"
            )
        warnings += [(label, w) for w in d.get("warnings", [])]
    rows += _learned_states_rows(summary)
    ls = summary.get("learned_states") or {}
    warnings += [("learned states", w) for w in ls.get("warnings", [])]
    header = [
        "sampler",
        "parameter",
        "R-hat",
        "bulk ESS",
        "tail ESS",
        "τ (steps)",
        "ESS from τ",
        "acceptance",
        "divergences",
    ]
    out = html_table(header, rows, "diagnostics")
    out += (
        f'<p class="note">Fails: R-hat &gt; {RHAT_MAX}, ESS &lt; {ESS_MIN:g}, chain length ≤ '
        f"{TAU_FACTOR:g} τ, acceptance outside {ACCEPTANCE_BAND[0]}–{ACCEPTANCE_BAND[1]}, any "
        "divergence. Chains are independent emcee ensembles (R-hat across ensembles).</p>"
    )
    if warnings:
        items = "".join(f"<li>{FLAG} <b>{esc(m)}</b>: {esc(w)}</li>" for m, w in warnings)
        out += f'<ul class="warnings">{items}</ul>'
    else:
        out += '<p class="ok">Every convergence check passed.</p>'
    return out


def comparison_html(summary: Mapping) -> str:
    """The model-comparison table: held-out elpd with MC error, PSIS-LOO with Pareto k."""
    rows = []
    for m in models_of(summary):
        r = summary.get(m, {})
        h = r.get("heldout")
        if h is not None:
            n = h.get("num_transitions") or 1
            held = (
                f"<td>{num(h['elpd'])} ± {num(h.get('mc_se'))}</td>"
                f"<td>{num(h['elpd'] / n)} ± {num(h.get('mc_se', float('nan')) / n)}</td>"
                f"<td>{num(h.get('se_points'))}</td><td>{int(n)}</td>"
                f"<td>{coverage_text(h.get('calibration'))}</td>"
            )
        else:
            held = '<td colspan="5">no held-out clip</td>'
        lo = r.get("loo")
        if lo is not None:
            ok = bool(lo.get("reliable", True))
            loo = (
                f"<td>{num(lo['elpd'])} ± {num(lo.get('se'))}</td><td>{num(lo.get('p_loo'))}</td>"
                + _cell(num(lo.get("max_k")), not ok, title=f"good_k {num(lo.get('good_k'))}")
                + _cell(str(lo.get("num_k_above_0_7", "n/a")), lo.get("num_k_above_0_7", 0) > 0)
                + _cell("yes" if ok else "no", not ok)
            )
        else:
            loo = '<td colspan="5">n/a</td>'
        rows.append(f'<tr><th class="model">{_swatch(model_colours()[m])}{m}</th>{held}{loo}</tr>')
    arhmm = _arhmm_row(summary)
    header = [
        "model",
        "held-out elpd ± MC error (nats)",
        "per transition (nats)",
        "se over transitions (nats)",
        "held-out transitions",
        "held-out coverage of the 50 / 80 / 95 % intervals",
        "PSIS-LOO elpd ± se (nats)",
        "p_loo",
        "max Pareto k",
        "k &gt; 0.7",
        "reliable",
    ]
    note = (
        '<p class="note">Held-out: log mean over posterior draws of the one-step predictive '
        "density of each held-out transition, summed (a switched model's states weighed by "
        "its classifier's predictive probabilities of the source frame's state, which a new "
        "take does not give); the ± is the Monte-Carlo error from the "
        "finite number of draws. Coverage: the fraction of the held-out next points' "
        "coordinates inside the central 50, 80 and 95 % intervals of their one-step posterior "
        "predictive (calibrated: 0.50 / 0.80 / 0.95; lower: overconfident). PSIS-LOO: "
        "Pareto-smoothed importance-sampling leave-one-out "
        "on the exact GP leave-one-out densities of the training transitions"
        + (
            f" (all {len(summary['clips'])} training clips' transitions)"
            if len(summary.get("clips") or []) > 1
            else ""
        )
        + ". "
        + refits_sentence(summary)
        + "</p>"
    )
    if arhmm:
        note += (
            '<p class="note">The AR-HMM (report --states): linear-Gaussian dynamics per state, '
            "as many states as learned, fitted by EM (dynamax; the best of its restarts), scored "
            "by the same one-step held-out density, filtered over its states: a point fit, "
            "with no posterior draws and so no Monte-Carlo error, coverage or LOO.</p>"
        )
    note += heldout_per_clip_html(summary)
    return html_table(header, rows + arhmm, "comparison") + note


def _arhmm_row(summary: Mapping) -> list[str]:
    """The AR-HMM baseline's row of the comparison table (``report --states``; none without)."""
    base = (summary.get("learned_states") or {}).get("arhmm")
    if not isinstance(base, Mapping):
        return []
    label = f"AR-HMM, K = {base['num_states']} (baseline)"
    h = base.get("heldout")
    if h is None:
        held = '<td colspan="5">no held-out clip</td>'
    else:
        n = h.get("num_transitions") or 1
        total = h["one_step_log_density_total"]
        held = (
            f"<td>{num(total)} (point fit)</td><td>{num(total / n)}</td><td>n/a</td>"
            f"<td>{int(n)}</td><td>n/a</td>"
        )
    return [f'<tr><th class="model">{esc(label)}</th>{held}<td colspan="5">n/a</td></tr>']


def learned_states_html(summary: Mapping) -> str:
    """The learned states of ``report --states`` (``summary["learned_states"]``; empty without):
    their posterior (fraction of transitions, R-hat and autocorrelation time of the fractions,
    the sweep time), the agreement with the contact labels, and the switched model fitted on
    their posterior mode beside the two models.
    """
    ls = summary.get("learned_states")
    if ls is None:
        return ""
    rows = []
    for st in ls["states"]:
        f = st["fraction"]
        rows.append(
            "<tr>"
            + _cell(f"state{st['state']}")
            + _cell(st["matches"] or "–")
            + _cell(f"{num(f['mean'], 3)} [{num(f['q05'], 3)}, {num(f['q95'], 3)}]")
            + _cell(
                "–" if st["r_hat"] is None else num(st["r_hat"], 3),
                fail=st["r_hat"] is not None and st["r_hat"] > 1.01,
            )
            + _cell("–" if st["tau_sweeps"] is None else num(st["tau_sweeps"], 2))
            + "</tr>"
        )
    table = html_table(
        ["learned state", "best-matching contact state", "fraction of transitions [90 %]",
         "R-hat", "τ (sweeps)"],
        rows,
    )  # fmt: skip
    a = ls["agreement"]
    acc, ari = a["accuracy"], a["ari"]
    sweep = ls["sweep_ms"]
    worst = max((st["r_hat"] for st in ls["states"] if st["r_hat"] is not None), default=None)
    mixing = (
        f'<p class="status fail">{FLAG} Not converged: the chains disagree (R-hat up to '
        f"{num(worst, 3)} &gt; 1.01); the numbers of this section are not a posterior yet.</p>"
        if worst is not None and worst > 1.01
        else ""
    )
    base = ls.get("arhmm")
    arhmm = (
        ""
        if not isinstance(base, Mapping)
        else f" The AR-HMM baseline's Viterbi states (K = {base['num_states']}, "
        f"{base['restarts']} EM restarts): matched accuracy "
        f"{num(base['agreement']['accuracy'], 3)}, adjusted Rand index "
        f"{num(base['agreement']['ari'], 3)}."
    )
    text = (
        f"<p>K = {ls['num_states']} states learned without labels (the sticky Markov prior of "
        f"<code>inference.states</code>): {ls['chains']} chains × {ls['draws_per_chain']} "
        f"sweeps after as many warm-up, {num(sweep['median'], 3)} ms per sweep (median). "
        f"Agreement with the contact labels: matched accuracy {num(acc['mean'], 3)} "
        f"[{num(acc['q05'], 3)}, {num(acc['q95'], 3)}], adjusted Rand index "
        f"{num(ari['mean'], 3)} [{num(ari['q05'], 3)}, {num(ari['q95'], 3)}] (90 % "
        f"intervals over the draws).{arhmm}</p>"
    )
    model_rows = []
    sw = ls.get("switched_on_learned") or {}
    held_l = (ls.get("heldout") or {}).get("one_step_log_density_per_transition")
    held_p = (sw.get("heldout") or {}).get("one_step_log_density_per_transition")
    for label, key, fmt in (
        ("foot-skating ratio (mean rollout)", "foot_skating_ratio", 3),
        ("cycle persistence (mean rollout)", "cycle_persistence", 3),
        ("training log likelihood", "log_likelihood", 1),
    ):
        if sw.get(key) is not None:
            model_rows.append(f"<tr>{_cell(label)}{_cell(num(sw[key], fmt))}</tr>")
    if held_p is not None:
        model_rows.append(
            f"<tr>{_cell('held-out nats per transition, at the fit')}{_cell(num(held_p, 3))}</tr>"
        )
    if held_l is not None:
        model_rows.append(
            "<tr>"
            + _cell("held-out nats per transition, the learned states' posterior (labels, θ, P)")
            + _cell(num(held_l, 3))
            + "</tr>"
        )
    model = (
        "<p>The switched model fitted on the posterior mode's labels (a plug-in: the labels' "
        "spread is above, not in this model), its mean rollout at the fitted θ measured as the "
        "report measures the others; the held-out density of the learned states' own "
        "posterior filters over the states (<code>log p(z<sub>t+1</sub> | z<sub>1..t</sub>)"
        "</code>).</p>" + html_table(["switched on learned states", "value"], model_rows)
        if model_rows
        else ""
    )
    return mixing + text + table + model


def refits_sentence(summary: Mapping) -> str:
    """How each model's points of Pareto ``k > 0.7`` were replaced (empty when none were)."""
    parts = []
    for m in models_of(summary):
        lo = (summary.get(m) or {}).get("loo") or {}
        done = len(lo.get("refitted") or [])
        if done:
            by_is = len(lo.get("importance") or [])
            parts.append(
                f"{m} {done} ({by_is} by importance sampling, {done - by_is} by MCMC refit)"
            )
    if not parts:
        return ""
    return (
        "Points of Pareto k above 0.7 were computed again from the posterior without them, "
        "p(θ | y<sub>−i</sub>): " + "; ".join(parts) + ". Importance sampling draws from a wide "
        "Student-t proposal (adapted to the point where needed) and is used only where the "
        "point's own Pareto k is at most 0.7; an MCMC refit samples p(θ | y<sub>−i</sub>) "
        "again. The max k and the count above 0.7 are those of the other points."
    )


def accessibility_html(alphabet: Sequence[str]) -> str:
    """Worst pairwise ΔE (CAM16-UCS) of the state and model colours under each vision."""
    sets = {
        "states": state_colours(tuple(alphabet)),
        "models": model_colours(),
    }
    rows = []
    for name, cols in sets.items():
        rep = cvd_report(cols)
        sw = "".join(_swatch(c) for c in cols.values())
        rows.append(
            f"<tr><th>{sw}{esc(name)}: {esc(', '.join(cols))}</th>"
            + "".join(f"<td>{num(rep[v], 3)}</td>" for v in VISIONS)
            + "</tr>"
        )
    return html_table(["colours"] + [f"min ΔE, {v}" for v in VISIONS], rows, "cvd") + (
        '<p class="note">Smallest pairwise colour difference ΔE in CAM16-UCS (≈ 1 is one just '
        "noticeable difference) of the colours as drawn, for normal vision and simulated "
        "protanopia, deuteranopia and tritanopia (Machado et al. 2009, full severity). A state "
        "has the same colour in every figure; bands use a light-to-dark ramp of one hue.</p>"
    )


def _animation_html(animation_path, embed_limit: int) -> str:
    if animation_path is None:
        return "<p>No animation was rendered.</p>"
    p = Path(animation_path)
    if not p.is_file():
        raise BayesGPDMError(f"animation {p} does not exist")
    alt = "stick figures of every model's mean rollout at the posterior median θ, side by side"
    if p.stat().st_size <= embed_limit:
        data = p.read_bytes()
        src = data_uri(data, _mime(data))
    else:
        src = esc(_check_relative(p.name))
    return (
        f'<figure><img class="anim" src="{src}" alt="{esc(alt)}"><figcaption>{esc(alt)}; side '
        "view along the direction of travel, following the root; foot dots dark when within "
        "the contact height of the floor.</figcaption></figure>"
    )


def _downloads_html(extra_files) -> str:
    items = []
    for f in extra_files:
        name, desc = (f, "") if isinstance(f, str | os.PathLike) else (f[0], f[1])
        n = _check_relative(os.fspath(name))
        d = f" — {esc(desc)}" if desc else ""
        items.append(f'<li><a href="{esc(n)}">{esc(n)}</a>{d}</li>')
    if not items:
        return "<p>No files.</p>"
    return f"<ul>{''.join(items)}</ul>"


def page_css() -> str:
    head_bg = neutral_colour()
    fail_bg = sequential_ramp(3, hue=30.0)[0]
    fail_fg = sequential_ramp(3, hue=30.0, lightness=(92.0, 30.0))[2]
    link = sequential_ramp(3)[2]
    return f"""
body {{ font-family: system-ui, -apple-system, "Segoe UI", Helvetica, Arial, sans-serif;
  max-width: 1040px; margin: 0 auto; padding: 0 16px 48px; line-height: 1.45; color: #1a1a1a; }}
h1 {{ font-size: 1.6em; margin-top: 0.8em; }}
h2 {{ font-size: 1.25em; border-bottom: 1px solid {head_bg}; padding-bottom: 4px;
  margin-top: 2em; }}
nav {{ font-size: 0.9em; }}
nav a {{ margin-right: 0.9em; color: {link}; }}
a {{ color: {link}; }}
figure {{ margin: 1em 0; }}
figure img {{ max-width: 100%; height: auto; display: block; }}
img.anim {{ max-width: 100%; }}
figcaption {{ font-size: 0.9em; color: #444; margin-top: 4px; }}
table {{ border-collapse: collapse; margin: 0.8em 0; font-size: 0.88em; }}
th, td {{ border: 1px solid {head_bg}; padding: 3px 7px; text-align: left;
  vertical-align: top; }}
thead th {{ background: {head_bg}; }}
table.facts th {{ background: {head_bg}; width: 14em; }}
.model {{ white-space: nowrap; }}
td.fail {{ background: {fail_bg}; color: {fail_fg}; font-weight: 600; }}
ul.states {{ list-style: none; padding: 0; margin: 0; }}
.swatch {{ display: inline-block; width: 0.9em; height: 0.9em; margin-right: 0.4em;
  border-radius: 2px; vertical-align: -0.1em; }}
ul.warnings li {{ color: {fail_fg}; }}
p.note {{ font-size: 0.85em; color: #444; }}
p.ok {{ font-weight: 600; }}
ol.verdict {{ margin: 0; padding-left: 1.3em; }}
ol.verdict li {{ margin-bottom: 0.4em; }}
span.evidence {{ font-size: 0.85em; white-space: nowrap; }}
ul.models {{ list-style: none; padding: 0; margin: 0; }}
p.status {{ margin: 0; }}
p.status.fail {{ color: {fail_fg}; font-weight: 600; }}
table.glance {{ font-size: 0.95em; width: 100%; }}
"""


# --------------------------------------------------------------------------- page


def heldout_per_clip_html(summary: Mapping) -> str:
    """Held-out elpd per transition of each held-out clip, per model (empty with one clip)."""
    names = list(summary.get("heldout_clips") or [])
    if len(names) < 2:
        return ""
    rows = []
    for name in names:
        cells = []
        n = None
        for m in models_of(summary):
            h = (((summary.get(m) or {}).get("heldout") or {}).get("per_clip") or {}).get(name)
            if h is None:
                cells.append("<td>n/a</td>")
                continue
            n = h.get("num_transitions") or 1
            cells.append(f"<td>{num(h['elpd'] / n)} ± {num(h.get('mc_se', float('nan')) / n)}</td>")
        rows.append(f"<tr><th>{esc(name)}</th>{''.join(cells)}<td>{esc(n)}</td></tr>")
    header = [
        "held-out clip",
        *[f"{m} elpd per transition ± MC error (nats)" for m in models_of(summary)],
        "transitions",
    ]
    return html_table(header, rows, "heldout-per-clip")


def render_page(
    pc,
    figures: Mapping[str, tuple[bytes | str | os.PathLike, str]],
    *,
    animation_path: str | os.PathLike | None = None,
    extra_files: Sequence = (),
    title: str | None = None,
    reference_metrics: Mapping[str, float] | None = None,
    embed_limit: int = EMBED_LIMIT,
) -> str:
    """A complete, self-contained HTML5 page of the comparison.

    Args:
        pc: the :class:`~bayes_gpdm.experiment.run.PosteriorComparison`.
        figures: ``{key: (png bytes or image path, caption)}``; a figure goes into the first
            section of :data:`SECTIONS` with a prefix of its key (e.g. ``"rank_switched"`` into
            the diagnostics section); keys matching none go into a last "More figures".
        animation_path: a GIF (embedded up to ``embed_limit`` bytes, else linked by file name).
        extra_files: downloads beside ``index.html``: names, or ``(name, description)`` pairs.
        title: page title (default from the clip).
        reference_metrics: the training clips' metric values for the metrics table (pooled
            over the clips when several).
        embed_limit: largest embedded animation, bytes.

    Raises:
        BayesGPDMError: a figure is neither image bytes nor an existing file, a download name is
            not a plain relative file name, the animation is missing.
    """
    summary = pc.summary
    clip = summary.get("clip", pc.fitted.motion.name)
    title = title or f"Switched vs unswitched GPDM on {clip}"
    used: set = set()
    body = {}
    for sid, _, prefixes in SECTIONS:
        body[sid] = _figures_html(figures, prefixes, used) if prefixes else ""
    body["overview"] = _overview(pc) + body["overview"]
    body["metrics"] = metrics_html(summary, reference_metrics) + body["metrics"]
    body["diagnostics"] = diagnostics_html(summary, pc) + body["diagnostics"]
    body["comparison"] = comparison_html(summary) + body["comparison"]
    body["learned-states"] = learned_states_html(summary) + body["learned-states"]
    body["summary"] = summary_html(pc)
    body["animation"] = _animation_html(animation_path, embed_limit)
    body["downloads"] = _downloads_html(extra_files)
    body["accessibility"] = accessibility_html(pc.fitted.labels.alphabet)
    rest = {k: v for k, v in figures.items() if k not in used}
    sections = [
        (sid, heading)
        for sid, heading, _ in SECTIONS
        if sid != "learned-states" or "learned_states" in summary  # only with report --states
    ]
    if rest:
        body["more-figures"] = _figures_html(rest, tuple(rest), used)
        sections.insert(len(sections) - 3, ("more-figures", "More figures"))
    nav = "".join(f'<a href="#{sid}">{esc(h)}</a>' for sid, h in sections)
    parts = [
        f'<section id="{sid}"><h2>{esc(heading)}</h2>{body[sid]}</section>'
        for sid, heading in sections
    ]
    return (
        "<!DOCTYPE html>\n"
        '<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{esc(title)}</title><style>{page_css()}</style></head><body>"
        f"<h1>{esc(title)}</h1><nav>{nav}</nav>" + "".join(parts) + "</body></html>\n"
    )


def figure_captions(pc) -> dict[str, str]:
    """``{figure key: caption}`` of :func:`default_figures`, each saying what its figure plots.

    Checked against :mod:`.figures`: heights are world heights (the y coordinate of the decoded
    points), not heights above a floor; foot bands show the world ``x`` coordinate; bands are
    over the draws that did not diverge; a rank plot's chains are the emcee ensembles, as are
    the ESS evolution's (walkers concatenated); Pareto k is drawn per training transition, in
    the order the pipeline scores them (the switched model's grouped by state).
    """
    from . import figures as F

    name = pc.fitted.motion.name
    several = len(pc.fitted.clips) > 1
    idata = {m: pc.models[m].idata for m in models_of(pc.models)}
    chains = {d.posterior.sizes["chain"] for d in idata.values() if d is not None}
    ensembles = chains.pop() if len(chains) == 1 else "independent"
    per_state = idata["switched"] is not None and "state" in idata["switched"].posterior.dims
    # the figures' dashed references: the clip (several: the first, where the rollouts start)
    ref = f"the first training clip ({name})" if several else "the training clip"
    T = pc.models["unswitched"].mean_latents.shape[1]
    level = pc.settings.verdict_level
    d = pc.fitted.latent_map.latent_dim
    out = {
        "contact_timeline": (
            f"{name}: world height (y coordinate, m; not measured from the floor) of every "
            "tracked end effector over time (top); below, per frame, the labelled contact "
            "state (first row) and each effector's contact (dark bars)."
        ),
        "figure1": (
            "PCA energy captured (left) and the feet's reconstruction error, mean ± 2 sd over "
            "frames in cm (right), against latent dimension (the paper's Figure 1"
            + (f", every frame of the {len(pc.fitted.clips)} training clips" if several else "")
            + f"); the dashed line marks the dimension used, d = {d}."
        ),
        "latent_trajectory": (
            ("Latents of the first training clip (" + name + ")" if several else "Training latents")
            + ", each pair of latent coordinates, coloured by labelled contact "
            "state, with every model's mean rollout at the posterior median θ."
        ),
        "mean_rollouts": (
            f"Latent coordinates of the mean rollouts of {T} steps: 5-95 % and 25-75 % bands "
            "over the per-draw mean rollouts that did not diverge, and the mean rollout at the "
            f"median θ (line); dashed: {ref}'s latents; strip under a switched model's "
            "panels: the median rollout's model state."
        ),
    }
    for k in [level] + [k for k in KINDS if k != level]:
        out[f"foot_bands_{k}"] = (
            "Posterior predictive bands (5-95 %, 25-75 %, median) of each foot's world height "
            f"(y, m) and world x position (m), {KIND_LABELS[k]}"
            + (" (the level the verdict reads)" if k == level else "")
            + f", over the draws that did not diverge; dashed: {ref}."
        )
    out.update(
        {
            "metric_posteriors": (
                f"Histograms over posterior draws of the per-draw metrics ({KIND_LABELS[level]}, "
                "the verdict's level), the models overlaid; bars under each histogram: 90 % "
                "credible interval, dot: median; dashed: the training "
                + ("clips' value, pooled over the clips." if several else "clip's value.")
            ),
            "pair": (
                "Pair plot (ArviZ plot_pair) of the log hyperparameter posterior of each model, "
                "all chains pooled: marginal densities on the diagonal, scatter of up to "
                f"{F.MAX_CORNER_POINTS} draws per model below it"
                + (" (per-state θ of the switched model in state colours)." if per_state else ".")
            ),
            "rank": (
                "Rank plots (ArviZ plot_rank; Vehtari et al. 2021) of each model's log "
                f"hyperparameters{' (switched: per state)' if per_state else ''}: for each of "
                f"the {ensembles} emcee ensembles, the histogram of its draws' ranks among all "
                "ensembles' draws (an ensemble's walkers together); flat bars at the dashed "
                "mean mean that the ensembles sample the same distribution."
            ),
            "ess_evolution": (
                "Bulk (filled) and tail (open) effective sample size of each model's log "
                "hyperparameters against the draws kept, the first kept steps of every walker "
                "(ArviZ's ESS evolution plot, with the diagnostics table's estimator: each "
                "ensemble one chain of its walkers concatenated; the last point is the "
                "table's bulk and tail ESS); dashed: the ESS the checks ask for. It should "
                "grow about in proportion to the draws."
            ),
            "heldout": (
                "Histogram over posterior draws of the held-out one-step log density, averaged "
                "over the held-out transitions (nats per transition); lines: each model's median."
            ),
            "heldout_pit": (
                "Calibration of the held-out one-step predictive: each held-out next point's "
                "coordinate has the probability integral transform u = P(ỹ ≤ y) under the "
                "posterior predictive (the mixture over the draws); calibrated, u is uniform. "
                "Drawn: the ECDF of u less u (ArviZ plot_ecdf), with the 95 % simultaneous band "
                "of independent uniforms (shaded). Above zero at small u and below at large u "
                "(an S): too many points in the tails, an overconfident predictive; the mirror "
                "S: underconfident. Consecutive transitions are dependent, so the band is a "
                "guide, not a test. The title gives the fraction inside the central 50, 80 and "
                "95 % intervals."
            ),
            "loo_pit": (
                "LOO-PIT of the training targets, read as the held-out figure above: u is each "
                "training next point's coordinate under the leave-one-out predictive (the exact "
                "GP conditional given θ, averaged over the posterior by PSIS weights); only the "
                "points whose Pareto k is at most 0.7, where those weights can be trusted."
            ),
            "khat": (
                "Pareto shape k (ArviZ plot_khat) of the PSIS-LOO importance weights of each "
                "training transition, per model (the switched model's transitions grouped by "
                "state); lines at 0, ArviZ's good_k and 1. Points above 0.7 were computed again "
                "from the posterior without them; the PSIS k drawn is theirs before that."
            ),
        }
    )
    if getattr(pc, "learned", None) is not None:
        out["learned_states"] = (
            "Learned states (report --states): the share of the label sampler's posterior draws "
            "in each learned state at every training transition, stacked, named by the contact "
            "state each matches best; below, the contact state of each transition (its source "
            "frame's). Dashed lines separate the training clips."
        )
    return out


def default_figures(pc, *, seed: int, figure1_data: Mapping | None = None) -> dict:
    """Render every figure of :mod:`~bayes_gpdm.report.figures` to ``{key: (png, caption)}``
    (captions of :func:`figure_captions`).

    Args:
        pc: the comparison.
        seed: seed of the pair plot's point subsample.
        figure1_data: :func:`~bayes_gpdm.latent.foot_error_by_dimension` output (computed when
            ``None``).
    """
    from . import figures as F

    level = pc.settings.verdict_level
    todo = {
        "contact_timeline": lambda: F.contact_timeline(pc),
        "figure1": lambda: F.figure1(pc, figure1_data),
        "latent_trajectory": lambda: F.latent_trajectory(pc),
        "mean_rollouts": lambda: F.mean_rollouts(pc),
        **{
            f"foot_bands_{k}": (lambda k=k: F.foot_bands(pc, kind=k))
            for k in [level] + [k for k in KINDS if k != level]
        },
        "metric_posteriors": lambda: F.metric_posteriors(pc, reference=None),
        "pair": lambda: F.pair_plot(pc, seed=seed),
        "rank": lambda: F.rank_plot(pc),
        "ess_evolution": lambda: F.ess_evolution_plot(pc),
        "heldout": lambda: F.heldout(pc),
        "heldout_pit": lambda: F.heldout_pit(pc),
        "loo_pit": lambda: F.loo_pit(pc),
        "khat": lambda: F.khat_plot(pc),
    }
    if getattr(pc, "learned", None) is not None:
        todo["learned_states"] = lambda: F.learned_state_timeline(pc)
    captions = figure_captions(pc)
    return {key: (F.figure_png(make()), captions[key]) for key, make in todo.items()}


__all__ = [
    "EMBED_LIMIT",
    "FLAG",
    "SECTIONS",
    "accessibility_html",
    "comparison_html",
    "learned_states_html",
    "data_uri",
    "default_figures",
    "diagnostics_html",
    "EVIDENCE",
    "esc",
    "figure_captions",
    "html_table",
    "metrics_html",
    "num",
    "page_css",
    "render_page",
    "summary_html",
]
