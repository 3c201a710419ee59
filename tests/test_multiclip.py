"""Training sets of several clips: one latent map, one segment per clip, held-out clips.

The references are built here by hand: the transitions as index pairs within each clip (a cyclic
clip adds its wrap pair), the PCA of the stacked scaled features by numpy's SVD, the held-out
one-step densities by a dense Gaussian, the per-clip elpd by scipy's logsumexp.
"""

import dataclasses

import numpy as np
import pytest
from presets import TINY
from scipy.special import logsumexp

import bayes_gpdm  # noqa: F401
from bayes_gpdm.cli import build_parser, check_options, expand_sources, main, report_inputs
from bayes_gpdm.contacts import calibrate_contacts, label_contacts
from bayes_gpdm.errors import BayesGPDMError
from bayes_gpdm.experiment.fit import (
    CompareSettings,
    calibrate_training_set,
    check_same_skeleton,
    fit_models,
    heldout_metrics,
    merge_alphabets,
    refit_switched,
)
from bayes_gpdm.experiment.sample import PosteriorSettings
from bayes_gpdm.features.pose import encode
from bayes_gpdm.motion.deepmimic import load_clip
from bayes_gpdm.motion.motion import ContactLabels

#: Small settings: two latent dimensions, no despiking (the features are ``encode``'s).
SMALL = CompareSettings(latent_dim=2, num_steps=20, despike=False)


@pytest.fixture(scope="module")
def two_clips():
    """The cyclic walk (39 frames) and 20 frames of a turn, not cyclic."""
    walk = load_clip("walk")
    turn = dataclasses.replace(load_clip("walker/turn_left0").slice(0, 20), loop=False)
    assert walk.loop and not turn.loop
    return walk, turn


@pytest.fixture(scope="module")
def fitted(two_clips):
    return fit_models(list(two_clips), [label_contacts(m) for m in two_clips], SMALL)


@pytest.fixture(scope="module")
def walk_alone(two_clips):
    """The walk alone under the same settings: a training set of one clip."""
    return fit_models(two_clips[0], label_contacts(two_clips[0]), SMALL)


def _pairs(n: int, cyclic: bool) -> list[tuple[int, int]]:
    out = [(t, t + 1) for t in range(n - 1)]
    return out + [(n - 1, 0)] if cyclic else out


def test_two_clip_fit_has_exactly_the_stacked_per_clip_transitions(two_clips, fitted):
    walk, turn = two_clips
    fm = fitted
    Za, Zb = fm.clips[0].latents, fm.clips[1].latents
    assert Za.shape == (39, 2) and Zb.shape == (20, 2)
    # by hand: the walk's 38 pairs and its wrap, then the turn's 19 pairs, nothing across clips
    pa, pb = _pairs(39, True), _pairs(20, False)
    X_ref = np.concatenate([Za[[i for i, _ in pa]], Zb[[i for i, _ in pb]]])
    Y_ref = np.concatenate([Za[[j for _, j in pa]], Zb[[j for _, j in pb]]])
    X, Y = fm.unswitched.transitions[0]
    assert len(X) == 39 + 19
    np.testing.assert_array_equal(np.asarray(X), X_ref)
    np.testing.assert_array_equal(np.asarray(Y), Y_ref)
    # no transition from one clip's last frame into the other's first
    for a, b in ((Za[-1], Zb[0]), (Zb[-1], Za[0])):
        hit = np.all(np.isclose(np.asarray(X), a), axis=1) & np.all(
            np.isclose(np.asarray(Y), b), axis=1
        )
        assert not hit.any()
    # the switched model's states share the same transitions out (every pair exactly once)
    Xs = np.concatenate([np.asarray(x) for x, _ in fm.switched.transitions])
    Ys = np.concatenate([np.asarray(y) for _, y in fm.switched.transitions])
    ref = sorted(map(tuple, np.hstack([X_ref, Y_ref]).round(12)))
    assert sorted(map(tuple, np.hstack([Xs, Ys]).round(12))) == ref
    assert [c.cyclic for c in fm.clips] == [True, False] and fm.clip_names == (
        walk.name,
        turn.name,
    )
    assert len(fm.segments) == 2 and [len(s) for s in fm.segments] == [40, 20]


def test_one_latent_map_for_all_clips(two_clips, fitted, walk_alone):
    """The map's mean is the mean of every frame of both clips, its components the top right
    singular vectors of the stacked, centred, scaled features (numpy's SVD)."""
    Q = np.concatenate([encode(m).values for m in two_clips])
    lm = fitted.latent_map
    np.testing.assert_allclose(np.asarray(lm.mean), Q.mean(axis=0), atol=1e-12)
    A = (Q - Q.mean(axis=0)) / np.asarray(lm.scale)
    _, _, Vt = np.linalg.svd(A, full_matrices=False)
    W = np.asarray(lm.components)
    # the same subspace: each component's projection on the top two singular vectors is 1
    np.testing.assert_allclose(np.linalg.norm(W @ Vt[:2].T, axis=1), 1.0, atol=1e-8)
    # a fit to the walk alone gives another map (the test can fail)
    alone = walk_alone.latent_map
    assert not np.allclose(np.asarray(alone.mean), np.asarray(lm.mean))


def test_cyclic_option_overrides_every_clip(two_clips):
    off = fit_models(
        list(two_clips),
        [label_contacts(m) for m in two_clips],
        dataclasses.replace(SMALL, cyclic=False, latent_dim=1),
    )
    assert [c.cyclic for c in off.clips] == [False, False]
    assert len(off.unswitched.transitions[0][0]) == 38 + 19


def _halves(motion) -> ContactLabels:
    """Labels "early" for a clip's first half of frames and "late" for the rest."""
    lab = label_contacts(motion)
    states = (np.arange(motion.num_frames) >= motion.num_frames // 2).astype(int)
    return ContactLabels(lab.end_effectors, lab.in_contact, states, ("early", "late"))


def test_refit_switched_equals_fitting_again_with_the_new_labels(two_clips, fitted):
    """The learned-states stage's refit: only the switched model is fitted again, and the
    result is the whole fit run again from the clips with those labels."""
    labels = [_halves(m) for m in two_clips]
    again = fit_models(list(two_clips), labels, SMALL)
    refit = refit_switched(fitted, labels)
    assert refit.unswitched is fitted.unswitched and refit.latent_map is fitted.latent_map
    assert refit.switched.alphabet == again.switched.alphabet == ("early", "late")
    for a, b in zip(refit.switched.models, again.switched.models, strict=True):
        for k in b.theta:
            np.testing.assert_array_equal(np.asarray(a.theta[k]), np.asarray(b.theta[k]), k)
    np.testing.assert_array_equal(refit.switched.classifier.alpha, again.switched.classifier.alpha)
    for c, d, lab in zip(refit.clips, again.clips, labels, strict=True):
        np.testing.assert_array_equal(c.labels.states, lab.states)
        np.testing.assert_array_equal(c.latents, d.latents)
    assert refit.labels is refit.clips[0].labels
    with pytest.raises(BayesGPDMError, match="1 label sets for 2 training clips"):
        refit_switched(fitted, labels[:1])
    short = ContactLabels((), np.zeros((5, 0), bool), np.zeros(5, int), ("early",))
    with pytest.raises(BayesGPDMError, match="walk: 5 labels for 39 frames"):
        refit_switched(fitted, [short, labels[1]])


def test_single_motion_is_a_training_set_of_one(two_clips, walk_alone):
    walk, fm = two_clips[0], walk_alone
    assert fm.clip_names == (walk.name,) and fm.clips[0].motion is walk
    assert len(fm.unswitched.transitions[0][0]) == 39  # 38 and the wrap


def test_pooled_calibration(two_clips):
    """One clip: the clip's own calibration; two: heights pooled (the lower of the two rests is
    at most either clip's own rest percentile)."""
    walk, turn = two_clips
    one = calibrate_training_set([walk], SMALL.thresholds)
    own = calibrate_contacts(walk, thresholds=SMALL.thresholds)
    np.testing.assert_array_equal(one.rest_heights, own.rest_heights)
    np.testing.assert_array_equal(one.height_on, own.height_on)
    both = calibrate_training_set([walk, turn], SMALL.thresholds)
    other = calibrate_contacts(turn, thresholds=SMALL.thresholds)
    lo = np.minimum(own.rest_heights, other.rest_heights) - 1e-12
    hi = np.maximum(own.rest_heights, other.rest_heights) + 1e-12
    assert np.all((both.rest_heights >= lo) & (both.rest_heights <= hi))


def test_mismatched_skeletons_error_names_the_clip_and_what_differs(two_clips):
    walk, turn = two_clips
    sk = turn.skeleton
    longer = dataclasses.replace(sk, offsets=np.asarray(sk.offsets) * 1.2)
    odd = dataclasses.replace(turn, skeleton=longer, name="tall_turn.bvh")
    with pytest.raises(BayesGPDMError, match=r"'tall_turn.bvh' does not match 'walk'.*bone"):
        check_same_skeleton([walk, odd])
    from bayes_gpdm.motion.resample import resample

    slow = dataclasses.replace(resample(turn, 20.0), name="slow.bvh")
    with pytest.raises(BayesGPDMError, match=r"'slow.bvh'.*frame rate 20 Hz against 30"):
        fit_models([walk, slow], [label_contacts(walk), label_contacts(slow)], SMALL)
    renamed = dataclasses.replace(
        sk, names=tuple(n if i != 3 else n + "_x" for i, n in enumerate(sk.names))
    )
    with pytest.raises(BayesGPDMError, match="other joints"):
        check_same_skeleton([walk, dataclasses.replace(turn, skeleton=renamed)])
    check_same_skeleton([walk, turn])  # the same humanoid at 30 vs 30.0012 Hz is fine


def test_merge_alphabets_keeps_each_frames_state_name():
    a = ContactLabels(("f",), np.zeros((3, 1), bool), np.array([0, 1, 0]), ("left", "right"))
    b = ContactLabels(("f",), np.zeros((2, 1), bool), np.array([0, 1]), ("flight", "left"))
    ma, mb = merge_alphabets([a, b])
    assert ma.alphabet == mb.alphabet == ("left", "right", "flight")
    assert ma.state_names == ["left", "right", "left"] and mb.state_names == ["flight", "left"]


def test_heldout_several_clips_pooled_and_per_clip(fitted):
    """Pooled over two held-out clips: each clip's own transitions (n_i - 1), none across."""
    h1 = load_clip("walker/0walk_forward")
    h2 = load_clip("walker/turn_right0").slice(0, 15)
    for model in ("unswitched", "switched"):
        both = heldout_metrics(fitted, [h1, h2], model)
        one = [heldout_metrics(fitted, h, model) for h in (h1, h2)]
        assert both["num_transitions"] == 37 + 14
        assert set(both["per_clip"]) == {h1.name, h2.name}
        total = sum(r["one_step_log_density_total"] for r in one)
        np.testing.assert_allclose(both["one_step_log_density_total"], total, rtol=1e-10)


def test_score_of_two_heldout_clips_against_a_dense_reference():
    """``score_model`` with a list of held-out clips: each clip's one-step densities (dense
    numpy Gaussian), columns clip after clip, ``heldout_sizes`` splitting them."""
    from types import SimpleNamespace

    from scipy.stats import multivariate_normal

    from bayes_gpdm.dynamics.gp import DEFAULT_JITTER
    from bayes_gpdm.dynamics.kernels import gpdm_kernel
    from bayes_gpdm.experiment.sample import ModelDraws, ModelSpec
    from bayes_gpdm.experiment.score import score_model

    rng = np.random.default_rng(5)
    Z = np.cumsum(0.3 * rng.standard_normal((12, 2)), axis=0)
    X, Y = Z[:-1], Z[1:]
    clips = [Z[2:7] + 0.05 * rng.standard_normal((5, 2)), Z[6:10] + 0.1]
    theta = {"log_rbf_variance": -1.0, "log_lengthscale": 0.0, "log_linear_variance": -2.0,
             "log_noise_variance": -3.0}  # fmt: skip
    draws1 = {k: np.full(1, v) for k, v in theta.items()}
    ens = SimpleNamespace(theta_draws=lambda: {k: v[None] for k, v in draws1.items()})
    spec = ModelSpec("unswitched", ((X, Y),), ("all",), True, (X, Y))
    got = score_model(ModelDraws(spec, ens, draws1, theta), clips, difference=False)
    k = gpdm_kernel(theta)
    noise = np.exp(theta["log_noise_variance"]) + DEFAULT_JITTER
    K = np.asarray(k(X, X)) + noise * np.eye(len(X))
    ref = []
    for Zh in clips:
        for z, z_next in zip(Zh[:-1], Zh[1:], strict=True):
            ks = np.asarray(k(z[None], X))[0]
            mean = ks @ np.linalg.solve(K, Y)
            var = float(np.asarray(k(z[None], z[None]))[0, 0] - ks @ np.linalg.solve(K, ks))
            ref.append(multivariate_normal(mean, (var + noise) * np.eye(2)).logpdf(z_next))
    assert got.heldout_sizes == (4, 3)
    np.testing.assert_allclose(got.heldout_pointwise[0], ref, rtol=1e-8)


def test_heldout_summary_per_clip_against_logsumexp():
    from bayes_gpdm.experiment.summary import heldout_by_clip

    rng = np.random.default_rng(1)
    pw = rng.normal(-1.0, 0.5, size=(50, 7))
    per = heldout_by_clip(pw, (4, 3), ["a", "b"])
    for name, cols in (("a", slice(0, 4)), ("b", slice(4, 7))):
        ref = float(np.sum(logsumexp(pw[:, cols], axis=0) - np.log(50)))
        np.testing.assert_allclose(per[name]["elpd"], ref, rtol=1e-12)
        assert per[name]["num_transitions"] == cols.stop - cols.start


def test_expand_sources_globs(tmp_path):
    from bayes_gpdm.motion.bvh import write_bvh

    for name in ("b_walk", "a_walk"):
        write_bvh(load_clip("walk").slice(0, 5), tmp_path / f"{name}.bvh", scale=100.0)
    (tmp_path / "notes.txt").write_text("x")
    got = expand_sources(["walk", str(tmp_path / "*.bvh")])
    assert got == ["walk", str(tmp_path / "a_walk.bvh"), str(tmp_path / "b_walk.bvh")]
    with pytest.raises(BayesGPDMError, match=r"'.*nothing\*\.bvh': the glob matches no file"):
        expand_sources([str(tmp_path / "nothing*.bvh")])
    with pytest.raises(BayesGPDMError, match="given twice"):
        expand_sources(["walk", "walk"])


def test_cli_parses_several_sources_and_heldout_clips(capsys):
    argv = [
        "report", "walk", "walker/turn_left0", "--heldout", "walker/0walk_forward",
        "--heldout", "walker/turn_right0", "walker/turn_right1", "--no-cyclic",
    ]  # fmt: skip
    args = build_parser().parse_args(argv)
    check_options(args)
    assert args.sources == ["walk", "walker/turn_left0"] and args.cyclic is False
    assert args.heldout_sources == [
        "walker/0walk_forward",
        "walker/turn_right0",
        "walker/turn_right1",
    ]
    inputs = report_inputs(args)
    assert inputs["out"] == "reports/walk_and_1_more" and inputs["cyclic"] is False
    assert inputs["heldout"] == args.heldout_sources and inputs["source"] == args.sources
    # default held-out clip of a set: the first bundled walk's partner not trained on
    default = build_parser().parse_args(["report", "walk", "walker/turn_left0"])
    check_options(default)
    assert default.heldout_sources == ["walker/0walk_forward"] and default.cyclic is None
    bad = [
        (["compare", "walk", "walker/turn_left0", "--heldout", "walk"], "also a training clip"),
        (["compare", "walk", "walker/turn_left0", "--labels", "a.csv"], "1 CSV file"),
        (["compare", "walk", "--heldout", "none", "run"], "none goes alone"),
        (["compare", "walk", "no_such_dir/*.bvh"], "no_such_dir/\\*.bvh"),
    ]
    for argv, message in bad:
        assert main(argv) == 2
        import re

        assert re.search(message, capsys.readouterr().err), argv


@pytest.mark.slow
def test_report_on_two_clips_with_two_heldout_clips(tmp_path):
    """The report of a training set: every stage sees both clips, the page and summary say which
    trained and which were held out, held-out scores per clip add up to the pooled one."""
    import json

    import arviz as az

    from bayes_gpdm.report.build import build_report

    train = [load_clip("walk"), load_clip("walker/turn_left0")]
    held = [load_clip("walker/0walk_forward"), load_clip("walker/turn_right0")]
    index = build_report(
        train,
        [label_contacts(m) for m in train],
        tmp_path / "two",
        seed=1,
        settings=TINY,
        heldout=held,
        preset="tiny",
    )
    out = index.parent
    s = json.loads((out / "summary.json").read_text())
    assert [c["name"] for c in s["clips"]] == ["walk", "walker/turn_left0"]
    assert [c["frames"] for c in s["clips"]] == [39, 38] and s["frames"] == 77
    assert s["heldout_clips"] == ["walker/0walk_forward", "walker/turn_right0"]
    assert [c["transitions"] for c in s["overview"]["clips"]] == [39, 38]  # cyclic: the wrap
    for m in ("unswitched", "switched"):
        h = s[m]["heldout"]
        assert h["num_transitions"] == 37 + 37
        per = h["per_clip"]
        assert list(per) == s["heldout_clips"]
        assert [p["num_transitions"] for p in per.values()] == [37, 37]
        np.testing.assert_allclose(sum(p["elpd"] for p in per.values()), h["elpd"], rtol=1e-9)
        assert s[m]["loo"]["num_transitions"] == len(s[m]["loo"]["pareto_k"]) == 39 + 38
        idata = az.from_netcdf(out / f"{m}.nc")
        assert idata.log_likelihood["transition"].shape[-1] == 39 + 38  # LOO over both clips
        assert idata.observed_data["latents"].shape[0] == 77
        np.testing.assert_array_equal(
            np.bincount(idata.observed_data["latents_clip"].values.astype(int)), [39, 38]
        )
    names = {p.name for p in out.iterdir()}
    assert {"labels_walk.csv", "labels_walker_turn_left0.csv"} <= names
    assert "labels.csv" not in names
    assert {"walk_and_1_more_unswitched.bvh", "walk_and_1_more_switched.bvh"} <= names
    html = index.read_text()
    assert "training clips (2)" in html and "held-out clips" in html
    for name in ("walk", "walker/turn_left0", "walker/0walk_forward", "walker/turn_right0"):
        assert name in html
    assert "rollouts start from walk" in html
    assert 'class="heldout-per-clip"' in html


def test_metrics_when_every_draw_diverged(fitted):
    """Every draw diverged: each metric is missing and ``diverged`` is 1 (no error), the names
    those of a draw that did not diverge."""
    from bayes_gpdm.experiment.predict import metrics_over_draws
    from bayes_gpdm.predictive.feet import decode_latents

    fm = fitted
    Z = np.stack([fm.latents[:20], fm.latents[5:25]])
    states = np.zeros(Z.shape[:2], dtype=int)
    pos = decode_latents(fm.latent_map, fm.features.layout, fm.features.origin, Z)
    ok = metrics_over_draws(fm, Z, states, pos, False, np.array([False, False]))
    gone = metrics_over_draws(fm, Z, states, pos, False, np.array([True, True]))
    assert set(gone) == set(ok)
    np.testing.assert_array_equal(gone["diverged"], [1.0, 1.0])
    assert all(np.isnan(v).all() for k, v in gone.items() if k != "diverged")
    assert np.isfinite(ok["foot_skating_ratio"]).all()


def test_classifier_is_sampled_only_for_small_training_sets():
    from bayes_gpdm.experiment.sample import CLASSIFIER_MAX_POINTS, samples_classifier

    auto = PosteriorSettings()
    assert samples_classifier(auto, 39)  # one walk
    assert samples_classifier(auto, CLASSIFIER_MAX_POINTS)
    assert not samples_classifier(auto, 191)  # the five training walks
    assert samples_classifier(PosteriorSettings(sample_classifier=True), 191)
    assert not samples_classifier(PosteriorSettings(sample_classifier=False), 39)
    with pytest.raises(BayesGPDMError, match="sample_classifier"):
        PosteriorSettings(sample_classifier="yes")
