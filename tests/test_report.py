"""The report end to end on the bundled walk (a tiny preset), seen in headless Chromium."""

import json
from pathlib import Path

import arviz as az
import numpy as np
import pytest
from page_check import check_page

import bayes_gpdm  # noqa: F401
from bayes_gpdm.cli import main
from bayes_gpdm.contacts import label_contacts, write_labels_csv
from bayes_gpdm.experiment import KINDS
from bayes_gpdm.experiment.fit import CompareSettings
from bayes_gpdm.experiment.sample import PosteriorSettings
from bayes_gpdm.experiment.states import StatesSettings
from bayes_gpdm.motion.bvh import read_bvh, write_bvh
from bayes_gpdm.motion.deepmimic import load_clip
from bayes_gpdm.report.build import build_report

pytestmark = pytest.mark.slow

TINY = PosteriorSettings(
    fit=CompareSettings(num_steps=60),
    num_draws=8,
    num_steps=60,
    max_steps=300,
    check_every=100,
    classifier_max_steps=200,
    max_refits=2,  # the refit path runs; tests/test_loo_refit.py checks it against NUTS
    # report --states: a few sweeps, and the AR-HMM baseline with one EM restart
    states=StatesSettings(2, num_sweeps=6, num_chains=2, arhmm_restarts=1),
)


def _build(out):
    walk = load_clip("walk")
    labels = label_contacts(walk)
    return build_report(
        walk.with_contacts(labels),
        labels,
        out,
        seed=3,
        settings=TINY,
        heldout=load_clip("walker/0walk_forward"),
        preset="tiny",
        inputs={"source": "walk", "labels": "contacts (automatic)"},
    )


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    root = tmp_path_factory.mktemp("reports")
    index = _build(root / "walk")
    return index


def test_report_writes_every_file_and_nothing_else(report):
    out = report.parent
    names = {p.name for p in out.iterdir()}
    for f in (
        "index.html",
        "summary.json",
        "unswitched.nc",
        "switched.nc",
        "switched_classifier.nc",
        "walk_unswitched.bvh",
        "walk_switched.bvh",
        "learned.nc",  # report --states: the third model
        "walk_learned.bvh",
        "animation.gif",
        "labels.csv",
    ):
        assert f in names, f
    # no temporary or work folder left beside the report
    assert [p.name for p in out.parent.iterdir()] == ["walk"]


def test_summary_holds_every_model_and_matches_the_netcdf(report):
    s = json.loads((report.parent / "summary.json").read_text())
    for model in ("unswitched", "switched", "learned"):
        r = s[model]
        for key in ("diagnostics", "metrics", "loo", "heldout", "theta_posterior"):
            assert key in r, (model, key)
        sims = r["metrics"]["simulations"]
        assert 0.0 <= sims["foot_skating_ratio"]["median"] <= 1.0
        lo, hi = sims["cycle_persistence"]["ci90"]
        assert lo <= sims["cycle_persistence"]["median"] <= hi
        idata = az.from_netcdf(report.parent / f"{model}.nc")
        for group in (
            "posterior",
            "sample_stats",
            "observed_data",
            "posterior_predictive",
            "log_likelihood",
        ):
            assert group in idata.groups(), (model, group)
        table = r["diagnostics"]["table"]
        for name, row in table.items():
            np.testing.assert_allclose(
                row["mean"], float(idata.posterior[name].mean()), rtol=1e-10, atol=1e-12
            )
        pp = idata.posterior_predictive
        d = s["overview"]["latent_dim"]  # chosen by the auto rule
        assert pp["latents"].shape[1:] == (TINY.num_draws, TINY.num_steps, d)
        # trajectories stored as float32, θ draws and pointwise log densities as float64
        assert all(v.dtype in (np.float32, bool) for v in pp.data_vars.values())
        assert all(v.dtype == np.float64 for v in idata.posterior.data_vars.values())
        assert idata.log_likelihood["transition"].dtype == np.float64
    assert s["overview"]["frames"] == 39 and s["verdict"]


def test_summary_echoes_every_setting_used(report):
    from dataclasses import asdict

    from bayes_gpdm import __version__
    from bayes_gpdm.experiment.summary import SCHEMA_VERSION
    from bayes_gpdm.serialize import to_jsonable

    s = json.loads((report.parent / "summary.json").read_text())
    assert s["schema_version"] == SCHEMA_VERSION >= 3
    assert s["settings"] == to_jsonable(asdict(TINY))  # every field, thresholds included
    assert s["settings"]["fit"]["thresholds"]["height_on"] == TINY.fit.thresholds.height_on
    assert s["report"]["version"] == __version__
    assert s["report"]["inputs"] == {"source": "walk", "labels": "contacts (automatic)"}


def test_every_models_loo_says_the_clip_order_of_its_transitions(report):
    """The verdict pairs two models' PSIS-LOO through ``loo.clip_order``: a permutation of the
    training transitions, the identity for the one-state model, state by state for the others
    (the walk's four contact states are not in clip order)."""
    s = json.loads((report.parent / "summary.json").read_text())
    n = s["unswitched"]["loo"]["num_transitions"]
    for m in ("unswitched", "switched", "learned"):
        order = s[m]["loo"]["clip_order"]
        assert sorted(order) == list(range(n)) == sorted(range(len(s[m]["loo"]["per_transition"])))
    assert s["unswitched"]["loo"]["clip_order"] == list(range(n))
    assert s["switched"]["loo"]["clip_order"] != list(range(n))
    loo = [v for v in s["verdict"] if v.startswith("PSIS-LOO")]
    assert loo and all("paired over the training transitions" in v for v in loo), loo


def test_rollout_bvh_files_read_back(report):
    for model in ("unswitched", "switched"):
        m = read_bvh(report.parent / f"walk_{model}.bvh")
        assert m.num_frames == TINY.num_steps
        assert np.isfinite(m.root_translation).all()


def test_page_renders_in_chromium_with_every_image_and_no_network(report, tmp_path):
    shot = tmp_path / "report.png"
    check = check_page(report, screenshot_path=shot)
    assert not check.problems(), check.problems()
    assert len(check.images) >= 8
    assert check.num_tables >= 3
    assert check.text_length > 2000


def test_the_learned_states_of_report_states_are_in_the_summary_and_on_the_page(report):
    s = json.loads((report.parent / "summary.json").read_text())
    ls = s["learned_states"]
    assert ls["num_states"] == 2 and ls["chains"] == 2 and ls["draws_per_chain"] == 6
    assert ls["heldout"]["clip"] == "walker/0walk_forward"
    assert ls["heldout"]["num_transitions"] == 37 and ls["heldout"]["num_draws"] == 12
    # the switched model on the learned labels (one state when a state is too rare after six
    # sweeps), measured as compare measures it
    learned = ls["switched_on_learned"]
    assert learned["heldout"]["num_transitions"] == 37 and 0 <= learned["foot_skating_ratio"]
    assert all(name.startswith("state") for name in learned.get("states", ["state"]))
    html = report.read_text()
    assert '<section id="learned-states">' in html and 'href="#learned-states"' in html
    assert "Learned states (report --states)" in html  # the timeline's caption


def test_the_switched_model_on_learned_states_is_the_third_model_everywhere(report):
    """report --states: the learned model has the other two's posterior, predictive, LOO and
    held-out density, its own rows in the page's tables and its own verdict sentences."""
    s = json.loads((report.parent / "summary.json").read_text())
    learned = s["learned"]
    names = s["learned_states"]["switched_on_learned"].get("states")
    own = s["learned"]["theta_posterior"]
    assert own and learned["heldout"]["num_transitions"] == 37
    assert learned["loo"]["per_transition"] and len(learned["loo"]["per_transition"]) == len(
        s["switched"]["loo"]["per_transition"]
    )  # the same training transitions
    assert all(n.startswith("state") for n in names or ["state"])
    idata = az.from_netcdf(report.parent / "learned.nc")
    if names and len(names) > 1 and "state" in idata.posterior.dims:
        assert list(idata.posterior.coords["state"].values) == names
    html = report.read_text()
    # its rows in the metrics table (one per metric at each level) and the comparison table
    assert html.count("</span>learned</td>") >= len(KINDS)
    assert html.count("</span>learned</th>") == 1
    # the AR-HMM baseline on the same latents, scored by the same held-out density
    base = s["learned_states"]["arhmm"]
    assert base["num_states"] == 2 and base["restarts"] == 1
    assert base["heldout"]["num_transitions"] == 37
    assert "AR-HMM, K = 2 (baseline)</th>" in html
    verdict = " ".join(s["verdict"])
    assert "Learning the states instead of taking the contact states" in verdict
    assert "(switched) vs" in verdict and "(learned)" in verdict  # PSIS-LOO of the pair


def _page_numbers(html: str) -> list[float]:
    """Every number in the page's visible text (true minus signs, scientific notation)."""
    import re
    from html.parser import HTMLParser

    class Text(HTMLParser):
        parts: list = []

        def handle_data(self, data):
            if self.lasttag not in ("style", "script"):
                self.parts.append(data)

    t = Text()
    t.parts = []
    t.feed(html)
    text = " ".join(t.parts).replace("−", "-")
    return [float(x) for x in re.findall(r"-?\d+(?:\.\d+)?(?:e[+-]?\d+)?", text)]


def test_no_number_on_the_page_is_physically_absurd(report):
    # a diverged draw counts only in the diverged fraction, so no metric explodes; counts on
    # this tiny preset are small too
    numbers = _page_numbers(report.read_text())
    assert len(numbers) > 200
    assert max(abs(x) for x in numbers) < 1e6
    assert _page_numbers("<p>speed 7.43e+140 m/s, −2.5</p>") == [7.43e140, -2.5]


def test_same_seed_gives_the_same_numbers(report, tmp_path):
    again = _build(tmp_path / "walk")
    a = json.loads((report.parent / "summary.json").read_text())
    b = json.loads((again.parent / "summary.json").read_text())
    for s in (a, b):  # times, not results
        s["report"].pop("wall_time_s")
        assert set(s["report"].pop("stage_seconds")) == {
            "fit", "sample", "predict", "score", "summarise", "states"
        }  # fmt: skip
        s["learned_states"].pop("seconds")
        s["learned_states"].pop("sweep_ms")
    assert a == b


# ----------------------------------------------------------------------------- bad input


def _fails(argv, capsys, out):
    rc = main(["report", *argv, "--out", str(out), "--quick", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith("error: ")
    assert not out.exists()
    assert not any(p.name.startswith(f".{out.name}") for p in out.parent.iterdir())
    return err


def test_missing_file_is_a_clear_error(tmp_path, capsys):
    err = _fails([str(tmp_path / "nope.bvh")], capsys, tmp_path / "out")
    assert "nope.bvh" in err


def test_unknown_clip_is_a_clear_error(tmp_path, capsys):
    err = _fails(["wakl"], capsys, tmp_path / "out")
    assert "wakl" in err


def test_labels_that_do_not_fit_the_clip(tmp_path, capsys):
    run = load_clip("run")
    csv = write_labels_csv(label_contacts(run), tmp_path / "run_labels.csv")
    err = _fails(["walk", "--labels", str(csv)], capsys, tmp_path / "out")
    assert "run_labels.csv" in err


def test_a_clip_too_short_to_fit(tmp_path, capsys):
    walk = load_clip("walk")
    short = type(walk)(
        walk.skeleton,
        walk.frame_time,
        walk.root_translation[:5],
        walk.rotations[:5],
        name="short",
    )
    path = tmp_path / "short.bvh"
    write_bvh(short, path)
    err = _fails([str(path)], capsys, tmp_path / "out")
    assert "short" in err and "too short" in err


def test_a_folder_of_user_files_is_never_replaced(tmp_path, capsys):
    out = tmp_path / "mine"
    (out / "sub").mkdir(parents=True)
    (out / "notes.txt").write_text("keep me")
    (out / "sub" / "keep.txt").write_text("and me")
    rc = main(["report", "walk", "--out", str(out), "--quick", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and "not a bayes_gpdm report" in err and "notes.txt" in err
    assert (out / "notes.txt").read_text() == "keep me"
    assert (out / "sub" / "keep.txt").read_text() == "and me"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine"]  # no work or temp folder


def test_an_earlier_report_may_be_replaced_but_not_with_extra_files(report, tmp_path):
    from bayes_gpdm import BayesGPDMError
    from bayes_gpdm.report.build import check_replaceable

    check_replaceable(report.parent)  # only report files: replaceable
    check_replaceable(tmp_path / "new")  # does not exist yet
    copy = tmp_path / "copy"
    copy.mkdir()
    for f in report.parent.iterdir():
        (copy / f.name).write_bytes(f.read_bytes())
    (copy / "my_notes.md").write_text("mine")
    with pytest.raises(BayesGPDMError, match="my_notes.md"):
        check_replaceable(copy)


def test_force_replaces_a_users_folder_but_never_home_or_the_working_directory(
    tmp_path, monkeypatch
):
    from bayes_gpdm import BayesGPDMError
    from bayes_gpdm.report.build import check_replaceable, staged_output
    from bayes_gpdm.study.run import check_study_folder

    out = tmp_path / "mine"
    (out / "sub").mkdir(parents=True)
    (out / "notes.txt").write_text("mine")
    with pytest.raises(BayesGPDMError, match="--force"):
        check_replaceable(out)
    with staged_output(out, "k", force=True) as (tmp, _):
        (tmp / "index.html").write_text("<p>report</p>")
    assert sorted(p.name for p in out.iterdir()) == ["index.html"]  # replaced, as asked
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine"]  # no work or temp folder
    monkeypatch.chdir(out / "..")
    (out / "notes.txt").write_text("mine")
    monkeypatch.setenv("HOME", str(out))
    for never in (out, tmp_path, Path(".")):
        with pytest.raises(BayesGPDMError, match="home folder or holds the working directory"):
            check_replaceable(Path(never), force=True)
    with pytest.raises(BayesGPDMError, match="--force"):
        check_study_folder(out)
    check_study_folder(out, force=True)  # a study only adds its files
