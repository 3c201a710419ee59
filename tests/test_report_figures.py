"""Report presentation layer: figures, animation, page and verdict.

One small real :class:`PosteriorComparison` (the bundled walk, tiny sampler settings) is built
once per module; figure functions are checked for labelled axes with units and for the palette's
state colours (read back from the drawn artists), the page is parsed with ``html.parser`` and
checked for sections, embedded images and no network references, the verdict is checked to
follow the numbers in both directions on synthetic summaries, and the GIF is read back with PIL.
"""

import bayes_gpdm  # noqa: F401, I001

import copy
import dataclasses
import json
import re
import time
from html.parser import HTMLParser

import numpy as np
import pytest
from matplotlib.colors import to_hex, to_rgba
from matplotlib.figure import Figure
from PIL import Image

from bayes_gpdm.errors import BayesGPDMError
from bayes_gpdm.report import animation, figures, page, palette, verdict
from page_check import check_page, figure_text_boxes, text_layout_problems

UNIT = re.compile(r"\(.+\)|\[.+\]")
ALPHABET = ("left", "right", "both", "none")


# --------------------------------------------------------------------------- fixtures


class _Chains:
    """Stands in for an EnsembleResult: ``to_inference_data()`` of fixed draws."""

    def __init__(self, idata):
        self.idata = idata
        self.num_walkers = int(idata.sample_stats.attrs["num_walkers"])

    def to_inference_data(self, state_names=None):
        return self.idata


def _chains(rng, centre, *, num_chains=4, num_draws=200, num_walkers=8):
    import arviz as az

    post = {k: v + 0.1 * rng.standard_normal((num_chains, num_draws)) for k, v in centre.items()}
    idata = az.from_dict(
        posterior=post,
        sample_stats={
            "lp": rng.standard_normal((num_chains, num_draws)),
            "acceptance": np.full((num_chains, num_draws), 0.55),
        },
    )
    kept = num_draws // num_walkers
    idata.sample_stats.attrs.update(
        num_steps=2 * kept, burn=kept, thin=1, num_walkers=num_walkers, converged=0
    )
    for k in centre:
        idata.sample_stats.attrs[f"tau_{k}"] = 3.0
    return _Chains(idata)


@pytest.fixture(scope="module")
def pc():
    """A shape-faithful PosteriorComparison of the bundled walk, built in seconds.

    The real pieces: clip, contact labels, pose features, PCA latent map and latents, decoding
    of latent draws to world feet, quantile bands, per-draw metrics, the summary (diagnostics
    by ``summarize``, PSIS-LOO, held-out ELPD) and InferenceData, all through
    ``posterior_compare``'s own code. Stand-ins: the posterior draws (normal around fixed θ),
    the latent "rollouts" (the clip's latents repeated, with per-draw noise), the pointwise
    log densities, and the switched model has no fitted GPs (the figures never need them).
    Running ``posterior_compare`` itself with tiny settings takes minutes on two cores.
    """
    import jax.numpy as jnp

    from bayes_gpdm.contacts import contact_effectors, contact_signals, label_contacts
    from bayes_gpdm.dynamics.model import close_cycles, stack_transitions
    from bayes_gpdm.experiment import MODELS
    from bayes_gpdm.experiment import predict as P
    from bayes_gpdm.experiment.fit import CompareSettings, FittedModels
    from bayes_gpdm.experiment.run import assemble
    from bayes_gpdm.experiment.sample import ModelDraws, ModelSpec, Posteriors, PosteriorSettings
    from bayes_gpdm.experiment.score import ModelScores
    from bayes_gpdm.features.pose import encode
    from bayes_gpdm.kinematics.fk import point_index
    from bayes_gpdm.latent.pca import fit_pca, project
    from bayes_gpdm.motion.deepmimic import load_clip
    from bayes_gpdm.predictive.feet import decode_latents, foot_bands
    from bayes_gpdm.switching.model import SwitchedDynamics

    t0 = time.perf_counter()
    rng = np.random.default_rng(7)
    motion = load_clip("walk")
    labels = label_contacts(motion)
    motion = motion.with_contacts(labels)
    settings = PosteriorSettings(num_draws=8, num_steps=60, fit=CompareSettings(num_steps=60))
    feats = encode(motion)
    lmap = fit_pca(feats.values, 3)
    Z = np.asarray(project(lmap, jnp.asarray(feats.values)))
    eff = contact_effectors(motion)
    y, _ = contact_signals(motion, eff)
    rest = np.percentile(y, settings.fit.thresholds.rest_percentile, axis=0)
    # the switched model uses three of the four label states ("none" dropped)
    used = [a for a in labels.alphabet if a != "none"]
    sw = SwitchedDynamics(tuple(used), (), None, ("none",), 1.0)
    fm = FittedModels(motion, labels, feats, lmap, Z, True, None, sw, eff, rest, settings.fit)
    X, Y = stack_transitions(close_cycles([Z], True))
    idx_feet = {e: point_index(feats.layout.skeleton, e) for e in eff}
    M, T = settings.num_draws, settings.num_steps
    loop = Z[np.arange(T) % Z.shape[0]]
    theta = {
        "log_lengthscale": -1.0,
        "log_linear_variance": -2.0,
        "log_noise_variance": -4.5,
        "log_rbf_variance": -1.0,
    }
    draws, predictive, scores = {}, {}, {}
    for k, name in enumerate(MODELS):
        switched = name == "switched"
        noise = 0.02 * (k + 1) * np.cumsum(rng.standard_normal((2, M, T, 3)), axis=2) / 5
        mean, sim = loop[None] + noise[0], loop[None] + 2 * noise[1]
        states = np.where(
            np.isin(labels.states, [labels.alphabet.index(a) for a in used]),
            labels.states,
            0,
        )[np.arange(T) % Z.shape[0]]
        st = np.broadcast_to(states, (M, T)).copy() if switched else np.zeros((M, T), int)
        mpos = decode_latents(lmap, feats.layout, feats.origin, mean)
        spos = decode_latents(lmap, feats.layout, feats.origin, sim)
        ens = _chains(rng, {n: v + 0.2 * k for n, v in theta.items()})
        spec = ModelSpec(name, ((X, Y),), tuple(used) if switched else ("all",), True, (X, Y))
        draws[name] = ModelDraws(
            spec,
            ens,
            {n: v + 0.1 * rng.standard_normal(M) for n, v in theta.items()},
            dict(theta),
            _chains(rng, {"log_rbf_variance": 0.0, "log_lengthscale": 0.0}) if switched else None,
        )
        traj = {
            "mean_rollouts": P.Trajectories(mean, st, mpos),
            "functions": P.Trajectories(sim[::-1], st, spos[::-1]),
            "simulations": P.Trajectories(sim, st, spos),
        }
        div = {kind: P.diverged_draws(fm, t.latents) for kind, t in traj.items()}
        predictive[name] = P.ModelPredictive(
            levels=traj,
            median=P.Trajectories(loop + noise[0, 0], st[0], mpos[0]),
            bands={kind: foot_bands(t.positions, idx_feet) for kind, t in traj.items()},
            metric_draws={
                kind: P.metrics_over_draws(
                    fm, t.latents, t.states, t.positions, switched, div[kind]
                )
                for kind, t in traj.items()
            },
            diverged=div,
        )
        scores[name] = ModelScores(
            -1.0 + 0.3 * rng.standard_normal((4, 200, X.shape[0])) - 0.1 * k,
            0.1 * k - 0.5 + 0.2 * rng.standard_normal((M, 30)),
        )
    heldout = type("Clip", (), {"name": "walker/0walk_forward"})()
    pc = assemble(Posteriors(fm, settings, 0, draws), predictive, scores, heldout)
    print(f"stand-in PosteriorComparison built in {time.perf_counter() - t0:.1f} s")
    return dataclasses.replace(pc, heldout=None)


@pytest.fixture(scope="module")
def fig1_data(pc):
    from bayes_gpdm.latent import foot_error_by_dimension

    return foot_error_by_dimension([pc.fitted.features], dims=range(1, 5))


@pytest.fixture(scope="module")
def reference(pc):
    return figures.training_metrics(pc)


@pytest.fixture(scope="module")
def all_figures(pc, fig1_data, reference):
    return {
        "contact_timeline": figures.contact_timeline(pc),
        "figure1": figures.figure1(pc, fig1_data),
        "latent_trajectory": figures.latent_trajectory(pc),
        "mean_rollouts": figures.mean_rollouts(pc),
        "foot_bands": figures.foot_bands(pc),
        "metric_posteriors": figures.metric_posteriors(pc, reference=reference),
        "pair": figures.pair_plot(pc, seed=1),
        "rank": figures.rank_plot(pc),
        "ess_evolution": figures.ess_evolution_plot(pc),
        "heldout": figures.heldout(pc),
        "khat": figures.khat_plot(pc),
    }


@pytest.fixture(scope="module")
def learned_pc(pc):
    """The stand-in comparison with ``report --states``'s stage run for real (a few sweeps),
    on the stand-in's latents with a real unswitched fit (the learned model starts from its θ).
    """
    from bayes_gpdm.dynamics.model import close_cycles, fit_dynamics, stack_transitions
    from bayes_gpdm.experiment.states import StatesSettings, learn_states
    from bayes_gpdm.switching.model import single_state

    fm, s = pc.fitted, pc.fitted.settings
    X, Y = stack_transitions(close_cycles([fm.latents], [fm.cyclic]), difference=s.difference)
    unswitched = single_state(fit_dynamics(X, Y, difference=s.difference, method=s.method), X, Y)
    fm = dataclasses.replace(fm, unswitched=unswitched)
    states = StatesSettings(2, num_sweeps=6, num_chains=2, arhmm_restarts=0)  # no baseline
    ls = learn_states(fm, states, seed=[0, 20])
    summary = pc.summary | {"learned_states": ls.summary()}
    return dataclasses.replace(pc, learned=ls, summary=summary)


def test_the_learned_states_figure_is_labelled_and_coloured_by_its_matches(learned_pc):
    from bayes_gpdm.experiment.states import state_probabilities

    fig = figures.learned_state_timeline(learned_pc)
    assert text_layout_problems(*figure_text_boxes(fig)) == ()
    for _ax, xl, yl in _labels_of(fig):
        assert UNIT.search(xl) and UNIT.search(yl), (xl, yl)
    top = fig.axes[0]
    inf = learned_pc.learned.inferred
    colours = figures.label_colours(learned_pc)
    # one filled band per learned state, each in its matched contact state's colour, summing to 1
    bands = top.collections[: inf.num_states]
    for k, (band, match) in enumerate(zip(bands, inf.names.names, strict=True)):
        if match:
            assert to_hex(band.get_facecolor()[0]) == colours[match].lower(), k
    np.testing.assert_allclose(state_probabilities(inf).sum(1), 1.0)


def test_the_learned_states_section_is_on_the_page_only_with_them(pc, learned_pc):
    without = page.render_page(pc, {})
    assert 'id="learned-states"' not in without and 'href="#learned-states"' not in without
    doc = page.render_page(learned_pc, {})
    sec = _section(doc, "learned-states")
    ls = learned_pc.summary["learned_states"]
    assert 'href="#learned-states"' in doc
    assert f"K = {ls['num_states']} states learned without labels" in sec
    for st in ls["states"]:
        assert f"<td>state{st['state']}</td>" in sec
    acc = ls["agreement"]["accuracy"]
    assert f"matched accuracy {page.num(acc['mean'], 3)}" in sec
    sw = ls["switched_on_learned"]
    assert page.num(sw["foot_skating_ratio"], 3) in sec
    assert "Not converged" not in sec or any((st["r_hat"] or 0) > 1.01 for st in ls["states"])
    bad = json.loads(json.dumps(learned_pc.summary, default=float))
    for st in bad["learned_states"]["states"]:  # the page quotes the largest R-hat
        st["r_hat"] = 1.3
    flagged = _section(page.render_page(dataclasses.replace(pc, summary=bad), {}), "learned-states")
    assert "Not converged: the chains disagree (R-hat up to 1.3" in flagged


def _relabelled(pc, names):
    """The same result with the label alphabet renamed (and the switched one accordingly)."""
    fm = pc.fitted
    rename = dict(zip(fm.labels.alphabet, names, strict=True))
    labels = dataclasses.replace(fm.labels, alphabet=tuple(names))
    sw = dataclasses.replace(
        fm.switched,
        alphabet=tuple(rename[a] for a in fm.switched.alphabet),
        dropped=tuple(rename[a] for a in fm.switched.dropped),
    )
    return dataclasses.replace(pc, fitted=dataclasses.replace(fm, labels=labels, switched=sw))


def _per_state_theta(pc):
    """The switched model with one θ per state (a ``state`` dimension), from the shared draws."""
    import arviz as az

    mp = pc.models["switched"]
    post = mp.idata.posterior
    S = pc.fitted.switched.num_states
    draws = {
        k: np.stack([np.asarray(v.values) + 0.1 * s for s in range(S)], axis=-1)
        for k, v in post.data_vars.items()
    }
    idata = az.from_dict(
        posterior=draws,
        dims={k: ["state"] for k in draws},
        coords={"state": list(pc.fitted.switched.alphabet)},
    )
    models = dict(pc.models, switched=dataclasses.replace(mp, idata=idata))
    return dataclasses.replace(pc, models=models)


def _labels_of(fig):
    for ax in fig.axes:
        if not ax.get_visible():
            continue
        yield ax, ax.get_xlabel(), ax.get_ylabel()


# --------------------------------------------------------------------------- figures


def test_every_figure_is_an_oo_figure_with_labelled_axes_and_units(all_figures):
    for name, fig in all_figures.items():
        assert isinstance(fig, Figure), name
        assert fig.axes, name
        if name == "pair":  # shared axes: labels on the outer panels only (checked below)
            continue
        for ax, xl, yl in _labels_of(fig):
            assert xl.strip() and yl.strip(), (name, ax.get_title(), xl, yl)
            assert UNIT.search(xl), (name, "x", xl)
            assert UNIT.search(yl), (name, "y", yl)


def test_no_text_of_any_figure_overlaps_or_is_cut(all_figures):
    # the figures are 1000 px wide, shown at their own size on the 1040 px page
    for name, fig in all_figures.items():
        assert text_layout_problems(*figure_text_boxes(fig)) == (), name


def test_metric_posterior_notes_stay_clear_of_titles_and_neighbours(pc):
    """The old notes (right-aligned text in each panel) ran over the next panel and its title,
    and the three-column x labels past the figure's edge; planted here with excluded draws.
    """
    kind = pc.settings.verdict_level
    models = {}
    for m, mp in pc.models.items():
        draws = {k: np.array(v, float) for k, v in mp.predictive.metric_draws[kind].items()}
        for v in draws.values():
            v[:3] = np.nan  # draws 0, 1 diverged; draw 2 without a value
        div = np.zeros_like(np.asarray(mp.predictive.diverged[kind], bool))
        div[:2] = True
        pred = dataclasses.replace(
            mp.predictive,
            metric_draws={**mp.predictive.metric_draws, kind: draws},
            diverged={**mp.predictive.diverged, kind: div},
        )
        models[m] = dataclasses.replace(mp, predictive=pred)
    fig = figures.metric_posteriors(dataclasses.replace(pc, models=models))
    assert text_layout_problems(*figure_text_boxes(fig)) == ()
    n = len(div)
    notes = {ax.get_title(loc="right") for ax in fig.axes if ax.get_visible()}
    assert notes == {
        f"unswitched: 2 diverged + 1 without a value of {n} draws\n"
        f"switched: 2 diverged + 1 without a value of {n} draws"
    }


def test_state_colours_of_timeline_and_latent_plot_are_the_palette(pc, all_figures):
    want = palette.state_colours(pc.fitted.labels.alphabet)
    bottom = all_figures["contact_timeline"].axes[1]
    bars = {c.get_label(): c.get_facecolor()[0] for c in bottom.collections}
    present = {pc.fitted.labels.alphabet[s] for s in np.unique(pc.fitted.labels.states)}
    assert present <= set(bars)
    for s in present:
        assert tuple(bars[s]) == to_rgba(want[s]), s
    for ax in all_figures["latent_trajectory"].axes:
        pts = {c.get_label(): c.get_facecolor()[0] for c in ax.collections}
        assert set(pts) == present
        for s in present:
            assert tuple(pts[s]) == to_rgba(want[s]), s
        lines = {ln.get_label(): ln.get_color() for ln in ax.lines}
        for m in figures.MODELS:
            assert lines[f"{m} rollout"] == palette.model_colours()[m]


def test_band_colours_come_from_the_sequential_ramp_at_the_model_hue(pc, all_figures):
    for c, m in enumerate(figures.MODELS):
        ax = all_figures["foot_bands"].axes[c]  # row 0: subplots are row-major
        want = figures.band_colours(m)
        fills = [tuple(p.get_facecolor()[0][:3]) for p in ax.collections]
        assert fills[:2] == [to_rgba(want["q05_q95"])[:3], to_rgba(want["q25_q75"])[:3]]
        light, mid, dark = (palette.hex_to_jab([want[k]])[0][0] for k in want)
        assert light > mid > dark  # lightness falls: a sequential ramp


def test_foot_bands_share_y_limits_across_models(all_figures):
    fig = all_figures["foot_bands"]
    axes = np.asarray(fig.axes).reshape(-1, 2)
    for left, right in axes:
        assert left.get_ylim() == right.get_ylim()


def test_switched_states_keep_the_label_colours_when_states_are_dropped():
    from types import SimpleNamespace

    pc = SimpleNamespace(
        fitted=SimpleNamespace(
            labels=SimpleNamespace(alphabet=ALPHABET),
            switched=SimpleNamespace(alphabet=("right", "left")),
        )
    )
    want = palette.state_colours(ALPHABET)
    assert figures.switched_state_colours(pc) == [want["right"], want["left"]]


def test_figures_work_for_another_alphabet_one_foot_and_per_state_theta(pc, reference):
    other = _relabelled(pc, ("push", "pull", "pause", "rest"))
    fig = figures.contact_timeline(other)
    want = palette.state_colours(("push", "pull", "pause", "rest"))
    bars = {c.get_label(): c.get_facecolor()[0] for c in fig.axes[1].collections}
    for s, colour in bars.items():
        if s in want:
            assert tuple(colour) == to_rgba(want[s])
    assert set(bars) & set(want)
    figures.latent_trajectory(other)
    figures.mean_rollouts(other)
    figures.metric_posteriors(other, reference=reference)

    one = figures.foot_bands(pc, feet_names=("left_foot",), horizontal=("x", "z"))
    assert len(one.axes) == 3 * 2
    with pytest.raises(BayesGPDMError, match="unknown feet"):
        figures.foot_bands(pc, feet_names=("tail",))

    per = _per_state_theta(pc)
    S = pc.fitted.switched.num_states
    for fig in (figures.rank_plot(per), figures.ess_evolution_plot(per)):
        cells = [a for a in fig.axes if a.get_visible()]
        assert len(cells) == 4 * (1 + S)  # four θ rows: unswitched, then one column per state
        titles = [a.get_title() for a in cells[: 1 + S]]
        assert titles == [  # four columns: the title on two lines
            f"{m}:\n{figures.theta_label('log_lengthscale')}"
            for m in ["unswitched", *(f"switched: {s}" for s in pc.fitted.switched.alphabet)]
        ]
        assert text_layout_problems(*figure_text_boxes(fig)) == ()
    groups = figures.theta_groups(per)
    colours = {label: c for _, label, c, _ in groups}
    sw_col = figures.switched_state_colours(per)
    for s, name in enumerate(pc.fitted.switched.alphabet):
        assert colours[f"switched: {name}"] == sw_col[s]
    pair = figures.pair_plot(per, seed=0, max_points=50)
    _check_pair(pair, list(per.models["switched"].idata.posterior.data_vars))
    # one colour group per state, drawn in every scatter panel below the diagonal
    assert len(pair.axes[1].collections) == 1 + S  # row 1, column 0


def _check_pair(fig, names):
    """A pair plot of ``names``: the lower triangle and diagonal of a ``len(names)²`` grid (the
    upper cells removed), each bottom x label and each left y label the variable's (with its
    unit), the top-left cell a density.
    """
    k = len(names)
    cells = [a for a in fig.axes if a.get_visible()]
    assert len(cells) == k * (k + 1) // 2  # row j holds cells 0..j
    bottom = cells[k * (k - 1) // 2 :]
    left = [cells[j * (j + 1) // 2] for j in range(k)]
    assert [ax.get_xlabel() for ax in bottom] == [figures.theta_label(n) for n in names]
    assert [ax.get_ylabel() for ax in left[1:]] == [figures.theta_label(n) for n in names[1:]]
    assert left[0].get_ylabel() == "density (no unit)"
    for label in [ax.get_xlabel() for ax in bottom] + [ax.get_ylabel() for ax in left]:
        assert UNIT.search(label), label
    return cells


def test_rank_plot_has_a_row_per_variable_and_the_ensembles_as_chains(pc):
    fig = figures.rank_plot(pc)
    grid = np.asarray(fig.axes, dtype=object).reshape(-1, len(figures.MODELS))
    names = list(pc.models["unswitched"].idata.posterior.data_vars)
    assert grid.shape[0] == len(names)  # shared θ: one row per variable, a column per model
    for c, m in enumerate(figures.MODELS):
        post = pc.models[m].idata.posterior
        for ax, name in zip(grid[:, c], post.data_vars, strict=True):
            assert ax.get_title() == f"{m}: {figures.theta_label(name)}"
            # arviz's bars: one row of bars per chain, each chain an ensemble, its own colour
            assert len(ax.get_yticks()) == post.sizes["chain"]
            assert len({tuple(p.get_facecolor()) for p in ax.patches}) == post.sizes["chain"]
            assert ax.get_ylabel() == "ensemble (index)"


def test_pair_plot_has_the_posterior_variables(pc):
    names = list(pc.models["unswitched"].idata.posterior.data_vars)
    fig = figures.pair_plot(pc, seed=0, max_points=100)
    _check_pair(fig, names)
    # both models' draws in every scatter cell, at most max_points each
    cell = fig.axes[1]  # row 1, column 0
    assert [len(c.get_offsets()) for c in cell.collections] == [100, 100]
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert legend == list(figures.MODELS)


def test_ess_evolution_ends_at_the_tables_ess_with_ensembles_as_chains(pc):
    from bayes_gpdm.inference.diagnostics import ESS_MIN, ess_evolution, summarize

    fig = figures.ess_evolution_plot(pc)
    for m in figures.MODELS:
        idata = pc.models[m].idata
        table = summarize(idata).table
        n, bulk, tail = ess_evolution(idata)
        assert n[-1] == idata.posterior.sizes["chain"] * idata.posterior.sizes["draw"]
        assert np.all(np.diff(n) > 0)
        column = fig.axes[figures.MODELS.index(m) :: len(figures.MODELS)]
        for ax, name in zip(column, idata.posterior.data_vars, strict=True):
            assert float(bulk[name][-1]) == pytest.approx(table[name]["ess_bulk"], rel=1e-12)
            assert float(tail[name][-1]) == pytest.approx(table[name]["ess_tail"], rel=1e-12)
            b, t, need = ax.lines[:3]
            assert need.get_ydata()[0] == ESS_MIN
            np.testing.assert_array_equal(b.get_xdata(), n)
            np.testing.assert_allclose(b.get_ydata(), bulk[name].values)
            np.testing.assert_allclose(t.get_ydata(), tail[name].values)


def test_ess_evolution_reads_an_ensemble_walker_by_walker():
    """On AR(1) walkers stored step-major (interleaved), the ESS of every length is that of the
    walkers' concatenated series, not the interleaved order's (several times higher)."""
    import arviz as az

    from bayes_gpdm.inference.diagnostics import ess_evolution, walker_major

    rng = np.random.default_rng(3)
    C, W, S, rho = 2, 8, 200, 0.9
    x = np.zeros((C, W, S))
    for t in range(1, S):
        x[..., t] = rho * x[..., t - 1] + np.sqrt(1 - rho**2) * rng.standard_normal((C, W))
    stored = x.transpose(0, 2, 1).reshape(C, S * W)  # draw = step * W + walker
    idata = az.from_dict(posterior={"a": stored}, sample_stats={"lp": np.zeros_like(stored)})
    idata.sample_stats.attrs["num_walkers"] = W
    n, bulk, _ = ess_evolution(idata, num_points=4)
    np.testing.assert_array_equal(n, np.array([50, 100, 150, 200]) * C * W)
    honest = az.ess(az.convert_to_dataset(x.reshape(C, W * S)), method="bulk")["x"].item()
    assert float(bulk["a"][-1]) == pytest.approx(honest)
    naive = az.ess(az.convert_to_dataset(stored), method="bulk")["x"].item()
    assert naive > 3 * float(bulk["a"][-1])  # the negative control: interleaved overstates
    assert walker_major(stored, W).shape == stored.shape


def test_khat_plot_draws_one_point_per_transition(pc):
    fig = figures.khat_plot(pc)
    for ax, m in zip(fig.axes, figures.MODELS, strict=True):
        k = np.asarray(pc.summary[m]["loo"]["pareto_k"])
        points = np.asarray(ax.collections[0].get_offsets())
        assert len(points) == k.size == pc.models[m].loo_pointwise.shape[-1]
        np.testing.assert_allclose(points[:, 1], k)
        assert f"{k.size} transitions" in ax.get_title()


def test_missing_heldout_still_gives_labelled_figure_and_page(pc, tmp_path):
    models = {
        k: dataclasses.replace(v, scores=dataclasses.replace(v.scores, heldout_pointwise=None))
        for k, v in pc.models.items()
    }
    summary = copy.deepcopy(pc.summary)
    for m in figures.MODELS:
        summary[m].pop("heldout", None)
    summary["heldout_clip"] = None
    bare = dataclasses.replace(pc, models=models, summary=summary)
    fig = figures.heldout(bare)
    ax = fig.axes[0]
    assert UNIT.search(ax.get_xlabel()) and ax.get_ylabel()
    assert any("no held-out" in t.get_text() for t in ax.texts)
    doc = page.render_page(bare, {})
    assert "no held-out clip" in doc
    assert any("No held-out clip" in s for s in verdict.verdict(summary))


def test_figure_png_gives_png_bytes():
    fig = figures.new_figure(2.0)
    ax = fig.subplots()
    ax.plot([0, 1], [0, 1])
    data = figures.figure_png(fig)
    assert data.startswith(b"\x89PNG\r\n\x1a\n")
    assert Image.open(__import__("io").BytesIO(data)).size == (1000, 200)


# --------------------------------------------------------------------------- page


class _Collect(HTMLParser):
    VOID = {"meta", "img", "br", "hr", "link", "input", "source", "col", "area", "base", "wbr"}

    def __init__(self):
        super().__init__()
        self.stack, self.problems, self.ids, self.imgs, self.refs = [], [], set(), [], []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.add(a["id"])
        if tag == "img":
            self.imgs.append(a.get("src", ""))
        for k in ("src", "href"):
            if k in a:
                self.refs.append(a[k])
        if tag not in self.VOID:
            self.stack.append(tag)

    def handle_endtag(self, tag):
        if tag in self.VOID:
            return
        if not self.stack or self.stack[-1] != tag:
            self.problems.append(f"unbalanced </{tag}> (open: {self.stack[-3:]})")
            return
        self.stack.pop()


def _parse(doc):
    p = _Collect()
    p.feed(doc)
    p.close()
    return p


@pytest.fixture(scope="module")
def rendered(pc, all_figures, reference, tmp_path_factory):
    out = tmp_path_factory.mktemp("page")
    pngs = {
        k: (figures.figure_png(f, close=False), f"caption of {k}") for k, f in all_figures.items()
    }
    # one figure given as a file beside the page
    (out / "latent.png").write_bytes(pngs["latent_trajectory"][0])
    pngs["latent_trajectory"] = (out / "latent.png", "latent from a file")
    positions = {m: pc.models[m].median_positions for m in figures.MODELS}
    gif = animation.skeleton_gif(
        positions,
        animation.point_parents(pc.fitted.features.layout.skeleton),
        out / "animation.gif",
        fps=pc.fitted.motion.frame_rate,
        max_frames=20,
        width_px=400,
        height_px=200,
    )
    doc = page.render_page(
        pc,
        pngs,
        animation_path=gif,
        extra_files=["summary.json", ("unswitched.nc", "posterior"), "walk_switched.bvh"],
        reference_metrics=reference,
    )
    (out / "index.html").write_text(doc, encoding="utf-8")
    return out, doc


def test_page_parses_has_every_section_and_only_local_images(rendered):
    out, doc = rendered
    assert doc.startswith("<!DOCTYPE html>")
    p = _parse(doc)
    assert not p.problems, p.problems
    assert not p.stack, p.stack
    # every section (the learned states' only with report --states, tested on its own)
    shown = [sid for sid, _, _ in page.SECTIONS if sid != "learned-states"]
    assert set(shown) <= p.ids and "learned-states" not in p.ids
    assert len(p.imgs) >= 11  # ten figures and the animation
    for src in p.imgs:
        assert src.startswith("data:image/") or (out / src).exists(), src[:60]
    for ref in p.refs:
        assert not ref.lower().startswith(("http://", "https://", "//")), ref
    assert "http://" not in doc and "https://" not in doc
    assert "<script" not in doc.lower() and "<link" not in doc.lower()
    order = [doc.index(f'<section id="{sid}"') for sid in shown]
    assert order == sorted(order)


def test_page_quotes_the_verdict_and_the_palette(pc, rendered):
    _, doc = rendered
    for sentence in verdict.verdict(pc.summary):
        assert page.esc(sentence) in doc
    for colour in palette.state_colours(pc.fitted.labels.alphabet).values():
        assert colour in doc  # swatches of the states
    for vision in palette.VISIONS:
        assert f"min ΔE, {vision}" in doc


def _section(doc, sid):
    a = doc.index(f'<section id="{sid}"')
    return doc[a : doc.index("</section>", a)]


def test_the_answer_comes_first_and_links_to_its_evidence(pc, rendered):
    _, doc = rendered
    p = _parse(doc)
    sec = _section(doc, "summary")
    # the first section after the title and the navigation, before the data overview
    assert doc.index('<section id="summary"') < doc.index('<section id="overview"')
    assert "<section" not in doc[: doc.index('<section id="summary"')]
    items = verdict.verdict_items(pc.summary)
    for sentence, _ in items:
        assert sec.count(page.esc(sentence)) == 1  # the sentence on the checks is the status row
    assert sec.count('<span class="evidence">') == sum(t != "checks" for _, t in items)
    assert sec.index('class="status') < sec.index('<ol class="verdict"')  # trust, then answer
    links = re.findall(r'href="#([^"]+)"', sec)
    assert {"diagnostics", "comparison", "metrics", "overview"} <= set(links)
    assert set(links) <= p.ids  # every evidence link lands on a section
    s = pc.summary
    assert f"{page.esc(s['clip'])}: {s['frames']} frames" in sec
    assert page.esc(s["heldout_clip"]) in sec
    assert "<b>unswitched</b>" in sec and "<b>switched</b>" in sec
    for state in pc.fitted.switched.alphabet:
        assert state in sec
    fails = verdict.failed_checks(s)
    assert ("status fail" in sec) == bool(fails)
    for f in fails:
        assert page.esc(f) in sec


def test_the_summary_says_when_a_check_failed(pc):
    clean = _clean(pc.summary)
    clean["switched"]["loo"]["reliable"] = clean["unswitched"]["loo"]["reliable"] = True
    for m in figures.MODELS:
        for k in clean[m]["metrics"].values():
            if "diverged" in k:
                k["diverged"]["mean"] = 0.0
    ok = _section(page.render_page(dataclasses.replace(pc, summary=clean), {}), "summary")
    assert 'class="status ok"' in ok and page.FLAG not in ok
    bad = copy.deepcopy(clean)
    bad["switched"]["diagnostics"]["warnings"] = ["R-hat > 1.01 for log_lengthscale (1.2): fake"]
    sec = _section(page.render_page(dataclasses.replace(pc, summary=bad), {}), "summary")
    assert 'class="status fail"' in sec and "1 check failed" in sec
    assert "1 convergence check of the switched posterior" in sec
    assert "switched ⚠ 1 failed" in sec and "unswitched passed" in sec


def test_captions_say_what_each_figure_plots(pc):
    caps = page.figure_captions(pc)
    assert set(caps) >= {"contact_timeline", "figure1", "mean_rollouts", "heldout"}
    assert {f"foot_bands_{k}" for k in figures.KINDS} <= set(caps)
    # contact_timeline plots world y (training_positions[..., 1]), not height above a floor
    assert "world height" in caps["contact_timeline"]
    assert "above the floor" not in caps["contact_timeline"]
    # foot_bands' horizontal row is the world x coordinate, not a "forward" direction
    for k in figures.KINDS:
        c = caps[f"foot_bands_{k}"]
        assert "world x position" in c and "forward" not in c
    # a chain of the rank plot is an ensemble, walkers together
    assert "the 4 emcee ensembles" in caps["rank"] and "walkers together" in caps["rank"]
    assert "walkers concatenated" in caps["ess_evolution"]
    assert "training transition" in caps["khat"]
    assert "averaged over the held-out transitions" in caps["heldout"]
    d = pc.fitted.latent_map.latent_dim
    assert f"d = {d}" in caps["figure1"]


def _clean(summary):
    s = copy.deepcopy(summary)
    for m in figures.MODELS:
        entries = s[m]["diagnostics"]
        entries = entries if isinstance(entries, list) else [entries]
        if "classifier_diagnostics" in s[m]:
            entries = entries + [s[m]["classifier_diagnostics"]]
        for d in entries:
            d["warnings"] = []
            d["stats"]["acceptance"] = [0.5] * len(d["stats"].get("acceptance", [0.5]))
            d["stats"]["chain_length"] = 10**6
            for row in d["table"].values():
                row.update(r_hat=1.0, ess_bulk=1e4, ess_tail=1e4)
                if "tau" in row:
                    row.update(tau=10.0, ess_tau=1e4)
    return s


def test_diagnostics_failures_are_flagged_and_clean_runs_are_not(pc):
    clean = _clean(pc.summary)
    ok = dataclasses.replace(pc, summary=clean)
    sec = _section(page.render_page(ok, {}), "diagnostics")
    assert 'class="fail"' not in sec and page.FLAG not in sec
    assert "Every convergence check passed" in sec

    bad = copy.deepcopy(clean)
    bad["switched"]["diagnostics"]["warnings"] = ["R-hat > 1.01 for log_lengthscale (1.2): fake"]
    first = next(iter(bad["switched"]["diagnostics"]["table"]))
    bad["switched"]["diagnostics"]["table"][first]["r_hat"] = 1.2
    sec = _section(page.render_page(dataclasses.replace(pc, summary=bad), {}), "diagnostics")
    assert sec.count('class="fail"') == 1
    assert f"{page.FLAG} 1.200" in sec
    assert "R-hat &gt; 1.01 for log_lengthscale (1.2): fake" in sec
    assert any("1 convergence check of the switched posterior" in s for s in verdict.verdict(bad))


def test_page_rejects_network_downloads_and_missing_images(pc):
    with pytest.raises(BayesGPDMError, match="relative file name"):
        page.render_page(pc, {}, extra_files=["https://example.org/x.json"])
    with pytest.raises(BayesGPDMError, match="relative file name"):
        page.render_page(pc, {}, extra_files=["../secret.txt"])
    with pytest.raises(BayesGPDMError, match="does not exist"):
        page.render_page(pc, {"pair": ("/nonexistent/c.png", "x")})


def test_page_opens_offline_in_headless_chromium(rendered, tmp_path):
    # No skip without Chromium: check_page fails with find_chromium's error, which says how to
    # install it (as tests/test_browser.py does).
    out, _ = rendered
    check = check_page(out / "index.html", screenshot_path=tmp_path / "page.png")
    assert not check.problems(), check.problems()


# --------------------------------------------------------------------------- verdict


def _post(median, lo, hi):
    return {"mean": median, "median": median, "sd": (hi - lo) / 3.3, "ci90": [lo, hi]}


def _summary(*, skate, persist, held, loo, warn=(), diverged=(0.0, 0.0)):
    """Synthetic summary: ``skate``/``persist`` (u, s) medians with ±0.02 intervals, held-out
    per-transition (u, s), LOO elpd (u, s)."""
    n = 40
    s = {"clip": "walk", "heldout_clip": "walker/0walk_forward"}
    for k, m in enumerate(figures.MODELS):
        s[m] = {
            "metrics": {
                "simulations": {
                    "foot_skating_ratio": _post(skate[k], skate[k] - 0.02, skate[k] + 0.02),
                    "cycle_persistence": _post(persist[k], persist[k] - 0.02, persist[k] + 0.02),
                    "diverged": _post(diverged[k], 0.0, float(diverged[k] > 0)),
                }
            },
            "heldout": {
                "elpd": held[k] * n,
                "mc_se": 0.01 * n,
                "num_transitions": n,
                "se_points": 0.05 * np.sqrt(n),
                "per_transition": np.full(n, held[k]) + 0.01 * np.sin(np.arange(n)),
            },
            "loo": {
                "elpd": loo[k],
                "se": 2.0,
                "p_loo": 3.0,
                "max_k": 0.3,
                "good_k": 0.7,
                "reliable": True,
                "num_k_above_0_7": 0,
            },  # fmt: skip
            "diagnostics": {"warnings": list(warn) if m == "switched" else [], "table": {}},
        }
    return s


def test_verdict_follows_the_numbers_in_both_directions():
    a = verdict.verdict(
        _summary(skate=(0.98, 0.90), persist=(0.5, 0.95), held=(-0.3, 0.2), loo=(10.0, 30.0))
    )
    b = verdict.verdict(
        _summary(skate=(0.90, 0.98), persist=(0.95, 0.5), held=(0.2, -0.3), loo=(30.0, 10.0))
    )
    assert 3 <= len(a) <= 6 and 3 <= len(b) <= 6
    assert a[0].startswith("Switching lowers the foot-skating ratio from 0.98")
    assert "0.96–1.00" in a[0] and "0.88–0.92" in a[0]
    assert "in favour of the switched model" in a[0]
    assert b[0].startswith("Switching raises the foot-skating ratio from 0.90")
    assert "in favour of the unswitched model" in b[0]
    assert "in favour of the switched model" in a[1] and "unswitched model" in b[1]
    assert "favour the switched model" in a[2] and "favour the unswitched model" in b[2]
    assert "−0.30" in a[2] and "+0.20" in a[2]
    assert a[3].startswith("PSIS-LOO favours the switched")
    assert b[3].startswith("PSIS-LOO favours the unswitched")
    assert "passed" in a[-1] and "passed" in b[-1]


def test_psis_loo_difference_is_paired_over_the_transitions_through_their_clip_order():
    """Two models whose pointwise elpd differ by about 1 nat on every one of 100 transitions
    that vary by tens of nats: paired, the difference (+100) is many standard errors; unpaired,
    the transitions' own spread hides it. The switched values are stored state by state, so
    only the clip order pairs them right."""
    rng = np.random.default_rng(4)
    n = 100
    base = 30.0 * rng.standard_normal(n)
    u = base + 0.1 * rng.standard_normal(n)
    sw = base + 1.0 + 0.1 * rng.standard_normal(n)
    order = np.argsort(rng.integers(0, 3, n), kind="stable")  # state-major: clip index per entry
    s = _summary(skate=(0.9, 0.9), persist=(0.9, 0.9), held=(0.1, 0.1), loo=(0.0, 0.0))
    for m, v, o in (("unswitched", u, np.arange(n)), ("switched", sw[order], order)):
        s[m]["loo"].update(
            elpd=float(v.sum()), se=float(np.sqrt(n * v.var())), per_transition=v.tolist()
        )
        s[m]["loo"]["clip_order"] = o.tolist()
    paired = float(np.sqrt(n * np.var(sw - u)))  # by hand, in clip order
    v = verdict.verdict(s)[3]
    assert v.startswith("PSIS-LOO favours the switched"), v
    assert f"± {verdict.fmt(paired, 1)} (paired over the training transitions)" in v, v
    # the same values without the order (an older summary): unpaired, and undecided
    for m in figures.MODELS:
        del s[m]["loo"]["clip_order"]
    v = verdict.verdict(s)[3]
    assert v.startswith("PSIS-LOO does not distinguish") and "(unpaired)" in v, v
    # paired in the stored order instead of the clip order: the pairs are wrong and no longer
    # show the difference
    s["unswitched"]["loo"]["clip_order"] = s["switched"]["loo"]["clip_order"] = list(range(n))
    assert verdict.verdict(s)[3].startswith("PSIS-LOO does not distinguish")


def test_clip_order_puts_the_state_by_state_transitions_back_in_clip_order():
    from bayes_gpdm.dynamics.model import stack_transitions
    from bayes_gpdm.experiment.sample import transition_clip_order
    from bayes_gpdm.switching.model import SwitchedDynamics, state_transitions

    rng = np.random.default_rng(0)
    segs = [rng.normal(size=(7, 2)), rng.normal(size=(5, 2))]
    states = [np.array([0, 1, 1, 0, 2, 2, 0]), np.array([2, 0, 0, 1, 1])]
    per = tuple(state_transitions(segs, states, 3))
    pooled = stack_transitions(segs)
    sw = SwitchedDynamics(("a", "b", "c"), (), None, (), 1.0, per, tuple(states))
    source = [k for seg in states for k in seg[:-1]]  # each transition's state, in clip order
    by_hand = [t for k in range(3) for t in range(len(source)) if source[t] == k]
    assert transition_clip_order(sw, pooled).tolist() == by_hand
    # transitions that are not the pooled ones in that order, or no frame states: no order
    assert transition_clip_order(dataclasses.replace(sw, transitions=per[::-1]), pooled) is None
    assert transition_clip_order(dataclasses.replace(sw, frame_states=()), pooled) is None
    # the unswitched model (one state, no frame states): the clip order itself
    one = SwitchedDynamics(("all",), (), None, (), 1.0, (pooled,))
    assert transition_clip_order(one, pooled).tolist() == list(range(len(source)))


def test_verdict_says_when_the_data_do_not_distinguish_the_models():
    s = _summary(skate=(0.95, 0.94), persist=(0.9, 0.91), held=(0.10, 0.1001), loo=(20.0, 21.0))
    v = verdict.verdict(s)
    assert "do not distinguish" in v[0] and "do not distinguish" in v[1]
    assert "do not distinguish" in v[2]
    assert v[3].startswith("PSIS-LOO does not distinguish")
    s["switched"]["loo"].update(reliable=False, max_k=1.3)
    s["switched"]["diagnostics"]["warnings"] = ["R-hat > 1.01 for x (1.1): the chains disagree"]
    v = verdict.verdict(s)
    assert "unreliable for the switched model" in v[3] and "1.30" in v[3]
    assert v[-1].startswith("Failed checks:") and "R-hat > 1.01" in v[-1]
    assert "PSIS-LOO of the switched model (max Pareto k 1.30" in v[-1]
    assert "trusted" not in v[-1]
    with pytest.raises(BayesGPDMError, match="unswitched"):
        verdict.verdict({"switched": {}})


def test_verdict_calls_a_tiny_difference_no_practical_difference():
    """Persistence 0.998 vs 0.997 with intervals that do not overlap: precise, not different."""
    s = _summary(skate=(0.55, 0.43), persist=(0.998, 0.997), held=(0.1, 0.2), loo=(20.0, 30.0))
    for k, m in enumerate(figures.MODELS):
        p = (0.998, 0.997)[k]
        s[m]["metrics"]["simulations"]["cycle_persistence"] = _post(p, p - 0.0002, p + 0.0002)
    v = verdict.verdict(s)
    assert "no practical difference" in v[1] and "favour" not in v[1]
    assert "0.998" in v[1] and "0.997" in v[1]  # enough decimals to tell them apart
    assert "in favour of the switched model" in v[0]  # 0.12 apart: a difference
    # medians 0.0196 apart, which 2 or 3 decimals round to the threshold itself (the five walks'
    # page read "differ by 0.02, less than 0.02"): quoted with the decimals that show it below
    for k, m in enumerate(figures.MODELS):
        p = (0.4628, 0.4432)[k]
        s[m]["metrics"]["simulations"]["foot_skating_ratio"] = _post(p, p - 0.005, p + 0.005)
    v = verdict.verdict(s)
    assert "differ by 0.0196, less than 0.02: no practical difference" in v[0], v[0]


def test_verdict_never_trusts_a_posterior_while_a_check_fails():
    ok = dict(skate=(0.95, 0.9), persist=(0.9, 0.95), held=(0.1, 0.2), loo=(20.0, 30.0))
    assert "can be trusted" in verdict.verdict(_summary(**ok))[-1]
    s = _summary(**ok)
    s["unswitched"]["loo"].update(reliable=False, max_k=0.9)  # LOO alone fails
    last = verdict.verdict(s)[-1]
    assert "trusted" not in last and "PSIS-LOO of the unswitched model" in last
    last = verdict.verdict(_summary(**ok, diverged=(0.18, 0.0)))[-1]  # divergence alone
    assert "trusted" not in last and "18 % of the unswitched model's draws diverged" in last
    assert "can be trusted" in verdict.verdict(_summary(**ok, diverged=(0.02, 0.01)))[-1]
    # a level the verdict does not read may diverge: said, not failed
    s = _summary(**ok)
    s["unswitched"]["metrics"]["functions"] = {"diverged": {"mean": 0.7}}
    v = verdict.verdict(s)
    assert "can be trusted" in v[-1]
    assert "function draws (no process noise): 70 % (unswitched)" in v[-2]


def test_verdict_says_when_a_models_rollouts_stop_walking():
    ok = dict(skate=(0.5, 0.4), persist=(1.0, 0.3), held=(0.1, 0.2), loo=(20.0, 30.0))
    s = _summary(**ok)
    before = verdict.verdict(s)
    assert not any("stop walking" in x for x in before)  # older summaries: no share, no sentence
    for m, share in zip(figures.MODELS, (0.05, 0.45), strict=True):
        s[m]["metrics"]["simulations"]["cycle_persistence"]["fraction_stopped"] = share
    v = verdict.verdict(s)
    assert len(v) == len(before) + 1
    assert v[2].startswith("Rollouts that stop walking") and "45 % (switched)" in v[2]
    assert "5 % (unswitched)" in v[2] and "below 0.9" in v[2]
    assert [t for _, t in verdict.verdict_items(s)][2] == "metrics"
    s["switched"]["metrics"]["simulations"]["cycle_persistence"]["fraction_stopped"] = 0.1
    assert not any("stop walking" in x for x in verdict.verdict(s))  # at most 10 %: walks


def test_verdict_compares_the_learned_states_model_with_the_switched_one():
    """With a third model (report --states), each question is asked again of the switched
    model on learned states against the same model on the contact states, in the direction of
    the numbers; the first pair's sentences are unchanged, and its checks count."""
    ok = dict(skate=(0.95, 0.9), persist=(0.9, 0.95), held=(0.1, 0.2), loo=(20.0, 30.0))
    base = verdict.verdict(_summary(**ok))
    three = _summary(**ok)
    better = _summary(skate=(0.9, 0.6), persist=(0.95, 0.97), held=(0.2, 0.5), loo=(30.0, 60.0))
    three["learned"] = better["switched"]  # skating 0.6, held-out 0.5, LOO 60 against 0.9/0.2/30
    v = verdict.verdict(three)
    assert len(v) == len(base) + 4 and all(x in v for x in base)
    change = "Learning the states instead of taking the contact states"
    skating = next(x for x in v if x.startswith(f"{change} lowers the foot-skating ratio"))
    assert "from 0.90" in skating and "(switched) to 0.60" in skating
    assert "in favour of the learned model" in skating
    held = next(x for x in v if "switched +0.20" in x and "learned +0.50" in x)
    assert "favour the learned model" in held and "learned − switched is +0.30" in held
    assert any(x.startswith("PSIS-LOO favours the learned model") for x in v)
    worse = _summary(**ok)
    worse["learned"] = _summary(
        skate=(0.9, 0.99), **{k: ok[k] for k in ("persist", "held", "loo")}
    )["switched"]
    assert "in favour of the switched model" in next(
        x for x in verdict.verdict(worse) if x.startswith(f"{change} raises the foot-skating")
    )
    three["learned"]["loo"].update(reliable=False, max_k=1.2)
    assert "PSIS-LOO of the learned model" in verdict.verdict(three)[-1]


def test_the_learned_states_sampler_is_checked_like_the_others():
    """report --states: the labels' Gibbs sampler has rows in the diagnostics table (R-hat and
    τ of each state's fraction, flagged past the thresholds, the sweep time) and its failed
    checks count in the verdict's."""
    ok = dict(skate=(0.95, 0.9), persist=(0.9, 0.95), held=(0.1, 0.2), loo=(20.0, 30.0))
    s = _summary(**ok)
    s["learned_states"] = {
        "chains": 4,
        "draws_per_chain": 100,
        "states": [
            {"state": 0, "r_hat": 3.1, "tau_sweeps": 12.0},
            {"state": 1, "r_hat": None, "tau_sweeps": None},  # the same in every draw
        ],
        "sweep_ms": {"median": 4.25, "max": 9.0},
        # a move that made no proposal: NaN, None in summary.json
        "acceptance": {"flip": 0.02, "swap": 0.3, "long": None},
        "warnings": ["R-hat > 1.01 for the fraction of state0 (3.10): the chains disagree"],
    }
    html = page.diagnostics_html(s)
    assert "learned states (Gibbs; 4.2 ms per sweep)" in html
    assert "0.020–0.30 (moves)" in html
    assert "fraction of state0" in html and "fraction of state1" in html
    row0 = html[html.index("fraction of state0") : html.index("fraction of state1")]
    assert "fail" in row0 and "3.1" in row0  # R-hat 3.1 flagged
    assert "33.3" in row0  # ESS from τ: 4 chains x 100 sweeps / 12
    assert "learned states" in verdict.diagnostic_failures(s)
    last = verdict.verdict(s)[-1]
    assert last.startswith("Failed checks:") and "learned states" in last
    s["learned_states"]["warnings"] = []
    assert "can be trusted" in verdict.verdict(s)[-1]


def test_fraction_stopped_counts_the_finite_draws_below_the_walking_persistence():
    from bayes_gpdm.experiment.summary import fraction_stopped, metric_summaries

    p = np.array([1.0, 0.95, 0.2, np.nan, 0.89999, 0.9])
    assert fraction_stopped(p) == 2 / 5
    assert fraction_stopped([np.nan]) is None
    out = metric_summaries({"cycle_persistence": p, "diverged": np.isnan(p) * 1.0}, np.isnan(p))
    assert out["cycle_persistence"]["fraction_stopped"] == 2 / 5
    assert "fraction_stopped" not in out["diverged"]


# --------------------------------------------------------------------------- animation


def test_skeleton_gif_has_the_requested_frames_and_size(tmp_path):
    T = 50
    t = np.arange(T) / 30.0
    base = np.array([[0, 1.0, 0], [0, 0.5, 0], [0.1, 0.05, 0], [0, 1.5, 0]])
    walk = base[None] + np.stack([t, 0 * t, 0 * t], -1)[:, None] * 1.2
    positions = {"unswitched": walk, "switched": walk + 0.05}
    parents = [-1, 0, 1, 0]
    path = animation.skeleton_gif(
        positions, parents, tmp_path / "a.gif", fps=30, max_frames=20, width_px=320, height_px=160
    )
    want = animation.frame_indices(T, 20)
    assert want.size == 17  # every 3rd of 50 steps
    with Image.open(path) as im:
        assert im.format == "GIF"
        assert im.size == (320, 160)
        assert im.n_frames == want.size
        assert im.info["duration"] == pytest.approx(1000 * 3 / 30, abs=10)
        im.seek(5)
        assert im.convert("RGB").getpixel((1, 1)) == (255, 255, 255)  # background stays white
    assert not list(tmp_path.glob(".a.*"))  # the temporary file was renamed
    with pytest.raises(BayesGPDMError, match="parents"):
        animation.skeleton_gif(positions, [0, 0, 1, 0], tmp_path / "b.gif", fps=30)
    with pytest.raises(BayesGPDMError, match="same"):
        animation.skeleton_gif({"a": walk, "b": walk[:10]}, parents, tmp_path / "b.gif", fps=30)


def test_point_parents_join_effectors_to_their_joints(pc, rendered):
    sk = pc.fitted.features.layout.skeleton
    par = animation.point_parents(sk)
    assert par.shape == (sk.num_joints + len(sk.end_effectors),)
    assert list(par[: sk.num_joints]) == list(sk.parents)
    from bayes_gpdm.kinematics.fk import point_index

    for e in sk.end_effectors:
        assert par[point_index(sk, e.name)] == e.joint
    out, _ = rendered
    with Image.open(out / "animation.gif") as im:
        assert im.size == (400, 200) and im.n_frames == animation.frame_indices(60, 20).size
    assert (out / "animation.gif").stat().st_size < 3_000_000
